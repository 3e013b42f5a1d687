//! The two layouts of a BPX file (0.x and 1.x), the hints for a field of the other one, and
//! the conversion of a 0.x file to the 1.x layout.

use serde_json::{Map, Value};

/// The particle fields of BPX 1.x only.
pub(super) const HYSTERESIS_KEYS: [&str; 3] = [
    "OCP (lithiation) [V]",
    "OCP (delithiation) [V]",
    "OCP hysteresis decay constant",
];

/// The two layouts of a BPX file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Layout {
    /// BPX 0.x: temperatures in Cell, the initial concentration in Electrolyte, no State.
    V0,
    /// BPX 1.x: a State section.
    V1,
}

/// A v1.x field found in a v0.x file or the other way round: why it is refused.
pub(super) fn layout_hint(layout: Layout, key: &str) -> Option<String> {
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

/// Moves the 0.x fields of a file to where 1.x keeps them, as `bpx` converts a legacy file:
/// with an initial SOC of 1 (so that PyBaMM starts a re-written file where it starts the
/// original), and without inventing the fields it does not have.
pub(super) fn to_v1_layout(root: &mut Value) {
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
