//! A charger that stops on the SOC target: a unit's last charging step carries just the
//! current that lands it there, and counts by the share of the current it would otherwise
//! have carried.

use super::Pack;
use crate::string::{StringTermination, StringView};

/// How far past the SOC target a landing step aims: the side reactions take a little of the
/// anode's lithium in the step (3e-7 of the window at 1C in 10 s), and the unit should end
/// the charge at the target (which terminates it), not short of it.
const AIM_PAST_SOC: f64 = 1e-6;

impl Pack {
    /// Which SOC of a unit its episode compares with the target (a string's as its
    /// termination says; a cell's own).
    pub(super) fn termination(&self) -> StringTermination {
        self.config
            .strings
            .map_or_else(Default::default, |st| st.termination)
    }

    /// The SOC of unit `u` that its episode compares with the target.
    fn unit_soc(&self, u: usize) -> f64 {
        StringView::of(&self.batch.outputs()[self.cells_of(u)]).soc(self.termination())
    }

    /// Cuts each active unit's charging current (after any BMS limit) to the one that lands
    /// it on the SOC target within the step, if the pack lands there; returns each unit's
    /// seconds of the step that count toward its charge (0 for inactive units). SOC is
    /// coulomb counting in the anode, so every cell of a string moves by the same charge.
    pub(super) fn land_currents(&self, unit_currents: &mut [f64], active: &[bool]) -> Vec<f64> {
        let dt_s = self.config.control_step_s;
        let window_ah = self.config.model.params().anode_window_capacity_ah();
        (0..self.num_units())
            .map(|u| {
                if !active[u] {
                    return 0.0;
                }
                let asked_a = unit_currents[u];
                if !self.config.land_on_soc_target || asked_a <= 0.0 {
                    return dt_s;
                }
                let to_go = (self.config.soc_target + AIM_PAST_SOC - self.unit_soc(u)).max(0.0);
                let landing_a = to_go * window_ah * 3600.0 / dt_s;
                // A faulted cell's SOC may be NaN: its unit carries the asked current.
                if landing_a.is_nan() || landing_a >= asked_a {
                    return dt_s;
                }
                unit_currents[u] = landing_a;
                landing_a / asked_a * dt_s
            })
            .collect()
    }
}
