//! What a pack shows: each unit's observation (with its noise) and the cells' measurements.

use super::{Measurements, Pack};
use crate::config::{plating_violation_v, ObservationMode};
use crate::string::{StringObservation, StringView};
use battery_model::Outputs;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

impl Pack {
    /// Observations of `units`, row-major.
    pub fn observations(&mut self, units: &[usize]) -> Vec<f64> {
        let mut out = Vec::with_capacity(units.len() * self.config.observation_size());
        for &u in units {
            self.observe(u, &mut out);
        }
        out
    }

    fn observe(&mut self, u: usize, out: &mut Vec<f64>) {
        let cells = self.cells_of(u);
        match self.config.strings.map(|s| s.observation) {
            Some(StringObservation::Bms) => {
                let v = StringView::of(&self.batch.outputs()[cells.clone()]);
                let nz = self.config.noise;
                let rng = self.draws.noise(u);
                out.push(noisy(v.min_soc, nz.soc_std, rng));
                out.push(noisy(v.mean_soc, nz.soc_std, rng));
                out.push(noisy(v.max_voltage_v, nz.voltage_std_v, rng));
                out.push(noisy(v.max_temp_k, nz.temp_std_k, rng));
            }
            None | Some(StringObservation::EveryCell) => {
                for i in cells.clone() {
                    self.observe_cell(u, i, out);
                }
            }
        }
        if self.config.observe_ambient {
            let ambient_k = self.batch.configs()[cells.start].ambient_temp_k;
            out.push(noisy(
                ambient_k,
                self.config.noise.temp_std_k,
                self.draws.noise(u),
            ));
        }
        if self.config.observe_capacity {
            let lowest = cells
                .map(|i| self.capacity[i].map_or(f64::NAN, |c| c.capacity_ah))
                .fold(f64::INFINITY, f64::min);
            out.push(lowest);
        }
    }

    /// Appends the observation of cell `i` (of unit `u`).
    fn observe_cell(&mut self, u: usize, i: usize, out: &mut Vec<f64>) {
        let o = self.batch.outputs()[i];
        let nz = self.config.noise;
        let rng = self.draws.noise(u);
        match self.config.observation {
            ObservationMode::Reduced => {
                out.push(noisy(o.soc, nz.soc_std, rng));
                out.push(noisy(o.temp_k, nz.temp_std_k, rng));
            }
            ObservationMode::Outputs => {
                out.push(noisy(o.soc, nz.soc_std, rng));
                out.push(noisy(o.voltage_v, nz.voltage_std_v, rng));
                out.push(noisy(o.temp_k, nz.temp_std_k, rng));
            }
            ObservationMode::Full => {
                self.config
                    .model
                    .physical_state(self.batch.state(i), &mut self.physical);
                let t = self.physical.len() - 1;
                self.physical[t] = noisy(self.physical[t], nz.temp_std_k, rng);
                out.extend_from_slice(&self.physical);
            }
        }
    }

    /// Measurements of the cells of `units` (and, in a series pack, each string's terminal
    /// voltage).
    pub fn measurements(&self, units: &[usize]) -> Measurements {
        let cells = units.len() * self.config.cells_per_unit();
        let strings = if self.config.strings.is_some() {
            units.len()
        } else {
            0
        };
        let mut m = Measurements::with_capacity(cells, strings);
        let dt = self.config.control_step_s;
        let limit = self.config.min_plating_overpotential_v;
        for &u in units {
            let cells = self.cells_of(u);
            if self.config.strings.is_some() {
                let view = StringView::of(&self.batch.outputs()[cells.clone()]);
                m.string_voltage_v.push(view.terminal_voltage_v);
            }
            for i in cells {
                let o: &Outputs = &self.batch.outputs()[i];
                m.voltage_v.push(o.voltage_v);
                m.temp_k.push(o.temp_k);
                m.soc.push(o.soc);
                m.current_a.push(o.current_a);
                m.plating_overpotential_v.push(o.plating_overpotential_v);
                m.plating_violation_v
                    .push(plating_violation_v(limit, o.plating_overpotential_v));
                m.ambient_temp_k
                    .push(self.batch.configs()[i].ambient_temp_k);
                m.voltage_violation_v
                    .push((o.voltage_v - self.config.max_voltage_v).max(0.0));
                m.temp_violation_k
                    .push((o.temp_k - self.config.max_temp_k).max(0.0));
                m.episode_time_s.push(self.episode_steps[u] as f64 * dt);
                m.charge_time_s.push(self.charge_time_s[u]);
                m.episode_steps.push(self.episode_steps[u]);
                self.measure_age(i, &mut m);
            }
        }
        m
    }
}

/// `v` plus Gaussian noise of standard deviation `std` (none drawn when it is 0).
fn noisy(v: f64, std: f64, rng: &mut StdRng) -> f64 {
    if std > 0.0 {
        v + Normal::new(0.0, std).map_or(0.0, |d| d.sample(rng))
    } else {
        v
    }
}
