//! Writing a [`ParameterSet`] as BPX 1.1, with the list of what BPX cannot say for it.

use super::functions::{tabulate, Domain, Quantity};
use super::read::{implied_inventory_mol, rate_constant_ref};
use super::{USER_CONTACT_RESISTANCE, USER_FILM_RESISTANCE, USER_THERMODYNAMIC_FACTOR};
use crate::correlations::{ElectrolyteProperty, Ocp, StoichiometryFunction, Table};
use crate::forms::ModelForm;
use crate::params::{
    ElectrodeParams, ParamError, ParameterSet, ReferenceCodeDefects, FARADAY_C_MOL,
};
use serde_json::{Map, Value};

/// The format version written.
pub const WRITTEN_BPX_VERSION: &str = "1.1.0";

/// The density a written cell volume assumes, kg/m^3: the volume is the power of two
/// nearest to mass / this, so that `Density = mass / Volume` is exact (and between 1414
/// and 2828 kg/m^3).
pub const NOMINAL_DENSITY_KG_M3: f64 = 2000.0;

/// The conductivity written for an electrode whose solid phase has no ohmic drop in the
/// model, S/m (BPX requires one): L / (3 sigma) is then about 1e-15 Ohm m^2.
pub const NO_DROP_CONDUCTIVITY_S_M: f64 = 1e10;

/// Which of the original file's values a write may copy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Tier {
    /// Every field whose set values are unchanged.
    All,
    /// Only functions (expressions and tables) and texts: numbers are written afresh.
    Functions,
}

/// The file a set was read from, to copy its values where the set still holds them.
pub(super) struct Original<'a> {
    pub set: &'a ParameterSet,
    pub source: &'a Value,
    pub tier: Tier,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    /// A number, or a group of numbers read together.
    Number,
    /// An expression or table, or a text.
    Function,
}

struct Writer<'a> {
    set: &'a ParameterSet,
    original: Option<Original<'a>>,
    warnings: Vec<String>,
}

fn invalid(field: &str, reason: impl Into<String>) -> ParamError {
    ParamError::Invalid {
        field: field.to_string(),
        reason: reason.into(),
    }
}

fn num(v: f64, field: &str) -> Result<Value, ParamError> {
    if v.is_finite() {
        Ok(Value::from(v))
    } else {
        Err(invalid(
            field,
            format!("is {v}, which BPX (JSON) cannot hold"),
        ))
    }
}

/// The next float above a positive finite `x`, and below it.
fn neighbours(x: f64) -> (f64, f64) {
    let bits = x.to_bits();
    (f64::from_bits(bits + 1), f64::from_bits(bits - 1))
}

/// A value near `guess` that `forward` maps exactly onto `target` (the reader's conversion
/// of what is written), searched over 64 floats either side; `guess` if there is none.
fn preimage(target: f64, guess: f64, forward: impl Fn(f64) -> f64) -> f64 {
    if !(guess > 0.0 && guess.is_finite()) || forward(guess) == target {
        return guess;
    }
    let (mut up, mut down) = (guess, guess);
    for _ in 0..64 {
        up = neighbours(up).0;
        if forward(up) == target {
            return up;
        }
        if down > f64::MIN_POSITIVE {
            down = neighbours(down).1;
            if forward(down) == target {
                return down;
            }
        }
    }
    guess
}

/// A number in an expression: Python reads it back to the same float.
fn lit(v: f64) -> String {
    let a = v.abs();
    let s = if a == 0.0 || (1e-4..1e6).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    };
    if v < 0.0 {
        format!("({s})")
    } else {
        s
    }
}

/// A table as BPX's `{"x": [...], "y": [...]}`. A table the model holds constant beyond its
/// ends gets one more point at each end with the end value, a span away: BPX extends the
/// end intervals linearly, and a flat interval extends flat, so the function is the same
/// everywhere.
fn table_value(t: &Table, field: &str) -> Result<Value, ParamError> {
    let (mut x, mut y) = (t.x().to_vec(), t.y().to_vec());
    if !t.extrapolates() {
        let n = x.len();
        let span = x[n - 1] - x[0];
        x.insert(0, x[0] - span);
        y.insert(0, y[0]);
        x.push(x[n] + span);
        y.push(y[n]);
    }
    let column = |v: &[f64]| -> Result<Value, ParamError> {
        v.iter()
            .map(|&a| num(a, field))
            .collect::<Result<Vec<_>, _>>()
            .map(Value::Array)
    };
    let mut m = Map::new();
    m.insert("x".into(), column(&x)?);
    m.insert("y".into(), column(&y)?);
    Ok(Value::Object(m))
}

fn stoichiometry_function_value(
    f: &StoichiometryFunction,
    field: &str,
) -> Result<Value, ParamError> {
    match f {
        StoichiometryFunction::Constant(c) => num(*c, field),
        StoichiometryFunction::Table(t) => table_value(t, field),
    }
}

// The built-in closed forms, as BPX expressions. The constants are those of
// `correlations.rs`; a test checks each expression against the correlation it writes.
const GRAPHITE_A: [f64; 7] = [1.237e12, 427.5, 0.03499, 0.05214, 0.04712, 0.08932, 0.02026];
const GRAPHITE_B: [f64; 7] = [-0.3552, -0.3951, 0.134, 0.1475, 0.2752, 0.6794, 0.4694];
const GRAPHITE_C: [f64; 7] = [0.07266, 0.1663, 0.04924, 0.07708, 0.1939, 1.713, 0.07461];

