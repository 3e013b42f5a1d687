//! The command line: the subcommands and their flags, and the flags that override a
//! training configuration merged onto it.

use crate::config::{CellPreset, ObsMode, TrainConfig, CONFIG_FILE};
use crate::experiment::{BaselineKind, Begin, EvalStart};
use crate::plant::env::Server;
use crate::plant::reconnect::RetryPolicy;
use crate::run::source::{Given, Source};
use crate::run::train::RunPaths;
use crate::study::scenarios::Scenario;
use anyhow::Result;
use battery_proto::credentials::{CredentialFlags, Credentials};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// DDPG fast-charging agent (Park et al.) over the battery.v1 protocol.
///
/// Observations are normalised as the authors' code does ([SOC - 0.5, (V - 3.5)/1.2,
/// (T - 308)/22]); actions in [-1, 1] map onto the pack's current range (charging > 0).
#[derive(Debug, Parser)]
#[command(name = "ddpg-agent", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// Flags that override the training configuration (file or defaults).
#[derive(Debug, clap::Args)]
pub struct TrainFlags {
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
    obs: Option<ObsMode>,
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
    /// Charge every pack under the plant's BMS current limit: each step's current is cut
    /// to the largest that keeps V, T and plating within their limits (docs/limits.md).
    #[arg(long)]
    bms_current_limit: bool,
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
    /// The cell: a BPX JSON file (`.json`) or a parameter TOML, sent with every pack
    /// request [default: the plant's built-in nmc-pouch].
    #[arg(long)]
    params: Option<PathBuf>,
    /// The form of the model's output equations: `paper` or `pybamm-spme` [default: the
    /// parameter set's own].
    #[arg(long)]
    model_form: Option<String>,
    /// Cells that age as they are charged: side reactions, comma-separated (`sei`: the
    /// reaction-limited SEI law, `plating`: partially reversible plating). Any of the four
    /// lifetime flags turns ageing on, with the others at their defaults (docs/ageing.md).
    #[arg(long, value_delimiter = ',', value_parser = ["sei", "plating"])]
    degradation: Vec<String>,
    /// Multiplier on the side reactions' rates (ageing faster than physics) [default: 1].
    #[arg(long)]
    acceleration: Option<f64>,
    /// What the training pack's reset does to a cell: `cycle` (the plant rests it,
    /// discharges it to the next start and rests it, so the run lives through its cycles),
    /// `keep` (its age kept) or `fresh` [default: cycle].
    #[arg(long, value_parser = ["cycle", "keep", "fresh"])]
    age_on_reset: Option<String>,
    /// Reward per A h of cyclable lithium a step takes (<= 0) [default: 0].
    #[arg(long, allow_negative_numbers = true)]
    lithium_loss_weight_per_ah: Option<f64>,
    /// The policy observes each cell's capacity (a string's lowest), as a BMS estimates it:
    /// one more input, after any ambient.
    #[arg(long)]
    observe_capacity: bool,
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
    pub fn servers(&self) -> Result<Vec<Server>> {
        let credentials = Credentials::load(&self.credentials)?;
        Ok(self
            .endpoint
            .iter()
            .map(|endpoint| Server {
                endpoint: endpoint.clone(),
                credentials: credentials.clone(),
            })
            .collect())
    }

    /// The one plant server of a command that uses one.
    pub fn server(&self) -> Result<Server> {
        let mut servers = self.servers()?;
        anyhow::ensure!(
            servers.len() == 1,
            "--endpoint given {} times: only `train` splits its cells across several servers",
            servers.len()
        );
        Ok(servers.remove(0))
    }

    /// The configuration from --config, else the defaults; then the flags on top.
    pub fn config(&self) -> Result<TrainConfig> {
        self.config_on(TrainConfig::default())
    }

