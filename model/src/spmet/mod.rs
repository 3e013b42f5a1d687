//! The SPMeT cell: a parameter set on a grid, its constants and working memory. Its
//! equations live in the files below, each named for what it holds.
//!
//! Sign convention: inside this module the current `i_a` follows the electrochemists'
//! convention of `shared/reference/spmet.md`, **positive = discharge**. Every public
//! function takes `charge_current_a`, **positive = charging**, and converts once, in
//! [`Model::step`] and [`Model::evaluate`].

mod capacity;
mod faults;
mod grid;
mod kinetics;
mod side_reactions;
mod state;
mod stepper;
mod voltage;

pub use capacity::{CapacityWindow, OcvCapacity};
pub use faults::TEMP_RANGE_K;
pub use grid::Grid;
pub use side_reactions::DegradationState;
pub use stepper::{LaneOutcome, LaneStep, DEFAULT_MAX_SUBSTEP_S};

use super::ageing::CellConfig;
use super::degradation::{DegradationParams, DEGRADATION_STATES};
use super::electrolyte::ElectrolyteOperator;
use super::lanes::{Lanes, Real};
use super::params::ParameterSet;
use super::particle::ParticleOperator;

/// Reusable working memory for stepping one cell (`f64`) or one vector of cells ([`Lanes`]).
#[derive(Debug, Clone)]
pub struct Scratch<R = f64> {
    full_ce: Vec<R>,
    diffusivity: Vec<R>,
    band: Vec<R>,
    backup: Vec<R>,
}

/// Constants of a cell (of one cell per lane) that follow from its parameter set and ageing.
#[derive(Debug, Clone, Copy)]
struct CellConstants<R = f64> {
    a_n: R,
    a_p: R,
    film_n: R,
    film_p: R,
    d_scale: R,
    heat_factor: R,
    ambient_k: R,
}

impl<R: Real> CellConstants<R> {
    /// Lane `i` takes the constants of `cells[i]`.
    fn gather(cells: &[CellConstants]) -> Self {
        let lanes = |f: fn(&CellConstants) -> f64| R::from_fn(|i| f(&cells[i]));
        Self {
            a_n: lanes(|k| k.a_n),
            a_p: lanes(|k| k.a_p),
            film_n: lanes(|k| k.film_n),
            film_p: lanes(|k| k.film_p),
            d_scale: lanes(|k| k.d_scale),
            heat_factor: lanes(|k| k.heat_factor),
            ambient_k: lanes(|k| k.ambient_k),
        }
    }
}

/// What a cell's outputs take from its state alone, whatever its temperature. At the end of
/// a step only the temperature moves, so the re-evaluation there reuses them.
#[derive(Debug, Clone, Copy, Default)]
struct StateTerms<R> {
    /// The surface concentrations' modal shares (anode, cathode), mol/m^3.
    surface_of_modes: [R; 2],
    /// Bulk stoichiometries (anode, cathode), -.
    theta_bulk: [R; 2],
    /// Open-circuit voltage at the bulk stoichiometries and the reference temperature, V.
    ocv_v: R,
    /// Region-average electrolyte concentrations, mol/m^3.
    ce_avg: [R; 3],
    /// Electrolyte concentrations at the collectors and interfaces, mol/m^3.
    ce_bnd: [R; 4],
    /// ln of the concentration ratios across anode, separator and cathode, and from the
    /// anode's mean to its separator side.
    ln_ratios: [R; 4],
    /// With the electrode-average electrolyte form: ln c from the anode's average of ln c to
    /// its separator side, and from the cathode's separator side to its average of ln c.
    ln_to_electrode_means: [R; 2],
}

