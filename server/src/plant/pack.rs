//! A pack: a batch of cells run as episodes, with rewards and observations.

use super::config::{
    plating_violation_v, CellStart, InitialSpec, ObservationMode, PackConfig, Start,
};
use crate::model::{Ageing, Batch, CellConfig, Outputs};
use rand::{rngs::StdRng, Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Currents this far outside the limits (relative to the larger bound) are clamped rather
/// than rejected, so that a policy scaled exactly onto the range survives rounding.
pub const CURRENT_TOLERANCE: f64 = 1e-9;

/// True measurements of some cells, one entry per cell listed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Measurements {
    /// Terminal voltage, V.
    pub voltage_v: Vec<f64>,
    /// Temperature, K.
    pub temp_k: Vec<f64>,
    /// State of charge.
    pub soc: Vec<f64>,
    /// Applied current, A (charging positive).
    pub current_a: Vec<f64>,
    /// Lithium-plating overpotential, V.
    pub plating_overpotential_v: Vec<f64>,
    /// max(0, limit - plating overpotential), V; 0 without a plating limit.
    pub plating_violation_v: Vec<f64>,
    /// The cell's ambient temperature in this episode, K.
    pub ambient_temp_k: Vec<f64>,
    /// max(0, V - V_max), V.
    pub voltage_violation_v: Vec<f64>,
    /// max(0, T - T_max), K.
    pub temp_violation_k: Vec<f64>,
    /// Time since the episode began, s.
    pub episode_time_s: Vec<f64>,
    /// Steps since the episode began.
    pub episode_steps: Vec<u32>,
}

/// What one step of a pack returns.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepResult {
    /// Steps the pack has taken so far.
    pub step: u64,
    /// Observations after the step (after any auto-reset), row-major.
    pub observations: Vec<f64>,
    /// Reward of each cell.
    pub rewards: Vec<f64>,
    /// SOC target reached, or faulted.
    pub terminated: Vec<bool>,
    /// Step cap reached first.
    pub truncated: Vec<bool>,
    /// Whether each cell is faulted.
    pub faulted: Vec<bool>,
    /// Cells that faulted in this step, with the reason.
    pub faults: Vec<(usize, String)>,
    /// Measurements of the step just taken.
    pub measurements: Measurements,
    /// Cells that were reset after finishing (auto-reset).
    pub reset_cells: Vec<usize>,
    /// Their final observations, row-major.
    pub final_observations: Vec<f64>,
}

/// Why a request to a pack was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidRequest(pub String);

/// A pack of cells run as episodes.
#[derive(Debug)]
pub struct Pack {
    config: PackConfig,
    batch: Batch,
    rng: StdRng,
    noise_rng: StdRng,
    steps: u64,
    episode_steps: Vec<u32>,
    finished: Vec<(bool, bool)>,
    was_faulted: Vec<bool>,
    physical: Vec<f64>,
}

