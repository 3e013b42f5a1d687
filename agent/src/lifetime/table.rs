//! What each protocol did to its cells over their cycles, one row per protocol and seed, and
//! the CSV they are written to.

use crate::plots::mean_ci;
use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;

/// Excesses up to these count as within the limit: the model-based CC-CV holds the voltage
/// to 1e-6 V of its limit by a secant search, which may land a hair over it.
pub const VOLTAGE_TOLERANCE_V: f64 = 1e-4;
/// K.
pub const TEMP_TOLERANCE_K: f64 = 1e-3;
/// V.
pub const PLATING_TOLERANCE_V: f64 = 1e-4;

/// Whether excesses over the voltage, temperature and plating limits break one of them.
pub fn over_a_limit(voltage_v: f64, temp_k: f64, plating_v: f64) -> bool {
    voltage_v > VOLTAGE_TOLERANCE_V || temp_k > TEMP_TOLERANCE_K || plating_v > PLATING_TOLERANCE_V
}

/// One cell's life under one protocol.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CellOutcome {
    /// Each completed cycle's charge time, s.
    pub charge_times_s: Vec<f64>,
    /// Capacity before the first cycle, A h.
    pub capacity_start_ah: f64,
    /// Capacity after the last completed cycle, A h.
    pub capacity_end_ah: f64,
    /// Lithium lost for good (SEI and dead lithium) over the cycles, and of it in the
    /// charges when that is known (in-process cycling), A h.
    pub lost_for_good_ah: (f64, Option<f64>),
    /// Largest voltage excess in any charge, V.
    pub max_voltage_violation_v: f64,
    /// Largest temperature excess in any charge, K.
    pub max_temp_violation_k: f64,
    /// Largest plating violation (volts below the configured limit) in any charge, V.
    pub max_plating_violation_v: f64,
    /// Charges that broke a limit, and the first of them (cycle number, from 1).
    pub charges_over_a_limit: (usize, Option<usize>),
    /// Why the cell stopped before its last cycle, if it did.
    pub stopped: Option<String>,
}

impl CellOutcome {
    /// Capacity after the cycles over capacity before them.
    pub fn retention(&self) -> f64 {
        self.capacity_end_ah / self.capacity_start_ah
    }

    /// The share of the lithium lost for good that the charges lost (NaN: not known).
    pub fn charge_share_of_loss(&self) -> f64 {
        let (all, charges) = self.lost_for_good_ah;
        charges.map_or(f64::NAN, |c| c / all)
    }

    /// Books charge `cycle`'s excesses.
    pub fn book_charge(&mut self, cycle: usize, voltage_v: f64, temp_k: f64, plating_v: f64) {
        self.max_voltage_violation_v = self.max_voltage_violation_v.max(voltage_v);
        self.max_temp_violation_k = self.max_temp_violation_k.max(temp_k);
        self.max_plating_violation_v = self.max_plating_violation_v.max(plating_v);
        if over_a_limit(voltage_v, temp_k, plating_v) {
            let (count, first) = &mut self.charges_over_a_limit;
            *count += 1;
            first.get_or_insert(cycle);
        }
    }

    /// Mean charge time over the completed cycles, s.
    pub fn mean_charge_time_s(&self) -> f64 {
        self.charge_times_s.iter().sum::<f64>() / self.charge_times_s.len() as f64
    }
}

/// The CSV's columns: the first, then the row's context and intervals.
pub const COLUMNS: [&str; 18] = [
    "protocol",
    "seed",
    "mean_charge_time_s",
    "capacity_retention",
    "max_voltage_violation_v",
    "max_temp_violation_k",
    "max_plating_violation_v",
    "ambient_k",
    "charge_time_ci_s",
    "capacity_retention_ci",
    "capacity_lost_ah",
    "capacity_lost_ci_ah",
    "charge_share_of_loss",
    "cells",
    "cycles",
    "share_of_charges_over_a_limit",
    "first_cycle_over_a_limit",
    "stopped",
];

