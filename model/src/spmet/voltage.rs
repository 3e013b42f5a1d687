//! The outputs of a cell in a state: surface stoichiometries, overpotentials, the terminal
//! voltage, heat generation and the plating overpotential.

use super::{CellConstants, Model, Scratch, StateTerms};
use crate::ageing::CellConfig;
use crate::forms::{
    ElectrolytePotentialForm, HeatForm, ReactionOverpotentialForm, TransportConcentration,
};
use crate::lanes::Real;
use crate::outputs::Outputs;
use crate::params::{FARADAY_C_MOL as F, GAS_CONSTANT_J_MOL_K as R_GAS};

impl Model {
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

    pub(super) fn outputs<R: Real>(
        &self,
        state: &[R],
        k: &CellConstants<R>,
        i_a: R,
        scratch: &mut Scratch<R>,
    ) -> Outputs<R> {
        let temp_k = state[self.temp_index()];
        let terms = self.state_terms(state, scratch);
        let d = self.solid_diffusivities(k, temp_k, terms.theta_bulk);
        self.outputs_at(&terms, &scratch.full_ce, k, i_a, temp_k, d)
    }

    /// What the outputs take from the state alone, whatever the temperature.
    #[inline(always)]
    pub(super) fn state_terms<R: Real>(
        &self,
        state: &[R],
        scratch: &mut Scratch<R>,
    ) -> StateTerms<R> {
        let p = &self.params;
        let (zn, zp, ce, _) = self.split(state);
        let theta_bulk = [
            self.anode.bulk(zn) / p.anode.max_concentration_mol_m3,
            self.cathode.bulk(zp) / p.cathode.max_concentration_mol_m3,
        ];
        let bnd = self.electrolyte.full_profile(ce, &mut scratch.full_ce);
        let avg = self.electrolyte.region_averages(&scratch.full_ce);
        let ln_to_electrode_means = match p.model_form.electrolyte_potential {
            ElectrolytePotentialForm::Collectors => [R::splat(0.0); 2],
            ElectrolytePotentialForm::ElectrodeAverages => {
                let full = &scratch.full_ce;
                let mean_ln = |r| self.electrolyte.region_average_of(full, r, |c: R| c.ln());
                [bnd[1].ln() - mean_ln(0), mean_ln(2) - bnd[2].ln()]
            }
        };
        StateTerms {
            ln_to_electrode_means,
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

    /// The outputs from a state's [`StateTerms`] and its electrolyte profile `full_ce` (every
    /// node) at `temp_k`, where the solid diffusivities are `(dn, dp)` (the caller may have
    /// them already). Each term takes the set's [`crate::forms::ModelForm`].
    #[inline(always)]
    pub(super) fn outputs_at<R: Real>(
        &self,
        terms: &StateTerms<R>,
        full_ce: &[R],
        k: &CellConstants<R>,
        i_a: R,
        temp_k: R,
        (dn, dp): (R, R),
    ) -> Outputs<R> {
        let p = &self.params;
        let area = p.cell.area_m2;
        let (ln, lp) = (p.anode.thickness_m, p.cathode.thickness_m);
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

        let form = p.model_form;
        let (eta_n, eta_p) =
            self.reaction_overpotentials(full_ce, k, i_a, temp_k, [css_n, css_p], avg);
        let t_ref = p.cell.reference_temp_k;
        let Electrolyte {
            kappa_eff,
            tdf,
            r_el,
            conc,
            conc_factor,
        } = self.electrolyte_terms(terms, temp_k);

        let u_n_ss = p.anode.ocp_v(th_ss_n, temp_k, t_ref);
        let u_p_ss = p.cathode.ocp_v(th_ss_p, temp_k, t_ref);
        let film_drop_n = k.film_n / (k.a_n * ln * area) * i_a;
        let film_drop = film_drop_n + k.film_p / (k.a_p * lp * area) * i_a;
        let mut voltage =
            eta_p - eta_n + u_p_ss - u_n_ss - film_drop - r_el * i_a / self.ohmic_divisor_m2 + conc;
        // Only where the set has them, so that the paper's voltage keeps its bits.
        if self.solid_resistance_ohm_m2 > 0.0 {
            voltage -= i_a * (self.solid_resistance_ohm_m2 / area);
        }
        if p.cell.contact_resistance_ohm > 0.0 {
            voltage -= i_a * p.cell.contact_resistance_ohm;
        }
        let ocv = terms.ocv_v + self.entropic_ocv_shift(th_b_n, th_b_p, temp_k);
        let heat = match form.heat {
            HeatForm::Paper => k.heat_factor * (i_a * (voltage - ocv)).abs(),
            HeatForm::PybammLumped => {
                let reversible = self.entropic_ocv_slope(th_ss_n, th_ss_p) * temp_k;
                // PyBaMM's reaction heat takes the overpotential less the film's drop, so
                // the films' I^2 R is no heat there (see HeatForm::PybammLumped).
                let films = i_a * film_drop;
                k.heat_factor * (i_a * (u_p_ss - u_n_ss - voltage) - i_a * reversible - films)
            }
        };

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
            anode_surface_potential_v: u_n_ss + eta_n + film_drop_n,
        }
    }

    /// Each electrode's reaction overpotential (V) at the surface concentrations `css` and
    /// the region averages `avg` of the electrolyte, in the set's form.
    #[inline(always)]
    fn reaction_overpotentials<R: Real>(
        &self,
        full_ce: &[R],
        k: &CellConstants<R>,
        i_a: R,
        temp_k: R,
        [css_n, css_p]: [R; 2],
        avg: [R; 3],
    ) -> (R, R) {
        let p = &self.params;
        let area = p.cell.area_m2;
        let (ln, lp) = (p.anode.thickness_m, p.cathode.thickness_m);
        let (cmax_n, cmax_p) = (
            p.anode.max_concentration_mol_m3,
            p.cathode.max_concentration_mol_m3,
        );
        let alpha = p.cell.charge_transfer_coefficient;
        let rt_f = temp_k * R_GAS / F;
        match self.params.model_form.reaction_overpotential {
            ReactionOverpotentialForm::RegionAverage => {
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
                (
                    rt_f / alpha * (i_a / (k.a_n * 2.0 * area * ln * i0_n)).asinh(),
                    rt_f / alpha * (-i_a / (k.a_p * 2.0 * area * lp * i0_p)).asinh(),
                )
            }
            ReactionOverpotentialForm::NodeAverage => (
                self.node_average_overpotential(
                    full_ce,
                    0,
                    i_a / (k.a_n * 2.0 * area * ln),
                    css_n,
                    temp_k,
                ),
                self.node_average_overpotential(
                    full_ce,
                    2,
                    -i_a / (k.a_p * 2.0 * area * lp),
                    css_p,
                    temp_k,
                ),
            ),
        }
    }

    /// The electrolyte's effective conductivities, thermodynamic factors, ohmic resistance
    /// (times area) and concentration overpotential, in the set's form.
    #[inline(always)]
    fn electrolyte_terms<R: Real>(&self, terms: &StateTerms<R>, temp_k: R) -> Electrolyte<R> {
        let p = &self.params;
        let c = R::splat;
        let el = &p.electrolyte;
        let form = p.model_form;
        let (ln, ls, lp) = (
            p.anode.thickness_m,
            p.separator.thickness_m,
            p.cathode.thickness_m,
        );
        let (avg, lr) = (terms.ce_avg, terms.ln_ratios);
        let rt_f = temp_k * R_GAS / F;
        let t_plus = el.transference_number;
        let t_ref = p.cell.reference_temp_k;
        let kappa_arr = self.arrhenius(el.conductivity_activation_j_mol, temp_k);
        let bf = self.electrolyte.bruggeman_factor;
        // Loops, not array maps: their bodies must inline into the vector stepper's copies.
        let (mut kappa_eff, mut tdf) = ([c(0.0); 3], [c(0.0); 3]);
        for r in 0..3 {
            let at = match form.transport_concentration {
                TransportConcentration::RegionAverages => avg[r],
                TransportConcentration::PybammInitial => c(self.transport_ce_mol_m3),
            };
            kappa_eff[r] = el.conductivity.eval(at, temp_k, t_plus, t_ref) * kappa_arr * bf[r];
            tdf[r] = el.thermodynamic_factor.eval(at, temp_k, t_plus, t_ref);
        }
        let conc_factor = rt_f * 2.0 * (1.0 - t_plus);
        let (r_el, conc) = match form.electrolyte_potential {
            ElectrolytePotentialForm::Collectors => (
                c(ln) / (kappa_eff[0] * 2.0) + c(ls) / kappa_eff[1] + c(lp) / (kappa_eff[2] * 2.0),
                conc_factor * (tdf[0] * lr[0] + tdf[1] * lr[1] + tdf[2] * lr[2]),
            ),
            ElectrolytePotentialForm::ElectrodeAverages => {
                let [to_sep, from_sep] = terms.ln_to_electrode_means;
                (
                    c(ln) / (kappa_eff[0] * 3.0)
                        + c(ls) / kappa_eff[1]
                        + c(lp) / (kappa_eff[2] * 3.0),
                    conc_factor * (tdf[0] * to_sep + tdf[1] * lr[1] + tdf[2] * from_sep),
                )
            }
        };

        Electrolyte {
            kappa_eff,
            tdf,
            r_el,
            conc,
            conc_factor,
        }
    }

    /// An electrode's reaction overpotential as PyBaMM's SPMe has it: the trapezoidal average
    /// over region `r`'s electrolyte nodes of (RT / alpha F) asinh(`x` / i0), with i0 at each
    /// node's concentration and the particle's surface concentration `css`, V. `x` is the
    /// current density over twice the reacting area, A/m^2.
    #[inline(always)]
    fn node_average_overpotential<R: Real>(
        &self,
        full_ce: &[R],
        r: usize,
        x: R,
        css: R,
        temp_k: R,
    ) -> R {
        let p = &self.params;
        let e = if r == 0 { &p.anode } else { &p.cathode };
        let cmax = e.max_concentration_mol_m3;
        let alpha = p.cell.charge_transfer_coefficient;
        let rate = self.arrhenius(e.rate_activation_j_mol, temp_k) * e.rate_constant_ref;
        let surface = (R::splat(cmax) - css) * css;
        let mean = self.electrolyte.region_average_of(full_ce, r, |ce: R| {
            let product = ce.max_f64(0.0) * surface;
            let pow = if alpha == 0.5 {
                product.sqrt()
            } else {
                product.powf(alpha)
            };
            (x / (rate * pow)).asinh()
        });
        temp_k * (R_GAS / F) / alpha * mean
    }

    /// How far the entropic terms move the OCV at bulk stoichiometries `th_n`, `th_p` away
    /// from its reference-temperature value, V (0 for a set without them).
    #[inline(always)]
    fn entropic_ocv_shift<R: Real>(&self, th_n: R, th_p: R, temp_k: R) -> R {
        let p = &self.params;
        if p.anode.entropic_coefficient_v_k.is_none()
            && p.cathode.entropic_coefficient_v_k.is_none()
        {
            return R::splat(0.0);
        }
        (temp_k - p.cell.reference_temp_k) * self.entropic_ocv_slope(th_n, th_p)
    }

    /// dOCV/dT = dU_p/dT - dU_n/dT at stoichiometries `th_n`, `th_p`, V/K.
    #[inline(always)]
    fn entropic_ocv_slope<R: Real>(&self, th_n: R, th_p: R) -> R {
        let p = &self.params;
        let slope = |e: &crate::params::ElectrodeParams, th: R| match &e.entropic_coefficient_v_k {
            None => R::splat(0.0),
            Some(f) => f.at(th),
        };
        slope(&p.cathode, th_p) - slope(&p.anode, th_n)
    }
}

/// The electrolyte's terms of the voltage (see `Model::electrolyte_terms`).
struct Electrolyte<R> {
    /// Effective conductivity of each region, S/m.
    kappa_eff: [R; 3],
    /// Thermodynamic factor of each region.
    tdf: [R; 3],
    /// Ohmic resistance times area, Ohm m^2.
    r_el: R,
    /// Concentration overpotential, V.
    conc: R,
    /// 2 RT/F (1 - t+), V.
    conc_factor: R,
}
