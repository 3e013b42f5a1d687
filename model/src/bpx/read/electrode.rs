//! The `Negative electrode` and `Positive electrode` sections: the electrode, its one
//! active material, and the mapping of both onto the model's electrode.

use super::function::{constant_table, function, required_function, Function};
use super::json::{activation, Obj};
use super::layout::{layout_hint, Layout, HYSTERESIS_KEYS};
use crate::bpx::functions::{Domain, Quantity};
use crate::bpx::invalid;
use crate::correlations::{Ocp, StoichiometryFunction, Table};
use crate::params::{ElectrodeParams, ParamError, FARADAY_C_MOL};

const PARTICLE_KEYS: [&str; 14] = [
    "Minimum stoichiometry",
    "Maximum stoichiometry",
    "Maximum concentration [mol.m-3]",
    "Particle radius [m]",
    "Surface area per unit volume [m-1]",
    "Diffusivity [m2.s-1]",
    "Diffusivity activation energy [J.mol-1]",
    "OCP [V]",
    "Entropic change coefficient [V.K-1]",
    "Reaction rate constant [mol.m-2.s-1]",
    "Reaction rate constant activation energy [J.mol-1]",
    "OCP (lithiation) [V]",
    "OCP (delithiation) [V]",
    "OCP hysteresis decay constant",
];
const ELECTRODE_KEYS: [&str; 4] = [
    "Thickness [m]",
    "Porosity",
    "Transport efficiency",
    "Conductivity [S.m-1]",
];

/// The electrode fields the model takes from BPX, before the cell-level conversions.
pub(super) struct Electrode {
    thickness_m: f64,
    porosity: f64,
    bruggeman: f64,
    conductivity_s_m: f64,
    radius_m: f64,
    solid_fraction: f64,
    min_stoich: f64,
    max_stoich: f64,
    max_concentration: f64,
    diffusivity: Function,
    diffusivity_activation: f64,
    ocp: Table,
    entropic: Option<StoichiometryFunction>,
    rate_constant: f64,
    rate_activation: f64,
}

/// Reads and checks the electrode `name` of `parent`.
pub(super) fn electrode(parent: &Obj, name: &str, layout: Layout) -> Result<Electrode, ParamError> {
    let e = parent.object(name)?;
    let particle = particle(&e, layout)?;
    let thickness_m = e.positive("Thickness [m]")?;
    let porosity = e.fraction("Porosity")?;
    let efficiency = e.fraction("Transport efficiency")?;
    let conductivity_s_m = e.positive("Conductivity [S.m-1]")?;
    let radius_m = particle.positive("Particle radius [m]")?;
    let solid_fraction = solid_fraction(&particle, radius_m, porosity)?;
    let (min_stoich, max_stoich) = window(&particle)?;
    let max_concentration = particle.positive("Maximum concentration [mol.m-3]")?;
    let diffusivity = required_function(
        &particle,
        "Diffusivity [m2.s-1]",
        Quantity::Positive,
        Domain::Stoichiometry,
    )?;
    let ocp = match required_function(&particle, "OCP [V]", Quantity::Ocp, Domain::Stoichiometry)? {
        Function::Table(t) => t,
        Function::Constant(u) => constant_table(u),
    };
    let entropic = function(
        &particle,
        "Entropic change coefficient [V.K-1]",
        Quantity::Entropic,
        Domain::Stoichiometry,
    )?
    .map(Function::of_stoichiometry)
    // PyBaMM needs an entropic term, so a set without one is written with 0: read both alike.
    .filter(|f| *f != StoichiometryFunction::Constant(0.0));
    let rate_constant = particle.positive("Reaction rate constant [mol.m-2.s-1]")?;
    Ok(Electrode {
        thickness_m,
        porosity,
        bruggeman: efficiency.ln() / porosity.ln(),
        conductivity_s_m,
        radius_m,
        solid_fraction,
        min_stoich,
        max_stoich,
        max_concentration,
        diffusivity,
        diffusivity_activation: activation(&particle, "Diffusivity activation energy [J.mol-1]")?,
        ocp,
        entropic,
        rate_constant,
        rate_activation: activation(
            &particle,
            "Reaction rate constant activation energy [J.mol-1]",
        )?,
    })
}

/// The object that holds the particle fields of electrode `e`, its keys checked: the one
/// material of `Particle`, or `e` itself when it has no `Particle`.
fn particle<'a>(e: &Obj<'a>, layout: Layout) -> Result<Obj<'a>, ParamError> {
    let mut allowed: Vec<&str> = ELECTRODE_KEYS.to_vec();
    allowed.push("Particle");
    let particle = match e.opt_object("Particle")? {
        None => {
            allowed.extend(PARTICLE_KEYS);
            e.clone()
        }
        Some(p) => material(&p)?,
    };
    e.keys(&allowed, &|k| layout_hint(layout, k))?;
    if particle.path != e.path {
        particle.keys(&PARTICLE_KEYS, &|k| layout_hint(layout, k))?;
    }
    refuse_hysteresis(&particle, layout)?;
    Ok(particle)
}

