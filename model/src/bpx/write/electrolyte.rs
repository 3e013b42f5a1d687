//! The `Electrolyte` section.

use super::{at, Writer};
use crate::params::{ParamError, ParameterSet};
use serde_json::{Map, Value};

/// The path of `key` in `Electrolyte`.
fn el_path(key: &'static str) -> [&'static str; 3] {
    at("Electrolyte", key)
}

impl Writer<'_> {
    /// The `Electrolyte` section.
    pub(super) fn electrolyte(&mut self) -> Result<Map<String, Value>, ParamError> {
        let p = self.set;
        let el = &p.electrolyte;
        let mut electrolyte = Map::new();
        let key = "Cation transference number";
        let v = self.number(
            &el_path(key),
            |a, b| a.electrolyte.transference_number == b.electrolyte.transference_number,
            el.transference_number,
            "electrolyte.transference_number",
        )?;
        electrolyte.insert(key.into(), v);
        let same_at_t_ref =
            |a: &ParameterSet, b: &ParameterSet| a.cell.reference_temp_k == b.cell.reference_temp_k;
        let v = self.function(
            &el_path("Diffusivity [m2.s-1]"),
            |a, b| a.electrolyte.diffusivity == b.electrolyte.diffusivity && same_at_t_ref(a, b),
            |w| w.property("diffusivity", &el.diffusivity),
        )?;
        electrolyte.insert("Diffusivity [m2.s-1]".into(), v);
        let v = self.function(
            &el_path("Conductivity [S.m-1]"),
            |a, b| a.electrolyte.conductivity == b.electrolyte.conductivity && same_at_t_ref(a, b),
            |w| w.property("conductivity", &el.conductivity),
        )?;
        electrolyte.insert("Conductivity [S.m-1]".into(), v);
        let key = "Diffusivity activation energy [J.mol-1]";
        let v = self.number(
            &el_path(key),
            |a, b| {
                a.electrolyte.diffusivity_activation_j_mol
                    == b.electrolyte.diffusivity_activation_j_mol
            },
            el.diffusivity_activation_j_mol,
            "electrolyte.diffusivity_activation_j_mol",
        )?;
        electrolyte.insert(key.into(), v);
        let key = "Conductivity activation energy [J.mol-1]";
        let v = self.number(
            &el_path(key),
            |a, b| {
                a.electrolyte.conductivity_activation_j_mol
                    == b.electrolyte.conductivity_activation_j_mol
            },
            el.conductivity_activation_j_mol,
            "electrolyte.conductivity_activation_j_mol",
        )?;
        electrolyte.insert(key.into(), v);
        Ok(electrolyte)
    }
}
