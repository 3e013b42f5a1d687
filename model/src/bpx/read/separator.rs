//! The `Separator` section.

use super::json::Obj;
use crate::params::{ParamError, SeparatorParams};

/// Reads and checks `Parameterisation.Separator`: the Bruggeman exponent is ln B / ln eps.
pub(super) fn separator(par: &Obj) -> Result<SeparatorParams, ParamError> {
    let sep = par.object("Separator")?;
    sep.keys(
        &["Thickness [m]", "Porosity", "Transport efficiency"],
        &|_| None,
    )?;
    let porosity = sep.fraction("Porosity")?;
    let efficiency = sep.fraction("Transport efficiency")?;
    Ok(SeparatorParams {
        thickness_m: sep.positive("Thickness [m]")?,
        electrolyte_fraction: porosity,
        bruggeman: Some(efficiency.ln() / porosity.ln()),
    })
}
