//! A pack: a batch of cells run as episodes, one per unit (a cell, or a series string):
//! its life cycle and checks here, observations, stepping and the random draws beside it.

mod draws;
mod land;
#[cfg(test)]
mod land_tests;
mod life;
#[cfg(test)]
mod life_tests;
mod limit;
#[cfg(test)]
mod limit_tests;
mod observe;
mod results;
mod step;
#[cfg(test)]
mod tests;

pub use results::{InvalidRequest, Measurements, StepResult};

use crate::config::{AgeOnReset, InitialSpec, PackConfig};
use battery_model::spmet::{DegradationState, OcvCapacity};
use battery_model::{Ageing, Batch, CellConfig};
use draws::{cell_ageing, draw_ambient, draw_starts, Draws};
use std::ops::Range;
use std::time::Duration;

/// Currents this far outside the limits (relative to the larger bound) are clamped rather
/// than rejected, so that a policy scaled exactly onto the range survives rounding.
pub const CURRENT_TOLERANCE: f64 = 1e-9;

/// A pack of cells run as episodes: one episode per unit (a cell, or a series string).
#[derive(Debug)]
pub struct Pack {
    config: PackConfig,
    batch: Batch,
    draws: Draws,
    steps: u64,
    episode_steps: Vec<u32>,
    /// Time each unit's episode has charged, s: its steps, less what landing steps left.
    charge_time_s: Vec<f64>,
    finished: Vec<(bool, bool)>,
    was_faulted: Vec<bool>,
    physical: Vec<f64>,
    physics_time: Duration,
    /// The step that was cancelled part-way, until every unit is reset.
    interrupted_step: Option<u64>,
    /// Each cell's degradation when it was last booked (after every step and reset; `None`
    /// when cells do not age).
    age: Vec<Option<DegradationState>>,
    /// What each cell lost in its last step, net of plated lithium that stripped back, mol.
    step_lost_mol: Vec<f64>,
    /// What each cell lost for good in its last step (to SEI and dead lithium), mol.
    step_lost_for_good_mol: Vec<f64>,
    /// Each cell's capacity at its last booking (cells that age only).
    capacity: Vec<Option<OcvCapacity>>,
}

impl Pack {
    /// Builds the pack's cells from a validated configuration.
    pub fn new(config: PackConfig) -> Result<Self, InvalidRequest> {
        config.validate().map_err(InvalidRequest)?;
        let (units, s) = (config.num_units(), config.cells_per_unit());
        let mut draws = Draws::new(&config);
        let mut batch = Batch::new(config.model.clone());
        for u in 0..units {
            let rng = draws.draws(u);
            let ageing: Vec<Ageing> = (u * s..(u + 1) * s)
                .map(|i| cell_ageing(&config, i, rng))
                .collect();
            let ambient_temp_k = draw_ambient(&config, rng);
            let cfgs: Vec<CellConfig> = ageing
                .into_iter()
                .map(|ageing| CellConfig {
                    ageing,
                    ambient_temp_k,
                })
                .collect();
            let starts = draw_starts(&config, &config.initial, u, &cfgs, rng)?;
            for (k, (cfg, (soc, temp_k))) in cfgs.into_iter().zip(starts).enumerate() {
                batch
                    .push(soc, temp_k, cfg)
                    .map_err(|e| InvalidRequest(format!("cell {}: {e}", u * s + k)))?;
            }
        }
        let state_len = config.model.state_len();
        let cells = batch.len();
        let mut pack = Self {
            age: vec![None; cells],
            step_lost_mol: vec![0.0; cells],
            step_lost_for_good_mol: vec![0.0; cells],
            capacity: vec![None; cells],
            config,
            batch,
            draws,
            steps: 0,
            episode_steps: vec![0; units],
            charge_time_s: vec![0.0; units],
            finished: vec![(false, false); units],
            was_faulted: vec![false; units],
            physical: vec![0.0; state_len],
            physics_time: Duration::ZERO,
            interrupted_step: None,
        };
        pack.rebook(0..cells);
        Ok(pack)
    }

    /// The configuration.
    pub fn config(&self) -> &PackConfig {
        &self.config
    }

    /// The cells: their states, configurations and latest outputs.
    pub fn batch(&self) -> &Batch {
        &self.batch
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.batch.len()
    }

    /// Always false: a pack has at least one cell.
    pub fn is_empty(&self) -> bool {
        self.batch.is_empty()
    }

    /// Number of units: strings of a series pack, else cells.
    pub fn num_units(&self) -> usize {
        self.config.num_units()
    }

    /// The cells of unit `u`.
    pub fn cells_of(&self, u: usize) -> Range<usize> {
        let s = self.config.cells_per_unit();
        u * s..(u + 1) * s
    }

