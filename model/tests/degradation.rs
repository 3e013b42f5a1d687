//! The side reactions: off by default, lithium conserved, the SEI law against its analytic
//! growth, plating where it should be, and a cell that ages the same on either stepper.

use battery_model::degradation::{DegradationParams, PlatingLaw, SeiLaw};
use battery_model::{
    CellConfig, Fault, Grid, LaneStep, Lanes, Model, ParameterSet, Real, Scratch, LANE_COUNT,
};

const T_25C_K: f64 = 298.15;
const T_10C_K: f64 = 283.15;

fn model_with(d: DegradationParams) -> Model {
    let mut p = ParameterSet::nmc_pouch();
    p.degradation = d;
    Model::new(p, Grid::default()).expect("the default grid is valid")
}

fn laws(sei: SeiLaw, plating: PlatingLaw, acceleration: f64) -> DegradationParams {
    DegradationParams {
        sei,
        plating,
        acceleration,
        ..DegradationParams::default()
    }
}

/// Lithium in the particles plus what the side reactions hold, mol.
fn total_lithium_mol(m: &Model, s: &[f64], cfg: &CellConfig) -> f64 {
    let d = m.degradation_state(s, cfg).expect("degradation is on");
    m.solid_lithium_mol(s, &cfg.ageing) + d.lithium_lost_mol()
}

#[test]
fn off_by_default_the_cell_is_the_papers() {
    let p = ParameterSet::nmc_pouch();
    assert!(!p.degradation.is_on());
    let m = Model::nmc_pouch();
    assert_eq!(m.state_len(), 61);
    let s = m
        .initial_state(0.5, T_25C_K, &CellConfig::fresh(T_25C_K))
        .unwrap();
    assert!(m
        .degradation_state(&s, &CellConfig::fresh(T_25C_K))
        .is_none());
    let on = model_with(laws(SeiLaw::ReactionLimited, PlatingLaw::None, 1.0));
    assert_eq!(on.state_len(), 64);
    assert_eq!(on.temp_index(), m.temp_index());
}

#[test]
fn a_degradation_section_is_read_and_checked() {
    let base = include_str!("../params/nmc-pouch.toml");
    let on = format!(
        "{base}\n[degradation]\nsei = \"solvent-diffusion-limited\"\nplating = \"partially-reversible\"\nacceleration = 10\n"
    );
    let p = ParameterSet::from_toml(&on).unwrap();
    assert_eq!(p.degradation.sei, SeiLaw::SolventDiffusionLimited);
    assert_eq!(p.degradation.plating, PlatingLaw::PartiallyReversible);
    assert_eq!(p.degradation.acceleration, 10.0);
    assert_eq!(p.degradation.sei_resistivity_ohm_m, 2.0e5);
    let bad = format!("{base}\n[degradation]\nsei = \"reaction-limited\"\nacceleration = -1\n");
    let err = ParameterSet::from_toml(&bad).unwrap_err().to_string();
    assert!(err.contains("degradation.acceleration"), "{err}");
    let unknown = format!("{base}\n[degradation]\nsei = \"sometimes\"\n");
    assert!(ParameterSet::from_toml(&unknown).is_err());
}

/// One cell and what stepping it needs.
struct Cell<'a> {
    m: &'a Model,
    s: Vec<f64>,
    cfg: CellConfig,
    scratch: Scratch,
}

impl<'a> Cell<'a> {
    fn new(m: &'a Model, soc: f64, temp_k: f64) -> Self {
        let cfg = CellConfig::fresh(temp_k);
        let s = m.initial_state(soc, temp_k, &cfg).unwrap();
        Self {
            m,
            s,
            cfg,
            scratch: m.scratch(),
        }
    }

    /// Steps at a constant current until `stop(voltage)` or `limit_s`.
    fn run(&mut self, current_a: f64, dt_s: f64, limit_s: f64, stop: impl Fn(f64) -> bool) {
        let mut t = 0.0;
        while t < limit_s {
            let o = self
                .m
                .step(&mut self.s, &self.cfg, current_a, dt_s, &mut self.scratch)
                .expect("no fault");
            t += dt_s;
            if stop(o.voltage_v) {
                break;
            }
        }
    }
}