/// `graphite-lgc`: sum of a exp(-((x - b) / c)^2), exactly.
pub(super) fn graphite_lgc_expression() -> String {
    (0..7)
        .map(|i| {
            let b = GRAPHITE_B[i];
            let shift = if b < 0.0 {
                format!("x + {}", lit(-b))
            } else {
                format!("x - {}", lit(b))
            };
            format!(
                "{} * exp(-(({shift}) / {}) ** 2)",
                lit(GRAPHITE_A[i]),
                lit(GRAPHITE_C[i])
            )
        })
        .collect::<Vec<_>>()
        .join(" + ")
}

/// An electrolyte property's closed form at the reference temperature `t_ref` (x in
/// mol/m^3), and whether that loses a temperature dependence.
pub(super) fn electrolyte_expression(
    prop: &ElectrolyteProperty,
    t_ref: f64,
    t_plus: f64,
) -> Option<(String, bool)> {
    let c = "(x / 1000)";
    match prop {
        ElectrolyteProperty::DiffusivityValoenReimers => Some((
            format!(
                "10 ** ({c} * 1.0369 - 2.4887 - ({c} * 407.9648 + 822.3727) / ({} - ({c} * 2.8023 + 0.0094)) - 4)",
                lit(t_ref)
            ),
            true,
        )),
        ElectrolyteProperty::ConductivityLgcFit => Some((
            format!("0.918 * {c} ** 2 * exp(-0.091 * ({c} - 1) ** 2 - 0.682 * ({c} - 1))"),
            false,
        )),
        ElectrolyteProperty::ThermodynamicFactorValoenReimers => Some((
            format!(
                "(0.601 - 0.24 * {c} ** 0.5 + 0.982 * {c} ** 1.5) / (1 - {})",
                lit(t_plus)
            ),
            true,
        )),
        ElectrolyteProperty::Table(_) | ElectrolyteProperty::Constant(_) => None,
    }
}

/// The cut-off voltages written: the open-circuit voltage at 0 % and 100 % SOC.
fn cutoffs(p: &ParameterSet, cathode_window: (f64, f64)) -> (f64, f64) {
    let ocv =
        |th_n: f64, th_p: f64| p.cathode.ocp.potential_v(th_p) - p.anode.ocp.potential_v(th_n);
    (
        ocv(p.anode.stoich_soc0, cathode_window.0),
        ocv(p.anode.stoich_soc1, cathode_window.1),
    )
}

/// The cathode's stoichiometries at 0 % and 100 % SOC as written: the set's own when they
/// imply its lithium inventory, else those the model computes from the inventory.
fn cathode_window(p: &ParameterSet) -> (f64, f64, bool) {
    let n_li = p.cell.lithium_inventory_mol;
    let implied = implied_inventory_mol(p);
    if implied == n_li || (implied - n_li).abs() <= 1e-12 * n_li {
        return (p.cathode.stoich_soc0, p.cathode.stoich_soc1, false);
    }
    let (a, c, area) = (&p.anode, &p.cathode, p.cell.area_m2);
    let theta_p = |theta_n: f64| {
        let li_n = a.solid_fraction * a.thickness_m * area * theta_n * a.max_concentration_mol_m3;
        (n_li - li_n) / (c.solid_fraction * c.thickness_m * area * c.max_concentration_mol_m3)
    };
    (theta_p(a.stoich_soc0), theta_p(a.stoich_soc1), true)
}

impl<'a> Writer<'a> {
    /// The original file's value at `path`, if there is an original, this tier copies
    /// `class`, `same` holds of the set and the original set, and the file has the field.
    fn original(
        &self,
        path: &[&str],
        class: Class,
        same: impl Fn(&ParameterSet, &ParameterSet) -> bool,
    ) -> Option<Value> {
        let o = self.original.as_ref()?;
        if o.tier == Tier::Functions && class == Class::Number {
            return None;
        }
        if !same(self.set, o.set) {
            return None;
        }
        let mut v = o.source;
        for key in path {
            v = v.get(key)?;
        }
        (!v.is_null()).then(|| v.clone())
    }

    /// A value with no set field behind it (a text, a condition): the original's, if any.
    fn original_text(&self, path: &[&str]) -> Option<Value> {
        self.original(path, Class::Function, |_, _| true)
    }

    fn warn(&mut self, w: String) {
        self.warnings.push(w);
    }

    fn ocp(&mut self, side: &str, ocp: &Ocp) -> Result<Value, ParamError> {
        let field = format!("{side}.ocp");
        match ocp {
            Ocp::GraphiteLgc => {
                self.warn(format!(
                    "{side} OCP graphite-lgc: written as its exact expression (a sum of seven Gaussians)"
                ));
                Ok(Value::String(graphite_lgc_expression()))
            }
            Ocp::NmcLgc => {
                let mut f = |x: f64| Ocp::NmcLgc.potential_v(x);
                let (table, n) = tabulate(&mut f, 30, Quantity::Ocp, Domain::Stoichiometry)
                    .map_err(|e| invalid(&field, e))?;
                self.warn(format!(
                    "{side} OCP nmc-lgc: BPX has no sin or cos, so its Fourier series is written as \
                     a table of {n} points over [0, 1], within 1e-5 V + 1e-5 |U| of the series \
                     between points"
                ));
                table_value(&table, &field)
            }
            Ocp::Table(t) => table_value(t, &field),
        }
    }

