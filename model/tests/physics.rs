//! Physical invariants of the SPMeT model and its agreement with the reference trajectory.

use battery_model::{
    Ageing, Batch, CellConfig, Fault, Grid, LaneStep, Lanes, Model, Outputs, ParameterSet, Real,
    ReferenceCodeDefects, Scratch, Stepper, VectorIsa, LANE_COUNT,
};
use std::sync::Arc;

const T_AMB_K: f64 = 298.15;

/// Steps one cell with either stepper, as a [`Batch`] would. The vector stepper carries the
/// cell in every lane, and each step checks that the lanes stay identical bit for bit.
struct CellStepper {
    stepper: Stepper,
    scalar: Option<Scratch>,
    lanes: Option<(Scratch<Lanes>, Vec<Lanes>)>,
}

impl CellStepper {
    fn new(stepper: Stepper) -> Self {
        Self {
            stepper,
            scalar: None,
            lanes: None,
        }
    }

    fn step(
        &mut self,
        m: &Model,
        s: &mut [f64],
        cfg: &CellConfig,
        charge_current_a: f64,
        dt_s: f64,
    ) -> Result<Outputs, Fault> {
        match self.stepper {
            Stepper::Scalar => {
                let scratch = self.scalar.get_or_insert_with(|| m.scratch());
                m.step(s, cfg, charge_current_a, dt_s, scratch)
            }
            Stepper::Vector | Stepper::VectorOn(_) => {
                let (scratch, soa) = self
                    .lanes
                    .get_or_insert_with(|| (m.lane_scratch(), Vec::new()));
                soa.clear();
                soa.extend(s.iter().map(|&x| Lanes::splat(x)));
                let step = LaneStep {
                    states: soa,
                    cfgs: [cfg; LANE_COUNT],
                    charge_current_a: [charge_current_a; LANE_COUNT],
                    dt_s,
                    scratch,
                };
                let (out, faults) = match self.stepper {
                    Stepper::VectorOn(isa) => m.step_lanes_on(isa, step),
                    _ => m.step_lanes(step),
                };
                for (x, v) in s.iter_mut().zip(soa.iter()) {
                    assert!(v
                        .to_array()
                        .iter()
                        .all(|l| l.to_bits() == v.lane(0).to_bits()));
                    *x = v.lane(0);
                }
                assert!(faults.iter().all(|f| *f == faults[0]), "{faults:?}");
                match faults[0].clone() {
                    None => Ok(out.lane(0)),
                    Some(f) => Err(f),
                }
            }
        }
    }
}

fn fresh() -> CellConfig {
    CellConfig::fresh(T_AMB_K)
}

/// Charges from `soc0` at `current_a` for `seconds` with control step `dt_s`; the voltages.
fn charge(stepper: Stepper, model: &Model, current_a: f64, seconds: f64, dt_s: f64) -> Vec<f64> {
    let cfg = fresh();
    let mut s = model.initial_state(0.3, T_AMB_K, &cfg).unwrap();
    let mut cell = CellStepper::new(stepper);
    let steps = (seconds / dt_s).round() as usize;
    (0..steps)
        .map(|_| {
            cell.step(model, &mut s, &cfg, current_a, dt_s)
                .unwrap()
                .voltage_v
        })
        .collect()
}

#[test]
fn default_grid_has_61_states() {
    assert_eq!(Model::nmc_pouch().state_len(), 61);
}

#[test]
fn rest_voltage_at_soc_03_is_about_3600_mv() {
    // spmet.md: "At SOC 0.3 the rest voltage is about 3.600 V"; a relaxed cell at zero current
    // has no overpotential, no concentration gradient and no ohmic drop, so V = OCV exactly.
    let m = Model::nmc_pouch();
    let cfg = fresh();
    let s = m.initial_state(0.3, T_AMB_K, &cfg).unwrap();
    let o = m.evaluate(&s, &cfg, 0.0, &mut m.scratch());
    assert!((o.voltage_v - 3.600).abs() < 2e-3, "{}", o.voltage_v);
    assert!((o.voltage_v - o.ocv_v).abs() < 1e-12);
    assert!((o.voltage_v - m.ocv_at_soc(0.3, &Ageing::default())).abs() < 1e-12);
}

