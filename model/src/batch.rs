//! Many cells of one model stepped together, in parallel across cores.
//!
//! States live in one flat buffer, one contiguous row per cell, so a worker streams through
//! memory; rayon splits the rows into chunks of [`CHUNK`] cells to amortise scheduling.
//! The vector stepper (the default) then moves the chunk's cells [`LANE_COUNT`] at a time:
//! it transposes their rows into one structure of arrays (a few hundred moves, small against
//! a sub-step's work) and steps them in the lanes of one SIMD vector.

use super::ageing::CellConfig;
use super::cancel::Cancel;
use super::coupling::exchange_heat;
use super::isa::VectorIsa;
use super::lanes::{Lanes, Real, LANE_COUNT};
use super::outputs::{Fault, Outputs};
use super::spmet::{LaneStep, Model, Scratch};
use rayon::prelude::*;
use std::ops::Range;
use std::sync::Arc;

/// Cells per rayon task: small enough to balance 2-64 cores, large enough that a task's
/// scheduling cost (about a microsecond) is small against its work.
pub const CHUNK: usize = 16;

/// How a batch steps its cells: all run the same equations (see [`super::lanes`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Stepper {
    /// One cell at a time, with libm's functions.
    Scalar,
    /// [`LANE_COUNT`] cells at a time in the lanes of a SIMD vector (also a batch of one,
    /// so that a cell's numbers do not depend on its batch's size), on the widest
    /// instruction set the CPU has ([`VectorIsa::best`]).
    #[default]
    Vector,
    /// [`Stepper::Vector`] on the copy built for one instruction set (the baseline one
    /// where the CPU lacks it): the same bits, for tests and benchmarks.
    VectorOn(VectorIsa),
}

/// A batch of cells sharing one model; each with its own state, configuration and status.
#[derive(Debug, Clone)]
pub struct Batch {
    model: Arc<Model>,
    stepper: Stepper,
    states: Vec<f64>,
    configs: Vec<CellConfig>,
    outputs: Vec<Outputs>,
    faults: Vec<Option<Fault>>,
    /// Working memory for the steps that run on the calling thread (at most one chunk).
    scratch: WorkerScratch,
    /// Working memory of each chunk of a parallel step, kept between steps (made afresh
    /// for every rayon job, it cost about 7 % of a step's instructions in malloc and free).
    chunk_scratch: Vec<WorkerScratch>,
}

impl Batch {
    /// An empty batch of `model`.
    pub fn new(model: Arc<Model>) -> Self {
        Self {
            scratch: WorkerScratch::new(&model),
            chunk_scratch: Vec::new(),
            model,
            stepper: Stepper::default(),
            states: Vec::new(),
            configs: Vec::new(),
            outputs: Vec::new(),
            faults: Vec::new(),
        }
    }

    /// The same batch stepped by `stepper`.
    pub fn with_stepper(mut self, stepper: Stepper) -> Self {
        self.stepper = stepper;
        self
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
        let (state, outputs) = self.relaxed(soc, temp_k, &cfg, None)?;
        self.states.extend_from_slice(&state);
        self.configs.push(cfg);
        self.outputs.push(outputs);
        self.faults.push(None);
        Ok(self.configs.len() - 1)
    }

    /// A relaxed state at `soc` and `temp_k` and its outputs; refused when it is outside the
    /// model's domain (parameters that give no finite voltage, for one).
    fn relaxed(
        &self,
        soc: f64,
        temp_k: f64,
        cfg: &CellConfig,
        aged: Option<&[f64]>,
    ) -> Result<(Vec<f64>, Outputs), String> {
        let state = match aged {
            None => self.model.initial_state(soc, temp_k, cfg)?,
            Some(aged) => self.model.aged_initial_state(soc, temp_k, cfg, aged)?,
        };
        let mut scratch = self.model.scratch();
        let outputs = self.model.evaluate(&state, cfg, 0.0, &mut scratch);
        match self.model.fault(&state, &outputs) {
            None => Ok((state, outputs)),
            Some(f) => Err(format!(
                "the initial state is outside the model's domain ({f}): check the parameters"
            )),
        }
    }

