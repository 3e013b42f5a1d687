//! Cells that age in a pack: the lithium each step takes, the measurements of a cell's
//! age, and the plant's own cycle between episodes (rest, discharge, rest).

use super::{Measurements, Pack};
use crate::cycle::ARRIVED_SOC;
use battery_model::spmet::DegradationState;
use battery_model::{cancel::NEVER, params::FARADAY_C_MOL};

/// A h per mol of lithium.
const AH_PER_MOL: f64 = FARADAY_C_MOL / 3600.0;

impl Pack {
    /// Whether the model has side reactions, so that cells age.
    pub(super) fn ages(&self) -> bool {
        self.config.model.params().degradation.is_on()
    }

    /// Cell `i`'s degradation read off its state now.
    fn degradation_now(&self, i: usize) -> Option<DegradationState> {
        self.config
            .model
            .degradation_state(self.batch.state(i), &self.batch.configs()[i])
    }

    /// Books each cell's age after a step: its degradation, the lithium lost since the last
    /// booking as the step's loss (net, and for good), and its capacity now.
    pub(super) fn book_age(&mut self) {
        if !self.ages() {
            return;
        }
        for i in 0..self.len() {
            let now = self.degradation_now(i);
            let lost_mol = |d: Option<DegradationState>| d.map_or(0.0, |d| d.lithium_lost_mol());
            let for_good_mol =
                |d: Option<DegradationState>| d.map_or(0.0, |d| d.lithium_lost_for_good_mol());
            self.step_lost_mol[i] = lost_mol(now) - lost_mol(self.age[i]);
            self.step_lost_for_good_mol[i] = for_good_mol(now) - for_good_mol(self.age[i]);
            self.age[i] = now;
            self.measure_capacity(i);
        }
    }

    /// Starts the books of `cells` afresh after a reset: no loss in this step.
    pub(super) fn rebook(&mut self, cells: std::ops::Range<usize>) {
        if !self.ages() {
            return;
        }
        for i in cells {
            self.age[i] = self.degradation_now(i);
            self.step_lost_mol[i] = 0.0;
            self.step_lost_for_good_mol[i] = 0.0;
            self.measure_capacity(i);
        }
    }

    /// Cell `i`'s capacity between the cut-off and the voltage limit, searched from where
    /// its window lay at the last booking (the capacity moves little in a step).
    fn measure_capacity(&mut self, i: usize) {
        let c = self.config.model.ocv_capacity(
            self.batch.state(i),
            &self.batch.configs()[i].ageing,
            (self.config.life.cutoff_voltage_v, self.config.max_voltage_v),
            self.capacity[i].map(|c| c.window),
        );
        self.capacity[i] = Some(c);
    }

    /// The lithium unit `u`'s cells lost for good in the last step, A h: what the reward
    /// prices. Plated lithium is left out until it dies: on this cell a step at 1.8C plates
    /// about 5 mA h that mostly strips back, ten times the lithium a whole cycle loses for
    /// good, and a price on it taught DDPG to stop charging (docs/lifetime.md).
    pub(super) fn unit_step_loss_ah(&self, u: usize) -> f64 {
        self.cells_of(u)
            .map(|i| self.step_lost_for_good_mol[i] * AH_PER_MOL)
            .sum()
    }

    /// Appends cell `i`'s age to `m`, as last booked: its capacity, the lithium its last step
    /// took and all it has lost, and where that went.
    pub(super) fn measure_age(&self, i: usize, m: &mut Measurements) {
        let Some(d) = self.age[i] else {
            return;
        };
        m.capacity_ah
            .push(self.capacity[i].map_or(f64::NAN, |c| c.capacity_ah));
        m.lithium_lost_step_ah
            .push(self.step_lost_mol[i] * AH_PER_MOL);
        m.lithium_lost_ah.push(d.lithium_lost_mol() * AH_PER_MOL);
        m.sei_lithium_ah.push(d.sei_lithium_mol * AH_PER_MOL);
        m.plated_lithium_ah.push(d.plated_lithium_mol * AH_PER_MOL);
        m.dead_lithium_ah.push(d.dead_lithium_mol * AH_PER_MOL);
        m.film_resistance_ohm_m2.push(d.film_resistance_ohm_m2);
    }

    /// Brings `units` to their next episode's start by the plant's own cycle: a rest, a
    /// discharge at the pack's cycling current to each unit's start SOC (`start_soc`, the
    /// mean of its cells') or until a cell reaches the cut-off voltage, a rest. The units
    /// move together, the others stay where they are; a cell that faults stays faulted and
    /// its unit reports the fault on its next step.
    pub(super) fn cycle_units(&mut self, units: &[usize], start_soc: &[f64]) {
        let n = self.len();
        let life = self.config.life;
        let mut moving = vec![false; n];
        for &u in units {
            self.cells_of(u).for_each(|i| moving[i] = true);
        }
        let rest = |pack: &mut Self, moving: &[bool]| {
            if life.rest_s > 0.0 {
                pack.batch
                    .step_where(&vec![0.0; n], life.rest_s, Some(moving), &NEVER);
            }
        };
        rest(self, &moving);
        let dt = self.config.control_step_s;
        let window_as = self.config.model.params().anode_window_capacity_ah() * 3600.0;
        let mut discharging: Vec<bool> = units.iter().map(|_| true).collect();
        // A discharge of the whole window at the smallest current the cycle allows, and
        // then some: a bound, never reached by a cell that discharges at all.
        let max_steps = (2.0 * window_as / life.discharge_current_a / dt).ceil() as usize + 1;
        for _ in 0..max_steps {
            let mut currents = vec![0.0; n];
            let mut active = vec![false; n];
            for (k, &u) in units.iter().enumerate() {
                let cells = self.cells_of(u);
                let outs = &self.batch.outputs()[cells.clone()];
                let soc = outs.iter().map(|o| o.soc).sum::<f64>() / cells.len() as f64;
                let faulted = self.batch.faults()[cells.clone()]
                    .iter()
                    .any(Option::is_some);
                let at_cutoff = outs.iter().any(|o| o.voltage_v <= life.cutoff_voltage_v);
                let to_go = soc - start_soc[k];
                if faulted || at_cutoff || to_go <= ARRIVED_SOC {
                    discharging[k] = false;
                }
                if discharging[k] {
                    // The last step carries just the current that lands on the start.
                    let current_a = life.discharge_current_a.min(to_go * window_as / dt);
                    for i in cells {
                        currents[i] = -current_a;
                        active[i] = true;
                    }
                }
            }
            if !discharging.iter().any(|&d| d) {
                break;
            }
            self.batch.step_where(&currents, dt, Some(&active), &NEVER);
        }
        rest(self, &moving);
    }
}
