//! Side reactions that age the anode as the cell is used: SEI growth and lithium plating in
//! the forms of PyBaMM 26's SPMe (x-averaged), with O'Kane et al. 2022's values as defaults.
//!
//! Each law gives a current density on the particle surface, A/m^2, negative (cathodic) when
//! it consumes lithium, in the echem sign of `spmet` (positive = delithiation). The lithium it
//! takes leaves the anode's particles; nothing else enters the cyclable inventory, so
//! lithium in particles + SEI + plated + dead is constant (`tests/degradation.rs`).

use crate::constants::{FARADAY_C_MOL as F, GAS_CONSTANT_J_MOL_K as R_GAS};
use crate::lanes::Real;
use serde::Deserialize;

/// How the SEI grows.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SeiLaw {
    /// No SEI growth.
    #[default]
    None,
    /// Tafel kinetics of the solvent reduction: j = -j0 exp(-alpha F eta_sei / RT).
    ReactionLimited,
    /// Solvent diffusion through the film: j = -D_sol c_sol F / L_sei.
    SolventDiffusionLimited,
}

/// How lithium plates on the graphite.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum PlatingLaw {
    /// No plating.
    #[default]
    None,
    /// Cathodic Butler-Volmer branch only; every plated atom is dead at once.
    Irreversible,
    /// Plating and stripping; plated lithium decays to dead lithium.
    PartiallyReversible,
}

/// Where along the anode the plating law takes its potential.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum PlatingSite {
    /// At the anode|separator side, where plating starts: the model's own plating
    /// overpotential (the one the governor's plating limit keeps).
    #[default]
    Separator,
    /// The electrode's mean, as PyBaMM's SPMe x-averages it.
    ElectrodeAverage,
}

/// Names of a law or site as files and flags spell them (kebab-case, as `[degradation]`).
macro_rules! named {
    ($ty:ident { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// Every value with its name.
            pub const NAMES: &'static [(Self, &'static str)] = &[$((Self::$variant, $name)),+];

            /// The value of a name, if it is one.
            pub fn named(name: &str) -> Option<Self> {
                Self::NAMES.iter().find(|(_, n)| *n == name).map(|(v, _)| *v)
            }

            /// Its name.
            pub fn name(self) -> &'static str {
                Self::NAMES.iter().find(|(v, _)| *v == self).map_or("", |(_, n)| n)
            }
        }
    };
}
named!(SeiLaw { None => "none", ReactionLimited => "reaction-limited",
    SolventDiffusionLimited => "solvent-diffusion-limited" });
named!(PlatingLaw { None => "none", Irreversible => "irreversible",
    PartiallyReversible => "partially-reversible" });
named!(PlatingSite { Separator => "separator", ElectrodeAverage => "electrode-average" });

/// The side reactions' laws and parameters: the optional `[degradation]` section of a
/// parameter file. Off (both laws `none`) by default; the values default to O'Kane et al.
/// 2022 as PyBaMM 26 ships them (`OKane2022`).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DegradationParams {
    /// SEI growth law.
    pub sei: SeiLaw,
    /// Plating law.
    pub plating: PlatingLaw,
    /// Where the plating law takes its potential.
    pub plating_site: PlatingSite,
    /// SEI reaction exchange current density, A/m^2 (OKane2022: 1.5e-7).
    pub sei_exchange_current_a_m2: f64,
    /// SEI reaction's transfer coefficient, - (PyBaMM's symmetric laws: 0.5).
    pub sei_transfer_coefficient: f64,
    /// SEI open-circuit potential vs Li/Li+, V (OKane2022: 0.4).
    pub sei_ocp_v: f64,
    /// Activation energy of every SEI law's rate, J/mol (OKane2022: 38 000).
    pub sei_activation_j_mol: f64,
    /// Solvent diffusivity in the SEI, m^2/s (OKane2022: 2.5e-22).
    pub sei_solvent_diffusivity_m2_s: f64,
    /// Bulk solvent concentration, mol/m^3 (OKane2022: 2636).
    pub sei_solvent_concentration_mol_m3: f64,
    /// SEI partial molar volume, m^3/mol (OKane2022: 9.585e-5).
    pub sei_molar_volume_m3_mol: f64,
    /// Moles of lithium per mole of SEI, - (OKane2022: 1).
    pub sei_lithium_per_sei: f64,
    /// SEI ionic resistivity, Ohm m (OKane2022: 2e5): the film's resistance grows by
    /// rho dL. The set's anode film resistance stands for the initial film.
    pub sei_resistivity_ohm_m: f64,
    /// SEI thickness of a fresh cell, m (OKane2022: 5e-9).
    pub sei_initial_thickness_m: f64,
    /// Plating kinetic rate constant, m/s (OKane2022: 1e-9); j0 = F k c.
    pub plating_rate_constant_m_s: f64,
    /// Plating's transfer coefficient, - (OKane2022: 0.65; stripping's is 1 minus it).
    pub plating_transfer_coefficient: f64,
    /// Dead-lithium decay constant gamma_0 of a fresh film, 1/s (OKane2022: 1e-6); the
    /// rate is gamma_0 L_sei,0 / L_sei.
    pub dead_lithium_decay_1_s: f64,
    /// Multiplier on every side reaction's rate, - (1 = physics): for ageing faster than
    /// physics; every output that it changes says so.
    pub acceleration: f64,
}