#[test]
fn lithium_is_conserved_over_a_thousand_accelerated_cycles() {
    // Accelerated 100x so that the side reactions take a visible share (about 20 % of the
    // cyclable lithium here), every law on. The stepper moves lithium between particles and
    // side-reaction states in equal amounts; what may drift is round-off of ~1e6 steps.
    let m = model_with(laws(
        SeiLaw::ReactionLimited,
        PlatingLaw::PartiallyReversible,
        100.0,
    ));
    let mut c = Cell::new(&m, 0.2, T_25C_K);
    let one_c = m.one_c_a();
    let start = total_lithium_mol(&m, &c.s, &c.cfg);
    for _ in 0..1000 {
        c.run(one_c, 10.0, 3000.0, |v| v >= 4.1);
        c.run(0.0, 60.0, 600.0, |_| false);
        c.run(-one_c, 10.0, 3000.0, |v| v <= 3.2);
        c.run(0.0, 60.0, 600.0, |_| false);
    }
    let d = m.degradation_state(&c.s, &c.cfg).unwrap();
    let lost_share = d.lithium_lost_mol() / start;
    assert!(lost_share > 0.01, "too little ageing to test: {lost_share}");
    let drift = (total_lithium_mol(&m, &c.s, &c.cfg) - start).abs() / start;
    assert!(
        drift < 1e-9,
        "lithium drifted by {drift:e} (lost {lost_share})"
    );
}

#[test]
fn solvent_diffusion_limited_sei_grows_as_the_square_root_of_time() {
    // dL/dt = V_sei D c arr / (z L) at rest and constant T gives L^2 = L0^2 + 2 V D c t / z.
    // Explicit steps of 60 s against a film that doubles over 300 days: the Euler error is
    // h / (2 t) of the growth, below 1e-5 here.
    let d = laws(SeiLaw::SolventDiffusionLimited, PlatingLaw::None, 1.0);
    let m = model_with(d);
    let mut c = Cell::new(&m, 0.5, T_25C_K);
    let t_s = 300.0 * 86_400.0;
    c.run(0.0, 60.0, t_s, |_| false);
    let l = m.degradation_state(&c.s, &c.cfg).unwrap().sei_thickness_m;
    let l0 = d.sei_initial_thickness_m;
    let k = 2.0
        * d.sei_molar_volume_m3_mol
        * d.sei_solvent_diffusivity_m2_s
        * d.sei_solvent_concentration_mol_m3
        / d.sei_lithium_per_sei;
    let expected = (l0 * l0 + k * t_s).sqrt();
    assert!(l > 1.5 * l0, "the film barely grew: {l:e} m");
    assert!(
        ((l - expected) / (expected - l0)).abs() < 1e-4,
        "{l:e} vs {expected:e}"
    );
}

/// Dead lithium (mol) that one cycle makes: a charge from SOC 0.3 to 0.8 at `c_rate` and
/// ambient `temp_k`, an hour's rest, a 1C discharge back to 0.3 and an hour's rest. The
/// charge stops at the SOC alone, so that both charges pass the same charge whatever their
/// voltage. Dead lithium, not plated: PyBaMM's partially reversible law keeps reversible
/// plated lithium in a Nernst equilibrium c_e exp(-F eta / RT) with graphite at any SOC,
/// about 7e-4 mol in this cell warm or cold, and what a cycle costs for good is what dies.
fn plated_in_a_cycle(law: PlatingLaw, c_rate: f64, temp_k: f64) -> f64 {
    let m = model_with(laws(SeiLaw::ReactionLimited, law, 1.0));
    let cfg = CellConfig::fresh(temp_k);
    let mut s = m.initial_state(0.3, temp_k, &cfg).unwrap();
    let mut scratch = m.scratch();
    let mut step =
        |current_a: f64, dt_s: f64| m.step(&mut s, &cfg, current_a, dt_s, &mut scratch).unwrap();
    while step(c_rate * m.one_c_a(), 1.0).soc < 0.8 {}
    (0..60).for_each(|_| _ = step(0.0, 60.0));
    while step(-m.one_c_a(), 1.0).soc > 0.3 {}
    (0..60).for_each(|_| _ = step(0.0, 60.0));
    m.degradation_state(&s, &cfg).unwrap().dead_lithium_mol
}

