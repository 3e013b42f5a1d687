//! The `User-defined` section: what only battery-sim reads.

use super::numbers::num;
use super::{at, Writer};
use crate::bpx::{
    USER_CONTACT_RESISTANCE, USER_DEGRADATION_LAWS, USER_FILM_RESISTANCE, USER_THERMODYNAMIC_FACTOR,
};
use crate::correlations::ElectrolyteProperty;
use crate::degradation::DegradationParams;
use crate::params::ParamError;
use serde_json::{Map, Value};

/// The path of `key` in `User-defined`.
fn user_path(key: &'static str) -> [&'static str; 3] {
    at("User-defined", key)
}

impl Writer<'_> {
    /// The `User-defined` section (empty when the set needs none of it).
    pub(super) fn user(&mut self) -> Result<Map<String, Value>, ParamError> {
        let p = self.set;
        let mut user = Map::new();
        if let Some(v) = self.original_text(&user_path("description")) {
            user.insert("description".into(), v);
        }
        if p.electrolyte.thermodynamic_factor != ElectrolyteProperty::Constant(1.0) {
            let v = self.function(
                &user_path(USER_THERMODYNAMIC_FACTOR),
                |a, b| {
                    a.electrolyte.thermodynamic_factor == b.electrolyte.thermodynamic_factor
                        && a.cell.reference_temp_k == b.cell.reference_temp_k
                        && a.electrolyte.transference_number == b.electrolyte.transference_number
                },
                |w| w.property("thermodynamic factor", &p.electrolyte.thermodynamic_factor),
            )?;
            user.insert(USER_THERMODYNAMIC_FACTOR.into(), v);
            self.warn(format!(
                "electrolyte thermodynamic factor: BPX assumes an ideal electrolyte (1); written \
                 as User-defined `{USER_THERMODYNAMIC_FACTOR}`, which battery-sim reads back and \
                 PyBaMM ignores"
            ));
        }
        if p.cell.contact_resistance_ohm != 0.0 {
            let v = self.number(
                &user_path(USER_CONTACT_RESISTANCE),
                |a, b| a.cell.contact_resistance_ohm == b.cell.contact_resistance_ohm,
                p.cell.contact_resistance_ohm,
                "cell.contact_resistance_ohm",
            )?;
            user.insert(USER_CONTACT_RESISTANCE.into(), v);
            self.warn(format!(
                "cell contact resistance: BPX has no field; written as User-defined \
                 `{USER_CONTACT_RESISTANCE}`, which PyBaMM ignores (its own needs the \
                 \"contact resistance\" model option)"
            ));
        }
        self.film_resistances(&mut user)?;
        self.side_reactions(&mut user)?;
        Ok(user)
    }

    /// The side reactions, when the set differs from the default (off, O'Kane 2022's
    /// values): the laws under battery-sim's keys, every number under PyBaMM's name.
    fn side_reactions(&mut self, user: &mut Map<String, Value>) -> Result<(), ParamError> {
        let mut d = self.set.degradation;
        if d == DegradationParams::default() {
            return Ok(());
        }
        let laws = [d.sei.name(), d.plating.name(), d.plating_site.name()];
        for (key, name) in USER_DEGRADATION_LAWS.into_iter().zip(laws) {
            user.insert(key.into(), Value::String(name.into()));
        }
        for (field, key, v) in d.named_numbers() {
            user.insert(key.into(), num(*v, &format!("degradation.{field}"))?);
        }
        self.warn(format!(
            "side reactions: written in User-defined, their numbers under PyBaMM's names (which              PyBaMM reads) and the laws as `{}` etc. (PyBaMM takes laws as model options: give              them yourself)",
            USER_DEGRADATION_LAWS[0]
        ));
        Ok(())
    }

    /// The SEI film resistances that are not 0.
    fn film_resistances(&mut self, user: &mut Map<String, Value>) -> Result<(), ParamError> {
        let p = self.set;
        for (key, r, name) in [
            (
                USER_FILM_RESISTANCE[0],
                p.anode.film_resistance_ohm_m2,
                "anode",
            ),
            (
                USER_FILM_RESISTANCE[1],
                p.cathode.film_resistance_ohm_m2,
                "cathode",
            ),
        ] {
            if r == 0.0 {
                continue;
            }
            let v = self.number(
                &user_path(key),
                |a, b| {
                    a.anode.film_resistance_ohm_m2 == b.anode.film_resistance_ohm_m2
                        && a.cathode.film_resistance_ohm_m2 == b.cathode.film_resistance_ohm_m2
                },
                r,
                &format!("{name}.film_resistance_ohm_m2"),
            )?;
            user.insert(key.into(), v);
            self.warn(format!(
                "{name} film resistance: BPX has no field; written as User-defined `{key}`, \
                 which PyBaMM ignores"
            ));
        }
        Ok(())
    }
}