/// An SPMeT model: a parameter set on a grid. Immutable; shared by every cell of a batch.
#[derive(Debug, Clone)]
pub struct Model {
    params: ParameterSet,
    grid: Grid,
    anode: ParticleOperator,
    cathode: ParticleOperator,
    electrolyte: ElectrolyteOperator,
    max_substep_s: f64,
    /// The cathode's reference solid diffusivity as the model uses it, m^2/s: its own, or
    /// the anode's under `ReferenceCodeDefects::cathode_uses_anode_diffusivity`.
    cathode_diffusivity_ref_m2_s: f64,
    /// The electrolyte ohmic term is `-R_el I / ohmic_divisor_m2`: the plate area, or
    /// -1 m^2 for the copied code's `+R_el I`. Resolved once here so that the voltage costs
    /// the same whether or not the defect is on, and is bit for bit unchanged when it is off.
    ohmic_divisor_m2: f64,
    /// The concentration at which the `pybamm-initial` transport form evaluates the
    /// electrolyte's conductivity and thermodynamic factor, mol/m^3.
    transport_ce_mol_m3: f64,
    /// The solid phases' ohmic resistance per plate area, Ohm m^2: L / (3 sigma_eff) of each
    /// electrode that has a conductivity (0 when neither has).
    solid_resistance_ohm_m2: f64,
    /// The side reactions, when the set turns any on: then each cell carries
    /// [`DEGRADATION_STATES`] more states after its temperature.
    degradation: Option<DegradationParams>,
}

impl Model {
    /// Builds the model of `params` on `grid`.
    pub fn new(params: ParameterSet, grid: Grid) -> Result<Self, String> {
        grid.validate()?;
        let anode = ParticleOperator::new(params.anode.particle_radius_m, grid.particle_n);
        let cathode = ParticleOperator::new(params.cathode.particle_radius_m, grid.particle_p);
        let electrolyte = ElectrolyteOperator::new(
            grid.electrolyte,
            [
                params.anode.thickness_m,
                params.separator.thickness_m,
                params.cathode.thickness_m,
            ],
            [
                params.anode.electrolyte_fraction,
                params.separator.electrolyte_fraction,
                params.cathode.electrolyte_fraction,
            ],
            params.bruggeman_exponents(),
        );
        let defects = params.reference_code_defects;
        let cathode_diffusivity_ref_m2_s = if defects.cathode_uses_anode_diffusivity {
            params.anode.diffusivity_ref_m2_s
        } else {
            params.cathode.diffusivity_ref_m2_s
        };
        let ohmic_divisor_m2 = if defects.ohmic_drop_as_plus_r_el_i {
            -1.0
        } else {
            params.cell.area_m2
        };
        let transport_ce_mol_m3 = pybamm_transport_concentration(&params);
        let solid_resistance_ohm_m2 = [&params.anode, &params.cathode]
            .iter()
            .filter_map(|e| {
                e.effective_solid_conductivity_s_m()
                    .map(|sigma| e.thickness_m / (3.0 * sigma))
            })
            .sum();
        let degradation = params.degradation.is_on().then_some(params.degradation);
        Ok(Self {
            degradation,
            params,
            grid,
            anode,
            cathode,
            electrolyte,
            max_substep_s: DEFAULT_MAX_SUBSTEP_S,
            cathode_diffusivity_ref_m2_s,
            ohmic_divisor_m2,
            transport_ce_mol_m3,
            solid_resistance_ohm_m2,
        })
    }

    /// The paper's cell on the default 61-state grid.
    pub fn nmc_pouch() -> Self {
        Self::new(ParameterSet::nmc_pouch(), Grid::default()).expect("default grid is valid")
    }

    /// Sets the largest internal sub-step, s.
    pub fn with_max_substep_s(mut self, max_substep_s: f64) -> Self {
        assert!(max_substep_s > 0.0 && max_substep_s.is_finite());
        self.max_substep_s = max_substep_s;
        self
    }

    /// The parameter set.
    pub fn params(&self) -> &ParameterSet {
        &self.params
    }

    /// The grid.
    pub fn grid(&self) -> Grid {
        self.grid
    }

