//! The `User-defined` section: battery-sim's own fields only.

use super::function::function_value;
use super::json::{non_negative, Obj};
use crate::bpx::functions::{Domain, Quantity};
use crate::bpx::{
    invalid, USER_CONTACT_RESISTANCE, USER_DEGRADATION_LAWS, USER_FILM_RESISTANCE,
    USER_THERMODYNAMIC_FACTOR,
};
use crate::correlations::ElectrolyteProperty;
use crate::degradation::{DegradationParams, PlatingLaw, PlatingSite, SeiLaw};
use crate::params::ParamError;

/// The fields of `User-defined` that battery-sim reads: its own, and the side reactions'
/// numbers under PyBaMM's names.
fn user_keys() -> Vec<&'static str> {
    let mut keys = vec![
        "description",
        USER_THERMODYNAMIC_FACTOR,
        USER_CONTACT_RESISTANCE,
        USER_FILM_RESISTANCE[0],
        USER_FILM_RESISTANCE[1],
    ];
    keys.extend(USER_DEGRADATION_LAWS);
    let mut d = DegradationParams::default();
    keys.extend(d.named_numbers().map(|(_, key, _)| key));
    keys
}

/// What battery-sim's own fields give, or the model's defaults.
pub(super) struct User {
    pub thermodynamic_factor: ElectrolyteProperty,
    pub contact_resistance_ohm: f64,
    /// The film resistances (negative, positive), Ohm m^2.
    pub film_resistance_ohm_m2: [f64; 2],
    /// The side reactions (off, at O'Kane 2022's values, unless the file says otherwise).
    pub degradation: DegradationParams,
}

/// Reads and checks `Parameterisation.User-defined`, refusing any field but battery-sim's.
pub(super) fn user(par: &Obj) -> Result<User, ParamError> {
    let mut u = User {
        thermodynamic_factor: ElectrolyteProperty::Constant(1.0),
        contact_resistance_ohm: 0.0,
        film_resistance_ohm_m2: [0.0, 0.0],
        degradation: DegradationParams::default(),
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
    u.degradation = degradation(&user)?;
    Ok(u)
}

/// The side reactions' laws and numbers in `User-defined`, each checked as it is read.
fn degradation(user: &Obj) -> Result<DegradationParams, ParamError> {
    let mut d = DegradationParams::default();
    if let Some(law) = named(user, USER_DEGRADATION_LAWS[0], SeiLaw::NAMES)? {
        d.sei = law;
    }
    if let Some(law) = named(user, USER_DEGRADATION_LAWS[1], PlatingLaw::NAMES)? {
        d.plating = law;
    }
    if let Some(site) = named(user, USER_DEGRADATION_LAWS[2], PlatingSite::NAMES)? {
        d.plating_site = site;
    }
    for (_, key, slot) in d.named_numbers() {
        if let Some(v) = user.opt_number(key)? {
            *slot = v;
        }
    }
    // The model's own ranges, named by the file's key.
    d.validate().map_err(|(field, reason)| {
        let mut probe = DegradationParams::default();
        let key = probe
            .named_numbers()
            .into_iter()
            .find(|(name, _, _)| *name == field)
            .map_or(field.clone(), |(_, key, _)| key.to_string());
        invalid(&user.at(&key), reason)
    })?;
    Ok(d)
}

/// The value `user[key]` names among `all`, if the key is there.
fn named<T: Copy>(
    user: &Obj,
    key: &str,
    all: &[(T, &'static str)],
) -> Result<Option<T>, ParamError> {
    let Some(name) = user.opt_string(key)? else {
        return Ok(None);
    };
    match all.iter().find(|(_, n)| *n == name) {
        Some((value, _)) => Ok(Some(*value)),
        None => Err(invalid(
            &user.at(key),
            format!(
                "`{name}` is not one of {}",
                all.iter().map(|(_, n)| *n).collect::<Vec<_>>().join(", ")
            ),
        )),
    }
}

/// Refuses a key that is not battery-sim's, with the hints of [`Obj::keys`] for one that
/// looks like battery-sim's.
fn refuse_foreign_keys(user: &Obj) -> Result<(), ParamError> {
    let keys = user_keys();
    for key in user.map.keys() {
        if keys.contains(&key.as_str()) {
            continue;
        }
        if key.starts_with("battery-sim: ") {
            user.keys(&keys, &|_| None)?;
        }
        return Err(invalid(
            &user.at(key),
            format!(
                "a user-defined field battery-sim cannot use: it reads only its own ({}); \
                 PyBaMM reads User-defined keys as names of its own parameters",
                keys[1..]
                    .iter()
                    .map(|k| format!("`{k}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    Ok(())
}
