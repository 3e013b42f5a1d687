//! Runs as a user asks for them: one training run with its report, evaluation of a
//! checkpoint, and the baselines.

use crate::baselines::{self, BaselineRun};
use crate::config::{CellPreset, TrainConfig};
use crate::ddpg::learner::Learner;
use crate::env::{self, PackEnv, Server};
use crate::plots;
use crate::train::{
    self, evaluate, pack_request, write_json, Ambient, Evaluation, RunPaths, Summary,
};
use anyhow::Result;
use battery_model::{Ageing, CellConfig};
use battery_plant::simulate::Limits;
use battery_proto::v1 as pb;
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
        CellPreset::Aged => {
            let a = crate::config::aged_cell();
            Ageing {
                film_resistance_n_ohm_m2: a.film_resistance_n_ohm_m2,
                film_resistance_p_ohm_m2: a.film_resistance_p_ohm_m2,
                heat_generation_factor: a.heat_generation_factor.unwrap_or(1.0),
                ..Ageing::default()
            }
        }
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
            let model = battery_model::Model::nmc_pouch();
            let soc0 = match start.begin {
                Begin::OcvV(v) => model.soc_at_ocv(v, &ageing).map_err(anyhow::Error::msg)?,
                Begin::Soc(s) => s,
            };
            let cell = CellConfig {
                ageing,
                ambient_temp_k: pack.info.ambient_temp_k,
            };
            baselines::governor(&pack, soc0, start.temp_k, cell)?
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
    let observer = env::Observer::for_run(cfg);
    let mut learner = Learner::new(cfg.learner, observer.dim(), cfg.seed)?;
    learner.load_actor(checkpoint)?;
    let mut pack = validation_pack(cfg, server, start).await?;
    let ev = evaluate(&learner, &mut pack, &observer).await?;
    pack.close().await?;
    Ok(ev)
}

/// Trains, runs both baselines from the validation start, and draws the run's plots.
pub async fn train_and_report(cfg: &TrainConfig, paths: &RunPaths) -> Result<Summary> {
    let (summary, validation) = train::train(cfg, paths).await?;
    let start = EvalStart::validation(cfg);
    let cccv = baseline(cfg, paths.server(), BaselineKind::Cccv, &start).await?;
    let governor = baseline(cfg, paths.server(), BaselineKind::Governor, &start).await?;
    write_json(&paths.out.join("baselines.json"), &[&cccv, &governor])?;
    let rows = plots::read_metrics(&paths.out.join("metrics.csv"))?;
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