    /// Puts cell `index` back to a relaxed state at `soc` and `temp_k`, clearing any fault:
    /// a fresh cell, or with `keep_age` the same cell, its side reactions' toll kept (see
    /// [`Model::aged_initial_state`]).
    pub fn reset(
        &mut self,
        index: usize,
        soc: f64,
        temp_k: f64,
        cfg: CellConfig,
        keep_age: bool,
    ) -> Result<(), String> {
        let aged = keep_age.then(|| self.state(index));
        let (state, outputs) = self.relaxed(soc, temp_k, &cfg, aged)?;
        let n = self.model.state_len();
        self.states[index * n..(index + 1) * n].copy_from_slice(&state);
        self.configs[index] = cfg;
        self.outputs[index] = outputs;
        self.faults[index] = None;
        Ok(())
    }

    /// Sets cell `index`'s ambient temperature, K (its state and its age untouched).
    pub fn set_ambient_temp_k(&mut self, index: usize, ambient_temp_k: f64) {
        self.configs[index].ambient_temp_k = ambient_temp_k;
    }

    /// Steps every cell by `dt_s`, cell `i` at `charge_current_a[i]` (positive = charging).
    ///
    /// A faulted cell keeps its last state and outputs until it is reset; the others go on.
    pub fn step(&mut self, charge_current_a: &[f64], dt_s: f64) {
        self.step_where(charge_current_a, dt_s, None, &super::cancel::NEVER);
    }