impl Default for DegradationParams {
    fn default() -> Self {
        Self {
            sei: SeiLaw::None,
            plating: PlatingLaw::None,
            plating_site: PlatingSite::Separator,
            sei_exchange_current_a_m2: 1.5e-7,
            sei_transfer_coefficient: 0.5,
            sei_ocp_v: 0.4,
            sei_activation_j_mol: 38_000.0,
            sei_solvent_diffusivity_m2_s: 2.5e-22,
            sei_solvent_concentration_mol_m3: 2636.0,
            sei_molar_volume_m3_mol: 9.585e-5,
            sei_lithium_per_sei: 1.0,
            sei_resistivity_ohm_m: 2.0e5,
            sei_initial_thickness_m: 5.0e-9,
            plating_rate_constant_m_s: 1.0e-9,
            plating_transfer_coefficient: 0.65,
            dead_lithium_decay_1_s: 1.0e-6,
            acceleration: 1.0,
        }
    }
}

/// Number of degradation states a cell carries when any law is on: lithium in SEI, plated
/// (reversible) lithium and dead lithium, each mol per m^3 of anode.
pub const DEGRADATION_STATES: usize = 3;

impl DegradationParams {
    /// Every number: its field's name, PyBaMM 26's name for it (a BPX file's `User-defined`
    /// section holds them so, and PyBaMM reads that section's keys as its own parameters;
    /// the acceleration, which PyBaMM lacks, under battery-sim's), and the field itself.
    pub fn named_numbers(&mut self) -> [(&'static str, &'static str, &mut f64); 14] {
        [
            (
                "sei_exchange_current_a_m2",
                "SEI reaction exchange current density [A.m-2]",
                &mut self.sei_exchange_current_a_m2,
            ),
            (
                "sei_transfer_coefficient",
                "SEI growth transfer coefficient",
                &mut self.sei_transfer_coefficient,
            ),
            (
                "sei_ocp_v",
                "SEI open-circuit potential [V]",
                &mut self.sei_ocp_v,
            ),
            (
                "sei_activation_j_mol",
                "SEI growth activation energy [J.mol-1]",
                &mut self.sei_activation_j_mol,
            ),
            (
                "sei_solvent_diffusivity_m2_s",
                "SEI solvent diffusivity [m2.s-1]",
                &mut self.sei_solvent_diffusivity_m2_s,
            ),
            (
                "sei_solvent_concentration_mol_m3",
                "Bulk solvent concentration [mol.m-3]",
                &mut self.sei_solvent_concentration_mol_m3,
            ),
            (
                "sei_molar_volume_m3_mol",
                "SEI partial molar volume [m3.mol-1]",
                &mut self.sei_molar_volume_m3_mol,
            ),
            (
                "sei_lithium_per_sei",
                "Ratio of lithium moles to SEI moles",
                &mut self.sei_lithium_per_sei,
            ),
            (
                "sei_resistivity_ohm_m",
                "SEI resistivity [Ohm.m]",
                &mut self.sei_resistivity_ohm_m,
            ),
            (
                "sei_initial_thickness_m",
                "Initial SEI thickness [m]",
                &mut self.sei_initial_thickness_m,
            ),
            (
                "plating_rate_constant_m_s",
                "Lithium plating kinetic rate constant [m.s-1]",
                &mut self.plating_rate_constant_m_s,
            ),
            (
                "plating_transfer_coefficient",
                "Lithium plating transfer coefficient",
                &mut self.plating_transfer_coefficient,
            ),
            (
                "dead_lithium_decay_1_s",
                "Dead lithium decay constant [s-1]",
                &mut self.dead_lithium_decay_1_s,
            ),
            (
                "acceleration",
                "battery-sim: side reaction acceleration",
                &mut self.acceleration,
            ),
        ]
    }

