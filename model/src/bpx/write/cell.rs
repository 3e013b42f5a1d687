//! The `Cell` section: area, thermal mass and cooling, cut-off voltages, capacity and
//! reference temperature.

use super::numbers::{num, preimage};
use super::{at, Class, Writer, NOMINAL_DENSITY_KG_M3};
use crate::bpx::invalid;
use crate::bpx::read::implied_inventory_mol;
use crate::params::{ParamError, ParameterSet};
use serde_json::{Map, Value};

/// The path of `key` in `Cell`.
fn cell_path(key: &'static str) -> [&'static str; 3] {
    at("Cell", key)
}

/// The cut-off voltages written: the open-circuit voltage at 0 % and 100 % SOC.
fn cutoffs(p: &ParameterSet, cathode_window: (f64, f64)) -> (f64, f64) {
    let ocv =
        |th_n: f64, th_p: f64| p.cathode.ocp.potential_v(th_p) - p.anode.ocp.potential_v(th_n);
    (
        ocv(p.anode.stoich_soc0, cathode_window.0),
        ocv(p.anode.stoich_soc1, cathode_window.1),
    )
}

/// The cathode's stoichiometries at 0 % and 100 % SOC as written: the set's own when they
/// imply its lithium inventory, else those the model computes from the inventory.
pub(super) fn cathode_window(p: &ParameterSet) -> (f64, f64, bool) {
    let n_li = p.cell.lithium_inventory_mol;
    let implied = implied_inventory_mol(p);
    if implied == n_li || (implied - n_li).abs() <= 1e-12 * n_li {
        return (p.cathode.stoich_soc0, p.cathode.stoich_soc1, false);
    }
    let (a, c, area) = (&p.anode, &p.cathode, p.cell.area_m2);
    let theta_p = |theta_n: f64| {
        let li_n = a.solid_fraction * a.thickness_m * area * theta_n * a.max_concentration_mol_m3;
        (n_li - li_n) / (c.solid_fraction * c.thickness_m * area * c.max_concentration_mol_m3)
    };
    (theta_p(a.stoich_soc0), theta_p(a.stoich_soc1), true)
}

/// A positive number of the original file at `path` (a geometry it chose), if any.
fn file_number(v: Option<Value>) -> Option<f64> {
    v.and_then(|v| v.as_f64()).filter(|x| *x > 0.0)
}

/// Any set: for a geometry that no set field determines.
fn any(_: &ParameterSet, _: &ParameterSet) -> bool {
    true
}