/// One protocol's (or one trained policy's) outcome over its cells: means over the cells,
/// with 95 % Student-t half-widths over them.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// `cccv-<C>c`, `governor`, `governor-plating-<V>v`, `ddpg-w<weight>` or, charging
    /// under the BMS's current limit, `ddpg-w<weight>+bms`.
    pub protocol: String,
    /// Training seed of a learned policy; the cells' seed for a model-based protocol.
    pub seed: u64,
    /// Ambient, K.
    pub ambient_k: f64,
    /// Mean over cells of each cell's mean charge time over its cycles, s.
    pub mean_charge_time_s: f64,
    /// Its 95 % half-width over cells, s.
    pub charge_time_ci_s: f64,
    /// Mean capacity retention after the cycles.
    pub capacity_retention: f64,
    /// Its 95 % half-width over cells.
    pub capacity_retention_ci: f64,
    /// Mean capacity lost, A h.
    pub capacity_lost_ah: f64,
    /// Its 95 % half-width over cells, A h.
    pub capacity_lost_ci_ah: f64,
    /// Mean share of the lithium lost for good that the charges lost (NaN: not known).
    pub charge_share_of_loss: f64,
    /// Largest excesses over every cell and cycle.
    pub max_voltage_violation_v: f64,
    /// K.
    pub max_temp_violation_k: f64,
    /// V.
    pub max_plating_violation_v: f64,
    /// Cells.
    pub cells: usize,
    /// Fewest cycles any cell completed.
    pub cycles: usize,
    /// Mean share over cells of the charges that broke a limit.
    pub share_of_charges_over_a_limit: f64,
    /// The first cycle in which any cell's charge broke a limit.
    pub first_cycle_over_a_limit: Option<usize>,
    /// The first early stop, if any cell stopped early (its row's means are then over the
    /// cycles it did complete).
    pub stopped: Option<String>,
}

impl Row {
    /// The row of `cells`' outcomes.
    pub fn of(protocol: &str, seed: u64, ambient_k: f64, cells: &[CellOutcome]) -> Self {
        let pick = |f: &dyn Fn(&CellOutcome) -> f64| -> Vec<f64> { cells.iter().map(f).collect() };
        let nan = (f64::NAN, f64::NAN);
        let (time, time_ci) = mean_ci(&pick(&|c| c.mean_charge_time_s())).unwrap_or(nan);
        let (ret, ret_ci) = mean_ci(&pick(&|c| c.retention())).unwrap_or(nan);
        let (lost, lost_ci) =
            mean_ci(&pick(&|c| c.capacity_start_ah - c.capacity_end_ah)).unwrap_or(nan);
        let max = |f: &dyn Fn(&CellOutcome) -> f64| pick(f).into_iter().fold(0.0, f64::max);
        Self {
            protocol: protocol.to_string(),
            seed,
            ambient_k,
            mean_charge_time_s: time,
            charge_time_ci_s: time_ci,
            capacity_retention: ret,
            capacity_retention_ci: ret_ci,
            capacity_lost_ah: lost,
            capacity_lost_ci_ah: lost_ci,
            charge_share_of_loss: mean_ci(&pick(&|c| c.charge_share_of_loss()))
                .map_or(f64::NAN, |m| m.0),
            max_voltage_violation_v: max(&|c| c.max_voltage_violation_v),
            max_temp_violation_k: max(&|c| c.max_temp_violation_k),
            max_plating_violation_v: max(&|c| c.max_plating_violation_v),
            cells: cells.len(),
            cycles: cells
                .iter()
                .map(|c| c.charge_times_s.len())
                .min()
                .unwrap_or(0),
            share_of_charges_over_a_limit: mean_ci(&pick(&|c| {
                c.charges_over_a_limit.0 as f64 / c.charge_times_s.len().max(1) as f64
            }))
            .map_or(f64::NAN, |m| m.0),
            first_cycle_over_a_limit: cells.iter().filter_map(|c| c.charges_over_a_limit.1).min(),
            stopped: cells.iter().find_map(|c| c.stopped.clone()),
        }
    }

    /// Whether the row is a learned policy's.
    pub fn is_learned(&self) -> bool {
        self.protocol.starts_with("ddpg-")
    }

