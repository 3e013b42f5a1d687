//! Reading a BPX file into a [`ParameterSet`]: the layout, every field's checks, and the
//! mapping onto the model (see the module doc of [`super`] for the mapping).

use super::expr::Expression;
use super::functions::{table_from_points, tabulate_expression, Domain, Quantity};
use super::{
    BpxConditions, USER_CONTACT_RESISTANCE, USER_FILM_RESISTANCE, USER_THERMODYNAMIC_FACTOR,
};
use crate::correlations::{ElectrolyteProperty, Ocp, StoichiometryFunction, Table};
use crate::forms::ModelForm;
use crate::params::{
    CellParams, ElectrodeParams, ElectrolyteParams, ParamError, ParameterSet, ReferenceCodeDefects,
    SeparatorParams, FARADAY_C_MOL,
};
use serde_json::{Map, Value};

/// The largest BPX text accepted, bytes (a file of five 65537-point tables is about 8 MiB).
pub const MAX_BPX_BYTES: usize = 32 << 20;

/// The initial electrolyte concentration when a file gives none, mol/m^3 (PyBaMM's default).
pub const DEFAULT_INITIAL_CONCENTRATION_MOL_M3: f64 = 1000.0;

/// The two layouts of a BPX file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Layout {
    /// BPX 0.x: temperatures in Cell, the initial concentration in Electrolyte, no State.
    V0,
    /// BPX 1.x: a State section.
    V1,
}

/// A file read: the set, what else the file says, and the file itself in the 1.x layout.
pub(super) struct Read {
    pub set: ParameterSet,
    pub conditions: BpxConditions,
    pub notes: Vec<String>,
    /// The file's JSON with the 0.x fields moved to where 1.x has them.
    pub source: Value,
}

pub(super) fn invalid(field: &str, reason: impl Into<String>) -> ParamError {
    ParamError::Invalid {
        field: field.to_string(),
        reason: reason.into(),
    }
}

/// One JSON object of the file and its dotted path.
#[derive(Clone)]
struct Obj<'a> {
    path: String,
    map: &'a Map<String, Value>,
}

impl<'a> Obj<'a> {
    fn at(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{}", self.path, key)
        }
    }

    /// Refuses any key not in `allowed`, with a hint when it differs only in its unit or
    /// case, or when `moved` knows it from the other layout.
    fn keys(
        &self,
        allowed: &[&str],
        moved: &dyn Fn(&str) -> Option<String>,
    ) -> Result<(), ParamError> {
        for key in self.map.keys() {
            if allowed.contains(&key.as_str()) {
                continue;
            }
            let field = self.at(key);
            let shown = crate::quote::quote(key);
            if let Some(reason) = moved(key) {
                return Err(invalid(
                    &field,
                    format!("unknown field `{shown}`: {reason}"),
                ));
            }
            let base = |k: &str| k.split(" [").next().unwrap_or(k).trim().to_string();
            let reason = if let Some(e) = allowed.iter().find(|a| base(a) == base(key)) {
                format!(
                    "unknown field `{shown}`; expected `{e}` (BPX writes the unit into the key)"
                )
            } else if let Some(e) = allowed.iter().find(|a| a.eq_ignore_ascii_case(key)) {
                format!("unknown field `{shown}`; expected `{e}` (keys are case-sensitive)")
            } else {
                let list = allowed
                    .iter()
                    .map(|a| format!("`{a}`"))
                    .collect::<Vec<_>>()
                    .join(", ");
                format!("unknown field `{shown}`; BPX allows here: {list}")
            };
            return Err(invalid(&field, reason));
        }
        Ok(())
    }

    /// The value at `key`; an absent key and `null` are both `None`.
    fn get(&self, key: &str) -> Option<&'a Value> {
        self.map.get(key).filter(|v| !v.is_null())
    }

    fn opt_number(&self, key: &str) -> Result<Option<f64>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => number_value(v, &self.at(key)).map(Some),
        }
    }

    fn number(&self, key: &str) -> Result<f64, ParamError> {
        self.opt_number(key)?.ok_or_else(|| missing(&self.at(key)))
    }

    fn opt_object(&self, key: &str) -> Result<Option<Obj<'a>>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::Object(map)) => Ok(Some(Obj {
                path: self.at(key),
                map,
            })),
            Some(other) => Err(invalid(
                &self.at(key),
                format!("expected an object, got {}", kind(other)),
            )),
        }
    }

    fn object(&self, key: &str) -> Result<Obj<'a>, ParamError> {
        self.opt_object(key)?.ok_or_else(|| missing(&self.at(key)))
    }

    fn opt_string(&self, key: &str) -> Result<Option<&'a str>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::String(s)) => Ok(Some(s)),
            Some(other) => Err(invalid(
                &self.at(key),
                format!("expected a string, got {}", kind(other)),
            )),
        }
    }
}

