//! BPX import and export: the expression grammar and its limits, the reader's checks, and
//! the round trips (to the bit) of sets read from BPX and of the built-in set.

use battery_model::bpx::{BpxFile, Expression, MAX_EXPRESSION_DEPTH};
use battery_model::correlations::{ElectrolyteProperty, Ocp};
use battery_model::degradation::{DegradationParams, PlatingLaw, PlatingSite, SeiLaw};
use battery_model::{CellConfig, Grid, Model, Outputs, ParameterSet};
use proptest::prelude::*;
use serde_json::{json, Value};
use std::time::{Duration, Instant};

/// The stack of [`on_small_stack`]: a quarter of a spawned thread's default.
const STACK: usize = 512 * 1024;
const CHEN2020: &str = include_str!("data/chen2020_bpx.json");

fn eval(s: &str, x: f64) -> f64 {
    Expression::parse(s)
        .unwrap_or_else(|e| panic!("{s}: {e}"))
        .eval(x)
}

fn chen() -> Value {
    serde_json::from_str(CHEN2020).unwrap()
}

/// `f` run on a thread with a small stack ([`STACK`]): a depth-64 parse needs well under
/// that even unoptimised, while a parser that recursed per character would need gigabytes
/// for the inputs below.
fn on_small_stack<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::Builder::new()
        .stack_size(STACK)
        .spawn(f)
        .unwrap()
        .join()
        .unwrap()
}

/// The error of reading `doc`, as text.
fn refusal(doc: &Value) -> String {
    match ParameterSet::from_bpx_json(&doc.to_string()) {
        Ok(_) => panic!("accepted: {doc}"),
        Err(e) => e.to_string(),
    }
}

fn electrode<'a>(doc: &'a mut Value, side: &str) -> &'a mut serde_json::Map<String, Value> {
    doc["Parameterisation"][side].as_object_mut().unwrap()
}

/// `a == b`, reporting only which parts differ (a set's Debug runs to megabytes of tables).
#[track_caller]
fn assert_same_set(a: &ParameterSet, b: &ParameterSet) {
    if a == b {
        return;
    }
    let mut parts = Vec::new();
    if a.name != b.name || a.description != b.description {
        parts.push(format!("name/description: {:?} vs {:?}", a.name, b.name));
    }
    if a.cell != b.cell {
        parts.push(format!("cell: {:?} vs {:?}", a.cell, b.cell));
    }
    for (name, x, y) in [
        ("anode", &a.anode, &b.anode),
        ("cathode", &a.cathode, &b.cathode),
    ] {
        if x != y {
            let mut fields = Vec::new();
            if x.ocp != y.ocp {
                fields.push("ocp".to_string());
            }
            if x.diffusivity_of_stoichiometry != y.diffusivity_of_stoichiometry {
                fields.push("diffusivity_of_stoichiometry".to_string());
            }
            if x.entropic_coefficient_v_k != y.entropic_coefficient_v_k {
                fields.push("entropic_coefficient_v_k".to_string());
            }
            let scalars = |e: &battery_model::params::ElectrodeParams| {
                [
                    e.thickness_m,
                    e.particle_radius_m,
                    e.solid_fraction,
                    e.electrolyte_fraction,
                    e.diffusivity_ref_m2_s,
                    e.diffusivity_activation_j_mol,
                    e.rate_constant_ref,
                    e.rate_activation_j_mol,
                    e.max_concentration_mol_m3,
                    e.stoich_soc0,
                    e.stoich_soc1,
                    e.film_resistance_ohm_m2,
                    e.bruggeman.unwrap_or(-1.0),
                    e.solid_conductivity_s_m.unwrap_or(-1.0),
                    e.solid_bruggeman,
                ]
            };
            if scalars(x) != scalars(y) {
                fields.push(format!("{:?} vs {:?}", scalars(x), scalars(y)));
            }
            parts.push(format!("{name}: {}", fields.join("; ")));
        }
    }
    if a.separator != b.separator {
        parts.push(format!("separator: {:?} vs {:?}", a.separator, b.separator));
    }
    if a.electrolyte != b.electrolyte {
        parts.push("electrolyte".to_string());
    }
    if a.reference_code_defects != b.reference_code_defects || a.model_form != b.model_form {
        parts.push("defects/model form".to_string());
    }
    panic!("the sets differ: {}", parts.join("\n"));
}

// ---- the grammar ----------------------------------------------------------------------

#[test]
fn powers_bind_tighter_than_signs_and_associate_to_the_right_as_in_python() {
    assert_eq!(eval("-x**2", 3.0), -9.0);
    assert_eq!(eval("(-x)**2", 3.0), 9.0);
    assert_eq!(eval("2**3**2", 0.0), 512.0);
    assert_eq!(eval("(2**3)**2", 0.0), 64.0);
    assert_eq!(eval("-2**-2", 0.0), -0.25);
    assert_eq!(eval("2**-1", 0.0), 0.5);
    assert_eq!(eval("--x", 2.0), 2.0);
    assert_eq!(eval("+-+x", 2.0), -2.0);
    assert_eq!(eval("2 * -x ** 2", 3.0), -18.0);
    assert_eq!(eval("-x ** 2 ** -1", 4.0), -2.0);
    assert_eq!(eval("exp(-x**2)", 2.0), (-4.0f64).exp());
}

