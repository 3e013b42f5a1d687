//! A pack: a batch of cells run as episodes, with rewards and observations.

use super::config::{
    plating_violation_v, CellStart, InitialSpec, ObservationMode, PackConfig, Start,
};
use super::string::{StringObservation, StringView};
use battery_model::{cancel::NEVER, Ageing, Batch, Cancel, CellConfig, Outputs};
use rand::{rngs::StdRng, Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::ops::Range;
use std::time::{Duration, Instant};

/// Currents this far outside the limits (relative to the larger bound) are clamped rather
/// than rejected, so that a policy scaled exactly onto the range survives rounding.
pub const CURRENT_TOLERANCE: f64 = 1e-9;

/// True measurements of some cells, one entry per cell listed (in a series pack, every
/// cell of each string listed).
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
    /// Terminal voltage of each string listed, V (series packs only; empty otherwise).
    pub string_voltage_v: Vec<f64>,
}

impl Measurements {
    /// Empty, with room for `cells` cells and `strings` string voltages.
    fn with_capacity(cells: usize, strings: usize) -> Self {
        let column = || Vec::with_capacity(cells);
        Self {
            voltage_v: column(),
            temp_k: column(),
            soc: column(),
            current_a: column(),
            plating_overpotential_v: column(),
            plating_violation_v: column(),
            ambient_temp_k: column(),
            voltage_violation_v: column(),
            temp_violation_k: column(),
            episode_time_s: column(),
            episode_steps: Vec::with_capacity(cells),
            string_voltage_v: Vec::with_capacity(strings),
        }
    }
}

/// What one step of a pack returns.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepResult {
    /// Steps the pack has taken so far.
    pub step: u64,
    /// Observations after the step (after any auto-reset), row-major.
    pub observations: Vec<f64>,
    /// Reward of each unit (cell, or string).
    pub rewards: Vec<f64>,
    /// SOC target reached, or faulted.
    pub terminated: Vec<bool>,
    /// Step cap reached first.
    pub truncated: Vec<bool>,
    /// Whether each unit is faulted (a string when any of its cells is).
    pub faulted: Vec<bool>,
    /// Cells that faulted in this step, with the reason.
    pub faults: Vec<(usize, String)>,
    /// Measurements of the step just taken.
    pub measurements: Measurements,
    /// Units that were reset after finishing (auto-reset).
    pub reset_cells: Vec<usize>,
    /// Their final observations, row-major.
    pub final_observations: Vec<f64>,
}

/// Why a request to a pack was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidRequest(pub String);

/// A pack of cells run as episodes: one episode per unit (a cell, or a series string).
#[derive(Debug)]
pub struct Pack {
    config: PackConfig,
    batch: Batch,
    draws: Draws,
    steps: u64,
    episode_steps: Vec<u32>,
    finished: Vec<(bool, bool)>,
    was_faulted: Vec<bool>,
    physical: Vec<f64>,
    physics_time: Duration,
    /// The step that was cancelled part-way, until every unit is reset.
    interrupted_step: Option<u64>,
}

