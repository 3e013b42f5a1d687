//! TensorBoard's event files of `ddpg-agent train`, read back with TensorBoard's own
//! readers (`tests/python/tfevents.py`; `pip install tensorboard`): every scalar is its
//! column of `metrics.csv` (as the float32 TensorBoard keeps) at every episode or every
//! evaluation, and no step is written twice.

use battery_e2e::{json, metrics};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

/// The runs under `logdir` as TensorBoard reads them (see `tests/python/tfevents.py`), or
/// None when this machine's python3 has no tensorboard (under CI=true that fails instead).
pub fn events(logdir: &Path) -> Option<Value> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/tfevents.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(logdir)
        .output()
        .expect("run python3");
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() && stderr.contains("No module named 'tensorboard'") {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI has no tensorboard for python3: pip install tensorboard"
        );
        eprintln!("skipped: python3 has no tensorboard (pip install tensorboard)");
        return None;
    }
    assert!(out.status.success(), "{}:\n{stderr}", script.display());
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

/// Each scalar tag of a run and the column of `metrics.csv` it shows, divided by this.
const EPISODE_TAGS: [(&str, &str, f64); 3] = [
    ("episode/train_return", "train_return", 1.0),
    ("episode/train_charge_time_min", "train_charge_time_s", 60.0),
    ("episode/cut_episodes", "cut_episodes", 1.0),
];

/// The same for the scalars of each evaluation.
const EVALUATION_TAGS: [(&str, &str, f64); 11] = [
    ("eval/test_return", "test_return", 1.0),
    ("eval/validation_return", "validation_return", 1.0),
    ("eval/charge_time_min", "charge_time_s", 60.0),
    (
        "eval/max_voltage_violation_v",
        "max_voltage_violation_v",
        1.0,
    ),
    ("eval/max_temp_violation_k", "max_temp_violation_k", 1.0),
    (
        "eval/max_plating_violation_v",
        "max_plating_violation_v",
        1.0,
    ),
    ("learner/critic_loss", "critic_loss", 1.0),
    ("learner/q_mean", "q_mean", 1.0),
    ("learner/dq_da_mean", "dq_da_mean", 1.0),
    ("learner/pre_tanh_mean", "pre_tanh_mean", 1.0),
    ("learner/saturated_frac", "saturated_frac", 1.0),
];

/// The costs of each evaluation's interval: measured, so only their steps and signs are
/// checked.
pub const COST_TAGS: [&str; 2] = ["cost/update_ms", "cost/env_step_ms"];

/// A run's scalars: tag -> (step, value; NaN for null).
pub type Scalars = BTreeMap<String, Vec<(u64, f64)>>;

pub fn scalars(run: &Value) -> Scalars {
    let values = run["scalars"].as_object().expect("scalars");
    values
        .iter()
        .map(|(tag, points)| {
            let points = points
                .as_array()
                .unwrap()
                .iter()
                .map(|p| (p[0].as_u64().unwrap(), p[1].as_f64().unwrap_or(f64::NAN)));
            (tag.clone(), points.collect())
        })
        .collect()
}

/// The float32 TensorBoard keeps of a metrics.csv field divided by `scale`.
fn as_stored(field: &str, scale: f64) -> f64 {
    let x: f64 = field.parse().unwrap_or(f64::NAN);
    f64::from((x / scale) as f32)
}

pub fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// Checks run `run` (as [`events`] gives it) against run directory `dir`: every scalar a
/// column of its metrics.csv at every episode (or evaluation), nothing else, no step twice,
/// and the policy's text once at the end.
pub fn assert_events_match_metrics(run: &Value, dir: &Path) {
    let records: Vec<(String, u64)> = run["records"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r[0].as_str().unwrap().to_string(), r[1].as_u64().unwrap()))
        .collect();
    let mut seen = BTreeSet::new();
    for r in &records {
        assert!(
            seen.insert(r.clone()),
            "{r:?} written twice in {}",
            dir.display()
        );
    }
    let (header, rows) = metrics(dir);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let evaluated: BTreeSet<u64> = {
        let mut r = csv::Reader::from_path(dir.join("evaluations.csv")).unwrap();
        r.records()
            .map(|e| e.unwrap()[0].parse().unwrap())
            .collect()
    };
    let scalars = scalars(run);
    let check = |tag: &str, column: &str, scale: f64, only: &dyn Fn(u64) -> bool| {
        let want: Vec<(u64, f64)> = rows
            .iter()
            .map(|row| {
                (
                    row[col("episode")].parse().unwrap(),
                    as_stored(&row[col(column)], scale),
                )
            })
            .filter(|(episode, _)| only(*episode))
            .collect();
        let got = &scalars[tag];
        assert_eq!(got.len(), want.len(), "{tag}: points in {}", dir.display());
        for ((s, v), (e, w)) in got.iter().zip(&want) {
            assert!(
                s == e && same(*v, *w),
                "{tag} at {s}: {v}, metrics.csv {e}: {w}"
            );
        }
    };
    for (tag, column, scale) in EPISODE_TAGS {
        check(tag, column, scale, &|_| true);
    }
    for (tag, column, scale) in EVALUATION_TAGS {
        check(tag, column, scale, &|e| evaluated.contains(&e));
    }
    // The costs are measured by the process that ran the interval, from its start: the first
    // evaluation of each process (of the run, and after each resume, where `wall_s` starts
    // again) may have seen no update yet (NaN); every other one did.
    let wall_s: Vec<f64> = rows
        .iter()
        .map(|row| row[col("wall_s")].parse().unwrap())
        .collect();
    let starts: Vec<u64> = std::iter::once(0)
        .chain(
            (1..rows.len())
                .filter(|&k| wall_s[k] < wall_s[k - 1])
                .map(|k| rows[k][col("episode")].parse::<u64>().unwrap() - 1),
        )
        .collect();
    let first_of_a_process: BTreeSet<u64> = starts
        .iter()
        .filter_map(|&s| evaluated.iter().copied().find(|&e| e > s))
        .collect();
    for tag in COST_TAGS {
        let steps: BTreeSet<u64> = scalars[tag].iter().map(|p| p.0).collect();
        assert_eq!(steps, evaluated, "{tag}: one per evaluation");
        for &(step, ms) in &scalars[tag] {
            assert!(
                (ms.is_finite() && ms > 0.0) || (ms.is_nan() && first_of_a_process.contains(&step)),
                "{tag} at {step}: {ms}"
            );
        }
    }
    let known: BTreeSet<&str> = EPISODE_TAGS
        .iter()
        .chain(&EVALUATION_TAGS)
        .map(|t| t.0)
        .chain(COST_TAGS)
        .collect();
    let written: BTreeSet<&str> = scalars.keys().map(String::as_str).collect();
    assert_eq!(written, known, "the scalars of {}", dir.display());
    let summary = json(&dir.join("summary.json"));
    let texts = &run["texts"]["policy"];
    assert_eq!(texts.as_array().unwrap().len(), 1, "{texts}");
    assert_eq!(texts[0][0], summary["episodes"]);
    let policy = format!("| selected at episode | {} |", summary["policy_episode"]);
    assert!(texts[0][1].as_str().unwrap().contains(&policy), "{texts}");
}

/// The one run of `logdir` (a run directory) as [`events`] reads it.
pub fn only_run(events: &Value) -> &Value {
    let runs = events.as_object().unwrap();
    assert_eq!(runs.len(), 1, "{:?}", runs.keys());
    runs.values().next().unwrap()
}
