//! The `State` section: initial conditions and thermal environment.

use super::numbers::num;
use super::Writer;
use crate::params::ParamError;
use serde_json::{Map, Value};

impl Writer<'_> {
    /// The `State` section with the heat transfer coefficient `h`: the initial concentration
    /// is the set's; the temperatures are the file's, else the reference temperature.
    pub(super) fn state(&self, h: Value) -> Result<Map<String, Value>, ParamError> {
        let p = self.set;
        let mut ic = Map::new();
        if let Some(v) =
            self.original_text(&["State", "Initial conditions", "Initial state-of-charge"])
        {
            ic.insert("Initial state-of-charge".into(), v);
        }
        let t_ref = num(p.cell.reference_temp_k, "cell.reference_temp_k")?;
        let v = self
            .original_text(&["State", "Initial conditions", "Initial temperature [K]"])
            .unwrap_or_else(|| t_ref.clone());
        ic.insert("Initial temperature [K]".into(), v);
        let key = "Initial electrolyte concentration [mol.m-3]";
        let v = self.number(
            &["State", "Initial conditions", key],
            |a, b| {
                a.electrolyte.initial_concentration_mol_m3
                    == b.electrolyte.initial_concentration_mol_m3
            },
            p.electrolyte.initial_concentration_mol_m3,
            "electrolyte.initial_concentration_mol_m3",
        )?;
        ic.insert(key.into(), v);
        let mut te = Map::new();
        let v = self
            .original_text(&["State", "Thermal environment", "Ambient temperature [K]"])
            .unwrap_or(t_ref);
        te.insert("Ambient temperature [K]".into(), v);
        te.insert("Heat transfer coefficient [W.m-2.K-1]".into(), h);
        let mut state = Map::new();
        state.insert("Initial conditions".into(), Value::Object(ic));
        state.insert("Thermal environment".into(), Value::Object(te));
        Ok(state)
    }
}
