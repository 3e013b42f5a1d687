//! The `Validation` section: checked for shape and kept for export, not used.

use super::json::{kind, missing, number_items, Obj};
use crate::bpx::invalid;
use crate::params::ParamError;
use serde_json::Value;

/// Checks that every experiment of `Validation` has its columns, each an array of numbers.
pub(super) fn validation(top: &Obj) -> Result<(), ParamError> {
    let Some(validation) = top.opt_object("Validation")? else {
        return Ok(());
    };
    for name in validation.map.keys() {
        let experiment = validation.object(name)?;
        let keys = ["Time [s]", "Current [A]", "Voltage [V]", "Temperature [K]"];
        experiment.keys(&keys, &|_| None)?;
        for key in keys {
            match experiment.get(key) {
                None if key == "Temperature [K]" => {}
                None => return Err(missing(&experiment.at(key))),
                Some(Value::Array(items)) => {
                    number_items(items, &experiment.at(key))?;
                }
                Some(other) => {
                    return Err(invalid(
                        &experiment.at(key),
                        format!("expected an array of numbers, got {}", kind(other)),
                    ))
                }
            }
        }
    }
    Ok(())
}