    fn property(&mut self, what: &str, prop: &ElectrolyteProperty) -> Result<Value, ParamError> {
        let p = self.set;
        let field = format!("electrolyte.{what}");
        if let Some((expr, loses_temperature)) = electrolyte_expression(
            prop,
            p.cell.reference_temp_k,
            p.electrolyte.transference_number,
        ) {
            let name = match prop {
                ElectrolyteProperty::DiffusivityValoenReimers => "valoen-reimers",
                ElectrolyteProperty::ConductivityLgcFit => "lgc-fit",
                _ => "valoen-reimers",
            };
            if loses_temperature {
                self.warn(format!(
                    "electrolyte {what} {name}: its temperature dependence is not Arrhenius; \
                     written as its expression at the reference temperature {} K, so away from \
                     it the file holds the value at {} K (times any activation-energy factor)",
                    p.cell.reference_temp_k, p.cell.reference_temp_k
                ));
            } else {
                self.warn(format!(
                    "electrolyte {what} {name}: written as its exact expression"
                ));
            }
            return Ok(Value::String(expr));
        }
        match prop {
            ElectrolyteProperty::Constant(c) => num(*c, &field),
            ElectrolyteProperty::Table(t) => table_value(t, &field),
            _ => unreachable!("closed forms are written above"),
        }
    }

    fn electrode(&mut self, side: &'static str, region: usize) -> Result<Value, ParamError> {
        let p = self.set;
        let get: fn(&ParameterSet) -> &ElectrodeParams = if side == "Negative electrode" {
            |s| &s.anode
        } else {
            |s| &s.cathode
        };
        let e = get(p);
        let name = if side == "Negative electrode" {
            "anode"
        } else {
            "cathode"
        };
        let f = |k: &str| format!("{name}.{k}");
        let path = |key: &'static str| -> [&'static str; 3] { ["Parameterisation", side, key] };
        let mut m = Map::new();

        // Thickness, porosity and transport efficiency (B = eps^b).
        let v = match self.original(&path("Thickness [m]"), Class::Number, |a, b| {
            get(a).thickness_m == get(b).thickness_m
        }) {
            Some(v) => v,
            None => num(e.thickness_m, &f("thickness_m"))?,
        };
        m.insert("Thickness [m]".into(), v);
        let brugg = |s: &ParameterSet| s.bruggeman_exponents()[region];
        let same_pores = |a: &ParameterSet, b: &ParameterSet| {
            get(a).electrolyte_fraction == get(b).electrolyte_fraction && brugg(a) == brugg(b)
        };
        let (porosity, efficiency) = match (
            self.original(&path("Porosity"), Class::Number, same_pores),
            self.original(&path("Transport efficiency"), Class::Number, same_pores),
        ) {
            (Some(a), Some(b)) => (a, b),
            _ => {
                let (eps, b) = (e.electrolyte_fraction, brugg(p));
                let eff = preimage(b, eps.powf(b), |t| t.ln() / eps.ln());
                (
                    num(eps, &f("electrolyte_fraction"))?,
                    num(eff, &f("bruggeman"))?,
                )
            }
        };
        m.insert("Porosity".into(), porosity);
        m.insert("Transport efficiency".into(), efficiency);

        // Conductivity: BPX's is the effective one.
        let v = match self.original(&path("Conductivity [S.m-1]"), Class::Number, |a, b| {
            get(a).effective_solid_conductivity_s_m() == get(b).effective_solid_conductivity_s_m()
        }) {
            Some(v) => v,
            None => match e.effective_solid_conductivity_s_m() {
                Some(sigma) => {
                    if e.solid_bruggeman != 0.0 {
                        self.warn(format!(
                            "{name} solid conductivity: written as the effective value \
                             sigma (1 - eps)^b = {sigma} S/m, as BPX gives it"
                        ));
                    }
                    num(sigma, &f("solid_conductivity_s_m"))?
                }
                None => {
                    self.warn(format!(
                        "{name} has no solid-phase resistance in the model; BPX requires a \
                         conductivity, written as {NO_DROP_CONDUCTIVITY_S_M:e} S/m"
                    ));
                    num(NO_DROP_CONDUCTIVITY_S_M, &f("solid_conductivity_s_m"))?
                }
            },
        };
        m.insert("Conductivity [S.m-1]".into(), v);