    /// The CSV line, in [`COLUMNS`] order.
    fn csv(&self) -> String {
        let stopped = self
            .stopped
            .as_deref()
            .unwrap_or("")
            .replace([',', '\n'], ";");
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{stopped}",
            self.protocol,
            self.seed,
            self.mean_charge_time_s,
            self.capacity_retention,
            self.max_voltage_violation_v,
            self.max_temp_violation_k,
            self.max_plating_violation_v,
            self.ambient_k,
            self.charge_time_ci_s,
            self.capacity_retention_ci,
            self.capacity_lost_ah,
            self.capacity_lost_ci_ah,
            self.charge_share_of_loss,
            self.cells,
            self.cycles,
            self.share_of_charges_over_a_limit,
            self.first_cycle_over_a_limit
                .map_or(String::new(), |c| c.to_string()),
        )
    }

    /// The row read back from a CSV line.
    fn parse(line: &str) -> Result<Self> {
        let f: Vec<&str> = line.splitn(COLUMNS.len(), ',').collect();
        anyhow::ensure!(
            f.len() == COLUMNS.len(),
            "{} fields, not {}",
            f.len(),
            COLUMNS.len()
        );
        let num = |k: usize| -> Result<f64> {
            f[k].parse()
                .with_context(|| format!("{} `{}`", COLUMNS[k], f[k]))
        };
        Ok(Self {
            protocol: f[0].to_string(),
            seed: f[1].parse()?,
            mean_charge_time_s: num(2)?,
            capacity_retention: num(3)?,
            max_voltage_violation_v: num(4)?,
            max_temp_violation_k: num(5)?,
            max_plating_violation_v: num(6)?,
            ambient_k: num(7)?,
            charge_time_ci_s: num(8)?,
            capacity_retention_ci: num(9)?,
            capacity_lost_ah: num(10)?,
            capacity_lost_ci_ah: num(11)?,
            charge_share_of_loss: num(12)?,
            cells: f[13].parse()?,
            cycles: f[14].parse()?,
            share_of_charges_over_a_limit: num(15)?,
            first_cycle_over_a_limit: match f[16] {
                "" => None,
                c => Some(c.parse()?),
            },
            stopped: (!f[17].is_empty()).then(|| f[17].to_string()),
        })
    }
}

/// The benchmark's table file in a run directory.
pub const LIFETIME_FILE: &str = "lifetime.csv";

/// Writes `rows` to `path` with the header.
pub fn write_csv(path: &Path, rows: &[Row]) -> Result<()> {
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?,
    );
    writeln!(w, "{}", COLUMNS.join(","))?;
    for r in rows {
        writeln!(w, "{}", r.csv())?;
    }
    Ok(w.flush()?)
}

/// The rows of the table at `path`.
pub fn read_csv(path: &Path) -> Result<Vec<Row>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    anyhow::ensure!(
        lines.next() == Some(COLUMNS.join(",").as_str()),
        "{} does not start with the lifetime header",
        path.display()
    );
    lines
        .enumerate()
        .map(|(k, l)| Row::parse(l).with_context(|| format!("{} line {}", path.display(), k + 2)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(times: &[f64], end_ah: f64) -> CellOutcome {
        CellOutcome {
            charge_times_s: times.to_vec(),
            capacity_start_ah: 10.0,
            capacity_end_ah: end_ah,
            lost_for_good_ah: (1.0, Some(0.25)),
            max_voltage_violation_v: 1e-3,
            charges_over_a_limit: (1, Some(2)),
            ..Default::default()
        }
    }

    #[test]
    fn a_row_is_the_mean_over_cells_and_reads_back_as_written() {
        let cells = [cell(&[100.0, 200.0], 9.0), cell(&[300.0, 300.0], 8.0)];
        let row = Row::of("ddpg-w-100", 2, 283.15, &cells);
        assert_eq!(row.mean_charge_time_s, 225.0);
        assert!((row.capacity_retention - 0.85).abs() < 1e-12);
        assert!((row.capacity_lost_ah - 1.5).abs() < 1e-12);
        // Two cells: t(1) = 12.706 times the standard error 0.05.
        assert!((row.capacity_retention_ci - 12.706 * 0.05).abs() < 1e-9);
        assert_eq!(
            (row.cells, row.cycles, row.max_voltage_violation_v),
            (2, 2, 1e-3)
        );
        assert_eq!(row.charge_share_of_loss, 0.25);
        assert_eq!(
            (
                row.share_of_charges_over_a_limit,
                row.first_cycle_over_a_limit
            ),
            (0.5, Some(2))
        );
        assert!(row.is_learned());
        let dir = std::env::temp_dir().join(format!("lifetime-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(LIFETIME_FILE);
        let mut stopped = Row::of("cccv-2c", 0, 298.15, &cells[..1]);
        stopped.stopped = Some("cycle 3: fault, electrolyte".into());
        write_csv(&path, &[row.clone(), stopped.clone()]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with(
            "protocol,seed,mean_charge_time_s,capacity_retention,max_voltage_violation_v,\
             max_temp_violation_k,max_plating_violation_v"
        ));
        let back = read_csv(&path).unwrap();
        assert_eq!(back[0], row);
        assert_eq!(
            back[1].stopped.as_deref(),
            Some("cycle 3: fault; electrolyte")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
