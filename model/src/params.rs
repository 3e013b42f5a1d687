//! Parameter sets: named, documented tables of cell parameters, loaded from TOML.
//!
//! The built-in set `nmc-pouch` is the file `model/params/nmc-pouch.toml`, compiled in;
//! a user's cell is a file of the same shape. Every field name carries its SI unit.

use super::correlations::{
    CorrelationSpec, ElectrolyteProperty, Ocp, PropertyKind, StoichiometryFunction, Table,
};
use super::forms::ModelForm;
use crate::degradation::DegradationParams;
use serde::Deserialize;

pub use crate::constants::{FARADAY_C_MOL, GAS_CONSTANT_J_MOL_K};

const NMC_POUCH_TOML: &str = include_str!("../params/nmc-pouch.toml");

/// Names of the built-in parameter sets.
pub const BUILTIN_SETS: [&str; 1] = ["nmc-pouch"];

/// Why a parameter set could not be loaded: the field and the reason.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    /// The TOML did not parse or did not match the expected fields.
    #[error("parameter file: {0}")]
    Syntax(String),
    /// A field parsed but its value is not acceptable.
    #[error("parameter `{field}`: {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `anode.thickness_m`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// No built-in set by that name.
    #[error("unknown parameter set `{0}`; built-in sets: {list}", list = BUILTIN_SETS.join(", "))]
    UnknownSet(String),
}

/// A TOML error by line and column, with the start of that line: toml's own message
/// quotes the whole line, which for a one-line file is the whole file.
fn syntax_error(text: &str, e: &toml::de::Error) -> ParamError {
    // The parser's message names the field and what was expected; it quotes input only
    // in a few cases (a bad string value), so it gets a wider cut than a plain quote.
    let message = crate::quote::cut(e.message(), 480);
    let Some(span) = e.span() else {
        return ParamError::Syntax(message);
    };
    let before = &text[..span.start.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |k| k + 1);
    let column = before[line_start..].chars().count() + 1;
    let line_text = text[line_start..].lines().next().unwrap_or("");
    ParamError::Syntax(format!(
        "line {line}, column {column}: {message} (line {line} reads `{}`)",
        crate::quote::quote(line_text)
    ))
}

