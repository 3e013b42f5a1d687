//! `ddpg-agent lifetime`: charge time against capacity over a cell's life, for model-based
//! protocols and for policies trained at several prices on the lithium a charge takes, at
//! each ambient; writes `lifetime.csv`, `pareto.png` and `lifetime.md`.

pub mod pareto;
pub mod policy;
pub mod protocols;
pub mod report;
pub mod table;

use crate::config::{TrainConfig, CONFIG_FILE};
use crate::experiment::EvalStart;
use crate::plant::env::Server;
use crate::plant::reconnect::RetryPolicy;
use crate::plant::requests::{pack_request, Ambient};
use crate::run::selection::policy_dir;
use crate::run::train::{train, RunPaths};
use crate::study::runs::git_commit;
use anyhow::{Context, Result};
use battery_plant::{convert, Pack};
use battery_proto::v1 as pb;
use protocols::{cycle_model_protocol, ModelProtocol};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;
use table::{Row, LIFETIME_FILE};

/// Where every cycle's charge starts (the plant's cycle discharges back to it) and the
/// benchmark's window: SOC 0.3 to the pack's target (0.8).
pub const START_SOC: f64 = 0.3;

/// The benchmark: what runs, on which cells, for how long.
#[derive(Debug, Clone)]
pub struct LifetimePlan {
    /// The training configuration every learned policy starts from (its `lifetime` laws,
    /// spreads, episodes, networks); its seed is the first training seed and the cells'.
    pub base: TrainConfig,
    /// Cycles per protocol.
    pub cycles: u32,
    /// Ambients, K.
    pub ambients_k: Vec<f64>,
    /// Training seeds per weight.
    pub seeds: u64,
    /// Reward weights per A h of lithium lost, one policy per weight and seed.
    pub weights: Vec<f64>,
    /// Cells each protocol is cycled on (drawn with the configured spread).
    pub cells: u32,
    /// Training runs at once.
    pub jobs: usize,
    /// CC-CV C-rates.
    pub cccv_c_rates: Vec<f64>,
    /// The governor's plating margins, V (the minimum-time governor always runs).
    pub plating_margins_v: Vec<f64>,
}

/// One learned policy of the benchmark.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Learned {
    ambient_k: f64,
    weight: f64,
    seed: u64,
}

impl LifetimePlan {
    /// The training configuration of `job`: the base at the job's ambient (the cells start
    /// at it and observe it), weight and seed, its cells cycled by the plant. A priced
    /// policy trains on from the time-only one of its seed (see [`trained`]) for half the
    /// episodes, as the study's adaptation runs do: two updates per transition and more
    /// exploration noise (measured there against collapsing to no current).
    fn train_config(&self, job: Learned) -> TrainConfig {
        let mut cfg = match job.weight == 0.0 {
            true => self.base.clone(),
            false => TrainConfig {
                episodes: (self.base.episodes / 2).max(1),
                updates_per_transition: self.base.adaptation.updates_per_transition,
                noise: self.base.adaptation.noise,
                ..self.base.clone()
            },
        };
        cfg.seed = job.seed;
        cfg.ambient_k_range = Some([job.ambient_k; 2]);
        let life = cfg.lifetime.get_or_insert_with(Default::default);
        life.lithium_loss_weight_per_ah = job.weight;
        life.on_reset = "cycle".into();
        cfg
    }

    /// The pack every protocol at `ambient_k` is cycled on: the plan's cells, drawn from
    /// the base seed, relaxed at the start SOC and the ambient, auto-reset by the plant's cycle.
    fn cells_request(&self, ambient_k: f64) -> pb::CreatePackRequest {
        let cfg = self.train_config(Learned {
            ambient_k,
            weight: 0.0,
            seed: self.base.seed,
        });
        let mut start = EvalStart::at_ambient(ambient_k);
        start.begin = crate::experiment::Begin::Soc(START_SOC);
        pack_request(
            &cfg,
            self.cells,
            start.initial(),
            true,
            self.base.seed,
            Ambient::Fixed(ambient_k),
        )
    }

