//! The training loop, in the order the paper writes it: act with noise, step the pack,
//! store transitions, update from random minibatches; evaluate without noise on a schedule.

use crate::config::{TrainConfig, CONFIG_FILE};
use crate::ddpg::learner::Learner;
use crate::ddpg::optim::FlushSubnormals;
use crate::ddpg::replay::{Batch, ReplayBuffer, Transition};
use crate::plant::env::{Observer, Server};
use crate::plant::reconnect::{PackHistory, Plant, RetryPolicy, Stepped};
use crate::plant::requests::{evaluation_packs, evaluation_starts, training_pack, EvalCell};
use crate::run::checkpoint::{self, LoopState, Saved};
use crate::run::evaluation::{evaluate_on_plant, Evaluation};
use crate::run::files::{self, write_json};
use crate::run::progress::Progress;
use crate::run::records::{
    EpisodeRow, IntervalCosts, Records, StartRow, Summary, EVALUATIONS_FILE, METRICS_FILE,
};
use crate::run::selection::{policy_dir, Selection};
use crate::run::tensorboard::{EventWriter, EVENTS_FILE, TENSORBOARD_DIR};
use anyhow::{Context, Result};
use battery_proto::v1 as pb;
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

/// Observations per probe of the networks at each evaluation.
const PROBE_BATCH: usize = 256;

/// Trains a policy as configured; writes the run directory; returns the summary and the
/// final policy's evaluation.
pub async fn train(cfg: &TrainConfig, paths: &RunPaths) -> Result<(Summary, Evaluation)> {
    std::fs::create_dir_all(&paths.out)
        .with_context(|| format!("cannot create {}", paths.out.display()))?;
    let _subnormals = FlushSubnormals::on_this_thread();
    let mut run = Training::start(cfg, paths).await?;
    while run.state.episodes < cfg.episodes {
        run.step().await?;
    }
    run.finish().await
}

/// Where a run's time goes, s (see [`Summary`]).
#[derive(Debug, Default)]
struct Costs {
    /// In gradient updates.
    update_s: f64,
    /// Gradient updates made (by this process: a resumed run counts from its resume).
    updates: u64,
    /// In steps of the training pack.
    env_s: f64,
    /// Steps of the training pack.
    env_steps: u64,
    /// In evaluations, network probes and checkpoints.
    evaluation_s: f64,
    /// `update_s`, `updates`, `env_s` and `env_steps` at the latest evaluation.
    at_evaluation: (f64, u64, f64, u64),
}

impl Costs {
    /// The mean costs since the previous call (the previous evaluation); starts the next
    /// interval.
    fn interval(&mut self) -> IntervalCosts {
        let (update_s, updates, env_s, env_steps) = self.at_evaluation;
        let mean_ms = |s: f64, n: u64| if n > 0 { s / n as f64 * 1e3 } else { f64::NAN };
        let costs = IntervalCosts {
            update_ms: mean_ms(self.update_s - update_s, self.updates - updates),
            env_step_ms: mean_ms(self.env_s - env_s, self.env_steps - env_steps),
        };
        self.at_evaluation = (self.update_s, self.updates, self.env_s, self.env_steps);
        costs
    }
}

/// The loop's state between two steps, as a checkpoint saves it: taken before a step that
/// may end the run, it becomes the run's last checkpoint.
struct Snapshot {
    state: LoopState,
    raw: Vec<f64>,
    /// Currents in the training packs' history then.
    currents: usize,
}

/// A training run under way: the plant, the learner and its replay memory, the loop's
/// state, and the files it writes.
struct Training<'a> {
    cfg: &'a TrainConfig,
    paths: &'a RunPaths,
    observer: Observer,
    learner: Learner,
    buffer: ReplayBuffer,
    plant: Plant,
    /// Everything else that decides the rest of the run (what a checkpoint saves).
    state: LoopState,
    /// The training pack's observations the next step acts on, as the server sent them.
    raw: Vec<f64>,
    selection: Selection,
    records: Records,
    /// The evaluation set, start by start (the rows of `evaluations.csv`).
    starts: Vec<EvalCell>,
    /// Units the policy drives, one current each.
    units: usize,
    cells_per_unit: usize,
    /// Values per observation, as the server sends them.
    obs_size: usize,
    /// Values per observation, as the networks see them.
    obs_dim: usize,
    /// The latest step's observations and next observations, normalised.
    norm: Vec<f32>,
    next_norm: Vec<f32>,
    batch: Batch,
    probe_batch: Batch,
    /// An episode ended on a checkpoint episode: a checkpoint at the step's end.
    checkpoint_due: bool,
    costs: Costs,
    started: Instant,
    progress: Progress,
}

