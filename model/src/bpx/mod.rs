//! BPX (Battery Parameter eXchange, JSON) import and export of parameter sets.
//!
//! [`ParameterSet::from_bpx_json`] reads BPX 0.x (temperatures in `Cell`, the initial
//! concentration in `Electrolyte`) and 1.0 to 1.1.x (a `State` section), with `Header.BPX`
//! a string or (deprecated) a number, of model type `SPMe` or `DFN`: an `SPM` file has no
//! electrolyte or separator, which the SPMeT needs, and is refused. Every field is checked
//! and an error names it by its JSON path, e.g. `Parameterisation.Negative electrode.OCP
//! [V]`: a missing field, an unknown one (BPX forbids extra keys; the unit is part of the
//! key, so `Thickness [mm]` is an unknown field, reported with the key it should be), a
//! number out of range, a blended electrode, OCP hysteresis, a non-zero degradation state,
//! and any `User-defined` field but battery-sim's own (`battery-sim: ...`, see
//! [`USER_THERMODYNAMIC_FACTOR`] and its siblings).
//!
//! # Mapping (as PyBaMM 26.10's `create_from_bpx` reads BPX)
//!
//! | BPX | model |
//! |---|---|
//! | `Electrode area` x `Number of electrode pairs` | `cell.area_m2` |
//! | `Density` x `Volume`; `Specific heat capacity` | `cell.mass_kg`; `cell.heat_capacity_j_kg_k` |
//! | 1 / (`State...Heat transfer coefficient` x `External surface area`) | `cell.thermal_resistance_k_w` (h = 0 or absent: adiabatic, `inf`) |
//! | `Nominal cell capacity [A.h]` | `cell.one_c_current_a` (the current of 1C, A) |
//! | `Reference temperature` | `cell.reference_temp_k` |
//! | (fixed) | `cell.charge_transfer_coefficient` = 0.5 |
//! | `Porosity` | `electrolyte_fraction` of the region |
//! | `Transport efficiency` B | `bruggeman` b = ln B / ln eps of the region |
//! | `Surface area per unit volume` a | `solid_fraction` = a R / 3 |
//! | `Conductivity` (already effective) | `solid_conductivity_s_m`, `solid_bruggeman` = 0 |
//! | `Minimum`/`Maximum stoichiometry` | negative: SOC 0 / SOC 1; positive: SOC 1 / SOC 0 |
//! | both windows at SOC 1 | `cell.lithium_inventory_mol` = sum of eps_s L A c_max theta(SOC 1) |
//! | `Reaction rate constant` k | `rate_constant_ref` = F k / (c_max sqrt(c_e0)) |
//! | `State...Initial electrolyte concentration` (default 1000) | `electrolyte.initial_concentration_mol_m3` = c_e0 |
//! | `Diffusivity` (particle), a function of theta | `diffusivity_ref_m2_s` (a number) or `diffusivity_of_stoichiometry` |
//! | `OCP`, `Entropic change coefficient` | `ocp` (a table), `entropic_coefficient_v_k` |
//! | electrolyte `Diffusivity`, `Conductivity`, activation energies, `Cation transference number` | the same fields |
//! | (BPX assumes an ideal electrolyte) | `thermodynamic_factor` = 1 |
//!
//! Absent activation energies are 0. The lumped model needs `Density`, `Volume`,
//! `Specific heat capacity` and `Reference temperature` (PyBaMM needs the last too), so
//! they are required here. The model form is the default. F is the model's own
//! ([`crate::params::FARADAY_C_MOL`]). What a file says that a parameter set does not hold
//! (cut-off voltages, initial SOC and temperatures, ambient temperature) is in
//! [`BpxFile::conditions`].
//!
//! # Functions
//!
//! A function is a number, a table `{"x": [...], "y": [...]}` (sorted by x and extended
//! linearly beyond its ends, as PyBaMM does: [`Table::extrapolated`]) or an expression
//! string. The expression parser is our own ([`expr`]): the maintained expression crates
//! (exmex, evalexpr) bind unary minus tighter than power, so that `-x^2 = x^2`, while a
//! BPX expression is Python, where `**` is right-associative and binds tighter than unary
//! minus (`-x**2 = -(x**2)`) and `/` is true division. Only `exp`, `tanh` and `cosh` may
//! be called (all that BPX and PyBaMM put in scope). Each expression is compiled at load
//! time to a checked uniform table over its domain ([`functions`]): stoichiometry [0, 1]
//! for OCPs, entropic coefficients and particle diffusivities, concentration [0, 8192]
//! mol/m^3 for electrolyte properties; an end where the expression is not finite moves
//! 2^-20 of the span inside. The table must match the expression at every interval's
//! midpoint within 1e-5 V + 1e-5 |U| (OCP), 1e-7 V/K + 1e-4 relative (entropic) or 1e-4
//! relative (properties, floored at 1e-4 of the value at θ = 0.5 or c = 1000 mol/m^3, and
//! at 1e-2 of it below 10 mol/m^3, where a √c term has an unbounded slope), with 1025 to
//! 65537 points (a mixed tolerance for the OCP because files hold OCPs of 50 V and more
//! at θ = 0). An expression that is NaN or infinite anywhere there, or not positive where
//! it must be (diffusivities, conductivities; a property may vanish at c = 0), is refused,
//! and so is one that costs more than 5e7 operations to tabulate.
//!
//! # Export
//!
//! [`ParameterSet::to_bpx_json`] writes BPX 1.1 (`Model` "SPMe", a `State` section) and
//! says what BPX cannot say for the set. Built-in closed forms go out as expressions where
//! BPX can say them (graphite-lgc, lgc-fit, Valoen-Reimers at T_ref), else as tables
//! (nmc-lgc: BPX has no sin or cos). The geometry that BPX asks for and a set does not
//! have is chosen so that the set's values read back exactly: a nominal `Volume` (a power
//! of two near mass / 2000 kg/m^3) with `Density` = mass / Volume, a nominal `External
//! surface area` with h = 1 / (R_th A), `Number of electrode pairs` 1. Each derived value
//! (B, a, k, h) is the float nearest the inverse that the reader maps exactly back, so a
//! set read from BPX and written again reads back equal, to the bit.
//! [`BpxFile::to_bpx_json`] does better for a set read from a file: it copies the file's
//! own values (expressions verbatim) wherever the set still holds what they gave.