fn invalid(field: &str, reason: impl Into<String>) -> ParamError {
    ParamError::Invalid {
        field: field.to_string(),
        reason: reason.into(),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileSet {
    name: String,
    #[serde(default)]
    description: String,
    cell: CellParams,
    anode: FileElectrode,
    separator: SeparatorParams,
    cathode: FileElectrode,
    electrolyte: FileElectrolyte,
    #[serde(default)]
    reference_code_defects: ReferenceCodeDefects,
    #[serde(default)]
    model_form: ModelForm,
    #[serde(default)]
    degradation: DegradationParams,
}

/// Known defects of the widely copied SPMeT reference code (`shared/reference/spmet.md`,
/// "Two known defects"), re-introduced on request to reproduce results computed with it.
///
/// Both are off by default and no built-in set turns them on. In a parameter file they are
/// the optional section `[reference_code_defects]`.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct ReferenceCodeDefects {
    /// Cathode solid diffusion with the anode's reference diffusivity, as the copied code
    /// computes it: D_s,p(T) = D_s,n,ref exp(E_Ds,p / R (1/T_ref - 1/T)), i.e. the cathode
    /// keeps its own activation energy.
    #[serde(default)]
    pub cathode_uses_anode_diffusivity: bool,
    /// Electrolyte ohmic term `+R_el I` (I > 0 discharging, no division by the area) in the
    /// terminal voltage instead of `-R_el I / A`: 134 mV lower at a 1C charge from rest.
    #[serde(default)]
    pub ohmic_drop_as_plus_r_el_i: bool,
}

/// Whole-cell parameters.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CellParams {
    /// Electrode plate area, m^2.
    pub area_m2: f64,
    /// Cyclable lithium in both solids, mol.
    pub lithium_inventory_mol: f64,
    /// Cell mass, kg.
    pub mass_kg: f64,
    /// Specific heat capacity, J/(kg K).
    pub heat_capacity_j_kg_k: f64,
    /// Thermal resistance to ambient, K/W (`inf`: adiabatic).
    pub thermal_resistance_k_w: f64,
    /// Reference temperature of the Arrhenius laws, K.
    pub reference_temp_k: f64,
    /// Symmetric charge-transfer coefficient alpha, -.
    pub charge_transfer_coefficient: f64,
    /// The current that this set calls 1C, A.
    pub one_c_current_a: f64,
    /// Contact resistance of the cell's tabs and collectors, Ohm (0: none).
    #[serde(default)]
    pub contact_resistance_ohm: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileElectrode {
    thickness_m: f64,
    particle_radius_m: f64,
    solid_fraction: f64,
    electrolyte_fraction: f64,
    diffusivity_ref_m2_s: f64,
    diffusivity_activation_j_mol: f64,
    rate_constant_ref: f64,
    rate_activation_j_mol: f64,
    max_concentration_mol_m3: f64,
    stoich_soc0: f64,
    stoich_soc1: f64,
    #[serde(default)]
    film_resistance_ohm_m2: f64,
    ocp: CorrelationSpec,
    /// D(theta) at the reference temperature, replacing `diffusivity_ref_m2_s`.
    #[serde(default)]
    diffusivity_m2_s: Option<CorrelationSpec>,
    #[serde(default)]
    entropic_coefficient_v_k: Option<CorrelationSpec>,
    #[serde(default)]
    bruggeman: Option<f64>,
    #[serde(default)]
    solid_conductivity_s_m: Option<f64>,
    #[serde(default)]
    solid_bruggeman: f64,
}

/// Separator parameters.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SeparatorParams {
    /// Thickness, m.
    pub thickness_m: f64,
    /// Electrolyte volume fraction, -.
    pub electrolyte_fraction: f64,
    /// Bruggeman exponent of the separator's electrolyte (default: the electrolyte's).
    #[serde(default)]
    pub bruggeman: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileElectrolyte {
    initial_concentration_mol_m3: f64,
    transference_number: f64,
    bruggeman: f64,
    diffusivity: CorrelationSpec,
    #[serde(default)]
    diffusivity_activation_j_mol: f64,
    conductivity: CorrelationSpec,
    conductivity_activation_j_mol: f64,
    thermodynamic_factor: CorrelationSpec,
}

/// One porous electrode with its active particles.
#[derive(Debug, Clone, PartialEq)]
pub struct ElectrodeParams {
    /// Thickness, m.
    pub thickness_m: f64,
    /// Particle radius, m.
    pub particle_radius_m: f64,
    /// Active-material volume fraction, -.
    pub solid_fraction: f64,
    /// Electrolyte volume fraction, -.
    pub electrolyte_fraction: f64,
    /// Solid diffusivity at the reference temperature, m^2/s.
    pub diffusivity_ref_m2_s: f64,
    /// Activation energy of the solid diffusivity, J/mol.
    pub diffusivity_activation_j_mol: f64,
    /// Reaction rate constant at the reference temperature, (A/m^2)(m^3/mol)^(1+alpha).
    pub rate_constant_ref: f64,
    /// Activation energy of the rate constant, J/mol.
    pub rate_activation_j_mol: f64,
    /// Maximum solid concentration, mol/m^3.
    pub max_concentration_mol_m3: f64,
    /// Stoichiometry at 0 % state of charge, -.
    pub stoich_soc0: f64,
    /// Stoichiometry at 100 % state of charge, -.
    pub stoich_soc1: f64,
    /// SEI film resistance, Ohm m^2.
    pub film_resistance_ohm_m2: f64,
    /// Open-circuit potential at the reference temperature.
    pub ocp: Ocp,
    /// Solid diffusivity as a function of stoichiometry at the reference temperature, m^2/s,
    /// in place of `diffusivity_ref_m2_s` (evaluated at the particle's bulk stoichiometry).
    pub diffusivity_of_stoichiometry: Option<StoichiometryFunction>,
    /// dU/dT of the OCP, V/K, as a function of stoichiometry: U(theta, T) = U(theta) +
    /// (T - T_ref) dU/dT(theta). `None`: no entropic term (the paper's cell).
    pub entropic_coefficient_v_k: Option<StoichiometryFunction>,
    /// Bruggeman exponent of this electrode's electrolyte (default: the electrolyte's).
    pub bruggeman: Option<f64>,
    /// Electronic conductivity of the solid phase, S/m, before its Bruggeman factor;
    /// `None`: the solid phase has no ohmic drop (the paper's SPMeT).
    pub solid_conductivity_s_m: Option<f64>,
    /// Bruggeman exponent on `1 - electrolyte_fraction` for the solid conductivity (0: the
    /// conductivity is already effective, as BPX gives it).
    pub solid_bruggeman: f64,
}

impl ElectrodeParams {
    /// Specific interfacial area a = 3 eps_s / R_s, 1/m.
    pub fn specific_area_1_m(&self) -> f64 {
        3.0 * self.solid_fraction / self.particle_radius_m
    }

    /// Open-circuit potential at stoichiometry `theta` and temperature `temp_k`, V: the
    /// reference OCP plus the entropic term about `ref_temp_k`, when there is one.
    #[inline(always)]
    pub fn ocp_v<R: crate::lanes::Real>(&self, theta: R, temp_k: R, ref_temp_k: f64) -> R {
        let u = self.ocp.potential_v(theta);
        match &self.entropic_coefficient_v_k {
            None => u,
            Some(du_dt) => u + (temp_k - ref_temp_k) * du_dt.at(theta),
        }
    }

    /// The effective electronic conductivity of the solid phase, S/m, if it has one.
    pub fn effective_solid_conductivity_s_m(&self) -> Option<f64> {
        self.solid_conductivity_s_m
            .map(|s| s * (1.0 - self.electrolyte_fraction).powf(self.solid_bruggeman))
    }
}

/// Electrolyte parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ElectrolyteParams {
    /// Initial, uniform salt concentration, mol/m^3.
    pub initial_concentration_mol_m3: f64,
    /// Cation transference number t+, -.
    pub transference_number: f64,
    /// Bruggeman exponent, -, of every region that gives none of its own.
    pub bruggeman: f64,
    /// Salt diffusivity, m^2/s.
    pub diffusivity: ElectrolyteProperty,
    /// Activation energy applied to the diffusivity, J/mol (0 for the built-in fit).
    pub diffusivity_activation_j_mol: f64,
    /// Ionic conductivity at the reference temperature, S/m.
    pub conductivity: ElectrolyteProperty,
    /// Activation energy of the conductivity, J/mol.
    pub conductivity_activation_j_mol: f64,
    /// Thermodynamic factor, -.
    pub thermodynamic_factor: ElectrolyteProperty,
}

