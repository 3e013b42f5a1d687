//! The `User-defined` section: battery-sim's own fields only.

use super::function::function_value;
use super::json::{non_negative, Obj};
use crate::bpx::functions::{Domain, Quantity};
use crate::bpx::{
    invalid, USER_CONTACT_RESISTANCE, USER_FILM_RESISTANCE, USER_THERMODYNAMIC_FACTOR,
};
use crate::correlations::ElectrolyteProperty;
use crate::params::ParamError;

/// The battery-sim fields of `User-defined`.
const USER_KEYS: [&str; 5] = [
    "description",
    USER_THERMODYNAMIC_FACTOR,
    USER_CONTACT_RESISTANCE,
    USER_FILM_RESISTANCE[0],
    USER_FILM_RESISTANCE[1],
];

/// What battery-sim's own fields give, or the model's defaults.
pub(super) struct User {
    pub thermodynamic_factor: ElectrolyteProperty,
    pub contact_resistance_ohm: f64,
    /// The film resistances (negative, positive), Ohm m^2.
    pub film_resistance_ohm_m2: [f64; 2],
}

/// Reads and checks `Parameterisation.User-defined`, refusing any field but battery-sim's.
pub(super) fn user(par: &Obj) -> Result<User, ParamError> {
    let mut u = User {
        thermodynamic_factor: ElectrolyteProperty::Constant(1.0),
        contact_resistance_ohm: 0.0,
        film_resistance_ohm_m2: [0.0, 0.0],
    };
    let Some(user) = par.opt_object("User-defined")? else {
        return Ok(u);
    };
    refuse_foreign_keys(&user)?;
    user.opt_string("description")?;
    if let Some(v) = user.get(USER_THERMODYNAMIC_FACTOR) {
        let f = function_value(
            v,
            &user.at(USER_THERMODYNAMIC_FACTOR),
            Quantity::Positive,
            Domain::Concentration,
        )?;
        u.thermodynamic_factor = f.electrolyte_property();
    }
    if let Some(r) = user.opt_number(USER_CONTACT_RESISTANCE)? {
        u.contact_resistance_ohm = non_negative(&user.at(USER_CONTACT_RESISTANCE), r)?;
    }
    for (slot, key) in u
        .film_resistance_ohm_m2
        .iter_mut()
        .zip(USER_FILM_RESISTANCE)
    {
        if let Some(r) = user.opt_number(key)? {
            *slot = non_negative(&user.at(key), r)?;
        }
    }
    Ok(u)
}

/// Refuses a key that is not battery-sim's, with the hints of [`Obj::keys`] for one that
/// looks like battery-sim's.
fn refuse_foreign_keys(user: &Obj) -> Result<(), ParamError> {
    for key in user.map.keys() {
        if USER_KEYS.contains(&key.as_str()) {
            continue;
        }
        if key.starts_with("battery-sim: ") {
            user.keys(&USER_KEYS, &|_| None)?;
        }
        return Err(invalid(
            &user.at(key),
            format!(
                "a user-defined field battery-sim cannot use: it reads only its own ({}); \
                 PyBaMM reads User-defined keys as names of its own parameters",
                USER_KEYS[1..]
                    .iter()
                    .map(|k| format!("`{k}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    Ok(())
}