#[test]
fn products_bind_tighter_than_sums_and_both_associate_to_the_left() {
    assert_eq!(eval("1 + 2 * 3", 0.0), 7.0);
    assert_eq!(eval("(1 + 2) * 3", 0.0), 9.0);
    assert_eq!(eval("10 - 4 - 3", 0.0), 3.0);
    assert_eq!(eval("64 / 4 / 2", 0.0), 8.0);
    assert_eq!(eval("2 * 3 / 4", 0.0), 1.5);
    // True division, as in Python 3.
    assert_eq!(eval("7 / 2", 0.0), 3.5);
    assert_eq!(eval("1 / 3", 0.0), 1.0 / 3.0);
}

#[test]
fn numbers_whitespace_and_functions() {
    assert_eq!(eval("1e-5", 0.0), 1e-5);
    assert_eq!(eval("1E+3", 0.0), 1000.0);
    assert_eq!(eval(".5", 0.0), 0.5);
    assert_eq!(eval("5.", 0.0), 5.0);
    assert_eq!(eval("1.5e2", 0.0), 150.0);
    assert_eq!(eval("0", 0.0), 0.0);
    assert_eq!(eval("0.25", 0.0), 0.25);
    assert_eq!(eval("\t x*2  +  1 ", 1.0), 3.0);
    assert_eq!(eval("tanh( x )", 0.5), 0.5f64.tanh());
    assert_eq!(eval("cosh(x)", 0.5), 0.5f64.cosh());
    assert_eq!(eval("exp(1)", 0.0), 1f64.exp());
    // The same float as Python reads from the same text.
    assert_eq!(eval("8.793999999999999e-17", 0.0), 8.793999999999999e-17);
    // A line from the About:Energy NMC file, with its double space.
    let ocp = "9.47057878e-01 * exp(-1.59418743e+02  * x) - 3.50928033e+04 + 1.64230269e-01 \
               * tanh(-4.55509094e+01 * (x - 3.24116012e-02 ))";
    let x: f64 = 0.3;
    let want = 9.47057878e-01 * (-1.59418743e+02 * x).exp() - 3.50928033e+04
        + 1.64230269e-01 * (-4.55509094e+01 * (x - 3.24116012e-02)).tanh();
    assert_eq!(eval(ocp, x), want);
}

#[test]
fn what_bpx_does_not_allow_is_refused_with_the_reason() {
    for (text, says) in [
        ("sqrt(x)", "unknown function `sqrt`"),
        ("log(x)", "unknown function `log`"),
        ("abs(x)", "unknown function `abs`"),
        ("T * x", "unknown variable `T`"),
        ("X", "unknown variable `X`"),
        ("x ^ 2", "unexpected character `^`"),
        ("x(2)", "not a function"),
        ("exp(x, 2)", "one argument"),
        ("", "empty"),
        ("   ", "empty"),
        ("(x", "never closed"),
        ("x)", "unexpected `)`"),
        ("x +", "ends where a value was expected"),
        ("2x", "invalid number"),
        ("1e", "exponent"),
        ("012", "leading zeros"),
        ("1.5.5", "invalid number"),
        ("x *\n 2", "line break"),
        ("x ** * 2", "expected a value"),
        ("é", "unexpected character"),
    ] {
        let e = Expression::parse(text).unwrap_err();
        assert!(e.contains(says), "{text:?}: {e}");
    }
}

// ---- the limits -----------------------------------------------------------------------

fn refused_quickly(text: String, says: &'static str) {
    let e = on_small_stack(move || {
        let t = Instant::now();
        let e = Expression::parse(&text).unwrap_err();
        assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
        e
    });
    assert!(e.contains(says), "{e}");
    assert!(e.len() < 300, "{} bytes: {e}", e.len());
}

#[test]
fn huge_and_deep_expressions_are_refused_quickly_without_deep_recursion() {
    refused_quickly("x+".repeat(512 * 1024) + "x", "at most 65536");
    refused_quickly(
        "(".repeat(100_000) + "x" + &")".repeat(100_000),
        "at most 65536",
    );
    refused_quickly("-".repeat(100_000) + "x", "at most 65536");
    // Within the length limit, the depth limit.
    refused_quickly(
        "(".repeat(30_000) + "x" + &")".repeat(30_000),
        "nested more than 64",
    );
    refused_quickly("-".repeat(60_000) + "x", "nested more than 64");
    refused_quickly(
        "exp(".repeat(10_000) + "x" + &")".repeat(10_000),
        "nested more than 64",
    );
    refused_quickly("2**".repeat(20_000) + "x", "nested more than 64");
    refused_quickly("x+".repeat(10_000) + "x", "more than 10000 operations");
    let deep = |n: usize| "(".repeat(n) + "x" + &")".repeat(n);
    assert_eq!(eval(&deep(MAX_EXPRESSION_DEPTH), 2.0), 2.0);
    assert!(Expression::parse(&deep(MAX_EXPRESSION_DEPTH + 1)).is_err());
    // A long flat expression evaluates without recursion either.
    let long = on_small_stack(|| {
        Expression::parse(&("x+".repeat(4999) + "x"))
            .unwrap()
            .eval(1.0)
    });
    assert_eq!(long, 5000.0);
}

fn mutated(base: &str, edits: &[(usize, u8, char)]) -> String {
    let mut s: Vec<char> = base.chars().collect();
    for &(at, kind, c) in edits {
        let i = at % (s.len() + 1);
        match kind {
            0 => s.insert(i, c),
            1 if i < s.len() => {
                s.remove(i);
            }
            _ if i < s.len() => s[i] = c,
            _ => s.push(c),
        }
    }
    s.into_iter().collect()
}

