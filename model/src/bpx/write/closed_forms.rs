//! The built-in closed forms as BPX expressions. The constants are those of
//! `correlations.rs`; a test checks each expression against the correlation it writes.

use crate::correlations::ElectrolyteProperty;

const GRAPHITE_A: [f64; 7] = [1.237e12, 427.5, 0.03499, 0.05214, 0.04712, 0.08932, 0.02026];
const GRAPHITE_B: [f64; 7] = [-0.3552, -0.3951, 0.134, 0.1475, 0.2752, 0.6794, 0.4694];
const GRAPHITE_C: [f64; 7] = [0.07266, 0.1663, 0.04924, 0.07708, 0.1939, 1.713, 0.07461];

/// A number in an expression: Python reads it back to the same float.
fn lit(v: f64) -> String {
    let a = v.abs();
    let s = if a == 0.0 || (1e-4..1e6).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    };
    if v < 0.0 {
        format!("({s})")
    } else {
        s
    }
}

/// `graphite-lgc`: sum of a exp(-((x - b) / c)^2), exactly.
pub(super) fn graphite_lgc_expression() -> String {
    (0..7)
        .map(|i| {
            let b = GRAPHITE_B[i];
            let shift = if b < 0.0 {
                format!("x + {}", lit(-b))
            } else {
                format!("x - {}", lit(b))
            };
            format!(
                "{} * exp(-(({shift}) / {}) ** 2)",
                lit(GRAPHITE_A[i]),
                lit(GRAPHITE_C[i])
            )
        })
        .collect::<Vec<_>>()
        .join(" + ")
}

/// An electrolyte property's closed form at the reference temperature `t_ref` (x in
/// mol/m^3), and whether that loses a temperature dependence.
pub(super) fn electrolyte_expression(
    prop: &ElectrolyteProperty,
    t_ref: f64,
    t_plus: f64,
) -> Option<(String, bool)> {
    let c = "(x / 1000)";
    match prop {
        ElectrolyteProperty::DiffusivityValoenReimers => Some((
            format!(
                "10 ** ({c} * 1.0369 - 2.4887 - ({c} * 407.9648 + 822.3727) / ({} - ({c} * 2.8023 + 0.0094)) - 4)",
                lit(t_ref)
            ),
            true,
        )),
        ElectrolyteProperty::ConductivityLgcFit => Some((
            format!("0.918 * {c} ** 2 * exp(-0.091 * ({c} - 1) ** 2 - 0.682 * ({c} - 1))"),
            false,
        )),
        ElectrolyteProperty::ThermodynamicFactorValoenReimers => Some((
            format!(
                "(0.601 - 0.24 * {c} ** 0.5 + 0.982 * {c} ** 1.5) / (1 - {})",
                lit(t_plus)
            ),
            true,
        )),
        ElectrolyteProperty::Table(_) | ElectrolyteProperty::Constant(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bpx::expr::Expression;
    use crate::correlations::Ocp;

    #[test]
    fn closed_forms_match_the_correlations() {
        let g = Expression::parse(&graphite_lgc_expression()).unwrap();
        for i in 0..=200 {
            let x = i as f64 / 200.0;
            let (a, b) = (g.eval(x), Ocp::GraphiteLgc.potential_v(x));
            assert!((a - b).abs() <= 1e-13 * b.abs().max(1.0), "{x}: {a} vs {b}");
        }
        let (t_ref, tp) = (298.15, 0.45);
        for prop in [
            ElectrolyteProperty::DiffusivityValoenReimers,
            ElectrolyteProperty::ConductivityLgcFit,
            ElectrolyteProperty::ThermodynamicFactorValoenReimers,
        ] {
            let (s, _) = electrolyte_expression(&prop, t_ref, tp).unwrap();
            let e = Expression::parse(&s).unwrap();
            for i in 0..=160 {
                let c = i as f64 * 50.0;
                let (a, b) = (e.eval(c), prop.eval(c, t_ref, tp, t_ref));
                assert!(
                    (a - b).abs() <= 1e-12 * b.abs().max(1e-300),
                    "{prop:?} at {c}: {a} vs {b}"
                );
            }
        }
    }
}