    /// Like [`Batch::step`], but only cells with `active[i]` move (all when `None`), and
    /// the step stops early once `cancel` is set: then each cell has either made its whole
    /// step or not moved, and the caller must treat the batch as at two times.
    ///
    /// The token is read before each group of [`LANE_COUNT`] cells (one cell on the scalar
    /// stepper): a group's whole control step, every sub-step of it, is at most a few ms.
    pub fn step_where(
        &mut self,
        charge_current_a: &[f64],
        dt_s: f64,
        active: Option<&[bool]>,
        cancel: &Cancel,
    ) {
        assert_eq!(charge_current_a.len(), self.len(), "one current per cell");
        if let Some(a) = active {
            assert_eq!(a.len(), self.len(), "one flag per cell");
        }
        let model = &*self.model;
        // A batch of one cell steps in the lanes too, though seven of eight are spare: a cell's
        // numbers are then the same to the bit in a batch of any size (libm's functions,
        // which the scalar stepper uses, round differently in the last bits).
        let stepper = self.stepper;
        let n = model.state_len();
        if self.len() <= CHUNK {
            // One chunk: handing it to a pool thread and waiting for it costs two cross-thread
            // wake-ups, more than a small pack's whole step.
            let chunk = Chunk {
                states: &mut self.states,
                outs: &mut self.outputs,
                faults: &mut self.faults,
                cfgs: &self.configs,
                currents: charge_current_a,
                active: active.unwrap_or(&[true; CHUNK][..self.configs.len()]),
            };
            chunk.step(stepper, model, &mut self.scratch, dt_s, cancel);
            return;
        }
        let chunks = self.configs.len().div_ceil(CHUNK);
        if self.chunk_scratch.len() < chunks {
            self.chunk_scratch
                .resize_with(chunks, || WorkerScratch::new(model));
        }
        self.states
            .par_chunks_mut(n * CHUNK)
            .zip(self.outputs.par_chunks_mut(CHUNK))
            .zip(self.faults.par_chunks_mut(CHUNK))
            .zip(self.configs.par_chunks(CHUNK))
            .zip(charge_current_a.par_chunks(CHUNK))
            .zip(self.chunk_scratch.par_iter_mut())
            .enumerate()
            .for_each(
                |(k, (((((states, outs), faults), cfgs), currents), scratch))| {
                    let active = match active {
                        Some(a) => &a[k * CHUNK..(k * CHUNK + cfgs.len())],
                        None => &[true; CHUNK][..cfgs.len()],
                    };
                    let chunk = Chunk {
                        states,
                        outs,
                        faults,
                        cfgs,
                        currents,
                        active,
                    };
                    chunk.step(stepper, model, scratch, dt_s, cancel);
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

/// One worker's memory for either stepper.
#[derive(Debug, Clone)]
struct WorkerScratch {
    scalar: Scratch,
    lanes: Scratch<Lanes>,
    /// The states of the cells in the lanes, state by state.
    soa: Vec<Lanes>,
}

impl WorkerScratch {
    fn new(model: &Model) -> Self {
        Self {
            scalar: model.scratch(),
            lanes: model.lane_scratch(),
            soa: vec![Lanes::splat(0.0); model.state_len()],
        }
    }
}

/// The rows of one rayon task: at most [`CHUNK`] cells.
struct Chunk<'a> {
    states: &'a mut [f64],
    outs: &'a mut [Outputs],
    faults: &'a mut [Option<Fault>],
    cfgs: &'a [CellConfig],
    currents: &'a [f64],
    active: &'a [bool],
}

impl Chunk<'_> {
    fn step(
        self,
        stepper: Stepper,
        model: &Model,
        scratch: &mut WorkerScratch,
        dt_s: f64,
        cancel: &Cancel,
    ) {
        match stepper {
            Stepper::Scalar => self.step_scalar(model, &mut scratch.scalar, dt_s, cancel),
            Stepper::Vector => self.step_vector(model, VectorIsa::best(), scratch, dt_s, cancel),
            Stepper::VectorOn(isa) => self.step_vector(model, isa, scratch, dt_s, cancel),
        }
    }

    /// The cells that move this step (healthy and active), and how many there are.
    fn moving(&self) -> ([usize; CHUNK], usize) {
        let mut moving = [0usize; CHUNK];
        let mut count = 0;
        for i in (0..self.cfgs.len()).filter(|&i| self.faults[i].is_none() && self.active[i]) {
            moving[count] = i;
            count += 1;
        }
        (moving, count)
    }

    fn step_scalar(self, model: &Model, scratch: &mut Scratch, dt_s: f64, cancel: &Cancel) {
        let n = model.state_len();
        let (moving, count) = self.moving();
        for &i in &moving[..count] {
            if cancel.is_cancelled() {
                return;
            }
            let state = &mut self.states[i * n..(i + 1) * n];
            match model.step(state, &self.cfgs[i], self.currents[i], dt_s, scratch) {
                Ok(o) => self.outs[i] = o,
                Err(f) => self.faults[i] = Some(f),
            }
        }
    }

    fn step_vector(
        self,
        model: &Model,
        isa: VectorIsa,
        scratch: &mut WorkerScratch,
        dt_s: f64,
        cancel: &Cancel,
    ) {
        let n = model.state_len();
        let (moving, count) = self.moving();
        for group in moving[..count].chunks(LANE_COUNT) {
            if cancel.is_cancelled() {
                return;
            }
            // A short last group repeats its last cell in the spare lanes; they are discarded.
            let cell = |lane: usize| group[lane.min(group.len() - 1)];
            let rows: [&[f64]; LANE_COUNT] =
                std::array::from_fn(|l| &self.states[cell(l) * n..(cell(l) + 1) * n]);
            for (s, v) in scratch.soa.iter_mut().enumerate() {
                *v = Lanes::from(std::array::from_fn(|l| rows[l][s]));
            }
            let step = LaneStep {
                states: &mut scratch.soa,
                cfgs: std::array::from_fn(|l| &self.cfgs[cell(l)]),
                charge_current_a: std::array::from_fn(|l| self.currents[cell(l)]),
                dt_s,
                scratch: &mut scratch.lanes,
            };
            let (out, faults) = model.step_lanes_on(isa, step);
            for (l, (&i, fault)) in group.iter().zip(faults).enumerate() {
                match fault {
                    None => {
                        self.outs[i] = out.lane(l);
                        let row = &mut self.states[i * n..(i + 1) * n];
                        for (x, v) in row.iter_mut().zip(&scratch.soa) {
                            *x = v.lane(l);
                        }
                    }
                    Some(f) => self.faults[i] = Some(f),
                }
            }
        }
    }
}
