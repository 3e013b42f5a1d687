//! `ddpg-agent`: learns a fast-charging policy from a `battery-sim serve` plant over gRPC.

mod baselines;
mod checkpoint;
mod config;
mod ddpg;
mod env;
mod experiment;
mod plots;
mod reconnect;
mod scenarios;
mod selection;
mod study;
mod train;

use anyhow::{Context, Result};
use battery_proto::credentials::{CredentialFlags, Credentials};
use clap::{Parser, Subcommand};
use config::{CellPreset, TrainConfig};
use std::path::PathBuf;

/// mimalloc for Rust's allocations; its "override" feature also takes libtorch's malloc.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
    /// Plant server: http://HOST:PORT, https://HOST:PORT or unix:PATH. `train` takes it
    /// more than once: its training cells (strings) are split contiguously across the
    /// servers, as evenly as possible (the first servers take one more when it does not
    /// divide), one pack and one stream each, stepped at once; the evaluation pack and the
    /// baselines run on the first. Several endpoints turn on --cell-streams, so that the run is the
    /// one a single server gives with --cell-streams. Other commands take one.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    endpoint: Vec<String>,
    /// Per-cell random streams for the training cells: each draws its starts, ambients and
    /// spread from its own stream, so that the run does not depend on how its cells are
    /// split across servers. Off (one server): the pack's single stream, as runs drew
    /// before it existed.
    #[arg(long)]
    cell_streams: bool,
    /// The server's CA and the agent's token.
    #[command(flatten)]
    credentials: CredentialFlags,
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
    /// Lower limit on the plating overpotential, V (0: plating possible below it); adds
    /// the plating penalty (`plating_weight_per_v`, default -100 per V) to the reward.
    #[arg(long)]
    plating_limit_v: Option<f64>,
    /// Train over random ambients: each episode draws every cell's ambient from LO,HI (K),
    /// the cell starts at it, and the policy observes it.
    #[arg(long, value_parser = parse_range_k)]
    ambient_k_range: Option<[f64; 2]>,
    /// Drive series strings of this many cells (one current per string, the policy sees the
    /// string's BMS view; --cells counts strings). 0: independent cells.
    #[arg(long)]
    series: Option<u32>,
    /// Relative half-width of the cells' solid-diffusivity spread (0.05 = +-5 %).
    #[arg(long)]
    diffusivity_spread: Option<f64>,
    /// Relative half-width of the cells' heat-generation spread.
    #[arg(long)]
    heat_spread: Option<f64>,
    /// Half-width of the cells' film-resistance spread (both electrodes), Ohm m^2.
    #[arg(long)]
    film_resistance_spread_ohm_m2: Option<f64>,
}

fn parse_range_k(s: &str) -> Result<[f64; 2], String> {
    let bad = || format!("expected LO,HI in K (e.g. 283.15,313.15), got '{s}'");
    let (lo, hi) = s.split_once(',').ok_or_else(bad)?;
    let (lo, hi): (f64, f64) = (
        lo.trim().parse().map_err(|_| bad())?,
        hi.trim().parse().map_err(|_| bad())?,
    );
    Ok([lo, hi])
}

impl TrainFlags {
    /// The plant servers, each with the CA and token the flags name.
    fn servers(&self) -> Result<Vec<env::Server>> {
        let credentials = Credentials::load(&self.credentials)?;
        Ok(self
            .endpoint
            .iter()
            .map(|endpoint| env::Server {
                endpoint: endpoint.clone(),
                credentials: credentials.clone(),
            })
            .collect())
    }

    /// The one plant server of a command that uses one.
    fn server(&self) -> Result<env::Server> {
        let mut servers = self.servers()?;
        anyhow::ensure!(
            servers.len() == 1,
            "--endpoint given {} times: only `train` splits its cells across several servers",
            servers.len()
        );
        Ok(servers.remove(0))
    }

    fn config(&self) -> Result<TrainConfig> {
        self.config_or(None)
    }

