//! The training loop, in the order the paper writes it: act with noise, step the pack,
//! store transitions, update from random minibatches; evaluate without noise on a schedule.

use crate::checkpoint::{self, LoopState, Saved};
use crate::config::{aged_cell, CellPreset, TrainConfig};
use crate::ddpg::learner::Learner;
use crate::ddpg::optim::FlushSubnormals;
use crate::ddpg::replay::{Batch, ReplayBuffer, Transition};
use crate::env::{self, Observer, PackEnv, Server};
use crate::reconnect::{PackHistory, Plant, RetryPolicy, Stepped};
use crate::selection::{policy_dir, Selection};
use anyhow::{Context, Result};
use battery_proto::v1 as pb;
use rand::{rngs::StdRng, SeedableRng};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Where training starts from and where it writes.
#[derive(Debug, Clone)]
pub struct RunPaths {
    /// The plant servers: the training cells split across them; the first also runs the
    /// evaluations and baselines.
    pub servers: Vec<Server>,
    /// Run directory.
    pub out: PathBuf,
    /// Checkpoint directory to start the networks from.
    pub init_from: Option<PathBuf>,
    /// Resume the run in `out` exactly from its last resume checkpoint.
    pub resume: bool,
    /// How long to wait for a plant server that went away.
    pub retry: RetryPolicy,
    /// Draw a progress bar on stderr (off when several runs share the terminal).
    pub progress_bar: bool,
}

impl RunPaths {
    /// The first plant server: evaluations and baselines run on it.
    pub fn server(&self) -> &Server {
        &self.servers[0]
    }
}

/// One row of `metrics.csv`: a training episode, with the latest evaluation beside it.
/// Fields before the first evaluation are NaN.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct EpisodeRow {
    /// Training episodes completed, this one included.
    pub episode: usize,
    /// Its return (with exploration noise).
    pub train_return: f64,
    /// Its charge time, s (NaN when it did not reach the SOC target).
    pub train_charge_time_s: f64,
    /// Mean noise-free return over the evaluation set, at the latest evaluation.
    pub test_return: f64,
    /// Validation episode's return.
    pub validation_return: f64,
    /// Largest voltage excess over the evaluation set, V.
    pub max_voltage_violation_v: f64,
    /// Largest temperature excess over the evaluation set, K.
    pub max_temp_violation_k: f64,
    /// Largest plating violation (volts below the limit) over the evaluation set, V
    /// (NaN when read from a metrics.csv written before the column existed).
    #[serde(default = "nan")]
    pub max_plating_violation_v: f64,
    /// Validation charge time, s (NaN when the target was not reached).
    pub charge_time_s: f64,
    /// Mean critic loss over the updates since the previous evaluation.
    pub critic_loss: f64,
    /// Mean actor output before tanh on a replay minibatch, at the latest evaluation.
    pub pre_tanh_mean: f64,
    /// Fraction of that minibatch where the actor is saturated (|pre-tanh| > 2).
    pub saturated_frac: f64,
    /// Mean Q(s, mu(s)) on that minibatch.
    pub q_mean: f64,
    /// Mean dQ/da at the policy's actions on that minibatch.
    pub dq_da_mean: f64,
    /// Wall-clock time since the start, s.
    pub wall_s: f64,
    /// Episodes cut short so far by a lost plant server (not counted in `episode`, their
    /// transitions taken out of the replay buffer).
    #[serde(default)]
    pub cut_episodes: u64,
}

fn nan() -> f64 {
    f64::NAN
}

/// One row of `evaluations.csv`: how one start of the evaluation set did at one evaluation,
/// the scores a policy is selected on, start by start.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct StartRow {
    /// Training episodes completed when the policy was evaluated.
    pub episode: usize,
    /// The start's place in the evaluation set (0: the validation start).
    pub start: usize,
    /// Its ambient, K.
    pub ambient_k: f64,
    /// Its open-circuit voltage, V.
    pub ocv_v: f64,
    /// Its noise-free return.
    #[serde(rename = "return")]
    pub episode_return: f64,
    /// Whether it exceeded a limit (voltage, temperature or plating).
    pub violated: bool,
}

impl StartRow {
    /// The rows of evaluation `ev` of the evaluation set `starts`, after `episode` episodes.
    pub fn of(ev: &Evaluation, starts: &[EvalCell], episode: usize) -> Vec<StartRow> {
        starts
            .iter()
            .zip(&ev.returns)
            .zip(&ev.violated)
            .enumerate()
            .map(|(start, ((cell, &episode_return), &violated))| StartRow {
                episode,
                start,
                ambient_k: cell.ambient.temp_k(),
                ocv_v: cell.ocv_v,
                episode_return,
                violated,
            })
            .collect()
    }
}