        // Radius and surface area (eps_s = a R / 3).
        let same_particles = |a: &ParameterSet, b: &ParameterSet| {
            let (x, y) = (get(a), get(b));
            x.particle_radius_m == y.particle_radius_m && x.solid_fraction == y.solid_fraction
        };
        let (radius, area) = match (
            self.original(&path("Particle radius [m]"), Class::Number, same_particles),
            self.original(
                &path("Surface area per unit volume [m-1]"),
                Class::Number,
                same_particles,
            ),
        ) {
            (Some(r), Some(a)) => (r, a),
            _ => {
                let (r, eps_s) = (e.particle_radius_m, e.solid_fraction);
                let a = preimage(eps_s, 3.0 * eps_s / r, |a| a * r / 3.0);
                (
                    num(r, &f("particle_radius_m"))?,
                    num(a, &f("solid_fraction"))?,
                )
            }
        };
        m.insert("Particle radius [m]".into(), radius);
        m.insert("Surface area per unit volume [m-1]".into(), area);

        // Maximum concentration and rate constant (k_ref = F k / (c_max sqrt(c_e0))).
        let same_kinetics = |a: &ParameterSet, b: &ParameterSet| {
            let (x, y) = (get(a), get(b));
            x.max_concentration_mol_m3 == y.max_concentration_mol_m3
                && x.rate_constant_ref == y.rate_constant_ref
                && a.electrolyte.initial_concentration_mol_m3
                    == b.electrolyte.initial_concentration_mol_m3
        };
        let (cmax, k) = match (
            self.original(
                &path("Maximum concentration [mol.m-3]"),
                Class::Number,
                same_kinetics,
            ),
            self.original(
                &path("Reaction rate constant [mol.m-2.s-1]"),
                Class::Number,
                same_kinetics,
            ),
        ) {
            (Some(c), Some(k)) => (c, k),
            _ => {
                let (c, r, c0) = (
                    e.max_concentration_mol_m3,
                    e.rate_constant_ref,
                    p.electrolyte.initial_concentration_mol_m3,
                );
                let k = preimage(r, r * c * c0.sqrt() / FARADAY_C_MOL, |k| {
                    rate_constant_ref(k, c, c0)
                });
                (
                    num(c, &f("max_concentration_mol_m3"))?,
                    num(k, &f("rate_constant_ref"))?,
                )
            }
        };
        m.insert("Maximum concentration [mol.m-3]".into(), cmax);
        m.insert("Reaction rate constant [mol.m-2.s-1]".into(), k);

