//! The side reactions in the stepper: the film they grow, the lithium they take from the
//! anode's particles, and a cell's degradation read from its state.

use super::{CellConstants, Model};
use crate::ageing::CellConfig;
use crate::degradation::{AnodeInterface, DegradationParams, PlatingSite};
use crate::lanes::Real;
use crate::outputs::Outputs;

/// A cell's degradation since it was made, from its state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DegradationState {
    /// Lithium bound in SEI grown since, mol.
    pub sei_lithium_mol: f64,
    /// Plated lithium that can still strip back, mol.
    pub plated_lithium_mol: f64,
    /// Dead lithium, mol.
    pub dead_lithium_mol: f64,
    /// SEI thickness, m.
    pub sei_thickness_m: f64,
    /// The anode film's resistance now, set plus growth, Ohm m^2.
    pub film_resistance_ohm_m2: f64,
}

impl DegradationState {
    /// Cyclable lithium lost to SEI and to plating (plated and dead), mol.
    pub fn lithium_lost_mol(&self) -> f64 {
        self.sei_lithium_mol + self.plated_lithium_mol + self.dead_lithium_mol
    }

    /// Cyclable lithium lost for good, to SEI and to dead lithium, mol: without the plated
    /// lithium that may still strip back.
    pub fn lithium_lost_for_good_mol(&self) -> f64 {
        self.sei_lithium_mol + self.dead_lithium_mol
    }
}

impl Model {
    /// The first of the degradation states in a cell's state (after the temperature).
    fn degradation_index(&self) -> usize {
        self.temp_index() + 1
    }

    /// `k` with the anode film's resistance grown by the SEI that `state` holds.
    #[inline(always)]
    pub(super) fn with_film_growth<R: Real>(
        &self,
        k: &CellConstants<R>,
        d: &DegradationParams,
        state: &[R],
    ) -> CellConstants<R> {
        let sei_li = state[self.degradation_index()];
        CellConstants {
            film_n: k.film_n + d.film_growth_ohm_m2(sei_li, k.a_n),
            ..*k
        }
    }

    /// Runs the side reactions over a sub-step of `h_s` at the interface that `o` reports
    /// (the anode's mean electrolyte concentration `ce_n`): the degradation states grow, and
    /// the anode's particles give up the lithium they take, uniformly (the bulk mode alone;
    /// the side currents are 1e-4 of a 1C current, too small to shape the profile).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn take_side_reactions<R: Real>(
        &self,
        d: &DegradationParams,
        state: &mut [R],
        k: &CellConstants<R>,
        ce_n: R,
        o: &Outputs<R>,
        i_a: R,
        h_s: f64,
    ) {
        let p = &self.params;
        let at = AnodeInterface {
            potential_v: o.anode_surface_potential_v,
            plating_potential_v: match d.plating_site {
                PlatingSite::Separator => o.plating_overpotential_v,
                PlatingSite::ElectrodeAverage => o.anode_surface_potential_v,
            },
            current_a_m2: i_a / (k.a_n * (p.anode.thickness_m * p.cell.area_m2)),
            film_ohm_m2: k.film_n,
            ce_mol_m3: ce_n,
            temp_k: o.temp_k,
            a_n: k.a_n,
        };
        let i = self.degradation_index();
        let now = [state[i], state[i + 1], state[i + 2]];
        let side = d.side_reactions(&at, now, p.cell.reference_temp_k, h_s);
        state[i] += side.sei;
        state[i + 1] += side.plated;
        state[i + 2] += side.dead;
        // mol/m^3 of anode -> of its solid, whose fraction is a R / 3.
        state[0] -= side.taken() * (3.0 / p.anode.particle_radius_m) / k.a_n;
    }

    /// The degradation a cell's `state` holds, or `None` when the set turns no side
    /// reaction on.
    pub fn degradation_state(&self, state: &[f64], cfg: &CellConfig) -> Option<DegradationState> {
        let d = self.degradation.as_ref()?;
        let p = &self.params;
        let a_n = self.constants(cfg).a_n;
        let i = self.degradation_index();
        let volume_m3 = p.anode.thickness_m * p.cell.area_m2;
        Some(DegradationState {
            sei_lithium_mol: state[i] * volume_m3,
            plated_lithium_mol: state[i + 1] * volume_m3,
            dead_lithium_mol: state[i + 2] * volume_m3,
            sei_thickness_m: d.sei_thickness_m(state[i], a_n),
            film_resistance_ohm_m2: p.anode.film_resistance_ohm_m2
                + cfg.ageing.film_resistance_n_ohm_m2
                + d.film_growth_ohm_m2(state[i], a_n),
        })
    }
}
