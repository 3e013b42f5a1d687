//! The time stepper: one cell, or a vector of cells in the lanes of [`Lanes`], over one
//! control step of equal sub-steps.

use super::{CellConstants, Model, Scratch, StateTerms};
use crate::ageing::CellConfig;
use crate::isa::VectorIsa;
use crate::lanes::{Lanes, Real, LANE_COUNT};
use crate::outputs::{Fault, Outputs};
use crate::params::FARADAY_C_MOL as F;

/// Default upper bound on the internal sub-step, s (see the convergence table in README).
pub const DEFAULT_MAX_SUBSTEP_S: f64 = 10.0;

/// One step of [`LANE_COUNT`] cells side by side, one per lane (see [`Model::step_lanes`]).
#[derive(Debug)]
pub struct LaneStep<'a> {
    /// `states[s]` holds state `s` of every cell (structure of arrays).
    pub states: &'a mut [Lanes],
    /// Each cell's configuration.
    pub cfgs: [&'a CellConfig; LANE_COUNT],
    /// Each cell's current, A (positive = charging).
    pub charge_current_a: [f64; LANE_COUNT],
    /// The control step, s.
    pub dt_s: f64,
    /// Working memory ([`Model::lane_scratch`]).
    pub scratch: &'a mut Scratch<Lanes>,
}

/// What a [`LaneStep`] gives: the cells' outputs, and each lane's fault.
pub type LaneOutcome = (Outputs<Lanes>, [Option<Fault>; LANE_COUNT]);

impl Model {
    /// Advances one cell by `dt_s` at a constant `charge_current_a` (positive = charging).
    ///
    /// Splits the step into equal sub-steps of at most the model's maximum. Per sub-step the
    /// particles advance exactly (modal), the electrolyte by TR-BDF2, and the
    /// temperature by an implicit-in-cooling Euler step driven by the heat of the updated
    /// electrochemical state. On a fault the state is left as it was before the step.
    pub fn step(
        &self,
        state: &mut [f64],
        cfg: &CellConfig,
        charge_current_a: f64,
        dt_s: f64,
        scratch: &mut Scratch,
    ) -> Result<Outputs, Fault> {
        let k = self.constants(cfg);
        let mut fault = [None];
        let out = self.advance(state, &k, -charge_current_a, dt_s, scratch, &mut fault);
        match fault {
            [None] => Ok(out),
            [Some(f)] => Err(f),
        }
    }

    /// Advances [`LANE_COUNT`] cells side by side, one per lane, as [`Model::step`] does one.
    ///
    /// Returns each lane's outputs and fault; a faulted lane's state is left as it was
    /// before the step, the others go on. Runs the AVX2 copy where the CPU has it, the baseline
    /// copy elsewhere ([`VectorIsa::best`]); both give the same bits (see [`super::lanes`]).
    pub fn step_lanes(&self, step: LaneStep<'_>) -> LaneOutcome {
        self.step_lanes_on(VectorIsa::best(), step)
    }

    /// [`Model::step_lanes`] on the copy compiled for `isa`, or on the baseline copy where
    /// this CPU lacks `isa` (for tests and benchmarks).
    pub fn step_lanes_on(&self, isa: VectorIsa, step: LaneStep<'_>) -> LaneOutcome {
        #[cfg(target_arch = "x86_64")]
        if isa == VectorIsa::Avx2 && isa.is_supported() {
            // SAFETY: the CPU has AVX2, checked on the line above: all the function assumes.
            return unsafe { self.step_lanes_avx2(step) };
        }
        self.advance_lanes(step)
    }