    /// The configuration and model state of each cell of unit `u`, in order: what an
    /// offline run (`simulate::Runner::string`) needs to charge the same string.
    pub fn unit_cells(&self, u: usize) -> Vec<(CellConfig, Vec<f64>)> {
        self.cells_of(u)
            .map(|i| (self.batch.configs()[i], self.batch.state(i).to_vec()))
            .collect()
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Wall time of the last step's physics: the batched model and any thermal coupling,
    /// not the rewards, observations and resets around them (zero before the first step).
    pub fn last_physics_time(&self) -> Duration {
        self.physics_time
    }

    /// Puts `units` back to initial conditions (`spec`, or the pack's own), their age as
    /// the pack's `life.on_reset` says.
    pub fn reset(
        &mut self,
        units: &[usize],
        spec: Option<&InitialSpec>,
    ) -> Result<(), InvalidRequest> {
        self.reset_with_age(units, spec, self.config.life.on_reset)
    }

    /// Like [`Pack::reset`], with `age` for what becomes of the cells' age.
    pub fn reset_with_age(
        &mut self,
        units: &[usize],
        spec: Option<&InitialSpec>,
        age: AgeOnReset,
    ) -> Result<(), InvalidRequest> {
        let n = self.num_units();
        if let Some(&bad) = units.iter().find(|&&u| u >= n) {
            let what = self.unit_name();
            return Err(InvalidRequest(format!(
                "{what} {bad} does not exist; the pack has {n} {what}s"
            )));
        }
        let spec = spec.cloned().unwrap_or_else(|| self.config.initial.clone());
        super::config::validate_initial(&spec, self.len(), n).map_err(InvalidRequest)?;
        let mut covered = vec![false; n];
        self.reset_units(units, &spec, age)?;
        for &u in units {
            covered[u] = true;
        }
        if covered.iter().all(|&c| c) {
            self.interrupted_step = None;
        }
        Ok(())
    }

    /// Why the pack refuses to step, when a step was cancelled part-way: some cells made
    /// that step and others did not, until every unit is reset.
    pub fn interrupted(&self) -> Option<String> {
        self.interrupted_step.map(|step| {
            format!(
                "step {step} of this pack was cancelled part-way (its caller went away or its \
                 deadline passed), so its cells are at two times: reset every cell (ResetCells \
                 with no cells listed) or delete the pack"
            )
        })
    }

    /// What a unit is called in messages.
    fn unit_name(&self) -> &'static str {
        if self.config.strings.is_some() {
            "string"
        } else {
            "cell"
        }
    }

    /// Starts a new episode for each of `units` (see [`AgeOnReset`]).
    fn reset_units(
        &mut self,
        units: &[usize],
        spec: &InitialSpec,
        age: AgeOnReset,
    ) -> Result<(), InvalidRequest> {
        let mut start_soc = Vec::with_capacity(units.len());
        for &u in units {
            let (cfgs, starts) = self.draw_episode(u, spec)?;
            let cells = self.cells_of(u);
            if age == AgeOnReset::Cycle {
                let soc: f64 = starts.iter().map(|s| s.0).sum();
                start_soc.push(soc / starts.len() as f64);
                for (i, cfg) in cells.zip(cfgs) {
                    self.batch.set_ambient_temp_k(i, cfg.ambient_temp_k);
                }
                continue;
            }
            for ((i, cfg), (soc, temp_k)) in cells.zip(cfgs).zip(starts) {
                self.batch
                    .reset(i, soc, temp_k, cfg, age == AgeOnReset::Keep)
                    .map_err(|e| InvalidRequest(format!("cell {i}: {e}")))?;
            }
        }
        if age == AgeOnReset::Cycle {
            self.cycle_units(units, &start_soc);
        }
        for &u in units {
            self.episode_steps[u] = 0;
            self.charge_time_s[u] = 0.0;
            self.finished[u] = (false, false);
            self.was_faulted[u] = false;
            self.rebook(self.cells_of(u));
        }
        Ok(())
    }

    /// Unit `u`'s cells' configurations for a new episode (a new ambient, when the pack
    /// draws one) and their starts (SOC, temperature).
    #[allow(clippy::type_complexity)]
    fn draw_episode(
        &mut self,
        u: usize,
        spec: &InitialSpec,
    ) -> Result<(Vec<CellConfig>, Vec<(f64, f64)>), InvalidRequest> {
        let cells = self.cells_of(u);
        let mut cfgs = self.batch.configs()[cells].to_vec();
        if self.config.ambient_temp_k_range.is_some() {
            let ambient_temp_k = draw_ambient(&self.config, self.draws.draws(u));
            cfgs.iter_mut()
                .for_each(|c| c.ambient_temp_k = ambient_temp_k);
        }
        let starts = draw_starts(&self.config, spec, u, &cfgs, self.draws.draws(u))?;
        Ok((cfgs, starts))
    }

    /// Checks the currents: one per unit, finite, within the limits (clamped within tolerance).
    pub fn checked_currents(&self, charge_current_a: &[f64]) -> Result<Vec<f64>, InvalidRequest> {
        let n = self.num_units();
        if charge_current_a.len() != n {
            return Err(InvalidRequest(format!(
                "charge_current_a: expected {n} currents, one per {}, got {}",
                self.unit_name(),
                charge_current_a.len()
            )));
        }
        let (lo, hi) = (self.config.min_current_a, self.config.max_current_a);
        let tol = CURRENT_TOLERANCE * lo.abs().max(hi.abs()).max(1.0);
        charge_current_a
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                if !c.is_finite() {
                    Err(InvalidRequest(format!(
                        "charge_current_a[{i}] is {c}; currents must be finite"
                    )))
                } else if c < lo - tol || c > hi + tol {
                    Err(InvalidRequest(format!(
                        "charge_current_a[{i}] = {c} A is outside the pack's limits [{lo}, {hi}] A"
                    )))
                } else {
                    Ok(c.clamp(lo, hi))
                }
            })
            .collect()
    }
}
