//! The paper's study: both state variants over seeds on the fresh cell, then each fresh
//! policy on the aged cell and trained on from its checkpoint; trials run concurrently.
//! The report (`report.md` and its figures) is made from the run directories alone, so
//! `ddpg-agent report DIR` redraws it and fails on any run that is missing.

use crate::config::{CellPreset, TrainConfig};
use crate::env::{ObsMode, Server};
use crate::experiment::{eval_checkpoint, train_and_report, EvalStart};
use crate::plots::{self, mean_ci};
use crate::scenarios::{self, Scenario};
use crate::selection::policy_dir;
use crate::train::{write_json, EpisodeRow, RunPaths};
use anyhow::{bail, Context, Result};
use serde_json::Value;
use std::fmt::Write as _;
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// The two observation variants the paper compares.
pub const VARIANTS: [ObsMode; 2] = [ObsMode::Reduced, ObsMode::Full];

/// A study's shape: what every trial shares and how many there are.
#[derive(Debug, Clone)]
pub struct StudyPlan {
    /// Settings every fresh-cell run shares (obs, seed and cell are set per trial).
    pub base: TrainConfig,
    /// Seeds per variant.
    pub seeds: u64,
    /// Episodes of each adaptation run on the aged cell.
    pub aged_episodes: usize,
    /// Trials run at once.
    pub jobs: usize,
    /// Scenarios of the limits that bind, queued after the paper's trials.
    pub scenarios: Vec<Scenario>,
    /// Seeds per scenario.
    pub scenario_seeds: u64,
}

/// One unit of work in the study's queue.
#[derive(Debug, Clone, Copy)]
enum Trial {
    /// A fresh run, its policy on the aged cell, and its adaptation.
    Paper(ObsMode, u64),
    /// One scenario run.
    Scenario(Scenario, u64),
}

impl Trial {
    fn name(self) -> String {
        match self {
            Trial::Paper(obs, seed) => run_name(obs, seed),
            Trial::Scenario(s, seed) => s.run_name(seed),
        }
    }

    /// The run directories the trial writes inside the study directory.
    fn run_names(self) -> Vec<String> {
        match self {
            Trial::Paper(obs, seed) => vec![run_name(obs, seed), aged_name(obs, seed)],
            Trial::Scenario(s, seed) => vec![s.run_name(seed)],
        }
    }
}

fn run_name(obs: ObsMode, seed: u64) -> String {
    format!("{obs:?}-seed{seed}").to_lowercase()
}

fn aged_name(obs: ObsMode, seed: u64) -> String {
    format!("{}-aged", run_name(obs, seed))
}

/// The file in a fresh run's directory that holds its policy's evaluation on the aged cell.
const FRESH_ON_AGED: &str = "fresh_policy_on_aged.json";

/// One trial: train on the fresh cell, evaluate that policy on the aged cell, train on.
async fn paper_trial(
    plan: &StudyPlan,
    server: &Server,
    out: &Path,
    obs: ObsMode,
    seed: u64,
) -> Result<()> {
    let cfg = TrainConfig {
        obs,
        seed,
        cell: CellPreset::Fresh,
        ..plan.base.clone()
    };
    let dir = out.join(run_name(obs, seed));
    let paths = |out: PathBuf, init_from| run_paths(plan, server, out, init_from);
    train_and_report(&cfg, &paths(dir.clone(), None)).await?;
    let aged_cfg = cfg.adaptation_run(plan.aged_episodes);
    let before = eval_checkpoint(
        &aged_cfg,
        server,
        &policy_dir(&dir).join("actor.ot"),
        &EvalStart::validation(&cfg),
    )
    .await?;
    write_json(&dir.join(FRESH_ON_AGED), &before)?;
    train_and_report(&aged_cfg, &paths(out.join(aged_name(obs, seed)), Some(dir))).await?;
    Ok(())
}