    /// The configuration from --config, else `base`; then the flags on top, checked.
    fn config_on(&self, base: TrainConfig) -> Result<TrainConfig> {
        let mut cfg = match &self.config {
            Some(p) => TrainConfig::from_file(p)?,
            None => base,
        };
        cfg.obs = self.obs.unwrap_or(cfg.obs);
        cfg.episodes = self.episodes.unwrap_or(cfg.episodes);
        cfg.cells = self.cells.unwrap_or(cfg.cells);
        cfg.seed = self.seed.unwrap_or(cfg.seed);
        cfg.control_step_s = self.dt.unwrap_or(cfg.control_step_s);
        cfg.cell = self.cell.unwrap_or(cfg.cell);
        cfg.plating_limit_v = self.plating_limit_v.or(cfg.plating_limit_v);
        cfg.bms_current_limit |= self.bms_current_limit;
        cfg.ambient_k_range = self.ambient_k_range.or(cfg.ambient_k_range);
        cfg.series = self.series.unwrap_or(cfg.series);
        cfg.diffusivity_spread = self.diffusivity_spread.unwrap_or(cfg.diffusivity_spread);
        cfg.heat_spread = self.heat_spread.unwrap_or(cfg.heat_spread);
        cfg.film_resistance_spread_ohm_m2 = self
            .film_resistance_spread_ohm_m2
            .unwrap_or(cfg.film_resistance_spread_ohm_m2);
        cfg.cell_streams |= self.cell_streams;
        cfg.params = self.params.clone().or(cfg.params);
        cfg.model_form = self.model_form.clone().or(cfg.model_form);
        self.lifetime_on(&mut cfg);
        cfg.load_cell()?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The lifetime flags onto `cfg.lifetime` (turned on by any of them).
    fn lifetime_on(&self, cfg: &mut TrainConfig) {
        let any = !self.degradation.is_empty()
            || self.acceleration.is_some()
            || self.age_on_reset.is_some()
            || self.lithium_loss_weight_per_ah.is_some()
            || self.observe_capacity;
        if !any {
            return;
        }
        let life = cfg.lifetime.get_or_insert_with(Default::default);
        if !self.degradation.is_empty() {
            let has = |m: &str| self.degradation.iter().any(|d| d == m);
            let defaults = crate::config::Lifetime::default();
            life.sei = if has("sei") {
                defaults.sei
            } else {
                "none".into()
            };
            life.plating = if has("plating") {
                defaults.plating
            } else {
                "none".into()
            };
        }
        life.acceleration = self.acceleration.unwrap_or(life.acceleration);
        if let Some(a) = &self.age_on_reset {
            life.on_reset = a.clone();
        }
        life.lithium_loss_weight_per_ah = self
            .lithium_loss_weight_per_ah
            .unwrap_or(life.lithium_loss_weight_per_ah);
        life.observe_capacity |= self.observe_capacity;
    }

    /// The configuration for the trained networks of `source`: --config's file, else the
    /// configuration of the run that trained them; the flags on top; refused where it does
    /// not fit the networks (another observation, another input size or network size).
    pub fn config_for(&self, source: &Source) -> Result<TrainConfig> {
        let base = match &self.config {
            Some(_) => TrainConfig::default(),
            None => source.run_config()?.1,
        };
        let cfg = self.config_on(base)?;
        let given = Given {
            obs: self.obs.is_some(),
            series: self.series.is_some(),
            ambient: self.ambient_k_range.is_some(),
            capacity: self.observe_capacity,
            config: self.config.clone(),
        };
        source.check_fits(&cfg, &given)?;
        Ok(cfg)
    }

    /// The configuration and paths of a `train` run into `out`; several servers turn
    /// per-cell random streams on (and say so).
    pub fn train_run(
        &self,
        out: PathBuf,
        init_from: Option<PathBuf>,
        resume: bool,
        retry: RetryPolicy,
    ) -> Result<(TrainConfig, RunPaths)> {
        // A resumed run goes on with its own configuration, a run started from another's
        // networks starts from that run's; the flags go on top.
        let mut cfg = match (&init_from, resume) {
            (_, true) => {
                let own = out.join(CONFIG_FILE);
                self.config_on(match own.is_file() {
                    true => TrainConfig::from_file(&own)?,
                    false => TrainConfig::default(),
                })?
            }
            (Some(dir), false) => self.config_for(&Source::run(dir)?)?,
            (None, false) => self.config()?,
        };
        let servers = self.servers()?;
        if servers.len() > 1 && !cfg.cell_streams {
            eprintln!(
                "ddpg-agent: {} servers: per-cell random streams on (cell_streams = true)",
                servers.len()
            );
            cfg.cell_streams = true;
        }
        retry.validate()?;
        let paths = RunPaths {
            servers,
            out,
            init_from,
            resume,
            retry,
            progress_bar: true,
        };
        Ok((cfg, paths))
    }
}

/// Where `eval` starts: the validation start, or with `ambient_k` SOC 0.3 at that ambient,
/// the cell at it; `v0` and `t0_k` set the start's voltage and temperature.
pub fn eval_start(
    cfg: &TrainConfig,
    v0: Option<f64>,
    t0_k: Option<f64>,
    ambient_k: Option<f64>,
) -> Result<EvalStart> {
    if let Some(k) = ambient_k {
        let (min_k, max_k) = battery_model::TEMP_RANGE_K;
        anyhow::ensure!(
            (min_k..=max_k).contains(&k),
            "--ambient-k must lie in [{min_k}, {max_k}] K, got {k}"
        );
    }
    let mut start = ambient_k.map_or_else(|| EvalStart::validation(cfg), EvalStart::at_ambient);
    if let Some(v) = v0 {
        start.begin = Begin::OcvV(v);
    }
    if let Some(t) = t0_k {
        start.temp_k = t;
    }
    Ok(start)
}

/// The lifetime benchmark's training configuration: `cfg` with cells that age (SEI and
/// plating at their defaults unless the lifetime flags say otherwise) whose capacity the
/// policy observes, and, when no spread is configured, +-10 % diffusivity and heat
/// generation, so that its cells differ.
pub fn lifetime_base(mut cfg: TrainConfig) -> TrainConfig {
    cfg.lifetime
        .get_or_insert_with(Default::default)
        .observe_capacity = true;
    let no_spread = cfg.diffusivity_spread == 0.0
        && cfg.heat_spread == 0.0
        && cfg.film_resistance_spread_ohm_m2 == 0.0;
    if no_spread {
        cfg.diffusivity_spread = 0.1;
        cfg.heat_spread = 0.1;
    }
    cfg
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train a policy; writes metrics.csv, checkpoints, summary.json and plots to --out.
    Train {
        #[command(flatten)]
        flags: TrainFlags,
        /// Start the networks from this run's selected policy (a run directory, or a
        /// directory of networks such as RUN/policy), with that run's configuration under
        /// the flags.
        #[arg(long)]
        init_from: Option<PathBuf>,
        /// Resume the run in --out exactly from its last resume checkpoint (written every
        /// `checkpoint_every` episodes and at the run's end, so that a finished run goes on
        /// with a larger --episodes; see docs/resilience.md), with its configuration under
        /// the flags.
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
    /// step; ends with one JSON line. The run's config.toml (beside the networks, else in the
    /// run directory above them) is used unless --config is given; the flags go on top, and
    /// are refused where they would change what the networks observe.
    Eval {
        #[command(flatten)]
        flags: TrainFlags,
        /// Actor checkpoint: runs/NAME/policy/actor.ot (the selected policy; runs/NAME or
        /// its policy/ alone say the same) or runs/NAME/actor.ot (the latest networks).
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
        which: BaselineKind,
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
        scenarios: Vec<Scenario>,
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
        scenario: Option<Scenario>,
        /// Study directory; the trial's run directories go inside it.
        #[arg(long)]
        out: PathBuf,
    },
    /// Charge time against capacity over a cell's life: CC-CV at several rates, the governor
    /// at several plating margins, and policies trained at several prices on the lithium a
    /// charge takes (`ddpg-w<weight>`, weight 0 the paper's time-only reward), each over
    /// --cycles cycles of the plant's own cycle (charge 0.3 to 0.8, rest, discharge at the
    /// plant's cycling rate back to 0.3, rest) on the same spread cells, at each ambient.
    /// Writes lifetime.csv, pareto.png and lifetime.md to --out, and each policy's run
    /// directory under it (reused when run again with the same configuration). The cells age
    /// by the lifetime flags (default: SEI and plating at 1x physics); without spread flags
    /// they get +-10 % diffusivity and heat generation. The policies observe SOC, T, the
    /// ambient and the capacity (a BMS's view), and train at the ambient they are tested at;
    /// each is cycled as trained and again under the plant's BMS current limit
    /// (`ddpg-w<weight>+bms`), which cuts any current that would break a limit.
    Lifetime {
        #[command(flatten)]
        flags: TrainFlags,
        /// Cycles per protocol and cell.
        #[arg(long, default_value_t = 500)]
        cycles: u32,
        /// Ambients, K, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "298.15,283.15")]
        ambient_k: Vec<f64>,
        /// Training seeds per weight (from --seed on).
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        /// Reward weights per A h of lithium lost for good (<= 0), comma-separated: one policy per
        /// weight, seed and ambient. Write `--weights=0,-100` (with `=`) for negative ones.
        #[arg(
            long,
            value_delimiter = ',',
            allow_negative_numbers = true,
            default_value = "0,-1000,-10000"
        )]
        weights: Vec<f64>,
        /// Cells every protocol is cycled on.
        #[arg(long, default_value_t = 8)]
        test_cells: u32,
        /// CC-CV C-rates, comma-separated (the policies and the governor charge at up to
        /// the pack's largest current, 1.8C by default).
        #[arg(long, value_delimiter = ',', default_value = "0.75,1,1.25,1.5,1.8")]
        cccv_c_rates: Vec<f64>,
        /// The governor's plating margins, V, comma-separated (the minimum-time governor
        /// always runs).
        #[arg(long, value_delimiter = ',', default_value = "0,0.02,0.05")]
        plating_margins_v: Vec<f64>,
        /// Policies trained and cycled at once.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Benchmark directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Redraw a study's report.md and figures from its run directories, or a lifetime
    /// benchmark's lifetime.md and pareto.png from its lifetime.csv.
    Report {
        /// Study directory (written by `experiment`) or benchmark directory (`lifetime`).
        dir: PathBuf,
    },
}