/// The paper's cell with the copied reference code's defects switched on as asked.
fn with_defects(cathode_uses_anode_diffusivity: bool, ohmic_drop_as_plus_r_el_i: bool) -> Model {
    let mut p = ParameterSet::nmc_pouch();
    p.reference_code_defects = ReferenceCodeDefects {
        cathode_uses_anode_diffusivity,
        ohmic_drop_as_plus_r_el_i,
    };
    Model::new(p, Grid::default()).unwrap()
}

fn lithium_is_conserved_over_an_hour_of_cycling(stepper: Stepper) {
    // The bulk mode is the discrete lithium inventory and both fluxes enter it with exactly
    // opposite weights, so only round-off (about 1e-16 per step over 3600 steps) remains;
    // 1e-9 relative leaves five orders of margin and still catches any real leak (a 1 %
    // error in the flux weights would show as about 1e-3). The copied code's defects change
    // a diffusivity and the voltage, never the fluxes, so they must conserve it as well.
    for (name, m) in [
        ("nmc-pouch", Model::nmc_pouch()),
        ("both reference-code defects", with_defects(true, true)),
    ] {
        let cfg = fresh();
        let mut s = m.initial_state(0.4, T_AMB_K, &cfg).unwrap();
        let before = m.solid_lithium_mol(&s, &cfg.ageing);
        let mut cell = CellStepper::new(stepper);
        for k in 0..3600 {
            let current = if (k / 300) % 2 == 0 {
                1.5 * m.one_c_a()
            } else {
                -m.one_c_a()
            };
            cell.step(&m, &mut s, &cfg, current, 1.0).unwrap();
        }
        let after = m.solid_lithium_mol(&s, &cfg.ageing);
        assert!(
            ((after - before) / before).abs() < 1e-9,
            "{name}: {before} -> {after}"
        );
    }
}

fn ohmic_defect_lowers_the_1c_charging_voltage_by_about_130_mv(stepper: Stepper) {
    // On the same state only the ohmic term differs: +R_el I instead of -R_el I / A, i.e.
    // V_defect - V = R_el I (1 + 1/A) with I < 0 when charging. spmet.md puts it at about
    // 130 mV at 1C; on the relaxed cell (1000 mol/m^3, 298 K) R_el = 1.27e-3 Ohm m^2 gives
    // 134 mV, so [125, 140] mV, which fails for a missing area alone (+24 mV), a sign flip
    // alone (-110 mV) or a doubled term. Once charging, the anode's electrolyte depletes
    // and its conductivity falls: R_el, hence the shift, grows by up to 26 % within two
    // minutes, then eases as the cell warms and the polarisation settles; [130, 175] mV.
    let (ok, bad) = (Model::nmc_pouch(), with_defects(false, true));
    let cfg = fresh();
    let one_c = ok.one_c_a();
    let mut s = ok.initial_state(0.3, T_AMB_K, &cfg).unwrap();
    let mut scratch = ok.scratch();
    let mut cell = CellStepper::new(stepper);
    for minute in 0..27 {
        let dv = |current_a: f64, scratch: &mut Scratch| {
            bad.evaluate(&s, &cfg, current_a, scratch).voltage_v
                - ok.evaluate(&s, &cfg, current_a, scratch).voltage_v
        };
        let dv_1c = dv(one_c, &mut scratch);
        let bounds_v = if minute == 0 {
            -0.140..=-0.125
        } else {
            -0.175..=-0.130
        };
        assert!(
            bounds_v.contains(&dv_1c),
            "minute {minute}: {:.1} mV",
            dv_1c * 1e3
        );
        // The term is linear in the current: twice the current, twice the shift; a
        // discharge is raised by as much as a charge is lowered.
        let rel = |x: f64, want: f64| ((x - want) / want).abs();
        assert!(rel(dv(2.0 * one_c, &mut scratch), 2.0 * dv_1c) < 1e-9);
        assert!(rel(dv(-one_c, &mut scratch), -dv_1c) < 1e-9);
        for _ in 0..60 {
            cell.step(&ok, &mut s, &cfg, one_c, 1.0).unwrap();
        }
    }
}