fn run_paths(
    plan: &StudyPlan,
    server: &Server,
    out: PathBuf,
    init_from: Option<PathBuf>,
) -> RunPaths {
    RunPaths {
        servers: vec![server.clone()],
        out,
        init_from,
        resume: false,
        retry: crate::reconnect::RetryPolicy::default(),
        // One trial at a time on a terminal: a bar; in a log or beside others: none.
        progress_bar: plan.jobs == 1 && std::io::stderr().is_terminal(),
    }
}

/// Runs one trial; returns its wall time, s.
async fn run_trial(plan: &StudyPlan, server: &Server, out: &Path, trial: Trial) -> Result<f64> {
    let started = Instant::now();
    match trial {
        Trial::Paper(obs, seed) => paper_trial(plan, server, out, obs, seed).await?,
        Trial::Scenario(scenario, seed) => {
            let paths = run_paths(plan, server, out.join(scenario.run_name(seed)), None);
            scenarios::trial(scenario, &plan.base, &paths, seed).await?
        }
    }
    Ok(started.elapsed().as_secs_f64())
}

/// What one trial run on its own left in the study directory.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrialDone {
    /// The trial's name (its first run directory).
    pub trial: String,
    /// Its run directories, inside the study directory.
    pub runs: Vec<String>,
    /// Its wall time, s.
    pub wall_s: f64,
    /// The commit it ran from.
    pub commit: String,
}

/// Runs one trial of the study into `out` with the study's `config.toml` beside it, as a
/// node of a cluster does for its share: the paper's trial of `plan.base`'s observation
/// mode and seed, or the run of `scenario` with that seed.
pub fn run_single_trial(
    plan: &StudyPlan,
    server: &Server,
    out: &Path,
    scenario: Option<Scenario>,
) -> Result<TrialDone> {
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("config.toml"), toml::to_string_pretty(&plan.base)?)?;
    let seed = plan.base.seed;
    let trial = scenario.map_or(Trial::Paper(plan.base.obs, seed), |s| {
        Trial::Scenario(s, seed)
    });
    let wall_s = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?
        .block_on(run_trial(plan, server, out, trial))
        .with_context(|| format!("trial {}", trial.name()))?;
    Ok(TrialDone {
        trial: trial.name(),
        runs: trial.run_names(),
        wall_s,
        commit: git_commit(),
    })
}

/// Runs every trial, `plan.jobs` at a time (each on its own thread and connection), then
/// writes the report. Trials are ordered so that concurrent ones mix both variants.
pub fn run_study(plan: &StudyPlan, server: &Server, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("config.toml"), toml::to_string_pretty(&plan.base)?)?;
    // The code that runs is the code checked out now, whatever is committed meanwhile.
    let commit = git_commit();
    let mut trials: Vec<Trial> = (0..plan.seeds)
        .flat_map(|s| VARIANTS.map(|v| Trial::Paper(v, s)))
        .collect();
    for &scenario in &plan.scenarios {
        trials.extend((0..plan.scenario_seeds).map(|s| Trial::Scenario(scenario, s)));
    }
    let next = AtomicUsize::new(0);
    // Each finished trial with its wall time and when it finished since the start, s.
    let finished = Mutex::new(Vec::new());
    let started = Instant::now();
    std::thread::scope(|scope| -> Result<()> {
        let workers: Vec<_> = (0..plan.jobs.max(1))
            .map(|_| {
                scope.spawn(|| -> Result<()> {
                    let runtime = tokio::runtime::Builder::new_current_thread()
                        .enable_all()
                        .build()?;
                    loop {
                        let k = next.fetch_add(1, Ordering::SeqCst);
                        let Some(&trial) = trials.get(k) else {
                            return Ok(());
                        };
                        let wall = runtime
                            .block_on(run_trial(plan, server, out, trial))
                            .with_context(|| format!("trial {}", trial.name()))?;
                        let since_start_s = started.elapsed().as_secs_f64();
                        eprintln!(
                            "[{}/{}] {} done in {wall:.0} s ({since_start_s:.0} s since the start)",
                            k + 1,
                            trials.len(),
                            trial.name(),
                        );
                        finished.lock().unwrap().push((trial, wall, since_start_s));
                    }
                })
            })
            .collect();
        for w in workers {
            w.join().expect("a trial thread panicked")?;
        }
        Ok(())
    })?;
    let finished = finished.into_inner().unwrap();
    let paper_s = finished
        .iter()
        .filter(|(t, ..)| matches!(t, Trial::Paper(..)))
        .map(|&(.., done_s)| done_s)
        .reduce(f64::max);
    let mut walls: Vec<(String, f64)> = finished.iter().map(|&(t, w, _)| (t.name(), w)).collect();
    walls.sort_by(|a, b| a.0.cmp(&b.0));
    let timing = Timing {
        commit,
        total_s: started.elapsed().as_secs_f64(),
        paper_s,
        jobs: plan.jobs,
        cluster_nodes: None,
        trials: walls,
    };
    write_json(&out.join("timing.json"), &timing)?;
    write_report(out)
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

