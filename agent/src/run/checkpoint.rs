//! Resume checkpoints: everything that decides the rest of a training run, so that a run
//! stopped and resumed writes the same `metrics.csv` rows, bit for bit, as the run never
//! stopped. In the run directory:
//!
//!     resume.json          names the current checkpoint; replaced by rename, last
//!     resume/ep-E-N/       one checkpoint (E episodes): actor.ot critic.ot target_actor.ot
//!                          target_critic.ot optimisers.ot replay.bin state.cbor config.toml
//!       policy/            the run's selection then (policy/ of the run as it was)
//!
//! A checkpoint directory is complete before `resume.json` names it, and the previous one
//! is deleted only after, so a crash at any point leaves a whole checkpoint named. The
//! selection is part of it because what a run selects after its checkpoint (at its end,
//! from evaluations a longer run never makes) must not outlive a resume.

use crate::config::{TrainConfig, CONFIG_FILE};
use crate::ddpg::learner::{Learner, Probe};
use crate::ddpg::noise::Noise;
use crate::ddpg::replay::{OpenEpisodes, ReplayBuffer};
use crate::plant::reconnect::PackHistory;
use crate::run::evaluation::Evaluation;
use crate::run::selection::POLICY_DIR;
use anyhow::{ensure, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use serde::{Deserialize, Serialize};
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Version of the checkpoint layout; a checkpoint of another version is refused.
pub const FORMAT: u32 = 1;

/// The training loop's own state between two steps.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LoopState {
    /// Training episodes completed.
    pub episodes: usize,
    /// Gradient updates made (the learner's count: it decides which move the actor).
    pub updates: u64,
    /// Exploration noise, replay sampling and target smoothing noise.
    pub rng: ChaCha12Rng,
    /// Minibatches of the network probes.
    pub probe_rng: ChaCha12Rng,
    /// Exploration noise processes, one per unit.
    pub noise: Noise,
    /// Return so far of each unit's open episode.
    pub episode_return: Vec<f64>,
    /// Replay serial numbers of each unit's open episode.
    pub open_episodes: OpenEpisodes,
    /// The latest evaluation (its statistics fill the evaluation columns).
    pub last_eval: Evaluation,
    /// The latest probe of the networks.
    pub last_probe: Probe,
    /// Sum of critic losses since the latest evaluation.
    pub critic_loss_sum: f64,
    /// Critic losses in that sum.
    pub critic_losses: u64,
    /// Mean critic loss at the latest evaluation.
    pub last_critic_loss: f64,
    /// Episodes cut short by a lost plant server (their transitions discarded).
    pub cut_episodes: u64,
}

impl LoopState {
    /// The state a run starts in, for `units` parallel episodes.
    pub fn fresh(cfg: &TrainConfig, units: usize) -> Self {
        Self {
            episodes: 0,
            updates: 0,
            rng: ChaCha12Rng::seed_from_u64(cfg.seed.wrapping_mul(0x9e37_79b9)),
            // Probing draws its own minibatches, so that it leaves the training's stream alone.
            probe_rng: ChaCha12Rng::seed_from_u64(cfg.seed ^ 0x9b0be),
            noise: Noise::new(cfg.noise, units),
            episode_return: vec![0.0; units],
            open_episodes: OpenEpisodes::new(units),
            // Nothing is drawn for the evaluation columns before the first evaluation.
            last_eval: Evaluation::not_yet(),
            last_probe: Probe::not_yet(),
            critic_loss_sum: 0.0,
            critic_losses: 0,
            last_critic_loss: f64::NAN,
            cut_episodes: 0,
        }
    }
}

/// A checkpoint's state besides the networks, optimisers and replay buffer.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Saved {
    /// [`FORMAT`] when written.
    pub format: u32,
    /// The run's configuration.
    pub config: TrainConfig,
    /// The training loop's state.
    pub state: LoopState,
    /// The training pack's observations the next step acts on, as the server sent them.
    pub raw: Vec<f64>,
    /// How to create the training pack again as it is.
    pub history: PackHistory,
    /// Times the plant server was lost before.
    pub restarts: u64,
    /// Length of `metrics.csv`, bytes: rows after it were written after the checkpoint.
    pub metrics_bytes: u64,
    /// Length of `evaluations.csv`, bytes, likewise (0 in checkpoints written before it).
    #[serde(default)]
    pub evaluations_bytes: u64,
    /// Length of the TensorBoard event file, bytes, likewise (0: none written).
    #[serde(default)]
    pub events_bytes: u64,
}

/// `resume.json`.
#[derive(Debug, Serialize, Deserialize)]
struct Pointer {
    format: u32,
    /// The checkpoint directory, relative to the run directory.
    dir: PathBuf,
    episodes: usize,
}

const POINTER: &str = "resume.json";
const ROOT: &str = "resume";
const STATE: &str = "state.cbor";
const REPLAY: &str = "replay.bin";
const OPTIMISERS: &str = "optimisers.ot";

