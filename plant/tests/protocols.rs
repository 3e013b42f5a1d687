//! The offline protocols on the SPMeT cell: the governor against CC-CV, its limits
//! (voltage, temperature, plating, the model's domain), and the string governor.

use battery_model::{CellConfig, Model};
use battery_plant::simulate::{Bound, Limits, Protocol, Runner, StopReason, Trajectory};
use std::sync::Arc;

const T_AMB_K: f64 = 298.15;

fn fresh() -> CellConfig {
    CellConfig::fresh(T_AMB_K)
}

#[test]
fn governor_is_fastest_and_respects_its_limits() {
    let m = Model::nmc_pouch();
    let limits = Limits {
        max_current_a: 1.8 * m.one_c_a(),
        v_max: 4.2,
        t_max_k: 320.15,
        min_plating_overpotential_v: None,
        soc_target: 0.8,
    };
    let run = |p: &Protocol| {
        Runner::new(&m, fresh(), 0.3, T_AMB_K)
            .unwrap()
            .run(p, limits, 5.0, 14400.0, false)
    };
    let gov = run(&Protocol::Governor);
    let cccv = run(&Protocol::ConstantCurrentConstantVoltage);
    assert_eq!(gov.stop, StopReason::SocTarget);
    assert!(gov.max_voltage_v() <= 4.2 + 1e-6 && gov.max_temp_k() <= 320.15 + 1e-6);
    assert!(gov.final_time_s() <= cccv.final_time_s());
    // With a tight temperature limit the governor must throttle and still hold it.
    let cool = Limits {
        t_max_k: 305.0,
        ..limits
    };
    let gov_cool = Runner::new(&m, fresh(), 0.3, T_AMB_K).unwrap().run(
        &Protocol::Governor,
        cool,
        5.0,
        14400.0,
        false,
    );
    assert!(gov_cool.max_temp_k() <= 305.0 + 1e-6);
    assert!(gov_cool.final_time_s() > gov.final_time_s());
}

/// The paper's governor limits at 1.8C, with a plating limit of `plating_v`.
fn governor_limits(m: &Model, plating_v: Option<f64>) -> Limits {
    Limits {
        max_current_a: 1.8 * m.one_c_a(),
        v_max: 4.2,
        t_max_k: 320.15,
        min_plating_overpotential_v: plating_v,
        soc_target: 0.8,
    }
}

/// The governor from SOC 0.3 with the cell starting at its ambient `ambient_k`.
fn governor(m: &Model, limits: Limits, ambient_k: f64, dt_s: f64) -> Trajectory {
    Runner::new(m, CellConfig::fresh(ambient_k), 0.3, ambient_k)
        .unwrap()
        .run(&Protocol::Governor, limits, dt_s, 14400.0, false)
}

/// Replays a governor charge from SOC 0.3 at `T_AMB_K` and, from the state before each of
/// its steps, that step again in `pieces` equal parts. Per step, V: the plating
/// overpotential at its start (the new current just applied), the lowest value and the last
/// at the piece ends, and the governor's own end-of-step value.
fn plating_within_steps(m: &Model, traj: &Trajectory, dt_s: f64, pieces: usize) -> Vec<[f64; 4]> {
    let cfg = fresh();
    let mut s = m.initial_state(0.3, T_AMB_K, &cfg).unwrap();
    let mut scratch = m.scratch();
    let mut out = Vec::new();
    for sample in traj.samples.iter().skip(1) {
        let current = sample.outputs.current_a;
        let start = m.evaluate(&s, &cfg, current, &mut scratch);
        let mut fine = s.clone();
        let (mut lowest, mut last) = (f64::INFINITY, f64::NAN);
        for _ in 0..pieces {
            let o = m.step(&mut fine, &cfg, current, dt_s / pieces as f64, &mut scratch);
            last = o.unwrap().plating_overpotential_v;
            lowest = lowest.min(last);
        }
        let end = m.step(&mut s, &cfg, current, dt_s, &mut scratch).unwrap();
        assert_eq!(end, sample.outputs, "the replay is the governor's charge");
        out.push([
            start.plating_overpotential_v,
            lowest,
            last,
            end.plating_overpotential_v,
        ]);
    }
    out
}