fn cathode_diffusivity_defect_flattens_the_cathode_and_lowers_the_charging_voltage(
    stepper: Stepper,
) {
    // Under constant flux a particle settles (time constant R^2 / (20.19 D) = 169 s for the
    // cathode) to a surface-to-bulk gap j R / (5 D): with the anode's 3.50e-14 m^2/s in place
    // of the cathode's 2.24e-14 the gap shrinks by the ratio 0.64. After 900 s the transient
    // is 0.5 % of the gap, and the cathode's 364 J/mol activation makes the runs' slightly
    // different temperatures irrelevant, so 0.64 +- 0.01 (a defect that also took the
    // anode's 110800 J/mol would give 0.64 x 1.3 at the 2-3 K of warming).
    let run = |m: &Model| {
        let cfg = fresh();
        let mut s = m.initial_state(0.3, T_AMB_K, &cfg).unwrap();
        let mut cell = CellStepper::new(stepper);
        let mut o = Outputs::default();
        for _ in 0..900 {
            o = cell.step(m, &mut s, &cfg, m.one_c_a(), 1.0).unwrap();
        }
        o
    };
    let (ok, bad) = (run(&Model::nmc_pouch()), run(&with_defects(true, false)));
    let gap = |o: &Outputs| o.theta_bulk_p - o.theta_surf_p;
    let ratio = gap(&bad) / gap(&ok);
    assert!((ratio - 2.24 / 3.50).abs() < 0.01, "gap ratio {ratio:.4}");
    // A cathode surface closer to its bulk is less delithiated, so its potential and the
    // charging voltage are lower: the gap (j R / (5 D c_max) = 0.040) shrinks by 0.36, and
    // dU_p/dtheta is about -1.5 V near theta_p = 0.5, so about 21 mV; +-5 mV for the
    // slope's change across the gap.
    let dv = bad.voltage_v - ok.voltage_v;
    assert!((-0.026..=-0.016).contains(&dv), "{:.2} mV", dv * 1e3);
}

fn soc_change_matches_coulomb_counting(stepper: Stepper) {
    // SOC comes from the bulk anode concentration, whose discrete rate is exactly -3 j / R;
    // the only error is round-off, far below 1e-4 (the spec's bound) over a 30-minute
    // charge with control steps of varying length.
    let m = Model::nmc_pouch();
    let cfg = fresh();
    let mut s = m.initial_state(0.3, T_AMB_K, &cfg).unwrap();
    let mut cell = CellStepper::new(stepper);
    let mut charge_ah = 0.0;
    let mut t = 0.0;
    let mut last = Outputs::default();
    while t < 1800.0 {
        let dt = if t < 600.0 { 1.0 } else { 30.0 };
        let current = m.one_c_a() * (0.5 + (t / 1800.0));
        last = cell.step(&m, &mut s, &cfg, current, dt).unwrap();
        charge_ah += current * dt / 3600.0;
        t += dt;
    }
    let capacity_ah = m.params().anode_window_capacity_ah();
    let expected = 0.3 + charge_ah / capacity_ah;
    assert!(
        (last.soc - expected).abs() < 1e-4,
        "soc {} expected {expected}",
        last.soc
    );
}

fn after_a_charge_the_cell_relaxes_to_its_ocv_and_ambient(stepper: Stepper) {
    let m = Model::nmc_pouch();
    let cfg = fresh();
    let mut s = m.initial_state(0.3, T_AMB_K, &cfg).unwrap();
    let mut cell = CellStepper::new(stepper);
    for _ in 0..60 {
        cell.step(&m, &mut s, &cfg, 1.5 * m.one_c_a(), 10.0)
            .unwrap();
    }
    // Three hours at rest: the slowest diffusion mode (electrolyte, a few hundred seconds)
    // and the thermal time constant (423 s) have decayed by more than e^-20. What remains of
    // V - OCV is below a microvolt, so 10 uV is a tight bound; T - T_amb falls from about
    // 8 K to below 1e-6 K.
    let mut o = Outputs::default();
    for _ in 0..1080 {
        o = cell.step(&m, &mut s, &cfg, 0.0, 10.0).unwrap();
    }
    assert!(
        (o.voltage_v - o.ocv_v).abs() < 1e-5,
        "V {} OCV {}",
        o.voltage_v,
        o.ocv_v
    );
    assert!((o.temp_k - T_AMB_K).abs() < 1e-4, "T {}", o.temp_k);
}