const VALID: [&str; 5] = [
    "1.9793 * exp(-39.3631 * x) + 0.2482 - 0.0909 * tanh(29.8538 * (x - 0.1234))",
    "(-0.1112 * x + 0.02914 + 0.3561 * exp(-((x - 0.08309) ** 2) / 0.004616)) / 1000",
    "0.1297 * (x / 1000) ** 3 - 2.51 * (x / 1000) ** 1.5 + 3.329 * (x / 1000)",
    "-2**-x**2 / cosh(.5e1 * x)",
    "((((x))))",
];

fn check_parse(s: &str) -> Result<(), TestCaseError> {
    let t = Instant::now();
    if let Ok(e) = Expression::parse(s) {
        for x in [0.0, 0.5, 1.0, 1000.0, -1.0] {
            let _ = e.eval(x);
        }
        prop_assert!(e.operations() <= 10_000);
    }
    prop_assert!(
        t.elapsed() < Duration::from_secs(1),
        "{:?} for {s:?}",
        t.elapsed()
    );
    Ok(())
}

proptest! {
    #[test]
    fn random_strings_never_panic(s in "\\PC{0,300}") {
        check_parse(&s)?;
    }

    #[test]
    fn random_operator_soup_never_panics(s in "[-+*/() x0-9.eE,a-z]{0,400}") {
        check_parse(&s)?;
    }

    #[test]
    fn mutations_of_valid_expressions_never_panic(
        base in prop::sample::select(VALID.to_vec()),
        edits in prop::collection::vec(
            (any::<usize>(), 0u8..3, prop::sample::select("()+-*/.e x0123456789,^".chars().collect::<Vec<_>>())),
            0..12,
        ),
        repeat in 1usize..2000,
    ) {
        let s = mutated(base, &edits);
        check_parse(&s)?;
        // Long repetitions of a mutated fragment too.
        check_parse(&s.repeat(repeat))?;
    }
}

// ---- the reader -----------------------------------------------------------------------

#[test]
fn chen2020_reads_as_bpx_says_and_pybamm_reads_it() {
    let p = ParameterSet::from_bpx_json(CHEN2020).unwrap();
    assert_eq!(p.name, "PyBaMM 'Chen2020' parameter set exported to BPX");
    assert_eq!(p.cell.area_m2, 0.10270000000000001);
    assert_eq!(p.cell.mass_kg, 2705.51593625498 * 2.42e-05);
    assert_eq!(p.cell.heat_capacity_j_kg_k, 653.3224510351805);
    assert_eq!(p.cell.thermal_resistance_k_w, 1.0 / (10.0 * 0.00531));
    assert_eq!(p.cell.one_c_current_a, 5.0);
    assert_eq!(p.cell.charge_transfer_coefficient, 0.5);
    assert_eq!(p.electrolyte.initial_concentration_mol_m3, 1000.0);
    assert_eq!(
        p.electrolyte.thermodynamic_factor,
        ElectrolyteProperty::Constant(1.0)
    );
    let (a, c) = (&p.anode, &p.cathode);
    assert_eq!(a.solid_fraction, 0.75);
    assert_eq!(
        (a.stoich_soc0, a.stoich_soc1),
        (0.02634579027064577, 0.9106180466524094)
    );
    assert_eq!(
        (c.stoich_soc0, c.stoich_soc1),
        (0.853974674630047, 0.2638452245913298)
    );
    assert_eq!(a.bruggeman, Some(0.125f64.ln() / 0.25f64.ln()));
    assert_eq!(a.solid_conductivity_s_m, Some(215.0));
    assert_eq!(a.solid_bruggeman, 0.0);
    let k = 96485.3329 * 7.036788051486824e-06 / (33133.0 * 1000f64.sqrt());
    assert_eq!(a.rate_constant_ref, k);
    // The entropic coefficients are 0: none.
    assert_eq!(a.entropic_coefficient_v_k, None);
    let n_li = a.solid_fraction * a.thickness_m * p.cell.area_m2 * 33133.0 * a.stoich_soc1
        + c.solid_fraction * c.thickness_m * p.cell.area_m2 * 63104.0 * c.stoich_soc1;
    assert_eq!(p.cell.lithium_inventory_mol, n_li);
    // The OCP table follows the expression.
    let u = |x: f64| {
        0.2482 + 1.9793 * (-39.3631 * x).exp()
            - 0.0909 * (-3.68395892 + 29.8538 * x).tanh()
            - 0.04478 * (-4.1302127099999995 + 14.9159 * x).tanh()
            - 0.0205 * (-18.58021732 + 30.4444 * x).tanh()
    };
    for i in 0..=1000 {
        let x = i as f64 / 1000.0 + 0.000317;
        let err = (a.ocp.potential_v(x) - u(x)).abs();
        assert!(err <= 1e-5 + 1e-5 * u(x).abs(), "{x}: {err}");
    }
    assert!(Model::new(p, Grid::default()).is_ok());
}

/// The Chen2020 fixture in the BPX 0.x layout.
fn chen_v0() -> Value {
    let mut d = chen();
    let state = d.as_object_mut().unwrap().remove("State").unwrap();
    d["Header"]["BPX"] = json!("0.4.0");
    let cell = d["Parameterisation"]["Cell"].as_object_mut().unwrap();
    cell.insert(
        "Ambient temperature [K]".into(),
        state["Thermal environment"]["Ambient temperature [K]"].clone(),
    );
    cell.insert(
        "Initial temperature [K]".into(),
        state["Initial conditions"]["Initial temperature [K]"].clone(),
    );
    // 0.x has no heat transfer coefficient: Chen's is 10, so this file is adiabatic.
    let el = d["Parameterisation"]["Electrolyte"]
        .as_object_mut()
        .unwrap();
    el.insert(
        "Initial concentration [mol.m-3]".into(),
        state["Initial conditions"]["Initial electrolyte concentration [mol.m-3]"].clone(),
    );
    d
}

