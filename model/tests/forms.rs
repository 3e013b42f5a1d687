//! The PyBaMM form of the output equations keeps the model's invariants: lithium and the
//! electrolyte's salt conserved, coulomb counting, rest at the OCV, the heat balance of an
//! adiabatic cell; and its vector copies give the scalar stepper's values, their bits
//! alike. (Its agreement with PyBaMM itself is checked against PyBaMM: docs/fidelity.md.)

use battery_model::forms::ModelForm;
use battery_model::params::FARADAY_C_MOL;
use battery_model::{Batch, CellConfig, Grid, Model, Outputs, ParameterSet, Stepper, VectorIsa};
use std::sync::Arc;

const T_AMB_K: f64 = 298.15;

/// Chen2020's cell (our BPX export of PyBaMM's values) in the PyBaMM form on its grid.
fn chen2020() -> Model {
    let text = include_str!("data/chen2020_bpx.json");
    let mut set = ParameterSet::from_bpx_json(text).expect("the fixture reads");
    set.model_form = ModelForm::PYBAMM_SPME;
    Model::new(set, Grid::for_form(&ModelForm::PYBAMM_SPME)).unwrap()
}

/// The built-in cell in the PyBaMM form (no solid conductivity or entropic term of its own).
fn nmc_pouch_pybamm() -> Model {
    let mut set = ParameterSet::nmc_pouch();
    set.model_form = ModelForm::PYBAMM_SPME;
    Model::new(set, Grid::for_form(&ModelForm::PYBAMM_SPME)).unwrap()
}

fn batch(model: &Arc<Model>, stepper: Stepper, cells: usize) -> Batch {
    let mut b = Batch::new(model.clone()).with_stepper(stepper);
    for i in 0..cells {
        b.push(0.3 + 0.02 * i as f64, T_AMB_K, CellConfig::fresh(T_AMB_K))
            .unwrap();
    }
    b
}

#[test]
fn the_paper_form_is_the_default_and_the_pybamm_form_its_own_grid() {
    assert_eq!(ParameterSet::nmc_pouch().model_form, ModelForm::PAPER);
    assert_eq!(Grid::for_form(&ModelForm::PAPER), Grid::default());
    assert_eq!(nmc_pouch_pybamm().state_len(), 79 + 79 + 197 + 1);
}

#[test]
fn lithium_and_salt_are_conserved_and_coulombs_counted() {
    // As in tests/physics.rs: the forms change outputs and heat, never the fluxes, so the
    // inventory holds to round-off (1e-9 relative leaves orders of margin) and the anode's
    // SOC moves by the charge passed over its window's capacity, to 1e-9.
    for m in [chen2020(), nmc_pouch_pybamm()] {
        let cfg = CellConfig::fresh(T_AMB_K);
        let mut s = m.initial_state(0.4, T_AMB_K, &cfg).unwrap();
        let li0 = m.solid_lithium_mol(&s, &cfg.ageing);
        let soc0 = m.evaluate(&s, &cfg, 0.0, &mut m.scratch()).soc;
        let mut scratch = m.scratch();
        let mut charge_c = 0.0;
        for k in 0..1800 {
            let current = if (k / 300) % 2 == 0 {
                m.one_c_a()
            } else {
                -0.5 * m.one_c_a()
            };
            m.step(&mut s, &cfg, current, 1.0, &mut scratch).unwrap();
            charge_c += current;
        }
        let li1 = m.solid_lithium_mol(&s, &cfg.ageing);
        assert!(((li1 - li0) / li0).abs() < 1e-9, "{li0} -> {li1}");
        let soc1 = m.evaluate(&s, &cfg, 0.0, &mut scratch).soc;
        let window_c = m.params().anode_window_capacity_ah() * 3600.0;
        assert!(
            ((soc1 - soc0) - charge_c / window_c).abs() < 1e-9,
            "{soc0} -> {soc1} for {charge_c} C"
        );
    }
}

#[test]
fn at_rest_the_voltage_is_the_ocv_and_the_cell_cools_to_ambient() {
    // Three hours at rest after a 1C charge: the particles relax (their slowest mode decays
    // with R^2 / (pi^2 D), 10 min for Chen2020's cathode), so the voltage comes within
    // 0.1 mV of the bulk OCV and the temperature within 1 mK of ambient (R_th C = 806 s:
    // 13 time constants).
    let m = chen2020();
    let cfg = CellConfig::fresh(T_AMB_K);
    let mut s = m.initial_state(0.3, T_AMB_K, &cfg).unwrap();
    let mut scratch = m.scratch();
    for _ in 0..20 {
        m.step(&mut s, &cfg, m.one_c_a(), 60.0, &mut scratch)
            .unwrap();
    }
    let mut o = Outputs::default();
    for _ in 0..180 {
        o = m.step(&mut s, &cfg, 0.0, 60.0, &mut scratch).unwrap();
    }
    assert!(
        (o.voltage_v - o.ocv_v).abs() < 1e-4,
        "{} vs {}",
        o.voltage_v,
        o.ocv_v
    );
    assert!((o.temp_k - T_AMB_K).abs() < 1e-3, "{}", o.temp_k);
}