/// The outcome of one noise-free evaluation.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct Evaluation {
    /// Return of each evaluation cell (cell 0 is the validation condition).
    pub returns: Vec<f64>,
    /// Mean return.
    pub mean_return: f64,
    /// Largest voltage excess of any cell, V.
    pub max_voltage_violation_v: f64,
    /// Largest temperature excess of any cell, K.
    pub max_temp_violation_k: f64,
    /// Largest plating violation (volts below the limit) of any cell, V.
    pub max_plating_violation_v: f64,
    /// Validation charge time, s (NaN if not reached).
    pub charge_time_s: f64,
    /// Validation trajectory: t_s, current_a, voltage_v, temp_k, soc per step (t = 0 first).
    pub trajectory: Vec<[f64; 5]>,
    /// Mean return over the held-out starts: every start but the validation one (the
    /// validation start itself when there is no other). Policies are selected on it.
    pub held_out_return: f64,
    /// Whether any held-out start exceeded a limit (voltage, temperature or plating).
    pub held_out_violated: bool,
    /// Whether each evaluation cell exceeded a limit, in the order of `returns` (empty in
    /// evaluations written before it was recorded).
    #[serde(default)]
    pub violated: Vec<bool>,
}

/// Observations per probe of the networks at each evaluation.
const PROBE_BATCH: usize = 256;

impl Evaluation {
    /// The placeholder before the first evaluation: every statistic NaN.
    pub fn not_yet() -> Self {
        Self {
            mean_return: f64::NAN,
            max_voltage_violation_v: f64::NAN,
            max_temp_violation_k: f64::NAN,
            max_plating_violation_v: f64::NAN,
            charge_time_s: f64::NAN,
            held_out_return: f64::NAN,
            ..Default::default()
        }
    }

    /// Fills the statistics over the cells (mean and held-out return, held-out violation)
    /// from `returns` and `violated`.
    fn summarise(&mut self) {
        let n = self.returns.len();
        self.mean_return = self.returns.iter().sum::<f64>() / n as f64;
        let held_out = if n > 1 { 1..n } else { 0..1 };
        self.held_out_return =
            self.returns[held_out.clone()].iter().sum::<f64>() / held_out.len() as f64;
        self.held_out_violated = self.violated[held_out].iter().any(|&v| v);
    }

    /// One evaluation of the starts of `parts`, in their order: the validation charge
    /// (time and trajectory) is the first part's, the largest excesses are over every part,
    /// and the statistics are taken over every cell as if they were one pack.
    pub fn join(parts: Vec<Evaluation>) -> Result<Evaluation> {
        let mut parts = parts.into_iter();
        let mut ev = parts.next().context("no evaluation pack")?;
        for part in parts {
            ev.returns.extend(part.returns);
            ev.violated.extend(part.violated);
            ev.max_voltage_violation_v =
                ev.max_voltage_violation_v.max(part.max_voltage_violation_v);
            ev.max_temp_violation_k = ev.max_temp_violation_k.max(part.max_temp_violation_k);
            ev.max_plating_violation_v =
                ev.max_plating_violation_v.max(part.max_plating_violation_v);
        }
        ev.summarise();
        Ok(ev)
    }
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Validation charge time of the final policy, s.
    pub charge_time_s: f64,
    /// Validation return of the final policy.
    pub test_return: f64,
    /// Training episodes completed when the final policy (the one selected on the held-out
    /// starts, see `selection.rs`) was evaluated.
    pub policy_episode: usize,
    /// Validation charge time of the last networks, s (NaN if not reached).
    pub last_charge_time_s: f64,
    /// Mean return over the evaluation set.
    pub mean_test_return: f64,
    /// Largest voltage excess over the evaluation set, V.
    pub max_voltage_violation_v: f64,
    /// Largest temperature excess over the evaluation set, K.
    pub max_temp_violation_k: f64,
    /// Largest plating violation (volts below the limit) over the evaluation set, V.
    pub max_plating_violation_v: f64,
    /// Training episodes.
    pub episodes: usize,
    /// Wall-clock time of the run, s.
    pub wall_s: f64,
    /// Gradient updates made.
    pub updates: u64,
    /// Mean cost of one update, ms.
    pub update_ms: f64,
    /// Mean cost of one environment (pack) step over gRPC, ms.
    pub env_step_ms: f64,
    /// Time in the evaluations, network probes and checkpoints, s.
    pub evaluation_s: f64,
}

/// The pack request of a run: `cells` units (cells, or strings of `cfg.series` cells) of
/// the configured preset, spread, limits and observation; `ambient` is the random ambient
/// range (training) or a fixed ambient, K.
pub fn pack_request(
    cfg: &TrainConfig,
    cells: u32,
    initial: pb::InitialConditions,
    auto_reset: bool,
    seed: u64,
    ambient: Ambient,
) -> pb::CreatePackRequest {
    let (ambient_temp_k, ambient_temp_k_range) = match ambient {
        Ambient::Default => (None, None),
        Ambient::Fixed(k) => (Some(k), None),
        Ambient::Random([min, max]) => (None, Some(pb::Range { min, max })),
    };
    pb::CreatePackRequest {
        ambient_temp_k,
        ambient_temp_k_range,
        observe_ambient: cfg.observe_ambient(),
        constraints: cfg.plating_limit_v.map(|v| pb::Constraints {
            min_plating_overpotential_v: Some(v),
            ..Default::default()
        }),
        reward: cfg.plating_limit_v.map(|_| pb::RewardWeights {
            plating_weight_per_v: Some(cfg.plating_weight_per_v),
            ..Default::default()
        }),
        num_cells: cells * cfg.cells_per_unit(),
        topology: (cfg.series > 0).then(|| pb::Topology {
            cells_per_string: cfg.series,
            ..Default::default()
        }),
        variation: Some(pb::CellVariation {
            diffusivity_scale_spread: cfg.diffusivity_spread,
            heat_generation_spread: cfg.heat_spread,
            film_resistance_spread_ohm_m2: cfg.film_resistance_spread_ohm_m2,
        }),
        initial: Some(initial),
        ageing: match cfg.cell {
            CellPreset::Fresh => vec![],
            CellPreset::Aged => vec![aged_cell()],
        },
        control_step_s: Some(cfg.control_step_s),
        observation: cfg.obs.proto() as i32,
        auto_reset,
        seed,
        ..Default::default()
    }
}