/// Writes a checkpoint into run directory `out` and makes it the current one.
pub fn write(out: &Path, learner: &Learner, buffer: &ReplayBuffer, saved: &Saved) -> Result<()> {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .as_nanos();
    let relative = Path::new(ROOT).join(format!("ep-{:07}-{nanos}", saved.state.episodes));
    let dir = out.join(&relative);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    learner.save(&dir)?;
    learner.save_optimisers(&dir.join(OPTIMISERS))?;
    std::fs::write(
        dir.join(CONFIG_FILE),
        toml::to_string_pretty(&saved.config)?,
    )?;
    copy_files(&out.join(POLICY_DIR), &dir.join(POLICY_DIR))?;
    let mut replay = BufWriter::new(std::fs::File::create(dir.join(REPLAY))?);
    buffer.save(&mut replay)?;
    replay.into_inner()?.sync_all()?;
    let mut state = BufWriter::new(std::fs::File::create(dir.join(STATE))?);
    ciborium::into_writer(saved, &mut state).context("cannot encode the checkpoint state")?;
    state.into_inner()?.sync_all()?;
    let pointer = Pointer {
        format: FORMAT,
        dir: relative,
        episodes: saved.state.episodes,
    };
    let tmp = out.join(format!("{POINTER}.tmp"));
    let mut file = std::fs::File::create(&tmp)?;
    file.write_all(serde_json::to_string_pretty(&pointer)?.as_bytes())?;
    file.sync_all()?;
    std::fs::rename(&tmp, out.join(POINTER))?;
    for entry in std::fs::read_dir(out.join(ROOT))? {
        let path = entry?.path();
        if path != dir {
            std::fs::remove_dir_all(&path)
                .with_context(|| format!("cannot remove {}", path.display()))?;
        }
    }
    Ok(())
}

/// Copies the files of directory `from` (when it exists) into a new directory `to`.
fn copy_files(from: &Path, to: &Path) -> Result<()> {
    if !from.is_dir() {
        return Ok(());
    }
    std::fs::create_dir_all(to).with_context(|| format!("cannot create {}", to.display()))?;
    for entry in std::fs::read_dir(from)? {
        let path = entry?.path();
        if path.is_file() {
            let name = path.file_name().context("a file without a name")?;
            std::fs::copy(&path, to.join(name))
                .with_context(|| format!("cannot copy {}", path.display()))?;
        }
    }
    Ok(())
}

/// Puts the selection saved in checkpoint directory `dir` back into run directory `out`'s
/// `policy/`, replacing what was selected after the checkpoint (nothing in a checkpoint
/// written before selections were saved in it: the run's `policy/` stays).
fn restore_selection(dir: &Path, out: &Path) -> Result<()> {
    let saved = dir.join(POLICY_DIR);
    if !saved.is_dir() {
        return Ok(());
    }
    let policy = out.join(POLICY_DIR);
    if policy.is_dir() {
        std::fs::remove_dir_all(&policy)
            .with_context(|| format!("cannot remove {}", policy.display()))?;
    }
    copy_files(&saved, &policy)
}

/// The current checkpoint directory of run directory `out` and its episodes.
fn current_dir(out: &Path) -> Result<(PathBuf, usize)> {
    let pointer_path = out.join(POINTER);
    let pointer: Pointer = match std::fs::read_to_string(&pointer_path) {
        Ok(text) => serde_json::from_str(&text)
            .with_context(|| format!("cannot read {}", pointer_path.display()))?,
        Err(e) => anyhow::bail!(
            "no resume checkpoint in {} ({}: {e}); runs written before exact resume kept \
             only their networks: start again, or start from them with --init-from",
            out.display(),
            POINTER
        ),
    };
    ensure!(
        pointer.format == FORMAT,
        "checkpoint format {}, this ddpg-agent reads {FORMAT}",
        pointer.format
    );
    Ok((out.join(&pointer.dir), pointer.episodes))
}

/// The replay memory of run directory `run`'s current checkpoint, for a run that starts
/// from that run's networks and keeps its transitions (`TrainConfig::init_replay`).
pub fn inherited_replay(run: &Path, cfg: &TrainConfig, obs_dim: usize) -> Result<ReplayBuffer> {
    let (dir, _) = current_dir(run)?;
    load_replay(&dir, cfg, obs_dim)
}

/// The replay memory in checkpoint directory `dir`, for observations of `obs_dim`.
fn load_replay(dir: &Path, cfg: &TrainConfig, obs_dim: usize) -> Result<ReplayBuffer> {
    let replay = std::fs::File::open(dir.join(REPLAY))
        .with_context(|| format!("cannot open {}", dir.join(REPLAY).display()))?;
    ReplayBuffer::load(&mut BufReader::new(replay), cfg.replay_capacity, obs_dim)
}

