//! The BMS's charge-current limit: a step's charging current cut, unit by unit, to the
//! largest whose step keeps every cell of the unit within the pack's limits.

use super::step::per_cell;
use super::Pack;
use crate::config::keeps_limits;
use battery_model::{Batch, Cancel};

/// Bisections of a cut current: 2^-20 of the asked current, 0.1 mA at 1.8C, 112 A.
const ITERATIONS: usize = 20;

impl Pack {
    /// Cuts `unit_currents` (checked, one per unit) where the step at them would take a cell
    /// of an active unit past a limit or into a fault: to the largest in [0, asked] that
    /// keeps all its cells within (0 if none does). Voltage and temperature rise and the
    /// plating overpotential falls with the current, so bisection finds it. False when
    /// `cancel` stopped the search.
    pub(super) fn limit_currents(
        &self,
        unit_currents: &mut [f64],
        active: &[bool],
        cancel: &Cancel,
    ) -> bool {
        let units = self.num_units();
        let charging: Vec<bool> = (0..units)
            .map(|u| active[u] && unit_currents[u] > 0.0)
            .collect();
        let Some(at_asked) = self.probe(unit_currents, &charging, cancel) else {
            return false;
        };
        let over: Vec<bool> = (0..units)
            .map(|u| charging[u] && !self.within_limits(&at_asked, u))
            .collect();
        if !over.contains(&true) {
            return true;
        }
        let mut lo = vec![0.0; units];
        let mut hi = unit_currents.to_vec();
        for _ in 0..ITERATIONS {
            let mid: Vec<f64> = (0..units).map(|u| 0.5 * (lo[u] + hi[u])).collect();
            let Some(b) = self.probe(&mid, &over, cancel) else {
                return false;
            };
            for u in (0..units).filter(|&u| over[u]) {
                match self.within_limits(&b, u) {
                    true => lo[u] = mid[u],
                    false => hi[u] = mid[u],
                }
            }
        }
        for u in (0..units).filter(|&u| over[u]) {
            unit_currents[u] = lo[u];
        }
        true
    }

    /// A copy of the cells after a step of the units `moving` at `unit_currents` (the
    /// others stay); `None` when `cancel` stopped it.
    fn probe(&self, unit_currents: &[f64], moving: &[bool], cancel: &Cancel) -> Option<Batch> {
        let s = self.config.cells_per_unit();
        let mut copy = self.batch.clone();
        copy.step_where(
            &per_cell(unit_currents, s),
            self.config.control_step_s,
            Some(&per_cell(moving, s)),
            cancel,
        );
        (!cancel.is_cancelled()).then_some(copy)
    }

    /// Whether every cell of unit `u` in `batch` is unfaulted and within the pack's voltage,
    /// temperature and plating limits.
    fn within_limits(&self, batch: &Batch, u: usize) -> bool {
        let cfg = &self.config;
        self.cells_of(u).all(|i| {
            batch.faults()[i].is_none()
                && keeps_limits(
                    &batch.outputs()[i],
                    cfg.max_voltage_v,
                    cfg.max_temp_k,
                    cfg.min_plating_overpotential_v,
                )
        })
    }
}