fn temperature_decays_with_time_constant_m_cp_rth(stepper: Stepper) {
    // A relaxed cell at zero current generates no heat, so T - T_amb = dT0 exp(-t / tau) with
    // tau = m c_p R_th = 423.3 s. The implicit update at 1 s steps has a relative error of
    // t h / (2 tau^2) = 0.12 % of the excess at t = tau; allow 0.2 %.
    let m = Model::nmc_pouch();
    let cfg = fresh();
    let t0_k = 310.0;
    let mut s = m.initial_state(0.5, t0_k, &cfg).unwrap();
    let p = &m.params().cell;
    let tau = p.mass_kg * p.heat_capacity_j_kg_k * p.thermal_resistance_k_w;
    let mut cell = CellStepper::new(stepper);
    let steps = tau.round() as usize;
    let mut o = Outputs::default();
    for _ in 0..steps {
        o = cell.step(&m, &mut s, &cfg, 0.0, 1.0).unwrap();
    }
    let expected = T_AMB_K + (t0_k - T_AMB_K) * (-(steps as f64) / tau).exp();
    assert!(
        (o.temp_k - expected).abs() < 2e-3 * (t0_k - T_AMB_K),
        "T {} expected {expected}",
        o.temp_k
    );
    assert_eq!(o.heat_w, 0.0);
}

fn model_is_deterministic_and_batch_equals_single_cell_stepping(stepper: Stepper) {
    let m = Arc::new(Model::nmc_pouch());
    let mut batch = Batch::new(m.clone()).with_stepper(stepper);
    let socs = [0.2, 0.3, 0.45, 0.6];
    for (i, &soc) in socs.iter().cycle().take(40).enumerate() {
        batch.push(soc, 298.0 + i as f64 * 0.1, fresh()).unwrap();
    }
    let currents: Vec<f64> = (0..40).map(|i| 20.0 + 2.0 * i as f64).collect();
    for _ in 0..20 {
        batch.step(&currents, 30.0);
    }
    for (i, &soc) in socs.iter().cycle().take(40).enumerate() {
        let cfg = fresh();
        let mut s = m.initial_state(soc, 298.0 + i as f64 * 0.1, &cfg).unwrap();
        let mut cell = CellStepper::new(stepper);
        let mut o = Outputs::default();
        for _ in 0..20 {
            o = cell.step(&m, &mut s, &cfg, currents[i], 30.0).unwrap();
        }
        assert_eq!(o, batch.outputs()[i], "cell {i}");
        assert_eq!(s.as_slice(), batch.state(i));
    }
}

fn reference() -> Vec<[f64; 4]> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/reference/data/spmet_lgc_1C_cc.csv"
    );
    let text = std::fs::read_to_string(path).expect("shared/reference beside the checkout");
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect()
}

/// Time at which a sampled voltage first reaches `level`, interpolated between samples.
fn crossing_s(times: &[f64], volts: &[f64], level: f64) -> Option<f64> {
    let k = volts.iter().position(|&v| v >= level)?;
    if k == 0 {
        return Some(times[0]);
    }
    let f = (level - volts[k - 1]) / (volts[k] - volts[k - 1]);
    Some(times[k - 1] + f * (times[k] - times[k - 1]))
}

/// Voltages of a 1C charge from SOC 0.3 sampled at 1 s, t = 0 first, for `steps` seconds.
fn reference_charge(stepper: Stepper, model: &Model, current_a: f64, steps: usize) -> Vec<f64> {
    let cfg = fresh();
    let mut s = model.initial_state(0.3, T_AMB_K, &cfg).unwrap();
    let mut scratch = model.scratch();
    let mut cell = CellStepper::new(stepper);
    let mut v = vec![model.evaluate(&s, &cfg, current_a, &mut scratch).voltage_v];
    v.extend((0..steps).map(|_| {
        cell.step(model, &mut s, &cfg, current_a, 1.0)
            .unwrap()
            .voltage_v
    }));
    v
}

fn rms_mv(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len().min(b.len()) as f64)
        .sqrt()
        * 1e3
}

