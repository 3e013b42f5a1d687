//! The study directory: its run directories by name, what each run directory holds as the
//! report reads it, and the study's wall times (`timing.json`).

use crate::config::ObsMode;
use crate::run::records::{read_metrics, EpisodeRow, METRICS_FILE};
use anyhow::{bail, Context, Result};
use serde_json::Value;
use std::path::Path;

/// The two observation variants the paper compares.
pub const VARIANTS: [ObsMode; 2] = [ObsMode::Reduced, ObsMode::Full];

/// The run directory of the fresh-cell run of `obs` and `seed`.
pub fn run_name(obs: ObsMode, seed: u64) -> String {
    format!("{obs:?}-seed{seed}").to_lowercase()
}

/// The run directory of its adaptation on the aged cell.
pub fn aged_name(obs: ObsMode, seed: u64) -> String {
    format!("{}-aged", run_name(obs, seed))
}

/// The file in a fresh run's directory that holds its policy's evaluation on the aged cell.
pub const FRESH_ON_AGED: &str = "fresh_policy_on_aged.json";

/// The seeds N of the directories `{prefix}N` under `out`, in order.
pub fn seeds_named(out: &Path, prefix: &str) -> Result<Vec<u64>> {
    let mut seeds: Vec<u64> = std::fs::read_dir(out)
        .with_context(|| format!("cannot read {}", out.display()))?
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|n| n.strip_prefix(prefix)?.parse().ok())
        .collect();
    seeds.sort_unstable();
    Ok(seeds)
}

/// Wall-clock times of a study.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Timing {
    /// The commit the study ran from.
    pub commit: String,
    /// The whole study, s.
    pub total_s: f64,
    /// Until the last paper trial finished, s (queued after them, scenarios may overlap it).
    #[serde(default)]
    pub paper_s: Option<f64>,
    /// Trials run at once.
    pub jobs: usize,
    /// Nodes of the Ray cluster the trials ran on (`python -m battery_sim.ray`), each with
    /// its own server; none: one machine and one server.
    #[serde(default)]
    pub cluster_nodes: Option<usize>,
    /// Each trial (fresh run, its evaluation on the aged cell, its adaptation), s.
    pub trials: Vec<(String, f64)>,
}

/// The commit checked out, and whether it has uncommitted changes.
pub fn git_commit() -> String {
    let out = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match (
        out(&["rev-parse", "--short=12", "HEAD"]),
        out(&["status", "--porcelain", "--untracked-files=no"]),
    ) {
        (Some(c), Some(s)) if s.is_empty() => c,
        (Some(c), Some(_)) => format!("{c} (with uncommitted changes)"),
        _ => "unknown (not run from a git checkout)".into(),
    }
}

/// A number from a JSON file; `null` (how NaN is written) reads back as NaN.
pub fn num(v: &Value, key: &str) -> f64 {
    v.get(key).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

/// A JSON file of the study, failing by name when it is missing.
pub fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("missing {}: the study is incomplete", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("bad JSON in {}", path.display()))
}

/// A validation trajectory (rows `t_s, current_a, voltage_v, temp_k, soc`) from JSON.
pub fn trajectory(v: &Value) -> Vec<[f64; 5]> {
    v.get("trajectory")
        .and_then(Value::as_array)
        .map(|rows| {
            rows.iter()
                .filter_map(Value::as_array)
                .map(|r| {
                    std::array::from_fn(|i| r.get(i).and_then(Value::as_f64).unwrap_or(f64::NAN))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// What one run directory holds.
pub struct Run {
    /// metrics.csv.
    pub rows: Vec<EpisodeRow>,
    /// summary.json.
    pub summary: Value,
    /// validation.json: the policy's validation charge.
    pub validation: Value,
    /// The governor's entry of baselines.json.
    pub governor: Value,
}

impl Run {
    /// Reads `dir`, failing by name on anything missing.
    pub fn read(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            bail!(
                "missing run directory {}: the study is incomplete",
                dir.display()
            );
        }
        let rows = read_metrics(&dir.join(METRICS_FILE))?;
        if rows.is_empty() {
            bail!("{} has no episodes", dir.join(METRICS_FILE).display());
        }
        let baselines = read_json(&dir.join("baselines.json"))?;
        let governor = baselines
            .as_array()
            .and_then(|b| {
                b.iter().find(|r| {
                    r["name"]
                        .as_str()
                        .is_some_and(|n| n.starts_with("governor"))
                })
            })
            .cloned()
            .with_context(|| format!("no governor in {}/baselines.json", dir.display()))?;
        Ok(Self {
            rows,
            summary: read_json(&dir.join("summary.json"))?,
            validation: read_json(&dir.join("validation.json"))?,
            governor,
        })
    }

    /// Mean training return over the last `n` episodes (with exploration noise).
    pub fn converged_train_return(&self, n: usize) -> f64 {
        let tail = &self.rows[self.rows.len().saturating_sub(n)..];
        tail.iter().map(|r| r.train_return).sum::<f64>() / tail.len() as f64
    }
}

/// Violations at or below these count as none: 1 mV and 0.1 K, the sensors' resolution.
pub const NO_VOLTAGE_VIOLATION_V: f64 = 1e-3;
/// See [`NO_VOLTAGE_VIOLATION_V`].
pub const NO_TEMP_VIOLATION_K: f64 = 0.1;