    /// Refuses a plan that cannot run, naming the flag.
    pub fn validate(&self) -> Result<()> {
        let (min_k, max_k) = battery_model::TEMP_RANGE_K;
        anyhow::ensure!(self.cycles >= 1, "--cycles must be >= 1");
        anyhow::ensure!(self.seeds >= 1, "--seeds must be >= 1");
        anyhow::ensure!(self.cells >= 1, "--test-cells must be >= 1");
        anyhow::ensure!(self.jobs >= 1, "--jobs must be >= 1");
        anyhow::ensure!(
            !self.ambients_k.is_empty(),
            "--ambient-k needs at least one ambient"
        );
        if let Some(k) = self
            .ambients_k
            .iter()
            .find(|k| !(min_k..=max_k).contains(*k))
        {
            anyhow::bail!("--ambient-k must lie in [{min_k}, {max_k}] K, got {k}");
        }
        if let Some(w) = self.weights.iter().find(|w| !(w.is_finite() && **w <= 0.0)) {
            anyhow::bail!("--weights must be finite and <= 0 (a price on lithium lost), got {w}");
        }
        anyhow::ensure!(
            self.weights.contains(&0.0),
            "--weights must include 0: the priced policies train on from the time-only ones"
        );
        // Two equal entries would train one run directory twice at once.
        let twice = |xs: &[f64]| xs.iter().enumerate().any(|(i, x)| xs[..i].contains(x));
        anyhow::ensure!(!twice(&self.weights), "--weights names a weight twice");
        anyhow::ensure!(
            !twice(&self.ambients_k),
            "--ambient-k names an ambient twice"
        );
        anyhow::ensure!(
            self.base.series == 0,
            "--series: the lifetime benchmark cycles single cells, not strings"
        );
        if let Some(c) = self
            .cccv_c_rates
            .iter()
            .find(|c| !(c.is_finite() && **c > 0.0))
        {
            anyhow::bail!("--cccv-c-rates must be > 0, got {c}");
        }
        if let Some(v) = self.plating_margins_v.iter().find(|v| !v.is_finite()) {
            anyhow::bail!("--plating-margins-v must be finite, got {v}");
        }
        Ok(())
    }

    /// The model-based protocols, in the table's order.
    fn model_protocols(&self) -> Vec<ModelProtocol> {
        let mut all: Vec<ModelProtocol> = self
            .cccv_c_rates
            .iter()
            .map(|&c| ModelProtocol::Cccv(c))
            .collect();
        all.push(ModelProtocol::Governor(None));
        all.extend(
            self.plating_margins_v
                .iter()
                .map(|&v| ModelProtocol::Governor(Some(v))),
        );
        all
    }

    fn learned(&self) -> Vec<Learned> {
        let mut jobs = Vec::new();
        for &ambient_k in &self.ambients_k {
            for &weight in &self.weights {
                for seed in self.base.seed..self.base.seed + self.seeds {
                    jobs.push(Learned {
                        ambient_k,
                        weight,
                        seed,
                    });
                }
            }
        }
        jobs
    }
}

/// What a learned policy's protocol name gains when it charges under the BMS's current limit.
pub const BMS_SUFFIX: &str = "+bms";

/// The name of a learned policy's protocol.
pub fn learned_name(weight: f64) -> String {
    format!("ddpg-w{weight}")
}

/// The run directory of a learned policy inside the benchmark's directory.
fn run_dir(out: &Path, job: Learned) -> PathBuf {
    out.join(format!("{:.2}k", job.ambient_k)).join(format!(
        "{}-seed{}",
        learned_name(job.weight),
        job.seed
    ))
}

/// The in-process copy of `req`'s cells: the pack's configuration, each cell's
/// configuration and state, and its capacity before the first cycle.
type Cells = (
    battery_plant::PackConfig,
    Vec<(battery_model::CellConfig, Vec<f64>)>,
    Vec<f64>,
);

fn cells_of(req: &pb::CreatePackRequest) -> Result<Cells> {
    let nmc_pouch = std::sync::Arc::new(battery_model::Model::nmc_pouch());
    let cfg = convert::pack_config(req, &nmc_pouch).map_err(|e| anyhow::anyhow!(e.0))?;
    let pack = Pack::new(cfg.clone()).map_err(|e| anyhow::anyhow!(e.0))?;
    let all: Vec<usize> = (0..pack.len()).collect();
    let capacity = pack.measurements(&all).capacity_ah;
    anyhow::ensure!(
        capacity.len() == pack.len(),
        "the lifetime cells do not age: give the plan side reactions (--degradation)"
    );
    let cells = (0..pack.num_units())
        .flat_map(|u| pack.unit_cells(u))
        .collect();
    Ok((cfg, cells, capacity))
}