fn matches_the_1c_reference_trajectory(stepper: Stepper) {
    let rows = reference();
    let m = Model::nmc_pouch();
    let ours = reference_charge(stepper, &m, rows[0][1], rows.len() - 1);
    let times: Vec<f64> = rows.iter().map(|r| r[0]).collect();
    let theirs: Vec<f64> = rows.iter().map(|r| r[2]).collect();
    let rms = rms_mv(&ours, &theirs);
    // 2 mV: spmet.md says a faithful implementation stays within a few mV; each of the two
    // copied defects it warns about costs far more (about 130 mV for the ohmic term), so the
    // bound separates a faithful model from a flawed one. We measure 1.62 mV, and the test
    // below shows why it is not less: the reference is itself 1.56 mV from the grid-converged
    // solution, while our 61-state grid is 0.27 mV from it (our electrolyte conserves salt;
    // an untied flux-form closure gained 9 % salt over this charge and sat 0.5 mV from the
    // reference, i.e. it shared the reference's error).
    assert!(rms <= 2.0, "RMS voltage difference {rms:.3} mV");
    // 5 s: near the cut-off dV/dt is about 0.33 mV/s, so 5 s is the 1.6 mV offset above.
    // Crossings are interpolated between the 1 s samples (reference 1630.4 s, ours 1625.8 s).
    let theirs_s = crossing_s(&times, &theirs, 4.2).unwrap();
    let ours_s = crossing_s(&times, &ours, 4.2).expect("4.2 V is reached");
    assert!(
        (ours_s - theirs_s).abs() <= 5.0,
        "cut-off at {ours_s:.1} s, reference {theirs_s:.1} s"
    );
}

fn the_61_state_grid_is_converged_in_space(stepper: Stepper) {
    // Against a grid four times finer everywhere (40 radial, 40 | 20 | 40), the default grid
    // differs by 0.27 mV RMS over the reference charge; 0.5 mV is the same bound as for the
    // time step. A scheme error (such as the salt leak) would show here as a few mV.
    let fine = Model::new(
        battery_model::ParameterSet::nmc_pouch(),
        Grid {
            particle_n: 40,
            particle_p: 40,
            electrolyte: [40, 20, 40],
        },
    )
    .unwrap();
    let one_c = fine.one_c_a();
    let coarse = reference_charge(stepper, &Model::nmc_pouch(), one_c, 1620);
    let fine = reference_charge(stepper, &fine, one_c, 1620);
    let rms = rms_mv(&coarse, &fine);
    assert!(rms < 0.5, "{rms:.3} mV");
}

fn electrolyte_salt_is_conserved_over_cycling(stepper: Stepper) {
    // Reactions add salt in one electrode and remove it in the other at the same rate; the
    // discrete inventory must stay put (round-off grows to about 1e-13 over this run).
    let m = Model::nmc_pouch();
    let cfg = fresh();
    let mut s = m.initial_state(0.4, T_AMB_K, &cfg).unwrap();
    let n_solid = m.grid().particle_n + m.grid().particle_p - 2;
    let op = battery_model::electrolyte::ElectrolyteOperator::new(
        m.grid().electrolyte,
        [
            m.params().anode.thickness_m,
            m.params().separator.thickness_m,
            m.params().cathode.thickness_m,
        ],
        [
            m.params().anode.electrolyte_fraction,
            m.params().separator.electrolyte_fraction,
            m.params().cathode.electrolyte_fraction,
        ],
        m.params().bruggeman_exponents(),
    );
    let salt = |s: &[f64]| op.salt_per_area(&s[n_solid..n_solid + op.len()]);
    let before = salt(&s);
    let mut cell = CellStepper::new(stepper);
    for k in 0..240 {
        let current = if k % 2 == 0 {
            1.8 * m.one_c_a()
        } else {
            -1.8 * m.one_c_a()
        };
        cell.step(&m, &mut s, &cfg, current, 30.0).unwrap();
    }
    assert!(
        ((salt(&s) - before) / before).abs() < 1e-10,
        "{} -> {}",
        before,
        salt(&s)
    );
}

fn halving_the_internal_step_changes_voltage_by_under_half_a_millivolt(stepper: Stepper) {
    // The convergence criterion of the model issue, at the control steps the project uses.
    for dt_s in [1.0, 10.0, 30.0, 60.0] {
        let m = Model::nmc_pouch();
        let coarse = charge(stepper, &m, m.one_c_a(), 1620.0, dt_s);
        let fine = charge(
            stepper,
            &m.clone().with_max_substep_s(m_default() / 2.0),
            m.one_c_a(),
            1620.0,
            dt_s,
        );
        let worst = coarse
            .iter()
            .zip(&fine)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.5e-3, "dt {dt_s}: {:.4} mV", worst * 1e3);
    }
}