pub mod expr;
pub mod functions;
mod read;
mod write;

pub use expr::{Expression, MAX_EXPRESSION_BYTES, MAX_EXPRESSION_DEPTH, MAX_EXPRESSION_OPERATIONS};
pub use read::{DEFAULT_INITIAL_CONCENTRATION_MOL_M3, MAX_BPX_BYTES};
pub use write::{NOMINAL_DENSITY_KG_M3, NO_DROP_CONDUCTIVITY_S_M, WRITTEN_BPX_VERSION};

#[cfg(doc)]
use crate::correlations::Table;
use crate::params::{ParamError, ParameterSet};
use serde_json::Value;

/// The error of a field of a file or a set, with the reason.
fn invalid(field: &str, reason: impl Into<String>) -> ParamError {
    ParamError::Invalid {
        field: field.to_string(),
        reason: reason.into(),
    }
}

/// `User-defined` key of the electrolyte's thermodynamic factor: a number, table or
/// expression in the concentration (mol/m^3).
pub const USER_THERMODYNAMIC_FACTOR: &str = "battery-sim: thermodynamic factor";
/// `User-defined` key of the cell's contact resistance, Ohm.
pub const USER_CONTACT_RESISTANCE: &str = "battery-sim: contact resistance [Ohm]";
/// `User-defined` keys of the SEI film resistances (negative, positive), Ohm m^2.
pub const USER_FILM_RESISTANCE: [&str; 2] = [
    "battery-sim: negative electrode film resistance [Ohm.m2]",
    "battery-sim: positive electrode film resistance [Ohm.m2]",
];