#[test]
fn the_0x_and_1x_layouts_of_one_cell_give_the_same_set() {
    let v0 = ParameterSet::from_bpx_json(&chen_v0().to_string()).unwrap();
    let mut d = chen();
    d["State"]["Thermal environment"]
        .as_object_mut()
        .unwrap()
        .remove("Heat transfer coefficient [W.m-2.K-1]");
    let v1 = ParameterSet::from_bpx_json(&d.to_string()).unwrap();
    assert_same_set(&v0, &v1);
    assert!(v1.cell.thermal_resistance_k_w.is_infinite());
    // The version as a (deprecated) float, either layout.
    let mut f = chen_v0();
    f["Header"]["BPX"] = json!(0.4);
    assert_same_set(&ParameterSet::from_bpx_json(&f.to_string()).unwrap(), &v0);
    d["Header"]["BPX"] = json!(1.0);
    assert_same_set(&ParameterSet::from_bpx_json(&d.to_string()).unwrap(), &v1);
    // A field in the other layout's place is named, with where it belongs.
    let mut bad = d.clone();
    bad["Parameterisation"]["Cell"]["Ambient temperature [K]"] = json!(298.15);
    let e = refusal(&bad);
    assert!(
        e.contains("Parameterisation.Cell.Ambient temperature [K]") && e.contains("State"),
        "{e}"
    );
    let mut bad = chen_v0();
    bad["State"] = json!({});
    let e = refusal(&bad);
    assert!(e.contains("`State`") && e.contains("1.x"), "{e}");
    let mut newer = chen();
    newer["Header"]["BPX"] = json!("1.2.0");
    assert!(refusal(&newer).contains("Header.BPX"));
}

#[test]
fn a_missing_field_is_named() {
    let mut d = chen();
    electrode(&mut d, "Negative electrode").remove("Thickness [m]");
    let e = refusal(&d);
    assert!(
        e.contains("`Parameterisation.Negative electrode.Thickness [m]`: missing field"),
        "{e}"
    );
    let mut d = chen();
    d["Parameterisation"]
        .as_object_mut()
        .unwrap()
        .remove("Separator");
    assert!(refusal(&d).contains("`Parameterisation.Separator`: missing field"));
    let mut d = chen();
    d["Parameterisation"]["Cell"]
        .as_object_mut()
        .unwrap()
        .remove("Reference temperature [K]");
    assert!(refusal(&d).contains("Parameterisation.Cell.Reference temperature [K]"));
}

#[test]
fn an_unknown_field_and_a_wrong_unit_are_named() {
    let mut d = chen();
    electrode(&mut d, "Positive electrode").insert("Tortuosity".into(), json!(2.0));
    let e = refusal(&d);
    assert!(
        e.contains("`Parameterisation.Positive electrode.Tortuosity`")
            && e.contains("unknown field"),
        "{e}"
    );
    let mut d = chen();
    let n = electrode(&mut d, "Negative electrode");
    let v = n.remove("Thickness [m]").unwrap();
    n.insert("Thickness [mm]".into(), v);
    let e = refusal(&d);
    assert!(
        e.contains("unknown field `Thickness [mm]`; expected `Thickness [m]`")
            && e.contains("Parameterisation.Negative electrode.Thickness [mm]"),
        "{e}"
    );
    let mut d = chen();
    let cell = d["Parameterisation"]["Cell"].as_object_mut().unwrap();
    let v = cell.remove("Specific heat capacity [J.K-1.kg-1]").unwrap();
    cell.insert("Specific heat capacity [J.kg-1.K-1]".into(), v);
    let e = refusal(&d);
    assert!(
        e.contains("expected `Specific heat capacity [J.K-1.kg-1]`"),
        "{e}"
    );
    let mut d = chen();
    d["Header"]["Author"] = json!("me");
    assert!(refusal(&d).contains("`Header.Author`"));
}

#[test]
fn out_of_range_numbers_and_wrong_types_are_named() {
    for (side, key, value, says) in [
        (
            "Separator",
            "Porosity",
            json!(1.5),
            "strictly between 0 and 1",
        ),
        ("Negative electrode", "Thickness [m]", json!(-1e-5), "> 0"),
        (
            "Negative electrode",
            "Transport efficiency",
            json!(1.0),
            "strictly between 0 and 1",
        ),
        (
            "Positive electrode",
            "Maximum stoichiometry",
            json!(0.1),
            "must exceed the minimum",
        ),
        (
            "Negative electrode",
            "Surface area per unit volume [m-1]",
            json!(1e7),
            "exceeds 1",
        ),
        (
            "Positive electrode",
            "Diffusivity activation energy [J.mol-1]",
            json!(-5.0),
            ">= 0",
        ),
        (
            "Cell",
            "Electrode area [m2]",
            json!("big"),
            "expected a number",
        ),
        (
            "Cell",
            "Number of electrode pairs connected in parallel to make a cell",
            json!(1.5),
            "whole number",
        ),
        ("Electrolyte", "Diffusivity [m2.s-1]", json!(-1e-10), "> 0"),
        (
            "Cell",
            "Reference temperature [K]",
            json!(25.0),
            "[200, 400] K",
        ),
    ] {
        let mut d = chen();
        d["Parameterisation"][side][key] = value;
        let e = refusal(&d);
        assert!(
            e.contains(&format!("Parameterisation.{side}.{key}")) && e.contains(says),
            "{e}"
        );
    }
}