fn m_default() -> f64 {
    battery_model::spmet::DEFAULT_MAX_SUBSTEP_S
}

fn stable_at_every_control_step_from_1_to_60_s(stepper: Stepper) {
    let m = Model::nmc_pouch();
    for dt_s in [1.0, 2.0, 5.0, 13.0, 30.0, 45.0, 60.0] {
        let v = charge(stepper, &m, 1.8 * m.one_c_a(), 600.0, dt_s);
        assert!(
            v.iter().all(|x| x.is_finite() && *x > 3.5 && *x < 4.6),
            "dt {dt_s}: {v:?}"
        );
    }
}

fn an_overdriven_cell_faults_and_its_neighbours_carry_on(stepper: Stepper) {
    let m = Arc::new(Model::nmc_pouch());
    let mut batch = Batch::new(m.clone()).with_stepper(stepper);
    for _ in 0..3 {
        batch.push(0.5, T_AMB_K, fresh()).unwrap();
    }
    let currents = [50.0 * m.one_c_a(), f64::NAN, 30.0];
    for _ in 0..10 {
        batch.step(&currents, 60.0);
    }
    assert!(
        batch.faults()[0].is_some(),
        "50C must drive the anode surface out of range"
    );
    assert!(matches!(
        batch.faults()[1],
        Some(Fault::NotFinite { .. } | Fault::Stoichiometry { .. })
    ));
    assert!(batch.faults()[2].is_none());
    for o in batch.outputs() {
        assert!(o.voltage_v.is_finite() && o.temp_k.is_finite() && o.soc.is_finite());
    }
    let msg = batch.faults()[0].as_ref().unwrap().to_string();
    assert!(
        msg.contains("stoichiometry") || msg.contains("electrolyte"),
        "{msg}"
    );
}

#[test]
fn ageing_raises_the_charging_voltage_and_heat() {
    let m = Model::nmc_pouch();
    let aged = CellConfig {
        ageing: Ageing {
            film_resistance_n_ohm_m2: 1e-4,
            heat_generation_factor: 1.5,
            ..Ageing::default()
        },
        ..fresh()
    };
    let s = m.initial_state(0.5, T_AMB_K, &aged).unwrap();
    let mut scratch = m.scratch();
    let o_fresh = m.evaluate(&s, &fresh(), m.one_c_a(), &mut scratch);
    let o_aged = m.evaluate(&s, &aged, m.one_c_a(), &mut scratch);
    // The same state, so only the film drop R_f I / (a_n L_n A) differs. For this cell
    // a_n L_n A = 53.1 m^2: spmet.md's ageing value of 1e-4 Ohm m^2 adds only 1.9 uOhm.
    let a = &m.params().anode;
    let film_v =
        1e-4 / (a.specific_area_1_m() * a.thickness_m * m.params().cell.area_m2) * m.one_c_a();
    let dv = o_aged.voltage_v - o_fresh.voltage_v;
    assert!((dv - film_v).abs() < 1e-12, "{dv} V vs {film_v} V");
    assert!(o_aged.heat_w > 1.5 * o_fresh.heat_w);
    // Lost lithium lowers the cathode's lithiation at the same anode SOC.
    let lli = CellConfig {
        ageing: Ageing {
            lithium_inventory_loss: 0.05,
            ..Ageing::default()
        },
        ..fresh()
    };
    let s_lli = m.initial_state(0.5, T_AMB_K, &lli).unwrap();
    let o_lli = m.evaluate(&s_lli, &lli, 0.0, &mut scratch);
    assert!(o_lli.theta_bulk_p < o_fresh.theta_bulk_p);
}

