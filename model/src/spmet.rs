//! The SPMeT cell: state layout, initial conditions, terminal voltage and the time stepper.
//!
//! Sign convention: inside this module the current `i_a` follows the electrochemists'
//! convention of `shared/reference/spmet.md`, **positive = discharge**. Every public
//! function takes `charge_current_a`, **positive = charging**, and converts once, in
//! [`Model::step`] and [`Model::evaluate`].

use super::ageing::{Ageing, CellConfig};
use super::electrolyte::ElectrolyteOperator;
use super::isa::VectorIsa;
use super::lanes::{Lanes, Real, LANE_COUNT};
use super::outputs::{Fault, Outputs};
use super::params::{ParameterSet, FARADAY_C_MOL as F, GAS_CONSTANT_J_MOL_K as R_GAS};
use super::particle::ParticleOperator;

/// Temperatures outside this range fault the cell: the correlations are not meant for them.
pub const TEMP_RANGE_K: (f64, f64) = (200.0, 400.0);

/// Spatial resolution of the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grid {
    /// Radial intervals in an anode particle.
    pub particle_n: usize,
    /// Radial intervals in a cathode particle.
    pub particle_p: usize,
    /// Electrolyte intervals in anode, separator and cathode.
    pub electrolyte: [usize; 3],
}

impl Default for Grid {
    /// The paper's 61-state grid: 20 radial intervals, 10 | 5 | 10 across the cell.
    fn default() -> Self {
        Self {
            particle_n: 20,
            particle_p: 20,
            electrolyte: [10, 5, 10],
        }
    }
}

impl Grid {
    /// Checks the grid can be built, naming the field that cannot.
    pub fn validate(&self) -> Result<(), String> {
        for (name, n) in [
            ("particle_n", self.particle_n),
            ("particle_p", self.particle_p),
        ] {
            if !(4..=200).contains(&n) {
                return Err(format!("grid.{name} must lie in [4, 200], got {n}"));
            }
        }
        if self.electrolyte.iter().any(|n| !(4..=200).contains(n)) {
            return Err(format!(
                "grid.electrolyte intervals must each lie in [4, 200], got {:?}",
                self.electrolyte
            ));
        }
        Ok(())
    }
}

/// Default upper bound on the internal sub-step, s (see the convergence table in README).
pub const DEFAULT_MAX_SUBSTEP_S: f64 = 10.0;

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