/// A complete, validated parameter set.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterSet {
    /// Short name, e.g. `nmc-pouch`.
    pub name: String,
    /// One line on where the values come from.
    pub description: String,
    /// Whole-cell parameters.
    pub cell: CellParams,
    /// Negative electrode.
    pub anode: ElectrodeParams,
    /// Separator.
    pub separator: SeparatorParams,
    /// Positive electrode.
    pub cathode: ElectrodeParams,
    /// Electrolyte.
    pub electrolyte: ElectrolyteParams,
    /// Defects of the copied reference code to re-introduce (none by default).
    pub reference_code_defects: ReferenceCodeDefects,
    /// Which form each output equation takes (the paper's SPMeT by default).
    pub model_form: ModelForm,
    /// Side reactions that age the cell as it runs (off by default).
    pub degradation: DegradationParams,
}

impl ParameterSet {
    /// A built-in parameter set by name.
    pub fn builtin(name: &str) -> Result<Self, ParamError> {
        match name {
            "nmc-pouch" => Self::from_toml(NMC_POUCH_TOML),
            other => Err(ParamError::UnknownSet(crate::quote::quote(other))),
        }
    }

    /// The paper's cell, `nmc-pouch`.
    pub fn nmc_pouch() -> Self {
        Self::builtin("nmc-pouch").expect("the built-in parameter file is valid")
    }

