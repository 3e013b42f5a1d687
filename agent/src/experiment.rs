//! Runs as a user asks for them: one training run with its report, evaluation of a
//! checkpoint, and the baselines.

use crate::baselines::{self, BaselineRun};
use crate::config::{aged_cell, CellPreset, TrainConfig};
use crate::ddpg::learner::Learner;
use crate::plant::env::{self, Observer, PackEnv, Server};
use crate::plant::requests::{pack_request, Ambient};
use crate::plots;
use crate::run::evaluation::{evaluate, Evaluation};
use crate::run::files::write_json;
use crate::run::records::{read_metrics, Summary, METRICS_FILE};
use crate::run::train::{train, RunPaths};
use anyhow::Result;
use battery_model::{Ageing, CellConfig};
use battery_plant::simulate::Limits;
use battery_proto::v1 as pb;
use serde_json::Value;
use std::path::Path;

/// Which baseline to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BaselineKind {
    /// CC-CV by voltage feedback, over the protocol.
    Cccv,
    /// The model-based minimum-time governor.
    Governor,
}

/// The model-side ageing of a preset (the same values the pack request carries).
pub fn model_ageing(preset: CellPreset) -> Ageing {
    match preset {
        CellPreset::Fresh => Ageing::default(),
        CellPreset::Aged => battery_plant::convert::ageing(&aged_cell()),
    }
}

/// Where a single-cell evaluation starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalStart {
    /// Relaxed at this open-circuit voltage (V), or else at this SOC.
    pub begin: Begin,
    /// Initial temperature, K.
    pub temp_k: f64,
    /// The cell's ambient.
    pub ambient: Ambient,
}

/// How a cell starts: at an open-circuit voltage or at an SOC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Begin {
    /// Open-circuit voltage, V.
    OcvV(f64),
    /// Anode state of charge.
    Soc(f64),
}

impl EvalStart {
    /// The paper's validation start (3.6 V, 27 °C) at the plant's default ambient.
    pub fn validation(cfg: &TrainConfig) -> Self {
        Self {
            begin: Begin::OcvV(cfg.validation_ocv_v),
            temp_k: cfg.validation_temp_k,
            ambient: Ambient::Default,
        }
    }

    /// From SOC 0.3 at `ambient_k`, the cell at its ambient (as after a long rest).
    pub fn at_ambient(ambient_k: f64) -> Self {
        Self {
            begin: Begin::Soc(0.3),
            temp_k: ambient_k,
            ambient: Ambient::Fixed(ambient_k),
        }
    }

    /// The start as the plant's initial conditions.
    pub fn initial(&self) -> pb::InitialConditions {
        let start = match self.begin {
            Begin::OcvV(v) => pb::cell_initial::Start::OcvV(v),
            Begin::Soc(s) => pb::cell_initial::Start::Soc(s),
        };
        pb::InitialConditions {
            kind: Some(pb::initial_conditions::Kind::Fixed(pb::FixedInitial {
                cells: vec![pb::CellInitial {
                    start: Some(start),
                    temp_k: Some(self.temp_k),
                }],
            })),
        }
    }
}

async fn validation_pack(cfg: &TrainConfig, server: &Server, start: &EvalStart) -> Result<PackEnv> {
    let client = env::connect(server).await?;
    let req = pack_request(cfg, 1, start.initial(), false, cfg.seed, start.ambient);
    Ok(PackEnv::create(client, req).await?.0)
}

/// Runs a baseline from `start` with the run's limits.
pub async fn baseline(
    cfg: &TrainConfig,
    server: &Server,
    which: BaselineKind,
    start: &EvalStart,
) -> Result<BaselineRun> {
    let mut pack = validation_pack(cfg, server, start).await?;
    let run = match which {
        BaselineKind::Cccv => baselines::cccv(&mut pack).await?,
        BaselineKind::Governor => {
            let ageing = model_ageing(cfg.cell);
            let model = cfg.cell_model()?;
            let soc0 = match start.begin {
                Begin::OcvV(v) => model.soc_at_ocv(v, &ageing).map_err(anyhow::Error::msg)?,
                Begin::Soc(s) => s,
            };
            let cell = CellConfig {
                ageing,
                ambient_temp_k: pack.info.ambient_temp_k,
            };
            baselines::governor(&pack, &model, soc0, start.temp_k, cell)?
        }
    };
    pack.close().await?;
    Ok(run)
}

/// Evaluates an actor checkpoint without noise from `start`.
pub async fn eval_checkpoint(
    cfg: &TrainConfig,
    server: &Server,
    checkpoint: &Path,
    start: &EvalStart,
) -> Result<Evaluation> {
    let observer = Observer::for_run(cfg);
    let mut learner = Learner::new(cfg.learner, observer.dim(), cfg.seed)?;
    learner.load_actor(checkpoint)?;
    let mut pack = validation_pack(cfg, server, start).await?;
    let sent = pack.info.observation_size as usize;
    if sent != observer.raw_dim() {
        pack.close().await?;
        anyhow::bail!(
            "the server sends {sent} values per observation; the agent's cell model expects {}",
            observer.raw_dim()
        );
    }
    let ev = evaluate(&learner, &mut pack, &observer).await?;
    pack.close().await?;
    Ok(ev)
}

