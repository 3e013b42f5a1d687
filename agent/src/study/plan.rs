//! The study's plan and queue: both state variants over seeds on the fresh cell, then each
//! fresh policy on the aged cell and trained on from its checkpoint, and the scenarios;
//! trials run concurrently, or one on its own as a node of a cluster runs its share.

use crate::config::{CellPreset, ObsMode, TrainConfig};
use crate::experiment::{eval_checkpoint, train_and_report, EvalStart};
use crate::plant::env::Server;
use crate::plant::reconnect::RetryPolicy;
use crate::run::files::write_json;
use crate::run::selection::policy_dir;
use crate::run::train::RunPaths;
use crate::study::report::write_report;
use crate::study::runs::{aged_name, git_commit, run_name, Timing, FRESH_ON_AGED, VARIANTS};
use crate::study::scenarios::{self, Scenario};
use anyhow::{Context, Result};
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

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

impl StudyPlan {
    /// A study over `base`: `seeds` per variant, `jobs` trials at a time, and `scenarios`
    /// with `scenario_seeds` each (default: `seeds`); the adaptation runs take
    /// `aged_episodes` (default: half the fresh episodes).
    pub fn new(
        base: TrainConfig,
        seeds: u64,
        aged_episodes: Option<usize>,
        jobs: usize,
        scenarios: Vec<Scenario>,
        scenario_seeds: Option<u64>,
    ) -> Self {
        Self {
            aged_episodes: aged_episodes.unwrap_or(base.episodes / 2),
            base,
            seeds,
            jobs,
            scenarios,
            scenario_seeds: scenario_seeds.unwrap_or(seeds),
        }
    }

    /// The plan of one trial: the paper's trial of `base`'s observation mode and seed, or
    /// the run of `scenario`.
    pub fn single_trial(
        base: TrainConfig,
        aged_episodes: Option<usize>,
        scenario: Option<Scenario>,
    ) -> Self {
        let scenarios = scenario.into_iter().collect();
        Self::new(base, 1, aged_episodes, 1, scenarios, Some(1))
    }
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
        retry: RetryPolicy::default(),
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