#[test]
fn plating_overpotential_falls_with_charging_current() {
    // At rest phi_s - phi_e is the anode OCP; charging lowers it (more so at higher current).
    let m = Model::nmc_pouch();
    let cfg = fresh();
    let s = m.initial_state(0.7, T_AMB_K, &cfg).unwrap();
    let mut scratch = m.scratch();
    let rest = m.evaluate(&s, &cfg, 0.0, &mut scratch);
    assert!(
        (rest.plating_overpotential_v - m.params().anode.ocp.potential_v(rest.theta_surf_n)).abs()
            < 1e-12
    );
    let one = m
        .evaluate(&s, &cfg, m.one_c_a(), &mut scratch)
        .plating_overpotential_v;
    let two = m
        .evaluate(&s, &cfg, 2.0 * m.one_c_a(), &mut scratch)
        .plating_overpotential_v;
    assert!(
        rest.plating_overpotential_v > one && one > two,
        "{} {one} {two}",
        rest.plating_overpotential_v
    );
}

/// The largest difference of each output between steppers `a` and `b` over `seconds` of 1C
/// and 1.8C charges and random currents, stepped by `dt_s`; asserts that the two fault
/// alike, and that `a` and `b` hold the same states bit for bit when `same_states`.
fn stepper_disagreement(
    (a, b): (Stepper, Stepper),
    dt_s: f64,
    seconds: f64,
    same_states: bool,
) -> Outputs {
    use rand::{Rng, SeedableRng};
    let m = Arc::new(Model::nmc_pouch());
    let one_c = m.one_c_a();
    let mut aged = fresh();
    aged.ageing.film_resistance_n_ohm_m2 = 0.01;
    aged.ageing.diffusivity_scale = 0.5;
    aged.ambient_temp_k = 308.15;
    // 1C and 1.8C charges (each rests once at SOC 0.8), then random currents in
    // [-2C, 2C] that turn back before either end of the SOC window, fresh and aged.
    let cells = [
        (0.3, fresh()),
        (0.3, fresh()),
        (0.5, fresh()),
        (0.5, aged),
        (0.3, aged),
    ];
    let batch = |stepper| {
        let mut b = Batch::new(m.clone()).with_stepper(stepper);
        for (soc, cfg) in cells {
            b.push(soc, cfg.ambient_temp_k, cfg).unwrap();
        }
        b
    };
    let (mut first, mut second) = (batch(a), batch(b));
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let mut worst: Outputs = Outputs::default();
    for _ in 0..(seconds / dt_s) as usize {
        let o = second.outputs();
        let random = |rng: &mut rand::rngs::StdRng, soc: f64| {
            let c: f64 = rng.gen_range(-2.0..2.0);
            one_c
                * if soc > 0.85 {
                    -c.abs()
                } else if soc < 0.2 {
                    c.abs()
                } else {
                    c
                }
        };
        let currents = [
            if o[0].soc < 0.8 { one_c } else { 0.0 },
            if o[1].soc < 0.8 { 1.8 * one_c } else { 0.0 },
            random(&mut rng, o[2].soc),
            random(&mut rng, o[3].soc),
            if o[4].soc < 0.8 { 1.8 * one_c } else { 0.0 },
        ];
        first.step(&currents, dt_s);
        second.step(&currents, dt_s);
        assert_eq!(first.faults(), second.faults());
        if same_states {
            for i in 0..cells.len() {
                let bits = |b: &Batch| b.state(i).iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&first), bits(&second), "cell {i}");
            }
        }
        for (v, s) in first.outputs().iter().zip(second.outputs()) {
            let d = |f: fn(&Outputs) -> f64| (f(v) - f(s)).abs();
            macro_rules! track {
                ($($field:ident),*) => { $(worst.$field = worst.$field.max(d(|o| o.$field));)* };
            }
            track!(
                current_a,
                voltage_v,
                temp_k,
                soc,
                theta_bulk_n,
                theta_bulk_p,
                theta_surf_n,
                theta_surf_p,
                ocv_v,
                eta_n_v,
                eta_p_v,
                heat_w,
                ce_anode_collector_mol_m3,
                ce_anode_separator_mol_m3,
                ce_separator_cathode_mol_m3,
                ce_cathode_collector_mol_m3,
                plating_overpotential_v
            );
        }
    }
    assert!(second.faults().iter().all(Option::is_none));
    worst
}