#[test]
fn nan_or_nonpositive_values_of_an_expression_are_refused_naming_the_field() {
    let mut d = chen();
    d["Parameterisation"]["Negative electrode"]["OCP [V]"] = json!("0.5 + (x - 0.5) ** 0.5");
    let e = refusal(&d);
    assert!(
        e.contains("`Parameterisation.Negative electrode.OCP [V]`") && e.contains("NaN"),
        "{e}"
    );
    let mut d = chen();
    d["Parameterisation"]["Electrolyte"]["Conductivity [S.m-1]"] = json!("(x - 500) / 1000");
    let e = refusal(&d);
    assert!(
        e.contains("Parameterisation.Electrolyte.Conductivity [S.m-1]") && e.contains("positive"),
        "{e}"
    );
    let mut d = chen();
    d["Parameterisation"]["Positive electrode"]["Entropic change coefficient [V.K-1]"] =
        json!("1e-4 / (x - 0.5)");
    let e = refusal(&d);
    assert!(
        e.contains("Entropic change coefficient") && e.contains("inf at x = 0.5"),
        "{e}"
    );
    let mut d = chen();
    d["Parameterisation"]["Positive electrode"]["OCP [V]"] = json!("4 + sqrt(x)");
    let e = refusal(&d);
    assert!(
        e.contains("Positive electrode.OCP [V]") && e.contains("sqrt"),
        "{e}"
    );
    // Too steep to tabulate: named, with the reason.
    let mut d = chen();
    d["Parameterisation"]["Positive electrode"]["OCP [V]"] = json!("4 + tanh(1e6 * (x - 0.5))");
    let e = refusal(&d);
    assert!(
        e.contains("Positive electrode.OCP [V]") && e.contains("65537 points"),
        "{e}"
    );
}

#[test]
fn an_end_where_an_expression_is_not_finite_moves_inside() {
    let mut d = chen();
    // tanh(x) / x is 0 / 0 at x = 0 and smooth everywhere else.
    d["Parameterisation"]["Negative electrode"]["OCP [V]"] = json!("0.1 * tanh(x) / x");
    let p = ParameterSet::from_bpx_json(&d.to_string()).unwrap();
    let Ocp::Table(t) = &p.anode.ocp else {
        panic!()
    };
    assert_eq!(t.x()[0], 1.0 / 1048576.0);
    assert_eq!(*t.x().last().unwrap(), 1.0);
    assert!((p.anode.ocp.potential_v(0.0) - 0.1).abs() < 1e-6);
}

#[test]
fn tables_are_sorted_and_extended_linearly_as_pybamm_does() {
    let mut d = chen();
    d["Parameterisation"]["Negative electrode"]["OCP [V]"] =
        json!({"x": [1.0, 0.0, 0.5], "y": [0.0, 1.0, 0.6]});
    let p = ParameterSet::from_bpx_json(&d.to_string()).unwrap();
    assert_eq!(p.anode.ocp.potential_v(0.25), 0.8);
    assert!((p.anode.ocp.potential_v(-0.5) - 1.4).abs() < 1e-12);
    assert!((p.anode.ocp.potential_v(1.5) - -0.6).abs() < 1e-12);
    d["Parameterisation"]["Negative electrode"]["OCP [V]"] =
        json!({"x": [0.0, 0.0], "y": [1.0, 2.0]});
    assert!(refusal(&d).contains("two points at x = 0"));
    d["Parameterisation"]["Negative electrode"]["OCP [V]"] = json!({"x": [0.0, 1.0], "y": [1.0]});
    assert!(refusal(&d).contains("Negative electrode.OCP [V]"));
    d["Parameterisation"]["Negative electrode"]["OCP [V]"] =
        json!({"x": [0.0, 1.0], "y": [1.0, 0.1], "z": []});
    assert!(refusal(&d).contains("OCP [V].z"));
}

#[test]
fn a_blended_electrode_and_an_spm_file_are_refused_saying_why() {
    let mut d = chen();
    let p = electrode(&mut d, "Positive electrode");
    let mut particle = serde_json::Map::new();
    for key in [
        "Particle radius [m]",
        "Surface area per unit volume [m-1]",
        "Maximum concentration [mol.m-3]",
        "Minimum stoichiometry",
        "Maximum stoichiometry",
        "Diffusivity [m2.s-1]",
        "Diffusivity activation energy [J.mol-1]",
        "OCP [V]",
        "Entropic change coefficient [V.K-1]",
        "Reaction rate constant [mol.m-2.s-1]",
        "Reaction rate constant activation energy [J.mol-1]",
    ] {
        particle.insert(key.into(), p.remove(key).unwrap());
    }
    let single = json!({ "Primary": particle.clone() });
    p.insert("Particle".into(), single);
    // One material in a `Particle` object is a single-material electrode.
    let one = ParameterSet::from_bpx_json(&d.to_string()).unwrap();
    assert_same_set(&one, &ParameterSet::from_bpx_json(CHEN2020).unwrap());
    d["Parameterisation"]["Positive electrode"]["Particle"] =
        json!({ "Large": particle.clone(), "Small": particle });
    let e = refusal(&d);
    assert!(
        e.contains("`Parameterisation.Positive electrode.Particle`") && e.contains("blended"),
        "{e}"
    );

    let mut spm = chen();
    spm["Header"]["Model"] = json!("SPM");
    let e = refusal(&spm);
    assert!(
        e.contains("`Header.Model`") && e.contains("SPM") && e.contains("Electrolyte"),
        "{e}"
    );
}