/// The one material of a `Particle` object: a blend of several is refused.
fn material<'a>(p: &Obj<'a>) -> Result<Obj<'a>, ParamError> {
    let names: Vec<&String> = p.map.keys().collect();
    match names.as_slice() {
        [] => Err(invalid(&p.path, "names no material")),
        [only] => p.object(only),
        many => {
            let list = many
                .iter()
                .map(|n| format!("`{}`", crate::quote::quote(n)))
                .collect::<Vec<_>>()
                .join(", ");
            Err(invalid(
                &p.path,
                format!(
                    "a blended electrode of {} materials ({list}): battery-sim models \
                     one active material per electrode",
                    many.len()
                ),
            ))
        }
    }
}

/// Refuses the OCP hysteresis fields: unknown in 0.x, not modelled in 1.x.
fn refuse_hysteresis(particle: &Obj, layout: Layout) -> Result<(), ParamError> {
    let Some(key) = HYSTERESIS_KEYS
        .into_iter()
        .find(|k| particle.get(k).is_some())
    else {
        return Ok(());
    };
    if layout == Layout::V0 {
        return Err(invalid(
            &particle.at(key),
            format!(
                "unknown field `{key}`: {}",
                layout_hint(layout, key).unwrap_or_default()
            ),
        ));
    }
    Err(invalid(
        &particle.at(key),
        "battery-sim has no OCP hysteresis: give one OCP [V]",
    ))
}

/// The active-material fraction a R / 3, which with the porosity may not exceed 1.
fn solid_fraction(particle: &Obj, radius_m: f64, porosity: f64) -> Result<f64, ParamError> {
    let area_key = "Surface area per unit volume [m-1]";
    let a = particle.positive(area_key)?;
    let mut solid_fraction = a * radius_m / 3.0;
    // A cell without binder has eps_s + eps = 1, which a R / 3 may miss by a rounding error.
    let excess = solid_fraction + porosity - 1.0;
    if excess > 0.0 && excess <= 1e-9 {
        solid_fraction = 1.0 - porosity;
    }
    if !(solid_fraction > 0.0 && solid_fraction + porosity <= 1.0) {
        return Err(invalid(
            &particle.at(area_key),
            format!(
                "gives an active-material fraction a R / 3 = {solid_fraction}, which with the \
                 porosity {porosity} exceeds 1"
            ),
        ));
    }
    Ok(solid_fraction)
}

/// The minimum and maximum stoichiometry, the maximum above the minimum.
fn window(particle: &Obj) -> Result<(f64, f64), ParamError> {
    let min_stoich = particle.fraction("Minimum stoichiometry")?;
    let max_stoich = particle.fraction("Maximum stoichiometry")?;
    if min_stoich >= max_stoich {
        return Err(invalid(
            &particle.at("Maximum stoichiometry"),
            format!("must exceed the minimum stoichiometry {min_stoich}, got {max_stoich}"),
        ));
    }
    Ok((min_stoich, max_stoich))
}

impl Electrode {
    /// The model's negative electrode: its window runs from the minimum at SOC 0 up.
    pub fn anode(self, c_e0: f64, film_resistance_ohm_m2: f64) -> ElectrodeParams {
        let (soc0, soc1) = (self.min_stoich, self.max_stoich);
        self.params(soc0, soc1, c_e0, film_resistance_ohm_m2)
    }

    /// The model's positive electrode: its window runs from the maximum at SOC 0 down.
    pub fn cathode(self, c_e0: f64, film_resistance_ohm_m2: f64) -> ElectrodeParams {
        let (soc0, soc1) = (self.max_stoich, self.min_stoich);
        self.params(soc0, soc1, c_e0, film_resistance_ohm_m2)
    }

    /// The model's electrode; `soc0`/`soc1` are the stoichiometries at 0 % and 100 % SOC.
    fn params(
        self,
        soc0: f64,
        soc1: f64,
        c_e0: f64,
        film_resistance_ohm_m2: f64,
    ) -> ElectrodeParams {
        let rate_constant_ref = rate_constant_ref(self.rate_constant, self.max_concentration, c_e0);
        let (diffusivity_ref_m2_s, diffusivity_of_stoichiometry) = match self.diffusivity {
            Function::Constant(d) => (d, None),
            Function::Table(t) => (t.eval(0.5), Some(StoichiometryFunction::Table(t))),
        };
        ElectrodeParams {
            thickness_m: self.thickness_m,
            particle_radius_m: self.radius_m,
            solid_fraction: self.solid_fraction,
            electrolyte_fraction: self.porosity,
            diffusivity_ref_m2_s,
            diffusivity_activation_j_mol: self.diffusivity_activation,
            rate_constant_ref,
            rate_activation_j_mol: self.rate_activation,
            max_concentration_mol_m3: self.max_concentration,
            stoich_soc0: soc0,
            stoich_soc1: soc1,
            film_resistance_ohm_m2,
            ocp: Ocp::Table(self.ocp),
            diffusivity_of_stoichiometry,
            entropic_coefficient_v_k: self.entropic,
            bruggeman: Some(self.bruggeman),
            solid_conductivity_s_m: Some(self.conductivity_s_m),
            solid_bruggeman: 0.0,
        }
    }
}

/// The rate constant of the model's exchange current from BPX's: j0 = F k sqrt(c_e / c_e0)
/// sqrt(θ (1 - θ)) = k_ref sqrt(c_e c_s (c_max - c_s)) with alpha = 1/2.
pub(in crate::bpx) fn rate_constant_ref(k_bpx: f64, c_max: f64, c_e0: f64) -> f64 {
    FARADAY_C_MOL * k_bpx / (c_max * c_e0.sqrt())
}