    /// Whether any law is on (then the cell carries [`DEGRADATION_STATES`] more states).
    pub fn is_on(&self) -> bool {
        self.sei != SeiLaw::None || self.plating != PlatingLaw::None
    }

    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let positive = [
            ("sei_exchange_current_a_m2", self.sei_exchange_current_a_m2),
            (
                "sei_solvent_diffusivity_m2_s",
                self.sei_solvent_diffusivity_m2_s,
            ),
            (
                "sei_solvent_concentration_mol_m3",
                self.sei_solvent_concentration_mol_m3,
            ),
            ("sei_molar_volume_m3_mol", self.sei_molar_volume_m3_mol),
            ("sei_lithium_per_sei", self.sei_lithium_per_sei),
            ("sei_initial_thickness_m", self.sei_initial_thickness_m),
            ("plating_rate_constant_m_s", self.plating_rate_constant_m_s),
            ("dead_lithium_decay_1_s", self.dead_lithium_decay_1_s),
            ("acceleration", self.acceleration),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err((name.into(), format!("must be a finite number > 0, got {v}")));
            }
        }
        let bounded = [
            (
                "sei_transfer_coefficient",
                self.sei_transfer_coefficient,
                0.0,
                1.0,
            ),
            (
                "plating_transfer_coefficient",
                self.plating_transfer_coefficient,
                0.0,
                1.0,
            ),
            ("sei_ocp_v", self.sei_ocp_v, -1.0, 2.0),
            ("sei_activation_j_mol", self.sei_activation_j_mol, 0.0, 3e5),
            (
                "sei_resistivity_ohm_m",
                self.sei_resistivity_ohm_m,
                0.0,
                1e12,
            ),
            ("acceleration", self.acceleration, 0.0, 1e6),
        ];
        for (name, v, lo, hi) in bounded {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err((name.into(), format!("must lie in [{lo}, {hi}], got {v}")));
            }
        }
        Ok(())
    }

    /// SEI thickness, m, with `sei_li` mol/m^3 of lithium in SEI grown on an anode of
    /// specific area `a_n` (1/m).
    #[inline(always)]
    pub fn sei_thickness_m<R: Real>(&self, sei_li: R, a_n: R) -> R {
        sei_li * (self.sei_molar_volume_m3_mol / self.sei_lithium_per_sei) / a_n
            + self.sei_initial_thickness_m
    }

    /// How much the film's resistance has grown, Ohm m^2.
    #[inline(always)]
    pub fn film_growth_ohm_m2<R: Real>(&self, sei_li: R, a_n: R) -> R {
        (self.sei_thickness_m(sei_li, a_n) - R::splat(self.sei_initial_thickness_m))
            * self.sei_resistivity_ohm_m
    }
}

/// The anode's side of one sub-step, x-averaged as in PyBaMM's SPMe.
#[derive(Debug, Clone, Copy)]
pub struct AnodeInterface<R> {
    /// phi_s - phi_e at the particle surface (film drop included), V.
    pub potential_v: R,
    /// The same where the plating law takes it ([`PlatingSite`]), V.
    pub plating_potential_v: R,
    /// Total interfacial current density, A/m^2 (positive = delithiation).
    pub current_a_m2: R,
    /// The film's resistance, set plus growth, Ohm m^2.
    pub film_ohm_m2: R,
    /// Mean electrolyte concentration in the anode, mol/m^3.
    pub ce_mol_m3: R,
    /// Temperature, K.
    pub temp_k: R,
    /// The anode's specific area, 1/m.
    pub a_n: R,
}