#[test]
fn the_vector_stepper_agrees_with_the_scalar_one_on_every_output() {
    // The bound is 1e-9 V and 1e-9 K; it is applied to every output in its own unit
    // (stoichiometries and SOC dimensionless, heat in W, concentrations around 1000 mol/m^3
    // to 1e-9 relative). The two differ only in the last bits of exp, ln and sin/cos (a few
    // ulp, see `lanes`), so after thousands of steps we expect 1e-12 or less: the bound
    // leaves room, yet a single wrong term in the vector path would show as millivolts.
    for (dt_s, seconds) in [(1.0, 3600.0), (30.0, 3600.0)] {
        let w = stepper_disagreement((Stepper::Vector, Stepper::Scalar), dt_s, seconds, false);
        eprintln!("dt {dt_s} s: {w:?}");
        for (name, value, bound) in [
            ("voltage", w.voltage_v, 1e-9),
            ("temperature", w.temp_k, 1e-9),
            ("soc", w.soc, 1e-9),
            ("theta_bulk_n", w.theta_bulk_n, 1e-9),
            ("theta_bulk_p", w.theta_bulk_p, 1e-9),
            ("theta_surf_n", w.theta_surf_n, 1e-9),
            ("theta_surf_p", w.theta_surf_p, 1e-9),
            ("ocv", w.ocv_v, 1e-9),
            ("eta_n", w.eta_n_v, 1e-9),
            ("eta_p", w.eta_p_v, 1e-9),
            ("plating", w.plating_overpotential_v, 1e-9),
            ("heat", w.heat_w, 1e-9),
            ("ce collector n", w.ce_anode_collector_mol_m3, 1e-6),
            ("ce n|sep", w.ce_anode_separator_mol_m3, 1e-6),
            ("ce sep|p", w.ce_separator_cathode_mol_m3, 1e-6),
            ("ce collector p", w.ce_cathode_collector_mol_m3, 1e-6),
        ] {
            assert!(value <= bound, "dt {dt_s} s: {name} differs by {value:e}");
        }
        assert_eq!(w.current_a, 0.0);
    }
}

#[test]
fn vector_copies_agree_bit_for_bit() {
    // The two copies of the vector stepper compile one source for two instruction sets,
    // neither with FMA: every operation is the same IEEE operation, so states and outputs
    // must be equal to the bit. On a CPU without AVX2 both run the baseline copy, and the
    // test can only pass; the CI machine has AVX2.
    eprintln!("avx2: {}", VectorIsa::Avx2.is_supported());
    for dt_s in [1.0, 30.0] {
        let pair = (Stepper::Vector, Stepper::VectorOn(VectorIsa::Baseline));
        let w = stepper_disagreement(pair, dt_s, 3600.0, true);
        assert_eq!(w, Outputs::default(), "dt {dt_s} s");
    }
}

/// Every physics test that steps cells runs once per stepper (the vector one in both its
/// copies). (The protocol tests of `battery-plant` step through `simulate::Runner`, which
/// is scalar, as the offline commands are.)
macro_rules! on_both_steppers {
    ($($name:ident),* $(,)?) => {
        mod scalar {
            $(#[test]
            fn $name() {
                super::$name(super::Stepper::Scalar)
            })*
        }
        mod vector {
            $(#[test]
            fn $name() {
                super::$name(super::Stepper::Vector)
            })*
        }
        mod vector_baseline {
            $(#[test]
            fn $name() {
                super::$name(super::Stepper::VectorOn(super::VectorIsa::Baseline))
            })*
        }
    };
}

on_both_steppers!(
    lithium_is_conserved_over_an_hour_of_cycling,
    ohmic_defect_lowers_the_1c_charging_voltage_by_about_130_mv,
    cathode_diffusivity_defect_flattens_the_cathode_and_lowers_the_charging_voltage,
    soc_change_matches_coulomb_counting,
    after_a_charge_the_cell_relaxes_to_its_ocv_and_ambient,
    temperature_decays_with_time_constant_m_cp_rth,
    model_is_deterministic_and_batch_equals_single_cell_stepping,
    matches_the_1c_reference_trajectory,
    the_61_state_grid_is_converged_in_space,
    electrolyte_salt_is_conserved_over_cycling,
    halving_the_internal_step_changes_voltage_by_under_half_a_millivolt,
    stable_at_every_control_step_from_1_to_60_s,
    an_overdriven_cell_faults_and_its_neighbours_carry_on,
);