    /// The configuration from --config, else from `fallback` (a run's config.toml) when it
    /// exists, else the defaults; then the flags on top.
    fn config_or(&self, fallback: Option<PathBuf>) -> Result<TrainConfig> {
        let file = self.config.clone().or(fallback.filter(|p| p.exists()));
        let mut cfg = match &file {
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
        if let Some(v) = self.plating_limit_v {
            cfg.plating_limit_v = Some(v);
        }
        if let Some(v) = self.ambient_k_range {
            cfg.ambient_k_range = Some(v);
        }
        if let Some(v) = self.series {
            cfg.series = v;
        }
        if let Some(v) = self.diffusivity_spread {
            cfg.diffusivity_spread = v;
        }
        if let Some(v) = self.heat_spread {
            cfg.heat_spread = v;
        }
        if let Some(v) = self.film_resistance_spread_ohm_m2 {
            cfg.film_resistance_spread_ohm_m2 = v;
        }
        cfg.cell_streams |= self.cell_streams;
        cfg.validate()?;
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
        /// Resume the run in --out exactly from its last resume checkpoint (written every
        /// `checkpoint_every` episodes; see docs/resilience.md).
        #[arg(long)]
        resume: bool,
        /// When the plant server goes away: wait this long before the first reconnection
        /// attempt, s; each further wait doubles.
        #[arg(long, default_value_t = 0.25)]
        reconnect_first_delay_s: f64,
        /// Longest wait between reconnection attempts, s.
        #[arg(long, default_value_t = 8.0)]
        reconnect_max_delay_s: f64,
        /// Give up reconnecting (and fail) this long after the server went away, s.
        #[arg(long, default_value_t = 60.0)]
        reconnect_budget_s: f64,
        /// Run directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Evaluate a checkpoint without noise from one start (default: the validation start,
    /// 3.6 V and 27 °C) beside the governor from the same start, limits, ambient and control
    /// step; ends with one JSON line. The run's config.toml beside the checkpoint is used
    /// unless --config is given.
    Eval {
        #[command(flatten)]
        flags: TrainFlags,
        /// Actor checkpoint: runs/NAME/policy/actor.ot (the selected policy) or runs/NAME/actor.ot
        /// (the latest networks).
        #[arg(long)]
        checkpoint: PathBuf,
        /// Initial open-circuit voltage, V (default 3.6, or SOC 0.3 with --ambient-k).
        #[arg(long)]
        v0: Option<f64>,
        /// Initial temperature, K (default 300.15, or the ambient with --ambient-k).
        #[arg(long)]
        t0_k: Option<f64>,
        /// Ambient temperature, K (default: the plant's, 298.15).
        #[arg(long)]
        ambient_k: Option<f64>,
        /// Also write the trajectory (evaluation.json) and its plot beside the governor's
        /// (evaluation.png) into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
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
        /// Scenarios of the limits that bind to add, each a reduced-state run per seed on
        /// the fresh cell with its own report section; queued after the paper's trials.
        #[arg(long, value_enum, value_delimiter = ',')]
        scenarios: Vec<scenarios::Scenario>,
        /// Seeds per scenario (default: --seeds).
        #[arg(long)]
        scenario_seeds: Option<u64>,
        /// Study directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// One trial of the study into a study directory (a fresh run of --obs and --seed, its
    /// policy on the aged cell and its adaptation; or one --scenario run), as the nodes of
    /// a cluster run their share; ends with one JSON line naming its run directories.
    Trial {
        #[command(flatten)]
        flags: TrainFlags,
        /// Episodes of the adaptation run on the aged cell (default: half the fresh episodes).
        #[arg(long)]
        aged_episodes: Option<usize>,
        /// Run this scenario (reduced state, fresh cell) instead of the paper's trial.
        #[arg(long, value_enum)]
        scenario: Option<scenarios::Scenario>,
        /// Study directory; the trial's run directories go inside it.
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
            reconnect_first_delay_s,
            reconnect_max_delay_s,
            reconnect_budget_s,
            out,
        } => {
            let mut cfg = flags.config()?;
            let servers = flags.servers()?;
            if servers.len() > 1 && !cfg.cell_streams {
                eprintln!(
                    "ddpg-agent: {} servers: per-cell random streams on (cell_streams = true)",
                    servers.len()
                );
                cfg.cell_streams = true;
            }
            let retry = reconnect::RetryPolicy {
                first_delay_s: reconnect_first_delay_s,
                max_delay_s: reconnect_max_delay_s,
                budget_s: reconnect_budget_s,
            };
            retry.validate()?;
            let paths = train::RunPaths {
                servers,
                out,
                init_from,
                resume,
                retry,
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
            ambient_k,
            out,
        } => {
            let cfg = flags.config_or(checkpoint.parent().map(|d| d.join("config.toml")))?;
            if let Some(k) = ambient_k {
                anyhow::ensure!(
                    (200.0..=400.0).contains(&k),
                    "--ambient-k must lie in [200, 400] K, got {k}"
                );
            }
            let mut start = ambient_k.map_or_else(
                || experiment::EvalStart::validation(&cfg),
                experiment::EvalStart::at_ambient,
            );
            if let Some(v) = v0 {
                start.begin = experiment::Begin::OcvV(v);
            }
            if let Some(t) = t0_k {
                start.temp_k = t;
            }
            let server = flags.server()?;
            let ev = experiment::eval_checkpoint(&cfg, &server, &checkpoint, &start).await?;
            let governor =
                experiment::baseline(&cfg, &server, experiment::BaselineKind::Governor, &start)
                    .await?;
            // On a string, also the governor of that very string (its cells and spread).
            let string_governor = (cfg.series > 0)
                .then(|| {
                    let req = train::pack_request(
                        &cfg,
                        1,
                        start.initial(),
                        false,
                        cfg.seed,
                        start.ambient,
                    );
                    baselines::string_governor(&req)
                })
                .transpose()?;
            let limits = experiment::default_limits();
            if let Some(dir) = out {
                let mut runs = vec![
                    ("DDPG policy", ev.trajectory.as_slice()),
                    (governor.name.as_str(), governor.trajectory.as_slice()),
                ];
                if let Some(g) = &string_governor {
                    runs.push((g.name.as_str(), g.trajectory.as_slice()));
                }
                std::fs::create_dir_all(&dir)?;
                train::write_json(&dir.join("evaluation.json"), &ev)?;
                plots::validation_png(
                    &dir.join("evaluation.png"),
                    &format!(
                        "{} from {:.2} K, ambient {:.2} K",
                        checkpoint.display(),
                        start.temp_k,
                        ambient_k.unwrap_or(battery_plant::config::DEFAULT_AMBIENT_K)
                    ),
                    &runs,
                    limits,
                )?;
            }
            // How close the policy's worst cell came to each limit (negative: over it).
            let margin = |k: usize, limit: f64| {
                ev.trajectory
                    .iter()
                    .skip(1)
                    .map(|row| limit - row[k])
                    .fold(f64::INFINITY, f64::min)
            };
            println!(
                "{}",
                serde_json::json!({
                    "charge_time_s": ev.charge_time_s,
                    "governor_charge_time_s": governor.charge_time_s,
                    "max_voltage_violation_v": ev.max_voltage_violation_v,
                    "max_temp_violation_k": ev.max_temp_violation_k,
                    "max_plating_violation_v": ev.max_plating_violation_v,
                    "test_return": ev.returns[0],
                    "series": cfg.series,
                    "string_governor_charge_time_s": string_governor.map(|g| g.charge_time_s),
                    "voltage_margin_v": margin(2, limits.v_max),
                    "temp_margin_k": margin(3, limits.t_max_k),
                })
            );
        }
        Command::Baseline { which, flags } => {
            let cfg = flags.config()?;
            let start = experiment::EvalStart::validation(&cfg);
            let run = experiment::baseline(&cfg, &flags.server()?, which, &start).await?;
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
            scenarios,
            scenario_seeds,
            out,
        } => {
            let base = flags.config()?;
            anyhow::ensure!(seeds >= 1 && jobs >= 1, "--seeds and --jobs must be >= 1");
            let plan = study::StudyPlan {
                aged_episodes: aged_episodes.unwrap_or(base.episodes / 2),
                base,
                seeds,
                jobs,
                scenarios,
                scenario_seeds: scenario_seeds.unwrap_or(seeds),
            };
            let server = flags.server()?;
            // The trials run on threads of their own, each with its own runtime.
            tokio::task::spawn_blocking(move || study::run_study(&plan, &server, &out)).await??;
        }
        Command::Trial {
            flags,
            aged_episodes,
            scenario,
            out,
        } => {
            let base = flags.config()?;
            let plan = study::StudyPlan {
                aged_episodes: aged_episodes.unwrap_or(base.episodes / 2),
                base,
                seeds: 1,
                jobs: 1,
                scenarios: scenario.into_iter().collect(),
                scenario_seeds: 1,
            };
            let server = flags.server()?;
            let done = tokio::task::spawn_blocking(move || {
                study::run_single_trial(&plan, &server, &out, scenario)
            })
            .await??;
            println!("{}", serde_json::to_string(&done)?);
        }
        Command::Report { dir } => study::write_report(&dir)?,
    }
    Ok(())
}