impl Pack {
    /// Builds the pack's cells from a validated configuration.
    pub fn new(config: PackConfig) -> Result<Self, InvalidRequest> {
        config.validate().map_err(InvalidRequest)?;
        let (units, s) = (config.num_units(), config.cells_per_unit());
        let mut draws = Draws::new(&config);
        let mut batch = Batch::new(config.model.clone());
        for u in 0..units {
            let rng = draws.draws(u);
            let ageing: Vec<Ageing> = (u * s..(u + 1) * s)
                .map(|i| cell_ageing(&config, i, rng))
                .collect();
            let ambient_temp_k = draw_ambient(&config, rng);
            let cfgs: Vec<CellConfig> = ageing
                .into_iter()
                .map(|ageing| CellConfig {
                    ageing,
                    ambient_temp_k,
                })
                .collect();
            let starts = draw_starts(&config, &config.initial, u, &cfgs, rng)?;
            for (k, (cfg, (soc, temp_k))) in cfgs.into_iter().zip(starts).enumerate() {
                batch
                    .push(soc, temp_k, cfg)
                    .map_err(|e| InvalidRequest(format!("cell {}: {e}", u * s + k)))?;
            }
        }
        let state_len = config.model.state_len();
        Ok(Self {
            config,
            batch,
            draws,
            steps: 0,
            episode_steps: vec![0; units],
            finished: vec![(false, false); units],
            was_faulted: vec![false; units],
            physical: vec![0.0; state_len],
            physics_time: Duration::ZERO,
            interrupted_step: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PackConfig {
        &self.config
    }

    /// The cells: their states, configurations and latest outputs.
    pub fn batch(&self) -> &Batch {
        &self.batch
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.batch.len()
    }

    /// Always false: a pack has at least one cell.
    pub fn is_empty(&self) -> bool {
        self.batch.is_empty()
    }

    /// Number of units: strings of a series pack, else cells.
    pub fn num_units(&self) -> usize {
        self.config.num_units()
    }

    /// The cells of unit `u`.
    pub fn cells_of(&self, u: usize) -> Range<usize> {
        let s = self.config.cells_per_unit();
        u * s..(u + 1) * s
    }

    /// The configuration and model state of each cell of unit `u`, in order: what an
    /// offline run (`simulate::Runner::string`) needs to charge the same string.
    pub fn unit_cells(&self, u: usize) -> Vec<(CellConfig, Vec<f64>)> {
        self.cells_of(u)
            .map(|i| (self.batch.configs()[i], self.batch.state(i).to_vec()))
            .collect()
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Wall time of the last step's physics: the batched model and any thermal coupling,
    /// not the rewards, observations and resets around them (zero before the first step).
    pub fn last_physics_time(&self) -> Duration {
        self.physics_time
    }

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
                m.episode_steps.push(self.episode_steps[u]);
            }
        }
        m
    }

    /// Puts `units` back to initial conditions (`spec`, or the pack's own).
    pub fn reset(
        &mut self,
        units: &[usize],
        spec: Option<&InitialSpec>,
    ) -> Result<(), InvalidRequest> {
        let n = self.num_units();
        if let Some(&bad) = units.iter().find(|&&u| u >= n) {
            let what = self.unit_name();
            return Err(InvalidRequest(format!(
                "{what} {bad} does not exist; the pack has {n} {what}s"
            )));
        }
        let spec = spec.cloned().unwrap_or_else(|| self.config.initial.clone());
        super::config::validate_initial(&spec, self.len(), n).map_err(InvalidRequest)?;
        let mut covered = vec![false; n];
        for &u in units {
            self.reset_unit(u, &spec)?;
            covered[u] = true;
        }
        if covered.iter().all(|&c| c) {
            self.interrupted_step = None;
        }
        Ok(())
    }

    /// Why the pack refuses to step, when a step was cancelled part-way: some cells made
    /// that step and others did not, until every unit is reset.
    pub fn interrupted(&self) -> Option<String> {
        self.interrupted_step.map(|step| {
            format!(
                "step {step} of this pack was cancelled part-way (its caller went away or its \
                 deadline passed), so its cells are at two times: reset every cell (ResetCells \
                 with no cells listed) or delete the pack"
            )
        })
    }

    /// What a unit is called in messages.
    fn unit_name(&self) -> &'static str {
        if self.config.strings.is_some() {
            "string"
        } else {
            "cell"
        }
    }

    fn reset_unit(&mut self, u: usize, spec: &InitialSpec) -> Result<(), InvalidRequest> {
        let cells = self.cells_of(u);
        let mut cfgs = self.batch.configs()[cells.clone()].to_vec();
        if self.config.ambient_temp_k_range.is_some() {
            let ambient_temp_k = draw_ambient(&self.config, self.draws.draws(u));
            cfgs.iter_mut()
                .for_each(|c| c.ambient_temp_k = ambient_temp_k);
        }
        let starts = draw_starts(&self.config, spec, u, &cfgs, self.draws.draws(u))?;
        for ((i, cfg), (soc, temp_k)) in cells.zip(cfgs).zip(starts) {
            self.batch
                .reset(i, soc, temp_k, cfg)
                .map_err(|e| InvalidRequest(format!("cell {i}: {e}")))?;
        }
        self.episode_steps[u] = 0;
        self.finished[u] = (false, false);
        self.was_faulted[u] = false;
        Ok(())
    }

