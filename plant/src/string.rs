//! Series strings: cells wired in series carry one current, and the worst cell decides.
//!
//! A pack's *unit* is what one current drives and what one episode, reward and observation
//! belong to: a cell of an independent pack, or a string of a series pack. An independent
//! cell is treated as a string of one, so both share the reductions here (and for one cell
//! every reduction returns that cell's own value, bit for bit).

use battery_model::Outputs;

/// When a string's episode reaches the SOC target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StringTermination {
    /// When its lowest-SOC cell reaches it (every cell charged).
    #[default]
    LowestSoc,
    /// When the mean SOC of its cells reaches it.
    MeanSoc,
}

/// What a string's observation holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StringObservation {
    /// A BMS view: `[min_soc, mean_soc, max_voltage_v, max_temp_k]`.
    #[default]
    Bms,
    /// Every cell's observation (the pack's observation mode), cell by cell.
    EveryCell,
}

/// Length of the BMS view of a string.
pub const BMS_VIEW_SIZE: usize = 4;

/// Largest thermal conductance between neighbouring cells, W/K: far beyond any physical
/// link between two cells (a copper bar 1 cm square and 1 cm long conducts 4 W/K), and
/// small enough that the implicit exchange stays finite (1e300 overflowed it to infinite
/// temperatures).
pub const MAX_COUPLING_W_PER_K: f64 = 1e4;

/// Cells in series strings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeriesStrings {
    /// Cells per string, S; the pack's cells form `num_cells / S` strings, in order.
    pub cells_per_string: usize,
    /// When a string's episode reaches the SOC target.
    pub termination: StringTermination,
    /// What a string's observation holds.
    pub observation: StringObservation,
    /// Thermal conductance between neighbouring cells of a string, W/K (0: uncoupled).
    pub coupling_w_per_k: f64,
}

impl SeriesStrings {
    /// Strings of `cells_per_string` cells, every other setting at its default (lowest-SOC
    /// termination, BMS view, no thermal coupling).
    pub fn of(cells_per_string: usize) -> Self {
        Self {
            cells_per_string,
            termination: StringTermination::LowestSoc,
            observation: StringObservation::Bms,
            coupling_w_per_k: 0.0,
        }
    }

    /// Checks the settings against a pack of `num_cells`, naming the field at fault.
    pub fn validate(&self, num_cells: usize) -> Result<(), String> {
        let s = self.cells_per_string;
        if s == 0 || num_cells % s != 0 {
            return Err(format!(
                "topology.cells_per_string must divide num_cells ({num_cells}) into whole strings, got {s}"
            ));
        }
        let g = self.coupling_w_per_k;
        if !(0.0..=MAX_COUPLING_W_PER_K).contains(&g) {
            return Err(format!(
                "topology.coupling_conductance_w_per_k must lie in [0, {MAX_COUPLING_W_PER_K:e}] W/K, got {g}"
            ));
        }
        Ok(())
    }
}

/// What a BMS reads of one string: the extremes that decide its limits and its charge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StringView {
    /// Lowest cell SOC.
    pub min_soc: f64,
    /// Mean cell SOC.
    pub mean_soc: f64,
    /// Highest cell voltage, V.
    pub max_voltage_v: f64,
    /// Highest cell temperature, K.
    pub max_temp_k: f64,
    /// Lowest plating overpotential of any cell, V.
    pub min_plating_overpotential_v: f64,
    /// Terminal voltage of the string: the sum of its cells', V.
    pub terminal_voltage_v: f64,
}

impl StringView {
    /// The view of a string whose cells report `cells` (at least one).
    pub fn of(cells: &[Outputs]) -> Self {
        let first = &cells[0];
        let mut v = Self {
            min_soc: first.soc,
            mean_soc: first.soc,
            max_voltage_v: first.voltage_v,
            max_temp_k: first.temp_k,
            min_plating_overpotential_v: first.plating_overpotential_v,
            terminal_voltage_v: first.voltage_v,
        };
        for o in &cells[1..] {
            v.min_soc = v.min_soc.min(o.soc);
            v.mean_soc += o.soc;
            v.max_voltage_v = v.max_voltage_v.max(o.voltage_v);
            v.max_temp_k = v.max_temp_k.max(o.temp_k);
            v.min_plating_overpotential_v =
                v.min_plating_overpotential_v.min(o.plating_overpotential_v);
            v.terminal_voltage_v += o.voltage_v;
        }
        if cells.len() > 1 {
            v.mean_soc /= cells.len() as f64;
        }
        v
    }

    /// The SOC that `termination` compares with the target.
    pub fn soc(&self, termination: StringTermination) -> f64 {
        match termination {
            StringTermination::LowestSoc => self.min_soc,
            StringTermination::MeanSoc => self.mean_soc,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(soc: f64, voltage_v: f64, temp_k: f64, eta: f64) -> Outputs {
        Outputs {
            soc,
            voltage_v,
            temp_k,
            plating_overpotential_v: eta,
            ..Outputs::default()
        }
    }

    #[test]
    fn the_view_takes_each_limit_from_its_worst_cell() {
        let v = StringView::of(&[
            cell(0.5, 4.0, 310.0, 0.02),
            cell(0.4, 4.1, 305.0, -0.01),
            cell(0.6, 3.9, 315.0, 0.00),
        ]);
        assert_eq!(
            (v.min_soc, v.max_voltage_v, v.max_temp_k),
            (0.4, 4.1, 315.0)
        );
        assert_eq!(v.min_plating_overpotential_v, -0.01);
        assert!((v.mean_soc - 0.5).abs() < 1e-15 && (v.terminal_voltage_v - 12.0).abs() < 1e-12);
        assert_eq!(v.soc(StringTermination::LowestSoc), 0.4);
        let one = cell(0.31, 3.7, 300.0, 0.1);
        let v1 = StringView::of(&[one]);
        assert_eq!(
            (v1.mean_soc, v1.terminal_voltage_v),
            (one.soc, one.voltage_v)
        );
    }

    #[test]
    fn a_topology_must_divide_the_pack() {
        assert!(SeriesStrings::of(4).validate(12).is_ok());
        for (s, n) in [(0, 12), (5, 12), (13, 12)] {
            let e = SeriesStrings::of(s).validate(n).unwrap_err();
            assert!(e.contains("topology.cells_per_string"), "{e}");
        }
        let mut bad = SeriesStrings::of(2);
        for g in [f64::NAN, -1.0, 1e300, f64::INFINITY] {
            bad.coupling_w_per_k = g;
            assert!(bad
                .validate(4)
                .unwrap_err()
                .contains("coupling_conductance_w_per_k"));
        }
        bad.coupling_w_per_k = MAX_COUPLING_W_PER_K;
        assert!(bad.validate(4).is_ok());
    }
}