fn missing(field: &str) -> ParamError {
    invalid(field, "missing field")
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn number_value(v: &Value, field: &str) -> Result<f64, ParamError> {
    match v.as_f64() {
        Some(x) if v.is_number() && x.is_finite() => Ok(x),
        Some(x) if v.is_number() => Err(invalid(field, format!("is not a finite number: {x}"))),
        _ => Err(invalid(
            field,
            format!("expected a number, got {}", kind(v)),
        )),
    }
}

fn positive(field: &str, v: f64) -> Result<f64, ParamError> {
    if v > 0.0 {
        Ok(v)
    } else {
        Err(invalid(field, format!("must be > 0, got {v}")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<f64, ParamError> {
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(invalid(field, format!("must be >= 0, got {v}")))
    }
}

fn fraction(field: &str, v: f64) -> Result<f64, ParamError> {
    if v > 0.0 && v < 1.0 {
        Ok(v)
    } else {
        Err(invalid(
            field,
            format!("must lie strictly between 0 and 1, got {v}"),
        ))
    }
}

/// A temperature: within the model's range (a value in °C would be far below it).
fn kelvin(field: &str, v: f64) -> Result<f64, ParamError> {
    let (lo, hi) = crate::spmet::TEMP_RANGE_K;
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(invalid(
            field,
            format!("must lie in the model's range [{lo}, {hi}] K, got {v}"),
        ))
    }
}

/// An activation energy: optional (0 when absent) and, for the model, not negative.
fn activation(obj: &Obj, key: &str) -> Result<f64, ParamError> {
    let v = obj.opt_number(key)?.unwrap_or(0.0);
    non_negative(&obj.at(key), v)
}

/// A function value read and compiled: a constant, or a table (from the file's table or
/// its expression).
pub(super) enum Function {
    Constant(f64),
    Table(Table),
}

fn function(
    obj: &Obj,
    key: &str,
    quantity: Quantity,
    domain: Domain,
) -> Result<Option<Function>, ParamError> {
    let field = obj.at(key);
    let Some(v) = obj.get(key) else {
        return Ok(None);
    };
    function_value(v, &field, quantity, domain).map(Some)
}

pub(super) fn function_value(
    v: &Value,
    field: &str,
    quantity: Quantity,
    domain: Domain,
) -> Result<Function, ParamError> {
    match v {
        Value::Number(_) => {
            let c = number_value(v, field)?;
            if quantity == Quantity::Positive && c <= 0.0 {
                return Err(invalid(field, format!("must be > 0, got {c}")));
            }
            Ok(Function::Constant(c))
        }
        Value::String(s) => {
            let expr = Expression::parse(s).map_err(|e| {
                invalid(field, format!("expression `{}`: {e}", crate::quote::quote(s)))
            })?;
            let (table, _) = tabulate_expression(&expr, quantity, domain).map_err(|e| {
                invalid(field, format!("expression `{}` {e}", crate::quote::quote(s)))
            })?;
            Ok(Function::Table(table))
        }
        Value::Object(map) => {
            let obj = Obj {
                path: field.to_string(),
                map,
            };
            obj.keys(&["x", "y"], &|_| None)?;
            let column = |key: &str| -> Result<Vec<f64>, ParamError> {
                match obj.get(key) {
                    None => Err(missing(&obj.at(key))),
                    Some(Value::Array(items)) => {
                        if items.len() > super::functions::MAX_TABLE_POINTS {
                            return Err(invalid(
                                &obj.at(key),
                                format!(
                                    "has {} points; at most {} are accepted",
                                    items.len(),
                                    super::functions::MAX_TABLE_POINTS
                                ),
                            ));
                        }
                        items
                            .iter()
                            .enumerate()
                            .map(|(i, item)| number_value(item, &format!("{}[{i}]", obj.at(key))))
                            .collect()
                    }
                    Some(other) => Err(invalid(
                        &obj.at(key),
                        format!("expected an array of numbers, got {}", kind(other)),
                    )),
                }
            };
            let (x, y) = (column("x")?, column("y")?);
            let table = table_from_points(x, y, quantity, domain).map_err(|e| invalid(field, e))?;
            Ok(Function::Table(table))
        }
        other => Err(invalid(
            field,
            format!(
                "expected a number, an expression string or a table {{\"x\": [...], \"y\": [...]}}, got {}",
                kind(other)
            ),
        )),
    }
}

fn stoichiometry_function(f: Function) -> StoichiometryFunction {
    match f {
        Function::Constant(c) => StoichiometryFunction::Constant(c),
        Function::Table(t) => StoichiometryFunction::Table(t),
    }
}

fn electrolyte_property(f: Function) -> ElectrolyteProperty {
    match f {
        Function::Constant(c) => ElectrolyteProperty::Constant(c),
        Function::Table(t) => ElectrolyteProperty::Table(t),
    }
}

/// The file's format version: (major, minor).
fn version(header: &Obj) -> Result<(u64, u64), ParamError> {
    let field = header.at("BPX");
    let text = match header.get("BPX") {
        None => return Err(missing(&field)),
        Some(Value::String(s)) => s.clone(),
        // A float is deprecated but accepted, as `bpx` accepts it: 0.4 is "0.4".
        Some(v @ Value::Number(_)) => {
            let x = number_value(v, &field)?;
            if !(0.0..1e6).contains(&x) {
                return Err(invalid(&field, format!("is not a BPX version: {x}")));
            }
            format!("{x:.1}")
        }
        Some(other) => {
            return Err(invalid(
                &field,
                format!("expected a version string, got {}", kind(other)),
            ))
        }
    };
    let parts: Vec<&str> = text.split('.').collect();
    let parsed: Option<Vec<u64>> = if (2..=3).contains(&parts.len()) {
        parts
            .iter()
            .map(|p| {
                (!p.is_empty() && p.len() <= 6 && p.bytes().all(|b| b.is_ascii_digit()))
                    .then(|| p.parse().ok())
                    .flatten()
            })
            .collect()
    } else {
        None
    };
    let Some(parsed) = parsed else {
        return Err(invalid(
            &field,
            format!(
                "`{}` is not a version of the form X.Y or X.Y.Z",
                crate::quote::quote(&text)
            ),
        ));
    };
    let (major, minor) = (parsed[0], parsed[1]);
    if major == 0 || (major == 1 && minor <= 1) {
        Ok((major, minor))
    } else {
        Err(invalid(
            &field,
            format!("BPX {text} is newer than battery-sim reads (0.x to 1.1.x)"),
        ))
    }
}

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
/// The particle fields of BPX 1.x only.
const HYSTERESIS_KEYS: [&str; 3] = [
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

/// A v1.x field found in a v0.x file or the other way round: why it is refused.
fn layout_hint(layout: Layout, key: &str) -> Option<String> {
    let v1 = |place: &str| format!("BPX 1.x keeps it in {place}; this file's header says 0.x");
    let v0 = |place: &str| format!("a BPX 0.x field, which BPX 1.x moved to {place}");
    match (layout, key) {
        (Layout::V1, "Ambient temperature [K]") => Some(v0("State.Thermal environment")),
        (Layout::V1, "Initial temperature [K]") => Some(v0("State.Initial conditions")),
        (Layout::V1, "Initial concentration [mol.m-3]") => Some(v0(
            "State.Initial conditions.Initial electrolyte concentration [mol.m-3]",
        )),
        (Layout::V1, "Thermal conductivity [W.m-1.K-1]") => {
            Some("a BPX 0.x field that BPX 1.x removed".into())
        }
        (Layout::V0, "State") => Some(v1("the file's top level")),
        (Layout::V0, k) if HYSTERESIS_KEYS.contains(&k) => Some(v1("the particle")),
        _ => None,
    }
}

/// The electrode fields the model takes from BPX, before the cell-level conversions.
struct Electrode {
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

fn electrode(parent: &Obj, name: &str, layout: Layout) -> Result<Electrode, ParamError> {
    let e = parent.object(name)?;
    let mut allowed: Vec<&str> = ELECTRODE_KEYS.to_vec();
    allowed.push("Particle");
    let particle = match e.opt_object("Particle")? {
        None => {
            allowed.extend(PARTICLE_KEYS);
            e.clone()
        }
        Some(p) => {
            let names: Vec<&String> = p.map.keys().collect();
            match names.as_slice() {
                [] => return Err(invalid(&p.path, "names no material")),
                [only] => p.object(only)?,
                many => {
                    let list = many
                        .iter()
                        .map(|n| format!("`{}`", crate::quote::quote(n)))
                        .collect::<Vec<_>>()
                        .join(", ");
                    return Err(invalid(
                        &p.path,
                        format!(
                            "a blended electrode of {} materials ({list}): battery-sim models \
                             one active material per electrode",
                            many.len()
                        ),
                    ));
                }
            }
        }
    };
    e.keys(&allowed, &|k| layout_hint(layout, k))?;
    if particle.path != e.path {
        particle.keys(&PARTICLE_KEYS, &|k| layout_hint(layout, k))?;
    }
    for key in HYSTERESIS_KEYS {
        if particle.get(key).is_some() {
            if layout == Layout::V0 {
                return Err(invalid(
                    &particle.at(key),
                    format!(
                        "unknown field `{key}`: {}",
                        layout_hint(layout, key).unwrap_or_default()
                    ),
                ));
            }
            return Err(invalid(
                &particle.at(key),
                "battery-sim has no OCP hysteresis: give one OCP [V]",
            ));
        }
    }
    let thickness_m = positive(&e.at("Thickness [m]"), e.number("Thickness [m]")?)?;
    let porosity = fraction(&e.at("Porosity"), e.number("Porosity")?)?;
    let efficiency = fraction(
        &e.at("Transport efficiency"),
        e.number("Transport efficiency")?,
    )?;
    let conductivity_s_m = positive(
        &e.at("Conductivity [S.m-1]"),
        e.number("Conductivity [S.m-1]")?,
    )?;
    let radius_m = positive(
        &particle.at("Particle radius [m]"),
        particle.number("Particle radius [m]")?,
    )?;
    let area_key = "Surface area per unit volume [m-1]";
    let a = positive(&particle.at(area_key), particle.number(area_key)?)?;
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
    let min_stoich = fraction(
        &particle.at("Minimum stoichiometry"),
        particle.number("Minimum stoichiometry")?,
    )?;
    let max_stoich = fraction(
        &particle.at("Maximum stoichiometry"),
        particle.number("Maximum stoichiometry")?,
    )?;
    if min_stoich >= max_stoich {
        return Err(invalid(
            &particle.at("Maximum stoichiometry"),
            format!("must exceed the minimum stoichiometry {min_stoich}, got {max_stoich}"),
        ));
    }
    let cmax_key = "Maximum concentration [mol.m-3]";
    let max_concentration = positive(&particle.at(cmax_key), particle.number(cmax_key)?)?;
    let diffusivity = function(
        &particle,
        "Diffusivity [m2.s-1]",
        Quantity::Positive,
        Domain::Stoichiometry,
    )?
    .ok_or_else(|| missing(&particle.at("Diffusivity [m2.s-1]")))?;
    let ocp = match function(&particle, "OCP [V]", Quantity::Ocp, Domain::Stoichiometry)? {
        None => return Err(missing(&particle.at("OCP [V]"))),
        Some(Function::Table(t)) => t,
        Some(Function::Constant(u)) => constant_table(u),
    };
    let entropic = function(
        &particle,
        "Entropic change coefficient [V.K-1]",
        Quantity::Entropic,
        Domain::Stoichiometry,
    )?
    .map(stoichiometry_function)
    // PyBaMM needs an entropic term, so a set without one is written with 0: read both alike.
    .filter(|f| *f != StoichiometryFunction::Constant(0.0));
    let k_key = "Reaction rate constant [mol.m-2.s-1]";
    let rate_constant = positive(&particle.at(k_key), particle.number(k_key)?)?;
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

/// A constant OCP as the model's table: the same value at both ends of [0, 1].
pub(super) fn constant_table(u: f64) -> Table {
    Table::uniform(0.0, 1.0, vec![u, u])
        .expect("two points over [0, 1] make a table")
        .extrapolated()
}

impl Electrode {
    /// The model's electrode; `soc0`/`soc1` are the stoichiometries at 0 % and 100 % SOC.
    fn params(self, soc0: f64, soc1: f64, rate_constant_ref: f64) -> ElectrodeParams {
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
            film_resistance_ohm_m2: 0.0,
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
pub(super) fn rate_constant_ref(k_bpx: f64, c_max: f64, c_e0: f64) -> f64 {
    FARADAY_C_MOL * k_bpx / (c_max * c_e0.sqrt())
}

/// The cyclable lithium of a set at 100 % SOC, mol: what BPX implies from its windows.
pub(super) fn implied_inventory_mol(p: &ParameterSet) -> f64 {
    let area = p.cell.area_m2;
    let (a, c) = (&p.anode, &p.cathode);
    a.solid_fraction * a.thickness_m * area * a.max_concentration_mol_m3 * a.stoich_soc1
        + c.solid_fraction * c.thickness_m * area * c.max_concentration_mol_m3 * c.stoich_soc1
}

/// Whether a hysteresis or degradation state is "none": 0, or 0 for every material.
fn is_zero_state(v: &Value) -> bool {
    match v {
        Value::Number(n) => n.as_f64() == Some(0.0),
        Value::Object(m) => m.values().all(|v| v.as_f64() == Some(0.0)),
        _ => false,
    }
}

fn state_number(obj: &Obj, key: &str, v: &Value) -> Result<(), ParamError> {
    match v {
        Value::Number(_) => number_value(v, &obj.at(key)).map(|_| ()),
        Value::Object(m) => m
            .iter()
            .try_for_each(|(k, v)| number_value(v, &format!("{}.{}", obj.at(key), k)).map(|_| ())),
        other => Err(invalid(
            &obj.at(key),
            format!(
                "expected a number or an object of numbers, got {}",
                kind(other)
            ),
        )),
    }
}

const CELL_KEYS: [&str; 10] = [
    "Electrode area [m2]",
    "External surface area [m2]",
    "Volume [m3]",
    "Number of electrode pairs connected in parallel to make a cell",
    "Lower voltage cut-off [V]",
    "Upper voltage cut-off [V]",
    "Nominal cell capacity [A.h]",
    "Reference temperature [K]",
    "Density [kg.m-3]",
    "Specific heat capacity [J.K-1.kg-1]",
];
const CELL_V0_KEYS: [&str; 3] = [
    "Ambient temperature [K]",
    "Initial temperature [K]",
    "Thermal conductivity [W.m-1.K-1]",
];

/// The battery-sim fields of `User-defined`.
pub(super) const USER_KEYS: [&str; 5] = [
    "description",
    USER_THERMODYNAMIC_FACTOR,
    USER_CONTACT_RESISTANCE,
    USER_FILM_RESISTANCE[0],
    USER_FILM_RESISTANCE[1],
];

/// Reads and checks a BPX text.
pub(super) fn read(text: &str) -> Result<Read, ParamError> {
    if text.len() > MAX_BPX_BYTES {
        return Err(ParamError::Syntax(format!(
            "BPX text is {} bytes; at most {MAX_BPX_BYTES} are accepted",
            text.len()
        )));
    }
    let root: Value = serde_json::from_str(text).map_err(|e| {
        ParamError::Syntax(format!(
            "BPX JSON: {}",
            crate::quote::cut(&e.to_string(), 480)
        ))
    })?;
    let Value::Object(root_map) = &root else {
        return Err(ParamError::Syntax(format!(
            "BPX JSON: expected an object at the top level, got {}",
            kind(&root)
        )));
    };
    let top = Obj {
        path: String::new(),
        map: root_map,
    };
    let header = top.object("Header")?;
    header.keys(
        &["BPX", "Title", "Description", "References", "Model"],
        &|_| None,
    )?;
    let (major, minor) = version(&header)?;
    let layout = if major == 0 { Layout::V0 } else { Layout::V1 };
    let mut notes = Vec::new();
    if major == 0 && minor < 3 {
        notes.push(format!(
            "Header.BPX says 0.{minor}: read with the Butler-Volmer convention of BPX 0.3 and \
             later (j = 2 j0 sinh(F eta / 2RT)), as bpx and PyBaMM read it"
        ));
    }
    match header.opt_string("Model")? {
        None => return Err(missing(&header.at("Model"))),
        Some("SPMe" | "DFN") => {}
        Some("SPM") => {
            return Err(invalid(
                &header.at("Model"),
                "an SPM parameterisation has no Electrolyte and no Separator, which \
                 battery-sim's SPMeT needs: give an SPMe or DFN file",
            ))
        }
        Some("Partial") => return Err(invalid(
            &header.at("Model"),
            "a Partial parameterisation does not describe a whole cell: give an SPMe or DFN file",
        )),
        Some(other) => {
            return Err(invalid(
                &header.at("Model"),
                format!(
                    "unknown model `{}`; BPX models are SPM, SPMe, DFN and Partial",
                    crate::quote::quote(other)
                ),
            ))
        }
    }
    let top_keys: &[&str] = match layout {
        Layout::V0 => &["Header", "Parameterisation", "Validation"],
        Layout::V1 => &["Header", "Parameterisation", "State", "Validation"],
    };
    top.keys(top_keys, &|k| layout_hint(layout, k))?;
    let par = top.object("Parameterisation")?;
    par.keys(
        &[
            "Cell",
            "Electrolyte",
            "Negative electrode",
            "Positive electrode",
            "Separator",
            "User-defined",
        ],
        &|_| None,
    )?;

    // Cell.
    let cell = par.object("Cell")?;
    let mut cell_keys = CELL_KEYS.to_vec();
    if layout == Layout::V0 {
        cell_keys.extend(CELL_V0_KEYS);
    }
    cell.keys(&cell_keys, &|k| layout_hint(layout, k))?;
    let num = |key: &str| cell.number(key);
    let pos = |key: &str| -> Result<f64, ParamError> { positive(&cell.at(key), num(key)?) };
    let electrode_area = pos("Electrode area [m2]")?;
    let pairs_key = "Number of electrode pairs connected in parallel to make a cell";
    let pairs = num(pairs_key)?;
    if !((1.0..=1e6).contains(&pairs) && pairs.fract() == 0.0) {
        return Err(invalid(
            &cell.at(pairs_key),
            format!("must be a whole number from 1, got {pairs}"),
        ));
    }
    let lower_cutoff_v = pos("Lower voltage cut-off [V]")?;
    let upper_cutoff_v = pos("Upper voltage cut-off [V]")?;
    if upper_cutoff_v <= lower_cutoff_v {
        return Err(invalid(
            &cell.at("Upper voltage cut-off [V]"),
            format!("must exceed the lower cut-off {lower_cutoff_v} V, got {upper_cutoff_v}"),
        ));
    }
    let nominal_ah = pos("Nominal cell capacity [A.h]")?;
    let ref_key = "Reference temperature [K]";
    let reference_temp_k = match cell.opt_number(ref_key)? {
        Some(t) => kelvin(&cell.at(ref_key), t)?,
        None => {
            return Err(invalid(
                &cell.at(ref_key),
                "missing field: battery-sim (like PyBaMM) needs the temperature at which the \
                 file's functions and rate constants hold",
            ))
        }
    };
    let thermal = |key: &str| -> Result<f64, ParamError> {
        match cell.opt_number(key)? {
            Some(v) => positive(&cell.at(key), v),
            None => Err(invalid(
                &cell.at(key),
                "missing field: battery-sim's lumped thermal model needs it",
            )),
        }
    };
    let density = thermal("Density [kg.m-3]")?;
    let volume = thermal("Volume [m3]")?;
    let heat_capacity = thermal("Specific heat capacity [J.K-1.kg-1]")?;
    let external_area = match cell.opt_number("External surface area [m2]")? {
        Some(v) => Some(positive(&cell.at("External surface area [m2]"), v)?),
        None => None,
    };

    // Conditions: in Cell and Electrolyte (0.x) or in State (1.x).
    let mut conditions = BpxConditions {
        lower_cutoff_v,
        upper_cutoff_v,
        ..BpxConditions::default()
    };
    let mut initial_concentration: Option<(f64, String)> = None;
    let mut heat_transfer: Option<(f64, String)> = None;
    let electrolyte = par.object("Electrolyte")?;
    let mut electrolyte_keys = vec![
        "Cation transference number",
        "Diffusivity [m2.s-1]",
        "Diffusivity activation energy [J.mol-1]",
        "Conductivity [S.m-1]",
        "Conductivity activation energy [J.mol-1]",
    ];
    match layout {
        Layout::V0 => {
            electrolyte_keys.push("Initial concentration [mol.m-3]");
            for (key, slot) in [
                ("Ambient temperature [K]", &mut conditions.ambient_temp_k),
                ("Initial temperature [K]", &mut conditions.initial_temp_k),
            ] {
                if let Some(t) = cell.opt_number(key)? {
                    *slot = Some(kelvin(&cell.at(key), t)?);
                }
            }
            if let Some(k) = cell.opt_number("Thermal conductivity [W.m-1.K-1]")? {
                positive(&cell.at("Thermal conductivity [W.m-1.K-1]"), k)?;
                notes.push(
                    "Cell.Thermal conductivity [W.m-1.K-1] is not used: the model is lumped \
                     (BPX 1.x dropped the field)"
                        .into(),
                );
            }
            let key = "Initial concentration [mol.m-3]";
            if let Some(c) = electrolyte.opt_number(key)? {
                initial_concentration = Some((c, electrolyte.at(key)));
            }
        }
        Layout::V1 => {
            if let Some(state) = top.opt_object("State")? {
                state.keys(
                    &["Initial conditions", "Thermal environment", "Degradation"],
                    &|_| None,
                )?;
                if let Some(ic) = state.opt_object("Initial conditions")? {
                    let hysteresis = [
                        "Initial hysteresis state: Positive electrode",
                        "Initial hysteresis state: Negative electrode",
                    ];
                    let mut keys = vec![
                        "Initial state-of-charge",
                        "Initial temperature [K]",
                        "Initial electrolyte concentration [mol.m-3]",
                    ];
                    keys.extend(hysteresis);
                    ic.keys(&keys, &|_| None)?;
                    if let Some(soc) = ic.opt_number("Initial state-of-charge")? {
                        if !(0.0..=1.0).contains(&soc) {
                            return Err(invalid(
                                &ic.at("Initial state-of-charge"),
                                format!("must lie in [0, 1], got {soc}"),
                            ));
                        }
                        conditions.initial_soc = Some(soc);
                    }
                    if let Some(t) = ic.opt_number("Initial temperature [K]")? {
                        conditions.initial_temp_k =
                            Some(kelvin(&ic.at("Initial temperature [K]"), t)?);
                    }
                    let key = "Initial electrolyte concentration [mol.m-3]";
                    if let Some(c) = ic.opt_number(key)? {
                        initial_concentration = Some((c, ic.at(key)));
                    }
                    for key in hysteresis {
                        if let Some(v) = ic.get(key) {
                            state_number(&ic, key, v)?;
                            if !is_zero_state(v) {
                                return Err(invalid(
                                    &ic.at(key),
                                    "battery-sim has no OCP hysteresis: only 0 is accepted",
                                ));
                            }
                        }
                    }
                }
                if let Some(te) = state.opt_object("Thermal environment")? {
                    te.keys(
                        &[
                            "Ambient temperature [K]",
                            "Heat transfer coefficient [W.m-2.K-1]",
                        ],
                        &|_| None,
                    )?;
                    if let Some(t) = te.opt_number("Ambient temperature [K]")? {
                        conditions.ambient_temp_k =
                            Some(kelvin(&te.at("Ambient temperature [K]"), t)?);
                    }
                    let key = "Heat transfer coefficient [W.m-2.K-1]";
                    if let Some(h) = te.opt_number(key)? {
                        heat_transfer = Some((non_negative(&te.at(key), h)?, te.at(key)));
                    }
                }
                if let Some(d) = state.opt_object("Degradation")? {
                    let keys = ["LLI", "LAM: Positive electrode", "LAM: Negative electrode"];
                    d.keys(&keys, &|_| None)?;
                    for key in keys {
                        let v = d.get(key).ok_or_else(|| missing(&d.at(key)))?;
                        state_number(&d, key, v)?;
                        if !is_zero_state(v) {
                            return Err(invalid(
                                &d.at(key),
                                "a degradation state is not part of a battery-sim parameter \
                                 set (give the cell's ageing separately): only 0 is accepted",
                            ));
                        }
                    }
                }
            }
        }
    }
    let c_e0 = match initial_concentration {
        Some((c, field)) => positive(&field, c)?,
        None => DEFAULT_INITIAL_CONCENTRATION_MOL_M3,
    };
    let thermal_resistance_k_w = match heat_transfer {
        Some((h, field)) if h > 0.0 => {
            let area = external_area.ok_or_else(|| {
                invalid(
                    &cell.at("External surface area [m2]"),
                    format!("missing field: `{field}` is {h}, so the cooled area is needed"),
                )
            })?;
            let r = 1.0 / (h * area);
            if !(r > 0.0 && r.is_finite()) {
                return Err(invalid(
                    &field,
                    format!("gives a thermal resistance of {r} K/W"),
                ));
            }
            r
        }
        // No heat transfer coefficient, or 0: adiabatic, as PyBaMM reads it.
        _ => f64::INFINITY,
    };

    // Electrolyte.
    electrolyte.keys(&electrolyte_keys, &|k| layout_hint(layout, k))?;
    let tp_key = "Cation transference number";
    let transference_number = fraction(&electrolyte.at(tp_key), electrolyte.number(tp_key)?)?;
    let property = |key: &str| -> Result<ElectrolyteProperty, ParamError> {
        function(&electrolyte, key, Quantity::Positive, Domain::Concentration)?
            .map(electrolyte_property)
            .ok_or_else(|| missing(&electrolyte.at(key)))
    };
    let diffusivity = property("Diffusivity [m2.s-1]")?;
    let conductivity = property("Conductivity [S.m-1]")?;

    // Separator and electrodes.
    let sep = par.object("Separator")?;
    sep.keys(
        &["Thickness [m]", "Porosity", "Transport efficiency"],
        &|_| None,
    )?;
    let sep_porosity = fraction(&sep.at("Porosity"), sep.number("Porosity")?)?;
    let sep_efficiency = fraction(
        &sep.at("Transport efficiency"),
        sep.number("Transport efficiency")?,
    )?;
    let separator = SeparatorParams {
        thickness_m: positive(&sep.at("Thickness [m]"), sep.number("Thickness [m]")?)?,
        electrolyte_fraction: sep_porosity,
        bruggeman: Some(sep_efficiency.ln() / sep_porosity.ln()),
    };
    let neg = electrode(&par, "Negative electrode", layout)?;
    let posi = electrode(&par, "Positive electrode", layout)?;

    // User-defined: battery-sim's own fields only.
    let mut thermodynamic_factor = ElectrolyteProperty::Constant(1.0);
    let mut contact_resistance_ohm = 0.0;
    let mut film = [0.0, 0.0];
    if let Some(user) = par.opt_object("User-defined")? {
        for key in user.map.keys() {
            if USER_KEYS.contains(&key.as_str()) {
                continue;
            }
            if key.starts_with("battery-sim: ") {
                user.keys(&USER_KEYS, &|_| None)?;
            }
            return Err(invalid(
                &user.at(key),
                format!(
                    "a user-defined field battery-sim cannot use: it reads only its own ({}); \
                     PyBaMM reads User-defined keys as names of its own parameters",
                    USER_KEYS[1..]
                        .iter()
                        .map(|k| format!("`{k}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        user.opt_string("description")?;
        if let Some(v) = user.get(USER_THERMODYNAMIC_FACTOR) {
            let f = function_value(
                v,
                &user.at(USER_THERMODYNAMIC_FACTOR),
                Quantity::Positive,
                Domain::Concentration,
            )?;
            thermodynamic_factor = electrolyte_property(f);
        }
        if let Some(r) = user.opt_number(USER_CONTACT_RESISTANCE)? {
            contact_resistance_ohm = non_negative(&user.at(USER_CONTACT_RESISTANCE), r)?;
        }
        for (slot, key) in film.iter_mut().zip(USER_FILM_RESISTANCE) {
            if let Some(r) = user.opt_number(key)? {
                *slot = non_negative(&user.at(key), r)?;
            }
        }
    }
    // The validation data are checked for shape and kept for export, not used.
    if let Some(validation) = top.opt_object("Validation")? {
        for name in validation.map.keys() {
            let experiment = validation.object(name)?;
            let keys = ["Time [s]", "Current [A]", "Voltage [V]", "Temperature [K]"];
            experiment.keys(&keys, &|_| None)?;
            for key in keys {
                match experiment.get(key) {
                    None if key == "Temperature [K]" => {}
                    None => return Err(missing(&experiment.at(key))),
                    Some(Value::Array(items)) => {
                        for (i, item) in items.iter().enumerate() {
                            number_value(item, &format!("{}[{i}]", experiment.at(key)))?;
                        }
                    }
                    Some(other) => {
                        return Err(invalid(
                            &experiment.at(key),
                            format!("expected an array of numbers, got {}", kind(other)),
                        ))
                    }
                }
            }
        }
    }

    let k_n = rate_constant_ref(neg.rate_constant, neg.max_concentration, c_e0);
    let k_p = rate_constant_ref(posi.rate_constant, posi.max_concentration, c_e0);
    let (n_min, n_max, p_min, p_max) = (
        neg.min_stoich,
        neg.max_stoich,
        posi.min_stoich,
        posi.max_stoich,
    );
    let mut anode = neg.params(n_min, n_max, k_n);
    let mut cathode = posi.params(p_max, p_min, k_p);
    anode.film_resistance_ohm_m2 = film[0];
    cathode.film_resistance_ohm_m2 = film[1];
    let mut set = ParameterSet {
        name: header.opt_string("Title")?.unwrap_or("bpx").to_string(),
        description: header.opt_string("Description")?.unwrap_or("").to_string(),
        cell: CellParams {
            area_m2: electrode_area * pairs,
            lithium_inventory_mol: 0.0,
            mass_kg: density * volume,
            heat_capacity_j_kg_k: heat_capacity,
            thermal_resistance_k_w,
            reference_temp_k,
            charge_transfer_coefficient: 0.5,
            one_c_current_a: nominal_ah,
            contact_resistance_ohm,
        },
        anode,
        separator,
        cathode,
        electrolyte: ElectrolyteParams {
            initial_concentration_mol_m3: c_e0,
            transference_number,
            // Every region has its own; this default is the separator's.
            bruggeman: sep_efficiency.ln() / sep_porosity.ln(),
            diffusivity,
            diffusivity_activation_j_mol: activation(
                &electrolyte,
                "Diffusivity activation energy [J.mol-1]",
            )?,
            conductivity,
            conductivity_activation_j_mol: activation(
                &electrolyte,
                "Conductivity activation energy [J.mol-1]",
            )?,
            thermodynamic_factor,
        },
        reference_code_defects: ReferenceCodeDefects::default(),
        model_form: ModelForm::default(),
    };
    set.cell.lithium_inventory_mol = implied_inventory_mol(&set);
    check_set(&set)?;
    if let Some(soc) = conditions.initial_soc {
        notes.push(format!(
            "State.Initial conditions.Initial state-of-charge {soc} is not part of a parameter \
             set: start the cell there yourself"
        ));
    }

    let mut source = root.clone();
    if layout == Layout::V0 {
        to_v1_layout(&mut source);
    }
    Ok(Read {
        set,
        conditions,
        notes,
        source,
    })
}

/// The checks of the model's own validation that the reading above does not already make
/// field by field (named by the BPX fields they come from).
fn check_set(p: &ParameterSet) -> Result<(), ParamError> {
    let positive_at_c0 = |field: &str, prop: &ElectrolyteProperty| -> Result<(), ParamError> {
        let el = &p.electrolyte;
        let v = prop.eval(
            el.initial_concentration_mol_m3,
            p.cell.reference_temp_k,
            el.transference_number,
            p.cell.reference_temp_k,
        );
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(invalid(
                field,
                format!("is {v} at the initial concentration, not positive"),
            ))
        }
    };
    positive_at_c0(
        "Parameterisation.Electrolyte.Diffusivity [m2.s-1]",
        &p.electrolyte.diffusivity,
    )?;
    positive_at_c0(
        "Parameterisation.Electrolyte.Conductivity [S.m-1]",
        &p.electrolyte.conductivity,
    )?;
    positive_at_c0(
        &format!("Parameterisation.User-defined.{USER_THERMODYNAMIC_FACTOR}"),
        &p.electrolyte.thermodynamic_factor,
    )?;
    for (field, v) in [
        ("Parameterisation.Cell.Electrode area [m2]", p.cell.area_m2),
        ("Parameterisation.Cell.Density [kg.m-3]", p.cell.mass_kg),
        (
            "Parameterisation.Negative electrode.Reaction rate constant [mol.m-2.s-1]",
            p.anode.rate_constant_ref,
        ),
        (
            "Parameterisation.Positive electrode.Reaction rate constant [mol.m-2.s-1]",
            p.cathode.rate_constant_ref,
        ),
        (
            "Parameterisation.Separator.Transport efficiency",
            p.separator.bruggeman.unwrap_or(1.0),
        ),
        (
            "Parameterisation.Negative electrode.Transport efficiency",
            p.anode.bruggeman.unwrap_or(1.0),
        ),
        (
            "Parameterisation.Positive electrode.Transport efficiency",
            p.cathode.bruggeman.unwrap_or(1.0),
        ),
        (
            "Parameterisation.Negative electrode.Diffusivity [m2.s-1]",
            p.anode.diffusivity_ref_m2_s,
        ),
        (
            "Parameterisation.Positive electrode.Diffusivity [m2.s-1]",
            p.cathode.diffusivity_ref_m2_s,
        ),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(invalid(
                field,
                format!("gives a model value of {v}, not a finite number > 0"),
            ));
        }
    }
    Ok(())
}

/// Moves the 0.x fields of a file to where 1.x keeps them, as `bpx` converts a legacy file:
/// with an initial SOC of 1 (so that PyBaMM starts a re-written file where it starts the
/// original), and without inventing the fields it does not have.
fn to_v1_layout(root: &mut Value) {
    let take = |root: &mut Value, section: &str, key: &str| -> Option<Value> {
        root.get_mut("Parameterisation")?
            .get_mut(section)?
            .as_object_mut()?
            .remove(key)
    };
    let ambient = take(root, "Cell", "Ambient temperature [K]");
    let initial = take(root, "Cell", "Initial temperature [K]");
    take(root, "Cell", "Thermal conductivity [W.m-1.K-1]");
    let c0 = take(root, "Electrolyte", "Initial concentration [mol.m-3]");
    let mut ic = Map::new();
    ic.insert("Initial state-of-charge".into(), Value::from(1u64));
    if let Some(t) = initial {
        ic.insert("Initial temperature [K]".into(), t);
    }
    if let Some(c) = c0 {
        ic.insert("Initial electrolyte concentration [mol.m-3]".into(), c);
    }
    let mut te = Map::new();
    if let Some(t) = ambient {
        te.insert("Ambient temperature [K]".into(), t);
    }
    let mut state = Map::new();
    state.insert("Initial conditions".into(), Value::Object(ic));
    if !te.is_empty() {
        state.insert("Thermal environment".into(), Value::Object(te));
    }
    if let Some(obj) = root.as_object_mut() {
        obj.insert("State".into(), Value::Object(state));
    }
}