/// The ambient temperature of a pack.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ambient {
    /// The plant's default (25 °C).
    Default,
    /// One ambient for every cell, K.
    Fixed(f64),
    /// Drawn per cell and episode from `[min, max]`, K.
    Random([f64; 2]),
}

impl Ambient {
    /// The ambient, K (the range's midpoint for a random one).
    pub fn temp_k(self) -> f64 {
        match self {
            Ambient::Default => battery_plant::config::DEFAULT_AMBIENT_K,
            Ambient::Fixed(k) => k,
            Ambient::Random([min, max]) => 0.5 * (min + max),
        }
    }
}

/// One start of the evaluation set: a relaxed cell at `ocv_v` and `temp_k`, under `ambient`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalCell {
    /// Open-circuit voltage, V.
    pub ocv_v: f64,
    /// Initial temperature, K.
    pub temp_k: f64,
    /// The cell's ambient.
    pub ambient: Ambient,
}

/// The fixed evaluation set: the validation start at the plant's ambient, then the held-out
/// starts. Without an ambient range: `eval_random_cells` starts drawn once from the seed, as
/// in training (OCV and temperature uniform in the authors' ranges), under the plant's
/// ambient. Over an ambient range, so that the policy is selected over the starts it trains
/// on: the grid of `eval_random_cells` ambients by as many OCVs, the midpoints of that many
/// equal parts of the ambient range and of the authors' OCV range (see [`midpoints`]), each
/// cell at its ambient as in training; ambient by ambient, OCV by OCV.
pub fn evaluation_starts(cfg: &TrainConfig) -> Vec<EvalCell> {
    use rand::Rng;
    let n = cfg.eval_random_cells;
    let (ocv_lo, ocv_hi) = env::AUTHORS_OCV_V;
    let mut starts = vec![EvalCell {
        ocv_v: cfg.validation_ocv_v,
        temp_k: cfg.validation_temp_k,
        ambient: Ambient::Default,
    }];
    match cfg.ambient_k_range {
        None => {
            let mut rng = StdRng::seed_from_u64(cfg.seed ^ 0xe7a1);
            let (t_lo, t_hi) = env::AUTHORS_T0_K;
            starts.extend((0..n).map(|_| EvalCell {
                ocv_v: rng.gen_range(ocv_lo..=ocv_hi),
                temp_k: rng.gen_range(t_lo..=t_hi),
                ambient: Ambient::Default,
            }));
        }
        Some(range) => {
            let ocvs_v = midpoints([ocv_lo, ocv_hi], n);
            for ambient_k in midpoints(range, n) {
                starts.extend(ocvs_v.iter().map(|&ocv_v| EvalCell {
                    ocv_v,
                    temp_k: ambient_k,
                    ambient: Ambient::Fixed(ambient_k),
                }));
            }
        }
    }
    starts
}

/// The midpoints of `n` equal parts of `[min, max]` (for 10-40 °C and 4 parts: 13.75,
/// 21.25, 28.75 and 36.25 °C; for 3.5-3.7 V: 3.525, 3.575, 3.625 and 3.675 V).
pub fn midpoints([min, max]: [f64; 2], n: usize) -> Vec<f64> {
    let width = (max - min) / n as f64;
    (0..n).map(|k| min + (k as f64 + 0.5) * width).collect()
}

/// The evaluation packs of a run: one per run of consecutive evaluation starts that share
/// an ambient (a pack has one fixed ambient), in the order of the starts. Without an
/// ambient range that is one pack of every start.
pub fn evaluation_packs(cfg: &TrainConfig) -> Vec<pb::CreatePackRequest> {
    evaluation_starts(cfg)
        .chunk_by(|a, b| a.ambient == b.ambient)
        .map(|cells| {
            let starts: Vec<(f64, f64)> = cells.iter().map(|c| (c.ocv_v, c.temp_k)).collect();
            pack_request(
                cfg,
                cells.len() as u32,
                env::fixed_initial(&starts),
                false,
                cfg.seed,
                cells[0].ambient,
            )
        })
        .collect()
}

