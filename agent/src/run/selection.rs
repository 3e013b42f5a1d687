//! Which of a run's policies it keeps: DDPG's policy keeps moving after it has converged
//! (a late update can undo a good one), so a run keeps the networks of the evaluation that
//! did best on the held-out evaluation starts, the validation start excluded, and reports
//! that policy. The latest networks stay in the run directory too; `--resume` reads `resume/`.

use crate::config::{TrainConfig, CONFIG_FILE};
use crate::ddpg::learner::Learner;
use crate::run::evaluation::Evaluation;
use crate::run::files::write_json;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The subdirectory of a run that holds the selected policy's networks.
pub const POLICY_DIR: &str = "policy";

/// Where a run's selected networks are: `run/policy/`, or `run/` itself for a run written
/// before selection existed.
pub fn policy_dir(run: &Path) -> PathBuf {
    let selected = run.join(POLICY_DIR);
    if selected.join("actor.ot").exists() {
        selected
    } else {
        run.to_path_buf()
    }
}

/// How one evaluation ranks: a policy that kept every held-out start within its limits
/// beats one that did not; then the higher mean held-out return wins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Training episodes completed when the policy was evaluated.
    pub episode: usize,
    /// No held-out start broke a limit.
    pub within_limits: bool,
    /// Mean return over the held-out starts.
    pub held_out_return: f64,
}

impl Score {
    /// The score of `ev`, taken after `episode` training episodes.
    pub fn of(ev: &Evaluation, episode: usize) -> Self {
        Self {
            episode,
            within_limits: !ev.held_out_violated,
            held_out_return: ev.held_out_return,
        }
    }

    /// Whether this score ranks at least as high as `other` (ties go to the later policy).
    fn at_least(&self, other: &Score) -> bool {
        (self.within_limits, self.held_out_return) >= (other.within_limits, other.held_out_return)
    }
}

/// The file beside the selected networks that holds their score.
const SCORE_FILE: &str = "selected.json";

/// The best policy so far, saved under `run/policy/` with its score in `selected.json` and
/// the run's `config.toml`, so that `policy/` evaluates on its own (also copied elsewhere).
pub struct Selection {
    dir: PathBuf,
    best: Option<Score>,
    /// The run's configuration, as `config.toml` holds it.
    config_toml: String,
}

impl Selection {
    /// The selection of the run in `run` with configuration `cfg`: empty, or when `resume`,
    /// the one saved there.
    pub fn open(run: &Path, resume: bool, cfg: &TrainConfig) -> Result<Self> {
        let dir = run.join(POLICY_DIR);
        std::fs::create_dir_all(&dir)?;
        let saved = dir.join(SCORE_FILE);
        let best = if resume && saved.exists() {
            let text = std::fs::read_to_string(&saved)?;
            Some(
                serde_json::from_str(&text)
                    .with_context(|| format!("cannot read {}", saved.display()))?,
            )
        } else {
            None
        };
        Ok(Self {
            dir,
            best,
            config_toml: toml::to_string_pretty(cfg)?,
        })
    }

    /// Offers the learner's current policy, evaluated as `ev`: keeps it when it ranks at
    /// least as high as the best so far (a NaN return never does); says whether it did.
    pub fn offer(&mut self, learner: &Learner, ev: &Evaluation, episode: usize) -> Result<bool> {
        let score = Score::of(ev, episode);
        if score.held_out_return.is_nan() || self.best.is_some_and(|b| !score.at_least(&b)) {
            return Ok(false);
        }
        learner.save(&self.dir)?;
        std::fs::write(self.dir.join(CONFIG_FILE), &self.config_toml)?;
        write_json(&self.dir.join(SCORE_FILE), &score)?;
        self.best = Some(score);
        Ok(true)
    }

    /// The selected policy's score (None when no evaluation gave a return).
    pub fn best(&self) -> Option<Score> {
        self.best
    }

    /// The selected policy's actor file.
    pub fn actor_path(&self) -> PathBuf {
        self.dir.join("actor.ot")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(within_limits: bool, held_out_return: f64) -> Score {
        Score {
            episode: 0,
            within_limits,
            held_out_return,
        }
    }

    #[test]
    fn a_policy_within_limits_beats_a_faster_one_that_breaks_them() {
        assert!(score(true, -5.0).at_least(&score(false, -2.0)));
        assert!(!score(false, -2.0).at_least(&score(true, -5.0)));
    }

    #[test]
    fn among_policies_within_limits_the_higher_return_wins_and_ties_go_to_the_later() {
        assert!(score(true, -2.0).at_least(&score(true, -3.0)));
        assert!(!score(true, -3.0).at_least(&score(true, -2.0)));
        assert!(score(true, -3.0).at_least(&score(true, -3.0)));
    }
}