#[test]
fn plating_between_the_governors_samples() {
    // The governor checks the plating limit at both ends of each step because the end
    // alone is not always the lowest point. Replayed in pieces of 1/100 of a step: how often
    // it falls within a step, and how far it dips inside a step below both of its ends.
    let m = Model::nmc_pouch();
    for dt_s in [1.0, 60.0] {
        let traj = governor(&m, governor_limits(&m, Some(0.0)), T_AMB_K, dt_s);
        let steps = plating_within_steps(&m, &traj, dt_s, 100);
        let lowest_start = steps.iter().map(|s| s[0]).fold(f64::INFINITY, f64::min);
        let lowest_end = steps.iter().map(|s| s[3]).fold(f64::INFINITY, f64::min);
        let inside = steps
            .iter()
            .map(|&[start, lowest, last, _]| start.min(last) - lowest)
            .fold(0.0, f64::max);
        let falls = steps.iter().filter(|s| s[3] < s[0]).count();
        eprintln!(
            "dt {dt_s} s: falls within {falls} of {} steps; lowest start {lowest_start:e} V, \
             end {lowest_end:e} V; dips {inside:e} V inside a step below both ends",
            steps.len()
        );
        assert!(lowest_start >= 0.0 && lowest_end >= 0.0);
        assert!(falls < steps.len(), "some steps end higher than they start");
        if dt_s == 1.0 {
            assert!(inside < 1e-5, "{inside}");
        }
    }
}

#[test]
fn plating_governor_holds_its_limit_and_is_slower() {
    let m = Model::nmc_pouch();
    let voltage_only = governor(&m, governor_limits(&m, None), T_AMB_K, 1.0);
    let plating = governor(&m, governor_limits(&m, Some(0.0)), T_AMB_K, 1.0);
    assert_eq!(plating.stop, StopReason::SocTarget);
    // The bisection returns the feasible end of its bracket (the infeasible end is
    // 2^-40 x 111 A = 1e-10 A away) and the committed step is the very step it accepted, so
    // every sample keeps the limit to round-off. 0.1 mV also covers the overpotential between
    // samples at 1 s steps (at most 17 uV below, `plating_between_the_governors_samples`)
    // and is 200 times less than the voltage-only governor's dip.
    for s in &plating.samples {
        assert!(s.outputs.plating_overpotential_v >= -1e-4, "{s:?}");
    }
    assert!(voltage_only.min_plating_overpotential_v() < -0.02);
    assert!(plating.final_time_s() > voltage_only.final_time_s());
    assert!(plating.max_voltage_v() <= 4.2 && plating.max_temp_k() <= 320.15);
    let phases: Vec<Bound> = plating.time_by_bound_s().iter().map(|p| p.0).collect();
    assert_eq!(phases, [Bound::Current, Bound::Voltage, Bound::Plating]);
    assert!(!voltage_only.bounds.contains(&Bound::Plating));
}

#[test]
fn at_35_c_the_governor_holds_the_temperature_limit() {
    let m = Model::nmc_pouch();
    let warm = governor(&m, governor_limits(&m, Some(0.0)), 308.15, 1.0);
    let time = warm.time_by_bound_s();
    let temperature_s = time
        .iter()
        .find(|p| p.0 == Bound::Temperature)
        .map_or(0.0, |p| p.1);
    assert!(temperature_s > 60.0, "{time:?}");
    assert!(warm.max_temp_k() <= 320.15);
    // The rows the CSV labels `temperature` are the ones at the limit.
    for (s, b) in warm.samples.iter().zip(&warm.bounds).skip(1) {
        if *b == Bound::Temperature {
            assert!(s.outputs.temp_k > 320.15 - 1e-6, "{s:?}");
        }
    }
}

#[test]
fn a_current_that_would_fault_the_model_is_bounded_by_its_domain() {
    // With limits out of reach, 20C for a minute from SOC 0.9 would overfill the anode
    // surface: the governor takes the largest current that does not fault the model.
    let m = Model::nmc_pouch();
    let limits = Limits {
        max_current_a: 20.0 * m.one_c_a(),
        v_max: 10.0,
        t_max_k: 400.0,
        min_plating_overpotential_v: None,
        soc_target: 0.99,
    };
    let traj = Runner::new(&m, fresh(), 0.9, T_AMB_K).unwrap().run(
        &Protocol::Governor,
        limits,
        60.0,
        300.0,
        false,
    );
    assert_eq!(traj.bounds[1], Bound::Domain, "{:?}", traj.samples[1]);
    assert!(traj.samples[1].outputs.current_a < limits.max_current_a);
    assert!(
        !matches!(traj.stop, StopReason::Fault(_)),
        "{:?}",
        traj.stop
    );
}

