//! The `Negative electrode` and `Positive electrode` sections.

use super::cell::cathode_window;
use super::function::stoichiometry_function_value;
use super::numbers::{num, preimage};
use super::{at, Writer, NO_DROP_CONDUCTIVITY_S_M};
use crate::bpx::invalid;
use crate::bpx::read::rate_constant_ref;
use crate::params::{ElectrodeParams, ParamError, ParameterSet, FARADAY_C_MOL};
use serde_json::{Map, Value};

/// One electrode: its BPX section, its name in the model and its region in the cell.
pub(super) struct Side {
    section: &'static str,
    name: &'static str,
    /// 0 for the negative electrode, 2 for the positive (1 is the separator).
    region: usize,
}

/// The negative electrode (the model's anode).
pub(super) const NEGATIVE: Side = Side {
    section: "Negative electrode",
    name: "anode",
    region: 0,
};

/// The positive electrode (the model's cathode).
pub(super) const POSITIVE: Side = Side {
    section: "Positive electrode",
    name: "cathode",
    region: 2,
};

impl Side {
    /// This electrode of `s`.
    fn of<'s>(&self, s: &'s ParameterSet) -> &'s ElectrodeParams {
        if self.region == 0 {
            &s.anode
        } else {
            &s.cathode
        }
    }

    /// The path of `key` in this electrode's section.
    fn path(&self, key: &'static str) -> [&'static str; 3] {
        at(self.section, key)
    }

    /// The model's name of field `key` of this electrode, for an error.
    fn field(&self, key: &str) -> String {
        format!("{}.{key}", self.name)
    }

    /// The minimum and maximum stoichiometry written for `s` (negative: SOC 0 and 1;
    /// positive: SOC 1 and 0 of the window written).
    fn window(&self, s: &ParameterSet) -> (f64, f64) {
        if self.region == 0 {
            (s.anode.stoich_soc0, s.anode.stoich_soc1)
        } else {
            let (soc0, soc1, _) = cathode_window(s);
            (soc1, soc0)
        }
    }
}

