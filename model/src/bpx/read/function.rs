//! A function field read and compiled: a number, a table `{"x": [...], "y": [...]}` or an
//! expression string.

use super::json::{kind, missing, number_items, number_value, Obj};
use crate::bpx::expr::Expression;
use crate::bpx::functions::{
    table_from_points, tabulate_expression, Domain, Quantity, MAX_TABLE_POINTS,
};
use crate::bpx::invalid;
use crate::correlations::{ElectrolyteProperty, StoichiometryFunction, Table};
use crate::params::ParamError;
use serde_json::Value;

/// A function value read and compiled: a constant, or a table (from the file's table or
/// its expression).
pub(super) enum Function {
    Constant(f64),
    Table(Table),
}

impl Function {
    /// The function as a function of stoichiometry.
    pub fn of_stoichiometry(self) -> StoichiometryFunction {
        match self {
            Function::Constant(c) => StoichiometryFunction::Constant(c),
            Function::Table(t) => StoichiometryFunction::Table(t),
        }
    }

    /// The function as an electrolyte property.
    pub fn electrolyte_property(self) -> ElectrolyteProperty {
        match self {
            Function::Constant(c) => ElectrolyteProperty::Constant(c),
            Function::Table(t) => ElectrolyteProperty::Table(t),
        }
    }
}

/// The function at `key` of `obj`, if any.
pub(super) fn function(
    obj: &Obj,
    key: &str,
    quantity: Quantity,
    domain: Domain,
) -> Result<Option<Function>, ParamError> {
    let field = obj.at(key);
    let Some(v) = obj.get(key) else {
        return Ok(None);
    };
    function_value(v, &field, quantity, domain).map(Some)
}

/// The function at `key` of `obj`, which must be there.
pub(super) fn required_function(
    obj: &Obj,
    key: &str,
    quantity: Quantity,
    domain: Domain,
) -> Result<Function, ParamError> {
    function(obj, key, quantity, domain)?.ok_or_else(|| missing(&obj.at(key)))
}

/// A JSON value read as a function of `domain`, checked as `quantity`.
pub(super) fn function_value(
    v: &Value,
    field: &str,
    quantity: Quantity,
    domain: Domain,
) -> Result<Function, ParamError> {
    match v {
        Value::Number(_) => {
            let c = number_value(v, field)?;
            if quantity == Quantity::Positive && c <= 0.0 {
                return Err(invalid(field, format!("must be > 0, got {c}")));
            }
            Ok(Function::Constant(c))
        }
        Value::String(s) => {
            let expr = Expression::parse(s).map_err(|e| {
                invalid(field, format!("expression `{}`: {e}", crate::quote::quote(s)))
            })?;
            let (table, _) = tabulate_expression(&expr, quantity, domain).map_err(|e| {
                invalid(field, format!("expression `{}` {e}", crate::quote::quote(s)))
            })?;
            Ok(Function::Table(table))
        }
        Value::Object(map) => {
            let obj = Obj {
                path: field.to_string(),
                map,
            };
            obj.keys(&["x", "y"], &|_| None)?;
            let (x, y) = (column(&obj, "x")?, column(&obj, "y")?);
            let table = table_from_points(x, y, quantity, domain).map_err(|e| invalid(field, e))?;
            Ok(Function::Table(table))
        }
        other => Err(invalid(
            field,
            format!(
                "expected a number, an expression string or a table {{\"x\": [...], \"y\": [...]}}, got {}",
                kind(other)
            ),
        )),
    }
}

/// One column of a table: an array of at most [`MAX_TABLE_POINTS`] numbers.
fn column(obj: &Obj, key: &str) -> Result<Vec<f64>, ParamError> {
    match obj.get(key) {
        None => Err(missing(&obj.at(key))),
        Some(Value::Array(items)) => {
            if items.len() > MAX_TABLE_POINTS {
                return Err(invalid(
                    &obj.at(key),
                    format!(
                        "has {} points; at most {MAX_TABLE_POINTS} are accepted",
                        items.len()
                    ),
                ));
            }
            number_items(items, &obj.at(key))
        }
        Some(other) => Err(invalid(
            &obj.at(key),
            format!("expected an array of numbers, got {}", kind(other)),
        )),
    }
}

/// A constant OCP as the model's table: the same value at both ends of [0, 1].
pub(super) fn constant_table(u: f64) -> Table {
    Table::uniform(0.0, 1.0, vec![u, u])
        .expect("two points over [0, 1] make a table")
        .extrapolated()
}