#[test]
fn user_defined_fields_other_than_battery_sims_are_refused_naming_them() {
    let mut d = chen();
    d["Parameterisation"]["User-defined"] = json!({
        "description": "tests",
        "Negative electrode lithiation OCP [V]": {"x": [0.0, 1.0], "y": [1.0, 0.1]},
    });
    let e = refusal(&d);
    assert!(
        e.contains("`Parameterisation.User-defined.Negative electrode lithiation OCP [V]`"),
        "{e}"
    );
    d["Parameterisation"]["User-defined"] =
        json!({ "battery-sim: contact resistance [mOhm]": 1.0 });
    let e = refusal(&d);
    assert!(
        e.contains("expected `battery-sim: contact resistance [Ohm]`"),
        "{e}"
    );
    d["Parameterisation"]["User-defined"] = json!({
        "description": "tests",
        "battery-sim: contact resistance [Ohm]": 0.002,
        "battery-sim: thermodynamic factor": "1 + 0.5 * (x / 1000) ** 1.5",
        "battery-sim: negative electrode film resistance [Ohm.m2]": 1e-3,
    });
    let file = BpxFile::from_json(&d.to_string()).unwrap();
    let p = file.set();
    assert_eq!(p.cell.contact_resistance_ohm, 0.002);
    assert_eq!(p.anode.film_resistance_ohm_m2, 1e-3);
    let tdf = p
        .electrolyte
        .thermodynamic_factor
        .eval(2000.0, 298.15, 0.3, 298.15);
    assert!((tdf - (1.0 + 0.5 * 2f64.powf(1.5))).abs() < 1e-4);
    // ... and are written back.
    let (text, warnings) = file.to_bpx_json(p).unwrap();
    assert!(text.contains("\"description\": \"tests\""), "{text}");
    assert!(text.contains("\"1 + 0.5 * (x / 1000) ** 1.5\""));
    assert_same_set(&ParameterSet::from_bpx_json(&text).unwrap(), p);
    assert!(
        warnings.iter().any(|w| w.contains("thermodynamic factor")),
        "{warnings:?}"
    );
}

#[test]
fn side_reactions_are_read_from_user_defined_under_pybamms_names_and_written_back() {
    let mut d = chen();
    d["Parameterisation"]["User-defined"] = json!({
        "battery-sim: SEI law": "solvent-diffusion-limited",
        "battery-sim: lithium plating law": "irreversible",
        "battery-sim: lithium plating site": "electrode-average",
        "SEI solvent diffusivity [m2.s-1]": 3e-22,
        "Lithium plating kinetic rate constant [m.s-1]": 2e-9,
        "battery-sim: side reaction acceleration": 10.0,
    });
    let p = ParameterSet::from_bpx_json(&d.to_string()).unwrap();
    let g = p.degradation;
    assert_eq!(
        (g.sei, g.plating, g.plating_site),
        (
            SeiLaw::SolventDiffusionLimited,
            PlatingLaw::Irreversible,
            PlatingSite::ElectrodeAverage
        )
    );
    assert_eq!(
        (
            g.sei_solvent_diffusivity_m2_s,
            g.plating_rate_constant_m_s,
            g.acceleration
        ),
        (3e-22, 2e-9, 10.0)
    );
    // What the file leaves out keeps O'Kane 2022's value.
    assert_eq!(g.sei_ocp_v, DegradationParams::default().sei_ocp_v);
    let model = Model::new(p.clone(), Grid::default()).unwrap();
    assert_eq!(model.state_len(), 64);
    // Written back: the laws, and every number under PyBaMM's name; read back the same.
    let (text, warnings) = p.to_bpx_json().unwrap();
    assert!(
        text.contains("\"SEI resistivity [Ohm.m]\": 200000.0"),
        "{text}"
    );
    assert_eq!(ParameterSet::from_bpx_json(&text).unwrap().degradation, g);
    assert!(
        warnings.iter().any(|w| w.contains("side reactions")),
        "{warnings:?}"
    );
    // A set without side reactions writes none of it.
    let (plain, _) = ParameterSet::from_bpx_json(CHEN2020)
        .unwrap()
        .to_bpx_json()
        .unwrap();
    assert!(!plain.contains("SEI"));
    // A law that is not one, and a number out of range, are named by their keys.
    d["Parameterisation"]["User-defined"] = json!({ "battery-sim: SEI law": "fast" });
    let e = refusal(&d);
    assert!(
        e.contains("User-defined.battery-sim: SEI law") && e.contains("reaction-limited"),
        "{e}"
    );
    d["Parameterisation"]["User-defined"] = json!({ "SEI open-circuit potential [V]": 7.0 });
    let e = refusal(&d);
    assert!(
        e.contains("User-defined.SEI open-circuit potential [V]"),
        "{e}"
    );
    d["Parameterisation"]["User-defined"] = json!({ "SEI kinetic rate constant [m.s-1]": 1e-12 });
    assert!(refusal(&d).contains("User-defined.SEI kinetic rate constant"));
}

#[test]
fn hysteresis_and_degradation_states_are_refused_unless_zero() {
    let mut d = chen();
    d["Parameterisation"]["Negative electrode"]["OCP hysteresis decay constant"] = json!(10.0);
    assert!(refusal(&d).contains("Negative electrode.OCP hysteresis decay constant"));
    let mut d = chen();
    d["State"]["Degradation"] =
        json!({"LLI": 0.0, "LAM: Positive electrode": 0.0, "LAM: Negative electrode": 0.0});
    assert!(ParameterSet::from_bpx_json(&d.to_string()).is_ok());
    d["State"]["Degradation"]["LLI"] = json!(0.05);
    assert!(refusal(&d).contains("State.Degradation.LLI"));
}

