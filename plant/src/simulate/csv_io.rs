//! Trajectories to and from CSV, current profiles from CSV.

use super::protocols::{Sample, Trajectory};
use anyhow::{bail, Context, Result};
use battery_model::Outputs;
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

/// The numeric columns: all but `limit`.
const NUMBERS: usize = COLUMNS.len() - 1;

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
        let states = traj.states.as_ref().map_or(&[][..], |s| &s[k]);
        let number = |v: &f64| format!("{v:.9}");
        let numbers = row_of(s);
        let row = numbers
            .iter()
            .map(number)
            .chain([bound.name().to_string()])
            .chain(states.iter().map(number));
        w.write_record(row)?;
    }
    w.flush()?;
    Ok(())
}

/// Column names of a string's trajectory file: the current, the string's voltage, and the
/// spread of its cells (see [`Trajectory::spread`]), then `limit`.
pub const STRING_COLUMNS: [&str; 13] = [
    "t_s",
    "current_a",
    "string_voltage_v",
    "max_voltage_v",
    "min_voltage_v",
    "max_temp_k",
    "min_temp_k",
    "min_soc",
    "mean_soc",
    "max_soc",
    "min_plating_overpotential_v",
    "max_plating_overpotential_v",
    "limit",
];

/// Writes a string's trajectory: one row a sample, columns [`STRING_COLUMNS`].
pub fn write_string_trajectory(traj: &Trajectory, path: &Path) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    w.write_record(STRING_COLUMNS)?;
    let (worst, best) = traj.spread();
    let views = traj.string_views();
    for (((w_s, b), v), bound) in worst.iter().zip(&best).zip(&views).zip(&traj.bounds) {
        let (wo, bo) = (&w_s.outputs, &b.outputs);
        let numbers = [
            w_s.t_s,
            wo.current_a,
            v.terminal_voltage_v,
            wo.voltage_v,
            bo.voltage_v,
            wo.temp_k,
            bo.temp_k,
            wo.soc,
            v.mean_soc,
            bo.soc,
            wo.plating_overpotential_v,
            bo.plating_overpotential_v,
        ];
        w.write_record(
            numbers
                .iter()
                .map(|x| format!("{x:.9}"))
                .chain([bound.name().to_string()]),
        )?;
    }
    w.flush()?;
    Ok(())
}

/// A sample as the values of the numeric [`COLUMNS`], in order.
fn row_of(s: &Sample) -> [f64; NUMBERS] {
    let o = &s.outputs;
    [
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
    ]
}

/// The inverse of [`row_of`].
fn sample_of(v: [f64; NUMBERS]) -> Sample {
    Sample {
        t_s: v[0],
        outputs: Outputs {
            current_a: v[1],
            voltage_v: v[2],
            temp_k: v[3],
            soc: v[4],
            theta_bulk_n: v[5],
            theta_bulk_p: v[6],
            theta_surf_n: v[7],
            theta_surf_p: v[8],
            ocv_v: v[9],
            eta_n_v: v[10],
            eta_p_v: v[11],
            heat_w: v[12],
            ce_anode_collector_mol_m3: v[13],
            ce_anode_separator_mol_m3: v[14],
            ce_separator_cathode_mol_m3: v[15],
            ce_cathode_collector_mol_m3: v[16],
            plating_overpotential_v: v[17],
            // Not a column of the trajectory CSV; nothing reads it back from one.
            ..Outputs::default()
        },
    }
}

/// Reads the samples back from a file of [`write_trajectory`] (numeric columns by name;
/// `limit` and any state columns are ignored), e.g. to draw an earlier run beside a new one.
pub fn read_trajectory(path: &Path) -> Result<Vec<Sample>> {
    let mut r = csv::Reader::from_path(path)
        .with_context(|| format!("cannot read trajectory {}", path.display()))?;
    let headers = r.headers()?.clone();
    let index: [Option<usize>; NUMBERS] =
        std::array::from_fn(|k| headers.iter().position(|h| h.trim() == COLUMNS[k]));
    if let Some(k) = index.iter().position(Option::is_none) {
        bail!(
            "trajectory {} has no `{}` column",
            path.display(),
            COLUMNS[k]
        );
    }
    let mut samples = Vec::new();
    for (line, rec) in r.records().enumerate() {
        let rec = rec?;
        let mut v = [0.0; NUMBERS];
        for (k, i) in index.iter().flatten().enumerate() {
            v[k] = rec.get(*i).unwrap_or("").trim().parse().with_context(|| {
                format!(
                    "trajectory {} row {}: `{}` is not a number",
                    path.display(),
                    line + 2,
                    COLUMNS[k]
                )
            })?;
        }
        samples.push(sample_of(v));
    }
    Ok(samples)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::StopReason;

    #[test]
    fn a_written_trajectory_reads_back_to_nine_decimals() {
        // Distinct values in every column, so a swapped pair of columns cannot pass.
        let sample = |t_s: f64| sample_of(std::array::from_fn(|k| t_s + 0.123456789 * k as f64));
        let traj = Trajectory {
            samples: vec![sample(0.0), sample(1.0)],
            cells: Vec::new(),
            states: Some(vec![vec![7.0; 3]; 2]),
            bounds: vec![
                crate::simulate::Bound::Current,
                crate::simulate::Bound::Plating,
            ],
            stop: StopReason::SocTarget,
        };
        let path = std::env::temp_dir().join(format!("traj-{}.csv", std::process::id()));
        write_trajectory(&traj, &path).unwrap();
        let back = read_trajectory(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(back.len(), 2);
        for (a, b) in traj.samples.iter().zip(&back) {
            for (x, y) in row_of(a).iter().zip(row_of(b)) {
                assert!((x - y).abs() < 1e-9, "{x} vs {y}");
            }
        }
    }
}
