//! Reading a BPX file into a [`ParameterSet`]: the layout, every field's checks, and the
//! mapping onto the model (see the module doc of [`super`] for the mapping), one section
//! of the file per module.

mod cell;
mod electrode;
mod electrolyte;
mod function;
mod header;
mod json;
mod layout;
mod separator;
mod state;
mod user;
mod validation;

pub(super) use cell::implied_inventory_mol;
pub(super) use electrode::rate_constant_ref;
pub use state::DEFAULT_INITIAL_CONCENTRATION_MOL_M3;

use super::{invalid, BpxConditions, USER_THERMODYNAMIC_FACTOR};
use crate::correlations::ElectrolyteProperty;
use crate::forms::ModelForm;
use crate::params::{ParamError, ParameterSet, ReferenceCodeDefects};
use json::{kind, Obj};
use layout::{layout_hint, Layout};
use serde_json::Value;

/// The largest BPX text accepted, bytes (a file of five 65537-point tables is about 8 MiB).
pub const MAX_BPX_BYTES: usize = 32 << 20;

/// A file read: the set, what else the file says, and the file itself in the 1.x layout.
pub(super) struct Read {
    pub set: ParameterSet,
    pub conditions: BpxConditions,
    pub notes: Vec<String>,
    /// The file's JSON with the 0.x fields moved to where 1.x has them.
    pub source: Value,
}

/// Reads and checks a BPX text.
pub(super) fn read(text: &str) -> Result<Read, ParamError> {
    let root = parse(text)?;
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
    let header = header::header(&top)?;
    let (layout, mut notes) = (header.layout, header.notes);
    let par = sections(&top, layout)?;
    let cell = cell::cell(&par, layout)?;
    let conditions = BpxConditions {
        lower_cutoff_v: cell.lower_cutoff_v,
        upper_cutoff_v: cell.upper_cutoff_v,
        ..BpxConditions::default()
    };
    let electrolyte = par.object("Electrolyte")?;
    let state = state::state(
        &top,
        &cell.obj,
        &electrolyte,
        layout,
        conditions,
        &mut notes,
    )?;
    let c_e0 = state.initial_concentration_mol_m3()?;
    let thermal_resistance_k_w = cell.thermal_resistance_k_w(state.heat_transfer)?;
    let electrolyte = electrolyte::electrolyte(electrolyte, layout)?;
    let separator = separator::separator(&par)?;
    let neg = electrode::electrode(&par, "Negative electrode", layout)?;
    let posi = electrode::electrode(&par, "Positive electrode", layout)?;
    let user = user::user(&par)?;
    validation::validation(&top)?;

    let name = header.obj.opt_string("Title")?.unwrap_or("bpx").to_string();
    let description = header
        .obj
        .opt_string("Description")?
        .unwrap_or("")
        .to_string();
    let bruggeman = separator
        .bruggeman
        .expect("the separator's exponent is read");
    let [film_n, film_p] = user.film_resistance_ohm_m2;
    let mut set = ParameterSet {
        name,
        description,
        cell: cell.params(thermal_resistance_k_w, user.contact_resistance_ohm),
        anode: neg.anode(c_e0, film_n),
        separator,
        cathode: posi.cathode(c_e0, film_p),
        // Every region has its own Bruggeman exponent; this default is the separator's.
        electrolyte: electrolyte.params(c_e0, bruggeman, user.thermodynamic_factor)?,
        reference_code_defects: ReferenceCodeDefects::default(),
        model_form: ModelForm::default(),
        degradation: user.degradation,
    };
    set.cell.lithium_inventory_mol = implied_inventory_mol(&set);
    check_set(&set)?;
    if let Some(soc) = state.conditions.initial_soc {
        notes.push(format!(
            "State.Initial conditions.Initial state-of-charge {soc} is not part of a parameter \
             set: start the cell there yourself"
        ));
    }

    let mut source = root.clone();
    if layout == Layout::V0 {
        layout::to_v1_layout(&mut source);
    }
    Ok(Read {
        set,
        conditions: state.conditions,
        notes,
        source,
    })
}

/// The text as JSON, refused if too long.
fn parse(text: &str) -> Result<Value, ParamError> {
    if text.len() > MAX_BPX_BYTES {
        return Err(ParamError::Syntax(format!(
            "BPX text is {} bytes; at most {MAX_BPX_BYTES} are accepted",
            text.len()
        )));
    }
    serde_json::from_str(text).map_err(|e| {
        ParamError::Syntax(format!(
            "BPX JSON: {}",
            crate::quote::cut(&e.to_string(), 480)
        ))
    })
}

/// Checks the top-level keys and those of `Parameterisation`, and returns the latter.
fn sections<'a>(top: &Obj<'a>, layout: Layout) -> Result<Obj<'a>, ParamError> {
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
    Ok(par)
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
