//! What a noise-free evaluation of the policy gives, and how it is run: on one pack, on a
//! run's evaluation packs, and on the plant's (again from the start when their server was
//! lost).

use crate::ddpg::learner::Learner;
use crate::plant::env::{is_plant_lost, Observer, PackEnv};
use crate::plant::reconnect::Plant;
use anyhow::{Context, Result};
use battery_proto::v1 as pb;
use serde::Serialize;

/// The outcome of one noise-free evaluation.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct Evaluation {
    /// Return of each evaluation cell (cell 0 is the validation condition).
    pub returns: Vec<f64>,
    /// Mean return.
    pub mean_return: f64,
    /// Largest voltage excess of any cell, V.
    pub max_voltage_violation_v: f64,
    /// Largest temperature excess of any cell, K.
    pub max_temp_violation_k: f64,
    /// Largest plating violation (volts below the limit) of any cell, V.
    pub max_plating_violation_v: f64,
    /// Validation charge time, s (NaN if not reached).
    pub charge_time_s: f64,
    /// Validation trajectory: t_s, current_a, voltage_v, temp_k, soc per step (t = 0 first).
    pub trajectory: Vec<[f64; 5]>,
    /// Mean return over the held-out starts: every start but the validation one (the
    /// validation start itself when there is no other). Policies are selected on it.
    pub held_out_return: f64,
    /// Whether any held-out start exceeded a limit (voltage, temperature or plating).
    pub held_out_violated: bool,
    /// Whether each evaluation cell exceeded a limit, in the order of `returns` (empty in
    /// evaluations written before it was recorded).
    #[serde(default)]
    pub violated: Vec<bool>,
}

impl Evaluation {
    /// The placeholder before the first evaluation: every statistic NaN.
    pub fn not_yet() -> Self {
        Self {
            mean_return: f64::NAN,
            max_voltage_violation_v: f64::NAN,
            max_temp_violation_k: f64::NAN,
            max_plating_violation_v: f64::NAN,
            charge_time_s: f64::NAN,
            held_out_return: f64::NAN,
            ..Default::default()
        }
    }

    /// Fills the statistics over the cells (mean and held-out return, held-out violation)
    /// from `returns` and `violated`.
    fn summarise(&mut self) {
        let n = self.returns.len();
        self.mean_return = self.returns.iter().sum::<f64>() / n as f64;
        let held_out = if n > 1 { 1..n } else { 0..1 };
        self.held_out_return =
            self.returns[held_out.clone()].iter().sum::<f64>() / held_out.len() as f64;
        self.held_out_violated = self.violated[held_out].iter().any(|&v| v);
    }

    /// One evaluation of the starts of `parts`, in their order: the validation charge
    /// (time and trajectory) is the first part's, the largest excesses are over every part,
    /// and the statistics are taken over every cell as if they were one pack.
    pub fn join(parts: Vec<Evaluation>) -> Result<Evaluation> {
        let mut parts = parts.into_iter();
        let mut ev = parts.next().context("no evaluation pack")?;
        for part in parts {
            ev.returns.extend(part.returns);
            ev.violated.extend(part.violated);
            ev.max_voltage_violation_v =
                ev.max_voltage_violation_v.max(part.max_voltage_violation_v);
            ev.max_temp_violation_k = ev.max_temp_violation_k.max(part.max_temp_violation_k);
            ev.max_plating_violation_v =
                ev.max_plating_violation_v.max(part.max_plating_violation_v);
        }
        ev.summarise();
        Ok(ev)
    }
}