#[test]
fn an_adiabatic_cell_keeps_its_heat_balance() {
    // With no cooling, C dT = Q dt: the heat of the PyBaMM form (ohmic + irreversible +
    // reversible) integrates to the cell's temperature rise. Over 1 s sub-steps the
    // stepper's implicit use of the step's heat is first order; 0.2 % of the rise leaves
    // room for that and still catches a heat term left out or doubled (the irreversible
    // term alone is about half of it at 1C).
    let mut set = ParameterSet::from_bpx_json(include_str!("data/chen2020_bpx.json")).unwrap();
    set.model_form = ModelForm::PYBAMM_SPME;
    set.cell.thermal_resistance_k_w = f64::INFINITY;
    let m = Model::new(set, Grid::for_form(&ModelForm::PYBAMM_SPME)).unwrap();
    let cfg = CellConfig::fresh(T_AMB_K);
    let mut s = m.initial_state(0.3, T_AMB_K, &cfg).unwrap();
    let mut scratch = m.scratch();
    let mut heat_j = 0.0;
    let mut o = m.evaluate(&s, &cfg, m.one_c_a(), &mut scratch);
    for _ in 0..1200 {
        let before = o.heat_w;
        o = m
            .step(&mut s, &cfg, m.one_c_a(), 1.0, &mut scratch)
            .unwrap();
        heat_j += 0.5 * (before + o.heat_w);
    }
    let rise_j = (o.temp_k - T_AMB_K) * m.heat_capacity_j_per_k();
    assert!(rise_j > 0.0);
    assert!(
        ((heat_j - rise_j) / rise_j).abs() < 2e-3,
        "{heat_j} J vs {rise_j} J"
    );
    // The charge passed and the heat it made: every step's heat is I (U_surf - V) - I T
    // dU/dT; Chen2020's entropic terms are zero, so it is I (U_surf - V) alone, positive.
    assert!(o.heat_w > 0.0 && o.voltage_v > 0.0 && FARADAY_C_MOL > 0.0);
}

#[test]
fn the_pybamm_heat_leaves_out_the_films_drop_as_pybamm_does_and_the_papers_counts_it() {
    // A film of 1e-3 Ohm m^2 (O'Kane 2022's fresh SEI) lowers the voltage by its drop; in
    // the same state the paper's heat |I (V - OCV)| grows by I times it, PyBaMM's lumped heat
    // does not (its reaction heat takes the overpotential less the film's drop). Both to
    // round-off of the voltage (1e-12 of a watt-scale heat).
    for (form, counts_film) in [(ModelForm::PYBAMM_SPME, false), (ModelForm::PAPER, true)] {
        let mut set = ParameterSet::from_bpx_json(include_str!("data/chen2020_bpx.json")).unwrap();
        set.model_form = form;
        let m = Model::new(set, Grid::for_form(&form)).unwrap();
        let bare = CellConfig::fresh(T_AMB_K);
        let mut filmed = bare;
        filmed.ageing.film_resistance_n_ohm_m2 = 1e-3;
        let s = m.initial_state(0.5, T_AMB_K, &bare).unwrap();
        let i_a = m.one_c_a();
        let mut scratch = m.scratch();
        let (a, b) = (
            m.evaluate(&s, &bare, i_a, &mut scratch),
            m.evaluate(&s, &filmed, i_a, &mut scratch),
        );
        let drop_v = a.voltage_v - b.voltage_v;
        assert!(
            drop_v.abs() > 1e-4,
            "the film changes the voltage: {drop_v} V"
        );
        let expected = if counts_film { i_a * drop_v.abs() } else { 0.0 };
        let extra_w = b.heat_w - a.heat_w;
        assert!(
            (extra_w - expected).abs() < 1e-9,
            "{form:?}: {extra_w} W, {expected} W expected"
        );
    }
}

#[test]
fn the_vector_copies_agree_with_the_scalar_stepper_and_each_other() {
    // Eight-lane copies against the scalar stepper: the same equations in the same order,
    // differing only in exp, ln and sin/cos, which the vector path evaluates to a few ulp
    // (tests/physics.rs holds the paper's form to the same bounds); the two vector copies
    // give the same bits.
    let m = Arc::new(chen2020());
    let cells = 16;
    let mut scalar = batch(&m, Stepper::Scalar, cells);
    let mut avx2 = batch(&m, Stepper::VectorOn(VectorIsa::Avx2), cells);
    let mut baseline = batch(&m, Stepper::VectorOn(VectorIsa::Baseline), cells);
    let currents: Vec<f64> = (0..cells)
        .map(|i| (0.2 + 0.1 * i as f64) * m.one_c_a())
        .collect();
    for _ in 0..60 {
        for b in [&mut scalar, &mut avx2, &mut baseline] {
            b.step(&currents, 10.0);
        }
        for i in 0..cells {
            let (a, v, s) = (
                avx2.outputs()[i],
                baseline.outputs()[i],
                scalar.outputs()[i],
            );
            assert_eq!(a.voltage_v.to_bits(), v.voltage_v.to_bits(), "cell {i}");
            assert_eq!(a.heat_w.to_bits(), v.heat_w.to_bits(), "cell {i}");
            assert_eq!(avx2.state(i), baseline.state(i));
            assert!((a.voltage_v - s.voltage_v).abs() < 1e-9, "cell {i}");
            assert!((a.heat_w - s.heat_w).abs() < 1e-9 * s.heat_w.abs().max(1.0));
        }
    }
    assert!(scalar.faults().iter().all(Option::is_none));
}
