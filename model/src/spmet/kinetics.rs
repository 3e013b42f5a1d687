//! Rates: the Arrhenius factor, the solid diffusivities, the pore-wall fluxes and the
//! exchange current density.

use super::{CellConstants, Model};
use crate::correlations::StoichiometryFunction;
use crate::lanes::Real;
use crate::params::{FARADAY_C_MOL as F, GAS_CONSTANT_J_MOL_K as R_GAS};

impl Model {
    #[inline(always)]
    pub(super) fn arrhenius<R: Real>(&self, activation_j_mol: f64, temp_k: R) -> R {
        let inv_ref = 1.0 / self.params.cell.reference_temp_k;
        ((R::splat(inv_ref) - R::splat(1.0) / temp_k) * (activation_j_mol / R_GAS)).exp()
    }

    /// The solid diffusivities (anode, cathode) at `temp_k`, m^2/s; a set that gives them as
    /// functions of stoichiometry has them at the particles' bulk stoichiometries
    /// `theta_bulk`, uniform over the radius.
    #[inline(always)]
    pub(super) fn solid_diffusivities<R: Real>(
        &self,
        k: &CellConstants<R>,
        temp_k: R,
        theta_bulk: [R; 2],
    ) -> (R, R) {
        let p = &self.params;
        let dn_ref = reference_diffusivity(
            &p.anode.diffusivity_of_stoichiometry,
            theta_bulk[0],
            p.anode.diffusivity_ref_m2_s,
        );
        let dp_ref = reference_diffusivity(
            &p.cathode.diffusivity_of_stoichiometry,
            theta_bulk[1],
            self.cathode_diffusivity_ref_m2_s,
        );
        (
            k.d_scale * dn_ref * self.arrhenius(p.anode.diffusivity_activation_j_mol, temp_k),
            k.d_scale * dp_ref * self.arrhenius(p.cathode.diffusivity_activation_j_mol, temp_k),
        )
    }

    /// Pore-wall molar fluxes (anode, cathode), mol/(m^2 s), for the echem current `i_a`.
    #[inline(always)]
    pub(super) fn fluxes<R: Real>(&self, k: &CellConstants<R>, i_a: R) -> (R, R) {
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
    pub(super) fn exchange_current_density<R: Real>(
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
}

/// A solid diffusivity at the reference temperature: `of` at `theta` when the set gives a
/// function of stoichiometry, else `constant`.
#[inline(always)]
fn reference_diffusivity<R: Real>(
    of: &Option<StoichiometryFunction>,
    theta: R,
    constant: f64,
) -> R {
    match of {
        None => R::splat(constant),
        Some(f) => f.at(theta),
    }
}