/// Runs the model-based protocols at every ambient (in-process, at once) on its `cells`.
fn model_rows(plan: &LifetimePlan, cells_at: &[Cells]) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for (&k, (pack, cells, capacity)) in plan.ambients_k.iter().zip(cells_at) {
        let started = Instant::now();
        let mut part: Vec<Row> = plan
            .model_protocols()
            .par_iter()
            .map(|&p| {
                let lives = cycle_model_protocol(pack, cells, capacity, p, START_SOC, plan.cycles);
                Row::of(&p.name(), plan.base.seed, k, &lives)
            })
            .collect();
        eprintln!(
            "lifetime: {} model-based protocols x {} cells x {} cycles at {k} K in {:.1} s",
            part.len(),
            cells.len(),
            plan.cycles,
            started.elapsed().as_secs_f64()
        );
        rows.append(&mut part);
    }
    Ok(rows)
}

/// Trains `job`'s policy into its run directory, unless a run of the same configuration is
/// there already (then `true`: found trained); refuses a directory that holds another
/// configuration's run.
async fn trained(
    plan: &LifetimePlan,
    server: &Server,
    out: &Path,
    job: Learned,
) -> Result<(PathBuf, bool)> {
    let cfg = plan.train_config(job);
    let dir = run_dir(out, job);
    let actor = policy_dir(&dir).join("actor.ot");
    if actor.is_file() && dir.join("summary.json").is_file() {
        let mut saved = TrainConfig::from_file(&dir.join(CONFIG_FILE))?;
        saved.load_cell()?;
        anyhow::ensure!(
            saved == cfg,
            "{} holds a run of another configuration: remove it or give another --out",
            dir.display()
        );
        return Ok((actor, true));
    }
    anyhow::ensure!(
        !dir.exists(),
        "{} holds an unfinished run: remove it to train it again",
        dir.display()
    );
    let time_only = Learned { weight: 0.0, ..job };
    let paths = RunPaths {
        servers: vec![server.clone()],
        out: dir.clone(),
        init_from: (job.weight != 0.0).then(|| run_dir(out, time_only)),
        resume: false,
        retry: RetryPolicy::default(),
        progress_bar: false,
    };
    train(&cfg, &paths).await?;
    Ok((policy_dir(&dir).join("actor.ot"), false))
}

/// Trains (or finds) and cycles one learned policy on the cells whose capacities before
/// the first cycle are `capacity_start_ah`, as trained and again under the BMS's current
/// limit (`constraints.bms_current_limit`), or only under it when it trained under it; its
/// rows, and whether it was found trained.
async fn learned_row(
    plan: &LifetimePlan,
    server: &Server,
    out: &Path,
    job: Learned,
    capacity_start_ah: &[f64],
) -> Result<(Vec<Row>, bool)> {
    let (actor, reused) = trained(plan, server, out, job).await?;
    let cfg = plan.train_config(job);
    let mut rows = Vec::new();
    // A policy trained under the limit is cycled only under it.
    let passes: &[bool] = if cfg.bms_current_limit {
        &[true]
    } else {
        &[false, true]
    };
    for &bms in passes {
        let mut req = plan.cells_request(job.ambient_k);
        req.constraints
            .get_or_insert_with(Default::default)
            .bms_current_limit = bms;
        let cells = policy::cycle_policy(
            &cfg,
            server,
            &actor,
            req,
            capacity_start_ah,
            plan.cycles as usize,
        )
        .await?;
        let name = learned_name(job.weight);
        let name = if bms {
            format!("{name}{BMS_SUFFIX}")
        } else {
            name
        };
        rows.push(Row::of(&name, job.seed, job.ambient_k, &cells));
    }
    Ok((rows, reused))
}