/// Runs the policy without noise from every start of one pack until each episode ends.
pub async fn evaluate(
    learner: &Learner,
    env: &mut PackEnv,
    observer: &Observer,
) -> Result<Evaluation> {
    let (n, s) = (env.num_units(), env.cells_per_unit());
    let reset = env.reset_all().await?;
    let start = worst_cells(
        &reset.measurements.context("reset without measurements")?,
        s,
    );
    let mut raw = reset.observations;
    let mut done = vec![false; n];
    let mut ev = Evaluation {
        returns: vec![0.0; n],
        violated: vec![false; n],
        charge_time_s: f64::NAN,
        ..Default::default()
    };
    let obs_size = raw.len() / n;
    let mut norm = Vec::new();
    // t = 0: the relaxed initial state.
    ev.trajectory
        .push([0.0, 0.0, start.voltage_v[0], start.temp_k[0], start.soc[0]]);
    debug_assert_eq!(start.voltage_v.len(), n);
    while done.iter().any(|d| !d) {
        norm.clear();
        observer.normalise(&raw, &mut norm);
        let actions = learner.act_each(&norm);
        let currents: Vec<f64> = (0..n)
            .map(|i| {
                if done[i] {
                    0.0
                } else {
                    env.current_for(actions[i] as f64)
                }
            })
            .collect();
        let r = env.step(currents).await?;
        let m = &worst_cells(
            r.measurements
                .as_ref()
                .context("step without measurements")?,
            s,
        );
        for (i, finished) in done.iter_mut().enumerate() {
            if *finished {
                continue;
            }
            ev.returns[i] += r.rewards[i];
            ev.max_voltage_violation_v = ev.max_voltage_violation_v.max(m.voltage_violation_v[i]);
            ev.max_temp_violation_k = ev.max_temp_violation_k.max(m.temp_violation_k[i]);
            let plating_v = m.plating_violation_v.get(i).copied().unwrap_or(0.0);
            ev.max_plating_violation_v = ev.max_plating_violation_v.max(plating_v);
            ev.violated[i] |=
                m.voltage_violation_v[i] > 0.0 || m.temp_violation_k[i] > 0.0 || plating_v > 0.0;
            if i == 0 {
                ev.trajectory.push([
                    m.episode_time_s[0],
                    m.current_a[0],
                    m.voltage_v[0],
                    m.temp_k[0],
                    m.soc[0],
                ]);
            }
            if r.terminated[i] || r.truncated[i] {
                *finished = true;
                if i == 0 && r.terminated[0] && r.status[0] == pb::CellStatus::Ok as i32 {
                    ev.charge_time_s = m.episode_time_s[0];
                }
            }
        }
        raw = r.observations;
        debug_assert_eq!(raw.len(), n * obs_size);
    }
    ev.summarise();
    Ok(ev)
}

/// Runs the policy on each evaluation pack (see [`evaluation_packs`]) and joins the
/// outcomes into one evaluation of all their starts, in order.
pub async fn evaluate_packs(
    learner: &Learner,
    envs: &mut [PackEnv],
    observer: &Observer,
) -> Result<Evaluation> {
    let mut parts = Vec::with_capacity(envs.len());
    for env in envs {
        parts.push(evaluate(learner, env, observer).await?);
    }
    Evaluation::join(parts)
}

/// Each unit's worst cell, quantity by quantity, as measurements of one entry per unit: the
/// Evaluates `learner` on the plant's evaluation packs (see [`evaluate_packs`]); if their
/// server is lost, waits for it, creates the packs again and evaluates from the start.
pub async fn evaluate_on_plant(
    plant: &mut Plant,
    learner: &Learner,
    observer: &Observer,
) -> Result<Evaluation> {
    loop {
        match evaluate_packs(learner, plant.evaluation_packs(), observer).await {
            Ok(ev) => return Ok(ev),
            Err(e) if is_plant_lost(&e) => plant.recover_evaluations(e).await?,
            Err(e) => return Err(e),
        }
    }
}