/// Runs the policy without noise from every start of one pack until each episode ends.
pub async fn evaluate(
    learner: &Learner,
    env: &mut PackEnv,
    observer: &Observer,
) -> Result<Evaluation> {
    let (n, s) = (env.num_units(), env.cells_per_unit());
    let reset = env.reset_all().await?;
    let start = worst_cells(
        &reset.measurements.context("reset without measurements")?,
        s,
    );
    let mut raw = reset.observations;
    let mut done = vec![false; n];
    let mut ev = Evaluation {
        returns: vec![0.0; n],
        violated: vec![false; n],
        charge_time_s: f64::NAN,
        ..Default::default()
    };
    let obs_size = raw.len() / n;
    let mut norm = Vec::new();
    // t = 0: the relaxed initial state.
    ev.trajectory
        .push([0.0, 0.0, start.voltage_v[0], start.temp_k[0], start.soc[0]]);
    debug_assert_eq!(start.voltage_v.len(), n);
    while done.iter().any(|d| !d) {
        norm.clear();
        observer.normalise(&raw, &mut norm);
        let actions = learner.act(&norm);
        let currents: Vec<f64> = (0..n)
            .map(|i| {
                if done[i] {
                    0.0
                } else {
                    env.current_for(actions[i] as f64)
                }
            })
            .collect();
        let r = env.step(currents).await?;
        let m = &worst_cells(
            r.measurements
                .as_ref()
                .context("step without measurements")?,
            s,
        );
        for (i, finished) in done.iter_mut().enumerate() {
            if *finished {
                continue;
            }
            ev.returns[i] += r.rewards[i];
            ev.max_voltage_violation_v = ev.max_voltage_violation_v.max(m.voltage_violation_v[i]);
            ev.max_temp_violation_k = ev.max_temp_violation_k.max(m.temp_violation_k[i]);
            let plating_v = m.plating_violation_v.get(i).copied().unwrap_or(0.0);
            ev.max_plating_violation_v = ev.max_plating_violation_v.max(plating_v);
            ev.violated[i] |=
                m.voltage_violation_v[i] > 0.0 || m.temp_violation_k[i] > 0.0 || plating_v > 0.0;
            if i == 0 {
                ev.trajectory.push([
                    m.episode_time_s[0],
                    m.current_a[0],
                    m.voltage_v[0],
                    m.temp_k[0],
                    m.soc[0],
                ]);
            }
            if r.terminated[i] || r.truncated[i] {
                *finished = true;
                if i == 0 && r.terminated[0] && r.status[0] == pb::CellStatus::Ok as i32 {
                    ev.charge_time_s = m.episode_time_s[0];
                }
            }
        }
        raw = r.observations;
        debug_assert_eq!(raw.len(), n * obs_size);
    }
    ev.summarise();
    Ok(ev)
}

/// Runs the policy on each evaluation pack (see [`evaluation_packs`]) and joins the
/// outcomes into one evaluation of all their starts, in order.
pub async fn evaluate_packs(
    learner: &Learner,
    envs: &mut [PackEnv],
    observer: &Observer,
) -> Result<Evaluation> {
    let mut parts = Vec::with_capacity(envs.len());
    for env in envs {
        parts.push(evaluate(learner, env, observer).await?);
    }
    Evaluation::join(parts)
}

/// Each unit's worst cell, quantity by quantity, as measurements of one entry per unit: the
/// highest voltage, temperature and excesses, the lowest SOC (the cell that ends the charge)
/// and the string's current and episode time. Units of one cell are passed through.
pub fn worst_cells(m: &pb::Measurements, cells_per_unit: usize) -> pb::Measurements {
    if cells_per_unit == 1 {
        return m.clone();
    }
    let by_unit = |v: &[f64], high: bool| -> Vec<f64> {
        v.chunks(cells_per_unit)
            .map(|c| {
                let it = c.iter().copied();
                if high {
                    it.fold(f64::NEG_INFINITY, f64::max)
                } else {
                    it.fold(f64::INFINITY, f64::min)
                }
            })
            .collect()
    };
    let first = |v: &[f64]| v.iter().step_by(cells_per_unit).copied().collect();
    pb::Measurements {
        voltage_v: by_unit(&m.voltage_v, true),
        temp_k: by_unit(&m.temp_k, true),
        soc: by_unit(&m.soc, false),
        current_a: first(&m.current_a),
        plating_overpotential_v: by_unit(&m.plating_overpotential_v, false),
        voltage_violation_v: by_unit(&m.voltage_violation_v, true),
        temp_violation_k: by_unit(&m.temp_violation_k, true),
        episode_time_s: first(&m.episode_time_s),
        episode_steps: m
            .episode_steps
            .iter()
            .step_by(cells_per_unit)
            .copied()
            .collect(),
        plating_violation_v: by_unit(&m.plating_violation_v, true),
        ambient_temp_k: first(&m.ambient_temp_k),
        string_voltage_v: m.string_voltage_v.clone(),
    }
}