/// `eval`: the policy of `checkpoint` from `start` beside the governor from the same start,
/// limits, ambient and control step (on a string, also the governor of that very string);
/// writes the trajectory (evaluation.json) and its plot (evaluation.png) into `out` when
/// given; returns the JSON line that `eval` ends with.
pub async fn eval_beside_governor(
    cfg: &TrainConfig,
    server: &Server,
    checkpoint: &Path,
    start: &EvalStart,
    out: Option<&Path>,
) -> Result<Value> {
    let ev = eval_checkpoint(cfg, server, checkpoint, start).await?;
    let governor = baseline(cfg, server, BaselineKind::Governor, start).await?;
    // On a string, also the governor of that very string (its cells and spread).
    let string_governor = (cfg.series > 0)
        .then(|| {
            let req = pack_request(cfg, 1, start.initial(), false, cfg.seed, start.ambient);
            baselines::string_governor(&req)
        })
        .transpose()?;
    let limits = default_limits();
    if let Some(dir) = out {
        let mut runs = vec![
            ("DDPG policy", ev.trajectory.as_slice()),
            (governor.name.as_str(), governor.trajectory.as_slice()),
        ];
        if let Some(g) = &string_governor {
            runs.push((g.name.as_str(), g.trajectory.as_slice()));
        }
        std::fs::create_dir_all(dir)?;
        write_json(&dir.join("evaluation.json"), &ev)?;
        plots::validation_png(
            &dir.join("evaluation.png"),
            &format!(
                "{} from {:.2} K, ambient {:.2} K",
                checkpoint.display(),
                start.temp_k,
                start.ambient.temp_k()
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
    Ok(serde_json::json!({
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
    }))
}

/// `baseline`: `which` from the validation start; returns the JSON line it ends with.
pub async fn validation_baseline(
    cfg: &TrainConfig,
    server: &Server,
    which: BaselineKind,
) -> Result<Value> {
    let start = EvalStart::validation(cfg);
    let run = baseline(cfg, server, which, &start).await?;
    Ok(serde_json::json!({
        "baseline": run.name,
        "return": run.episode_return,
        "charge_time_s": run.charge_time_s,
        "max_voltage_violation_v": run.max_voltage_violation_v,
        "max_temp_violation_k": run.max_temp_violation_k,
    }))
}

/// Trains, runs both baselines from the validation start, and draws the run's plots.
pub async fn train_and_report(cfg: &TrainConfig, paths: &RunPaths) -> Result<Summary> {
    let (summary, validation) = train(cfg, paths).await?;
    let start = EvalStart::validation(cfg);
    let cccv = baseline(cfg, paths.server(), BaselineKind::Cccv, &start).await?;
    let governor = baseline(cfg, paths.server(), BaselineKind::Governor, &start).await?;
    write_json(&paths.out.join("baselines.json"), &[&cccv, &governor])?;
    let rows = read_metrics(&paths.out.join(METRICS_FILE))?;
    let label = format!("{:?} state", cfg.obs).to_lowercase();
    plots::learning_curves_png(
        &paths.out.join("learning_curves.png"),
        "DDPG learning curves",
        &[(label.as_str(), vec![rows])],
    )?;
    let limits = default_limits();
    plots::validation_png(
        &paths.out.join("validation.png"),
        &format!(
            "Validation charge from {} V, {} K",
            cfg.validation_ocv_v, cfg.validation_temp_k
        ),
        &[
            ("DDPG policy", &validation.trajectory),
            (&governor.name, &governor.trajectory),
            (&cccv.name, &cccv.trajectory),
        ],
        limits,
    )?;
    eprintln!(
        "policy: {:.1} min, return {:.2}; governor {:.1} min; CC-CV {:.1} min (max V excess {:.1} mV)",
        summary.charge_time_s / 60.0,
        summary.test_return,
        governor.charge_time_s / 60.0,
        cccv.charge_time_s / 60.0,
        cccv.max_voltage_violation_v * 1e3
    );
    Ok(summary)
}

/// The limits drawn on plots: the server's defaults, which every run here uses.
pub fn default_limits() -> Limits {
    let one_c = battery_model::Model::nmc_pouch().one_c_a();
    Limits {
        max_current_a: battery_plant::config::DEFAULT_MAX_C_RATE * one_c,
        v_max: battery_plant::config::DEFAULT_MAX_VOLTAGE_V,
        t_max_k: battery_plant::config::DEFAULT_MAX_TEMP_K,
        min_plating_overpotential_v: None,
        soc_target: battery_plant::config::DEFAULT_SOC_TARGET,
    }
}
