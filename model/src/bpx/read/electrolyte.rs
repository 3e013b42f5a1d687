//! The `Electrolyte` section: transference number, diffusivity and conductivity.

use super::function::required_function;
use super::json::{activation, Obj};
use super::layout::{layout_hint, Layout};
use crate::bpx::functions::{Domain, Quantity};
use crate::correlations::ElectrolyteProperty;
use crate::params::{ElectrolyteParams, ParamError};

/// The electrolyte fields read but the activation energies (read last, see [`Electrolyte::params`]).
pub(super) struct Electrolyte<'a> {
    obj: Obj<'a>,
    transference_number: f64,
    diffusivity: ElectrolyteProperty,
    conductivity: ElectrolyteProperty,
}

/// Reads and checks `Parameterisation.Electrolyte` (`obj`).
pub(super) fn electrolyte(obj: Obj, layout: Layout) -> Result<Electrolyte, ParamError> {
    let mut keys = vec![
        "Cation transference number",
        "Diffusivity [m2.s-1]",
        "Diffusivity activation energy [J.mol-1]",
        "Conductivity [S.m-1]",
        "Conductivity activation energy [J.mol-1]",
    ];
    if layout == Layout::V0 {
        keys.push("Initial concentration [mol.m-3]");
    }
    obj.keys(&keys, &|k| layout_hint(layout, k))?;
    let transference_number = obj.fraction("Cation transference number")?;
    let property = |key: &str| -> Result<ElectrolyteProperty, ParamError> {
        required_function(&obj, key, Quantity::Positive, Domain::Concentration)
            .map(|f| f.electrolyte_property())
    };
    let diffusivity = property("Diffusivity [m2.s-1]")?;
    let conductivity = property("Conductivity [S.m-1]")?;
    Ok(Electrolyte {
        obj,
        transference_number,
        diffusivity,
        conductivity,
    })
}

impl Electrolyte<'_> {
    /// The model's electrolyte, reading the activation energies; `bruggeman` is the default
    /// exponent (every region has its own).
    pub fn params(
        self,
        initial_concentration_mol_m3: f64,
        bruggeman: f64,
        thermodynamic_factor: ElectrolyteProperty,
    ) -> Result<ElectrolyteParams, ParamError> {
        Ok(ElectrolyteParams {
            initial_concentration_mol_m3,
            transference_number: self.transference_number,
            bruggeman,
            diffusivity: self.diffusivity,
            diffusivity_activation_j_mol: activation(
                &self.obj,
                "Diffusivity activation energy [J.mol-1]",
            )?,
            conductivity: self.conductivity,
            conductivity_activation_j_mol: activation(
                &self.obj,
                "Conductivity activation energy [J.mol-1]",
            )?,
            thermodynamic_factor,
        })
    }
}