#[test]
fn plating_is_off_without_its_law_and_grows_in_a_cold_fast_charge() {
    let m = model_with(laws(SeiLaw::ReactionLimited, PlatingLaw::None, 1.0));
    let cfg = CellConfig::fresh(T_10C_K);
    let mut s = m.initial_state(0.3, T_10C_K, &cfg).unwrap();
    let mut scratch = m.scratch();
    for _ in 0..600 {
        m.step(&mut s, &cfg, 1.5 * m.one_c_a(), 1.0, &mut scratch)
            .unwrap();
    }
    let d = m.degradation_state(&s, &cfg).unwrap();
    assert_eq!((d.plated_lithium_mol, d.dead_lithium_mol), (0.0, 0.0));
    assert!(d.sei_lithium_mol > 0.0);
    for law in [PlatingLaw::PartiallyReversible, PlatingLaw::Irreversible] {
        let warm = plated_in_a_cycle(law, 1.0, T_25C_K);
        let cold = plated_in_a_cycle(law, 1.5, T_10C_K);
        assert!(warm > 0.0, "{law:?}");
        // The bar, from PyBaMM on OKane2022: 10 C / 1.5C at least 1.5x 25 C / 1C.
        assert!(
            cold >= 1.5 * warm,
            "{law:?}: cold {cold:e} vs warm {warm:e} mol"
        );
    }
}

#[test]
fn a_charge_that_empties_the_electrolyte_faults_and_says_so() {
    let m = model_with(laws(
        SeiLaw::ReactionLimited,
        PlatingLaw::PartiallyReversible,
        1.0,
    ));
    let cfg = CellConfig::fresh(T_10C_K);
    let mut s = m.initial_state(0.3, T_10C_K, &cfg).unwrap();
    let before = s.clone();
    let mut scratch = m.scratch();
    let fault = (0..600)
        .find_map(|_| {
            let r = m.step(&mut s, &cfg, 12.0 * m.one_c_a(), 1.0, &mut scratch);
            if let Ok(o) = &r {
                assert!(o.voltage_v.is_finite() && o.anode_surface_potential_v.is_finite());
            }
            r.err()
        })
        .expect("a 12C charge at 10 C leaves the domain");
    assert!(
        matches!(
            fault,
            Fault::ElectrolyteDepleted { .. } | Fault::Stoichiometry { .. }
        ),
        "{fault}"
    );
    assert!(s.iter().all(|x| x.is_finite()));
    assert_ne!(s, before);
}

#[test]
fn the_vector_stepper_ages_a_cell_as_the_scalar_one_does() {
    let m = model_with(laws(
        SeiLaw::ReactionLimited,
        PlatingLaw::PartiallyReversible,
        100.0,
    ));
    let cfg = CellConfig::fresh(T_10C_K);
    let mut s = m.initial_state(0.3, T_10C_K, &cfg).unwrap();
    let mut soa: Vec<Lanes> = s.iter().map(|&x| Lanes::splat(x)).collect();
    let mut scratch = m.scratch();
    let mut lane_scratch = m.lane_scratch();
    for step in 0..400 {
        let current_a = if step < 100 { 1.5 * m.one_c_a() } else { 0.0 };
        m.step(&mut s, &cfg, current_a, 10.0, &mut scratch).unwrap();
        let (_, faults) = m.step_lanes(LaneStep {
            states: &mut soa,
            cfgs: [&cfg; LANE_COUNT],
            charge_current_a: [current_a; LANE_COUNT],
            dt_s: 10.0,
            scratch: &mut lane_scratch,
        });
        assert!(faults.iter().all(Option::is_none));
    }
    for (i, (x, v)) in s.iter().zip(&soa).enumerate() {
        for lane in v.to_array() {
            // The lanes' exp is libm's to a few ulp (see lanes.rs), not its bits.
            assert!(
                (lane - x).abs() <= 1e-9 * x.abs().max(1e-12),
                "state {i}: {lane} vs {x}"
            );
        }
    }
    let d = m.degradation_state(&s, &cfg).unwrap();
    assert!(d.plated_lithium_mol + d.dead_lithium_mol > 0.0 && d.sei_lithium_mol > 0.0);
}