    /// Parses and validates a parameter set from TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ParamError> {
        let file: FileSet = toml::from_str(text).map_err(|e| syntax_error(text, &e))?;
        let set = Self {
            name: file.name,
            description: file.description,
            cell: file.cell,
            anode: electrode(file.anode, "anode")?,
            separator: file.separator,
            cathode: electrode(file.cathode, "cathode")?,
            electrolyte: electrolyte(file.electrolyte)?,
            reference_code_defects: file.reference_code_defects,
            model_form: file.model_form,
            degradation: file.degradation,
        };
        set.validate()?;
        Ok(set)
    }

    /// Reads a parameter set from a TOML file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ParamError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ParamError::Syntax(format!("cannot read {}: {e}", path.display())))?;
        Self::from_toml(&text)
    }

    /// The Bruggeman exponent of each region's electrolyte: anode, separator, cathode.
    pub fn bruggeman_exponents(&self) -> [f64; 3] {
        let b = self.electrolyte.bruggeman;
        [
            self.anode.bruggeman.unwrap_or(b),
            self.separator.bruggeman.unwrap_or(b),
            self.cathode.bruggeman.unwrap_or(b),
        ]
    }

    /// Reads a parameter set from a file: BPX JSON when its name ends in `.json`, else the
    /// project's TOML.
    pub fn from_any_file(path: &std::path::Path) -> Result<Self, ParamError> {
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"))
        {
            Self::from_bpx_file(path)
        } else {
            Self::from_file(path)
        }
    }

    /// Capacity of the anode stoichiometry window, A h.
    pub fn anode_window_capacity_ah(&self) -> f64 {
        let a = &self.anode;
        a.solid_fraction
            * a.thickness_m
            * self.cell.area_m2
            * a.max_concentration_mol_m3
            * (a.stoich_soc1 - a.stoich_soc0).abs()
            * FARADAY_C_MOL
            / 3600.0
    }

    fn validate(&self) -> Result<(), ParamError> {
        self.degradation
            .validate()
            .map_err(|(field, reason)| invalid(&format!("degradation.{field}"), reason))?;
        let c = &self.cell;
        positive("cell.area_m2", c.area_m2)?;
        positive("cell.lithium_inventory_mol", c.lithium_inventory_mol)?;
        positive("cell.mass_kg", c.mass_kg)?;
        positive("cell.heat_capacity_j_kg_k", c.heat_capacity_j_kg_k)?;
        if c.thermal_resistance_k_w.is_nan() || c.thermal_resistance_k_w <= 0.0 {
            return Err(invalid(
                "cell.thermal_resistance_k_w",
                format!(
                    "must be > 0 (inf for an adiabatic cell), got {}",
                    c.thermal_resistance_k_w
                ),
            ));
        }
        non_negative("cell.contact_resistance_ohm", c.contact_resistance_ohm)?;
        positive("cell.reference_temp_k", c.reference_temp_k)?;
        positive("cell.one_c_current_a", c.one_c_current_a)?;
        fraction(
            "cell.charge_transfer_coefficient",
            c.charge_transfer_coefficient,
        )?;
        positive("separator.thickness_m", self.separator.thickness_m)?;
        if let Some(b) = self.separator.bruggeman {
            positive("separator.bruggeman", b)?;
        }
        fraction(
            "separator.electrolyte_fraction",
            self.separator.electrolyte_fraction,
        )?;
        for (name, e) in [("anode", &self.anode), ("cathode", &self.cathode)] {
            let f = |field: &str| format!("{name}.{field}");
            positive(&f("thickness_m"), e.thickness_m)?;
            positive(&f("particle_radius_m"), e.particle_radius_m)?;
            fraction(&f("solid_fraction"), e.solid_fraction)?;
            fraction(&f("electrolyte_fraction"), e.electrolyte_fraction)?;
            if e.solid_fraction + e.electrolyte_fraction > 1.0 {
                return Err(invalid(
                    &f("solid_fraction"),
                    format!(
                        "solid plus electrolyte fractions exceed 1 ({} + {})",
                        e.solid_fraction, e.electrolyte_fraction
                    ),
                ));
            }
            positive(&f("diffusivity_ref_m2_s"), e.diffusivity_ref_m2_s)?;
            non_negative(
                &f("diffusivity_activation_j_mol"),
                e.diffusivity_activation_j_mol,
            )?;
            positive(&f("rate_constant_ref"), e.rate_constant_ref)?;
            non_negative(&f("rate_activation_j_mol"), e.rate_activation_j_mol)?;
            positive(&f("max_concentration_mol_m3"), e.max_concentration_mol_m3)?;
            fraction(&f("stoich_soc0"), e.stoich_soc0)?;
            fraction(&f("stoich_soc1"), e.stoich_soc1)?;
            if e.stoich_soc0 == e.stoich_soc1 {
                return Err(invalid(
                    &f("stoich_soc1"),
                    "equals stoich_soc0: empty window",
                ));
            }
            non_negative(&f("film_resistance_ohm_m2"), e.film_resistance_ohm_m2)?;
            if let Some(b) = e.bruggeman {
                positive(&f("bruggeman"), b)?;
            }
            if let Some(sigma) = e.solid_conductivity_s_m {
                positive(&f("solid_conductivity_s_m"), sigma)?;
            }
            non_negative(&f("solid_bruggeman"), e.solid_bruggeman)?;
            if let Some(d) = &e.diffusivity_of_stoichiometry {
                let values = match d {
                    StoichiometryFunction::Constant(v) => std::slice::from_ref(v),
                    StoichiometryFunction::Table(t) => t.y(),
                };
                if let Some(&bad) = values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                    return Err(invalid(
                        &f("diffusivity_m2_s"),
                        format!("must be a finite number > 0 everywhere, got {bad}"),
                    ));
                }
            }
            if let Some(StoichiometryFunction::Constant(v)) = &e.entropic_coefficient_v_k {
                if !v.is_finite() {
                    return Err(invalid(&f("entropic_coefficient_v_k"), "is not finite"));
                }
            }
        }
        let el = &self.electrolyte;
        positive(
            "electrolyte.initial_concentration_mol_m3",
            el.initial_concentration_mol_m3,
        )?;
        fraction("electrolyte.transference_number", el.transference_number)?;
        positive("electrolyte.bruggeman", el.bruggeman)?;
        non_negative(
            "electrolyte.diffusivity_activation_j_mol",
            el.diffusivity_activation_j_mol,
        )?;
        non_negative(
            "electrolyte.conductivity_activation_j_mol",
            el.conductivity_activation_j_mol,
        )?;
        // The correlations must give physical values at the initial state.
        let (c0, t_ref, tp) = (
            el.initial_concentration_mol_m3,
            c.reference_temp_k,
            el.transference_number,
        );
        for (field, prop) in [
            ("electrolyte.diffusivity", &el.diffusivity),
            ("electrolyte.conductivity", &el.conductivity),
            ("electrolyte.thermodynamic_factor", &el.thermodynamic_factor),
        ] {
            positive(field, prop.eval(c0, t_ref, tp, t_ref))
                .map_err(|_| invalid(field, "is not positive at the initial concentration"))?;
        }
        Ok(())
    }
}