/// Trains a policy as configured; writes the run directory; returns the summary and the
/// final policy's evaluation.
pub async fn train(cfg: &TrainConfig, paths: &RunPaths) -> Result<(Summary, Evaluation)> {
    std::fs::create_dir_all(&paths.out)
        .with_context(|| format!("cannot create {}", paths.out.display()))?;
    let _subnormals = FlushSubnormals::on_this_thread();
    let observer = Observer::for_run(cfg);
    let mut learner = Learner::new(cfg.learner, observer.dim(), cfg.seed)?;
    let resuming = Instant::now();
    let resumed = if paths.resume {
        Some(checkpoint::restore(
            &paths.out,
            cfg,
            &mut learner,
            observer.dim(),
        )?)
    } else {
        if let Some(dir) = &paths.init_from {
            learner.load(&policy_dir(dir))?;
        }
        None
    };
    let inherited_replay = match (&paths.init_from, paths.resume) {
        (Some(dir), false) if cfg.init_replay => {
            Some(checkpoint::inherited_replay(dir, cfg, observer.dim())?)
        }
        _ => None,
    };
    let mut selection = Selection::open(&paths.out, paths.resume)?;
    std::fs::write(paths.out.join("config.toml"), toml::to_string_pretty(cfg)?)?;

    // Over an ambient range each cell starts at its ambient; otherwise at the authors' T0.
    let (initial, ambient) = match cfg.ambient_k_range {
        Some(range) => (env::random_ocv_initial(None), Ambient::Random(range)),
        None => (
            env::random_ocv_initial(Some(env::AUTHORS_T0_K)),
            Ambient::Default,
        ),
    };
    let train_req = pb::CreatePackRequest {
        first_cell_index: cfg.cell_streams.then_some(0),
        ..pack_request(cfg, cfg.cells, initial, true, cfg.seed, ambient)
    };
    let eval_reqs = evaluation_packs(cfg);
    let (history, restarts) = resumed.as_ref().map_or_else(
        || {
            (
                PackHistory {
                    seed: cfg.seed,
                    currents_a: vec![],
                },
                0,
            )
        },
        |(saved, _)| (saved.history.clone(), saved.restarts),
    );
    let (mut plant, mut raw) = Plant::open(
        &paths.servers,
        paths.retry,
        train_req,
        eval_reqs,
        history,
        restarts,
    )
    .await?;
    let (n, cells_per_unit) = (plant.num_units(), plant.cells_per_unit());
    let obs_size = raw.len() / n;
    let obs_dim = observer.dim();
    anyhow::ensure!(
        obs_size == observer.raw_dim(),
        "the server sends {obs_size} values per observation, {} expected",
        observer.raw_dim()
    );
    let (saved, mut buffer) = match resumed {
        Some((saved, buffer)) => {
            anyhow::ensure!(
                saved.raw == raw,
                "the plant server did not recreate the training pack as checkpointed (another \
                 build of battery-sim?): resume needs the same server"
            );
            eprintln!(
                "ddpg-agent: resumed at episode {}: {} steps of the training pack replayed, \
                 {:.1} s in all",
                saved.state.episodes,
                saved.history.currents_a.len() / n,
                resuming.elapsed().as_secs_f64()
            );
            checkpoint::truncate_metrics(&paths.out.join("metrics.csv"), saved.metrics_bytes)?;
            if saved.evaluations_bytes > 0 {
                checkpoint::truncate_metrics(
                    &paths.out.join(EVALUATIONS_FILE),
                    saved.evaluations_bytes,
                )?;
            }
            (Some(saved), buffer)
        }
        None => (
            None,
            inherited_replay.unwrap_or_else(|| ReplayBuffer::new(cfg.replay_capacity, obs_dim)),
        ),
    };
    let appending = saved.as_ref().is_some_and(|s| s.metrics_bytes > 0);
    let appending_evaluations = saved.as_ref().is_some_and(|s| s.evaluations_bytes > 0);
    let LoopState {
        mut episodes,
        // Counted by the learner, which the checkpoint's restore set to it.
        updates: _,
        mut rng,
        mut probe_rng,
        mut noise,
        mut episode_return,
        mut open_episodes,
        mut last_eval,
        mut last_probe,
        mut critic_loss_sum,
        mut critic_losses,
        mut last_critic_loss,
        mut cut_episodes,
    } = saved.map_or_else(|| LoopState::fresh(cfg, n), |s| s.state);
    let mut batch = Batch::default();

    let metrics_path = paths.out.join("metrics.csv");
    let mut metrics = csv_writer(&metrics_path, appending)?;
    let evaluations_path = paths.out.join(EVALUATIONS_FILE);
    let mut evaluations = csv_writer(&evaluations_path, appending_evaluations)?;
    let starts = evaluation_starts(cfg);
    let mut probe_batch = Batch::default();

    let started = Instant::now();
    let (mut update_s, mut env_s, mut env_steps) = (0.0, 0.0, 0u64);
    let mut evaluation_s = 0.0;
    let mut checkpoint_due = false;
    let (mut norm, mut next_norm) = (Vec::new(), Vec::new());
    let progress = Progress::new(cfg.episodes, paths.progress_bar);
    while episodes < cfg.episodes {
        norm.clear();
        observer.normalise(&raw, &mut norm);
        let policy = learner.act(&norm);
        let actions: Vec<f64> = (0..n)
            .map(|i| (policy[i] as f64 + noise.sample(i, &mut rng)).clamp(-1.0, 1.0))
            .collect();
        let currents: Vec<f64> = actions.iter().map(|&a| plant.current_for(a)).collect();
        let t0 = Instant::now();
        let r = match plant.step(currents).await? {
            Stepped::Step(r) => *r,
            Stepped::Restarted(first) => {
                // A new pack: every open episode was cut short and leaves the buffer.
                cut_episodes += open_episodes.cut_all(&mut buffer) as u64;
                episode_return.fill(0.0);
                (0..n).for_each(|i| noise.reset(i));
                raw = first;
                continue;
            }
        };
        env_s += t0.elapsed().as_secs_f64();
        env_steps += 1;
        // s' of a finished cell is its final observation, not the reset one.
        let mut next_raw = r.observations.clone();
        for (k, &cell) in r.reset_cells.iter().enumerate() {
            let c = cell as usize;
            next_raw[c * obs_size..(c + 1) * obs_size]
                .copy_from_slice(&r.final_observations[k * obs_size..(k + 1) * obs_size]);
        }
        next_norm.clear();
        observer.normalise(&next_raw, &mut next_norm);
        let m = r
            .measurements
            .as_ref()
            .context("step without measurements")?;
        for i in 0..n {
            let serial = buffer.push(Transition {
                obs: &norm[i * obs_dim..(i + 1) * obs_dim],
                action: actions[i] as f32,
                reward: r.rewards[i] as f32,
                next_obs: &next_norm[i * obs_dim..(i + 1) * obs_dim],
                terminated: r.terminated[i],
            });
            open_episodes.record(i, serial);
            episode_return[i] += r.rewards[i];
            if r.terminated[i] || r.truncated[i] {
                open_episodes.close(i);
                episodes += 1;
                checkpoint_due |= episodes % cfg.checkpoint_every == 0;
                let reached = r.terminated[i] && r.status[i] == pb::CellStatus::Ok as i32;
                let charge_time = if reached {
                    m.episode_time_s[i * cells_per_unit]
                } else {
                    f64::NAN
                };
                if episodes % cfg.eval_every == 0 || episodes == cfg.episodes {
                    let t0 = Instant::now();
                    last_eval = plant.evaluate(&learner, &observer).await?;
                    buffer.sample(PROBE_BATCH, &mut probe_rng, &mut probe_batch);
                    last_probe = learner.probe(&probe_batch.obs);
                    selection.offer(&learner, &last_eval, episodes)?;
                    for row in StartRow::of(&last_eval, &starts, episodes) {
                        evaluations.serialize(row)?;
                    }
                    if critic_losses > 0 {
                        last_critic_loss = critic_loss_sum / critic_losses as f64;
                    }
                    (critic_loss_sum, critic_losses) = (0.0, 0);
                    learner.save(&paths.out)?;
                    evaluation_s += t0.elapsed().as_secs_f64();
                }
                let row = EpisodeRow {
                    episode: episodes,
                    train_return: episode_return[i],
                    train_charge_time_s: charge_time,
                    test_return: last_eval.mean_return,
                    validation_return: last_eval.returns.first().copied().unwrap_or(f64::NAN),
                    max_voltage_violation_v: last_eval.max_voltage_violation_v,
                    max_temp_violation_k: last_eval.max_temp_violation_k,
                    max_plating_violation_v: last_eval.max_plating_violation_v,
                    charge_time_s: last_eval.charge_time_s,
                    critic_loss: last_critic_loss,
                    pre_tanh_mean: last_probe.pre_tanh_mean,
                    saturated_frac: last_probe.saturated_frac,
                    q_mean: last_probe.q_mean,
                    dq_da_mean: last_probe.dq_da_mean,
                    wall_s: started.elapsed().as_secs_f64(),
                    cut_episodes,
                };
                metrics.serialize(&row)?;
                progress.show(&row);
                episode_return[i] = 0.0;
                noise.reset(i);
                if episodes >= cfg.episodes {
                    break;
                }
            }
        }
        for _ in 0..n * cfg.updates_per_transition {
            if buffer.len() > cfg.batch_size {
                buffer.sample(cfg.batch_size, &mut rng, &mut batch);
                let t0 = Instant::now();
                let losses = learner.update(&batch, &mut rng);
                update_s += t0.elapsed().as_secs_f64();
                critic_loss_sum += losses.critic;
                critic_losses += 1;
            }
        }
        raw = r.observations;
        // At a step's end, between two steps, the state is whole; a pack created again in
        // an evaluation has not yet been handed over, so that checkpoint waits a step.
        if checkpoint_due && !plant.restart_pending() {
            let t0 = Instant::now();
            metrics.flush()?;
            evaluations.flush()?;
            let saved = Saved {
                format: checkpoint::FORMAT,
                config: cfg.clone(),
                state: LoopState {
                    episodes,
                    updates: learner.updates(),
                    rng: rng.clone(),
                    probe_rng: probe_rng.clone(),
                    noise: noise.clone(),
                    episode_return: episode_return.clone(),
                    open_episodes: open_episodes.clone(),
                    last_eval: last_eval.clone(),
                    last_probe,
                    critic_loss_sum,
                    critic_losses,
                    last_critic_loss,
                    cut_episodes,
                },
                raw: raw.clone(),
                history: plant.history().clone(),
                restarts: plant.restarts(),
                metrics_bytes: metrics_path.metadata()?.len(),
                evaluations_bytes: evaluations_path.metadata()?.len(),
            };
            checkpoint::write(&paths.out, &learner, &buffer, &saved)?;
            checkpoint_due = false;
            evaluation_s += t0.elapsed().as_secs_f64();
        }
    }
    progress.finish();
    metrics.flush()?;
    evaluations.flush()?;
    let last_eval = plant.evaluate(&learner, &observer).await?;
    selection.offer(&learner, &last_eval, episodes)?;
    learner.save(&paths.out)?;
    let policy = selection.best().context("no evaluation gave a return")?;
    // Evaluation is deterministic: the selected networks, run again, give the evaluation
    // they were selected on.
    let final_eval = if policy.episode == episodes {
        last_eval.clone()
    } else {
        let mut selected = Learner::new(cfg.learner, observer.dim(), cfg.seed)?;
        selected.load_actor(&selection.actor_path())?;
        plant.evaluate(&selected, &observer).await?
    };
    write_json(&paths.out.join("validation.json"), &final_eval)?;
    plant.close().await?;
    let updates = learner.updates();
    let summary = Summary {
        charge_time_s: final_eval.charge_time_s,
        test_return: final_eval.returns.first().copied().unwrap_or(f64::NAN),
        policy_episode: policy.episode,
        last_charge_time_s: last_eval.charge_time_s,
        mean_test_return: final_eval.mean_return,
        max_voltage_violation_v: final_eval.max_voltage_violation_v,
        max_temp_violation_k: final_eval.max_temp_violation_k,
        max_plating_violation_v: final_eval.max_plating_violation_v,
        episodes,
        wall_s: started.elapsed().as_secs_f64(),
        updates,
        update_ms: if updates > 0 {
            update_s / updates as f64 * 1e3
        } else {
            f64::NAN
        },
        env_step_ms: if env_steps > 0 {
            env_s / env_steps as f64 * 1e3
        } else {
            f64::NAN
        },
        evaluation_s,
    };
    write_json(&paths.out.join("summary.json"), &summary)?;
    Ok((summary, final_eval))
}