#[test]
fn a_huge_or_malformed_file_is_refused_briefly() {
    let e = ParameterSet::from_bpx_json("{\"Header\": ")
        .unwrap_err()
        .to_string();
    assert!(e.contains("BPX JSON") && e.contains("line 1"), "{e}");
    let mut d = chen();
    d["Parameterisation"]["Negative electrode"]["OCP [V]"] = json!("x+".repeat(300_000) + "x");
    let t = Instant::now();
    let e = refusal(&d);
    assert!(
        t.elapsed() < Duration::from_secs(2) && e.len() < 1024,
        "{e}"
    );
    assert!(
        e.contains("Negative electrode.OCP [V]") && e.contains("at most 65536"),
        "{e}"
    );
}

// ---- the writer and the round trips ---------------------------------------------------

/// Steps both sets' models through the same 1C discharge and rest: the same bits.
fn assert_same_steps(a: &ParameterSet, b: &ParameterSet) {
    let (ma, mb) = (
        Model::new(a.clone(), Grid::default()).unwrap(),
        Model::new(b.clone(), Grid::default()).unwrap(),
    );
    let cfg = CellConfig::fresh(298.15);
    let (mut sa, mut sb) = (
        ma.initial_state(0.9, 298.15, &cfg).unwrap(),
        mb.initial_state(0.9, 298.15, &cfg).unwrap(),
    );
    let (mut wa, mut wb) = (ma.scratch(), mb.scratch());
    let bits = |o: &Outputs| [o.voltage_v, o.temp_k, o.soc, o.ocv_v, o.heat_w].map(f64::to_bits);
    for k in 0..120 {
        let current = if k < 100 { -ma.one_c_a() } else { 0.0 };
        let oa = ma.step(&mut sa, &cfg, current, 20.0, &mut wa).unwrap();
        let ob = mb.step(&mut sb, &cfg, current, 20.0, &mut wb).unwrap();
        assert_eq!(bits(&oa), bits(&ob), "step {k}");
        assert_eq!(oa, ob);
        assert!(sa.iter().zip(&sb).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}

#[test]
fn a_set_read_from_bpx_reads_back_equal_to_the_bit() {
    for doc in [chen(), chen_v0()] {
        let file = BpxFile::from_json(&doc.to_string()).unwrap();
        let p = file.set();
        // Written afresh (tables for the expressions) ...
        let (fresh, _) = p.to_bpx_json().unwrap();
        let q = ParameterSet::from_bpx_json(&fresh).unwrap();
        assert_same_set(&q, p);
        // ... or with the file's own values, expressions verbatim.
        let (kept, warnings) = file.to_bpx_json(p).unwrap();
        assert!(warnings.is_empty(), "{warnings:?}");
        let r = ParameterSet::from_bpx_json(&kept).unwrap();
        assert_same_set(&r, p);
        let ocp = doc["Parameterisation"]["Negative electrode"]["OCP [V]"]
            .as_str()
            .unwrap();
        assert!(kept.contains(&serde_json::to_string(ocp).unwrap()));
        assert!(kept.contains("\"Diffusivity activation energy [J.mol-1]\": 0.0"));
        assert_same_steps(p, &r);
    }
}

#[test]
fn an_edited_set_is_written_with_the_files_values_where_they_still_hold() {
    let file = BpxFile::from_json(CHEN2020).unwrap();
    let mut p = file.set().clone();
    p.cell.mass_kg *= 1.5;
    p.anode.thickness_m = 9e-5;
    p.electrolyte.initial_concentration_mol_m3 = 1200.0;
    // BPX derives the lithium inventory from the windows: keep the set consistent with them.
    let (a, c) = (&p.anode, &p.cathode);
    p.cell.lithium_inventory_mol = a.solid_fraction
        * a.thickness_m
        * p.cell.area_m2
        * a.max_concentration_mol_m3
        * a.stoich_soc1
        + c.solid_fraction
            * c.thickness_m
            * p.cell.area_m2
            * c.max_concentration_mol_m3
            * c.stoich_soc1;
    let (text, _) = file.to_bpx_json(&p).unwrap();
    assert_same_set(&ParameterSet::from_bpx_json(&text).unwrap(), &p);
    let d: Value = serde_json::from_str(&text).unwrap();
    // The geometry stays the file's; the expressions stay verbatim.
    assert_eq!(
        d["Parameterisation"]["Cell"]["Volume [m3]"],
        json!(2.42e-05)
    );
    assert_eq!(
        d["Parameterisation"]["Cell"]["Density [kg.m-3]"]
            .as_f64()
            .unwrap()
            * 2.42e-05,
        p.cell.mass_kg
    );
    assert_eq!(
        d["Parameterisation"]["Negative electrode"]["OCP [V]"],
        chen()["Parameterisation"]["Negative electrode"]["OCP [V]"]
    );
    assert_eq!(
        d["Parameterisation"]["Negative electrode"]["Thickness [m]"],
        json!(9e-5)
    );
}

#[test]
fn the_built_in_set_reaches_a_fixed_point_after_one_export() {
    let nmc = ParameterSet::nmc_pouch();
    let (text, warnings) = nmc.to_bpx_json().unwrap();
    for says in [
        "nmc-lgc",
        "graphite-lgc",
        "valoen-reimers",
        "thermodynamic factor",
        "lithium inventory",
        "Volume",
    ] {
        assert!(
            warnings.iter().any(|w| w.contains(says)),
            "{says}: {warnings:#?}"
        );
    }
    let once = ParameterSet::from_bpx_json(&text).unwrap();
    let (again, _) = once.to_bpx_json().unwrap();
    let twice = ParameterSet::from_bpx_json(&again).unwrap();
    assert_same_set(&once, &twice);
    assert_eq!(again, twice.to_bpx_json().unwrap().0);
    assert_same_steps(&once, &twice);
    // The exported cell is the built-in one within the tabulation tolerances.
    for i in 0..=100 {
        let x = 0.005 + 0.0099 * i as f64;
        for (a, b) in [
            (&nmc.anode.ocp, &once.anode.ocp),
            (&nmc.cathode.ocp, &once.cathode.ocp),
        ] {
            let (u, v) = (a.potential_v(x), b.potential_v(x));
            assert!((u - v).abs() <= 1e-5 + 1e-5 * u.abs(), "{x}: {u} vs {v}");
        }
    }
    assert_eq!(once.cell.mass_kg, nmc.cell.mass_kg);
    assert_eq!(
        once.cell.thermal_resistance_k_w,
        nmc.cell.thermal_resistance_k_w
    );
    assert_eq!(once.anode.solid_fraction, nmc.anode.solid_fraction);
    assert_eq!(once.anode.rate_constant_ref, nmc.anode.rate_constant_ref);
    assert_eq!(once.bruggeman_exponents(), nmc.bruggeman_exponents());
    assert!((once.cell.lithium_inventory_mol / nmc.cell.lithium_inventory_mol - 1.0).abs() < 1e-14);
}

#[test]
fn what_bpx_cannot_say_is_refused_or_warned() {
    let mut p = ParameterSet::nmc_pouch();
    p.cell.charge_transfer_coefficient = 0.6;
    let e = p.to_bpx_json().unwrap_err().to_string();
    assert!(
        e.contains("cell.charge_transfer_coefficient") && e.contains("0.5"),
        "{e}"
    );
    let mut p = ParameterSet::from_bpx_json(CHEN2020).unwrap();
    p.cell.contact_resistance_ohm = 0.001;
    p.model_form = battery_model::forms::ModelForm::PYBAMM_SPME;
    let (text, warnings) = p.to_bpx_json().unwrap();
    assert!(
        warnings.iter().any(|w| w.contains("contact resistance")),
        "{warnings:?}"
    );
    assert!(
        warnings.iter().any(|w| w.contains("model_form")),
        "{warnings:?}"
    );
    let back = ParameterSet::from_bpx_json(&text).unwrap();
    assert_eq!(back.cell.contact_resistance_ohm, 0.001);
    assert_eq!(back.model_form, battery_model::forms::ModelForm::default());
}

/// Not a check: writes the exports of the built-in set and of the Chen2020 fixture to
/// `$BPX_EXPORT_DIR` (default `/tmp`) for validating them with the `bpx` package and
/// loading them in PyBaMM, and prints battery-sim's own 1C discharge of each for
/// comparison. `cargo test -p battery-model --test bpx -- --ignored --nocapture`.
#[test]
#[ignore]
fn write_exports_for_pybamm() {
    let dir = std::env::var("BPX_EXPORT_DIR").unwrap_or_else(|_| "/tmp".into());
    let chen = BpxFile::from_json(CHEN2020).unwrap();
    let nmc = ParameterSet::nmc_pouch();
    for (name, (text, warnings)) in [
        ("nmc_pouch_bpx.json", nmc.to_bpx_json().unwrap()),
        ("chen2020_fresh_bpx.json", chen.set().to_bpx_json().unwrap()),
        (
            "chen2020_kept_bpx.json",
            chen.to_bpx_json(chen.set()).unwrap(),
        ),
    ] {
        let path = format!("{dir}/{name}");
        std::fs::write(&path, &text).unwrap();
        println!(
            "wrote {path} ({} bytes), {} warnings",
            text.len(),
            warnings.len()
        );
        for w in warnings {
            println!("  - {w}");
        }
        // battery-sim's 1C discharge of the file as read, PyBaMM's SPMe form, from SOC 1.
        let mut p = ParameterSet::from_bpx_json(&text).unwrap();
        p.model_form = battery_model::forms::ModelForm::PYBAMM_SPME;
        let t_amb = p.cell.reference_temp_k;
        let cutoff: f64 = serde_json::from_str::<Value>(&text).unwrap()["Parameterisation"]["Cell"]
            ["Lower voltage cut-off [V]"]
            .as_f64()
            .unwrap();
        for (label, r_th) in [
            ("isothermal", 1e-6),
            ("as written", p.cell.thermal_resistance_k_w),
        ] {
            let mut q = p.clone();
            q.cell.thermal_resistance_k_w = r_th;
            let m = Model::new(q, Grid::default()).unwrap();
            let cfg = CellConfig::fresh(t_amb);
            let mut s = m.initial_state(1.0, t_amb, &cfg).unwrap();
            let mut w = m.scratch();
            let (mut t, mut first, mut last, mut temp) = (0.0, None, 0.0, t_amb);
            let mut samples = Vec::new();
            while t < 7200.0 {
                let o = m.step(&mut s, &cfg, -m.one_c_a(), 1.0, &mut w).unwrap();
                t += 1.0;
                first.get_or_insert(o.voltage_v);
                if [600.0, 1800.0, 3000.0].contains(&t) {
                    samples.push(format!("V({t}) {:.4}", o.voltage_v));
                }
                if o.voltage_v < cutoff {
                    break;
                }
                (last, temp) = (o.voltage_v, o.temp_k);
            }
            println!(
                "  battery-sim {label:10} 1C: t_end {t} s, V {:.4} -> {last:.4} V, Q {:.4} Ah, \
                 T_end {temp:.2} K, {}",
                first.unwrap(),
                m.one_c_a() * t / 3600.0,
                samples.join(", ")
            );
        }
    }
}