/// A number from a JSON file; `null` (how NaN is written) reads back as NaN.
pub(crate) fn num(v: &Value, key: &str) -> f64 {
    v.get(key).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("missing {}: the study is incomplete", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("bad JSON in {}", path.display()))
}

/// A validation trajectory (rows `t_s, current_a, voltage_v, temp_k, soc`) from JSON.
pub(crate) fn trajectory(v: &Value) -> Vec<[f64; 5]> {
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
pub(crate) struct Run {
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
        let rows = plots::read_metrics(&dir.join("metrics.csv"))?;
        if rows.is_empty() {
            bail!("{} has no episodes", dir.join("metrics.csv").display());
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
    fn converged_train_return(&self, n: usize) -> f64 {
        let tail = &self.rows[self.rows.len().saturating_sub(n)..];
        tail.iter().map(|r| r.train_return).sum::<f64>() / tail.len() as f64
    }
}

/// Violations at or below these count as none: 1 mV and 0.1 K, the sensors' resolution.
pub(crate) const NO_VOLTAGE_VIOLATION_V: f64 = 1e-3;
/// See [`NO_VOLTAGE_VIOLATION_V`].
pub(crate) const NO_TEMP_VIOLATION_K: f64 = 0.1;

/// Episodes until the testing return stays within `band` (relative) of its final value with
/// no violation from then on; NaN when the final policy violates a limit or does not charge
/// (a policy that settles at no current has not adapted).
pub fn episodes_to_settle(rows: &[EpisodeRow], band: f64) -> f64 {
    let Some(last) = rows.last() else {
        return f64::NAN;
    };
    let settled = |r: &EpisodeRow| {
        (r.test_return - last.test_return).abs() <= band * last.test_return.abs()
            && r.max_voltage_violation_v <= NO_VOLTAGE_VIOLATION_V
            && r.max_temp_violation_k <= NO_TEMP_VIOLATION_K
    };
    if !settled(last) || !last.charge_time_s.is_finite() {
        return f64::NAN;
    }
    let first_settled = rows.iter().rposition(|r| !settled(r)).map_or(0, |k| k + 1);
    rows[first_settled].episode as f64
}

/// One table row: a statistic over seeds for each variant, beside the paper's values.
fn table_row(
    md: &mut String,
    name: &str,
    values: [Vec<f64>; 2],
    digits: usize,
    paper: (&str, &str),
) {
    let _ = writeln!(
        md,
        "| {name} | {} | {} | {} | {} |",
        pm(&values[0], digits),
        pm(&values[1], digits),
        paper.0,
        paper.1
    );
}

fn view(c: &[(String, Vec<Vec<EpisodeRow>>)]) -> Vec<(&str, Vec<Vec<EpisodeRow>>)> {
    c.iter().map(|(l, r)| (l.as_str(), r.clone())).collect()
}

/// "m ± h" over seeds (95 % Student t), or "n/a".
fn pm(xs: &[f64], digits: usize) -> String {
    match mean_ci(xs) {
        None => "n/a".into(),
        Some((m, _)) if xs.iter().filter(|x| x.is_finite()).count() == 1 => {
            format!("{m:.digits$}")
        }
        Some((m, h)) => format!("{m:.digits$} ± {h:.digits$}"),
    }
}

/// Whether two 95 % intervals are disjoint.
pub fn intervals_separate(a: &[f64], b: &[f64]) -> Option<bool> {
    let ((ma, ha), (mb, hb)) = (mean_ci(a)?, mean_ci(b)?);
    Some(ma + ha < mb - hb || mb + hb < ma - ha)
}

fn git_commit() -> String {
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

/// Writes `report.md` and its figures from the run directories under `out`.
pub fn write_report(out: &Path) -> Result<()> {
    let base: TrainConfig = toml::from_str(
        &std::fs::read_to_string(out.join("config.toml"))
            .with_context(|| format!("missing {}/config.toml", out.display()))?,
    )?;
    let timing: Option<Timing> = std::fs::read_to_string(out.join("timing.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let seeds = seeds_present(out)?;
    let mut fresh = Vec::new();
    let mut aged = Vec::new();
    let mut before = Vec::new();
    for obs in VARIANTS {
        let runs: Vec<Run> = seeds
            .iter()
            .map(|&s| Run::read(&out.join(run_name(obs, s))))
            .collect::<Result<_>>()?;
        let adapted: Vec<Run> = seeds
            .iter()
            .map(|&s| Run::read(&out.join(aged_name(obs, s))))
            .collect::<Result<_>>()?;
        let evals: Vec<Value> = seeds
            .iter()
            .map(|&s| read_json(&out.join(run_name(obs, s)).join(FRESH_ON_AGED)))
            .collect::<Result<_>>()?;
        fresh.push(runs);
        aged.push(adapted);
        before.push(evals);
    }
    let label = |obs: ObsMode| format!("{obs:?} state").to_lowercase();
    let curves = |runs: &[Vec<Run>]| -> Vec<(String, Vec<Vec<EpisodeRow>>)> {
        VARIANTS
            .iter()
            .zip(runs)
            .map(|(&obs, rs)| (label(obs), rs.iter().map(|r| r.rows.clone()).collect()))
            .collect()
    };
    let n = seeds.len();
    plots::learning_curves_png(
        &out.join("fresh_curves.png"),
        &format!("Fresh cell: mean and 95 % band over {n} seeds"),
        &view(&curves(&fresh)),
    )?;
    plots::learning_curves_png(
        &out.join("aged_curves.png"),
        &format!("Aged cell, trained on from the fresh checkpoints: {n} seeds"),
        &view(&curves(&aged)),
    )?;
    let limits = crate::experiment::default_limits();
    let traj = |v: &Value| trajectory(v);
    let fresh_traces: Vec<(String, Vec<[f64; 5]>)> = vec![
        (
            format!("{}, seed {}", label(VARIANTS[0]), seeds[0]),
            traj(&fresh[0][0].validation),
        ),
        (
            format!("{}, seed {}", label(VARIANTS[1]), seeds[0]),
            traj(&fresh[1][0].validation),
        ),
        ("governor (model-based)".into(), traj(&fresh[0][0].governor)),
    ];
    let aged_traces: Vec<(String, Vec<[f64; 5]>)> = vec![
        (
            format!("{}: fresh policy", label(VARIANTS[0])),
            traj(&before[0][0]),
        ),
        (
            format!("{}: adapted", label(VARIANTS[0])),
            traj(&aged[0][0].validation),
        ),
        (
            format!("{}: fresh policy", label(VARIANTS[1])),
            traj(&before[1][0]),
        ),
        (
            format!("{}: adapted", label(VARIANTS[1])),
            traj(&aged[1][0].validation),
        ),
        (
            "governor on the aged cell".into(),
            traj(&aged[0][0].governor),
        ),
    ];
    for (file, title, traces) in [
        (
            "validation_fresh.png",
            "Validation charge, fresh cell (3.6 V, 27 °C)",
            &fresh_traces,
        ),
        (
            "validation_aged.png",
            "Validation charge, aged cell: fresh vs adapted policy",
            &aged_traces,
        ),
    ] {
        let runs: Vec<(&str, &[[f64; 5]])> = traces
            .iter()
            .map(|(l, t)| (l.as_str(), t.as_slice()))
            .collect();
        plots::validation_png(&out.join(file), title, &runs, limits)?;
    }

    let mut md =
        String::from("# The paper's study: full vs reduced state, and adaptation to ageing\n\n");
    let commit = timing.as_ref().map_or_else(
        || "unknown (no timing.json)".to_string(),
        |t| t.commit.clone(),
    );
    writeln!(
        md,
        "Made by `bash scripts/study.sh` (see the README) from commit `{commit}`; this report drawn by `ddpg-agent report` at commit `{}`.",
        git_commit()
    )?;
    writeln!(
        md,
        "{n} seeds per variant ({}); {} episodes on the fresh cell, {} on the aged cell \
         (`aged` preset: film resistance 0.02 Ohm m^2 per electrode, heat generation x2.5), \
         starting from each fresh run's policy, with {} gradient updates per transition \
         collected there and exploration noise {} (on the fresh cell: {} update and noise {}, \
         the paper's; see docs/adaptation-variants.md). Means with 95 % Student-t intervals over seeds.",
        seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        base.episodes,
        aged[0][0].rows.last().map_or(0, |r| r.episode),
        base.adaptation.updates_per_transition,
        base.adaptation.noise,
        base.updates_per_transition,
        base.noise,
    )?;
    writeln!(
        md,
        "Each run reports the policy of the evaluation that did best on the {} held-out \
         evaluation starts (within the limits first, then the higher mean return; the \
         validation start takes no part in the choice); the learning curves show every \
         evaluation.\n",
        base.eval_random_cells
    )?;
    writeln!(
        md,
        "## Fresh cell\n\n![fresh-cell learning curves](fresh_curves.png)\n"
    )?;
    writeln!(md, "![validation charge](validation_fresh.png)\n")?;
    writeln!(
        md,
        "| | reduced state (SOC, T) | full state (61) | paper, reduced | paper, full |"
    )?;
    writeln!(md, "|---|---|---|---|---|")?;
    let row =
        |md: &mut String, name: &str, f: &dyn Fn(&Run) -> f64, d: usize, paper: (&str, &str)| {
            let values = [0, 1].map(|k| fresh[k].iter().map(f).collect());
            table_row(md, name, values, d, paper);
        };
    row(
        &mut md,
        "training return, last 100 episodes",
        &|r| r.converged_train_return(100),
        2,
        ("about -10", "about -10"),
    );
    row(
        &mut md,
        "testing return, final (5 starts)",
        &|r| num(&r.summary, "mean_test_return"),
        2,
        ("about -5", "about -5"),
    );
    row(
        &mut md,
        "validation return",
        &|r| num(&r.summary, "test_return"),
        2,
        ("-5.38", "-4.69"),
    );
    row(
        &mut md,
        "validation charge time, min",
        &|r| num(&r.summary, "charge_time_s") / 60.0,
        1,
        ("about 40", "about 40"),
    );
    row(
        &mut md,
        "governor, min",
        &|r| num(&r.governor, "charge_time_s") / 60.0,
        1,
        ("", ""),
    );
    row(
        &mut md,
        "largest V excess over the 5 starts, mV",
        &|r| num(&r.summary, "max_voltage_violation_v") * 1e3,
        2,
        ("0", "0"),
    );
    row(
        &mut md,
        "largest T excess over the 5 starts, K",
        &|r| num(&r.summary, "max_temp_violation_k"),
        2,
        ("0", "0"),
    );
    row(
        &mut md,
        "cost of one update, ms",
        &|r| num(&r.summary, "update_ms"),
        2,
        ("", ""),
    );

    writeln!(
        md,
        "\n## Aged cell\n\n![adaptation learning curves](aged_curves.png)\n"
    )?;
    writeln!(md, "![validation on the aged cell](validation_aged.png)\n")?;
    writeln!(
        md,
        "| | reduced state | full state | paper, reduced | paper, full |"
    )?;
    writeln!(md, "|---|---|---|---|---|")?;
    let first_return = |v: &Value| {
        v["returns"]
            .get(0)
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN)
    };
    let mv = |v: &Value| num(v, "max_voltage_violation_v") * 1e3;
    let tk = |v: &Value| num(v, "max_temp_violation_k");
    for (name, f, paper) in [
        (
            "fresh policy on the aged cell: return",
            &first_return as &dyn Fn(&Value) -> f64,
            ("-81.78", "-82.16"),
        ),
        ("fresh policy: largest V excess, mV", &mv, ("> 0", "> 0")),
        ("fresh policy: largest T excess, K", &tk, ("> 0", "> 0")),
    ] {
        let values = [0, 1].map(|k| before[k].iter().map(f).collect());
        table_row(&mut md, name, values, 1, paper);
    }
    let arow = |md: &mut String,
                name: &str,
                f: &dyn Fn(usize, usize) -> f64,
                d: usize,
                paper: (&str, &str)| {
        let values = [0, 1].map(|k| (0..n).map(|s| f(k, s)).collect());
        table_row(md, name, values, d, paper);
    };
    arow(
        &mut md,
        "adapted: validation return",
        &|k, s| num(&aged[k][s].summary, "test_return"),
        2,
        ("-7.79", "-8.19"),
    );
    arow(
        &mut md,
        "adapted: validation charge time, min",
        &|k, s| num(&aged[k][s].summary, "charge_time_s") / 60.0,
        1,
        ("about 70", "about 70"),
    );
    arow(
        &mut md,
        "governor on the aged cell, min",
        &|k, s| num(&aged[k][s].governor, "charge_time_s") / 60.0,
        1,
        ("", ""),
    );
    arow(
        &mut md,
        "charge time aged / fresh",
        &|k, s| {
            num(&aged[k][s].summary, "charge_time_s") / num(&fresh[k][s].summary, "charge_time_s")
        },
        2,
        ("about 1.56 (70/45)", "about 1.56"),
    );
    arow(
        &mut md,
        "adapted: largest V excess, mV",
        &|k, s| num(&aged[k][s].summary, "max_voltage_violation_v") * 1e3,
        2,
        ("0", "0"),
    );
    arow(
        &mut md,
        "adapted: largest T excess, K",
        &|k, s| num(&aged[k][s].summary, "max_temp_violation_k"),
        2,
        ("0", "0"),
    );

    writeln!(md, "\nPer seed, adapted policy against the aged cell's governor (target: no violation at validation, charge within 1.25x):\n")?;
    writeln!(md, "| variant | seed | policy of episode | adapted charge, min | governor, min | ratio | V excess, mV | T excess, K | meets target |")?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|")?;
    let mut met = [0usize; 2];
    for k in 0..2 {
        for (s, run) in aged[k].iter().enumerate() {
            let t = num(&run.summary, "charge_time_s");
            let g = num(&run.governor, "charge_time_s");
            let (v, temp) = (
                num(&run.validation, "max_voltage_violation_v"),
                num(&run.validation, "max_temp_violation_k"),
            );
            let ok = t.is_finite()
                && t <= 1.25 * g
                && v <= NO_VOLTAGE_VIOLATION_V
                && temp <= NO_TEMP_VIOLATION_K;
            met[k] += ok as usize;
            writeln!(
                md,
                "| {} | {} | {} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} | {} |",
                label(VARIANTS[k]),
                seeds[s],
                num(&run.summary, "policy_episode"),
                t / 60.0,
                g / 60.0,
                t / g,
                v * 1e3,
                temp,
                if ok { "yes" } else { "**no**" }
            )?;
        }
    }
    writeln!(
        md,
        "\n{} of {n} reduced-state seeds and {} of {n} full-state seeds meet it.\n",
        met[0], met[1]
    )?;

    writeln!(md, "## Does the full-state network adapt faster?\n")?;
    writeln!(md, "Measure: the training episode on the aged cell from which the testing return stays within 10 % of its final value with no violation (1 mV, 0.1 K) at every later evaluation; a seed whose final policy violates a limit or does not charge has no value (n/a).\n")?;
    let settle: Vec<Vec<f64>> = aged
        .iter()
        .map(|rs| {
            rs.iter()
                .map(|r| episodes_to_settle(&r.rows, 0.1))
                .collect()
        })
        .collect();
    writeln!(md, "| variant | per seed | mean ± 95 % |")?;
    writeln!(md, "|---|---|---|")?;
    for k in 0..2 {
        let per: Vec<String> = settle[k]
            .iter()
            .map(|x| {
                if x.is_finite() {
                    format!("{x:.0}")
                } else {
                    "n/a".into()
                }
            })
            .collect();
        writeln!(
            md,
            "| {} | {} | {} |",
            label(VARIANTS[k]),
            per.join(", "),
            pm(&settle[k], 0)
        )?;
    }
    let verdict = match (mean_ci(&settle[0]), mean_ci(&settle[1]), intervals_separate(&settle[0], &settle[1])) {
        (Some((mr, _)), Some((mf, _)), Some(sep)) => format!(
            "The full-state network settles {} on average ({mf:.0} against {mr:.0} episodes); the intervals {}.",
            if mf < mr { "sooner" } else { "later" },
            if sep { "separate, so the difference stands at 95 %" } else { "overlap, so these seeds do not tell the two apart" }
        ),
        _ => "Too few settled seeds to compare.".into(),
    };
    writeln!(md, "{verdict}\n")?;

    scenarios::write_sections(&mut md, out)?;
    writeln!(md, "## Cost\n")?;
    if let Some(t) = &timing {
        let paper = t.paper_s.filter(|&p| p < t.total_s).map_or(String::new(), |p| {
            format!(" ({:.1} min until the paper's trials had finished; the scenarios were queued after them and overlap the last of them)", p / 60.0)
        });
        let place = t.cluster_nodes.map_or_else(
            || "on this machine, one `battery-sim serve` for all".to_string(),
            |n| {
                let nodes = if n == 1 { "node" } else { "nodes" };
                format!("on a Ray cluster of {n} {nodes}, one `battery-sim serve` per node")
            },
        );
        writeln!(
            md,
            "{} trials at a time {place}: {:.1} min in all{paper}.\n",
            t.jobs,
            t.total_s / 60.0
        )?;
        writeln!(
            md,
            "| trial (a paper trial is a fresh run, its evaluation on the aged cell and its adaptation) | wall, s |"
        )?;
        writeln!(md, "|---|---|")?;
        for (name, w) in &t.trials {
            writeln!(md, "| {name} | {w:.0} |")?;
        }
    }
    writeln!(md, "\nBands in the figures are clipped to each quantity's range (returns <= 0, violations and times >= 0): a t-interval over a few seeds of a bounded quantity can otherwise cross its bound. Charge-time points average the seeds that reached the target at that evaluation. No point is drawn before a run's first evaluation.\n")?;
    writeln!(md, "## Configuration (every fresh-cell run; the aged runs differ in `cell`, `episodes` and what `[adaptation]` sets)\n\n```toml\n{}```", toml::to_string_pretty(&base)?)?;
    std::fs::write(out.join("report.md"), md).context("cannot write report.md")?;
    eprintln!("report: {}", out.join("report.md").display());
    Ok(())
}

/// The seeds with a run directory of the first variant; the report needs every other
/// directory for the same seeds and says which is missing.
fn seeds_present(out: &Path) -> Result<Vec<u64>> {
    let prefix = format!("{:?}-seed", VARIANTS[0]).to_lowercase();
    let seeds = seeds_named(out, &prefix)?;
    if seeds.is_empty() {
        bail!(
            "no runs in {}: expected {prefix}0 and the others",
            out.display()
        );
    }
    Ok(seeds)
}

/// The seeds N of the directories `{prefix}N` under `out`, in order.
pub(crate) fn seeds_named(out: &Path, prefix: &str) -> Result<Vec<u64>> {
    let mut seeds: Vec<u64> = std::fs::read_dir(out)
        .with_context(|| format!("cannot read {}", out.display()))?
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|n| n.strip_prefix(prefix)?.parse().ok())
        .collect();
    seeds.sort_unstable();
    Ok(seeds)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(test_returns: &[f64], v_excess: &[f64]) -> Vec<EpisodeRow> {
        test_returns
            .iter()
            .zip(v_excess)
            .enumerate()
            .map(|(k, (&t, &v))| EpisodeRow {
                episode: (k + 1) * 10,
                test_return: t,
                charge_time_s: if t > -24.0 {
                    60.0 * -t * 10.0
                } else {
                    f64::NAN
                },
                max_voltage_violation_v: v,
                max_temp_violation_k: 0.0,
                ..Default::default()
            })
            .collect()
    }

    #[test]
    fn settling_is_the_first_episode_after_the_last_excursion() {
        // Final -3.0: within 10 % is [-3.3, -2.7]. Rows 3 (-2.9) and 5.. are in; row 4 is out.
        let r = rows(&[-24.0, -10.0, -2.9, -5.0, -3.2, -3.1, -3.0], &[0.0; 7]);
        assert_eq!(episodes_to_settle(&r, 0.1), 50.0);
        // A violation late on moves it after the violation.
        let r = rows(&[-24.0, -3.0, -3.0, -3.0], &[0.0, 0.0, 0.002, 0.0]);
        assert_eq!(episodes_to_settle(&r, 0.1), 40.0);
        // A final policy that violates a limit has not adapted, nor one that stays idle.
        let r = rows(&[-3.0, -3.0], &[0.0, 0.01]);
        assert!(episodes_to_settle(&r, 0.1).is_nan());
        let r = rows(&[-3.0, -24.0, -24.0], &[0.0; 3]);
        assert!(episodes_to_settle(&r, 0.1).is_nan());
    }

    #[test]
    fn intervals_separate_only_when_disjoint() {
        assert_eq!(
            intervals_separate(&[1.0, 1.1, 0.9], &[5.0, 5.1, 4.9]),
            Some(true)
        );
        assert_eq!(
            intervals_separate(&[1.0, 3.0, 5.0], &[2.0, 4.0, 6.0]),
            Some(false)
        );
        assert_eq!(intervals_separate(&[f64::NAN], &[1.0]), None);
    }

    #[test]
    fn a_missing_run_fails_the_report_by_name() {
        let dir = std::env::temp_dir().join(format!("study-missing-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("reduced-seed0")).unwrap();
        std::fs::write(
            dir.join("config.toml"),
            toml::to_string(&TrainConfig::default()).unwrap(),
        )
        .unwrap();
        let err = format!("{:#}", write_report(&dir).unwrap_err());
        assert!(
            err.contains("metrics.csv") || err.contains("reduced-seed0"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
