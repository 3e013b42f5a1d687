//! The `Cell` section: area, cut-off voltages, capacity, reference temperature and the
//! lumped thermal model's mass, heat capacity and cooling.

use super::json::{kelvin, positive, Obj};
use super::layout::{layout_hint, Layout};
use crate::bpx::invalid;
use crate::params::{CellParams, ParamError, ParameterSet};

const CELL_KEYS: [&str; 10] = [
    "Electrode area [m2]",
    "External surface area [m2]",
    "Volume [m3]",
    "Number of electrode pairs connected in parallel to make a cell",
    "Lower voltage cut-off [V]",
    "Upper voltage cut-off [V]",
    "Nominal cell capacity [A.h]",
    "Reference temperature [K]",
    "Density [kg.m-3]",
    "Specific heat capacity [J.K-1.kg-1]",
];
const CELL_V0_KEYS: [&str; 3] = [
    "Ambient temperature [K]",
    "Initial temperature [K]",
    "Thermal conductivity [W.m-1.K-1]",
];

/// The cell fields read, before the file's state gives the cooling.
pub(super) struct Cell<'a> {
    /// The section itself (BPX 0.x keeps temperatures of the state in it).
    pub obj: Obj<'a>,
    area_m2: f64,
    pub lower_cutoff_v: f64,
    pub upper_cutoff_v: f64,
    nominal_ah: f64,
    reference_temp_k: f64,
    mass_kg: f64,
    heat_capacity_j_kg_k: f64,
    external_area_m2: Option<f64>,
}

/// Reads and checks `Parameterisation.Cell`.
pub(super) fn cell<'a>(par: &Obj<'a>, layout: Layout) -> Result<Cell<'a>, ParamError> {
    let cell = par.object("Cell")?;
    let mut cell_keys = CELL_KEYS.to_vec();
    if layout == Layout::V0 {
        cell_keys.extend(CELL_V0_KEYS);
    }
    cell.keys(&cell_keys, &|k| layout_hint(layout, k))?;
    let electrode_area = cell.positive("Electrode area [m2]")?;
    let pairs_key = "Number of electrode pairs connected in parallel to make a cell";
    let pairs = cell.number(pairs_key)?;
    if !((1.0..=1e6).contains(&pairs) && pairs.fract() == 0.0) {
        return Err(invalid(
            &cell.at(pairs_key),
            format!("must be a whole number from 1, got {pairs}"),
        ));
    }
    let (lower_cutoff_v, upper_cutoff_v) = cutoffs(&cell)?;
    let nominal_ah = cell.positive("Nominal cell capacity [A.h]")?;
    let ref_key = "Reference temperature [K]";
    let reference_temp_k = match cell.opt_number(ref_key)? {
        Some(t) => kelvin(&cell.at(ref_key), t)?,
        None => {
            return Err(invalid(
                &cell.at(ref_key),
                "missing field: battery-sim (like PyBaMM) needs the temperature at which the \
                 file's functions and rate constants hold",
            ))
        }
    };
    let density = thermal(&cell, "Density [kg.m-3]")?;
    let volume = thermal(&cell, "Volume [m3]")?;
    let heat_capacity_j_kg_k = thermal(&cell, "Specific heat capacity [J.K-1.kg-1]")?;
    let external_area_m2 = match cell.opt_number("External surface area [m2]")? {
        Some(v) => Some(positive(&cell.at("External surface area [m2]"), v)?),
        None => None,
    };
    Ok(Cell {
        obj: cell,
        area_m2: electrode_area * pairs,
        lower_cutoff_v,
        upper_cutoff_v,
        nominal_ah,
        reference_temp_k,
        mass_kg: density * volume,
        heat_capacity_j_kg_k,
        external_area_m2,
    })
}

/// The lower and upper cut-off voltages, the upper above the lower.
fn cutoffs(cell: &Obj) -> Result<(f64, f64), ParamError> {
    let lower = cell.positive("Lower voltage cut-off [V]")?;
    let upper = cell.positive("Upper voltage cut-off [V]")?;
    if upper <= lower {
        return Err(invalid(
            &cell.at("Upper voltage cut-off [V]"),
            format!("must exceed the lower cut-off {lower} V, got {upper}"),
        ));
    }
    Ok((lower, upper))
}

/// A field of the lumped thermal model: required here, and > 0.
fn thermal(cell: &Obj, key: &str) -> Result<f64, ParamError> {
    match cell.opt_number(key)? {
        Some(v) => positive(&cell.at(key), v),
        None => Err(invalid(
            &cell.at(key),
            "missing field: battery-sim's lumped thermal model needs it",
        )),
    }
}

impl Cell<'_> {
    /// The thermal resistance 1 / (h A) from the heat transfer coefficient h and the field
    /// that gave it; adiabatic (`inf`) without one or for h = 0, as PyBaMM reads it.
    pub fn thermal_resistance_k_w(
        &self,
        heat_transfer: Option<(f64, String)>,
    ) -> Result<f64, ParamError> {
        let Some((h, field)) = heat_transfer.filter(|(h, _)| *h > 0.0) else {
            return Ok(f64::INFINITY);
        };
        let area = self.external_area_m2.ok_or_else(|| {
            invalid(
                &self.obj.at("External surface area [m2]"),
                format!("missing field: `{field}` is {h}, so the cooled area is needed"),
            )
        })?;
        let r = 1.0 / (h * area);
        if !(r > 0.0 && r.is_finite()) {
            return Err(invalid(
                &field,
                format!("gives a thermal resistance of {r} K/W"),
            ));
        }
        Ok(r)
    }

    /// The model's cell, its lithium inventory still 0 (see [`implied_inventory_mol`]).
    pub fn params(&self, thermal_resistance_k_w: f64, contact_resistance_ohm: f64) -> CellParams {
        CellParams {
            area_m2: self.area_m2,
            lithium_inventory_mol: 0.0,
            mass_kg: self.mass_kg,
            heat_capacity_j_kg_k: self.heat_capacity_j_kg_k,
            thermal_resistance_k_w,
            reference_temp_k: self.reference_temp_k,
            charge_transfer_coefficient: 0.5,
            one_c_current_a: self.nominal_ah,
            contact_resistance_ohm,
        }
    }
}

/// The cyclable lithium of a set at 100 % SOC, mol: what BPX implies from its windows.
pub(in crate::bpx) fn implied_inventory_mol(p: &ParameterSet) -> f64 {
    let area = p.cell.area_m2;
    let (a, c) = (&p.anode, &p.cathode);
    a.solid_fraction * a.thickness_m * area * a.max_concentration_mol_m3 * a.stoich_soc1
        + c.solid_fraction * c.thickness_m * area * c.max_concentration_mol_m3 * c.stoich_soc1
}