impl Writer<'_> {
    /// The section of electrode `side`.
    pub(super) fn electrode(&mut self, side: &Side) -> Result<Value, ParamError> {
        let e = side.of(self.set);
        let mut m = Map::new();
        let v = self.number(
            &side.path("Thickness [m]"),
            |a, b| side.of(a).thickness_m == side.of(b).thickness_m,
            e.thickness_m,
            &side.field("thickness_m"),
        )?;
        m.insert("Thickness [m]".into(), v);
        let (porosity, efficiency) = self.pores(side.section, side.name, side.region, |s| {
            side.of(s).electrolyte_fraction
        })?;
        m.insert("Porosity".into(), porosity);
        m.insert("Transport efficiency".into(), efficiency);
        let v = self.solid_conductivity(side)?;
        m.insert("Conductivity [S.m-1]".into(), v);
        let (radius, area) = self.particles(side)?;
        m.insert("Particle radius [m]".into(), radius);
        m.insert("Surface area per unit volume [m-1]".into(), area);
        let (cmax, k) = self.kinetics(side)?;
        m.insert("Maximum concentration [mol.m-3]".into(), cmax);
        m.insert("Reaction rate constant [mol.m-2.s-1]".into(), k);
        let (lo, hi) = self.window(side)?;
        m.insert("Minimum stoichiometry".into(), lo);
        m.insert("Maximum stoichiometry".into(), hi);
        self.stoichiometry_functions(side, &mut m)?;
        let key = "Diffusivity activation energy [J.mol-1]";
        let v = self.number(
            &side.path(key),
            |a, b| {
                side.of(a).diffusivity_activation_j_mol == side.of(b).diffusivity_activation_j_mol
            },
            e.diffusivity_activation_j_mol,
            &side.field("diffusivity_activation_j_mol"),
        )?;
        m.insert(key.into(), v);
        let key = "Reaction rate constant activation energy [J.mol-1]";
        let v = self.number(
            &side.path(key),
            |a, b| side.of(a).rate_activation_j_mol == side.of(b).rate_activation_j_mol,
            e.rate_activation_j_mol,
            &side.field("rate_activation_j_mol"),
        )?;
        m.insert(key.into(), v);
        Ok(Value::Object(m))
    }

    /// `Conductivity`: BPX's is the effective one.
    fn solid_conductivity(&mut self, side: &Side) -> Result<Value, ParamError> {
        let same = |a: &ParameterSet, b: &ParameterSet| {
            side.of(a).effective_solid_conductivity_s_m()
                == side.of(b).effective_solid_conductivity_s_m()
        };
        if let Some(v) = self.original(
            &side.path("Conductivity [S.m-1]"),
            super::Class::Number,
            same,
        ) {
            return Ok(v);
        }
        let e = side.of(self.set);
        let name = side.name;
        let sigma = match e.effective_solid_conductivity_s_m() {
            Some(sigma) => {
                if e.solid_bruggeman != 0.0 {
                    self.warn(format!(
                        "{name} solid conductivity: written as the effective value \
                         sigma (1 - eps)^b = {sigma} S/m, as BPX gives it"
                    ));
                }
                sigma
            }
            None => {
                self.warn(format!(
                    "{name} has no solid-phase resistance in the model; BPX requires a \
                     conductivity, written as {NO_DROP_CONDUCTIVITY_S_M:e} S/m"
                ));
                NO_DROP_CONDUCTIVITY_S_M
            }
        };
        num(sigma, &side.field("solid_conductivity_s_m"))
    }

    /// `Particle radius` and `Surface area per unit volume` (eps_s = a R / 3).
    fn particles(&self, side: &Side) -> Result<(Value, Value), ParamError> {
        let same = |a: &ParameterSet, b: &ParameterSet| {
            let (x, y) = (side.of(a), side.of(b));
            x.particle_radius_m == y.particle_radius_m && x.solid_fraction == y.solid_fraction
        };
        let paths = [
            &side.path("Particle radius [m]")[..],
            &side.path("Surface area per unit volume [m-1]")[..],
        ];
        if let Some(pair) = self.original_pair(paths, same) {
            return Ok(pair);
        }
        let e = side.of(self.set);
        let (r, eps_s) = (e.particle_radius_m, e.solid_fraction);
        let a = preimage(eps_s, 3.0 * eps_s / r, |a| a * r / 3.0);
        Ok((
            num(r, &side.field("particle_radius_m"))?,
            num(a, &side.field("solid_fraction"))?,
        ))
    }

    /// `Maximum concentration` and `Reaction rate constant` (k_ref = F k / (c_max sqrt(c_e0))).
    fn kinetics(&self, side: &Side) -> Result<(Value, Value), ParamError> {
        let same = |a: &ParameterSet, b: &ParameterSet| {
            let (x, y) = (side.of(a), side.of(b));
            x.max_concentration_mol_m3 == y.max_concentration_mol_m3
                && x.rate_constant_ref == y.rate_constant_ref
                && a.electrolyte.initial_concentration_mol_m3
                    == b.electrolyte.initial_concentration_mol_m3
        };
        let paths = [
            &side.path("Maximum concentration [mol.m-3]")[..],
            &side.path("Reaction rate constant [mol.m-2.s-1]")[..],
        ];
        if let Some(pair) = self.original_pair(paths, same) {
            return Ok(pair);
        }
        let e = side.of(self.set);
        let (c, r, c0) = (
            e.max_concentration_mol_m3,
            e.rate_constant_ref,
            self.set.electrolyte.initial_concentration_mol_m3,
        );
        let k = preimage(r, r * c * c0.sqrt() / FARADAY_C_MOL, |k| {
            rate_constant_ref(k, c, c0)
        });
        Ok((
            num(c, &side.field("max_concentration_mol_m3"))?,
            num(k, &side.field("rate_constant_ref"))?,
        ))
    }

    /// `Minimum` and `Maximum stoichiometry`: the window must take up lithium (negative) or
    /// give it up (positive) as the cell charges.
    fn window(&self, side: &Side) -> Result<(Value, Value), ParamError> {
        let same = |a: &ParameterSet, b: &ParameterSet| {
            side.window(a) == side.window(b)
                && side.of(a).stoich_soc0 == side.of(b).stoich_soc0
                && side.of(a).stoich_soc1 == side.of(b).stoich_soc1
        };
        let paths = [
            &side.path("Minimum stoichiometry")[..],
            &side.path("Maximum stoichiometry")[..],
        ];
        if let Some(pair) = self.original_pair(paths, same) {
            return Ok(pair);
        }
        let (lo, hi) = side.window(self.set);
        if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
            let negative = side.region == 0;
            return Err(invalid(
                &side.field("stoich_soc1"),
                format!(
                    "BPX needs the {} to {} lithium as the cell charges; its window \
                     runs from {} at SOC 0 to {} at SOC 1",
                    side.name,
                    if negative { "take up" } else { "give up" },
                    if negative { lo } else { hi },
                    if negative { hi } else { lo }
                ),
            ));
        }
        Ok((
            num(lo, &side.field("stoich_soc0"))?,
            num(hi, &side.field("stoich_soc1"))?,
        ))
    }

    /// The functions of stoichiometry: `Diffusivity`, `OCP` and `Entropic change coefficient`.
    fn stoichiometry_functions(
        &mut self,
        side: &Side,
        m: &mut Map<String, Value>,
    ) -> Result<(), ParamError> {
        let e = side.of(self.set);
        let v = self.function(
            &side.path("Diffusivity [m2.s-1]"),
            |a, b| {
                let (x, y) = (side.of(a), side.of(b));
                x.diffusivity_of_stoichiometry == y.diffusivity_of_stoichiometry
                    && x.diffusivity_ref_m2_s == y.diffusivity_ref_m2_s
            },
            |_| match &e.diffusivity_of_stoichiometry {
                Some(d) => stoichiometry_function_value(d, &side.field("diffusivity_m2_s")),
                None => num(e.diffusivity_ref_m2_s, &side.field("diffusivity_ref_m2_s")),
            },
        )?;
        m.insert("Diffusivity [m2.s-1]".into(), v);
        let v = self.function(
            &side.path("OCP [V]"),
            |a, b| side.of(a).ocp == side.of(b).ocp,
            |w| w.ocp(side.name, &e.ocp),
        )?;
        m.insert("OCP [V]".into(), v);
        // PyBaMM needs the field; the model's "none" is 0, which the reader takes as none.
        let key = "Entropic change coefficient [V.K-1]";
        let v = self.function(
            &side.path(key),
            |a, b| side.of(a).entropic_coefficient_v_k == side.of(b).entropic_coefficient_v_k,
            |_| match &e.entropic_coefficient_v_k {
                Some(d) => stoichiometry_function_value(d, &side.field("entropic_coefficient_v_k")),
                None => Ok(Value::from(0.0)),
            },
        )?;
        m.insert(key.into(), v);
        Ok(())
    }
}