    /// [`Model::step_lanes`] compiled with AVX2 enabled: every `Lanes` operation inlined into
    /// it becomes two 256-bit instructions.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn step_lanes_avx2(&self, step: LaneStep<'_>) -> LaneOutcome {
        self.advance_lanes(step)
    }

    /// The body of every copy of [`Model::step_lanes`]: inlined, with everything it calls,
    /// so that each copy is compiled for its own instruction set.
    #[inline(always)]
    fn advance_lanes(&self, step: LaneStep<'_>) -> LaneOutcome {
        let k = CellConstants::gather(&step.cfgs.map(|c| self.constants(c)));
        let i_a = -Lanes::from(step.charge_current_a);
        let mut faults = std::array::from_fn(|_| None);
        let out = self.advance(step.states, &k, i_a, step.dt_s, step.scratch, &mut faults);
        (out, faults)
    }

    /// The stepper behind [`Model::step`] and [`Model::step_lanes`]: the same equations in the
    /// same order for one cell or a vector of them. `faults[i]` receives lane `i`'s first
    /// fault; a lane that faults is restored from the step's start.
    #[inline(always)]
    fn advance<R: Real>(
        &self,
        state: &mut [R],
        k: &CellConstants<R>,
        i_a: R,
        dt_s: f64,
        scratch: &mut Scratch<R>,
        faults: &mut [Option<Fault>],
    ) -> Outputs<R> {
        let p = &self.params;
        let substeps = (dt_s / self.max_substep_s).ceil().max(1.0);
        let h = dt_s / substeps;
        let (jn, jp) = self.fluxes(k, i_a);
        let el = &p.electrolyte;
        let t_plus = el.transference_number;
        let area = p.cell.area_m2;
        // (1 - t+) a j per region: the electrode's reaction feeds its electrolyte.
        let source = [
            i_a * (1.0 - t_plus) / (F * area * p.anode.thickness_m),
            R::splat(0.0),
            i_a * -(1.0 - t_plus) / (F * area * p.cathode.thickness_m),
        ];
        let heat_capacity = self.heat_capacity_j_per_k();
        let r_th = p.cell.thermal_resistance_k_w;
        let t_ref = p.cell.reference_temp_k;
        let last = self.temp_index();
        scratch.backup.copy_from_slice(state);
        let mut terms = StateTerms::default();
        let mut k_now = *k;
        for _ in 0..substeps as usize {
            let temp_k = state[last];
            if let Some(d) = &self.degradation {
                k_now = self.with_film_growth(k, d, state);
            }
            let k = &k_now;
            let (dn, dp) = self.solid_diffusivities(k, temp_k, self.bulk_stoichiometries(state));
            {
                let (zn, zp, ce, _) = self.split_mut(state);
                self.anode.advance(zn, dn, jn, h);
                self.cathode.advance(zp, dp, jp, h);
                self.electrolyte.full_profile(ce, &mut scratch.full_ce);
                let d_arr = self.arrhenius(el.diffusivity_activation_j_mol, temp_k);
                for (d, &c) in scratch.diffusivity.iter_mut().zip(&scratch.full_ce) {
                    *d = el.diffusivity.eval(c.max_f64(1e-3), temp_k, t_plus, t_ref) * d_arr;
                }
                self.electrolyte.implicit_step(
                    ce,
                    &mut scratch.diffusivity,
                    source,
                    h,
                    &mut scratch.band,
                );
            }
            terms = self.state_terms(state, scratch);
            let o = self.outputs_at(&terms, &scratch.full_ce, k, i_a, temp_k, (dn, dp));
            state[last] = (temp_k + (o.heat_w + k.ambient_k / r_th) * (h / heat_capacity))
                / (1.0 + h / (heat_capacity * r_th));
            if self.check(state, &o, faults) {
                return self.restore_faulted(state, &scratch.backup, faults, o);
            }
            if let Some(d) = &self.degradation {
                self.take_side_reactions(d, state, k, terms.ce_avg[0], &o, i_a, h);
            }
        }
        let k = &k_now;
        // Re-evaluate at the final temperature: the loop's outputs used the sub-step's start.
        // Only the temperature has moved since, so the state's terms stand.
        let temp_k = state[last];
        let d = self.solid_diffusivities(k, temp_k, terms.theta_bulk);
        let o = self.outputs_at(&terms, &scratch.full_ce, k, i_a, temp_k, d);
        self.check(state, &o, faults);
        self.restore_faulted(state, &scratch.backup, faults, o)
    }

    /// Puts every faulted lane of `state` back to `backup`; passes `out` through.
    #[inline(always)]
    fn restore_faulted<R: Real>(
        &self,
        state: &mut [R],
        backup: &[R],
        faults: &[Option<Fault>],
        out: Outputs<R>,
    ) -> Outputs<R> {
        if faults.iter().all(Option::is_some) {
            state.copy_from_slice(backup);
        } else if faults.iter().any(Option::is_some) {
            for (s, b) in state.iter_mut().zip(backup) {
                let (now, before) = (*s, *b);
                *s = R::from_fn(|i| match faults[i] {
                    Some(_) => before.lane(i),
                    None => now.lane(i),
                });
            }
        }
        out
    }
}
