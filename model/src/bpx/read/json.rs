//! The file's JSON objects, with their dotted paths, and the checks of single numbers.

use crate::bpx::invalid;
use crate::params::ParamError;
use serde_json::{Map, Value};

/// One JSON object of the file and its dotted path.
#[derive(Clone)]
pub(super) struct Obj<'a> {
    pub path: String,
    pub map: &'a Map<String, Value>,
}

impl<'a> Obj<'a> {
    /// The dotted path of `key` in this object.
    pub fn at(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{}", self.path, key)
        }
    }

    /// Refuses any key not in `allowed`, with a hint when it differs only in its unit or
    /// case, or when `moved` knows it from the other layout.
    pub fn keys(
        &self,
        allowed: &[&str],
        moved: &dyn Fn(&str) -> Option<String>,
    ) -> Result<(), ParamError> {
        for key in self.map.keys() {
            if allowed.contains(&key.as_str()) {
                continue;
            }
            let field = self.at(key);
            let shown = crate::quote::quote(key);
            if let Some(reason) = moved(key) {
                return Err(invalid(
                    &field,
                    format!("unknown field `{shown}`: {reason}"),
                ));
            }
            let base = |k: &str| k.split(" [").next().unwrap_or(k).trim().to_string();
            let reason = if let Some(e) = allowed.iter().find(|a| base(a) == base(key)) {
                format!(
                    "unknown field `{shown}`; expected `{e}` (BPX writes the unit into the key)"
                )
            } else if let Some(e) = allowed.iter().find(|a| a.eq_ignore_ascii_case(key)) {
                format!("unknown field `{shown}`; expected `{e}` (keys are case-sensitive)")
            } else {
                let list = allowed
                    .iter()
                    .map(|a| format!("`{a}`"))
                    .collect::<Vec<_>>()
                    .join(", ");
                format!("unknown field `{shown}`; BPX allows here: {list}")
            };
            return Err(invalid(&field, reason));
        }
        Ok(())
    }

    /// The value at `key`; an absent key and `null` are both `None`.
    pub fn get(&self, key: &str) -> Option<&'a Value> {
        self.map.get(key).filter(|v| !v.is_null())
    }

    /// The number at `key`, if any.
    pub fn opt_number(&self, key: &str) -> Result<Option<f64>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => number_value(v, &self.at(key)).map(Some),
        }
    }

    /// The number at `key`, which must be there.
    pub fn number(&self, key: &str) -> Result<f64, ParamError> {
        self.opt_number(key)?.ok_or_else(|| missing(&self.at(key)))
    }

    /// The number at `key`, which must be there and be > 0.
    pub fn positive(&self, key: &str) -> Result<f64, ParamError> {
        positive(&self.at(key), self.number(key)?)
    }

    /// The number at `key`, which must be there and lie strictly between 0 and 1.
    pub fn fraction(&self, key: &str) -> Result<f64, ParamError> {
        fraction(&self.at(key), self.number(key)?)
    }

    /// The object at `key`, if any.
    pub fn opt_object(&self, key: &str) -> Result<Option<Obj<'a>>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::Object(map)) => Ok(Some(Obj {
                path: self.at(key),
                map,
            })),
            Some(other) => Err(invalid(
                &self.at(key),
                format!("expected an object, got {}", kind(other)),
            )),
        }
    }

    /// The object at `key`, which must be there.
    pub fn object(&self, key: &str) -> Result<Obj<'a>, ParamError> {
        self.opt_object(key)?.ok_or_else(|| missing(&self.at(key)))
    }

    /// The string at `key`, if any.
    pub fn opt_string(&self, key: &str) -> Result<Option<&'a str>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::String(s)) => Ok(Some(s)),
            Some(other) => Err(invalid(
                &self.at(key),
                format!("expected a string, got {}", kind(other)),
            )),
        }
    }
}

/// The error of a field that is not there.
pub(super) fn missing(field: &str) -> ParamError {
    invalid(field, "missing field")
}

/// What a JSON value is, for an error message.
pub(super) fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// A JSON value that must be a finite number.
pub(super) fn number_value(v: &Value, field: &str) -> Result<f64, ParamError> {
    match v.as_f64() {
        Some(x) if v.is_number() && x.is_finite() => Ok(x),
        Some(x) if v.is_number() => Err(invalid(field, format!("is not a finite number: {x}"))),
        _ => Err(invalid(
            field,
            format!("expected a number, got {}", kind(v)),
        )),
    }
}

/// Checks that every item of a JSON array is a finite number, naming it by its index.
pub(super) fn number_items(items: &[Value], field: &str) -> Result<Vec<f64>, ParamError> {
    items
        .iter()
        .enumerate()
        .map(|(i, item)| number_value(item, &format!("{field}[{i}]")))
        .collect()
}

/// A number that must be > 0.
pub(super) fn positive(field: &str, v: f64) -> Result<f64, ParamError> {
    if v > 0.0 {
        Ok(v)
    } else {
        Err(invalid(field, format!("must be > 0, got {v}")))
    }
}

/// A number that must be >= 0.
pub(super) fn non_negative(field: &str, v: f64) -> Result<f64, ParamError> {
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(invalid(field, format!("must be >= 0, got {v}")))
    }
}

/// A number that must lie strictly between 0 and 1.
pub(super) fn fraction(field: &str, v: f64) -> Result<f64, ParamError> {
    if v > 0.0 && v < 1.0 {
        Ok(v)
    } else {
        Err(invalid(
            field,
            format!("must lie strictly between 0 and 1, got {v}"),
        ))
    }
}

/// A temperature: within the model's range (a value in °C would be far below it).
pub(super) fn kelvin(field: &str, v: f64) -> Result<f64, ParamError> {
    let (lo, hi) = crate::spmet::TEMP_RANGE_K;
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(invalid(
            field,
            format!("must lie in the model's range [{lo}, {hi}] K, got {v}"),
        ))
    }
}

/// An activation energy: optional (0 when absent) and, for the model, not negative.
pub(super) fn activation(obj: &Obj, key: &str) -> Result<f64, ParamError> {
    let v = obj.opt_number(key)?.unwrap_or(0.0);
    non_negative(&obj.at(key), v)
}
