//! Baselines every run is compared with: CC-CV by voltage feedback over the protocol, and
//! the model-based governor of `battery-sim simulate --protocol governor`.

use crate::plant::env::PackEnv;
use crate::run::evaluation::worst_cells;
use anyhow::{Context, Result};
use battery_model::{CellConfig, Model};
use battery_plant::convert;
use battery_plant::simulate::{Limits, Protocol, Runner, StopReason, Trajectory};
use battery_plant::{Pack, StringTermination};
use battery_proto::v1 as pb;

/// A baseline's validation run: trajectory rows `t_s, current_a, voltage_v, temp_k, soc`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BaselineRun {
    /// Name.
    pub name: String,
    /// Return under the pack's reward.
    pub episode_return: f64,
    /// Time to the SOC target, s (NaN if not reached).
    pub charge_time_s: f64,
    /// Largest voltage excess, V.
    pub max_voltage_violation_v: f64,
    /// Largest temperature excess, K.
    pub max_temp_violation_k: f64,
    /// Largest plating violation (volts below the limit), V.
    pub max_plating_violation_v: f64,
    /// The trajectory.
    pub trajectory: Vec<[f64; 5]>,
}

/// Volts of excess per ampere the CV loop takes back: about the cell's resistance seen
/// over a 60 s step (3 mOhm), so that one step roughly cancels a voltage error.
pub const CV_GAIN_A_PER_V: f64 = 1.0 / 3e-3;

/// CC-CV on one unit of `env` (cell or string 0; the others get 0 A): full current until the
/// measured voltage (of a string's highest cell) reaches the limit, then the current is
/// corrected each step by the voltage error.
pub async fn cccv(env: &mut PackEnv) -> Result<BaselineRun> {
    let (n, s) = (env.num_units(), env.cells_per_unit());
    let reset = env.reset_all().await?;
    let m0 = worst_cells(
        &reset.measurements.context("reset without measurements")?,
        s,
    );
    let (v_max, i_max, i_min) = (
        env.info.max_voltage_v,
        env.info.max_current_a,
        env.info.min_current_a,
    );
    let mut run = BaselineRun {
        name: "CC-CV (feedback)".into(),
        episode_return: 0.0,
        charge_time_s: f64::NAN,
        max_voltage_violation_v: 0.0,
        max_temp_violation_k: 0.0,
        max_plating_violation_v: 0.0,
        trajectory: vec![[0.0, 0.0, m0.voltage_v[0], m0.temp_k[0], m0.soc[0]]],
    };
    let mut current = i_max;
    let mut in_cv = false;
    loop {
        let mut currents = vec![0.0; n];
        currents[0] = current;
        let r = env.step(currents).await?;
        let m = worst_cells(&r.measurements.context("step without measurements")?, s);
        run.episode_return += r.rewards[0];
        run.max_voltage_violation_v = run.max_voltage_violation_v.max(m.voltage_violation_v[0]);
        run.max_temp_violation_k = run.max_temp_violation_k.max(m.temp_violation_k[0]);
        run.max_plating_violation_v = run.max_plating_violation_v.max(m.plating_violation_v[0]);
        run.trajectory.push([
            m.episode_time_s[0],
            m.current_a[0],
            m.voltage_v[0],
            m.temp_k[0],
            m.soc[0],
        ]);
        if r.terminated[0] || r.truncated[0] {
            if r.terminated[0] && r.faults.is_empty() {
                run.charge_time_s = m.episode_time_s[0];
            }
            return Ok(run);
        }
        in_cv |= m.voltage_v[0] >= v_max;
        if in_cv {
            current = (current + CV_GAIN_A_PER_V * (v_max - m.voltage_v[0])).clamp(i_min, i_max);
        }
    }
}

/// The limits of a pack as the governor keeps them.
fn pack_limits(info: &pb::PackInfo) -> Limits {
    Limits {
        max_current_a: info.max_current_a,
        v_max: info.max_voltage_v,
        t_max_k: info.max_temp_k,
        min_plating_overpotential_v: info.min_plating_overpotential_v,
        soc_target: info.soc_target,
    }
}

