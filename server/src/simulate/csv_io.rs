//! Trajectories to CSV, current profiles from CSV.

use super::protocols::Trajectory;
use anyhow::{bail, Context, Result};
use std::path::Path;

/// Column names of a trajectory file, in order; the first five are fixed by the CLI contract.
/// `limit` names what set the row's current (`Bound::name`); every other column is a number.
pub const COLUMNS: [&str; 19] = [
    "t_s",
    "current_a",
    "voltage_v",
    "temp_k",
    "soc",
    "theta_bulk_n",
    "theta_bulk_p",
    "theta_surf_n",
    "theta_surf_p",
    "ocv_v",
    "eta_n_v",
    "eta_p_v",
    "heat_w",
    "ce_anode_collector_mol_m3",
    "ce_anode_separator_mol_m3",
    "ce_separator_cathode_mol_m3",
    "ce_cathode_collector_mol_m3",
    "plating_overpotential_v",
    "limit",
];

/// Writes a trajectory; with recorded states, columns `state_0..` follow the outputs.
pub fn write_trajectory(traj: &Trajectory, path: &Path) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    let n_states = traj
        .states
        .as_ref()
        .and_then(|s| s.first())
        .map_or(0, Vec::len);
    let mut header: Vec<String> = COLUMNS.iter().map(|s| s.to_string()).collect();
    header.extend((0..n_states).map(|i| format!("state_{i}")));
    w.write_record(&header)?;
    for (k, (s, bound)) in traj.samples.iter().zip(&traj.bounds).enumerate() {
        let o = &s.outputs;
        let outputs = [
            s.t_s,
            o.current_a,
            o.voltage_v,
            o.temp_k,
            o.soc,
            o.theta_bulk_n,
            o.theta_bulk_p,
            o.theta_surf_n,
            o.theta_surf_p,
            o.ocv_v,
            o.eta_n_v,
            o.eta_p_v,
            o.heat_w,
            o.ce_anode_collector_mol_m3,
            o.ce_anode_separator_mol_m3,
            o.ce_separator_cathode_mol_m3,
            o.ce_cathode_collector_mol_m3,
            o.plating_overpotential_v,
        ];
        let states = traj.states.as_ref().map_or(&[][..], |s| &s[k]);
        let number = |v: &f64| format!("{v:.9}");
        let row = outputs
            .iter()
            .map(number)
            .chain([bound.name().to_string()])
            .chain(states.iter().map(number));
        w.write_record(row)?;
    }
    w.flush()?;
    Ok(())
}

/// Reads a profile: a CSV with header `t_s,current_a` (charging positive), times increasing.
///
/// Each current holds from its time to the next row's; the last row marks the end.
pub fn read_profile(path: &Path) -> Result<Vec<(f64, f64)>> {
    let mut r = csv::Reader::from_path(path)
        .with_context(|| format!("cannot read profile {}", path.display()))?;
    let headers = r.headers()?.clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h.trim() == name)
            .with_context(|| format!("profile {} has no `{name}` column", path.display()))
    };
    let (ti, ci) = (col("t_s")?, col("current_a")?);
    let mut points = Vec::new();
    for (line, rec) in r.records().enumerate() {
        let rec = rec?;
        let parse = |i: usize, name: &str| -> Result<f64> {
            let v: f64 =
                rec.get(i).unwrap_or("").trim().parse().with_context(|| {
                    format!("profile row {}: `{name}` is not a number", line + 2)
                })?;
            if !v.is_finite() {
                bail!("profile row {}: `{name}` is not finite", line + 2);
            }
            Ok(v)
        };
        let (t, i) = (parse(ti, "t_s")?, parse(ci, "current_a")?);
        if let Some(&(prev, _)) = points.last() {
            if t <= prev {
                bail!(
                    "profile row {}: t_s {t} does not increase (previous {prev})",
                    line + 2
                );
            }
        }
        points.push((t, i));
    }
    if points.len() < 2 {
        bail!("profile {} needs at least two rows", path.display());
    }
    if points[0].0 != 0.0 {
        bail!("profile {} must start at t_s = 0", path.display());
    }
    Ok(points)
}
