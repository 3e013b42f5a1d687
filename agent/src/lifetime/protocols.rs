//! The model-based protocols of the benchmark, cycled in-process on the very cells the
//! plant builds for the policies' pack, through the very cycle that pack's auto-reset runs.

use super::table::CellOutcome;
use battery_model::CellConfig;
use battery_plant::config::plating_violation_v;
use battery_plant::cycle::{cycle_cells, Charge, CycleProtocol};
use battery_plant::PackConfig;

/// A model-based charging protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModelProtocol {
    /// CC-CV at this C-rate, the voltage held at its limit (exactly, by the model).
    Cccv(f64),
    /// The minimum-time governor at the pack's largest current; with a margin, it also
    /// keeps the plating overpotential at or above it, V.
    Governor(Option<f64>),
}

impl ModelProtocol {
    /// Its name in the table: `cccv-1.5c`, `governor`, `governor-plating-0.02v`.
    pub fn name(self) -> String {
        match self {
            Self::Cccv(c) => format!("cccv-{c}c"),
            Self::Governor(None) => "governor".into(),
            Self::Governor(Some(v)) => format!("governor-plating-{v}v"),
        }
    }
}

/// `protocol` over `cycles` cycles of `pack`'s own cycle (charge to its SOC target, rest,
/// discharge to `start_soc`, rest) on `cells`, whose capacities before the first cycle are
/// `capacity_start_ah`; the excesses are over `pack`'s limits.
pub fn cycle_model_protocol(
    pack: &PackConfig,
    cells: &[(CellConfig, Vec<f64>)],
    capacity_start_ah: &[f64],
    protocol: ModelProtocol,
    start_soc: f64,
    cycles: u32,
) -> Vec<CellOutcome> {
    let one_c = pack.model.one_c_a();
    let (charge, current_a, margin) = match protocol {
        ModelProtocol::Cccv(c) => (Charge::Cccv, c * one_c, pack.min_plating_overpotential_v),
        ModelProtocol::Governor(m) => (
            Charge::Governor,
            pack.max_current_a,
            m.or(pack.min_plating_overpotential_v),
        ),
    };
    let mut p = CycleProtocol::between_episodes(pack, charge, current_a, start_soc);
    p.min_plating_overpotential_v = margin;
    let lives = cycle_cells(&pack.model, cells, &p, cycles, None);
    lives
        .iter()
        .zip(capacity_start_ah)
        .map(|(life, &start_ah)| {
            let mut cell = CellOutcome {
                charge_times_s: life.cycles.iter().map(|r| r.charge_time_s).collect(),
                capacity_start_ah: start_ah,
                capacity_end_ah: life.cycles.last().map_or(start_ah, |r| r.ocv_capacity_ah),
                lost_for_good_ah: (
                    life.cycles
                        .last()
                        .map_or(0.0, |r| r.lli_sei_ah + r.dead_lithium_ah),
                    Some(life.cycles.iter().map(|r| r.charge_lithium_lost_ah).sum()),
                ),
                stopped: life.stopped.clone(),
                ..Default::default()
            };
            for r in &life.cycles {
                cell.book_charge(
                    r.cycle as usize,
                    (r.max_voltage_v - pack.max_voltage_v).max(0.0),
                    (r.max_temp_k - pack.max_temp_k).max(0.0),
                    plating_violation_v(
                        pack.min_plating_overpotential_v,
                        r.min_plating_overpotential_v,
                    ),
                );
            }
            cell
        })
        .collect()
}
