//! Writing a [`ParameterSet`] as BPX 1.1, with the list of what BPX cannot say for it: one
//! section of the file per module, each copying the original file's values where the set
//! still holds them.

mod cell;
mod closed_forms;
mod electrode;
mod electrolyte;
mod function;
mod numbers;
mod separator;
mod state;
mod user;

use super::invalid;
use crate::forms::ModelForm;
use crate::params::{ParamError, ParameterSet, ReferenceCodeDefects};
use numbers::{num, preimage};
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

/// A write in progress: the set, the file to copy from, and the warnings so far.
struct Writer<'a> {
    set: &'a ParameterSet,
    original: Option<Original<'a>>,
    warnings: Vec<String>,
}

/// The path of `key` in the section `section` of `Parameterisation`.
fn at(section: &'static str, key: &'static str) -> [&'static str; 3] {
    ["Parameterisation", section, key]
}

impl Writer<'_> {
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

    /// The original's values at both `paths`, if it gives both (see [`Writer::original`]).
    fn original_pair(
        &self,
        paths: [&[&str]; 2],
        same: impl Fn(&ParameterSet, &ParameterSet) -> bool,
    ) -> Option<(Value, Value)> {
        match (
            self.original(paths[0], Class::Number, &same),
            self.original(paths[1], Class::Number, &same),
        ) {
            (Some(a), Some(b)) => Some((a, b)),
            _ => None,
        }
    }

    /// The number at `path`: the original's (see [`Writer::original`]), else `value`.
    fn number(
        &self,
        path: &[&str],
        same: impl Fn(&ParameterSet, &ParameterSet) -> bool,
        value: f64,
        field: &str,
    ) -> Result<Value, ParamError> {
        match self.original(path, Class::Number, same) {
            Some(v) => Ok(v),
            None => num(value, field),
        }
    }

    /// The function at `path`: the original's (see [`Writer::original`]), else `fresh`.
    fn function(
        &mut self,
        path: &[&str],
        same: impl Fn(&ParameterSet, &ParameterSet) -> bool,
        fresh: impl FnOnce(&mut Self) -> Result<Value, ParamError>,
    ) -> Result<Value, ParamError> {
        match self.original(path, Class::Function, same) {
            Some(v) => Ok(v),
            None => fresh(self),
        }
    }

    /// `Porosity` and `Transport efficiency` B = eps^b of `section` (region `region` of
    /// the set's Bruggeman exponents, `name` in its field names).
    fn pores(
        &self,
        section: &'static str,
        name: &str,
        region: usize,
        porosity: impl Fn(&ParameterSet) -> f64,
    ) -> Result<(Value, Value), ParamError> {
        let brugg = |s: &ParameterSet| s.bruggeman_exponents()[region];
        let same =
            |a: &ParameterSet, b: &ParameterSet| porosity(a) == porosity(b) && brugg(a) == brugg(b);
        let paths = [
            &at(section, "Porosity")[..],
            &at(section, "Transport efficiency")[..],
        ];
        if let Some(pair) = self.original_pair(paths, same) {
            return Ok(pair);
        }
        let (eps, b) = (porosity(self.set), brugg(self.set));
        let eff = preimage(b, eps.powf(b), |t| t.ln() / eps.ln());
        Ok((
            num(eps, &format!("{name}.electrolyte_fraction"))?,
            num(eff, &format!("{name}.bruggeman"))?,
        ))
    }

    fn warn(&mut self, w: String) {
        self.warnings.push(w);
    }

    /// Refuses a set that BPX cannot hold and warns of what it does not write.
    fn check(&mut self) -> Result<(), ParamError> {
        let p = self.set;
        if p.cell.charge_transfer_coefficient != 0.5 {
            return Err(invalid(
                "cell.charge_transfer_coefficient",
                format!(
                    "is {}; BPX fixes the charge-transfer coefficient at 0.5 (symmetric \
                     Butler-Volmer), so this set cannot be written as BPX",
                    p.cell.charge_transfer_coefficient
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
        Ok(())
    }

    /// The `Header` section.
    fn header(&self) -> Map<String, Value> {
        let p = self.set;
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
        header
    }

    /// The whole file, and the warnings.
    fn write(mut self) -> Result<(Value, Vec<String>), ParamError> {
        self.check()?;
        let header = self.header();
        let (cell, heat_transfer) = self.cell()?;
        let electrolyte = self.electrolyte()?;
        let separator = self.separator()?;
        let negative = self.electrode(&electrode::NEGATIVE)?;
        let positive = self.electrode(&electrode::POSITIVE)?;
        let user = self.user()?;

        let mut par = Map::new();
        par.insert("Cell".into(), Value::Object(cell));
        par.insert("Electrolyte".into(), Value::Object(electrolyte));
        par.insert("Negative electrode".into(), negative);
        par.insert("Positive electrode".into(), positive);
        par.insert("Separator".into(), Value::Object(separator));
        if !user.is_empty() {
            par.insert("User-defined".into(), Value::Object(user));
        }
        let state = self.state(heat_transfer)?;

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
