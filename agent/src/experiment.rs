//! Runs as a user asks for them: one training run with its report, evaluation of a
//! checkpoint, and the baselines.

use crate::baselines::{self, BaselineRun};
use crate::config::{CellPreset, TrainConfig};
use crate::ddpg::learner::Learner;
use crate::env::{self, PackEnv};
use crate::plots;
use crate::train::{self, evaluate, pack_request, write_json, Evaluation, RunPaths, Summary};
use anyhow::Result;
use battery_sim::model::{Ageing, CellConfig};
use battery_sim::simulate::Limits;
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

async fn validation_pack(cfg: &TrainConfig, endpoint: &str, v0: f64, t0_k: f64) -> Result<PackEnv> {
    let client = env::connect(endpoint).await?;
    let req = pack_request(cfg, 1, env::fixed_initial(&[(v0, t0_k)]), false, cfg.seed);
    Ok(PackEnv::create(client, req).await?.0)
}

/// Runs a baseline from the validation start.
pub async fn baseline(
    cfg: &TrainConfig,
    endpoint: &str,
    which: BaselineKind,
) -> Result<BaselineRun> {
    let mut pack =
        validation_pack(cfg, endpoint, cfg.validation_ocv_v, cfg.validation_temp_k).await?;
    let run = match which {
        BaselineKind::Cccv => baselines::cccv(&mut pack).await?,
        BaselineKind::Governor => {
            let ageing = model_ageing(cfg.cell);
            let model = battery_sim::model::Model::nmc_pouch();
            let soc0 = model
                .soc_at_ocv(cfg.validation_ocv_v, &ageing)
                .map_err(anyhow::Error::msg)?;
            let cell = CellConfig {
                ageing,
                ambient_temp_k: pack.info.ambient_temp_k,
            };
            baselines::governor(&pack, soc0, cfg.validation_temp_k, cell)?
        }
    };
    pack.close().await?;
    Ok(run)
}

/// Evaluates an actor checkpoint without noise from `(v0, t0_k)`.
pub async fn eval_checkpoint(
    cfg: &TrainConfig,
    endpoint: &str,
    checkpoint: &Path,
    v0: f64,
    t0_k: f64,
) -> Result<Evaluation> {
    let observer = env::Observer::new(cfg.obs);
    let mut learner = Learner::new(cfg.learner, observer.dim())?;
    learner.load_actor(checkpoint)?;
    let mut pack = validation_pack(cfg, endpoint, v0, t0_k).await?;
    let ev = evaluate(&learner, &mut pack, &observer).await?;
    pack.close().await?;
    Ok(ev)
}

/// Trains, runs both baselines from the validation start, and draws the run's plots.
pub async fn train_and_report(cfg: &TrainConfig, paths: &RunPaths) -> Result<Summary> {
    let (summary, validation) = train::train(cfg, paths).await?;
    let cccv = baseline(cfg, &paths.endpoint, BaselineKind::Cccv).await?;
    let governor = baseline(cfg, &paths.endpoint, BaselineKind::Governor).await?;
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
    let one_c = battery_sim::model::Model::nmc_pouch().one_c_a();
    Limits {
        max_current_a: battery_sim::plant::config::DEFAULT_MAX_C_RATE * one_c,
        v_max: battery_sim::plant::config::DEFAULT_MAX_VOLTAGE_V,
        t_max_k: battery_sim::plant::config::DEFAULT_MAX_TEMP_K,
        min_plating_overpotential_v: None,
        soc_target: battery_sim::plant::config::DEFAULT_SOC_TARGET,
    }
}
