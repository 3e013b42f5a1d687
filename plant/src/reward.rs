//! The reward of one step of a unit (a cell, or a string through its worst cells): the
//! paper's time, voltage and temperature terms, the plating term under a plating limit, and
//! the price of the lithium its cells lost when they age.

use crate::config::{plating_violation_v, PackConfig};
use crate::string::StringView;

/// The reward of a step that left a unit's worst cells at `v` and its SOC (as its
/// termination reads it) at `soc`, and took `lithium_lost_ah` from its cells (`None` when
/// they do not age), before any fault replaces it.
pub fn step_reward(
    cfg: &PackConfig,
    v: &StringView,
    soc: f64,
    lithium_lost_ah: Option<f64>,
) -> f64 {
    let w = cfg.reward;
    let mut reward = w.voltage_weight_per_v * (v.max_voltage_v - cfg.max_voltage_v).max(0.0)
        + w.temp_weight_per_k * (v.max_temp_k - cfg.max_temp_k).max(0.0);
    // Only with a limit, so that rewards without one stay bit-identical (-0.0 + 0.0).
    if cfg.min_plating_overpotential_v.is_some() {
        reward += w.plating_weight_per_v
            * plating_violation_v(
                cfg.min_plating_overpotential_v,
                v.min_plating_overpotential_v,
            );
    }
    if soc < cfg.soc_target {
        reward += w.step_reward;
    }
    // Only when cells age, so that rewards without side reactions stay bit-identical.
    if let Some(lost_ah) = lithium_lost_ah {
        reward += w.lithium_loss_weight_per_ah * lost_ah;
    }
    reward
}
