//! Functions as BPX values: numbers, tables `{"x": [...], "y": [...]}`, and the built-in
//! closed forms as expressions or tables.

use super::closed_forms::{electrolyte_expression, graphite_lgc_expression};
use super::numbers::num;
use super::Writer;
use crate::bpx::functions::{tabulate, Domain, Quantity};
use crate::bpx::invalid;
use crate::correlations::{ElectrolyteProperty, Ocp, StoichiometryFunction, Table};
use crate::params::ParamError;
use serde_json::{Map, Value};

/// A table as BPX's `{"x": [...], "y": [...]}`. A table the model holds constant beyond its
/// ends gets one more point at each end with the end value, a span away: BPX extends the
/// end intervals linearly, and a flat interval extends flat, so the function is the same
/// everywhere.
fn table_value(t: &Table, field: &str) -> Result<Value, ParamError> {
    let (mut x, mut y) = (t.x().to_vec(), t.y().to_vec());
    if !t.extrapolates() {
        let n = x.len();
        let span = x[n - 1] - x[0];
        x.insert(0, x[0] - span);
        y.insert(0, y[0]);
        x.push(x[n] + span);
        y.push(y[n]);
    }
    let column = |v: &[f64]| -> Result<Value, ParamError> {
        v.iter()
            .map(|&a| num(a, field))
            .collect::<Result<Vec<_>, _>>()
            .map(Value::Array)
    };
    let mut m = Map::new();
    m.insert("x".into(), column(&x)?);
    m.insert("y".into(), column(&y)?);
    Ok(Value::Object(m))
}

/// A function of stoichiometry as a number or a table.
pub(super) fn stoichiometry_function_value(
    f: &StoichiometryFunction,
    field: &str,
) -> Result<Value, ParamError> {
    match f {
        StoichiometryFunction::Constant(c) => num(*c, field),
        StoichiometryFunction::Table(t) => table_value(t, field),
    }
}

impl Writer<'_> {
    /// The OCP of electrode `side` (the model's name, e.g. `anode`).
    pub(super) fn ocp(&mut self, side: &str, ocp: &Ocp) -> Result<Value, ParamError> {
        let field = format!("{side}.ocp");
        match ocp {
            Ocp::GraphiteLgc => {
                self.warn(format!(
                    "{side} OCP graphite-lgc: written as its exact expression (a sum of seven Gaussians)"
                ));
                Ok(Value::String(graphite_lgc_expression()))
            }
            Ocp::NmcLgc => {
                let mut f = |x: f64| Ocp::NmcLgc.potential_v(x);
                let (table, n) = tabulate(&mut f, 30, Quantity::Ocp, Domain::Stoichiometry)
                    .map_err(|e| invalid(&field, e))?;
                self.warn(format!(
                    "{side} OCP nmc-lgc: BPX has no sin or cos, so its Fourier series is written as \
                     a table of {n} points over [0, 1], within 1e-5 V + 1e-5 |U| of the series \
                     between points"
                ));
                table_value(&table, &field)
            }
            Ocp::Table(t) => table_value(t, &field),
        }
    }

    /// An electrolyte property (`what`, e.g. `diffusivity`) as an expression, number or table.
    pub(super) fn property(
        &mut self,
        what: &str,
        prop: &ElectrolyteProperty,
    ) -> Result<Value, ParamError> {
        let p = self.set;
        let field = format!("electrolyte.{what}");
        if let Some((expr, loses_temperature)) = electrolyte_expression(
            prop,
            p.cell.reference_temp_k,
            p.electrolyte.transference_number,
        ) {
            let name = match prop {
                ElectrolyteProperty::DiffusivityValoenReimers => "valoen-reimers",
                ElectrolyteProperty::ConductivityLgcFit => "lgc-fit",
                _ => "valoen-reimers",
            };
            if loses_temperature {
                self.warn(format!(
                    "electrolyte {what} {name}: its temperature dependence is not Arrhenius; \
                     written as its expression at the reference temperature {} K, so away from \
                     it the file holds the value at {} K (times any activation-energy factor)",
                    p.cell.reference_temp_k, p.cell.reference_temp_k
                ));
            } else {
                self.warn(format!(
                    "electrolyte {what} {name}: written as its exact expression"
                ));
            }
            return Ok(Value::String(expr));
        }
        match prop {
            ElectrolyteProperty::Constant(c) => num(*c, &field),
            ElectrolyteProperty::Table(t) => table_value(t, &field),
            _ => unreachable!("closed forms are written above"),
        }
    }
}