    /// Number of states of one cell (61 on the default grid, 3 more with degradation on).
    pub fn state_len(&self) -> usize {
        let ageing = if self.degradation.is_some() {
            DEGRADATION_STATES
        } else {
            0
        };
        self.temp_index() + 1 + ageing
    }

    /// Where a state holds the cell's temperature: after the particles and the electrolyte.
    pub fn temp_index(&self) -> usize {
        self.anode.len() + self.cathode.len() + self.electrolyte.len()
    }

    /// The current this parameter set calls 1C, A.
    pub fn one_c_a(&self) -> f64 {
        self.params.cell.one_c_current_a
    }

    /// Heat capacity of one cell, J/K.
    pub fn heat_capacity_j_per_k(&self) -> f64 {
        self.params.cell.mass_kg * self.params.cell.heat_capacity_j_kg_k
    }

    /// Working memory for [`Model::step`].
    pub fn scratch(&self) -> Scratch {
        self.scratch_of()
    }

    /// Working memory for [`Model::step_lanes`].
    pub fn lane_scratch(&self) -> Scratch<Lanes> {
        self.scratch_of()
    }

    fn scratch_of<R: Real>(&self) -> Scratch<R> {
        let full = self.electrolyte.full_len();
        let zero = R::splat(0.0);
        Scratch {
            full_ce: vec![zero; full],
            diffusivity: vec![zero; full],
            band: vec![zero; self.electrolyte.len() * 7],
            backup: vec![zero; self.state_len()],
        }
    }

    #[inline(always)]
    fn split<'a, R: Real>(&self, s: &'a [R]) -> (&'a [R], &'a [R], &'a [R], R) {
        let (zn, rest) = s.split_at(self.anode.len());
        let (zp, rest) = rest.split_at(self.cathode.len());
        let (ce, t) = rest.split_at(self.electrolyte.len());
        (zn, zp, ce, t[0])
    }

    #[inline(always)]
    fn split_mut<'a, R: Real>(
        &self,
        s: &'a mut [R],
    ) -> (&'a mut [R], &'a mut [R], &'a mut [R], &'a mut R) {
        let (zn, rest) = s.split_at_mut(self.anode.len());
        let (zp, rest) = rest.split_at_mut(self.cathode.len());
        let (ce, t) = rest.split_at_mut(self.electrolyte.len());
        (zn, zp, ce, &mut t[0])
    }

    fn constants(&self, cfg: &CellConfig) -> CellConstants {
        let p = &self.params;
        let ag = &cfg.ageing;
        CellConstants {
            a_n: p.anode.specific_area_1_m() * (1.0 - ag.active_material_loss_n),
            a_p: p.cathode.specific_area_1_m() * (1.0 - ag.active_material_loss_p),
            film_n: p.anode.film_resistance_ohm_m2 + ag.film_resistance_n_ohm_m2,
            film_p: p.cathode.film_resistance_ohm_m2 + ag.film_resistance_p_ohm_m2,
            d_scale: ag.diffusivity_scale,
            heat_factor: ag.heat_generation_factor,
            ambient_k: cfg.ambient_temp_k,
        }
    }
}

/// `c_e0 avg(1/eps) avg(eps)` over the cell's thickness: where PyBaMM 26's SPMe evaluates
/// the electrolyte's conductivity and thermodynamic factor (see
/// [`crate::forms::TransportConcentration::PybammInitial`]).
fn pybamm_transport_concentration(p: &ParameterSet) -> f64 {
    let regions = [
        (p.anode.thickness_m, p.anode.electrolyte_fraction),
        (p.separator.thickness_m, p.separator.electrolyte_fraction),
        (p.cathode.thickness_m, p.cathode.electrolyte_fraction),
    ];
    let length: f64 = regions.iter().map(|r| r.0).sum();
    let mean_inverse: f64 = regions.iter().map(|(l, e)| l / e).sum::<f64>() / length;
    let mean: f64 = regions.iter().map(|(l, e)| l * e).sum::<f64>() / length;
    p.electrolyte.initial_concentration_mol_m3 * mean_inverse * mean
}
