//! Many cells of one model stepped together, in parallel across cores.
//!
//! States live in one flat buffer, one contiguous row per cell, so a worker streams through
//! memory; rayon splits the rows into chunks of [`CHUNK`] cells to amortise scheduling.

use super::ageing::CellConfig;
use super::coupling::exchange_heat;
use super::outputs::{Fault, Outputs};
use super::spmet::{Model, Scratch};
use rayon::prelude::*;
use std::ops::Range;
use std::sync::Arc;

/// Cells per rayon task: small enough to balance 2-64 cores, large enough that a task's
/// scheduling cost (about a microsecond) is small against its work.
pub const CHUNK: usize = 16;

/// A batch of cells sharing one model; each with its own state, configuration and status.
#[derive(Debug, Clone)]
pub struct Batch {
    model: Arc<Model>,
    states: Vec<f64>,
    configs: Vec<CellConfig>,
    outputs: Vec<Outputs>,
    faults: Vec<Option<Fault>>,
}

impl Batch {
    /// An empty batch of `model`.
    pub fn new(model: Arc<Model>) -> Self {
        Self {
            model,
            states: Vec::new(),
            configs: Vec::new(),
            outputs: Vec::new(),
            faults: Vec::new(),
        }
    }

    /// The shared model.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.configs.len()
    }

    /// True when the batch holds no cells.
    pub fn is_empty(&self) -> bool {
        self.configs.is_empty()
    }

    /// Adds a relaxed cell at `soc` and `temp_k`; returns its index.
    pub fn push(&mut self, soc: f64, temp_k: f64, cfg: CellConfig) -> Result<usize, String> {
        let state = self.model.initial_state(soc, temp_k, &cfg)?;
        self.states.extend_from_slice(&state);
        self.configs.push(cfg);
        let mut scratch = self.model.scratch();
        self.outputs
            .push(self.model.evaluate(&state, &cfg, 0.0, &mut scratch));
        self.faults.push(None);
        Ok(self.configs.len() - 1)
    }

    /// Puts cell `index` back to a relaxed state at `soc` and `temp_k`, clearing any fault.
    pub fn reset(
        &mut self,
        index: usize,
        soc: f64,
        temp_k: f64,
        cfg: CellConfig,
    ) -> Result<(), String> {
        let state = self.model.initial_state(soc, temp_k, &cfg)?;
        let n = self.model.state_len();
        self.states[index * n..(index + 1) * n].copy_from_slice(&state);
        self.configs[index] = cfg;
        let mut scratch = self.model.scratch();
        self.outputs[index] = self.model.evaluate(&state, &cfg, 0.0, &mut scratch);
        self.faults[index] = None;
        Ok(())
    }

    /// Steps every cell by `dt_s`, cell `i` at `charge_current_a[i]` (positive = charging).
    ///
    /// A faulted cell keeps its last state and outputs until it is reset; the others go on.
    pub fn step(&mut self, charge_current_a: &[f64], dt_s: f64) {
        self.step_where(charge_current_a, dt_s, None);
    }

    /// Like [`Batch::step`], but only cells with `active[i]` move (all when `None`).
    pub fn step_where(&mut self, charge_current_a: &[f64], dt_s: f64, active: Option<&[bool]>) {
        assert_eq!(charge_current_a.len(), self.len(), "one current per cell");
        if let Some(a) = active {
            assert_eq!(a.len(), self.len(), "one flag per cell");
        }
        let model = &*self.model;
        if self.len() <= CHUNK {
            // One chunk: rayon would hand it to a pool thread and block this one until it
            // is done, a cross-thread hand-off that costs about 1 us of a 1-cell 1 s step
            // of 2.5 us (more when the pool's threads have gone to sleep).
            let all = [true; CHUNK];
            step_chunk(
                model,
                &mut model.scratch(),
                &mut self.states,
                &mut self.outputs,
                &mut self.faults,
                &self.configs,
                charge_current_a,
                active.unwrap_or(&all[..self.configs.len()]),
                dt_s,
            );
            return;
        }
        let n = model.state_len();
        self.states
            .par_chunks_mut(n * CHUNK)
            .zip(self.outputs.par_chunks_mut(CHUNK))
            .zip(self.faults.par_chunks_mut(CHUNK))
            .zip(self.configs.par_chunks(CHUNK))
            .zip(charge_current_a.par_chunks(CHUNK))
            .enumerate()
            .for_each_init(
                || model.scratch(),
                |scratch, (k, ((((states, outs), faults), cfgs), currents))| {
                    let active = match active {
                        Some(a) => &a[k * CHUNK..(k * CHUNK + cfgs.len())],
                        None => &[true; CHUNK][..cfgs.len()],
                    };
                    step_chunk(
                        model, scratch, states, outs, faults, cfgs, currents, active, dt_s,
                    );
                },
            );
    }

    /// Conducts heat between neighbouring cells `cells` over `dt_s` (see
    /// [`super::coupling::exchange_heat`]) and re-evaluates their outputs at the new
    /// temperatures and the currents they carry.
    pub fn exchange_heat(&mut self, cells: Range<usize>, conductance_w_per_k: f64, dt_s: f64) {
        let model = &*self.model;
        let n = model.state_len();
        let mut temps: Vec<f64> = cells.clone().map(|i| self.states[i * n + n - 1]).collect();
        exchange_heat(
            &mut temps,
            conductance_w_per_k,
            model.heat_capacity_j_per_k(),
            dt_s,
        );
        let mut scratch = model.scratch();
        for (i, t) in cells.zip(temps) {
            let state = &mut self.states[i * n..(i + 1) * n];
            state[n - 1] = t;
            let current = self.outputs[i].current_a;
            self.outputs[i] = model.evaluate(state, &self.configs[i], current, &mut scratch);
        }
    }

    /// Latest outputs of every cell.
    pub fn outputs(&self) -> &[Outputs] {
        &self.outputs
    }

    /// Fault status of every cell (`None` = healthy).
    pub fn faults(&self) -> &[Option<Fault>] {
        &self.faults
    }

    /// Configuration of every cell.
    pub fn configs(&self) -> &[CellConfig] {
        &self.configs
    }

    /// The raw state row of cell `index` (modal particle coordinates; see `Model`).
    pub fn state(&self, index: usize) -> &[f64] {
        let n = self.model.state_len();
        &self.states[index * n..(index + 1) * n]
    }
}

#[allow(clippy::too_many_arguments)]
fn step_chunk(
    model: &Model,
    scratch: &mut Scratch,
    states: &mut [f64],
    outs: &mut [Outputs],
    faults: &mut [Option<Fault>],
    cfgs: &[CellConfig],
    currents: &[f64],
    active: &[bool],
    dt_s: f64,
) {
    let n = model.state_len();
    for (i, state) in states.chunks_exact_mut(n).enumerate() {
        if faults[i].is_some() || !active[i] {
            continue;
        }
        match model.step(state, &cfgs[i], currents[i], dt_s, scratch) {
            Ok(o) => outs[i] = o,
            Err(f) => faults[i] = Some(f),
        }
    }
}