/// What one sub-step's side reactions move, mol per m^3 of anode (each >= 0 but for
/// `plated`, which stripping can lower).
#[derive(Debug, Clone, Copy)]
pub struct SideReactions<R> {
    /// Lithium into SEI.
    pub sei: R,
    /// Change of the plated (reversible) lithium.
    pub plated: R,
    /// Lithium into dead lithium.
    pub dead: R,
}

impl<R: Real> SideReactions<R> {
    /// The lithium the particles give up: the sum of the three.
    #[inline(always)]
    pub fn taken(&self) -> R {
        self.sei + self.plated + self.dead
    }
}

impl DegradationParams {
    /// The side reactions over a sub-step of `h_s` seconds, from the interface `at` and the
    /// degradation states `[sei, plated, dead]` at its start.
    ///
    /// SEI: explicit in the state (its rate moves on the scale of hours). Plating: the
    /// plated lithium obeys dc/dt = P - lambda c (plating source, stripping plus decay),
    /// linear in c for a frozen interface, so it is integrated exactly over the sub-step:
    /// stripping's rate grows as exp(0.35 F eta / RT) and would be unstable explicitly.
    #[inline(always)]
    pub fn side_reactions<R: Real>(
        &self,
        at: &AnodeInterface<R>,
        [sei_li, plated_li, _dead]: [R; 3],
        ref_temp_k: f64,
        h_s: f64,
    ) -> SideReactions<R> {
        let c = R::splat;
        let f_rt = c(F / R_GAS) / at.temp_k;
        let film_drop = at.current_a_m2 * at.film_ohm_m2;
        let thickness = self.sei_thickness_m(sei_li, at.a_n);
        let arrhenius = ((c(1.0 / ref_temp_k) - c(1.0) / at.temp_k)
            * (self.sei_activation_j_mol / R_GAS))
            .exp();
        let j_sei = match self.sei {
            SeiLaw::None => c(0.0),
            SeiLaw::ReactionLimited => {
                let eta = at.potential_v - film_drop - c(self.sei_ocp_v);
                -(eta * f_rt * -self.sei_transfer_coefficient).exp()
                    * (self.sei_exchange_current_a_m2 * self.acceleration)
                    * arrhenius
            }
            SeiLaw::SolventDiffusionLimited => {
                c(-self.sei_solvent_diffusivity_m2_s
                    * self.sei_solvent_concentration_mol_m3
                    * F
                    * self.acceleration)
                    / thickness
                    * arrhenius
            }
        };
        let to_volume = at.a_n / F; // (A/m^2 of surface) -> mol/(m^3 of anode s)
        let sei = -j_sei * to_volume * h_s;
        let eta_strip = at.plating_potential_v - film_drop;
        let rate = c(self.plating_rate_constant_m_s * self.acceleration) * at.a_n;
        let alpha = self.plating_transfer_coefficient;
        // mol/(m^3 s) plated from the electrolyte.
        let source = rate * at.ce_mol_m3.max_f64(0.0) * (eta_strip * f_rt * -alpha).exp();
        let (plated, dead) = match self.plating {
            PlatingLaw::None => (c(0.0), c(0.0)),
            PlatingLaw::Irreversible => (c(0.0), source * h_s),
            PlatingLaw::PartiallyReversible => {
                let c0 = plated_li.max_f64(0.0);
                let gamma = c(self.dead_lithium_decay_1_s * self.sei_initial_thickness_m)
                    / thickness
                    * self.acceleration;
                let lambda = rate * (eta_strip * f_rt * (1.0 - alpha)).exp() + gamma;
                // c(t) = c_inf + (c0 - c_inf) e^{-lambda t}; its integral over the step.
                let c_inf = source / lambda;
                let gone = -(-lambda * h_s).exp_m1(); // 1 - e^{-lambda h}, exact for small
                let integral = c_inf * h_s + (c0 - c_inf) * gone / lambda;
                let c1 = c0 - (c0 - c_inf) * gone;
                (c1 - plated_li, gamma * integral)
            }
        };
        SideReactions { sei, plated, dead }
    }
}
