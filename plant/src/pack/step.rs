//! One control step of a pack: the batch's physics, then each unit's reward, termination
//! and fault, then the auto-reset of finished units.

use super::{InvalidRequest, Pack, StepResult};
use crate::reward;
use crate::string::StringView;
use battery_model::{cancel::NEVER, Cancel};
use std::time::Instant;

impl Pack {
    /// Applies one current per unit (cell, or string: every cell of it) for one control step.
    ///
    /// A unit's reward, termination and fault follow its worst cell (see [`StringView`]).
    /// Units that finished an episode (without auto-reset) are not stepped until they are
    /// reset; they report reward 0 and keep their flags.
    pub fn step(&mut self, charge_current_a: &[f64]) -> Result<StepResult, InvalidRequest> {
        Ok(self
            .step_or_cancel(charge_current_a, &NEVER)?
            .expect("a step nobody can cancel runs to its end"))
    }

    /// Like [`Pack::step`], but stops early once `cancel` is set: then it returns `None` and
    /// the pack refuses to step until every unit is reset (see [`Pack::interrupted`]).
    pub fn step_or_cancel(
        &mut self,
        charge_current_a: &[f64],
        cancel: &Cancel,
    ) -> Result<Option<StepResult>, InvalidRequest> {
        if let Some(why) = self.interrupted() {
            return Err(InvalidRequest(why));
        }
        let mut unit_currents = self.checked_currents(charge_current_a)?;
        let units = self.num_units();
        let active: Vec<bool> = self.finished.iter().map(|&(a, b)| !(a || b)).collect();
        let Some(charged_s) = self.advance_physics(&mut unit_currents, &active, cancel) else {
            self.interrupted_step = Some(self.steps + 1);
            return Ok(None);
        };
        self.steps += 1;
        self.book_age();
        let mut r = StepResult {
            step: self.steps,
            rewards: Vec::with_capacity(units),
            terminated: Vec::with_capacity(units),
            truncated: Vec::with_capacity(units),
            faulted: Vec::with_capacity(units),
            ..StepResult::default()
        };
        for (u, &is_active) in active.iter().enumerate() {
            self.charge_time_s[u] += charged_s[u];
            self.end_unit_step(u, is_active, &mut r);
        }
        let all: Vec<usize> = (0..units).collect();
        r.measurements = self.measurements(&all);
        if self.config.auto_reset {
            self.auto_reset(&active, &mut r)?;
        }
        r.observations = self.observations(&all);
        Ok(Some(r))
    }

    /// Steps the active units' cells (each unit's current on every cell of it, cut first by
    /// the BMS's current limit if the pack has one, then to land on the SOC target if the
    /// pack lands there) and exchanges heat within coupled strings. Returns each unit's
    /// seconds of the step that count toward its charge; `None` when `cancel` stopped it
    /// part-way.
    fn advance_physics(
        &mut self,
        unit_currents: &mut [f64],
        active: &[bool],
        cancel: &Cancel,
    ) -> Option<Vec<f64>> {
        let (units, s) = (self.num_units(), self.config.cells_per_unit());
        let dt = self.config.control_step_s;
        let physics_start = Instant::now();
        if self.config.bms_current_limit && !self.limit_currents(unit_currents, active, cancel) {
            return None;
        }
        let charged_s = self.land_currents(unit_currents, active);
        if s == 1 {
            self.batch
                .step_where(unit_currents, dt, Some(active), cancel);
        } else {
            let currents = per_cell(unit_currents, s);
            self.batch
                .step_where(&currents, dt, Some(&per_cell(active, s)), cancel);
        }
        if cancel.is_cancelled() {
            return None;
        }
        let coupling = self.config.strings.map_or(0.0, |st| st.coupling_w_per_k);
        if coupling > 0.0 {
            for u in (0..units).filter(|&u| active[u]) {
                let cells = self.cells_of(u);
                if self.batch.faults()[cells.clone()]
                    .iter()
                    .all(Option::is_none)
                {
                    self.batch.exchange_heat(cells, coupling, dt);
                }
            }
        }
        self.physics_time = physics_start.elapsed();
        Some(charged_s)
    }

    /// Unit `u`'s reward, termination and fault after the physics (a unit that had
    /// finished reports reward 0 and keeps its flags), appended to `r`.
    fn end_unit_step(&mut self, u: usize, is_active: bool, r: &mut StepResult) {
        let cells = self.cells_of(u);
        let faulted = self.batch.faults()[cells.clone()]
            .iter()
            .any(Option::is_some);
        if !is_active {
            r.rewards.push(0.0);
            r.terminated.push(self.finished[u].0);
            r.truncated.push(self.finished[u].1);
            r.faulted.push(faulted);
            return;
        }
        self.episode_steps[u] += 1;
        let cfg = &self.config;
        let v = StringView::of(&self.batch.outputs()[cells.clone()]);
        let soc = v.soc(self.termination());
        let lost_ah = self.ages().then(|| self.unit_step_loss_ah(u));
        let mut reward = reward::step_reward(cfg, &v, soc, lost_ah);
        if faulted {
            if !self.was_faulted[u] {
                for i in cells {
                    if let Some(f) = &self.batch.faults()[i] {
                        r.faults.push((i, f.to_string()));
                    }
                }
                reward = cfg.reward.fault_reward;
            }
            self.was_faulted[u] = true;
        }
        let terminated = faulted || soc >= cfg.soc_target;
        let truncated = !terminated && self.episode_steps[u] >= cfg.max_steps;
        self.finished[u] = (terminated, truncated);
        r.rewards.push(reward);
        r.terminated.push(terminated);
        r.truncated.push(truncated);
        r.faulted.push(faulted);
    }

    /// Starts a new episode for every unit that finished in this step: their final
    /// observations first, then the reset.
    fn auto_reset(&mut self, active: &[bool], r: &mut StepResult) -> Result<(), InvalidRequest> {
        let done: Vec<usize> = (0..self.num_units())
            .filter(|&u| active[u] && (r.terminated[u] || r.truncated[u]))
            .collect();
        r.final_observations = self.observations(&done);
        let spec = self.config.initial.clone();
        self.reset_units(&done, &spec, self.config.life.on_reset)?;
        r.reset_cells = done;
        Ok(())
    }
}

/// Each unit's value repeated for its `s` cells.
pub(super) fn per_cell<T: Copy>(units: &[T], s: usize) -> Vec<T> {
    units
        .iter()
        .flat_map(|&x| std::iter::repeat(x).take(s))
        .collect()
}