/// The governor on a string of `cells` cells with the spread (5 % diffusivity and
/// heat, +-0.005 Ohm m^2 film resistance), drawn as a plant string pack draws it from `seed`.
fn string_governor(
    m: &Arc<Model>,
    cells: usize,
    seed: u64,
    limits: Limits,
    dt_s: f64,
) -> Trajectory {
    use battery_plant::{Pack, PackConfig, SeriesStrings, StringTermination, Variation};
    let mut cfg = PackConfig::new(m.clone(), "nmc-pouch", cells);
    cfg.strings = Some(SeriesStrings::of(cells));
    cfg.variation = Variation {
        diffusivity_scale_spread: 0.05,
        heat_generation_spread: 0.05,
        film_resistance_spread_ohm_m2: 0.005,
    };
    cfg.seed = seed;
    let pack = Pack::new(cfg).unwrap();
    Runner::string(m, pack.unit_cells(0), 0.0, StringTermination::LowestSoc).run(
        &Protocol::Governor,
        limits,
        dt_s,
        14400.0,
        false,
    )
}

#[test]
fn the_string_governor_keeps_every_cell_within_every_limit() {
    let m = Arc::new(Model::nmc_pouch());
    let limits = governor_limits(&m, Some(0.0));
    let one = governor(&m, limits, T_AMB_K, 1.0);
    let string = string_governor(&m, 12, 3, limits, 1.0);
    assert_eq!(string.stop, StopReason::SocTarget);
    // The committed step is the one the bisection accepted: every cell's end-of-step V and T
    // and its plating overpotential at both ends were within the limits, exactly.
    let (mut at_v_limit, mut margin_of_best) = (false, f64::INFINITY);
    for (k, cells) in string.cells.iter().enumerate().skip(1) {
        for o in cells {
            assert!(o.voltage_v <= limits.v_max, "step {k}: {} V", o.voltage_v);
            assert!(o.temp_k <= limits.t_max_k, "step {k}: {} K", o.temp_k);
            assert!(
                o.plating_overpotential_v >= 0.0,
                "step {k}: {} V",
                o.plating_overpotential_v
            );
        }
        let view = battery_plant::StringView::of(cells);
        at_v_limit |= view.max_voltage_v > limits.v_max - 1e-6;
        if string.bounds[k] == Bound::Voltage {
            let lowest = cells
                .iter()
                .map(|o| o.voltage_v)
                .fold(f64::INFINITY, f64::min);
            margin_of_best = margin_of_best.min(limits.v_max - lowest);
        }
    }
    assert!(at_v_limit, "the worst cell reaches the voltage limit");
    assert!(
        margin_of_best > 5e-3,
        "the best cell stays below it: {margin_of_best} V"
    );
    assert!(
        string.final_time_s() > one.final_time_s(),
        "the worst cell makes the string slower: {} s vs {} s",
        string.final_time_s(),
        one.final_time_s()
    );
}

#[test]
fn a_string_of_identical_cells_is_governed_like_one_cell() {
    let m = Model::nmc_pouch();
    let limits = governor_limits(&m, None);
    let one = governor(&m, limits, T_AMB_K, 10.0);
    let state = m.initial_state(0.3, T_AMB_K, &fresh()).unwrap();
    let string = Runner::string(
        &m,
        vec![(fresh(), state); 4],
        0.0,
        battery_plant::StringTermination::LowestSoc,
    )
    .run(&Protocol::Governor, limits, 10.0, 14400.0, false);
    assert_eq!(string.samples, one.samples, "bit for bit the one cell");
    assert_eq!(string.bounds, one.bounds);
    assert!(string
        .cells
        .iter()
        .zip(&one.samples)
        .all(|(c, s)| c.iter().all(|o| *o == s.outputs)));
}