/// The model-based governor on `model`, the agent's in-process copy of the pack's cell, with
/// the pack's settings.
pub fn governor(
    env: &PackEnv,
    model: &Model,
    soc0: f64,
    temp0_k: f64,
    cfg: CellConfig,
) -> Result<BaselineRun> {
    let info = &env.info;
    let traj = Runner::new(model, cfg, soc0, temp0_k)
        .map_err(anyhow::Error::msg)?
        .run(
            &Protocol::Governor,
            pack_limits(info),
            info.control_step_s,
            info.max_steps as f64 * info.control_step_s,
            false,
        );
    Ok(governor_run(model, &traj, info, soc0, cfg))
}

/// The governor on the very string the plant builds for `req` (string 0: its cells, their
/// spread and their start, drawn in-process exactly as the server draws them), with the
/// pack's limits and control step: the largest string current that keeps every cell within
/// every limit. Its trajectory is the string's worst cell, quantity by quantity.
pub fn string_governor(req: &pb::CreatePackRequest) -> Result<BaselineRun> {
    let nmc_pouch = std::sync::Arc::new(Model::nmc_pouch());
    let cfg = convert::pack_config(req, &nmc_pouch).map_err(|e| anyhow::anyhow!(e.0))?;
    let info = convert::pack_info("in-process", &cfg);
    let termination = cfg
        .strings
        .map_or(StringTermination::LowestSoc, |s| s.termination);
    let coupling = cfg.strings.map_or(0.0, |s| s.coupling_w_per_k);
    let model = cfg.model.clone();
    let pack = Pack::new(cfg).map_err(|e| anyhow::anyhow!(e.0))?;
    let cells = pack.unit_cells(0);
    let first = cells[0].0;
    let traj = Runner::string(&model, cells, coupling, termination).run(
        &Protocol::Governor,
        pack_limits(&info),
        info.control_step_s,
        info.max_steps as f64 * info.control_step_s,
        false,
    );
    let (worst, _) = traj.spread();
    let worst = Trajectory {
        samples: worst,
        cells: Vec::new(),
        ..traj
    };
    let soc0 = worst.samples[0].outputs.soc;
    let mut run = governor_run(&model, &worst, &info, soc0, first);
    run.name = format!("string governor ({} cells)", pack.len());
    Ok(run)
}

/// A governor's trajectory as a baseline run: its charge time, excesses and return under
/// the pack's reward.
fn governor_run(
    model: &Model,
    traj: &Trajectory,
    info: &pb::PackInfo,
    soc0: f64,
    cfg: CellConfig,
) -> BaselineRun {
    let mut run = BaselineRun {
        name: "governor (model-based)".into(),
        episode_return: 0.0,
        charge_time_s: if traj.stop == StopReason::SocTarget {
            traj.final_time_s()
        } else {
            f64::NAN
        },
        max_voltage_violation_v: (traj.max_voltage_v() - info.max_voltage_v).max(0.0),
        max_temp_violation_k: (traj.max_temp_k() - info.max_temp_k).max(0.0),
        max_plating_violation_v: 0.0,
        trajectory: Vec::new(),
    };
    for (k, s) in traj.samples.iter().enumerate() {
        let o = &s.outputs;
        let current = if k == 0 { 0.0 } else { o.current_a };
        let voltage = if k == 0 {
            model.ocv_at_soc(soc0, &cfg.ageing)
        } else {
            o.voltage_v
        };
        run.trajectory
            .push([s.t_s, current, voltage, o.temp_k, o.soc]);
        if k > 0 {
            let plating = battery_plant::config::plating_violation_v(
                info.min_plating_overpotential_v,
                o.plating_overpotential_v,
            );
            run.max_plating_violation_v = run.max_plating_violation_v.max(plating);
            run.episode_return += info.plating_weight_per_v * plating
                + info.voltage_weight_per_v * (o.voltage_v - info.max_voltage_v).max(0.0)
                + info.temp_weight_per_k * (o.temp_k - info.max_temp_k).max(0.0)
                + if o.soc < info.soc_target {
                    info.step_reward
                } else {
                    0.0
                };
        }
    }
    run
}