/// `User-defined` keys of the side reactions' laws (PyBaMM takes laws as model options, not
/// parameters): `none`, or a name of `SeiLaw`, `PlatingLaw`, `PlatingSite`. The laws' numbers
/// go under PyBaMM's own names (`DegradationParams::pybamm_numbers`).
pub const USER_DEGRADATION_LAWS: [&str; 3] = [
    "battery-sim: SEI law",
    "battery-sim: lithium plating law",
    "battery-sim: lithium plating site",
];

/// What a BPX file says about operating the cell, which a parameter set does not hold.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BpxConditions {
    /// `Lower voltage cut-off [V]`.
    pub lower_cutoff_v: f64,
    /// `Upper voltage cut-off [V]`.
    pub upper_cutoff_v: f64,
    /// `Initial state-of-charge` (1.x), if given.
    pub initial_soc: Option<f64>,
    /// `Initial temperature [K]`, if given.
    pub initial_temp_k: Option<f64>,
    /// `Ambient temperature [K]`, if given.
    pub ambient_temp_k: Option<f64>,
}

/// A parameter set read from a BPX file, with what else the file says and the file itself,
/// to write back what it read.
#[derive(Debug, Clone)]
pub struct BpxFile {
    set: ParameterSet,
    conditions: BpxConditions,
    notes: Vec<String>,
    /// The file, in the 1.x layout.
    source: Value,
}

impl BpxFile {
    /// Reads and checks a BPX text.
    pub fn from_json(text: &str) -> Result<Self, ParamError> {
        let r = read::read(text)?;
        Ok(Self {
            set: r.set,
            conditions: r.conditions,
            notes: r.notes,
            source: r.source,
        })
    }

    /// Reads and checks a BPX file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ParamError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ParamError::Syntax(format!("cannot read {}: {e}", path.display())))?;
        Self::from_json(&text)
    }

    /// The parameter set.
    pub fn set(&self) -> &ParameterSet {
        &self.set
    }

    /// The parameter set, consuming the file.
    pub fn into_set(self) -> ParameterSet {
        self.set
    }

    /// The cut-off voltages and the state the file starts the cell in.
    pub fn conditions(&self) -> &BpxConditions {
        &self.conditions
    }

    /// What the file says that the model does not use.
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// `set` as BPX 1.1, with the warnings of [`ParameterSet::to_bpx_json`]: every field
    /// whose set values are still those this file gave is written as the file wrote it
    /// (expressions verbatim), the rest afresh. The result is read back and must give
    /// `set`; where copying numbers would not, only the functions and texts are copied,
    /// and where that would not either, everything is written afresh.
    pub fn to_bpx_json(&self, set: &ParameterSet) -> Result<(String, Vec<String>), ParamError> {
        for tier in [write::Tier::All, write::Tier::Functions] {
            let original = write::Original {
                set: &self.set,
                source: &self.source,
                tier,
            };
            let (text, warnings) = write::write(set, Some(original))?;
            if read::read(&text).is_ok_and(|r| r.set == *set) {
                return Ok((text, warnings));
            }
        }
        write::write(set, None)
    }
}

impl ParameterSet {
    /// Reads and checks a parameter set from BPX JSON text (see [`crate::bpx`]).
    pub fn from_bpx_json(text: &str) -> Result<Self, ParamError> {
        BpxFile::from_json(text).map(BpxFile::into_set)
    }

    /// Reads a parameter set from a BPX file.
    pub fn from_bpx_file(path: &std::path::Path) -> Result<Self, ParamError> {
        BpxFile::from_file(path).map(BpxFile::into_set)
    }

    /// The set as BPX 1.1 JSON text, and what BPX cannot say for it (the warnings).
    ///
    /// Refused for a charge-transfer coefficient other than 0.5, which BPX fixes. A set
    /// read from BPX reads back equal to the bit; tables stand for the expressions it was
    /// read from (see [`BpxFile::to_bpx_json`] to keep them).
    pub fn to_bpx_json(&self) -> Result<(String, Vec<String>), ParamError> {
        write::write(self, None)
    }
}
