//! What a run directory records: `metrics.csv` (a row per training episode),
//! `evaluations.csv` (a row per evaluated start), `summary.json`, and how they are written.

use crate::plant::requests::EvalCell;
use crate::run::evaluation::Evaluation;
use crate::run::tensorboard::EventWriter;
use anyhow::{Context, Result};
use serde::Serialize;
use std::fs::File;
use std::path::{Path, PathBuf};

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
    /// Validation charge time of the last networks (`actor.ot` in the run directory), s
    /// (NaN if not reached).
    pub last_charge_time_s: f64,
    /// Validation return of the last networks.
    pub last_test_return: f64,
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
    /// Time writing TensorBoard's events (within the other times), s.
    pub tensorboard_s: f64,
}

impl Summary {
    /// The selected policy's figures as a Markdown table (for TensorBoard's text tab).
    pub fn markdown(&self) -> String {
        let min = |s: f64| format!("{:.1} min", s / 60.0);
        let rows = [
            ("selected at episode", self.policy_episode.to_string()),
            ("validation charge", min(self.charge_time_s)),
            ("validation return", format!("{:.3}", self.test_return)),
            (
                "mean return over the evaluation set",
                format!("{:.3}", self.mean_test_return),
            ),
            (
                "largest voltage excess",
                format!("{:.1} mV", self.max_voltage_violation_v * 1e3),
            ),
            (
                "largest temperature excess",
                format!("{:.2} K", self.max_temp_violation_k),
            ),
            (
                "largest plating excess",
                format!("{:.1} mV", self.max_plating_violation_v * 1e3),
            ),
            (
                "latest networks' validation charge",
                min(self.last_charge_time_s),
            ),
            ("episodes", self.episodes.to_string()),
            ("gradient updates", self.updates.to_string()),
            ("one update", format!("{:.3} ms", self.update_ms)),
            (
                "one step of the training pack",
                format!("{:.3} ms", self.env_step_ms),
            ),
        ];
        let mut md = String::from("| the run's policy | |\n|---|---|\n");
        for (name, value) in rows {
            md.push_str(&format!("| {name} | {value} |\n"));
        }
        md
    }
}

/// The file of a run with a row per training episode (see [`EpisodeRow`]).
pub const METRICS_FILE: &str = "metrics.csv";

/// The file of a run with every evaluation's outcome start by start (see [`StartRow`]).
pub const EVALUATIONS_FILE: &str = "evaluations.csv";

/// A run's record files as the training loop appends to them: the CSV files and, when
/// the run writes them, TensorBoard's events.
pub struct Records {
    metrics_path: PathBuf,
    /// `metrics.csv`.
    metrics: csv::Writer<File>,
    evaluations_path: PathBuf,
    /// `evaluations.csv`.
    pub evaluations: csv::Writer<File>,
    /// `tensorboard/events.out.tfevents.*`: every column of `metrics.csv` but the wall
    /// time as scalars, and the costs of each evaluation's interval.
    pub events: Option<EventWriter>,
}

/// The lengths of a run's record files, bytes (0: a file not written).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lengths {
    /// `metrics.csv`.
    pub metrics: u64,
    /// `evaluations.csv`.
    pub evaluations: u64,
    /// The event file.
    pub events: u64,
}

/// What the steps of the training pack and the updates cost, in ms each, on average over
/// an interval between two evaluations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalCosts {
    /// One gradient update.
    pub update_ms: f64,
    /// One step of the training pack over gRPC.
    pub env_step_ms: f64,
}

impl Records {
    /// The CSV files of run directory `out`: new, or continued where `appending_metrics` and
    /// `appending_evaluations` say so (a resumed run whose checkpoint recorded them); and
    /// the event file `events`, if the run writes one.
    pub fn open(
        out: &Path,
        appending_metrics: bool,
        appending_evaluations: bool,
        events: Option<EventWriter>,
    ) -> Result<Self> {
        let metrics_path = out.join(METRICS_FILE);
        let metrics = csv_writer(&metrics_path, appending_metrics)?;
        let evaluations_path = out.join(EVALUATIONS_FILE);
        let evaluations = csv_writer(&evaluations_path, appending_evaluations)?;
        Ok(Self {
            metrics_path,
            metrics,
            evaluations_path,
            evaluations,
            events,
        })
    }

    /// Writes an episode's row; with `evaluated` (the costs since the previous
    /// evaluation), the episode is also an evaluation's, whose columns go to the events.
    pub fn episode(&mut self, row: &EpisodeRow, evaluated: Option<IntervalCosts>) -> Result<()> {
        self.metrics.serialize(row)?;
        let Some(events) = &mut self.events else {
            return Ok(());
        };
        events.scalars(
            row.episode,
            &[
                ("episode/train_return", row.train_return),
                (
                    "episode/train_charge_time_min",
                    row.train_charge_time_s / 60.0,
                ),
                ("episode/cut_episodes", row.cut_episodes as f64),
            ],
        )?;
        if let Some(costs) = evaluated {
            events.scalars(
                row.episode,
                &[
                    ("eval/test_return", row.test_return),
                    ("eval/validation_return", row.validation_return),
                    ("eval/charge_time_min", row.charge_time_s / 60.0),
                    ("eval/max_voltage_violation_v", row.max_voltage_violation_v),
                    ("eval/max_temp_violation_k", row.max_temp_violation_k),
                    ("eval/max_plating_violation_v", row.max_plating_violation_v),
                    ("learner/critic_loss", row.critic_loss),
                    ("learner/q_mean", row.q_mean),
                    ("learner/dq_da_mean", row.dq_da_mean),
                    ("learner/pre_tanh_mean", row.pre_tanh_mean),
                    ("learner/saturated_frac", row.saturated_frac),
                    ("cost/update_ms", costs.update_ms),
                    ("cost/env_step_ms", costs.env_step_ms),
                ],
            )?;
        }
        Ok(())
    }

    /// Writes out every file's buffered rows.
    pub fn flush(&mut self) -> Result<()> {
        self.metrics.flush()?;
        self.evaluations.flush()?;
        if let Some(events) = &mut self.events {
            events.flush()?;
        }
        Ok(())
    }

    /// The files' lengths, bytes, their buffered rows written out first.
    pub fn lengths(&mut self) -> Result<Lengths> {
        self.flush()?;
        Ok(Lengths {
            metrics: self.metrics_path.metadata()?.len(),
            evaluations: self.evaluations_path.metadata()?.len(),
            events: match &mut self.events {
                Some(events) => events.len()?,
                None => 0,
            },
        })
    }
}

/// A CSV file of a run, new (with its header) or, when `appending`, continued.
fn csv_writer(path: &Path, appending: bool) -> Result<csv::Writer<File>> {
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

/// Reads `metrics.csv` back into rows (by column name; a value that is not a number is NaN).
pub fn read_metrics(path: &Path) -> Result<Vec<EpisodeRow>> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    r.deserialize()
        .map(|row| row.with_context(|| format!("bad row in {}", path.display())))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::requests::evaluation_starts;
    use crate::plant::requests::tests::cfg;
    use crate::run::evaluation::tests::part;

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
