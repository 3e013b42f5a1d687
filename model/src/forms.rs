//! The forms the output equations can take: the paper's SPMeT (the default of every set)
//! or PyBaMM 26's SPMe with lumped thermal, chosen term by term or as one preset.

use serde::Deserialize;

/// How the electrolyte's potential drop and concentration overpotential enter the voltage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ElectrolytePotentialForm {
    /// Between the current collectors (Moura et al. 2017, `shared/reference/spmet.md`): the
    /// ohmic drop weights the electrodes by L/2, the concentration overpotential takes
    /// ln c(L) / c(0) across the regions.
    #[default]
    Collectors,
    /// Between the electrodes' averages (PyBaMM's SPMe, `electrolyte_conductivity.Composite`):
    /// the ohmic drop weights the electrodes by L/3, the concentration overpotential is the
    /// difference of the electrodes' averages of ln c.
    ElectrodeAverages,
}

/// Where the electrolyte's conductivity and thermodynamic factor are evaluated.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TransportConcentration {
    /// At each region's average concentration, now (the paper's SPMeT).
    #[default]
    RegionAverages,
    /// At one fixed concentration, `c_e0 avg(1/eps) avg(eps)` over the cell: what PyBaMM
    /// 26's SPMe evaluates as its "x-averaged electrolyte concentration" (its averaging
    /// splits `avg(eps c / eps)` into `avg(1/eps) avg(eps c)`; electrolyte lithium is
    /// conserved, so the value never moves).
    PybammInitial,
}

/// How each electrode's reaction overpotential meets the electrolyte's concentration.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReactionOverpotentialForm {
    /// asinh of the current over the exchange current at the electrode's average
    /// concentration (the paper's SPMeT).
    #[default]
    RegionAverage,
    /// The electrode's average over its nodes of asinh with the local concentration in the
    /// exchange current (PyBaMM's SPMe, inverse Butler-Volmer per node).
    NodeAverage,
}

/// Which heat drives the lumped temperature.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeatForm {
    /// |I (V - U(bulk))| (Perez et al. 2017, `shared/reference/spmet.md`).
    #[default]
    Paper,
    /// Ohmic + irreversible + reversible heat at the particle surfaces, no heat of mixing:
    /// I (U(surface) - V) - I T dU(surface)/dT, plus I^2 R_contact, less the films' I^2 R
    /// (PyBaMM's lumped thermal model, `thermal/base_thermal.py`: its reaction heat takes
    /// the overpotential from which `base_kinetics.py` has removed the SEI film's drop, so
    /// that drop heats nothing. Kept, to be PyBaMM's form term by term; the paper's heat
    /// counts it).
    PybammLumped,
}

/// The form of every output equation; the default is the paper's SPMeT throughout.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelForm {
    /// The electrolyte's terms in the voltage.
    #[serde(default)]
    pub electrolyte_potential: ElectrolytePotentialForm,
    /// Where conductivity and thermodynamic factor are evaluated.
    #[serde(default)]
    pub transport_concentration: TransportConcentration,
    /// The reaction overpotentials.
    #[serde(default)]
    pub reaction_overpotential: ReactionOverpotentialForm,
    /// The heat source.
    #[serde(default)]
    pub heat: HeatForm,
}

/// The named presets of `--model-form`.
pub const PRESETS: [&str; 2] = ["paper", "pybamm-spme"];

impl ModelForm {
    /// The paper's SPMeT (Moura et al. 2017, Perez et al. 2017).
    pub const PAPER: Self = Self {
        electrolyte_potential: ElectrolytePotentialForm::Collectors,
        transport_concentration: TransportConcentration::RegionAverages,
        reaction_overpotential: ReactionOverpotentialForm::RegionAverage,
        heat: HeatForm::Paper,
    };

    /// PyBaMM 26's SPMe with lumped thermal, term by term.
    pub const PYBAMM_SPME: Self = Self {
        electrolyte_potential: ElectrolytePotentialForm::ElectrodeAverages,
        transport_concentration: TransportConcentration::PybammInitial,
        reaction_overpotential: ReactionOverpotentialForm::NodeAverage,
        heat: HeatForm::PybammLumped,
    };

    /// A preset by name (see [`PRESETS`]).
    pub fn preset(name: &str) -> Result<Self, String> {
        match name {
            "paper" => Ok(Self::PAPER),
            "pybamm-spme" => Ok(Self::PYBAMM_SPME),
            other => Err(format!(
                "unknown model form `{}`; presets: {}",
                crate::quote::quote(other),
                PRESETS.join(", ")
            )),
        }
    }

    /// The preset this form is, if it is one.
    pub fn preset_name(&self) -> Option<&'static str> {
        [(Self::PAPER, "paper"), (Self::PYBAMM_SPME, "pybamm-spme")]
            .into_iter()
            .find_map(|(form, name)| (form == *self).then_some(name))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_named_and_the_default_is_the_paper() {
        assert_eq!(ModelForm::default(), ModelForm::PAPER);
        for name in PRESETS {
            assert_eq!(ModelForm::preset(name).unwrap().preset_name(), Some(name));
        }
        let e = ModelForm::preset("dfn").unwrap_err();
        assert!(e.contains("dfn") && e.contains("pybamm-spme"), "{e}");
    }

    #[test]
    fn a_mixed_form_is_no_preset() {
        let mixed = ModelForm {
            heat: HeatForm::PybammLumped,
            ..ModelForm::PAPER
        };
        assert_eq!(mixed.preset_name(), None);
    }
}