fn positive(field: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be a finite number > 0, got {v}"),
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be a finite number >= 0, got {v}"),
        ))
    }
}

fn fraction(field: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 && v < 1.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must lie strictly between 0 and 1, got {v}"),
        ))
    }
}

/// A function of stoichiometry from a parameter file: a number or a table `{ stoichiometry,
/// value }`.
fn stoichiometry_function(
    spec: CorrelationSpec,
    field: &str,
) -> Result<StoichiometryFunction, ParamError> {
    match spec {
        CorrelationSpec::Constant(v) => Ok(StoichiometryFunction::Constant(v)),
        CorrelationSpec::StoichiometryTable {
            stoichiometry,
            value,
        } => Ok(StoichiometryFunction::Table(
            Table::new(stoichiometry, value).map_err(|r| invalid(field, r))?,
        )),
        _ => Err(invalid(
            field,
            "expected a number or a table `{ stoichiometry = [...], value = [...] }`",
        )),
    }
}

fn electrode(e: FileElectrode, name: &str) -> Result<ElectrodeParams, ParamError> {
    let diffusivity_of_stoichiometry = e
        .diffusivity_m2_s
        .map(|d| stoichiometry_function(d, &format!("{name}.diffusivity_m2_s")))
        .transpose()?;
    let entropic_coefficient_v_k = e
        .entropic_coefficient_v_k
        .map(|d| stoichiometry_function(d, &format!("{name}.entropic_coefficient_v_k")))
        .transpose()?;
    let field = format!("{name}.ocp");
    let ocp = match e.ocp {
        CorrelationSpec::Named(n) => Ocp::named(&n).ok_or_else(|| {
            invalid(
                &field,
                format!(
                    "unknown correlation `{n}`; built-in: {}",
                    Ocp::NAMES.join(", ")
                ),
            )
        })?,
        CorrelationSpec::OcpTable {
            stoichiometry,
            potential_v,
        } => Ocp::Table(Table::new(stoichiometry, potential_v).map_err(|r| invalid(&field, r))?),
        _ => {
            return Err(invalid(
                &field,
                "an OCP is a built-in name or a table with `stoichiometry` and `potential_v`",
            ))
        }
    };
    Ok(ElectrodeParams {
        thickness_m: e.thickness_m,
        particle_radius_m: e.particle_radius_m,
        solid_fraction: e.solid_fraction,
        electrolyte_fraction: e.electrolyte_fraction,
        diffusivity_ref_m2_s: e.diffusivity_ref_m2_s,
        diffusivity_activation_j_mol: e.diffusivity_activation_j_mol,
        rate_constant_ref: e.rate_constant_ref,
        rate_activation_j_mol: e.rate_activation_j_mol,
        max_concentration_mol_m3: e.max_concentration_mol_m3,
        stoich_soc0: e.stoich_soc0,
        stoich_soc1: e.stoich_soc1,
        film_resistance_ohm_m2: e.film_resistance_ohm_m2,
        ocp,
        diffusivity_of_stoichiometry,
        entropic_coefficient_v_k,
        bruggeman: e.bruggeman,
        solid_conductivity_s_m: e.solid_conductivity_s_m,
        solid_bruggeman: e.solid_bruggeman,
    })
}