impl Writer<'_> {
    /// The `Cell` section, and the heat transfer coefficient, which goes to `State`.
    pub(super) fn cell(&mut self) -> Result<(Map<String, Value>, Value), ParamError> {
        let p = self.set;
        let c = &p.cell;
        let mut cell = Map::new();
        self.electrode_area(&mut cell)?;
        // Thermal: mass = Density Volume; R_th = 1 / (h A_ext). The file's geometry (Volume,
        // External surface area) is kept where it has one, else a nominal one is chosen;
        // Density and h follow from the set.
        let nominal_volume = (c.mass_kg / NOMINAL_DENSITY_KG_M3).log2().round().exp2();
        self.thermal_mass(&mut cell, nominal_volume)?;
        let h = self.cooling(&mut cell, nominal_volume)?;
        self.voltage_cutoffs(&mut cell)?;
        let key = "Nominal cell capacity [A.h]";
        let v = self.number(
            &cell_path(key),
            |a, b| a.cell.one_c_current_a == b.cell.one_c_current_a,
            c.one_c_current_a,
            "cell.one_c_current_a",
        )?;
        cell.insert(key.into(), v);
        let key = "Reference temperature [K]";
        let v = self.number(
            &cell_path(key),
            |a, b| a.cell.reference_temp_k == b.cell.reference_temp_k,
            c.reference_temp_k,
            "cell.reference_temp_k",
        )?;
        cell.insert(key.into(), v);
        Ok((cell, h))
    }

    /// `Electrode area` and `Number of electrode pairs` (1 unless the file's are kept).
    fn electrode_area(&self, cell: &mut Map<String, Value>) -> Result<(), ParamError> {
        let same_area = |a: &ParameterSet, b: &ParameterSet| a.cell.area_m2 == b.cell.area_m2;
        let pairs_key = "Number of electrode pairs connected in parallel to make a cell";
        let paths = [
            &cell_path("Electrode area [m2]")[..],
            &cell_path(pairs_key)[..],
        ];
        let (area, pairs) = match self.original_pair(paths, same_area) {
            Some(pair) => pair,
            None => (
                num(self.set.cell.area_m2, "cell.area_m2")?,
                Value::from(1u64),
            ),
        };
        cell.insert("Electrode area [m2]".into(), area);
        cell.insert(pairs_key.into(), pairs);
        Ok(())
    }

    /// `Volume`, `Density` (mass / Volume) and `Specific heat capacity`.
    fn thermal_mass(
        &mut self,
        cell: &mut Map<String, Value>,
        nominal_volume: f64,
    ) -> Result<(), ParamError> {
        let p = self.set;
        let c = &p.cell;
        let same_mass = |a: &ParameterSet, b: &ParameterSet| a.cell.mass_kg == b.cell.mass_kg;
        let file_volume = file_number(self.original(&cell_path("Volume [m3]"), Class::Number, any));
        let volume = file_volume.unwrap_or(nominal_volume);
        let density = match self.original(&cell_path("Density [kg.m-3]"), Class::Number, same_mass)
        {
            Some(d) if file_volume.is_some() => d,
            _ => num(
                preimage(c.mass_kg, c.mass_kg / volume, |d| d * volume),
                "cell.mass_kg",
            )?,
        };
        if file_volume.is_none() {
            self.warn(format!(
                "cell mass {} kg: written as a nominal Volume of {volume:e} m3 (the power of \
                 two nearest mass / {NOMINAL_DENSITY_KG_M3} kg/m3) times Density {density} kg/m3",
                c.mass_kg
            ));
        }
        cell.insert("Volume [m3]".into(), num(volume, "cell.mass_kg")?);
        cell.insert("Density [kg.m-3]".into(), density);
        let key = "Specific heat capacity [J.K-1.kg-1]";
        let v = self.number(
            &cell_path(key),
            |a, b| a.cell.heat_capacity_j_kg_k == b.cell.heat_capacity_j_kg_k,
            c.heat_capacity_j_kg_k,
            "cell.heat_capacity_j_kg_k",
        )?;
        cell.insert(key.into(), v);
        Ok(())
    }

    /// `External surface area`, and the heat transfer coefficient h = 1 / (R_th A).
    fn cooling(
        &mut self,
        cell: &mut Map<String, Value>,
        nominal_volume: f64,
    ) -> Result<Value, ParamError> {
        let same_cooling = |a: &ParameterSet, b: &ParameterSet| {
            a.cell.thermal_resistance_k_w == b.cell.thermal_resistance_k_w
        };
        let h_path = [
            "State",
            "Thermal environment",
            "Heat transfer coefficient [W.m-2.K-1]",
        ];
        let file_area = file_number(self.original(
            &cell_path("External surface area [m2]"),
            Class::Number,
            any,
        ));
        let nominal_area = (6.0 * nominal_volume.powf(2.0 / 3.0)).log2().round().exp2();
        let area = file_area.unwrap_or(nominal_area);
        let r = self.set.cell.thermal_resistance_k_w;
        let h = match self.original(&h_path, Class::Number, same_cooling) {
            Some(h) if file_area.is_some() => h,
            _ if r.is_infinite() => Value::from(0.0),
            _ => num(
                preimage(r, 1.0 / (r * area), |h| 1.0 / (h * area)),
                "cell.thermal_resistance_k_w",
            )?,
        };
        if file_area.is_none() {
            self.warn(format!(
                "cell thermal resistance {r} K/W: written as a nominal External surface area of \
                 {area} m2 (the power of two nearest the surface of a cube of the nominal \
                 volume) and Heat transfer coefficient {h} W/m2/K{}",
                if r.is_infinite() { " (adiabatic)" } else { "" }
            ));
        }
        cell.insert(
            "External surface area [m2]".into(),
            num(area, "cell.thermal_resistance_k_w")?,
        );
        Ok(h)
    }

    /// The voltage cut-offs: the file's, else the open-circuit voltage at SOC 0 and 1 of the
    /// window written (warning where that is not the set's own).
    fn voltage_cutoffs(&mut self, cell: &mut Map<String, Value>) -> Result<(), ParamError> {
        let p = self.set;
        let (soc0_p, soc1_p, effective) = cathode_window(p);
        if effective {
            self.warn(format!(
                "cell lithium inventory {} mol differs from the {} mol that the set's SOC-1 \
                 stoichiometries imply, and BPX derives the inventory from them: the positive \
                 electrode's window is written as the model computes it from the inventory \
                 ({soc0_p} at SOC 0, {soc1_p} at SOC 1) instead of the set's ({}, {})",
                p.cell.lithium_inventory_mol,
                implied_inventory_mol(p),
                p.cathode.stoich_soc0,
                p.cathode.stoich_soc1
            ));
        }
        let same_cutoffs = |a: &ParameterSet, b: &ParameterSet| {
            let window = |s: &ParameterSet| {
                let (x, y, _) = cathode_window(s);
                (x, y)
            };
            cutoffs(a, window(a)) == cutoffs(b, window(b))
        };
        let (lower, upper) = cutoffs(p, (soc0_p, soc1_p));
        for (key, fresh) in [
            ("Lower voltage cut-off [V]", lower),
            ("Upper voltage cut-off [V]", upper),
        ] {
            let v = self.number(&cell_path(key), same_cutoffs, fresh, "cell")?;
            cell.insert(key.into(), v);
        }
        if self
            .original(
                &cell_path("Lower voltage cut-off [V]"),
                Class::Number,
                same_cutoffs,
            )
            .is_none()
        {
            if !(lower > 0.0 && upper > lower) {
                return Err(invalid(
                    "anode.ocp",
                    format!("the open-circuit voltage runs from {lower} V at SOC 0 to {upper} V at SOC 1"),
                ));
            }
            self.warn(format!(
                "voltage cut-offs are not part of a parameter set: written as the open-circuit \
                 voltage at SOC 0 and SOC 1 at the reference temperature ({lower} V, {upper} V)"
            ));
        }
        Ok(())
    }
}