        // Stoichiometry window: min/max (negative: SOC 0/1; positive: SOC 1/0).
        let window = |s: &ParameterSet| -> (f64, f64) {
            if side == "Negative electrode" {
                (s.anode.stoich_soc0, s.anode.stoich_soc1)
            } else {
                let (soc0, soc1, _) = cathode_window(s);
                (soc1, soc0)
            }
        };
        let same_window = |a: &ParameterSet, b: &ParameterSet| {
            window(a) == window(b)
                && get(a).stoich_soc0 == get(b).stoich_soc0
                && get(a).stoich_soc1 == get(b).stoich_soc1
        };
        let (lo, hi) = match (
            self.original(&path("Minimum stoichiometry"), Class::Number, same_window),
            self.original(&path("Maximum stoichiometry"), Class::Number, same_window),
        ) {
            (Some(a), Some(b)) => (a, b),
            _ => {
                let (lo, hi) = window(p);
                if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
                    return Err(invalid(
                        &f("stoich_soc1"),
                        format!(
                            "BPX needs the {name} to {} lithium as the cell charges; its window \
                             runs from {} at SOC 0 to {} at SOC 1",
                            if region == 0 { "take up" } else { "give up" },
                            if region == 0 { lo } else { hi },
                            if region == 0 { hi } else { lo }
                        ),
                    ));
                }
                (num(lo, &f("stoich_soc0"))?, num(hi, &f("stoich_soc1"))?)
            }
        };
        m.insert("Minimum stoichiometry".into(), lo);
        m.insert("Maximum stoichiometry".into(), hi);

        // Functions of stoichiometry.
        let v = match self.original(&path("Diffusivity [m2.s-1]"), Class::Function, |a, b| {
            let (x, y) = (get(a), get(b));
            x.diffusivity_of_stoichiometry == y.diffusivity_of_stoichiometry
                && x.diffusivity_ref_m2_s == y.diffusivity_ref_m2_s
        }) {
            Some(v) => v,
            None => match &e.diffusivity_of_stoichiometry {
                Some(d) => stoichiometry_function_value(d, &f("diffusivity_m2_s"))?,
                None => num(e.diffusivity_ref_m2_s, &f("diffusivity_ref_m2_s"))?,
            },
        };
        m.insert("Diffusivity [m2.s-1]".into(), v);
        let v = match self.original(&path("OCP [V]"), Class::Function, |a, b| {
            get(a).ocp == get(b).ocp
        }) {
            Some(v) => v,
            None => self.ocp(name, &e.ocp)?,
        };
        m.insert("OCP [V]".into(), v);
        let key = "Entropic change coefficient [V.K-1]";
        let v = match self.original(&path(key), Class::Function, |a, b| {
            get(a).entropic_coefficient_v_k == get(b).entropic_coefficient_v_k
        }) {
            Some(v) => Some(v),
            None => e
                .entropic_coefficient_v_k
                .as_ref()
                .map(|d| stoichiometry_function_value(d, &f("entropic_coefficient_v_k")))
                .transpose()?,
        };
        // PyBaMM needs the field; the model's "none" is 0, which the reader takes as none.
        m.insert(key.into(), v.unwrap_or(Value::from(0.0)));

        // Activation energies.
        for (key, value, field, same) in [
            (
                "Diffusivity activation energy [J.mol-1]",
                e.diffusivity_activation_j_mol,
                "diffusivity_activation_j_mol",
                (|x: &ElectrodeParams, y: &ElectrodeParams| {
                    x.diffusivity_activation_j_mol == y.diffusivity_activation_j_mol
                }) as fn(&ElectrodeParams, &ElectrodeParams) -> bool,
            ),
            (
                "Reaction rate constant activation energy [J.mol-1]",
                e.rate_activation_j_mol,
                "rate_activation_j_mol",
                |x, y| x.rate_activation_j_mol == y.rate_activation_j_mol,
            ),
        ] {
            let v = match self.original(&path(key), Class::Number, |a, b| same(get(a), get(b))) {
                Some(v) => v,
                None => num(value, &f(field))?,
            };
            m.insert(key.into(), v);
        }
        Ok(Value::Object(m))
    }

    fn write(mut self) -> Result<(Value, Vec<String>), ParamError> {
        let p = self.set;
        let c = &p.cell;
        if c.charge_transfer_coefficient != 0.5 {
            return Err(invalid(
                "cell.charge_transfer_coefficient",
                format!(
                    "is {}; BPX fixes the charge-transfer coefficient at 0.5 (symmetric \
                     Butler-Volmer), so this set cannot be written as BPX",
                    c.charge_transfer_coefficient
                ),
            ));
        }
        if p.reference_code_defects != ReferenceCodeDefects::default() {
            self.warn(
                "reference_code_defects: BPX describes the cell, not defects of a reference code; \
                 they are not written"
                    .into(),
            );
        }
        if p.model_form != ModelForm::default() {
            self.warn(
                "model_form: the form of the model's equations is not part of BPX; not written \
                 (a set read from BPX takes the default)"
                    .into(),
            );
        }

        // Header.
        let mut header = Map::new();
        header.insert("BPX".into(), Value::String(WRITTEN_BPX_VERSION.into()));
        header.insert("Title".into(), Value::String(p.name.clone()));
        if !p.description.is_empty() {
            header.insert("Description".into(), Value::String(p.description.clone()));
        }
        if let Some(v) = self.original_text(&["Header", "References"]) {
            header.insert("References".into(), v);
        }
        let model = self
            .original_text(&["Header", "Model"])
            .unwrap_or_else(|| Value::String("SPMe".into()));
        header.insert("Model".into(), model);

        // Cell.
        let mut cell = Map::new();
        let cell_path =
            |key: &'static str| -> [&'static str; 3] { ["Parameterisation", "Cell", key] };
        let same_area = |a: &ParameterSet, b: &ParameterSet| a.cell.area_m2 == b.cell.area_m2;
        let pairs_key = "Number of electrode pairs connected in parallel to make a cell";
        match (
            self.original(&cell_path("Electrode area [m2]"), Class::Number, same_area),
            self.original(&cell_path(pairs_key), Class::Number, same_area),
        ) {
            (Some(a), Some(n)) => {
                cell.insert("Electrode area [m2]".into(), a);
                cell.insert(pairs_key.into(), n);
            }
            _ => {
                cell.insert(
                    "Electrode area [m2]".into(),
                    num(c.area_m2, "cell.area_m2")?,
                );
                cell.insert(pairs_key.into(), Value::from(1u64));
            }
        }
        // Thermal: mass = Density Volume; R_th = 1 / (h A_ext). The file's geometry (Volume,
        // External surface area) is kept where it has one, else a nominal one is chosen;
        // Density and h follow from the set.
        let same_mass = |a: &ParameterSet, b: &ParameterSet| a.cell.mass_kg == b.cell.mass_kg;
        let any = |_: &ParameterSet, _: &ParameterSet| true;
        let file_number = |v: Option<Value>| v.and_then(|v| v.as_f64()).filter(|x| *x > 0.0);
        let nominal_volume = (c.mass_kg / NOMINAL_DENSITY_KG_M3).log2().round().exp2();
        let file_volume = file_number(self.original(&cell_path("Volume [m3]"), Class::Number, any));
        let volume = file_volume.unwrap_or(nominal_volume);
        let density = match self.original(&cell_path("Density [kg.m-3]"), Class::Number, same_mass)
        {
            Some(d) if file_volume.is_some() => d,
            _ => num(
                preimage(c.mass_kg, c.mass_kg / volume, |d| d * volume),
                "cell.mass_kg",
            )?,
        };
        if file_volume.is_none() {
            self.warn(format!(
                "cell mass {} kg: written as a nominal Volume of {volume:e} m3 (the power of \
                 two nearest mass / {NOMINAL_DENSITY_KG_M3} kg/m3) times Density {density} kg/m3",
                c.mass_kg
            ));
        }
        cell.insert("Volume [m3]".into(), num(volume, "cell.mass_kg")?);
        cell.insert("Density [kg.m-3]".into(), density);
        let v = match self.original(
            &cell_path("Specific heat capacity [J.K-1.kg-1]"),
            Class::Number,
            |a, b| a.cell.heat_capacity_j_kg_k == b.cell.heat_capacity_j_kg_k,
        ) {
            Some(v) => v,
            None => num(c.heat_capacity_j_kg_k, "cell.heat_capacity_j_kg_k")?,
        };
        cell.insert("Specific heat capacity [J.K-1.kg-1]".into(), v);
        let same_cooling = |a: &ParameterSet, b: &ParameterSet| {
            a.cell.thermal_resistance_k_w == b.cell.thermal_resistance_k_w
        };
        let h_path = [
            "State",
            "Thermal environment",
            "Heat transfer coefficient [W.m-2.K-1]",
        ];
        let file_area = file_number(self.original(
            &cell_path("External surface area [m2]"),
            Class::Number,
            any,
        ));
        let nominal_area = (6.0 * nominal_volume.powf(2.0 / 3.0)).log2().round().exp2();
        let area = file_area.unwrap_or(nominal_area);
        let r = c.thermal_resistance_k_w;
        let h = match self.original(&h_path, Class::Number, same_cooling) {
            Some(h) if file_area.is_some() => h,
            _ if r.is_infinite() => Value::from(0.0),
            _ => num(
                preimage(r, 1.0 / (r * area), |h| 1.0 / (h * area)),
                "cell.thermal_resistance_k_w",
            )?,
        };
        if file_area.is_none() {
            self.warn(format!(
                "cell thermal resistance {r} K/W: written as a nominal External surface area of \
                 {area} m2 (the power of two nearest the surface of a cube of the nominal \
                 volume) and Heat transfer coefficient {h} W/m2/K{}",
                if r.is_infinite() { " (adiabatic)" } else { "" }
            ));
        }
        cell.insert(
            "External surface area [m2]".into(),
            num(area, "cell.thermal_resistance_k_w")?,
        );
        let (soc0_p, soc1_p, effective) = cathode_window(p);
        if effective {
            self.warn(format!(
                "cell lithium inventory {} mol differs from the {} mol that the set's SOC-1 \
                 stoichiometries imply, and BPX derives the inventory from them: the positive \
                 electrode's window is written as the model computes it from the inventory \
                 ({soc0_p} at SOC 0, {soc1_p} at SOC 1) instead of the set's ({}, {})",
                c.lithium_inventory_mol,
                implied_inventory_mol(p),
                p.cathode.stoich_soc0,
                p.cathode.stoich_soc1
            ));
        }
        let same_cutoffs = |a: &ParameterSet, b: &ParameterSet| {
            let window = |s: &ParameterSet| {
                let (x, y, _) = cathode_window(s);
                (x, y)
            };
            cutoffs(a, window(a)) == cutoffs(b, window(b))
        };
        let (lower, upper) = cutoffs(p, (soc0_p, soc1_p));
        for (key, fresh) in [
            ("Lower voltage cut-off [V]", lower),
            ("Upper voltage cut-off [V]", upper),
        ] {
            let v = match self.original(&cell_path(key), Class::Number, same_cutoffs) {
                Some(v) => v,
                None => num(fresh, "cell")?,
            };
            cell.insert(key.into(), v);
        }
        if self
            .original(
                &cell_path("Lower voltage cut-off [V]"),
                Class::Number,
                same_cutoffs,
            )
            .is_none()
        {
            if !(lower > 0.0 && upper > lower) {
                return Err(invalid(
                    "anode.ocp",
                    format!("the open-circuit voltage runs from {lower} V at SOC 0 to {upper} V at SOC 1"),
                ));
            }
            self.warn(format!(
                "voltage cut-offs are not part of a parameter set: written as the open-circuit \
                 voltage at SOC 0 and SOC 1 at the reference temperature ({lower} V, {upper} V)"
            ));
        }
        for (key, value, field, same) in [
            (
                "Nominal cell capacity [A.h]",
                c.one_c_current_a,
                "cell.one_c_current_a",
                (|a: &ParameterSet, b: &ParameterSet| {
                    a.cell.one_c_current_a == b.cell.one_c_current_a
                }) as fn(&ParameterSet, &ParameterSet) -> bool,
            ),
            (
                "Reference temperature [K]",
                c.reference_temp_k,
                "cell.reference_temp_k",
                |a, b| a.cell.reference_temp_k == b.cell.reference_temp_k,
            ),
        ] {
            let v = match self.original(&cell_path(key), Class::Number, same) {
                Some(v) => v,
                None => num(value, field)?,
            };
            cell.insert(key.into(), v);
        }

        // Electrolyte.
        let el = &p.electrolyte;
        let mut electrolyte = Map::new();
        let el_path =
            |key: &'static str| -> [&'static str; 3] { ["Parameterisation", "Electrolyte", key] };
        let v = match self.original(
            &el_path("Cation transference number"),
            Class::Number,
            |a, b| a.electrolyte.transference_number == b.electrolyte.transference_number,
        ) {
            Some(v) => v,
            None => num(el.transference_number, "electrolyte.transference_number")?,
        };
        electrolyte.insert("Cation transference number".into(), v);
        let v = match self.original(&el_path("Diffusivity [m2.s-1]"), Class::Function, |a, b| {
            a.electrolyte.diffusivity == b.electrolyte.diffusivity
                && a.cell.reference_temp_k == b.cell.reference_temp_k
        }) {
            Some(v) => v,
            None => self.property("diffusivity", &el.diffusivity)?,
        };
        electrolyte.insert("Diffusivity [m2.s-1]".into(), v);
        let v = match self.original(&el_path("Conductivity [S.m-1]"), Class::Function, |a, b| {
            a.electrolyte.conductivity == b.electrolyte.conductivity
                && a.cell.reference_temp_k == b.cell.reference_temp_k
        }) {
            Some(v) => v,
            None => self.property("conductivity", &el.conductivity)?,
        };
        electrolyte.insert("Conductivity [S.m-1]".into(), v);
        for (key, value, field, same) in [
            (
                "Diffusivity activation energy [J.mol-1]",
                el.diffusivity_activation_j_mol,
                "electrolyte.diffusivity_activation_j_mol",
                (|a: &ParameterSet, b: &ParameterSet| {
                    a.electrolyte.diffusivity_activation_j_mol
                        == b.electrolyte.diffusivity_activation_j_mol
                }) as fn(&ParameterSet, &ParameterSet) -> bool,
            ),
            (
                "Conductivity activation energy [J.mol-1]",
                el.conductivity_activation_j_mol,
                "electrolyte.conductivity_activation_j_mol",
                |a, b| {
                    a.electrolyte.conductivity_activation_j_mol
                        == b.electrolyte.conductivity_activation_j_mol
                },
            ),
        ] {
            let v = match self.original(&el_path(key), Class::Number, same) {
                Some(v) => v,
                None => num(value, field)?,
            };
            electrolyte.insert(key.into(), v);
        }

        // Separator.
        let mut separator = Map::new();
        let sep_path =
            |key: &'static str| -> [&'static str; 3] { ["Parameterisation", "Separator", key] };
        let v = match self.original(&sep_path("Thickness [m]"), Class::Number, |a, b| {
            a.separator.thickness_m == b.separator.thickness_m
        }) {
            Some(v) => v,
            None => num(p.separator.thickness_m, "separator.thickness_m")?,
        };
        separator.insert("Thickness [m]".into(), v);
        let same_pores = |a: &ParameterSet, b: &ParameterSet| {
            a.separator.electrolyte_fraction == b.separator.electrolyte_fraction
                && a.bruggeman_exponents()[1] == b.bruggeman_exponents()[1]
        };
        match (
            self.original(&sep_path("Porosity"), Class::Number, same_pores),
            self.original(&sep_path("Transport efficiency"), Class::Number, same_pores),
        ) {
            (Some(a), Some(b)) => {
                separator.insert("Porosity".into(), a);
                separator.insert("Transport efficiency".into(), b);
            }
            _ => {
                let (eps, b) = (p.separator.electrolyte_fraction, p.bruggeman_exponents()[1]);
                let eff = preimage(b, eps.powf(b), |t| t.ln() / eps.ln());
                separator.insert(
                    "Porosity".into(),
                    num(eps, "separator.electrolyte_fraction")?,
                );
                separator.insert(
                    "Transport efficiency".into(),
                    num(eff, "separator.bruggeman")?,
                );
            }
        }

        let negative = self.electrode("Negative electrode", 0)?;
        let positive = self.electrode("Positive electrode", 2)?;

        // User-defined: what only battery-sim reads.
        let mut user = Map::new();
        if let Some(v) = self.original_text(&["Parameterisation", "User-defined", "description"]) {
            user.insert("description".into(), v);
        }
        let user_path =
            |key: &'static str| -> [&'static str; 3] { ["Parameterisation", "User-defined", key] };
        if el.thermodynamic_factor != ElectrolyteProperty::Constant(1.0) {
            let v = match self.original(
                &user_path(USER_THERMODYNAMIC_FACTOR),
                Class::Function,
                |a, b| {
                    a.electrolyte.thermodynamic_factor == b.electrolyte.thermodynamic_factor
                        && a.cell.reference_temp_k == b.cell.reference_temp_k
                        && a.electrolyte.transference_number == b.electrolyte.transference_number
                },
            ) {
                Some(v) => v,
                None => self.property("thermodynamic factor", &el.thermodynamic_factor)?,
            };
            user.insert(USER_THERMODYNAMIC_FACTOR.into(), v);
            self.warn(format!(
                "electrolyte thermodynamic factor: BPX assumes an ideal electrolyte (1); written \
                 as User-defined `{USER_THERMODYNAMIC_FACTOR}`, which battery-sim reads back and \
                 PyBaMM ignores"
            ));
        }
        if c.contact_resistance_ohm != 0.0 {
            let v = match self.original(
                &user_path(USER_CONTACT_RESISTANCE),
                Class::Number,
                |a, b| a.cell.contact_resistance_ohm == b.cell.contact_resistance_ohm,
            ) {
                Some(v) => v,
                None => num(c.contact_resistance_ohm, "cell.contact_resistance_ohm")?,
            };
            user.insert(USER_CONTACT_RESISTANCE.into(), v);
            self.warn(format!(
                "cell contact resistance: BPX has no field; written as User-defined \
                 `{USER_CONTACT_RESISTANCE}`, which PyBaMM ignores (its own needs the \
                 \"contact resistance\" model option)"
            ));
        }
        for (key, r, name) in [
            (
                USER_FILM_RESISTANCE[0],
                p.anode.film_resistance_ohm_m2,
                "anode",
            ),
            (
                USER_FILM_RESISTANCE[1],
                p.cathode.film_resistance_ohm_m2,
                "cathode",
            ),
        ] {
            if r != 0.0 {
                let v = match self.original(&user_path(key), Class::Number, |a, b| {
                    a.anode.film_resistance_ohm_m2 == b.anode.film_resistance_ohm_m2
                        && a.cathode.film_resistance_ohm_m2 == b.cathode.film_resistance_ohm_m2
                }) {
                    Some(v) => v,
                    None => num(r, &format!("{name}.film_resistance_ohm_m2"))?,
                };
                user.insert(key.into(), v);
                self.warn(format!(
                    "{name} film resistance: BPX has no field; written as User-defined `{key}`, \
                     which PyBaMM ignores"
                ));
            }
        }

        let mut par = Map::new();
        par.insert("Cell".into(), Value::Object(cell));
        par.insert("Electrolyte".into(), Value::Object(electrolyte));
        par.insert("Negative electrode".into(), negative);
        par.insert("Positive electrode".into(), positive);
        par.insert("Separator".into(), Value::Object(separator));
        if !user.is_empty() {
            par.insert("User-defined".into(), Value::Object(user));
        }

        // State: the initial concentration is the set's; the temperatures are the file's,
        // else the reference temperature.
        let mut ic = Map::new();
        if let Some(v) =
            self.original_text(&["State", "Initial conditions", "Initial state-of-charge"])
        {
            ic.insert("Initial state-of-charge".into(), v);
        }
        let t_ref = num(c.reference_temp_k, "cell.reference_temp_k")?;
        let v = self
            .original_text(&["State", "Initial conditions", "Initial temperature [K]"])
            .unwrap_or_else(|| t_ref.clone());
        ic.insert("Initial temperature [K]".into(), v);
        let key = "Initial electrolyte concentration [mol.m-3]";
        let v = match self.original(
            &["State", "Initial conditions", key],
            Class::Number,
            |a, b| {
                a.electrolyte.initial_concentration_mol_m3
                    == b.electrolyte.initial_concentration_mol_m3
            },
        ) {
            Some(v) => v,
            None => num(
                el.initial_concentration_mol_m3,
                "electrolyte.initial_concentration_mol_m3",
            )?,
        };
        ic.insert(key.into(), v);
        let mut te = Map::new();
        let v = self
            .original_text(&["State", "Thermal environment", "Ambient temperature [K]"])
            .unwrap_or(t_ref);
        te.insert("Ambient temperature [K]".into(), v);
        te.insert("Heat transfer coefficient [W.m-2.K-1]".into(), h);
        let mut state = Map::new();
        state.insert("Initial conditions".into(), Value::Object(ic));
        state.insert("Thermal environment".into(), Value::Object(te));

        let mut root = Map::new();
        root.insert("Header".into(), Value::Object(header));
        root.insert("Parameterisation".into(), Value::Object(par));
        root.insert("State".into(), Value::Object(state));
        if let Some(v) = self.original_text(&["Validation"]) {
            root.insert("Validation".into(), v);
        }
        Ok((Value::Object(root), self.warnings))
    }
}