    /// Checks the currents: one per unit, finite, within the limits (clamped within tolerance).
    pub fn checked_currents(&self, charge_current_a: &[f64]) -> Result<Vec<f64>, InvalidRequest> {
        let n = self.num_units();
        if charge_current_a.len() != n {
            return Err(InvalidRequest(format!(
                "charge_current_a: expected {n} currents, one per {}, got {}",
                self.unit_name(),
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

    /// Applies one current per unit (cell, or string: every cell of it) for one control step.
    ///
    /// A unit's reward, termination and fault follow its worst cell (see [`StringView`]).
    /// Units that finished an episode (without auto-reset) are not stepped until they are
    /// reset; they report reward 0 and keep their flags.
    pub fn step(&mut self, charge_current_a: &[f64]) -> Result<StepResult, InvalidRequest> {
        Ok(self
            .step_or_cancel(charge_current_a, &NEVER)?
            .expect("a step nobody can cancel runs to its end"))
    }

    /// Like [`Pack::step`], but stops early once `cancel` is set: then it returns `None` and
    /// the pack refuses to step until every unit is reset (see [`Pack::interrupted`]).
    pub fn step_or_cancel(
        &mut self,
        charge_current_a: &[f64],
        cancel: &Cancel,
    ) -> Result<Option<StepResult>, InvalidRequest> {
        if let Some(why) = self.interrupted() {
            return Err(InvalidRequest(why));
        }
        let unit_currents = self.checked_currents(charge_current_a)?;
        let (units, s) = (self.num_units(), self.config.cells_per_unit());
        let active: Vec<bool> = self.finished.iter().map(|&(a, b)| !(a || b)).collect();
        let dt = self.config.control_step_s;
        let physics_start = Instant::now();
        if s == 1 {
            self.batch
                .step_where(&unit_currents, dt, Some(&active), cancel);
        } else {
            let currents = per_cell(&unit_currents, s);
            self.batch
                .step_where(&currents, dt, Some(&per_cell(&active, s)), cancel);
        }
        if cancel.is_cancelled() {
            self.interrupted_step = Some(self.steps + 1);
            return Ok(None);
        }
        let coupling = self.config.strings.map_or(0.0, |st| st.coupling_w_per_k);
        if coupling > 0.0 {
            for u in (0..units).filter(|&u| active[u]) {
                let cells = self.cells_of(u);
                if self.batch.faults()[cells.clone()]
                    .iter()
                    .all(Option::is_none)
                {
                    self.batch.exchange_heat(cells, coupling, dt);
                }
            }
        }
        self.physics_time = physics_start.elapsed();
        self.steps += 1;
        let cfg = &self.config;
        let termination = cfg
            .strings
            .map_or_else(Default::default, |st| st.termination);
        let w = cfg.reward;
        let mut r = StepResult {
            step: self.steps,
            rewards: Vec::with_capacity(units),
            terminated: Vec::with_capacity(units),
            truncated: Vec::with_capacity(units),
            faulted: Vec::with_capacity(units),
            ..StepResult::default()
        };
        for (u, &is_active) in active.iter().enumerate() {
            let cells = u * s..(u + 1) * s;
            let faulted = self.batch.faults()[cells.clone()]
                .iter()
                .any(Option::is_some);
            if !is_active {
                r.rewards.push(0.0);
                r.terminated.push(self.finished[u].0);
                r.truncated.push(self.finished[u].1);
                r.faulted.push(faulted);
                continue;
            }
            self.episode_steps[u] += 1;
            let v = StringView::of(&self.batch.outputs()[cells.clone()]);
            let mut reward = w.voltage_weight_per_v
                * (v.max_voltage_v - cfg.max_voltage_v).max(0.0)
                + w.temp_weight_per_k * (v.max_temp_k - cfg.max_temp_k).max(0.0);
            // Only with a limit, so that rewards without one stay bit-identical (-0.0 + 0.0).
            if cfg.min_plating_overpotential_v.is_some() {
                reward += w.plating_weight_per_v
                    * plating_violation_v(
                        cfg.min_plating_overpotential_v,
                        v.min_plating_overpotential_v,
                    );
            }
            let soc = v.soc(termination);
            if soc < cfg.soc_target {
                reward += w.step_reward;
            }
            if faulted {
                if !self.was_faulted[u] {
                    for i in cells {
                        if let Some(f) = &self.batch.faults()[i] {
                            r.faults.push((i, f.to_string()));
                        }
                    }
                    reward = w.fault_reward;
                }
                self.was_faulted[u] = true;
            }
            let terminated = faulted || soc >= cfg.soc_target;
            let truncated = !terminated && self.episode_steps[u] >= cfg.max_steps;
            self.finished[u] = (terminated, truncated);
            r.rewards.push(reward);
            r.terminated.push(terminated);
            r.truncated.push(truncated);
            r.faulted.push(faulted);
        }
        let all: Vec<usize> = (0..units).collect();
        r.measurements = self.measurements(&all);
        if cfg.auto_reset {
            let done: Vec<usize> = (0..units)
                .filter(|&u| active[u] && (r.terminated[u] || r.truncated[u]))
                .collect();
            r.final_observations = self.observations(&done);
            let spec = self.config.initial.clone();
            for &u in &done {
                self.reset_unit(u, &spec)?;
            }
            r.reset_cells = done;
        }
        r.observations = self.observations(&all);
        Ok(Some(r))
    }
}

/// Where a pack's random draws (starts, ambients, spread) and its observation noise come
/// from: one stream of draws and one of noise for the whole pack, both from its seed (what
/// a unit draws then depends on the units before it); or, with per-cell streams, a stream
/// of each per unit, keyed by the seed and the global index of the unit's first cell (see
/// `PackConfig::first_cell_index`).
#[derive(Debug)]
struct Draws {
    draws: Vec<StdRng>,
    noise: Vec<StdRng>,
}

impl Draws {
    /// The streams `config` asks for.
    fn new(config: &PackConfig) -> Self {
        match config.first_cell_index {
            None => Self {
                draws: vec![StdRng::seed_from_u64(config.seed)],
                noise: vec![StdRng::seed_from_u64(config.seed ^ 0x9e37_79b9_7f4a_7c15)],
            },
            Some(first) => {
                let s = config.cells_per_unit() as u64;
                let streams = |purpose: u64| {
                    (0..config.num_units() as u64)
                        .map(|u| cell_stream(config.seed, first + u * s, purpose))
                        .collect()
                };
                Self {
                    draws: streams(0),
                    noise: streams(1),
                }
            }
        }
    }

    /// The stream unit `u` draws its starts, ambient and spread from.
    fn draws(&mut self, u: usize) -> &mut StdRng {
        unit_stream(&mut self.draws, u)
    }

    /// The stream of unit `u`'s observation noise.
    fn noise(&mut self, u: usize) -> &mut StdRng {
        unit_stream(&mut self.noise, u)
    }
}

/// Unit `u`'s stream: the only one, or its own.
fn unit_stream(streams: &mut [StdRng], u: usize) -> &mut StdRng {
    let k = if streams.len() == 1 { 0 } else { u };
    &mut streams[k]
}

/// The stream of global cell `cell` for `purpose` (0: draws, 1: noise): a ChaCha key made
/// of the three numbers, so that no two (seed, cell, purpose) share a stream.
fn cell_stream(seed: u64, cell: u64, purpose: u64) -> StdRng {
    let mut key = [0u8; 32];
    for (chunk, x) in key.chunks_exact_mut(8).zip([seed, cell, purpose]) {
        chunk.copy_from_slice(&x.to_le_bytes());
    }
    StdRng::from_seed(key)
}

/// Each unit's value repeated for its `s` cells.
fn per_cell<T: Copy>(units: &[T], s: usize) -> Vec<T> {
    units
        .iter()
        .flat_map(|&x| std::iter::repeat(x).take(s))
        .collect()
}

/// `v` plus Gaussian noise of standard deviation `std` (none drawn when it is 0).
fn noisy(v: f64, std: f64, rng: &mut StdRng) -> f64 {
    if std > 0.0 {
        v + Normal::new(0.0, std).map_or(0.0, |d| d.sample(rng))
    } else {
        v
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

/// A unit's ambient temperature for a new episode: drawn from the pack's range, if any, K.
fn draw_ambient(config: &PackConfig, rng: &mut StdRng) -> f64 {
    match config.ambient_temp_k_range {
        Some((lo, hi)) => uniform(lo, hi, rng),
        None => config.ambient_temp_k,
    }
}

/// The initial SOC and temperature of each cell of unit `u` (whose cells have `cells`
/// configurations). Fixed starts are looked up per cell (or per string, when there is one
/// per string); a random start is drawn once per unit, so that a string starts balanced and
/// its spread comes from its cells. With no start temperature a cell starts at its ambient.
fn draw_starts(
    config: &PackConfig,
    spec: &InitialSpec,
    u: usize,
    cells: &[CellConfig],
    rng: &mut StdRng,
) -> Result<Vec<(f64, f64)>, InvalidRequest> {
    let first = u * cells.len();
    let drawn = match spec {
        InitialSpec::Fixed(_) => None,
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
            let ambient = cells[0].ambient_temp_k;
            Some((s, temp_k.map_or(ambient, |(lo, hi)| uniform(lo, hi, rng))))
        }
    };
    cells
        .iter()
        .enumerate()
        .map(|(k, cell)| {
            let i = first + k;
            let (start, temp_k) = drawn.unwrap_or_else(|| {
                let InitialSpec::Fixed(starts) = spec else {
                    unreachable!("random starts are drawn above")
                };
                let c: CellStart = match starts.len() {
                    1 => starts[0],
                    n if n == config.num_cells => starts[i],
                    _ => starts[u],
                };
                (c.start, c.temp_k.unwrap_or(cell.ambient_temp_k))
            });
            let soc = match start {
                Start::Soc(s) => s,
                Start::OcvV(v) => config
                    .model
                    .soc_at_ocv(v, &cell.ageing)
                    .map_err(|e| InvalidRequest(format!("cell {i}: {e}")))?,
            };
            Ok((soc, temp_k))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use battery_model::Model;
    use std::sync::Arc;

    fn config(num_cells: usize) -> PackConfig {
        PackConfig::new(Arc::new(Model::nmc_pouch()), "nmc-pouch", num_cells)
    }

    /// A pack that draws everything there is to draw: random starts and temperatures,
    /// random ambients, cell-to-cell spread and observation noise, with auto-reset.
    fn drawing_config(num_cells: usize, seed: u64) -> PackConfig {
        let mut cfg = config(num_cells);
        cfg.seed = seed;
        cfg.initial = InitialSpec::Random {
            start: (Start::OcvV(3.5), Start::OcvV(3.7)),
            temp_k: Some((298.0, 305.0)),
        };
        cfg.ambient_temp_k_range = Some((283.15, 313.15));
        cfg.observe_ambient = true;
        cfg.variation.diffusivity_scale_spread = 0.05;
        cfg.variation.heat_generation_spread = 0.05;
        cfg.variation.film_resistance_spread_ohm_m2 = 0.001;
        cfg.noise.temp_std_k = 0.5;
        cfg.noise.soc_std = 0.01;
        cfg.soc_target = 0.4; // episodes end within a few steps: resets draw again
        cfg.auto_reset = true;
        cfg
    }

    /// Every value a pack's draws decide over `steps` steps at `current_a`, in order.
    fn drawn_values(pack: &mut Pack, steps: usize, current_a: f64) -> Vec<f64> {
        let units: Vec<usize> = (0..pack.num_units()).collect();
        let m = pack.measurements(&units);
        let mut values = pack.observations(&units);
        values.extend(m.soc.iter().chain(&m.temp_k).chain(&m.ambient_temp_k));
        for _ in 0..steps {
            let r = pack.step(&vec![current_a; units.len()]).unwrap();
            let m = &r.measurements;
            values.extend(r.observations.iter().chain(&r.final_observations));
            values.extend(m.soc.iter().chain(&m.voltage_v).chain(&m.temp_k));
            values.extend(r.reset_cells.iter().map(|&u| u as f64));
        }
        values
    }

    #[test]
    fn the_default_single_stream_draws_what_it_always_drew() {
        // A fingerprint of the draws of one pack as they were before per-cell streams
        // existed: the committed study and the tests that compare runs depend on them. The
        // values include the physics (observations carry the voltages): the constant is
        // renewed when the vector stepper's arithmetic changes in the last bits (last: exp
        // and exp_m1 from a table of 2^(j/64)).
        let mut pack = Pack::new(drawing_config(6, 7)).unwrap();
        let values = drawn_values(&mut pack, 6, 100.0);
        let fingerprint = values
            .iter()
            .fold(0u64, |h, v| h.rotate_left(5) ^ v.to_bits());
        assert_eq!(values.len(), 280, "7 auto-resets in 6 steps");
        assert_eq!(fingerprint, 0xf99a_2fe4_190d_9cf5);
    }

    #[test]
    fn packs_with_per_cell_streams_split_a_pack_exactly() {
        let mut strings = drawing_config(12, 3);
        strings.strings = Some(crate::SeriesStrings::of(3));
        // (configuration, cells in the first part): 16 cells as 8 + 8 and as 5 + 11, and
        // four strings of three as 6 + 6 cells.
        for (cfg, split) in [
            (drawing_config(16, 7), 8),
            (drawing_config(16, 7), 5),
            (strings, 6),
        ] {
            let with_first = |first: usize, cells: usize| {
                let mut c = cfg.clone();
                c.num_cells = cells;
                c.first_cell_index = Some(first as u64);
                Pack::new(c).unwrap()
            };
            let mut whole = with_first(0, cfg.num_cells);
            let mut parts = [
                with_first(0, split),
                with_first(split, cfg.num_cells - split),
            ];
            let (units, first_units) = (whole.num_units(), parts[0].num_units());
            let drawn = |m: &Measurements| {
                [
                    &m.soc,
                    &m.voltage_v,
                    &m.temp_k,
                    &m.ambient_temp_k,
                    &m.string_voltage_v,
                ]
                .map(|x| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>())
            };
            let joined = |a: &Measurements, b: &Measurements| {
                let (mut x, y) = (drawn(a), drawn(b));
                x.iter_mut().zip(y).for_each(|(x, y)| x.extend(y));
                x
            };
            let all: Vec<usize> = (0..units).collect();
            let (a_all, b_all): (Vec<usize>, Vec<usize>) = (
                (0..first_units).collect(),
                (0..units - first_units).collect(),
            );
            assert_eq!(
                drawn(&whole.measurements(&all)),
                joined(
                    &parts[0].measurements(&a_all),
                    &parts[1].measurements(&b_all)
                )
            );
            let mut observed = whole.observations(&all);
            assert_eq!(
                observed,
                [parts[0].observations(&a_all), parts[1].observations(&b_all)].concat()
            );
            let mut resets = 0;
            for k in 0..8 {
                let currents: Vec<f64> = (0..units)
                    .map(|u| 40.0 + 10.0 * ((u + k) % 7) as f64)
                    .collect();
                let w = whole.step(&currents).unwrap();
                let a = parts[0].step(&currents[..first_units]).unwrap();
                let b = parts[1].step(&currents[first_units..]).unwrap();
                assert_eq!(w.observations, [a.observations, b.observations].concat());
                assert_eq!(
                    w.final_observations,
                    [a.final_observations, b.final_observations].concat()
                );
                let shifted = b.reset_cells.iter().map(|u| u + first_units);
                assert_eq!(
                    w.reset_cells,
                    a.reset_cells
                        .iter()
                        .copied()
                        .chain(shifted)
                        .collect::<Vec<_>>()
                );
                assert_eq!(w.rewards, [a.rewards, b.rewards].concat());
                assert_eq!(
                    drawn(&w.measurements),
                    joined(&a.measurements, &b.measurements),
                    "step {k}"
                );
                resets += w.reset_cells.len();
                observed.extend(w.observations);
            }
            assert!(resets >= 4, "resets draw again: {resets}");
            // The streams are the cells' own, not the pack's, and follow the seed.
            let mut single = cfg.clone();
            single.first_cell_index = None;
            assert_ne!(
                Pack::new(single).unwrap().observations(&all),
                observed[..units * cfg.observation_size()]
            );
            let mut other_seed = cfg.clone();
            other_seed.first_cell_index = Some(0);
            other_seed.seed += 1;
            assert_ne!(
                Pack::new(other_seed).unwrap().observations(&all),
                observed[..units * cfg.observation_size()]
            );
        }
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
    fn a_cancelled_step_moves_nothing_and_the_pack_refuses_until_wholly_reset() {
        let mut pack = Pack::new(config(40)).unwrap();
        let before: Vec<Vec<f64>> = (0..40).map(|i| pack.batch.state(i).to_vec()).collect();
        let cancel = Cancel::default();
        cancel.cancel();
        assert_eq!(pack.step_or_cancel(&[50.0; 40], &cancel), Ok(None));
        for (i, b) in before.iter().enumerate() {
            assert_eq!(pack.batch.state(i), b.as_slice(), "cell {i} moved");
        }
        assert_eq!(pack.steps(), 0);
        let why = pack
            .interrupted()
            .expect("the pack knows it was interrupted");
        assert!(
            why.contains("step 1") && why.contains("reset every cell"),
            "{why}"
        );
        assert_eq!(pack.step(&[50.0; 40]), Err(InvalidRequest(why)));
        pack.reset(&[0, 1], None).unwrap();
        assert!(
            pack.interrupted().is_some(),
            "a partial reset does not heal it"
        );
        let all: Vec<usize> = (0..40).collect();
        pack.reset(&all, None).unwrap();
        assert_eq!(pack.interrupted(), None);
        assert_eq!(pack.step(&[50.0; 40]).unwrap().step, 1);
    }

    #[test]
    fn a_step_records_the_time_of_its_physics() {
        let mut pack = Pack::new(config(2)).unwrap();
        assert_eq!(
            pack.last_physics_time(),
            Duration::ZERO,
            "nothing stepped yet"
        );
        let started = Instant::now();
        pack.step(&[50.0, 0.0]).unwrap();
        let physics = pack.last_physics_time();
        assert!(physics > Duration::ZERO && physics <= started.elapsed());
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

    fn string_config(num_cells: usize, cells_per_string: usize) -> PackConfig {
        let mut cfg = config(num_cells);
        cfg.strings = Some(crate::SeriesStrings::of(cells_per_string));
        cfg
    }

    #[test]
    fn a_string_of_identical_cells_is_one_cell() {
        // Two strings of four identical cells against two single cells, at the same currents:
        // every cell is the single cell bit for bit (same current, state and ageing), so is the
        // reward; the string's voltage is the sum of four equal terms.
        let mut one = config(2);
        one.observation = ObservationMode::Outputs;
        one.soc_target = 0.45;
        one.max_voltage_v = 4.0; // the 1.8C string breaks it: the voltage term is exercised
        let mut string = one.clone();
        string.num_cells = 8;
        string.strings = Some(crate::SeriesStrings::of(4));
        let (mut a, mut b) = (Pack::new(one).unwrap(), Pack::new(string).unwrap());
        assert_eq!(b.config().observation_size(), 4);
        let (mut over_voltage, mut finished) = (false, false);
        for _ in 0..12 {
            let currents = [111.0, 40.0];
            let (ra, rb) = (a.step(&currents).unwrap(), b.step(&currents).unwrap());
            let (ma, mb) = (&ra.measurements, &rb.measurements);
            for u in 0..2 {
                for k in 0..4 {
                    let i = 4 * u + k;
                    assert_eq!(mb.soc[i].to_bits(), ma.soc[u].to_bits(), "cell {i}");
                    assert_eq!(mb.voltage_v[i].to_bits(), ma.voltage_v[u].to_bits());
                    assert_eq!(mb.temp_k[i].to_bits(), ma.temp_k[u].to_bits());
                }
                // Three roundings of a sum of positive terms near 4 V: within 3 ulp of 4 V.
                let sum = mb.string_voltage_v[u];
                assert!((sum - 4.0 * ma.voltage_v[u]).abs() <= 3.0 * f64::EPSILON * 16.0);
                assert_eq!(rb.rewards[u].to_bits(), ra.rewards[u].to_bits());
                assert_eq!(rb.terminated[u], ra.terminated[u]);
                // The BMS view: [min_soc, mean_soc, max_v, max_t] of equal cells.
                let view = &rb.observations[4 * u..4 * u + 4];
                let cell = &ra.observations[3 * u..3 * u + 3];
                assert_eq!((view[0], view[2], view[3]), (cell[0], cell[1], cell[2]));
                assert!((view[1] - cell[0]).abs() <= f64::EPSILON);
                over_voltage |= ma.voltage_violation_v[u] > 0.0;
            }
            assert!(
                ma.string_voltage_v.is_empty(),
                "independent cells have no strings"
            );
            finished |= ra.terminated[0];
        }
        assert!(
            over_voltage && finished,
            "both the penalty and the target are exercised"
        );
    }

    #[test]
    fn with_spread_the_worst_cell_ends_the_charge_and_sets_the_reward() {
        let mut cfg = string_config(6, 6);
        cfg.variation.diffusivity_scale_spread = 0.3;
        cfg.variation.heat_generation_spread = 0.3;
        cfg.variation.film_resistance_spread_ohm_m2 = 0.02;
        cfg.initial = InitialSpec::Fixed(
            (0..6)
                .map(|i| CellStart {
                    start: Start::Soc(0.3 + 0.01 * i as f64), // an unbalanced string
                    temp_k: None,
                })
                .collect(),
        );
        cfg.soc_target = 0.5;
        cfg.max_voltage_v = 3.95;
        cfg.seed = 11;
        let mut mean = cfg.clone();
        mean.strings.as_mut().unwrap().termination = crate::StringTermination::MeanSoc;
        let run = |cfg: PackConfig| {
            let mut pack = Pack::new(cfg).unwrap();
            (1..)
                .find_map(|k| {
                    let r = pack.step(&[80.0]).unwrap();
                    let m = &r.measurements;
                    let max = |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max);
                    let low_soc = m.soc.iter().copied().fold(f64::MAX, f64::min);
                    let expected = -100.0 * (max(&m.voltage_v) - 3.95).max(0.0)
                        + -5.0 * (max(&m.temp_k) - 320.15).max(0.0)
                        + if r.terminated[0] { 0.0 } else { -0.1 };
                    assert_eq!(r.rewards[0], expected, "step {k}");
                    assert_eq!(m.current_a, vec![80.0; 6], "one current for the string");
                    r.terminated[0].then(|| (k, low_soc, m.soc.clone(), max(&m.voltage_v)))
                })
                .unwrap()
        };
        let (steps, low_soc, socs, max_v) = run(cfg);
        assert!(
            low_soc >= 0.5 && max_v > 3.95,
            "the worst cell set the penalty"
        );
        assert!(
            socs.iter().filter(|&&s| s > 0.5 + 0.01).count() >= 3,
            "the other cells passed the target before the lowest reached it: {socs:?}"
        );
        let (mean_steps, mean_low, ..) = run(mean);
        assert!(
            mean_steps < steps && mean_low < 0.5,
            "the mean finishes first"
        );
    }

    #[test]
    fn a_fault_of_any_cell_ends_the_strings_episode() {
        let mut cfg = string_config(4, 2);
        // Cell 3 has lost most of its anode: a 1.8C minute takes what is left past full.
        let worn = Ageing {
            active_material_loss_n: 0.95,
            ..Ageing::default()
        };
        cfg.ageing = vec![
            Ageing::default(),
            Ageing::default(),
            Ageing::default(),
            worn,
        ];
        let mut pack = Pack::new(cfg).unwrap();
        let r = pack.step(&[111.0, 111.0]).unwrap();
        assert_eq!(r.faults.iter().map(|f| f.0).collect::<Vec<_>>(), vec![3]);
        assert_eq!(
            (r.terminated.clone(), r.faulted.clone()),
            (vec![false, true], vec![false, true])
        );
        assert_eq!(r.rewards[1], -20.0);
        // Only the faulted string stops; its healthy cell stays where the fault left it.
        let before = pack.batch.state(2).to_vec();
        let r = pack.step(&[111.0, 111.0]).unwrap();
        assert_eq!((r.rewards[1], r.terminated[1]), (0.0, true));
        assert_eq!(pack.batch.state(2), before.as_slice());
        assert!(r.faults.is_empty(), "a fault is reported once");
    }

    #[test]
    fn thermal_coupling_keeps_the_heat_and_zero_is_uncoupled() {
        let mut cfg = string_config(8, 8);
        cfg.variation.heat_generation_spread = 0.9;
        cfg.seed = 2;
        let mut zero = cfg.clone();
        zero.strings.as_mut().unwrap().coupling_w_per_k = 0.0;
        let mut coupled = cfg.clone();
        coupled.strings.as_mut().unwrap().coupling_w_per_k = 5.0;
        let step = |c: &PackConfig| Pack::new(c.clone()).unwrap().step(&[111.0]).unwrap();
        let (plain, zero, coupled) = (step(&cfg), step(&zero), step(&coupled));
        assert_eq!(
            plain, zero,
            "zero conductance: bit for bit the uncoupled string"
        );
        let (t0, t1) = (&plain.measurements.temp_k, &coupled.measurements.temp_k);
        let (sum0, sum1): (f64, f64) = (t0.iter().sum(), t1.iter().sum());
        // The same electrochemical step, then an exchange that keeps sum C T: round-off only.
        assert!((sum1 - sum0).abs() < 1e-10 * sum0, "{sum0} vs {sum1}");
        let spread = |t: &[f64]| {
            t.iter().copied().fold(f64::MIN, f64::max) - t.iter().copied().fold(f64::MAX, f64::min)
        };
        assert!(
            spread(t0) > 0.1 && spread(t1) < spread(t0),
            "{t0:?} vs {t1:?}"
        );
        // The outputs follow the new temperatures (re-evaluated, not just relabelled).
        assert_ne!(plain.measurements.voltage_v, coupled.measurements.voltage_v);
    }

    #[test]
    fn strings_draw_one_random_start_and_ambient_each_and_reset_by_string() {
        let mut cfg = string_config(6, 3);
        cfg.seed = 4;
        cfg.ambient_temp_k_range = Some((283.15, 313.15));
        cfg.initial = InitialSpec::Random {
            start: (Start::Soc(0.2), Start::Soc(0.4)),
            temp_k: None,
        };
        cfg.observe_ambient = true;
        let mut pack = Pack::new(cfg).unwrap();
        let m = pack.measurements(&[0, 1]);
        assert_eq!(m.string_voltage_v.len(), 2);
        for u in 0..2 {
            let s = &m.soc[3 * u..3 * u + 3];
            assert!(s.iter().all(|&x| x == s[0]), "balanced at the start: {s:?}");
            let a = &m.ambient_temp_k[3 * u..3 * u + 3];
            assert!(a.iter().all(|&x| x == a[0]));
        }
        assert_ne!(m.soc[0], m.soc[3], "one draw per string");
        let obs = pack.observations(&[1]);
        assert_eq!(obs.len(), 5);
        assert_eq!(obs[4], m.ambient_temp_k[3], "the string's ambient last");
        assert!(pack.reset(&[2], None).unwrap_err().0.contains("string 2"));
        assert!(pack
            .checked_currents(&[1.0; 6])
            .unwrap_err()
            .0
            .contains("charge_current_a: expected 2 currents, one per string"));
    }

    #[test]
    fn fixed_starts_may_be_given_per_string() {
        let mut cfg = string_config(6, 3);
        let at = |soc| CellStart {
            start: Start::Soc(soc),
            temp_k: None,
        };
        cfg.initial = InitialSpec::Fixed(vec![at(0.3), at(0.5)]);
        let pack = Pack::new(cfg.clone()).unwrap();
        let soc = pack.measurements(&[0, 1]).soc;
        // The SOC read back from the stoichiometry: within round-off of the start.
        let expected = [0.3, 0.3, 0.3, 0.5, 0.5, 0.5];
        assert!(
            soc.iter().zip(expected).all(|(a, b)| (a - b).abs() < 1e-12),
            "{soc:?}"
        );
        cfg.initial = InitialSpec::Fixed(vec![at(0.3); 4]);
        let e = Pack::new(cfg).unwrap_err().0;
        assert!(e.contains("one per string (2)"), "{e}");
    }

    #[test]
    fn every_cell_observation_lists_the_cells_in_order() {
        let mut cfg = string_config(4, 2);
        cfg.strings.as_mut().unwrap().observation = crate::StringObservation::EveryCell;
        cfg.observation = ObservationMode::Outputs;
        assert_eq!(cfg.observation_size(), 6);
        let mut pack = Pack::new(cfg).unwrap();
        let r = pack.step(&[50.0, 0.0]).unwrap();
        let m = &r.measurements;
        for i in 0..4 {
            assert_eq!(
                &r.observations[3 * i..3 * i + 3],
                &[m.soc[i], m.voltage_v[i], m.temp_k[i]]
            );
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
