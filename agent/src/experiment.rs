//! Runs as a user asks for them: one training run with its report, evaluation of a
//! checkpoint, baselines, and the paper's study over seeds with the ageing case.

use crate::baselines::{self, BaselineRun};
use crate::config::{CellPreset, TrainConfig};
use crate::ddpg::learner::Learner;
use crate::env::{self, ObsMode, PackEnv};
use crate::plots;
use crate::train::{self, evaluate, pack_request, write_json, Evaluation, RunPaths, Summary};
use anyhow::{Context, Result};
use battery_sim::model::{Ageing, CellConfig};
use battery_sim::simulate::Limits;
use std::fmt::Write as _;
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
    let mut learner = Learner::new(cfg.learner, cfg.obs.dim())?;
    learner.load_actor(checkpoint)?;
    let mut pack = validation_pack(cfg, endpoint, v0, t0_k).await?;
    let ev = evaluate(&learner, &mut pack, cfg.obs).await?;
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
fn default_limits() -> Limits {
    let one_c = battery_sim::model::Model::nmc_pouch().one_c_a();
    Limits {
        max_current_a: battery_sim::plant::config::DEFAULT_MAX_C_RATE * one_c,
        v_max: battery_sim::plant::config::DEFAULT_MAX_VOLTAGE_V,
        t_max_k: battery_sim::plant::config::DEFAULT_MAX_TEMP_K,
        min_plating_overpotential_v: None,
        soc_target: battery_sim::plant::config::DEFAULT_SOC_TARGET,
    }
}

/// Mean and spread of a statistic over seeds, as "m ± h" (95 % Student t).
fn mean_pm(xs: &[f64]) -> String {
    match (
        xs.iter().filter(|x| x.is_finite()).count(),
        plots::mean_ci(xs),
    ) {
        (_, None) => "n/a".into(),
        (1, Some((m, _))) => format!("{m:.2}"),
        (_, Some((m, h))) => format!("{m:.2} ± {h:.2}"),
    }
}

/// The paper's study: fresh cell with reduced and full state over seeds; then the fresh
/// policies on the aged cell, and training on from their checkpoints. Writes report.md.
pub async fn paper_study(
    base: &TrainConfig,
    endpoint: &str,
    seeds: u64,
    aged_episodes: usize,
    out: &Path,
) -> Result<()> {
    std::fs::create_dir_all(out)?;
    let mut report = String::from("# Paper study\n\n");
    let mut fresh_curves = Vec::new();
    let mut aged_curves = Vec::new();
    let mut table = Vec::new();
    for obs in [ObsMode::Reduced, ObsMode::Full] {
        let (mut fresh, mut before, mut after) = (Vec::new(), Vec::new(), Vec::new());
        let (mut fresh_rows, mut aged_rows) = (Vec::new(), Vec::new());
        for seed in 0..seeds {
            let name = format!("{obs:?}-seed{seed}").to_lowercase();
            let cfg = TrainConfig {
                obs,
                seed,
                cell: CellPreset::Fresh,
                ..base.clone()
            };
            let dir = out.join(&name);
            eprintln!("== {name}");
            let paths = RunPaths {
                endpoint: endpoint.to_string(),
                out: dir.clone(),
                init_from: None,
                resume: false,
            };
            fresh.push(train_and_report(&cfg, &paths).await?);
            fresh_rows.push(plots::read_metrics(&dir.join("metrics.csv"))?);
            let aged_cfg = TrainConfig {
                cell: CellPreset::Aged,
                episodes: aged_episodes,
                ..cfg.clone()
            };
            let ev = eval_checkpoint(
                &aged_cfg,
                endpoint,
                &dir.join("actor.ot"),
                cfg.validation_ocv_v,
                cfg.validation_temp_k,
            )
            .await?;
            before.push(ev);
            let aged_dir = out.join(format!("{name}-aged"));
            eprintln!("== {name}-aged (from the fresh checkpoint)");
            let paths = RunPaths {
                endpoint: endpoint.to_string(),
                out: aged_dir.clone(),
                init_from: Some(dir),
                resume: false,
            };
            after.push(train_and_report(&aged_cfg, &paths).await?);
            aged_rows.push(plots::read_metrics(&aged_dir.join("metrics.csv"))?);
        }
        let label = format!("{obs:?} state").to_lowercase();
        fresh_curves.push((label.clone(), fresh_rows));
        aged_curves.push((label.clone(), aged_rows));
        let f =
            |xs: &[Summary], g: fn(&Summary) -> f64| mean_pm(&xs.iter().map(g).collect::<Vec<_>>());
        let paper = if obs == ObsMode::Reduced {
            ("-5.38", "-81.78", "-7.79")
        } else {
            ("-4.69", "-82.16", "-8.19")
        };
        table.push(format!(
            "| {label} | {} | {} | {} | {} | {} | {} |",
            f(&fresh, |s| s.test_return),
            paper.0,
            f(&fresh, |s| s.charge_time_s / 60.0),
            format_args!(
                "{} (paper {})",
                mean_pm(&before.iter().map(|e| e.returns[0]).collect::<Vec<_>>()),
                paper.1
            ),
            f(&after, |s| s.test_return),
            format_args!(
                "{} (paper {})",
                f(&after, |s| s.charge_time_s / 60.0),
                paper.2
            ),
        ));
    }
    plots::learning_curves_png(
        &out.join("learning_curves_fresh.png"),
        "Fresh cell: mean and 95 % interval over seeds",
        &view(&fresh_curves),
    )?;
    plots::learning_curves_png(
        &out.join("learning_curves_aged.png"),
        "Aged cell, from the fresh checkpoints",
        &view(&aged_curves),
    )?;
    writeln!(report, "{seeds} seeds per state; {} training episodes on the fresh cell, {aged_episodes} on the aged one.\n", base.episodes)?;
    writeln!(report, "| state | validation return | paper | charge time (min) | fresh policy on aged cell: return | after adaptation: return | after adaptation: charge time (min), paper return |")?;
    writeln!(report, "|---|---|---|---|---|---|---|")?;
    for row in table {
        writeln!(report, "{row}")?;
    }
    writeln!(report, "\nMeans with 95 % intervals (Student t) over seeds. Plots: learning_curves_fresh.png, learning_curves_aged.png; each run's directory has its own validation plot beside the governor and CC-CV.")?;
    std::fs::write(out.join("report.md"), report).context("cannot write report.md")?;
    eprintln!("report: {}", out.join("report.md").display());
    Ok(())
}

type Curves = Vec<(String, Vec<Vec<train::EpisodeRow>>)>;

fn view(groups: &Curves) -> Vec<(&str, Vec<Vec<train::EpisodeRow>>)> {
    groups
        .iter()
        .map(|(l, r)| (l.as_str(), r.clone()))
        .collect()
}
