//! The model's domain: which states and outputs fault a cell, and why.

use super::Model;
use crate::lanes::Real;
use crate::outputs::{Fault, Outputs};

/// Temperatures outside this range fault the cell: the correlations are not meant for them.
pub const TEMP_RANGE_K: (f64, f64) = (200.0, 400.0);

impl Model {
    /// Why one cell's `state`, whose outputs are `o`, is outside the model's domain, if it is.
    pub fn fault(&self, state: &[f64], o: &Outputs) -> Option<Fault> {
        let mut fault = [None];
        self.check(state, o, &mut fault);
        let [fault] = fault;
        fault
    }

    /// Records the first fault of each lane that has none yet; true when every lane has one.
    /// `o` are the outputs of `state`'s electrolyte, whose boundary values they carry.
    pub(super) fn check<R: Real>(
        &self,
        state: &[R],
        o: &Outputs<R>,
        faults: &mut [Option<Fault>],
    ) -> bool {
        let (_, _, ce, temp_k) = self.split(state);
        let bnd = [
            o.ce_anode_collector_mol_m3,
            o.ce_anode_separator_mol_m3,
            o.ce_separator_cathode_mol_m3,
            o.ce_cathode_collector_mol_m3,
        ];
        let min_ce = ce
            .iter()
            .chain(&bnd)
            .copied()
            .fold(R::splat(f64::INFINITY), R::min);
        for (i, fault) in faults.iter_mut().enumerate() {
            if fault.is_none() {
                *fault = check_cell(o, i, min_ce.lane(i), temp_k.lane(i)).err();
            }
        }
        faults.iter().all(Option::is_some)
    }
}

/// Checks the outputs in lane `lane` of `o`, that cell's lowest electrolyte concentration
/// and its temperature.
fn check_cell<R: Real>(o: &Outputs<R>, lane: usize, min_ce: f64, temp_k: f64) -> Result<(), Fault> {
    for (electrode, which, value) in [
        ("anode", "surface", o.theta_surf_n),
        ("cathode", "surface", o.theta_surf_p),
        ("anode", "bulk", o.theta_bulk_n),
        ("cathode", "bulk", o.theta_bulk_p),
    ] {
        let value = value.lane(lane);
        if !(value > 0.0 && value < 1.0) {
            return Err(Fault::Stoichiometry {
                electrode,
                which,
                value,
            });
        }
    }
    if min_ce.is_nan() || min_ce <= 0.0 {
        return Err(Fault::ElectrolyteDepleted {
            value_mol_m3: min_ce,
        });
    }
    if !(temp_k >= TEMP_RANGE_K.0 && temp_k <= TEMP_RANGE_K.1) {
        return Err(Fault::Temperature {
            temp_k,
            min_k: TEMP_RANGE_K.0,
            max_k: TEMP_RANGE_K.1,
        });
    }
    for (quantity, v) in [
        ("voltage", o.voltage_v),
        ("heat generation", o.heat_w),
        ("anode overpotential", o.eta_n_v),
        ("cathode overpotential", o.eta_p_v),
        ("plating overpotential", o.plating_overpotential_v),
    ] {
        if !v.lane(lane).is_finite() {
            return Err(Fault::NotFinite { quantity });
        }
    }
    Ok(())
}