/// Reads the current checkpoint of run directory `out` for configuration `cfg` (which may
/// differ from the checkpoint's only in `episodes`): loads the networks and optimisers into
/// `learner`; returns the rest and the replay buffer for observations of `obs_dim`.
pub fn restore(
    out: &Path,
    cfg: &TrainConfig,
    learner: &mut Learner,
    obs_dim: usize,
) -> Result<(Saved, ReplayBuffer)> {
    let (dir, episodes) = current_dir(out)?;
    let state = std::fs::File::open(dir.join(STATE))
        .with_context(|| format!("cannot open {}", dir.join(STATE).display()))?;
    let saved: Saved = ciborium::from_reader(BufReader::new(state))
        .with_context(|| format!("cannot decode {}", dir.join(STATE).display()))?;
    ensure!(
        saved.format == FORMAT && saved.state.episodes == episodes,
        "{} does not match {POINTER}",
        dir.join(STATE).display()
    );
    let same_run = TrainConfig {
        episodes: cfg.episodes,
        ..saved.config.clone()
    };
    ensure!(
        same_run == *cfg,
        "the configuration differs from the checkpoint's (only `episodes` may change on \
         --resume); the checkpoint's:\n{}",
        toml::to_string_pretty(&saved.config)?
    );
    ensure!(
        cfg.episodes >= episodes,
        "the checkpoint is at episode {episodes}: resume with --episodes {episodes} or more"
    );
    learner.load(&dir)?;
    learner.load_optimisers(&dir.join(OPTIMISERS))?;
    learner.resume_at(saved.state.updates);
    restore_selection(&dir, out)?;
    Ok((saved, load_replay(&dir, cfg, obs_dim)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng};

    #[test]
    fn chacha12_is_std_rngs_stream_and_survives_the_round_trip() {
        // rand 0.8's StdRng is ChaCha12: the switch leaves every run's draws as they were.
        let mut std_rng = StdRng::seed_from_u64(42);
        let mut chacha = ChaCha12Rng::seed_from_u64(42);
        for _ in 0..1000 {
            assert_eq!(std_rng.gen::<u64>(), chacha.gen::<u64>());
        }
        let a: f64 = chacha.gen_range(0.0..1.0);
        let mut bytes = Vec::new();
        ciborium::into_writer(&chacha, &mut bytes).unwrap();
        let mut back: ChaCha12Rng = ciborium::from_reader(bytes.as_slice()).unwrap();
        assert_eq!(std_rng.gen_range(0.0..1.0), a);
        for _ in 0..1000 {
            assert_eq!(chacha.gen::<u32>(), back.gen::<u32>());
        }
    }

    #[test]
    fn a_run_started_from_another_inherits_the_replay_memory_of_its_checkpoint() {
        // `init_replay`: the transitions come back as they were saved, so minibatches drawn
        // with one seed are the same; another observation size and a run without a
        // checkpoint are refused with errors that say so.
        use crate::ddpg::replay::{Batch, Transition};
        let run = std::env::temp_dir().join(format!("inherit-replay-{}", std::process::id()));
        let cfg = TrainConfig::default();
        let dim = 3;
        let learner = Learner::new(cfg.learner, dim, 0).unwrap();
        let mut buffer = ReplayBuffer::new(cfg.replay_capacity, dim);
        for i in 0..10 {
            let x = i as f32;
            buffer.push(Transition {
                obs: &[x, -x, 0.5 * x],
                action: x / 10.0,
                reward: -x,
                next_obs: &[x + 1.0, -x, 0.25],
                terminated: i % 3 == 0,
            });
        }
        let saved = Saved {
            format: FORMAT,
            config: cfg.clone(),
            state: LoopState::fresh(&cfg, 2),
            raw: vec![],
            history: PackHistory {
                seed: 0,
                currents_a: vec![],
            },
            restarts: 0,
            metrics_bytes: 0,
            evaluations_bytes: 0,
            events_bytes: 0,
        };
        write(&run, &learner, &buffer, &saved).unwrap();
        let inherited = inherited_replay(&run, &cfg, dim).unwrap();
        assert_eq!(inherited.len(), 10);
        let (mut want, mut got) = (Batch::default(), Batch::default());
        buffer.sample(64, &mut StdRng::seed_from_u64(9), &mut want);
        inherited.sample(64, &mut StdRng::seed_from_u64(9), &mut got);
        assert_eq!(got, want);
        assert!(inherited_replay(&run, &cfg, dim + 1).is_err());
        std::fs::remove_dir_all(&run).unwrap();
        let err = inherited_replay(&run, &cfg, dim).unwrap_err().to_string();
        assert!(err.contains("no resume checkpoint"), "{err}");
    }

    #[test]
    fn the_state_keeps_nan_and_every_bit() {
        let cfg = TrainConfig::default();
        let mut state = LoopState::fresh(&cfg, 3);
        state.critic_loss_sum = 0.1 + 0.2;
        state.episode_return = vec![-1.0 / 3.0, f64::MIN_POSITIVE, -0.0];
        let mut bytes = Vec::new();
        ciborium::into_writer(&state, &mut bytes).unwrap();
        let back: LoopState = ciborium::from_reader(bytes.as_slice()).unwrap();
        assert!(back.last_critic_loss.is_nan() && back.last_eval.mean_return.is_nan());
        assert_eq!(
            back.critic_loss_sum.to_bits(),
            state.critic_loss_sum.to_bits()
        );
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.episode_return), bits(&state.episode_return));
        assert_eq!(back.noise, state.noise);
        assert_eq!(back.rng, state.rng);
    }
}