impl<'a> Training<'a> {
    /// Makes the learner (resumed from the run's checkpoint, or started from `init_from`'s
    /// policy), writes `config.toml`, and creates the training and evaluation packs.
    async fn start(cfg: &'a TrainConfig, paths: &'a RunPaths) -> Result<Self> {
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
        let selection = Selection::open(&paths.out, paths.resume, cfg)?;
        std::fs::write(paths.out.join(CONFIG_FILE), toml::to_string_pretty(cfg)?)?;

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
        let (plant, raw) = Plant::open(
            &paths.servers,
            paths.retry,
            training_pack(cfg),
            evaluation_packs(cfg),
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
        let (saved, buffer) = match resumed {
            Some((saved, buffer)) => {
                resume_files(&saved, &raw, &paths.out, n, resuming)?;
                (Some(saved), buffer)
            }
            None => (
                None,
                inherited_replay.unwrap_or_else(|| ReplayBuffer::new(cfg.replay_capacity, obs_dim)),
            ),
        };
        let appending = saved.as_ref().is_some_and(|s| s.metrics_bytes > 0);
        let appending_evaluations = saved.as_ref().is_some_and(|s| s.evaluations_bytes > 0);
        let events = event_writer(cfg, &paths.out, saved.as_ref())?;
        let state = saved.map_or_else(|| LoopState::fresh(cfg, n), |s| s.state);
        Ok(Self {
            cfg,
            paths,
            observer,
            learner,
            buffer,
            plant,
            state,
            raw,
            selection,
            records: Records::open(&paths.out, appending, appending_evaluations, events)?,
            starts: evaluation_starts(cfg),
            units: n,
            cells_per_unit,
            obs_size,
            obs_dim,
            norm: Vec::new(),
            next_norm: Vec::new(),
            batch: Batch::default(),
            probe_batch: Batch::default(),
            checkpoint_due: false,
            costs: Costs::default(),
            started: Instant::now(),
            progress: Progress::new(cfg.episodes, paths.progress_bar),
        })
    }

    /// One step of the loop: collect a transition from every unit, ending the episodes that
    /// finished (with an evaluation when one is due), then learn; then a checkpoint when one
    /// is due. The step that ends the run is not whole (the units after the last episode's
    /// are not stored, and the run's end evaluates and selects as a longer run would not):
    /// the state before it is the run's last checkpoint instead, from which a resumed run
    /// with more episodes goes on as if it had been given them from the start.
    async fn step(&mut self) -> Result<()> {
        let before = (self.state.episodes + self.units >= self.cfg.episodes
            && !self.plant.restart_pending())
        .then(|| self.snapshot());
        let Some((r, actions)) = self.act_and_step().await? else {
            return Ok(());
        };
        let ending = (0..self.units)
            .filter(|&i| r.terminated[i] || r.truncated[i])
            .count();
        let ends_run = self.state.episodes + ending >= self.cfg.episodes;
        if let Some(before) = before.filter(|_| ends_run) {
            self.checkpoint(before)?;
        }
        let m = r
            .measurements
            .as_ref()
            .context("step without measurements")?;
        for i in 0..self.units {
            self.store(i, &r, &actions);
            if r.terminated[i] || r.truncated[i] {
                self.end_episode(i, &r, m).await?;
                if self.state.episodes >= self.cfg.episodes {
                    break;
                }
            }
        }
        self.learn();
        self.raw = r.observations;
        // At a step's end, between two steps, the state is whole; a pack created again in
        // an evaluation has not yet been handed over, so that checkpoint waits a step.
        if self.checkpoint_due && !self.plant.restart_pending() && !ends_run {
            self.checkpoint(self.snapshot())?;
        }
        Ok(())
    }

    /// Acts on every unit with exploration noise and steps the training pack; returns the
    /// pack's answer and the actions, the step's observations and next observations
    /// normalised into `norm` and `next_norm`. None when a server was lost and the training
    /// packs were created again (every open episode cut short).
    async fn act_and_step(&mut self) -> Result<Option<(pb::StepResponse, Vec<f64>)>> {
        let (n, obs_size) = (self.units, self.obs_size);
        self.norm.clear();
        self.observer.normalise(&self.raw, &mut self.norm);
        let policy = self.learner.act(&self.norm);
        let state = &mut self.state;
        let actions: Vec<f64> = (0..n)
            .map(|i| (policy[i] as f64 + state.noise.sample(i, &mut state.rng)).clamp(-1.0, 1.0))
            .collect();
        let currents: Vec<f64> = actions.iter().map(|&a| self.plant.current_for(a)).collect();
        let t0 = Instant::now();
        let r = match self.plant.step(currents).await? {
            Stepped::Step(r) => *r,
            Stepped::Restarted(first) => {
                // A new pack: every open episode was cut short and leaves the buffer.
                let state = &mut self.state;
                state.cut_episodes += state.open_episodes.cut_all(&mut self.buffer) as u64;
                state.episode_return.fill(0.0);
                (0..n).for_each(|i| state.noise.reset(i));
                self.raw = first;
                return Ok(None);
            }
        };
        self.costs.env_s += t0.elapsed().as_secs_f64();
        self.costs.env_steps += 1;
        // s' of a finished cell is its final observation, not the reset one.
        let mut next_raw = r.observations.clone();
        for (k, &cell) in r.reset_cells.iter().enumerate() {
            let c = cell as usize;
            next_raw[c * obs_size..(c + 1) * obs_size]
                .copy_from_slice(&r.final_observations[k * obs_size..(k + 1) * obs_size]);
        }
        self.next_norm.clear();
        self.observer.normalise(&next_raw, &mut self.next_norm);
        Ok(Some((r, actions)))
    }

    /// Stores unit `i`'s transition of step `r` and adds its reward to its episode's return.
    fn store(&mut self, i: usize, r: &pb::StepResponse, actions: &[f64]) {
        let obs_dim = self.obs_dim;
        let serial = self.buffer.push(Transition {
            obs: &self.norm[i * obs_dim..(i + 1) * obs_dim],
            action: actions[i] as f32,
            reward: r.rewards[i] as f32,
            next_obs: &self.next_norm[i * obs_dim..(i + 1) * obs_dim],
            terminated: r.terminated[i],
        });
        self.state.open_episodes.record(i, serial);
        self.state.episode_return[i] += r.rewards[i];
    }

    /// Ends unit `i`'s episode, which step `r` (measurements `m`) finished: counts it,
    /// evaluates when an evaluation is due, writes its row of `metrics.csv`, and starts the
    /// unit's next episode.
    async fn end_episode(
        &mut self,
        i: usize,
        r: &pb::StepResponse,
        m: &pb::Measurements,
    ) -> Result<()> {
        let cfg = self.cfg;
        self.state.open_episodes.close(i);
        self.state.episodes += 1;
        let episodes = self.state.episodes;
        self.checkpoint_due |= episodes % cfg.checkpoint_every == 0;
        let reached = r.terminated[i] && r.status[i] == pb::CellStatus::Ok as i32;
        let charge_time = if reached {
            m.episode_time_s[i * self.cells_per_unit]
        } else {
            f64::NAN
        };
        let evaluated = episodes % cfg.eval_every == 0 || episodes == cfg.episodes;
        if evaluated {
            self.evaluate().await?;
        }
        let state = &mut self.state;
        let (last_eval, last_probe) = (&state.last_eval, &state.last_probe);
        let row = EpisodeRow {
            episode: episodes,
            train_return: state.episode_return[i],
            train_charge_time_s: charge_time,
            test_return: last_eval.mean_return,
            validation_return: last_eval.returns.first().copied().unwrap_or(f64::NAN),
            max_voltage_violation_v: last_eval.max_voltage_violation_v,
            max_temp_violation_k: last_eval.max_temp_violation_k,
            max_plating_violation_v: last_eval.max_plating_violation_v,
            charge_time_s: last_eval.charge_time_s,
            critic_loss: state.last_critic_loss,
            pre_tanh_mean: last_probe.pre_tanh_mean,
            saturated_frac: last_probe.saturated_frac,
            q_mean: last_probe.q_mean,
            dq_da_mean: last_probe.dq_da_mean,
            wall_s: self.started.elapsed().as_secs_f64(),
            cut_episodes: state.cut_episodes,
        };
        let interval = evaluated.then(|| self.costs.interval());
        self.records.episode(&row, interval)?;
        self.progress.show(&row);
        state.episode_return[i] = 0.0;
        state.noise.reset(i);
        Ok(())
    }

    /// Evaluates the policy without noise, probes the networks on a replay minibatch,
    /// offers the policy to the selection, writes the rows of `evaluations.csv` and the
    /// latest networks, and starts the next mean critic loss.
    async fn evaluate(&mut self) -> Result<()> {
        let t0 = Instant::now();
        let episodes = self.state.episodes;
        let state = &mut self.state;
        state.last_eval = evaluate_on_plant(&mut self.plant, &self.learner, &self.observer).await?;
        self.buffer
            .sample(PROBE_BATCH, &mut state.probe_rng, &mut self.probe_batch);
        state.last_probe = self.learner.probe(&self.probe_batch.obs);
        self.selection
            .offer(&self.learner, &state.last_eval, episodes)?;
        for row in StartRow::of(&state.last_eval, &self.starts, episodes) {
            self.records.evaluations.serialize(row)?;
        }
        if state.critic_losses > 0 {
            state.last_critic_loss = state.critic_loss_sum / state.critic_losses as f64;
        }
        (state.critic_loss_sum, state.critic_losses) = (0.0, 0);
        self.learner.save(&self.paths.out)?;
        self.costs.evaluation_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// The step's gradient updates: `updates_per_transition` per transition collected, each
    /// once the replay memory holds more than a minibatch.
    fn learn(&mut self) {
        let cfg = self.cfg;
        for _ in 0..self.units * cfg.updates_per_transition {
            if self.buffer.len() > cfg.batch_size {
                self.buffer
                    .sample(cfg.batch_size, &mut self.state.rng, &mut self.batch);
                let t0 = Instant::now();
                let losses = self.learner.update(&self.batch, &mut self.state.rng);
                self.costs.update_s += t0.elapsed().as_secs_f64();
                self.costs.updates += 1;
                self.state.critic_loss_sum += losses.critic;
                self.state.critic_losses += 1;
            }
        }
    }

    /// The loop's state now, between two steps.
    fn snapshot(&self) -> Snapshot {
        Snapshot {
            state: self.state.clone(),
            raw: self.raw.clone(),
            currents: self.plant.history().currents_a.len(),
        }
    }

    /// Writes a resume checkpoint of `at` (the state now, or before the step under way;
    /// the networks, the replay memory and the record files are as they were then), the
    /// run's record files flushed first.
    fn checkpoint(&mut self, at: Snapshot) -> Result<()> {
        let t0 = Instant::now();
        let mut state = at.state;
        // Counted by the learner, which a resumed run's restore set to it.
        state.updates = self.learner.updates();
        let lengths = self.records.lengths()?;
        let history = self.plant.history();
        let saved = Saved {
            format: checkpoint::FORMAT,
            config: self.cfg.clone(),
            state,
            raw: at.raw,
            history: PackHistory {
                seed: history.seed,
                currents_a: history.currents_a[..at.currents].to_vec(),
            },
            restarts: self.plant.restarts(),
            metrics_bytes: lengths.metrics,
            evaluations_bytes: lengths.evaluations,
            events_bytes: lengths.events,
        };
        checkpoint::write(&self.paths.out, &self.learner, &self.buffer, &saved)?;
        self.checkpoint_due = false;
        self.costs.evaluation_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Ends the run: a last evaluation, the selected policy's evaluation again in
    /// `validation.json`, the packs deleted, and `summary.json`.
    async fn finish(mut self) -> Result<(Summary, Evaluation)> {
        let (cfg, paths, episodes) = (self.cfg, self.paths, self.state.episodes);
        self.progress.finish();
        self.records.flush()?;
        let last_eval = evaluate_on_plant(&mut self.plant, &self.learner, &self.observer).await?;
        let kept = self.selection.offer(&self.learner, &last_eval, episodes)?;
        self.learner.save(&paths.out)?;
        let policy = self
            .selection
            .best()
            .context("no evaluation gave a return")?;
        // Evaluation is deterministic: the selected networks, run again, give the evaluation
        // they were selected on. Those of an evaluation earlier in the last episode are not
        // the learner's now (it has learned since), so they are evaluated again.
        let final_eval = if kept {
            last_eval.clone()
        } else {
            let mut selected = Learner::new(cfg.learner, self.observer.dim(), cfg.seed)?;
            selected.load_actor(&self.selection.actor_path())?;
            evaluate_on_plant(&mut self.plant, &selected, &self.observer).await?
        };
        write_json(&paths.out.join("validation.json"), &final_eval)?;
        self.plant.close().await?;
        let updates = self.learner.updates();
        let costs = &self.costs;
        let summary = Summary {
            charge_time_s: final_eval.charge_time_s,
            test_return: final_eval.returns.first().copied().unwrap_or(f64::NAN),
            policy_episode: policy.episode,
            last_charge_time_s: last_eval.charge_time_s,
            last_test_return: last_eval.returns.first().copied().unwrap_or(f64::NAN),
            mean_test_return: final_eval.mean_return,
            max_voltage_violation_v: final_eval.max_voltage_violation_v,
            max_temp_violation_k: final_eval.max_temp_violation_k,
            max_plating_violation_v: final_eval.max_plating_violation_v,
            episodes,
            wall_s: self.started.elapsed().as_secs_f64(),
            updates,
            update_ms: if costs.updates > 0 {
                costs.update_s / costs.updates as f64 * 1e3
            } else {
                f64::NAN
            },
            env_step_ms: if costs.env_steps > 0 {
                costs.env_s / costs.env_steps as f64 * 1e3
            } else {
                f64::NAN
            },
            evaluation_s: costs.evaluation_s,
            tensorboard_s: self
                .records
                .events
                .as_ref()
                .map_or(0.0, EventWriter::busy_s),
        };
        write_json(&paths.out.join("summary.json"), &summary)?;
        if let Some(events) = &mut self.records.events {
            events.text(episodes, "policy", &summary.markdown())?;
            events.flush()?;
        }
        Ok((summary, final_eval))
    }
}

/// The event file of a run into `out` when `cfg` writes one: new, or for a run resumed from
/// `saved`, continued from its length at the checkpoint. A new run without one removes the
/// event file an earlier run left in `out`.
fn event_writer(
    cfg: &TrainConfig,
    out: &Path,
    saved: Option<&Saved>,
) -> Result<Option<EventWriter>> {
    match (cfg.tensorboard, saved) {
        (true, Some(saved)) => Ok(Some(EventWriter::resume(out, saved.events_bytes)?)),
        (true, None) => Ok(Some(EventWriter::create(out)?)),
        (false, _) => {
            let stale = out.join(TENSORBOARD_DIR).join(EVENTS_FILE);
            if saved.is_none() && stale.exists() {
                std::fs::remove_file(&stale)?;
            }
            Ok(None)
        }
    }
}

/// For a resumed run: checks that the plant created the training pack again as it was
/// checkpointed (`saved.raw`, against its observations now, `raw`), says so, and cuts the
/// run's CSV files in `out` back to their lengths at the checkpoint.
fn resume_files(
    saved: &Saved,
    raw: &[f64],
    out: &Path,
    units: usize,
    resuming: Instant,
) -> Result<()> {
    anyhow::ensure!(
        saved.raw == raw,
        "the plant server did not recreate the training pack as checkpointed (another \
         build of battery-sim?): resume needs the same server"
    );
    eprintln!(
        "ddpg-agent: resumed at episode {}: {} steps of the training pack replayed, \
         {:.1} s in all",
        saved.state.episodes,
        saved.history.currents_a.len() / units,
        resuming.elapsed().as_secs_f64()
    );
    files::cut_back(&out.join(METRICS_FILE), saved.metrics_bytes)?;
    if saved.evaluations_bytes > 0 {
        files::cut_back(&out.join(EVALUATIONS_FILE), saved.evaluations_bytes)?;
    }
    Ok(())
}