fn property(
    spec: CorrelationSpec,
    kind: PropertyKind,
    field: &str,
) -> Result<ElectrolyteProperty, ParamError> {
    match spec {
        CorrelationSpec::Named(n) => ElectrolyteProperty::named(kind, &n).ok_or_else(|| {
            invalid(
                field,
                format!(
                    "unknown correlation `{n}`; built-in: {}",
                    kind.names().join(", ")
                ),
            )
        }),
        CorrelationSpec::PropertyTable {
            concentration_mol_m3,
            value,
        } => Ok(ElectrolyteProperty::Table(
            Table::new(concentration_mol_m3, value).map_err(|r| invalid(field, r))?,
        )),
        CorrelationSpec::Constant(v) => Ok(ElectrolyteProperty::Constant(v)),
        _ => Err(invalid(
            field,
            "a property is a number, a built-in name or a table with `concentration_mol_m3` and `value`",
        )),
    }
}

fn electrolyte(e: FileElectrolyte) -> Result<ElectrolyteParams, ParamError> {
    Ok(ElectrolyteParams {
        initial_concentration_mol_m3: e.initial_concentration_mol_m3,
        transference_number: e.transference_number,
        bruggeman: e.bruggeman,
        diffusivity: property(
            e.diffusivity,
            PropertyKind::Diffusivity,
            "electrolyte.diffusivity",
        )?,
        diffusivity_activation_j_mol: e.diffusivity_activation_j_mol,
        conductivity: property(
            e.conductivity,
            PropertyKind::Conductivity,
            "electrolyte.conductivity",
        )?,
        conductivity_activation_j_mol: e.conductivity_activation_j_mol,
        thermodynamic_factor: property(
            e.thermodynamic_factor,
            PropertyKind::ThermodynamicFactor,
            "electrolyte.thermodynamic_factor",
        )?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_capacity_matches_reference() {
        let p = ParameterSet::nmc_pouch();
        // spmet.md: 61.956 Ah from the anode window.
        assert!((p.anode_window_capacity_ah() - 61.956).abs() < 1e-3);
        assert!((p.cell.one_c_current_a - p.anode_window_capacity_ah()).abs() < 1e-3);
    }

    #[test]
    fn bad_value_names_field() {
        let text = NMC_POUCH_TOML.replace("thickness_m = 84.0e-6", "thickness_m = -84.0e-6");
        let err = ParameterSet::from_toml(&text).unwrap_err().to_string();
        assert!(
            err.contains("anode.thickness_m") && err.contains("> 0"),
            "{err}"
        );
    }

    #[test]
    fn unknown_field_is_named() {
        let text = NMC_POUCH_TOML.replace("mass_kg", "mass_g");
        let err = ParameterSet::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains("mass_g"), "{err}");
    }

    #[test]
    fn reference_code_defects_are_off_unless_asked_for() {
        let p = ParameterSet::nmc_pouch();
        assert!(!p.reference_code_defects.cathode_uses_anode_diffusivity);
        assert!(!p.reference_code_defects.ohmic_drop_as_plus_r_el_i);
        // Not even spelled out as `false`: the built-in set must not mention them at all.
        assert!(!NMC_POUCH_TOML.contains("reference_code_defects"));
        let text = format!(
            "{NMC_POUCH_TOML}\n[reference_code_defects]\n\
             cathode_uses_anode_diffusivity = true\nohmic_drop_as_plus_r_el_i = true\n"
        );
        let d = ParameterSet::from_toml(&text)
            .unwrap()
            .reference_code_defects;
        assert!(d.cathode_uses_anode_diffusivity && d.ohmic_drop_as_plus_r_el_i);
    }

    #[test]
    fn a_syntax_error_in_a_huge_file_is_short_and_keeps_line_column_and_field() {
        // 8 MiB: a comment line of 8 MiB, then an unknown field on the line after.
        let text = format!(
            "# {}\n{}",
            "x".repeat(8 << 20),
            NMC_POUCH_TOML.replace("mass_kg", "mass_g")
        );
        let err = ParameterSet::from_toml(&text).unwrap_err().to_string();
        assert!(err.len() < 1024, "{} bytes", err.len());
        assert!(err.contains("mass_g") && err.contains("column"), "{err}");
        let line = 2 + NMC_POUCH_TOML
            .lines()
            .position(|l| l.contains("mass_kg"))
            .unwrap();
        assert!(err.contains(&format!("line {line},")), "{err}");
        // One huge line with a bad value: the message quotes at most 120 characters of it.
        let text = format!("name = \"{}\" oops", "y".repeat(8 << 20));
        let err = ParameterSet::from_toml(&text).unwrap_err().to_string();
        assert!(err.len() < 1024 && err.contains("line 1, column"), "{err}");
    }

    #[test]
    fn unknown_reference_code_defect_is_named() {
        let text =
            format!("{NMC_POUCH_TOML}\n[reference_code_defects]\nohmic_drop_no_area = true\n");
        let err = ParameterSet::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains("ohmic_drop_no_area"), "{err}");
    }

    #[test]
    fn unknown_correlation_is_named() {
        let text = NMC_POUCH_TOML.replace("\"nmc-lgc\"", "\"lfp\"");
        let err = ParameterSet::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains("cathode.ocp") && err.contains("lfp"), "{err}");
    }

    #[test]
    fn ocp_table_loads_and_interpolates() {
        let text = NMC_POUCH_TOML.replace(
            "ocp = \"graphite-lgc\"",
            "ocp = { stoichiometry = [0.0, 1.0], potential_v = [1.0, 0.0] }",
        );
        let p = ParameterSet::from_toml(&text).unwrap();
        assert!((p.anode.ocp.potential_v(0.25) - 0.75).abs() < 1e-12);
    }

    #[test]
    fn unsorted_table_is_rejected_with_field() {
        let text = NMC_POUCH_TOML.replace(
            "conductivity = \"lgc-fit\"",
            "conductivity = { concentration_mol_m3 = [1000.0, 500.0], value = [1.0, 0.5] }",
        );
        let err = ParameterSet::from_toml(&text).unwrap_err().to_string();
        assert!(
            err.contains("electrolyte.conductivity") && err.contains("increase"),
            "{err}"
        );
    }
}
