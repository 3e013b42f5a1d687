//! The state a file starts the cell in: the initial conditions, the thermal environment and
//! the degradation state, in `State` (1.x) or in `Cell` and `Electrolyte` (0.x).

use super::json::{kelvin, kind, missing, non_negative, number_value, positive, Obj};
use super::layout::Layout;
use crate::bpx::{invalid, BpxConditions};
use crate::params::ParamError;
use serde_json::Value;

/// The initial electrolyte concentration when a file gives none, mol/m^3 (PyBaMM's default).
pub const DEFAULT_INITIAL_CONCENTRATION_MOL_M3: f64 = 1000.0;

/// The state read: the conditions, and the values the set takes, with their fields.
pub(super) struct State {
    pub conditions: BpxConditions,
    initial_concentration: Option<(f64, String)>,
    /// The heat transfer coefficient, W/m^2/K, and its field.
    pub heat_transfer: Option<(f64, String)>,
}

impl State {
    /// The initial electrolyte concentration c_e0, mol/m^3: the file's, else the default.
    pub fn initial_concentration_mol_m3(&self) -> Result<f64, ParamError> {
        match &self.initial_concentration {
            Some((c, field)) => positive(field, *c),
            None => Ok(DEFAULT_INITIAL_CONCENTRATION_MOL_M3),
        }
    }
}

/// Reads and checks the state: from `cell` and `electrolyte` (0.x) or `State` (1.x).
pub(super) fn state(
    top: &Obj,
    cell: &Obj,
    electrolyte: &Obj,
    layout: Layout,
    conditions: BpxConditions,
    notes: &mut Vec<String>,
) -> Result<State, ParamError> {
    let mut s = State {
        conditions,
        initial_concentration: None,
        heat_transfer: None,
    };
    match layout {
        Layout::V0 => v0_state(cell, electrolyte, &mut s, notes)?,
        Layout::V1 => {
            if let Some(state) = top.opt_object("State")? {
                state.keys(
                    &["Initial conditions", "Thermal environment", "Degradation"],
                    &|_| None,
                )?;
                if let Some(ic) = state.opt_object("Initial conditions")? {
                    initial_conditions(&ic, &mut s)?;
                }
                if let Some(te) = state.opt_object("Thermal environment")? {
                    thermal_environment(&te, &mut s)?;
                }
                if let Some(d) = state.opt_object("Degradation")? {
                    degradation(&d)?;
                }
            }
        }
    }
    Ok(s)
}

/// The 0.x state: temperatures in `Cell`, the initial concentration in `Electrolyte`.
fn v0_state(
    cell: &Obj,
    electrolyte: &Obj,
    s: &mut State,
    notes: &mut Vec<String>,
) -> Result<(), ParamError> {
    for (key, slot) in [
        ("Ambient temperature [K]", &mut s.conditions.ambient_temp_k),
        ("Initial temperature [K]", &mut s.conditions.initial_temp_k),
    ] {
        if let Some(t) = cell.opt_number(key)? {
            *slot = Some(kelvin(&cell.at(key), t)?);
        }
    }
    if let Some(k) = cell.opt_number("Thermal conductivity [W.m-1.K-1]")? {
        positive(&cell.at("Thermal conductivity [W.m-1.K-1]"), k)?;
        notes.push(
            "Cell.Thermal conductivity [W.m-1.K-1] is not used: the model is lumped \
             (BPX 1.x dropped the field)"
                .into(),
        );
    }
    let key = "Initial concentration [mol.m-3]";
    if let Some(c) = electrolyte.opt_number(key)? {
        s.initial_concentration = Some((c, electrolyte.at(key)));
    }
    Ok(())
}

/// `State.Initial conditions`: SOC, temperature, concentration, and no hysteresis state.
fn initial_conditions(ic: &Obj, s: &mut State) -> Result<(), ParamError> {
    let hysteresis = [
        "Initial hysteresis state: Positive electrode",
        "Initial hysteresis state: Negative electrode",
    ];
    let mut keys = vec![
        "Initial state-of-charge",
        "Initial temperature [K]",
        "Initial electrolyte concentration [mol.m-3]",
    ];
    keys.extend(hysteresis);
    ic.keys(&keys, &|_| None)?;
    if let Some(soc) = ic.opt_number("Initial state-of-charge")? {
        if !(0.0..=1.0).contains(&soc) {
            return Err(invalid(
                &ic.at("Initial state-of-charge"),
                format!("must lie in [0, 1], got {soc}"),
            ));
        }
        s.conditions.initial_soc = Some(soc);
    }
    if let Some(t) = ic.opt_number("Initial temperature [K]")? {
        s.conditions.initial_temp_k = Some(kelvin(&ic.at("Initial temperature [K]"), t)?);
    }
    let key = "Initial electrolyte concentration [mol.m-3]";
    if let Some(c) = ic.opt_number(key)? {
        s.initial_concentration = Some((c, ic.at(key)));
    }
    for key in hysteresis {
        if let Some(v) = ic.get(key) {
            state_number(ic, key, v)?;
            if !is_zero_state(v) {
                return Err(invalid(
                    &ic.at(key),
                    "battery-sim has no OCP hysteresis: only 0 is accepted",
                ));
            }
        }
    }
    Ok(())
}

/// `State.Thermal environment`: the ambient temperature and the heat transfer coefficient.
fn thermal_environment(te: &Obj, s: &mut State) -> Result<(), ParamError> {
    te.keys(
        &[
            "Ambient temperature [K]",
            "Heat transfer coefficient [W.m-2.K-1]",
        ],
        &|_| None,
    )?;
    if let Some(t) = te.opt_number("Ambient temperature [K]")? {
        s.conditions.ambient_temp_k = Some(kelvin(&te.at("Ambient temperature [K]"), t)?);
    }
    let key = "Heat transfer coefficient [W.m-2.K-1]";
    if let Some(h) = te.opt_number(key)? {
        s.heat_transfer = Some((non_negative(&te.at(key), h)?, te.at(key)));
    }
    Ok(())
}

/// `State.Degradation`: every state must be there, and 0.
fn degradation(d: &Obj) -> Result<(), ParamError> {
    let keys = ["LLI", "LAM: Positive electrode", "LAM: Negative electrode"];
    d.keys(&keys, &|_| None)?;
    for key in keys {
        let v = d.get(key).ok_or_else(|| missing(&d.at(key)))?;
        state_number(d, key, v)?;
        if !is_zero_state(v) {
            return Err(invalid(
                &d.at(key),
                "a degradation state is not part of a battery-sim parameter \
                 set (give the cell's ageing separately): only 0 is accepted",
            ));
        }
    }
    Ok(())
}

/// Whether a hysteresis or degradation state is "none": 0, or 0 for every material.
fn is_zero_state(v: &Value) -> bool {
    match v {
        Value::Number(n) => n.as_f64() == Some(0.0),
        Value::Object(m) => m.values().all(|v| v.as_f64() == Some(0.0)),
        _ => false,
    }
}

/// A state value: a number, or an object of numbers (one per material).
fn state_number(obj: &Obj, key: &str, v: &Value) -> Result<(), ParamError> {
    match v {
        Value::Number(_) => number_value(v, &obj.at(key)).map(|_| ()),
        Value::Object(m) => m
            .iter()
            .try_for_each(|(k, v)| number_value(v, &format!("{}.{}", obj.at(key), k)).map(|_| ())),
        other => Err(invalid(
            &obj.at(key),
            format!(
                "expected a number or an object of numbers, got {}",
                kind(other)
            ),
        )),
    }
}
