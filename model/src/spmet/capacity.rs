//! A cell's capacity at a vanishing current: the charge between two open-circuit voltages
//! that the lithium it holds now allows, as side reactions take the inventory.

use super::Model;
use crate::ageing::Ageing;
use crate::constants::FARADAY_C_MOL;

/// Where a relaxed cell's OCV meets the two cut-offs: the anode's stoichiometry at each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapacityWindow {
    /// At the lower cut-off.
    pub theta_n_low: f64,
    /// At the upper cut-off.
    pub theta_n_high: f64,
    /// The OCV's slope at each, V per unit stoichiometry (0 where a cut-off lies beyond the
    /// anode's window): the next search's first step.
    pub slopes_v: [f64; 2],
}

/// Where the rising `f` crosses zero, and its slope there.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Crossing {
    at: f64,
    slope: f64,
}

/// A cell's capacity between two open-circuit voltages, and where its window lies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OcvCapacity {
    /// The charge between the cut-offs, A h.
    pub capacity_ah: f64,
    /// The anode's stoichiometries at the cut-offs: a start for the next search.
    pub window: CapacityWindow,
}

/// An OCV within this of a cut-off counts as on it, V: with the OCV's slope of 0.1-10 V per
/// unit stoichiometry, 1e-10 of the window or less (6e-9 A h on the built-in cell, 0.1 % of
/// the 6e-6 A h a minute at 1C takes).
const ON_CUT_OFF_V: f64 = 1e-11;

/// Secant steps tried from a guess before the bracketed search.
const SECANT_STEPS: usize = 4;

impl Model {
    /// The charge a relaxed cell holding `state`'s lithium takes between the open-circuit
    /// voltages `v_lo_v` and `v_hi_v` (the OCPs at their reference temperature), searched
    /// from `near` (the last window of the same cell) when given. The anode stays within the
    /// set's window (SOC 0 to 1), where its OCP fits hold: a cut-off beyond it ends there.
    pub fn ocv_capacity(
        &self,
        state: &[f64],
        ageing: &Ageing,
        (v_lo_v, v_hi_v): (f64, f64),
        near: Option<CapacityWindow>,
    ) -> OcvCapacity {
        let n_li = self.solid_lithium_mol(state, ageing);
        let (q_n, q_p) = self.solid_capacities_mol(ageing);
        let (anode, cathode) = (&self.params.anode.ocp, &self.params.cathode.ocp);
        let ocv =
            |th_n: f64| cathode.potential_v((n_li - q_n * th_n) / q_p) - anode.potential_v(th_n);
        // Where the cathode's stoichiometry also lies inside (0, 1).
        let (w0, w1) = (self.theta_n_at_soc(0.0), self.theta_n_at_soc(1.0));
        let lo = ((n_li - q_p) / q_n).max(w0.min(w1));
        let hi = (n_li / q_n).min(w0.max(w1));
        if !(lo.is_finite() && hi.is_finite()) || lo >= hi {
            let window = CapacityWindow {
                theta_n_low: lo,
                theta_n_high: lo,
                slopes_v: [0.0; 2],
            };
            return OcvCapacity {
                capacity_ah: 0.0,
                window,
            };
        }
        let guess = |k: usize| {
            near.map(|w| Crossing {
                at: [w.theta_n_low, w.theta_n_high][k],
                slope: w.slopes_v[k],
            })
        };
        let low = crossing(|x| ocv(x) - v_lo_v, lo, hi, guess(0));
        let high = crossing(|x| ocv(x) - v_hi_v, lo, hi, guess(1));
        let window = CapacityWindow {
            theta_n_low: low.at,
            theta_n_high: high.at,
            slopes_v: [low.slope, high.slope],
        };
        OcvCapacity {
            capacity_ah: q_n * (window.theta_n_high - window.theta_n_low) * FARADAY_C_MOL / 3600.0,
            window,
        }
    }
}

/// Where the rising `f` crosses zero within [lo, hi] (an end, slope 0, when it does not).
/// From a `guess` (the last crossing and its slope): one Newton step on the old slope, which
/// lands where the crossing moved little since; otherwise a bracket grown from the guess,
/// then the Illinois form of false position.
fn crossing(f: impl Fn(f64) -> f64, lo: f64, hi: f64, guess: Option<Crossing>) -> Crossing {
    let end = |at: f64| Crossing { at, slope: 0.0 };
    let (mut a, mut fa, mut b, mut fb);
    match guess.filter(|g| (lo..=hi).contains(&g.at)) {
        Some(Crossing { at: g, slope }) => {
            let fg = f(g);
            if fg.abs() < ON_CUT_OFF_V {
                return Crossing { at: g, slope };
            }
            // Secant steps from the guess on its old slope: a crossing that moved by a
            // step's fade settles in two or three.
            let (mut x0, mut f0, mut s) = (g, fg, slope);
            for _ in 0..SECANT_STEPS {
                if !(s > 0.0 && s.is_finite()) {
                    break;
                }
                let x = (x0 - f0 / s).clamp(lo, hi);
                let fx = f(x);
                if x != x0 {
                    s = (fx - f0) / (x - x0);
                }
                if fx.abs() < ON_CUT_OFF_V {
                    return Crossing { at: x, slope: s };
                }
                (x0, f0) = (x, fx);
            }
            // Steps of 1e-7 of the stoichiometry (a step's fade), sixteenfold each time.
            let mut reach = 1e-7;
            (a, fa, b, fb) = (g, fg, g, fg);
            loop {
                let x = if fg < 0.0 {
                    (g + reach).min(hi)
                } else {
                    (g - reach).max(lo)
                };
                let fx = f(x);
                if fg < 0.0 {
                    if fx >= 0.0 {
                        (b, fb) = (x, fx);
                        break;
                    }
                    if x >= hi {
                        return end(hi);
                    }
                    (a, fa) = (x, fx);
                } else {
                    if fx <= 0.0 {
                        (a, fa) = (x, fx);
                        break;
                    }
                    if x <= lo {
                        return end(lo);
                    }
                    (b, fb) = (x, fx);
                }
                reach *= 16.0;
            }
        }
        None => {
            (a, fa) = (lo, f(lo));
            if fa >= 0.0 {
                return end(lo);
            }
            (b, fb) = (hi, f(hi));
            if fb <= 0.0 {
                return end(hi);
            }
        }
    }
    // The slope of the bracket as it closes (the halved ends of Illinois aside).
    let (mut last_side, mut slope) = (0, (fb - fa) / (b - a));
    for _ in 0..200 {
        let x = (a * fb - b * fa) / (fb - fa);
        let x = if x > a && x < b { x } else { 0.5 * (a + b) };
        let fx = f(x);
        if fx.abs() < ON_CUT_OFF_V || b - a <= 1e-15 {
            return Crossing { at: x, slope };
        }
        // Illinois: halve the value at the end that stayed twice, so that end moves too.
        if fx < 0.0 {
            slope = (fb - fx) / (b - x);
            (a, fa) = (x, fx);
            if last_side == -1 {
                fb *= 0.5;
            }
            last_side = -1;
        } else {
            slope = (fx - fa) / (x - a);
            (b, fb) = (x, fx);
            if last_side == 1 {
                fa *= 0.5;
            }
            last_side = 1;
        }
    }
    Crossing {
        at: 0.5 * (a + b),
        slope,
    }
}