/// The file of a run with every evaluation's outcome start by start (see [`StartRow`]).
pub const EVALUATIONS_FILE: &str = "evaluations.csv";

/// A CSV file of a run, new (with its header) or, when `appending`, continued.
fn csv_writer(path: &Path, appending: bool) -> Result<csv::Writer<std::fs::File>> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(appending)
        .write(true)
        .truncate(!appending)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    Ok(csv::WriterBuilder::new()
        .has_headers(!appending)
        .from_writer(file))
}

/// Writes JSON atomically (write, then rename); NaN becomes null.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(value)?)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

/// A one-line progress display on stderr: episodes, latest returns, charge time, ETA.
struct Progress {
    total: usize,
    enabled: bool,
    started: Instant,
    last: std::cell::Cell<Instant>,
}

impl Progress {
    fn new(total: usize, enabled: bool) -> Self {
        Self {
            total,
            enabled,
            started: Instant::now(),
            last: std::cell::Cell::new(Instant::now()),
        }
    }

    fn show(&self, row: &EpisodeRow) {
        if !self.enabled
            || (self.last.get().elapsed().as_millis() < 500 && row.episode < self.total)
        {
            return;
        }
        self.last.set(Instant::now());
        let frac = row.episode as f64 / self.total as f64;
        let elapsed = self.started.elapsed().as_secs_f64();
        let eta = if frac > 0.0 {
            elapsed * (1.0 - frac) / frac
        } else {
            0.0
        };
        let width = 30;
        let filled = (frac * width as f64) as usize;
        eprint!(
            "\r[{}{}] {}/{} ep | train {:7.2} | test {:7.2} | charge {:5.1} min | ETA {:4.0} s ",
            "#".repeat(filled),
            " ".repeat(width - filled.min(width)),
            row.episode,
            self.total,
            row.train_return,
            row.test_return,
            row.charge_time_s / 60.0,
            eta
        );
    }