impl Pack {
    /// Builds the pack's cells from a validated configuration.
    pub fn new(config: PackConfig) -> Result<Self, InvalidRequest> {
        config.validate().map_err(InvalidRequest)?;
        let n = config.num_cells;
        let mut rng = StdRng::seed_from_u64(config.seed);
        let noise_rng = StdRng::seed_from_u64(config.seed ^ 0x9e37_79b9_7f4a_7c15);
        let mut batch = Batch::new(config.model.clone());
        for i in 0..n {
            let ageing = cell_ageing(&config, i, &mut rng);
            let cfg = CellConfig {
                ageing,
                ambient_temp_k: draw_ambient(&config, &mut rng),
            };
            let (soc, temp_k) = draw_start(&config, &config.initial, i, &cfg, &mut rng)?;
            batch
                .push(soc, temp_k, cfg)
                .map_err(|e| InvalidRequest(format!("cell {i}: {e}")))?;
        }
        let state_len = config.model.state_len();
        Ok(Self {
            config,
            batch,
            rng,
            noise_rng,
            steps: 0,
            episode_steps: vec![0; n],
            finished: vec![(false, false); n],
            was_faulted: vec![false; n],
            physical: vec![0.0; state_len],
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PackConfig {
        &self.config
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.batch.len()
    }

    /// Always false: a pack has at least one cell.
    pub fn is_empty(&self) -> bool {
        self.batch.is_empty()
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Observations of `cells`, row-major.
    pub fn observations(&mut self, cells: &[usize]) -> Vec<f64> {
        let mut out = Vec::with_capacity(cells.len() * self.config.observation_size());
        for &i in cells {
            self.observe(i, &mut out);
        }
        out
    }

    fn observe(&mut self, i: usize, out: &mut Vec<f64>) {
        let o = self.batch.outputs()[i];
        let nz = self.config.noise;
        let noisy = |v: f64, std: f64, rng: &mut StdRng| {
            if std > 0.0 {
                v + Normal::new(0.0, std).map_or(0.0, |d| d.sample(rng))
            } else {
                v
            }
        };
        match self.config.observation {
            ObservationMode::Reduced => {
                out.push(noisy(o.soc, nz.soc_std, &mut self.noise_rng));
                out.push(noisy(o.temp_k, nz.temp_std_k, &mut self.noise_rng));
            }
            ObservationMode::Outputs => {
                out.push(noisy(o.soc, nz.soc_std, &mut self.noise_rng));
                out.push(noisy(o.voltage_v, nz.voltage_std_v, &mut self.noise_rng));
                out.push(noisy(o.temp_k, nz.temp_std_k, &mut self.noise_rng));
            }
            ObservationMode::Full => {
                self.config
                    .model
                    .physical_state(self.batch.state(i), &mut self.physical);
                let t = self.physical.len() - 1;
                self.physical[t] = noisy(self.physical[t], nz.temp_std_k, &mut self.noise_rng);
                out.extend_from_slice(&self.physical);
            }
        }
        if self.config.observe_ambient {
            let ambient_k = self.batch.configs()[i].ambient_temp_k;
            out.push(noisy(ambient_k, nz.temp_std_k, &mut self.noise_rng));
        }
    }

    /// Measurements of `cells`.
    pub fn measurements(&self, cells: &[usize]) -> Measurements {
        let mut m = Measurements::default();
        let dt = self.config.control_step_s;
        let limit = self.config.min_plating_overpotential_v;
        for &i in cells {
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
            m.episode_time_s.push(self.episode_steps[i] as f64 * dt);
            m.episode_steps.push(self.episode_steps[i]);
        }
        m
    }

    /// Puts `cells` back to initial conditions (`spec`, or the pack's own).
    pub fn reset(
        &mut self,
        cells: &[usize],
        spec: Option<&InitialSpec>,
    ) -> Result<(), InvalidRequest> {
        let n = self.len();
        if let Some(&bad) = cells.iter().find(|&&c| c >= n) {
            return Err(InvalidRequest(format!(
                "cell {bad} does not exist; the pack has {n} cells"
            )));
        }
        let spec = spec.cloned().unwrap_or_else(|| self.config.initial.clone());
        super::config::validate_initial(&spec, n).map_err(InvalidRequest)?;
        for &i in cells {
            self.reset_cell(i, &spec)?;
        }
        Ok(())
    }

    fn reset_cell(&mut self, i: usize, spec: &InitialSpec) -> Result<(), InvalidRequest> {
        let mut cfg = self.batch.configs()[i];
        if self.config.ambient_temp_k_range.is_some() {
            cfg.ambient_temp_k = draw_ambient(&self.config, &mut self.rng);
        }
        let (soc, temp_k) = draw_start(&self.config, spec, i, &cfg, &mut self.rng)?;
        self.batch
            .reset(i, soc, temp_k, cfg)
            .map_err(|e| InvalidRequest(format!("cell {i}: {e}")))?;
        self.episode_steps[i] = 0;
        self.finished[i] = (false, false);
        self.was_faulted[i] = false;
        Ok(())
    }

    /// Checks the currents: one per cell, finite, within the limits (clamped within tolerance).
    pub fn checked_currents(&self, charge_current_a: &[f64]) -> Result<Vec<f64>, InvalidRequest> {
        let n = self.len();
        if charge_current_a.len() != n {
            return Err(InvalidRequest(format!(
                "expected {n} currents, one per cell, got {}",
                charge_current_a.len()
            )));
        }
        let (lo, hi) = (self.config.min_current_a, self.config.max_current_a);
        let tol = CURRENT_TOLERANCE * lo.abs().max(hi.abs()).max(1.0);
        charge_current_a
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                if !c.is_finite() {
                    Err(InvalidRequest(format!(
                        "charge_current_a[{i}] is {c}; currents must be finite"
                    )))
                } else if c < lo - tol || c > hi + tol {
                    Err(InvalidRequest(format!(
                        "charge_current_a[{i}] = {c} A is outside the pack's limits [{lo}, {hi}] A"
                    )))
                } else {
                    Ok(c.clamp(lo, hi))
                }
            })
            .collect()
    }

    /// Applies one current per cell for one control step.
    ///
    /// Cells that finished an episode (without auto-reset) are not stepped until they are
    /// reset; they report reward 0 and keep their flags.
    pub fn step(&mut self, charge_current_a: &[f64]) -> Result<StepResult, InvalidRequest> {
        let currents = self.checked_currents(charge_current_a)?;
        let n = self.len();
        let active: Vec<bool> = self.finished.iter().map(|&(a, b)| !(a || b)).collect();
        self.batch
            .step_where(&currents, self.config.control_step_s, Some(&active));
        self.steps += 1;
        let cfg = &self.config;
        let w = cfg.reward;
        let mut r = StepResult {
            step: self.steps,
            ..StepResult::default()
        };
        for (i, &is_active) in active.iter().enumerate() {
            if !is_active {
                r.rewards.push(0.0);
                r.terminated.push(self.finished[i].0);
                r.truncated.push(self.finished[i].1);
                r.faulted.push(self.batch.faults()[i].is_some());
                continue;
            }
            self.episode_steps[i] += 1;
            let o = &self.batch.outputs()[i];
            let fault = &self.batch.faults()[i];
            let mut reward = w.voltage_weight_per_v * (o.voltage_v - cfg.max_voltage_v).max(0.0)
                + w.temp_weight_per_k * (o.temp_k - cfg.max_temp_k).max(0.0);
            // Only with a limit, so that rewards without one stay bit-identical (-0.0 + 0.0).
            if cfg.min_plating_overpotential_v.is_some() {
                reward += w.plating_weight_per_v
                    * plating_violation_v(
                        cfg.min_plating_overpotential_v,
                        o.plating_overpotential_v,
                    );
            }
            if o.soc < cfg.soc_target {
                reward += w.step_reward;
            }
            let faulted = fault.is_some();
            if let Some(f) = fault {
                if !self.was_faulted[i] {
                    r.faults.push((i, f.to_string()));
                    reward = w.fault_reward;
                }
                self.was_faulted[i] = true;
            }
            let terminated = faulted || o.soc >= cfg.soc_target;
            let truncated = !terminated && self.episode_steps[i] >= cfg.max_steps;
            self.finished[i] = (terminated, truncated);
            r.rewards.push(reward);
            r.terminated.push(terminated);
            r.truncated.push(truncated);
            r.faulted.push(faulted);
        }
        let all: Vec<usize> = (0..n).collect();
        r.measurements = self.measurements(&all);
        if cfg.auto_reset {
            let done: Vec<usize> = (0..n)
                .filter(|&i| active[i] && (r.terminated[i] || r.truncated[i]))
                .collect();
            r.final_observations = self.observations(&done);
            let spec = self.config.initial.clone();
            for &i in &done {
                self.reset_cell(i, &spec)?;
            }
            r.reset_cells = done;
        }
        r.observations = self.observations(&all);
        Ok(r)
    }
}

/// The ageing of cell `i`: its configured entry plus the random spread.
fn cell_ageing(config: &PackConfig, i: usize, rng: &mut StdRng) -> Ageing {
    let mut a = match config.ageing.len() {
        0 => Ageing::default(),
        1 => config.ageing[0],
        _ => config.ageing[i],
    };
    let v = config.variation;
    let mut spread = |half: f64| {
        if half > 0.0 {
            rng.gen_range(-half..=half)
        } else {
            0.0
        }
    };
    a.diffusivity_scale *= 1.0 + spread(v.diffusivity_scale_spread);
    a.heat_generation_factor *= 1.0 + spread(v.heat_generation_spread);
    a.film_resistance_n_ohm_m2 =
        (a.film_resistance_n_ohm_m2 + spread(v.film_resistance_spread_ohm_m2)).max(0.0);
    a.film_resistance_p_ohm_m2 =
        (a.film_resistance_p_ohm_m2 + spread(v.film_resistance_spread_ohm_m2)).max(0.0);
    a
}

/// A uniform draw from [lo, hi] (no draw when the range is a point).
fn uniform(lo: f64, hi: f64, rng: &mut StdRng) -> f64 {
    if hi > lo {
        rng.gen_range(lo..=hi)
    } else {
        lo
    }
}

/// A cell's ambient temperature for a new episode: drawn from the pack's range, if any, K.
fn draw_ambient(config: &PackConfig, rng: &mut StdRng) -> f64 {
    match config.ambient_temp_k_range {
        Some((lo, hi)) => uniform(lo, hi, rng),
        None => config.ambient_temp_k,
    }
}

/// Draws (or looks up) cell `i`'s initial SOC and temperature; with no start temperature
/// the cell starts at its ambient (`cell.ambient_temp_k`).
fn draw_start(
    config: &PackConfig,
    spec: &InitialSpec,
    i: usize,
    cell: &CellConfig,
    rng: &mut StdRng,
) -> Result<(f64, f64), InvalidRequest> {
    let (start, temp_k) = match spec {
        InitialSpec::Fixed(cells) => {
            let c: CellStart = if cells.len() == 1 { cells[0] } else { cells[i] };
            (c.start, c.temp_k.unwrap_or(cell.ambient_temp_k))
        }
        InitialSpec::Random { start, temp_k } => {
            let s = match *start {
                (Start::Soc(a), Start::Soc(b)) => Start::Soc(uniform(a, b, rng)),
                (Start::OcvV(a), Start::OcvV(b)) => Start::OcvV(uniform(a, b, rng)),
                _ => {
                    return Err(InvalidRequest(
                        "initial.random needs a soc or an ocv_v range".into(),
                    ))
                }
            };
            let t = temp_k.map_or(cell.ambient_temp_k, |(lo, hi)| uniform(lo, hi, rng));
            (s, t)
        }
    };
    let soc = match start {
        Start::Soc(s) => s,
        Start::OcvV(v) => config
            .model
            .soc_at_ocv(v, &cell.ageing)
            .map_err(|e| InvalidRequest(format!("cell {i}: {e}")))?,
    };
    Ok((soc, temp_k))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;
    use std::sync::Arc;

    fn config(num_cells: usize) -> PackConfig {
        PackConfig::new(Arc::new(Model::nmc_pouch()), "nmc-pouch", num_cells)
    }

    #[test]
    fn reward_is_the_papers_with_violations_penalised() {
        let mut cfg = config(1);
        cfg.max_voltage_v = 3.7; // the first 1.8C step exceeds it
        let mut pack = Pack::new(cfg).unwrap();
        let r = pack.step(&[1.8 * 61.956461]).unwrap();
        let v = r.measurements.voltage_v[0];
        assert!(v > 3.7);
        let expected = -0.1 - 100.0 * (v - 3.7);
        assert!(
            (r.rewards[0] - expected).abs() < 1e-12,
            "{} vs {expected}",
            r.rewards[0]
        );
        assert_eq!(r.measurements.voltage_violation_v[0], v - 3.7);
    }

    #[test]
    fn target_terminates_cap_truncates_and_finished_cells_stay_put() {
        let mut cfg = config(2);
        cfg.soc_target = 0.32;
        cfg.max_steps = 3;
        let mut pack = Pack::new(cfg).unwrap();
        let r = pack.step(&[100.0, 0.0]).unwrap();
        assert_eq!(
            (r.terminated.clone(), r.truncated.clone()),
            (vec![true, false], vec![false, false])
        );
        assert_eq!(
            r.rewards[0], 0.0,
            "no step penalty once the target is reached"
        );
        let before = pack.batch.state(0).to_vec();
        let r2 = pack.step(&[100.0, 0.0]).unwrap();
        assert_eq!(
            pack.batch.state(0),
            before.as_slice(),
            "a finished cell is not stepped"
        );
        assert_eq!((r2.rewards[0], r2.terminated[0]), (0.0, true));
        let r3 = pack.step(&[100.0, 0.0]).unwrap();
        assert_eq!(
            (r3.terminated[1], r3.truncated[1]),
            (false, true),
            "third step of cell 1 hits the cap"
        );
    }

    #[test]
    fn auto_reset_returns_final_observations_and_starts_again() {
        let mut cfg = config(1);
        cfg.soc_target = 0.32;
        cfg.auto_reset = true;
        let mut pack = Pack::new(cfg).unwrap();
        let r = pack.step(&[100.0]).unwrap();
        assert!(r.terminated[0]);
        assert_eq!(r.reset_cells, vec![0]);
        assert!(r.final_observations[0] >= 0.32);
        assert_eq!(
            r.observations,
            vec![0.3, 298.15],
            "back at the initial condition"
        );
        assert_eq!(
            r.measurements.episode_steps,
            vec![1],
            "measurements are of the step taken"
        );
    }

    #[test]
    fn same_seed_same_pack_and_noise_only_on_observations() {
        let mut cfg = config(8);
        cfg.seed = 7;
        cfg.initial = InitialSpec::Random {
            start: (Start::OcvV(3.5), Start::OcvV(3.7)),
            temp_k: Some((298.0, 305.0)),
        };
        cfg.noise.temp_std_k = 0.5;
        let currents = vec![50.0; 8];
        let run = |cfg: &PackConfig| Pack::new(cfg.clone()).unwrap().step(&currents).unwrap();
        let (a, b) = (run(&cfg), run(&cfg));
        assert_eq!(a, b);
        let mut quiet = cfg.clone();
        quiet.noise.temp_std_k = 0.0;
        let c = run(&quiet);
        assert_eq!(
            a.measurements, c.measurements,
            "noise never reaches the true measurements"
        );
        assert_ne!(a.observations, c.observations);
    }

    #[test]
    fn plating_term_is_the_weight_times_the_shortfall() {
        let mut cfg = config(1);
        // At 1.8C the first minute ends with the overpotential just above 0 V: 0.1 V binds.
        cfg.min_plating_overpotential_v = Some(0.1);
        cfg.reward.plating_weight_per_v = -250.0;
        let mut pack = Pack::new(cfg).unwrap();
        let r = pack.step(&[1.8 * 61.956461]).unwrap();
        let m = &r.measurements;
        let eta = m.plating_overpotential_v[0];
        assert!(eta < 0.1, "the limit binds: {eta}");
        assert_eq!(m.plating_violation_v[0], 0.1 - eta);
        let expected = -0.1 - 250.0 * (0.1 - eta);
        assert_eq!(r.rewards[0], expected);
        // A cell above the limit has no shortfall and no plating term.
        let r = pack
            .reset(&[0], None)
            .and_then(|_| pack.step(&[1.0]))
            .unwrap();
        assert_eq!(
            (r.measurements.plating_violation_v[0], r.rewards[0]),
            (0.0, -0.1)
        );
    }

    #[test]
    fn rewards_are_bit_identical_without_the_new_settings() {
        let mut base = config(2);
        base.soc_target = 0.32; // cell 0 reaches it: reward -0.0 + 0.0 would flip its sign bit
        base.max_voltage_v = 3.9;
        let mut weighted = base.clone();
        weighted.reward.plating_weight_per_v = -1000.0; // without a limit it must do nothing
        let (mut a, mut b) = (Pack::new(base).unwrap(), Pack::new(weighted).unwrap());
        let (mut finished, mut negative_zero, mut over_voltage) = ([false; 2], false, false);
        for _ in 0..3 {
            let (ra, rb) = (
                a.step(&[100.0, 30.0]).unwrap(),
                b.step(&[100.0, 30.0]).unwrap(),
            );
            let m = &ra.measurements;
            for (i, done) in finished.iter_mut().enumerate() {
                // The formula before plating existed, term by term in the same order.
                let mut old = -100.0 * m.voltage_violation_v[i] + -5.0 * m.temp_violation_k[i];
                if m.soc[i] < 0.32 {
                    old += -0.1;
                }
                if *done {
                    old = 0.0; // finished cells report 0 and are not stepped
                }
                *done = ra.terminated[i];
                negative_zero |= old.to_bits() == (-0.0f64).to_bits();
                over_voltage |= m.voltage_violation_v[i] > 0.0;
                assert_eq!(ra.rewards[i].to_bits(), old.to_bits(), "cell {i}");
                assert_eq!(ra.rewards[i].to_bits(), rb.rewards[i].to_bits());
            }
            assert_eq!(ra.observations, rb.observations);
            assert_eq!(m.plating_violation_v, vec![0.0; 2]);
            assert_eq!(m.ambient_temp_k, vec![298.15; 2]);
        }
        assert!(negative_zero && over_voltage, "both cases are exercised");
    }

    #[test]
    fn random_ambient_follows_the_seed_and_starts_the_cells_there() {
        let mut cfg = config(16);
        cfg.seed = 5;
        cfg.ambient_temp_k_range = Some((283.15, 313.15));
        cfg.initial = InitialSpec::Random {
            start: (Start::Soc(0.2), Start::Soc(0.4)),
            temp_k: None,
        };
        let all: Vec<usize> = (0..16).collect();
        let episode = |cfg: &PackConfig| {
            let mut pack = Pack::new(cfg.clone()).unwrap();
            let first = pack.measurements(&all);
            pack.reset(&all, None).unwrap();
            (first, pack.measurements(&all))
        };
        let (first, second) = episode(&cfg);
        assert_eq!(episode(&cfg), (first.clone(), second.clone()), "same seed");
        for m in [&first, &second] {
            assert!(m
                .ambient_temp_k
                .iter()
                .all(|t| (283.15..=313.15).contains(t)));
            assert_eq!(
                m.temp_k, m.ambient_temp_k,
                "no start temperature: at ambient"
            );
            let spread = m
                .ambient_temp_k
                .iter()
                .fold(0.0f64, |a, t| a.max(t - 283.15));
            assert!(
                spread > 15.0,
                "draws cover the range: {:?}",
                m.ambient_temp_k
            );
        }
        assert_ne!(
            first.ambient_temp_k, second.ambient_temp_k,
            "new draw per episode"
        );
        cfg.seed = 6;
        assert_ne!(episode(&cfg).0.ambient_temp_k, first.ambient_temp_k);
        // A given start temperature wins over the ambient; the ambient still drives cooling.
        cfg.initial = InitialSpec::Fixed(vec![CellStart {
            start: Start::Soc(0.3),
            temp_k: Some(300.0),
        }]);
        let (m, _) = episode(&cfg);
        assert_eq!(m.temp_k, vec![300.0; 16]);
        assert!(m.ambient_temp_k.iter().any(|&t| t != 300.0));
    }

    #[test]
    fn observing_the_ambient_appends_it_in_every_mode() {
        for mode in [
            ObservationMode::Reduced,
            ObservationMode::Outputs,
            ObservationMode::Full,
        ] {
            let mut plain = config(2);
            plain.observation = mode;
            plain.ambient_temp_k = 305.0;
            let mut with = plain.clone();
            with.observe_ambient = true;
            let size = plain.observation_size();
            assert_eq!(with.observation_size(), size + 1);
            let (mut a, mut b) = (Pack::new(plain).unwrap(), Pack::new(with).unwrap());
            let (ra, rb) = (a.step(&[50.0, 0.0]).unwrap(), b.step(&[50.0, 0.0]).unwrap());
            assert_eq!(rb.observations.len(), 2 * (size + 1));
            for (i, row) in rb.observations.chunks(size + 1).enumerate() {
                assert_eq!(&row[..size], &ra.observations[i * size..(i + 1) * size]);
                assert_eq!(row[size], 305.0, "{mode:?}");
            }
        }
    }

    #[test]
    fn currents_are_checked_and_clamped_within_tolerance() {
        let pack = Pack::new(config(2)).unwrap();
        let hi = pack.config().max_current_a;
        assert_eq!(
            pack.checked_currents(&[hi * (1.0 + 1e-12), 0.0]).unwrap()[0],
            hi
        );
        assert!(pack
            .checked_currents(&[hi * 1.001, 0.0])
            .unwrap_err()
            .0
            .contains("charge_current_a[0]"));
        assert!(pack
            .checked_currents(&[0.0, -1.0])
            .unwrap_err()
            .0
            .contains("charge_current_a[1]"));
    }
}
