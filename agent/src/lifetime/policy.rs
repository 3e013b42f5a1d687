//! A trained policy over its cells' lives: one charge per episode on a pack whose auto-reset
//! is the plant's own cycle, so that the plant rests, discharges and rests each cell between
//! the policy's charges.

use super::table::CellOutcome;
use crate::config::TrainConfig;
use crate::ddpg::learner::Learner;
use crate::plant::env::{self, Observer, PackEnv, Server};
use anyhow::{Context, Result};
use battery_proto::v1 as pb;
use std::path::Path;

/// The actor at `actor` (trained as `cfg` says) charging every cell of `req` (a pack with
/// auto-reset and `on_reset = cycle`) for `cycles` charges each; `capacity_start_ah` are
/// the cells' capacities before the first.
/// The plant lands each charge on the SOC target (`land_on_soc_target`), as
/// [`battery_plant::cycle`] does: the last step carries just the current that is left, and
/// counts by its share of what the policy (cut by any BMS limit) would have carried.
pub async fn cycle_policy(
    cfg: &TrainConfig,
    server: &Server,
    actor: &Path,
    mut req: pb::CreatePackRequest,
    capacity_start_ah: &[f64],
    cycles: usize,
) -> Result<Vec<CellOutcome>> {
    let observer = Observer::for_run(cfg);
    let mut learner = Learner::new(cfg.learner, observer.dim(), cfg.seed)?;
    learner.load_actor(actor)?;
    req.land_on_soc_target = true;
    let (mut pack, mut raw) = PackEnv::create(env::connect(server).await?, req).await?;
    let sent = pack.info.observation_size as usize;
    anyhow::ensure!(
        sent == observer.raw_dim() && pack.cells_per_unit() == 1,
        "the lifetime pack sends {sent} values per observation of {} cells per unit; the \
         policy expects {} of single cells",
        pack.cells_per_unit(),
        observer.raw_dim()
    );
    let n = pack.num_units();
    let target = pack.info.soc_target;
    let mut cells: Vec<CellOutcome> = capacity_start_ah
        .iter()
        .map(|&c| CellOutcome {
            capacity_start_ah: c,
            capacity_end_ah: c,
            ..Default::default()
        })
        .collect();
    // Each cell's largest excesses over V, T and plating in its charge so far.
    let mut charge_excess = vec![[0.0f64; 3]; n];
    // Cells whose last charge is done, waiting for the next step's measurement of their
    // capacity after the cycle that followed it.
    let mut measure_next = vec![false; n];
    let mut norm = Vec::new();
    let done = |c: &CellOutcome| c.charge_times_s.len() >= cycles;
    while cells.iter().any(|c| !done(c)) || measure_next.iter().any(|&m| m) {
        norm.clear();
        observer.normalise(&raw, &mut norm);
        let actions = learner.act_each(&norm);
        let currents: Vec<f64> = (0..n)
            .map(|i| match done(&cells[i]) {
                true => 0.0,
                false => pack.current_for(actions[i] as f64),
            })
            .collect();
        let r = pack.step(currents).await?;
        let m = r
            .measurements
            .as_ref()
            .context("step without measurements")?;
        for (i, cell) in cells.iter_mut().enumerate() {
            if std::mem::take(&mut measure_next[i]) {
                cell.capacity_end_ah = m.capacity_ah[i];
                cell.lost_for_good_ah.0 = m.sei_lithium_ah[i] + m.dead_lithium_ah[i];
            }
            if done(cell) {
                continue;
            }
            let plating = m.plating_violation_v.get(i).copied().unwrap_or(0.0);
            let excess = &mut charge_excess[i];
            excess[0] = excess[0].max(m.voltage_violation_v[i]);
            excess[1] = excess[1].max(m.temp_violation_k[i]);
            excess[2] = excess[2].max(plating);
            if let Some(fault) = r.faults.iter().find(|f| f.cell as usize == i) {
                cell.stopped = Some(format!(
                    "cycle {}: {}",
                    cell.charge_times_s.len() + 1,
                    fault.reason
                ));
                cell.capacity_end_ah = m.capacity_ah[i];
                cell.lost_for_good_ah.0 = m.sei_lithium_ah[i] + m.dead_lithium_ah[i];
                let [v, t, p] = charge_excess[i];
                cell.book_charge(cell.charge_times_s.len() + 1, v, t, p);
                cell.charge_times_s.resize(cycles, f64::NAN);
                continue;
            }
            if r.terminated[i] || r.truncated[i] {
                if r.truncated[i] && cell.stopped.is_none() {
                    cell.stopped = Some(format!(
                        "cycle {}: the charge did not reach SOC {target} in {} steps",
                        cell.charge_times_s.len() + 1,
                        pack.info.max_steps
                    ));
                }
                let [v, t, p] = std::mem::take(&mut charge_excess[i]);
                cell.book_charge(cell.charge_times_s.len() + 1, v, t, p);
                cell.charge_times_s.push(m.charge_time_s[i]);
                measure_next[i] = done(cell);
            }
        }
        raw = r.observations;
    }
    for c in &mut cells {
        c.charge_times_s.retain(|t| t.is_finite());
    }
    pack.close().await?;
    Ok(cells)
}