/// What a cell's outputs take from its state alone, whatever its temperature. At the end of
/// a step only the temperature moves, so the re-evaluation there reuses them.
#[derive(Debug, Clone, Copy, Default)]
struct StateTerms<R> {
    /// The surface concentrations' modal shares (anode, cathode), mol/m^3.
    surface_of_modes: [R; 2],
    /// Bulk stoichiometries (anode, cathode), -.
    theta_bulk: [R; 2],
    /// Open-circuit voltage at the bulk stoichiometries, V.
    ocv_v: R,
    /// Region-average electrolyte concentrations, mol/m^3.
    ce_avg: [R; 3],
    /// Electrolyte concentrations at the collectors and interfaces, mol/m^3.
    ce_bnd: [R; 4],
    /// ln of the concentration ratios across anode, separator and cathode, and from the
    /// anode's mean to its separator side.
    ln_ratios: [R; 4],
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
            params.electrolyte.bruggeman,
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
        Ok(Self {
            params,
            grid,
            anode,
            cathode,
            electrolyte,
            max_substep_s: DEFAULT_MAX_SUBSTEP_S,
            cathode_diffusivity_ref_m2_s,
            ohmic_divisor_m2,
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

    /// Number of states of one cell (61 on the default grid).
    pub fn state_len(&self) -> usize {
        self.anode.len() + self.cathode.len() + self.electrolyte.len() + 1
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

    /// Anode stoichiometry at a state of charge.
    pub fn theta_n_at_soc(&self, soc: f64) -> f64 {
        let a = &self.params.anode;
        a.stoich_soc0 + soc * (a.stoich_soc1 - a.stoich_soc0)
    }

    /// Uniform cathode stoichiometry that conserves lithium given the anode's.
    fn theta_p_for(&self, theta_n: f64, ageing: &Ageing) -> f64 {
        let p = &self.params;
        let area = p.cell.area_m2;
        let eps_n = p.anode.solid_fraction * (1.0 - ageing.active_material_loss_n);
        let eps_p = p.cathode.solid_fraction * (1.0 - ageing.active_material_loss_p);
        let n_li = p.cell.lithium_inventory_mol * (1.0 - ageing.lithium_inventory_loss);
        let li_n = eps_n * p.anode.thickness_m * area * theta_n * p.anode.max_concentration_mol_m3;
        (n_li - li_n) / (eps_p * p.cathode.thickness_m * area * p.cathode.max_concentration_mol_m3)
    }

    /// Open-circuit voltage of a relaxed cell at a state of charge, V.
    pub fn ocv_at_soc(&self, soc: f64, ageing: &Ageing) -> f64 {
        let th_n = self.theta_n_at_soc(soc);
        let th_p = self.theta_p_for(th_n, ageing);
        self.params.cathode.ocp.potential_v(th_p) - self.params.anode.ocp.potential_v(th_n)
    }

    /// State of charge whose relaxed OCV is `ocv_v`, by bisection over [0, 1].
    pub fn soc_at_ocv(&self, ocv_v: f64, ageing: &Ageing) -> Result<f64, String> {
        let (lo_v, hi_v) = (self.ocv_at_soc(0.0, ageing), self.ocv_at_soc(1.0, ageing));
        if !(ocv_v >= lo_v && ocv_v <= hi_v) {
            return Err(format!(
                "open-circuit voltage {ocv_v} V is outside [{lo_v:.4}, {hi_v:.4}] V"
            ));
        }
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.ocv_at_soc(mid, ageing) < ocv_v {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }

    /// A relaxed cell at `soc` and `temp_k`: uniform particles, uniform electrolyte.
    pub fn initial_state(
        &self,
        soc: f64,
        temp_k: f64,
        cfg: &CellConfig,
    ) -> Result<Vec<f64>, String> {
        if !(soc.is_finite() && (0.0..=1.0).contains(&soc)) {
            return Err(format!("initial SOC must lie in [0, 1], got {soc}"));
        }
        if !(temp_k.is_finite() && temp_k >= TEMP_RANGE_K.0 && temp_k <= TEMP_RANGE_K.1) {
            return Err(format!(
                "initial temperature must lie in [{}, {}] K, got {temp_k}",
                TEMP_RANGE_K.0, TEMP_RANGE_K.1
            ));
        }
        cfg.ageing.validate()?;
        let th_n = self.theta_n_at_soc(soc);
        let th_p = self.theta_p_for(th_n, &cfg.ageing);
        if !(th_p > 0.0 && th_p < 1.0) {
            return Err(format!(
                "lithium inventory puts the cathode stoichiometry at {th_p:.4}, outside (0, 1)"
            ));
        }
        let mut state = vec![0.0; self.state_len()];
        let (zn, zp, ce, t) = self.split_mut(&mut state);
        self.anode
            .uniform(th_n * self.params.anode.max_concentration_mol_m3, zn);
        self.cathode
            .uniform(th_p * self.params.cathode.max_concentration_mol_m3, zp);
        ce.fill(self.params.electrolyte.initial_concentration_mol_m3);
        *t = temp_k;
        Ok(state)
    }

    /// Total lithium in both solids, mol (conserved by the scheme to round-off).
    pub fn solid_lithium_mol(&self, state: &[f64], ageing: &Ageing) -> f64 {
        let p = &self.params;
        let (zn, zp, _, _) = self.split(state);
        let eps_n = p.anode.solid_fraction * (1.0 - ageing.active_material_loss_n);
        let eps_p = p.cathode.solid_fraction * (1.0 - ageing.active_material_loss_p);
        p.cell.area_m2
            * (eps_n * p.anode.thickness_m * self.anode.bulk(zn)
                + eps_p * p.cathode.thickness_m * self.cathode.bulk(zp))
    }

    /// The state as physical quantities: solid nodal concentrations (anode, cathode),
    /// electrolyte interior nodes, temperature; the same length as the state.
    pub fn physical_state(&self, state: &[f64], out: &mut [f64]) {
        let (zn, zp, ce, t) = self.split(state);
        let (nn, np) = (self.anode.len(), self.cathode.len());
        self.anode.nodes(zn, &mut out[..nn]);
        self.cathode.nodes(zp, &mut out[nn..nn + np]);
        out[nn + np..nn + np + ce.len()].copy_from_slice(ce);
        out[nn + np + ce.len()] = t;
    }

    #[inline(always)]
    fn arrhenius<R: Real>(&self, activation_j_mol: f64, temp_k: R) -> R {
        let inv_ref = 1.0 / self.params.cell.reference_temp_k;
        ((R::splat(inv_ref) - R::splat(1.0) / temp_k) * (activation_j_mol / R_GAS)).exp()
    }

    #[inline(always)]
    fn solid_diffusivities<R: Real>(&self, k: &CellConstants<R>, temp_k: R) -> (R, R) {
        let p = &self.params;
        (
            k.d_scale
                * p.anode.diffusivity_ref_m2_s
                * self.arrhenius(p.anode.diffusivity_activation_j_mol, temp_k),
            k.d_scale
                * self.cathode_diffusivity_ref_m2_s
                * self.arrhenius(p.cathode.diffusivity_activation_j_mol, temp_k),
        )
    }

    /// Pore-wall molar fluxes (anode, cathode), mol/(m^2 s), for the echem current `i_a`.
    #[inline(always)]
    fn fluxes<R: Real>(&self, k: &CellConstants<R>, i_a: R) -> (R, R) {
        let p = &self.params;
        let area = p.cell.area_m2;
        (
            i_a / (k.a_n * F * area * p.anode.thickness_m),
            -i_a / (k.a_p * F * area * p.cathode.thickness_m),
        )
    }

    /// Exchange current density of an electrode (rate constant `kref` at the reference
    /// temperature, activation energy `e_act`) at mean electrolyte concentration `ce_avg` and
    /// surface concentration `css` of `cmax`, A/m^2.
    #[inline(always)]
    fn exchange_current_density<R: Real>(
        &self,
        kref: f64,
        e_act: f64,
        ce_avg: R,
        css: R,
        cmax: f64,
        temp_k: R,
    ) -> R {
        let alpha = self.params.cell.charge_transfer_coefficient;
        let x = ce_avg * (R::splat(cmax) - css) * css;
        let pow = if alpha == 0.5 {
            x.sqrt()
        } else {
            x.powf(alpha)
        };
        self.arrhenius(e_act, temp_k) * kref * pow
    }

    /// Outputs of a cell in `state` carrying `charge_current_a` (positive = charging).
    pub fn evaluate(
        &self,
        state: &[f64],
        cfg: &CellConfig,
        charge_current_a: f64,
        scratch: &mut Scratch,
    ) -> Outputs {
        let k = self.constants(cfg);
        self.outputs(state, &k, -charge_current_a, scratch)
    }

    fn outputs<R: Real>(
        &self,
        state: &[R],
        k: &CellConstants<R>,
        i_a: R,
        scratch: &mut Scratch<R>,
    ) -> Outputs<R> {
        let temp_k = state[state.len() - 1];
        let terms = self.state_terms(state, scratch);
        self.outputs_at(&terms, k, i_a, temp_k, self.solid_diffusivities(k, temp_k))
    }

    /// What the outputs take from the state alone, whatever the temperature.
    #[inline(always)]
    fn state_terms<R: Real>(&self, state: &[R], scratch: &mut Scratch<R>) -> StateTerms<R> {
        let p = &self.params;
        let (zn, zp, ce, _) = self.split(state);
        let theta_bulk = [
            self.anode.bulk(zn) / p.anode.max_concentration_mol_m3,
            self.cathode.bulk(zp) / p.cathode.max_concentration_mol_m3,
        ];
        let bnd = self.electrolyte.full_profile(ce, &mut scratch.full_ce);
        let avg = self.electrolyte.region_averages(&scratch.full_ce);
        StateTerms {
            surface_of_modes: [
                self.anode.surface_of_modes(zn),
                self.cathode.surface_of_modes(zp),
            ],
            theta_bulk,
            ocv_v: p.cathode.ocp.potential_v(theta_bulk[1])
                - p.anode.ocp.potential_v(theta_bulk[0]),
            ce_avg: avg,
            ce_bnd: bnd,
            ln_ratios: [
                (bnd[1] / bnd[0]).ln(),
                (bnd[2] / bnd[1]).ln(),
                (bnd[3] / bnd[2]).ln(),
                (bnd[1] / avg[0]).ln(),
            ],
        }
    }

    /// The outputs from a state's [`StateTerms`] at `temp_k`, where the solid diffusivities
    /// are `(dn, dp)` (the caller may have them already).
    #[inline(always)]
    fn outputs_at<R: Real>(
        &self,
        terms: &StateTerms<R>,
        k: &CellConstants<R>,
        i_a: R,
        temp_k: R,
        (dn, dp): (R, R),
    ) -> Outputs<R> {
        let p = &self.params;
        let c = R::splat;
        let area = p.cell.area_m2;
        let el = &p.electrolyte;
        let (ln, ls, lp) = (
            p.anode.thickness_m,
            p.separator.thickness_m,
            p.cathode.thickness_m,
        );
        let (jn, jp) = self.fluxes(k, i_a);
        let (cmax_n, cmax_p) = (
            p.anode.max_concentration_mol_m3,
            p.cathode.max_concentration_mol_m3,
        );
        let css_n = self.anode.surface(terms.surface_of_modes[0], dn, jn);
        let css_p = self.cathode.surface(terms.surface_of_modes[1], dp, jp);
        let (th_ss_n, th_ss_p) = (css_n / cmax_n, css_p / cmax_p);
        let [th_b_n, th_b_p] = terms.theta_bulk;
        let (avg, bnd, lr) = (terms.ce_avg, terms.ce_bnd, terms.ln_ratios);

        let alpha = p.cell.charge_transfer_coefficient;
        let rt_f = temp_k * R_GAS / F;
        let i0_n = self.exchange_current_density(
            p.anode.rate_constant_ref,
            p.anode.rate_activation_j_mol,
            avg[0],
            css_n,
            cmax_n,
            temp_k,
        );
        let i0_p = self.exchange_current_density(
            p.cathode.rate_constant_ref,
            p.cathode.rate_activation_j_mol,
            avg[2],
            css_p,
            cmax_p,
            temp_k,
        );
        let eta_n = rt_f / alpha * (i_a / (k.a_n * 2.0 * area * ln * i0_n)).asinh();
        let eta_p = rt_f / alpha * (-i_a / (k.a_p * 2.0 * area * lp * i0_p)).asinh();

        let t_plus = el.transference_number;
        let t_ref = p.cell.reference_temp_k;
        let kappa_arr = self.arrhenius(el.conductivity_activation_j_mol, temp_k);
        let bf = self.electrolyte.bruggeman_factor;
        // Loops, not array maps: their bodies must inline into the vector stepper's copies.
        let (mut kappa_eff, mut tdf) = ([c(0.0); 3], [c(0.0); 3]);
        for r in 0..3 {
            kappa_eff[r] = el.conductivity.eval(avg[r], temp_k, t_plus, t_ref) * kappa_arr * bf[r];
            tdf[r] = el.thermodynamic_factor.eval(avg[r], temp_k, t_plus, t_ref);
        }
        let r_el =
            c(ln) / (kappa_eff[0] * 2.0) + c(ls) / kappa_eff[1] + c(lp) / (kappa_eff[2] * 2.0);
        let conc_factor = rt_f * 2.0 * (1.0 - t_plus);
        let conc = conc_factor * (tdf[0] * lr[0] + tdf[1] * lr[1] + tdf[2] * lr[2]);

        let u_n_ss = p.anode.ocp.potential_v(th_ss_n);
        let film_drop_n = k.film_n / (k.a_n * ln * area) * i_a;
        let film_drop = film_drop_n + k.film_p / (k.a_p * lp * area) * i_a;
        let voltage = eta_p - eta_n + p.cathode.ocp.potential_v(th_ss_p)
            - u_n_ss
            - film_drop
            - r_el * i_a / self.ohmic_divisor_m2
            + conc;
        let ocv = terms.ocv_v;
        let heat = k.heat_factor * (i_a * (voltage - ocv)).abs();

        // phi_s - phi_e at the anode|separator side. The SPMeT reaction overpotential refers to
        // the anode's mean electrolyte potential; with a uniform reaction the ionic current
        // grows linearly across the anode, so phi_e(L_n) - mean = -I L_n / (3 A kappa_eff,n)
        // plus the diffusion potential between the anode's mean and its separator side.
        let phi_e_rise = -i_a * ln / (kappa_eff[0] * (3.0 * area)) + conc_factor * tdf[0] * lr[3];
        let plating = u_n_ss + eta_n + film_drop_n - phi_e_rise;

        let a = &p.anode;
        Outputs {
            current_a: -i_a,
            voltage_v: voltage,
            temp_k,
            soc: (th_b_n - a.stoich_soc0) / (a.stoich_soc1 - a.stoich_soc0),
            theta_bulk_n: th_b_n,
            theta_bulk_p: th_b_p,
            theta_surf_n: th_ss_n,
            theta_surf_p: th_ss_p,
            ocv_v: ocv,
            eta_n_v: eta_n,
            eta_p_v: eta_p,
            heat_w: heat,
            ce_anode_collector_mol_m3: bnd[0],
            ce_anode_separator_mol_m3: bnd[1],
            ce_separator_cathode_mol_m3: bnd[2],
            ce_cathode_collector_mol_m3: bnd[3],
            plating_overpotential_v: plating,
        }
    }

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
        let last = state.len() - 1;
        scratch.backup.copy_from_slice(state);
        let mut terms = StateTerms::default();
        for _ in 0..substeps as usize {
            let temp_k = state[last];
            let (dn, dp) = self.solid_diffusivities(k, temp_k);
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
            let o = self.outputs_at(&terms, k, i_a, temp_k, (dn, dp));
            state[last] = (temp_k + (o.heat_w + k.ambient_k / r_th) * (h / heat_capacity))
                / (1.0 + h / (heat_capacity * r_th));
            if self.check(state, &o, faults) {
                return self.restore_faulted(state, &scratch.backup, faults, o);
            }
        }
        // Re-evaluate at the final temperature: the loop's outputs used the sub-step's start.
        // Only the temperature has moved since, so the state's terms stand.
        let temp_k = state[last];
        let o = self.outputs_at(&terms, k, i_a, temp_k, self.solid_diffusivities(k, temp_k));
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

    /// Why one cell's `state`, whose outputs are `o`, is outside the model's domain, if it is.
    pub fn fault(&self, state: &[f64], o: &Outputs) -> Option<Fault> {
        let mut fault = [None];
        self.check(state, o, &mut fault);
        let [fault] = fault;
        fault
    }

    /// Records the first fault of each lane that has none yet; true when every lane has one.
    /// `o` are the outputs of `state`'s electrolyte, whose boundary values they carry.
    fn check<R: Real>(&self, state: &[R], o: &Outputs<R>, faults: &mut [Option<Fault>]) -> bool {
        let (_, _, ce, temp_k) = self.split(state);
        let bnd = [
            o.ce_anode_collector_mol_m3,
            o.ce_anode_separator_mol_m3,
            o.ce_separator_cathode_mol_m3,
            o.ce_cathode_collector_mol_m3,
        ];
        let min_ce = ce
            .iter()
            .chain(&bnd)
            .copied()
            .fold(R::splat(f64::INFINITY), R::min);
        for (i, fault) in faults.iter_mut().enumerate() {
            if fault.is_none() {
                *fault = check_cell(o, i, min_ce.lane(i), temp_k.lane(i)).err();
            }
        }
        faults.iter().all(Option::is_some)
    }
}

/// Checks the outputs in lane `lane` of `o`, that cell's lowest electrolyte concentration
/// and its temperature.
fn check_cell<R: Real>(o: &Outputs<R>, lane: usize, min_ce: f64, temp_k: f64) -> Result<(), Fault> {
    for (electrode, which, value) in [
        ("anode", "surface", o.theta_surf_n),
        ("cathode", "surface", o.theta_surf_p),
        ("anode", "bulk", o.theta_bulk_n),
        ("cathode", "bulk", o.theta_bulk_p),
    ] {
        let value = value.lane(lane);
        if !(value > 0.0 && value < 1.0) {
            return Err(Fault::Stoichiometry {
                electrode,
                which,
                value,
            });
        }
    }
    if min_ce.is_nan() || min_ce <= 0.0 {
        return Err(Fault::ElectrolyteDepleted {
            value_mol_m3: min_ce,
        });
    }
    if !(temp_k >= TEMP_RANGE_K.0 && temp_k <= TEMP_RANGE_K.1) {
        return Err(Fault::Temperature {
            temp_k,
            min_k: TEMP_RANGE_K.0,
            max_k: TEMP_RANGE_K.1,
        });
    }
    for (quantity, v) in [
        ("voltage", o.voltage_v),
        ("heat generation", o.heat_w),
        ("anode overpotential", o.eta_n_v),
        ("cathode overpotential", o.eta_p_v),
        ("plating overpotential", o.plating_overpotential_v),
    ] {
        if !v.lane(lane).is_finite() {
            return Err(Fault::NotFinite { quantity });
        }
    }
    Ok(())
}