/// `set` as BPX JSON text, with the warnings; `original` supplies values to copy.
pub(super) fn write(
    set: &ParameterSet,
    original: Option<Original>,
) -> Result<(String, Vec<String>), ParamError> {
    let writer = Writer {
        set,
        original,
        warnings: Vec::new(),
    };
    let (value, warnings) = writer.write()?;
    let mut text = serde_json::to_string_pretty(&value)
        .map_err(|e| ParamError::Syntax(format!("BPX JSON: {e}")))?;
    text.push('\n');
    Ok((text, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bpx::expr::Expression;

    #[test]
    fn closed_forms_match_the_correlations() {
        let g = Expression::parse(&graphite_lgc_expression()).unwrap();
        for i in 0..=200 {
            let x = i as f64 / 200.0;
            let (a, b) = (g.eval(x), Ocp::GraphiteLgc.potential_v(x));
            assert!((a - b).abs() <= 1e-13 * b.abs().max(1.0), "{x}: {a} vs {b}");
        }
        let (t_ref, tp) = (298.15, 0.45);
        for prop in [
            ElectrolyteProperty::DiffusivityValoenReimers,
            ElectrolyteProperty::ConductivityLgcFit,
            ElectrolyteProperty::ThermodynamicFactorValoenReimers,
        ] {
            let (s, _) = electrolyte_expression(&prop, t_ref, tp).unwrap();
            let e = Expression::parse(&s).unwrap();
            for i in 0..=160 {
                let c = i as f64 * 50.0;
                let (a, b) = (e.eval(c), prop.eval(c, t_ref, tp, t_ref));
                assert!(
                    (a - b).abs() <= 1e-12 * b.abs().max(1e-300),
                    "{prop:?} at {c}: {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn preimage_finds_an_exact_inverse() {
        let eps: f64 = 0.24;
        let b = 1.8;
        let t = preimage(b, eps.powf(b), |t| t.ln() / eps.ln());
        assert_eq!(t.ln() / eps.ln(), b);
    }
}