    fn finish(&self) {
        if self.enabled {
            eprintln!();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn cfg(ambient_k_range: Option<[f64; 2]>) -> TrainConfig {
        TrainConfig {
            seed: 3,
            ambient_k_range,
            plating_limit_v: ambient_k_range.map(|_| 0.0),
            ..TrainConfig::default()
        }
    }

    #[test]
    fn without_an_ambient_range_the_evaluation_set_is_the_one_pack_it_always_was() {
        let cfg = cfg(None);
        // The set as it was built before ambients were spread: (OCV, T) drawn in this order.
        let mut rng = StdRng::seed_from_u64(cfg.seed ^ 0xe7a1);
        let mut before = vec![(cfg.validation_ocv_v, cfg.validation_temp_k)];
        before.extend(
            (0..cfg.eval_random_cells)
                .map(|_| (rng.gen_range(3.5..=3.7), rng.gen_range(298.0..=305.0))),
        );
        let starts = evaluation_starts(&cfg);
        assert_eq!(starts.len(), 1 + cfg.eval_random_cells);
        for (cell, &(ocv_v, temp_k)) in starts.iter().zip(&before) {
            assert_eq!((cell.ocv_v, cell.temp_k), (ocv_v, temp_k));
            assert_eq!(cell.ambient, Ambient::Default);
        }
        let expected = pack_request(
            &cfg,
            before.len() as u32,
            env::fixed_initial(&before),
            false,
            cfg.seed,
            Ambient::Default,
        );
        assert_eq!(evaluation_packs(&cfg), vec![expected]);
    }

    #[test]
    fn over_an_ambient_range_the_held_out_starts_are_a_grid_over_the_training_starts() {
        let range = [283.15, 313.15];
        let ambients_k = midpoints(range, 4);
        for (k, c) in ambients_k.iter().zip([13.75, 21.25, 28.75, 36.25]) {
            assert!((k - 273.15 - c).abs() < 1e-9, "{ambients_k:?}");
        }
        let ocvs_v = midpoints([3.5, 3.7], 4);
        for (v, expected) in ocvs_v.iter().zip([3.525, 3.575, 3.625, 3.675]) {
            assert!((v - expected).abs() < 1e-12, "{ocvs_v:?}");
        }
        let (plain, grid) = (
            evaluation_starts(&cfg(None)),
            evaluation_starts(&cfg(Some(range))),
        );
        // The validation start stays where it was; then every OCV at every ambient, each
        // cell starting at its ambient as in training.
        assert_eq!(grid[0], plain[0]);
        assert_eq!(grid.len(), 1 + 16);
        for (j, cell) in grid[1..].iter().enumerate() {
            let (k, v) = (ambients_k[j / 4], ocvs_v[j % 4]);
            assert_eq!(
                *cell,
                EvalCell {
                    ocv_v: v,
                    temp_k: k,
                    ambient: Ambient::Fixed(k)
                }
            );
        }
        // One pack per ambient, in order: the validation's at the plant's, then 4 cells each.
        let packs = evaluation_packs(&cfg(Some(range)));
        assert_eq!(packs.len(), 5);
        assert_eq!((packs[0].num_cells, packs[0].ambient_temp_k), (1, None));
        for (pack, &k) in packs[1..].iter().zip(&ambients_k) {
            assert_eq!((pack.num_cells, pack.ambient_temp_k), (4, Some(k)));
            assert!(pack.ambient_temp_k_range.is_none() && pack.observe_ambient);
            assert!(
                pack.constraints.is_some(),
                "the plating limit holds in every pack"
            );
        }
    }

    fn part(returns: &[f64], violated: &[bool], plating_v: f64) -> Evaluation {
        let mut ev = Evaluation {
            returns: returns.to_vec(),
            violated: violated.to_vec(),
            max_voltage_violation_v: 0.0,
            max_plating_violation_v: plating_v,
            charge_time_s: 1200.0 + returns.len() as f64,
            trajectory: vec![[0.0, 0.0, 3.6, 300.0, 0.3]; returns.len()],
            ..Default::default()
        };
        ev.summarise();
        ev
    }

    #[test]
    fn joined_packs_are_one_evaluation_of_every_start_in_order() {
        let joined = Evaluation::join(vec![
            part(&[-2.0], &[false], 0.0),
            part(&[-3.0], &[true], 0.005),
            part(&[-4.0, -5.0], &[false, false], 0.0),
        ])
        .unwrap();
        assert_eq!(joined.returns, vec![-2.0, -3.0, -4.0, -5.0]);
        assert_eq!(joined.mean_return, -3.5);
        assert_eq!(joined.held_out_return, -4.0);
        assert!(
            joined.held_out_violated,
            "a violation in a later pack counts"
        );
        assert_eq!(joined.max_plating_violation_v, 0.005);
        // The validation charge is the first pack's.
        assert_eq!((joined.charge_time_s, joined.trajectory.len()), (1201.0, 1));
        // A violation of the validation start alone is no held-out violation.
        let validation_only = Evaluation::join(vec![
            part(&[-2.0], &[true], 0.01),
            part(&[-3.0], &[false], 0.0),
        ])
        .unwrap();
        assert!(!validation_only.held_out_violated);
        assert!(Evaluation::join(vec![]).is_err());
    }

    #[test]
    fn one_pack_joined_is_that_pack_bit_for_bit() {
        let one = part(&[-2.0, -3.1, -0.7], &[false, true, false], 0.002);
        let joined = Evaluation::join(vec![one.clone()]).unwrap();
        assert_eq!(
            serde_json::to_string(&joined).unwrap(),
            serde_json::to_string(&one).unwrap()
        );
    }

    #[test]
    fn start_rows_name_each_starts_ambient_and_score() {
        let cfg = cfg(Some([283.15, 313.15]));
        let starts = evaluation_starts(&cfg);
        let returns: Vec<f64> = (0..starts.len()).map(|j| -2.0 - j as f64).collect();
        let violated: Vec<bool> = (0..starts.len()).map(|j| j == 1).collect();
        let rows = StartRow::of(&part(&returns, &violated, 0.0), &starts, 40);
        assert_eq!(rows.len(), 17);
        assert_eq!((rows[0].ambient_k, rows[0].ocv_v), (298.15, 3.6));
        assert!((rows[1].ambient_k - 286.9).abs() < 1e-9 && rows[1].ocv_v == 3.525);
        assert!((rows[16].ambient_k - 309.4).abs() < 1e-9);
        assert!(rows[1].violated && !rows[2].violated);
        assert_eq!(
            (rows[4].episode, rows[4].start, rows[4].episode_return),
            (40, 4, -6.0)
        );
    }
}