/// Trains and cycles every learned policy, `plan.jobs` at a time, each on its own thread,
/// runtime and connection, on each ambient's `cells_at`; their rows, and how many were
/// found trained.
fn learned_rows(
    plan: &LifetimePlan,
    server: &Server,
    out: &Path,
    cells_at: &[Cells],
) -> Result<(Vec<Row>, usize)> {
    let (time_only, priced): (Vec<Learned>, Vec<Learned>) =
        plan.learned().into_iter().partition(|j| j.weight == 0.0);
    let started = Instant::now();
    // The priced policies train on from the time-only ones: those first.
    let mut done = run_pool(plan, server, out, &time_only, cells_at, started)?;
    done.extend(run_pool(plan, server, out, &priced, cells_at, started)?);
    let reused = done.iter().filter(|(_, r)| *r).count();
    Ok((
        done.into_iter().flat_map(|(rows, _)| rows).collect(),
        reused,
    ))
}

/// Trains and cycles `jobs`, `plan.jobs` at a time; their rows in order, each with
/// whether it was found trained.
fn run_pool(
    plan: &LifetimePlan,
    server: &Server,
    out: &Path,
    jobs: &[Learned],
    cells_at: &[Cells],
    started: Instant,
) -> Result<Vec<(Vec<Row>, bool)>> {
    let next = AtomicUsize::new(0);
    let rows = Mutex::new(Vec::new());
    std::thread::scope(|scope| -> Result<()> {
        let workers: Vec<_> = (0..plan.jobs.max(1))
            .map(|_| {
                scope.spawn(|| -> Result<()> {
                    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
                    loop {
                        let k = next.fetch_add(1, Ordering::SeqCst);
                        let Some(&job) = jobs.get(k) else {
                            return Ok(());
                        };
                        let name = format!("{} seed {} at {} K", learned_name(job.weight), job.seed, job.ambient_k);
                        // Ambients are distinct (validated), so the position finds them.
                        let at = plan.ambients_k.iter().position(|&k| k == job.ambient_k);
                        let capacity = &cells_at[at.context("a job at no ambient of the plan")?].2;
                        let (done, reused) = runtime
                            .block_on(learned_row(plan, server, out, job, capacity))
                            .with_context(|| name.clone())?;
                        for row in &done {
                            eprintln!(
                                "lifetime: [{}/{}] {}: {:.1} min, retention {:.5} ({:.0} s into the training)",
                                k + 1,
                                jobs.len(),
                                row.protocol,
                                row.mean_charge_time_s / 60.0,
                                row.capacity_retention,
                                started.elapsed().as_secs_f64()
                            );
                        }
                        rows.lock().unwrap().push((k, (done, reused)));
                    }
                })
            })
            .collect();
        for w in workers {
            w.join().expect("a lifetime thread panicked")?;
        }
        Ok(())
    })?;
    let mut rows = rows.into_inner().unwrap();
    rows.sort_by_key(|(k, _)| *k);
    Ok(rows.into_iter().map(|(_, r)| r).collect())
}

/// Wall times of the benchmark, s.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct LifetimeTiming {
    /// The commit it ran from.
    pub commit: String,
    /// The model-based protocols.
    pub model_s: f64,
    /// Training and cycling the learned policies.
    pub learned_s: f64,
    /// Everything.
    pub total_s: f64,
    /// Learned policies found trained in the directory (not trained again).
    #[serde(default)]
    pub reused_runs: usize,
}

/// The file of the benchmark's wall times.
pub const TIMING_FILE: &str = "timing.json";

/// Runs the whole benchmark into `out`: the table, the figure and the report.
pub fn run_lifetime(plan: &LifetimePlan, server: &Server, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(out.join(CONFIG_FILE), toml::to_string_pretty(&plan.base)?)?;
    let commit = git_commit();
    let started = Instant::now();
    let cells_at: Vec<Cells> = plan
        .ambients_k
        .iter()
        .map(|&k| cells_of(&plan.cells_request(k)))
        .collect::<Result<_>>()?;
    let mut rows = model_rows(plan, &cells_at)?;
    let model_s = started.elapsed().as_secs_f64();
    let (learned, reused_runs) = learned_rows(plan, server, out, &cells_at)?;
    rows.extend(learned);
    table::write_csv(&out.join(LIFETIME_FILE), &rows)?;
    let timing = LifetimeTiming {
        commit,
        model_s,
        learned_s: started.elapsed().as_secs_f64() - model_s,
        total_s: started.elapsed().as_secs_f64(),
        reused_runs,
    };
    crate::run::files::write_json(&out.join(TIMING_FILE), &timing)?;
    report::write_report(out)
}