/// Each unit's worst cell, quantity by quantity, as measurements of one entry per unit: the
/// highest voltage, temperature, excesses and losses, the lowest SOC (the cell that ends the
/// charge) and capacity, and the string's current, episode and charge time. Units of one
/// cell are passed through.
pub fn worst_cells(m: &pb::Measurements, cells_per_unit: usize) -> pb::Measurements {
    if cells_per_unit == 1 {
        return m.clone();
    }
    let by_unit = |v: &[f64], high: bool| -> Vec<f64> {
        v.chunks(cells_per_unit)
            .map(|c| {
                let it = c.iter().copied();
                if high {
                    it.fold(f64::NEG_INFINITY, f64::max)
                } else {
                    it.fold(f64::INFINITY, f64::min)
                }
            })
            .collect()
    };
    let first = |v: &[f64]| v.iter().step_by(cells_per_unit).copied().collect();
    pb::Measurements {
        voltage_v: by_unit(&m.voltage_v, true),
        temp_k: by_unit(&m.temp_k, true),
        soc: by_unit(&m.soc, false),
        current_a: first(&m.current_a),
        plating_overpotential_v: by_unit(&m.plating_overpotential_v, false),
        voltage_violation_v: by_unit(&m.voltage_violation_v, true),
        temp_violation_k: by_unit(&m.temp_violation_k, true),
        episode_time_s: first(&m.episode_time_s),
        charge_time_s: first(&m.charge_time_s),
        episode_steps: m
            .episode_steps
            .iter()
            .step_by(cells_per_unit)
            .copied()
            .collect(),
        plating_violation_v: by_unit(&m.plating_violation_v, true),
        ambient_temp_k: first(&m.ambient_temp_k),
        string_voltage_v: m.string_voltage_v.clone(),
        capacity_ah: by_unit(&m.capacity_ah, false),
        lithium_lost_step_ah: by_unit(&m.lithium_lost_step_ah, true),
        lithium_lost_ah: by_unit(&m.lithium_lost_ah, true),
        sei_lithium_ah: by_unit(&m.sei_lithium_ah, true),
        plated_lithium_ah: by_unit(&m.plated_lithium_ah, true),
        dead_lithium_ah: by_unit(&m.dead_lithium_ah, true),
        film_resistance_ohm_m2: by_unit(&m.film_resistance_ohm_m2, true),
    }
}

/// Trains a policy as configured; writes the run directory; returns the summary and the
#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn part(returns: &[f64], violated: &[bool], plating_v: f64) -> Evaluation {
        let mut ev = Evaluation {
            returns: returns.to_vec(),
            violated: violated.to_vec(),
            max_voltage_violation_v: 0.0,
            max_plating_violation_v: plating_v,
            charge_time_s: 1200.0 + returns.len() as f64,
            trajectory: vec![[0.0, 0.0, 3.6, 300.0, 0.3]; returns.len()],
            ..Default::default()
        };
        ev.summarise();
        ev
    }

    #[test]
    fn joined_packs_are_one_evaluation_of_every_start_in_order() {
        let joined = Evaluation::join(vec![
            part(&[-2.0], &[false], 0.0),
            part(&[-3.0], &[true], 0.005),
            part(&[-4.0, -5.0], &[false, false], 0.0),
        ])
        .unwrap();
        assert_eq!(joined.returns, vec![-2.0, -3.0, -4.0, -5.0]);
        assert_eq!(joined.mean_return, -3.5);
        assert_eq!(joined.held_out_return, -4.0);
        assert!(
            joined.held_out_violated,
            "a violation in a later pack counts"
        );
        assert_eq!(joined.max_plating_violation_v, 0.005);
        // The validation charge is the first pack's.
        assert_eq!((joined.charge_time_s, joined.trajectory.len()), (1201.0, 1));
        // A violation of the validation start alone is no held-out violation.
        let validation_only = Evaluation::join(vec![
            part(&[-2.0], &[true], 0.01),
            part(&[-3.0], &[false], 0.0),
        ])
        .unwrap();
        assert!(!validation_only.held_out_violated);
        assert!(Evaluation::join(vec![]).is_err());
    }

    #[test]
    fn one_pack_joined_is_that_pack_bit_for_bit() {
        let one = part(&[-2.0, -3.1, -0.7], &[false, true, false], 0.002);
        let joined = Evaluation::join(vec![one.clone()]).unwrap();
        assert_eq!(
            serde_json::to_string(&joined).unwrap(),
            serde_json::to_string(&one).unwrap()
        );
    }
}
