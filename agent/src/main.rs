//! `ddpg-agent`: learns a fast-charging policy from a `battery-sim serve` plant over gRPC.

mod baselines;
mod config;
mod ddpg;
mod env;
mod experiment;
mod plots;
mod study;
mod train;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use config::{CellPreset, TrainConfig};
use std::path::PathBuf;

/// DDPG fast-charging agent (Park et al.) over the battery.v1 protocol.
///
/// Observations are normalised as the authors' code does ([SOC - 0.5, (V - 3.5)/1.2,
/// (T - 308)/22]); actions in [-1, 1] map onto the pack's current range (charging > 0).
#[derive(Debug, Parser)]
#[command(name = "ddpg-agent", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Flags that override the training configuration (file or defaults).
#[derive(Debug, clap::Args)]
struct TrainFlags {
    /// Plant server.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    endpoint: String,
    /// A TOML file with any TrainConfig fields (see runs/*/config.toml for the full set).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Observation mode.
    #[arg(long, value_enum)]
    obs: Option<env::ObsMode>,
    /// Training episodes.
    #[arg(long)]
    episodes: Option<usize>,
    /// Cells stepped in lock-step.
    #[arg(long)]
    cells: Option<u32>,
    /// Seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Control step, s.
    #[arg(long)]
    dt: Option<f64>,
    /// Cell preset.
    #[arg(long, value_enum)]
    cell: Option<CellPreset>,
}

impl TrainFlags {
    fn config(&self) -> Result<TrainConfig> {
        let mut cfg = match &self.config {
            Some(p) => toml::from_str(
                &std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read {}", p.display()))?,
            )
            .with_context(|| format!("bad config {}", p.display()))?,
            None => TrainConfig::default(),
        };
        if let Some(v) = self.obs {
            cfg.obs = v;
        }
        if let Some(v) = self.episodes {
            cfg.episodes = v;
        }
        if let Some(v) = self.cells {
            cfg.cells = v;
        }
        if let Some(v) = self.seed {
            cfg.seed = v;
        }
        if let Some(v) = self.dt {
            cfg.control_step_s = v;
        }
        if let Some(v) = self.cell {
            cfg.cell = v;
        }
        anyhow::ensure!(
            cfg.episodes >= 1 && cfg.cells >= 1 && cfg.eval_every >= 1,
            "episodes, cells and eval_every must be >= 1"
        );
        Ok(cfg)
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Train a policy; writes metrics.csv, checkpoints, summary.json and plots to --out.
    Train {
        #[command(flatten)]
        flags: TrainFlags,
        /// Start the networks from this run directory's checkpoint.
        #[arg(long)]
        init_from: Option<PathBuf>,
        /// Resume the run in --out from its last checkpoint.
        #[arg(long)]
        resume: bool,
        /// Run directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Evaluate a checkpoint without noise from one start (default: the validation start).
    Eval {
        #[command(flatten)]
        flags: TrainFlags,
        /// Actor checkpoint (runs/NAME/actor.ot).
        #[arg(long)]
        checkpoint: PathBuf,
        /// Initial open-circuit voltage, V.
        #[arg(long, default_value_t = 3.6)]
        v0: f64,
        /// Initial temperature, K.
        #[arg(long, default_value_t = 300.15)]
        t0_k: f64,
    },
    /// Run a baseline over the same protocol from the validation start.
    Baseline {
        /// cccv or governor.
        #[arg(value_enum)]
        which: experiment::BaselineKind,
        #[command(flatten)]
        flags: TrainFlags,
    },
    /// Redraw learning curves from run directories (several: mean and 95 % band).
    Plot {
        /// Run directories holding metrics.csv.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
    },
    /// The paper's study: reduced and full state over seeds on the fresh cell, each fresh
    /// policy on the aged cell, and training on from it; writes report.md with its figures.
    Experiment {
        #[command(flatten)]
        flags: TrainFlags,
        /// Seeds per observation mode.
        #[arg(long, default_value_t = 5)]
        seeds: u64,
        /// Episodes of the ageing (adaptation) runs (default: half the fresh episodes).
        #[arg(long)]
        aged_episodes: Option<usize>,
        /// Trials (a fresh run and its adaptation) run at once, each with its own connection.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Study directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Redraw a study's report.md and figures from its run directories.
    Report {
        /// Study directory (written by `experiment`).
        dir: PathBuf,
    },
}

fn main() -> std::process::ExitCode {
    tch::set_num_threads(1);
    let cli = Cli::parse();
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(cli.command)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

async fn run(command: Command) -> Result<()> {
    match command {
        Command::Train {
            flags,
            init_from,
            resume,
            out,
        } => {
            let cfg = flags.config()?;
            let paths = train::RunPaths {
                endpoint: flags.endpoint.clone(),
                out,
                init_from,
                resume,
                progress_bar: true,
            };
            let summary = experiment::train_and_report(&cfg, &paths).await?;
            println!("{}", serde_json::to_string(&summary)?);
        }
        Command::Eval {
            flags,
            checkpoint,
            v0,
            t0_k,
        } => {
            let cfg = flags.config()?;
            let ev =
                experiment::eval_checkpoint(&cfg, &flags.endpoint, &checkpoint, v0, t0_k).await?;
            println!(
                "{}",
                serde_json::json!({
                    "return": ev.returns[0],
                    "charge_time_s": ev.charge_time_s,
                    "max_voltage_violation_v": ev.max_voltage_violation_v,
                    "max_temp_violation_k": ev.max_temp_violation_k,
                })
            );
        }
        Command::Baseline { which, flags } => {
            let cfg = flags.config()?;
            let run = experiment::baseline(&cfg, &flags.endpoint, which).await?;
            println!(
                "{}",
                serde_json::json!({
                    "baseline": run.name,
                    "return": run.episode_return,
                    "charge_time_s": run.charge_time_s,
                    "max_voltage_violation_v": run.max_voltage_violation_v,
                    "max_temp_violation_k": run.max_temp_violation_k,
                })
            );
        }
        Command::Plot { runs, out } => {
            let seeds = runs
                .iter()
                .map(|r| plots::read_metrics(&r.join("metrics.csv")))
                .collect::<Result<Vec<_>>>()?;
            plots::learning_curves_png(&out, "DDPG learning curves", &[("runs", seeds)])?;
        }
        Command::Experiment {
            flags,
            seeds,
            aged_episodes,
            jobs,
            out,
        } => {
            let base = flags.config()?;
            anyhow::ensure!(seeds >= 1 && jobs >= 1, "--seeds and --jobs must be >= 1");
            let plan = study::StudyPlan {
                aged_episodes: aged_episodes.unwrap_or(base.episodes / 2),
                base,
                seeds,
                jobs,
            };
            let endpoint = flags.endpoint.clone();
            // The trials run on threads of their own, each with its own runtime.
            tokio::task::spawn_blocking(move || study::run_study(&plan, &endpoint, &out)).await??;
        }
        Command::Report { dir } => study::write_report(&dir)?,
    }
    Ok(())
}
