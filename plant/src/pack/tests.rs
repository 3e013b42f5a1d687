//! The pack's episodes, draws, observations, strings and checks.

use super::*;
use crate::config::{CellStart, ObservationMode, Start};
use battery_model::{Cancel, Model};
use std::sync::Arc;
use std::time::Instant;

fn config(num_cells: usize) -> PackConfig {
    PackConfig::new(Arc::new(Model::nmc_pouch()), "nmc-pouch", num_cells)
}

/// A pack that draws everything there is to draw: random starts and temperatures,
/// random ambients, cell-to-cell spread and observation noise, with auto-reset.
fn drawing_config(num_cells: usize, seed: u64) -> PackConfig {
    let mut cfg = config(num_cells);
    cfg.seed = seed;
    cfg.initial = InitialSpec::Random {
        start: (Start::OcvV(3.5), Start::OcvV(3.7)),
        temp_k: Some((298.0, 305.0)),
    };
    cfg.ambient_temp_k_range = Some((283.15, 313.15));
    cfg.observe_ambient = true;
    cfg.variation.diffusivity_scale_spread = 0.05;
    cfg.variation.heat_generation_spread = 0.05;
    cfg.variation.film_resistance_spread_ohm_m2 = 0.001;
    cfg.noise.temp_std_k = 0.5;
    cfg.noise.soc_std = 0.01;
    cfg.soc_target = 0.4; // episodes end within a few steps: resets draw again
    cfg.auto_reset = true;
    cfg
}

/// Every value a pack's draws decide over `steps` steps at `current_a`, in order.
fn drawn_values(pack: &mut Pack, steps: usize, current_a: f64) -> Vec<f64> {
    let units: Vec<usize> = (0..pack.num_units()).collect();
    let m = pack.measurements(&units);
    let mut values = pack.observations(&units);
    values.extend(m.soc.iter().chain(&m.temp_k).chain(&m.ambient_temp_k));
    for _ in 0..steps {
        let r = pack.step(&vec![current_a; units.len()]).unwrap();
        let m = &r.measurements;
        values.extend(r.observations.iter().chain(&r.final_observations));
        values.extend(m.soc.iter().chain(&m.voltage_v).chain(&m.temp_k));
        values.extend(r.reset_cells.iter().map(|&u| u as f64));
    }
    values
}

#[test]
fn the_default_single_stream_draws_what_it_always_drew() {
    // A fingerprint of the draws of one pack as they were before per-cell streams
    // existed: the committed study and the tests that compare runs depend on them. The
    // values include the physics (observations carry the voltages): the constant is
    // renewed when the vector stepper's arithmetic changes in the last bits (last: exp
    // and exp_m1 from a table of 2^(j/64)).
    let mut pack = Pack::new(drawing_config(6, 7)).unwrap();
    let values = drawn_values(&mut pack, 6, 100.0);
    let fingerprint = values
        .iter()
        .fold(0u64, |h, v| h.rotate_left(5) ^ v.to_bits());
    assert_eq!(values.len(), 280, "7 auto-resets in 6 steps");
    assert_eq!(fingerprint, 0xf99a_2fe4_190d_9cf5);
}

#[test]
fn packs_with_per_cell_streams_split_a_pack_exactly() {
    let mut strings = drawing_config(12, 3);
    strings.strings = Some(crate::SeriesStrings::of(3));
    // (configuration, cells in the first part): 16 cells as 8 + 8 and as 5 + 11, and
    // four strings of three as 6 + 6 cells.
    for (cfg, split) in [
        (drawing_config(16, 7), 8),
        (drawing_config(16, 7), 5),
        (strings, 6),
    ] {
        let with_first = |first: usize, cells: usize| {
            let mut c = cfg.clone();
            c.num_cells = cells;
            c.first_cell_index = Some(first as u64);
            Pack::new(c).unwrap()
        };
        let mut whole = with_first(0, cfg.num_cells);
        let mut parts = [
            with_first(0, split),
            with_first(split, cfg.num_cells - split),
        ];
        let (units, first_units) = (whole.num_units(), parts[0].num_units());
        let drawn = |m: &Measurements| {
            [
                &m.soc,
                &m.voltage_v,
                &m.temp_k,
                &m.ambient_temp_k,
                &m.string_voltage_v,
            ]
            .map(|x| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>())
        };
        let joined = |a: &Measurements, b: &Measurements| {
            let (mut x, y) = (drawn(a), drawn(b));
            x.iter_mut().zip(y).for_each(|(x, y)| x.extend(y));
            x
        };
        let all: Vec<usize> = (0..units).collect();
        let (a_all, b_all): (Vec<usize>, Vec<usize>) = (
            (0..first_units).collect(),
            (0..units - first_units).collect(),
        );
        assert_eq!(
            drawn(&whole.measurements(&all)),
            joined(
                &parts[0].measurements(&a_all),
                &parts[1].measurements(&b_all)
            )
        );
        let mut observed = whole.observations(&all);
        assert_eq!(
            observed,
            [parts[0].observations(&a_all), parts[1].observations(&b_all)].concat()
        );
        let mut resets = 0;
        for k in 0..8 {
            let currents: Vec<f64> = (0..units)
                .map(|u| 40.0 + 10.0 * ((u + k) % 7) as f64)
                .collect();
            let w = whole.step(&currents).unwrap();
            let a = parts[0].step(&currents[..first_units]).unwrap();
            let b = parts[1].step(&currents[first_units..]).unwrap();
            assert_eq!(w.observations, [a.observations, b.observations].concat());
            assert_eq!(
                w.final_observations,
                [a.final_observations, b.final_observations].concat()
            );
            let shifted = b.reset_cells.iter().map(|u| u + first_units);
            assert_eq!(
                w.reset_cells,
                a.reset_cells
                    .iter()
                    .copied()
                    .chain(shifted)
                    .collect::<Vec<_>>()
            );
            assert_eq!(w.rewards, [a.rewards, b.rewards].concat());
            assert_eq!(
                drawn(&w.measurements),
                joined(&a.measurements, &b.measurements),
                "step {k}"
            );
            resets += w.reset_cells.len();
            observed.extend(w.observations);
        }
        assert!(resets >= 4, "resets draw again: {resets}");
        // The streams are the cells' own, not the pack's, and follow the seed.
        let mut single = cfg.clone();
        single.first_cell_index = None;
        assert_ne!(
            Pack::new(single).unwrap().observations(&all),
            observed[..units * cfg.observation_size()]
        );
        let mut other_seed = cfg.clone();
        other_seed.first_cell_index = Some(0);
        other_seed.seed += 1;
        assert_ne!(
            Pack::new(other_seed).unwrap().observations(&all),
            observed[..units * cfg.observation_size()]
        );
    }
}

#[test]
fn reward_is_the_papers_with_violations_penalised() {
    let mut cfg = config(1);
    cfg.max_voltage_v = 3.7; // the first 1.8C step exceeds it
    let mut pack = Pack::new(cfg).unwrap();
    let r = pack.step(&[1.8 * 61.956461]).unwrap();
    let v = r.measurements.voltage_v[0];
    assert!(v > 3.7);
    let expected = -0.1 - 100.0 * (v - 3.7);
    assert!(
        (r.rewards[0] - expected).abs() < 1e-12,
        "{} vs {expected}",
        r.rewards[0]
    );
    assert_eq!(r.measurements.voltage_violation_v[0], v - 3.7);
}

#[test]
fn a_cancelled_step_moves_nothing_and_the_pack_refuses_until_wholly_reset() {
    let mut pack = Pack::new(config(40)).unwrap();
    let before: Vec<Vec<f64>> = (0..40).map(|i| pack.batch.state(i).to_vec()).collect();
    let cancel = Cancel::default();
    cancel.cancel();
    assert_eq!(pack.step_or_cancel(&[50.0; 40], &cancel), Ok(None));
    for (i, b) in before.iter().enumerate() {
        assert_eq!(pack.batch.state(i), b.as_slice(), "cell {i} moved");
    }
    assert_eq!(pack.steps(), 0);
    let why = pack
        .interrupted()
        .expect("the pack knows it was interrupted");
    assert!(
        why.contains("step 1") && why.contains("reset every cell"),
        "{why}"
    );
    assert_eq!(pack.step(&[50.0; 40]), Err(InvalidRequest(why)));
    pack.reset(&[0, 1], None).unwrap();
    assert!(
        pack.interrupted().is_some(),
        "a partial reset does not heal it"
    );
    let all: Vec<usize> = (0..40).collect();
    pack.reset(&all, None).unwrap();
    assert_eq!(pack.interrupted(), None);
    assert_eq!(pack.step(&[50.0; 40]).unwrap().step, 1);
}

#[test]
fn a_step_records_the_time_of_its_physics() {
    let mut pack = Pack::new(config(2)).unwrap();
    assert_eq!(
        pack.last_physics_time(),
        Duration::ZERO,
        "nothing stepped yet"
    );
    let started = Instant::now();
    pack.step(&[50.0, 0.0]).unwrap();
    let physics = pack.last_physics_time();
    assert!(physics > Duration::ZERO && physics <= started.elapsed());
}

#[test]
fn target_terminates_cap_truncates_and_finished_cells_stay_put() {
    let mut cfg = config(2);
    cfg.soc_target = 0.32;
    cfg.max_steps = 3;
    let mut pack = Pack::new(cfg).unwrap();
    let r = pack.step(&[100.0, 0.0]).unwrap();
    assert_eq!(
        (r.terminated.clone(), r.truncated.clone()),
        (vec![true, false], vec![false, false])
    );
    assert_eq!(
        r.rewards[0], 0.0,
        "no step penalty once the target is reached"
    );
    let before = pack.batch.state(0).to_vec();
    let r2 = pack.step(&[100.0, 0.0]).unwrap();
    assert_eq!(
        pack.batch.state(0),
        before.as_slice(),
        "a finished cell is not stepped"
    );
    assert_eq!((r2.rewards[0], r2.terminated[0]), (0.0, true));
    let r3 = pack.step(&[100.0, 0.0]).unwrap();
    assert_eq!(
        (r3.terminated[1], r3.truncated[1]),
        (false, true),
        "third step of cell 1 hits the cap"
    );
}

#[test]
fn auto_reset_returns_final_observations_and_starts_again() {
    let mut cfg = config(1);
    cfg.soc_target = 0.32;
    cfg.auto_reset = true;
    let mut pack = Pack::new(cfg).unwrap();
    let r = pack.step(&[100.0]).unwrap();
    assert!(r.terminated[0]);
    assert_eq!(r.reset_cells, vec![0]);
    assert!(r.final_observations[0] >= 0.32);
    assert_eq!(
        r.observations,
        vec![0.3, 298.15],
        "back at the initial condition"
    );
    assert_eq!(
        r.measurements.episode_steps,
        vec![1],
        "measurements are of the step taken"
    );
}

#[test]
fn same_seed_same_pack_and_noise_only_on_observations() {
    let mut cfg = config(8);
    cfg.seed = 7;
    cfg.initial = InitialSpec::Random {
        start: (Start::OcvV(3.5), Start::OcvV(3.7)),
        temp_k: Some((298.0, 305.0)),
    };
    cfg.noise.temp_std_k = 0.5;
    let currents = vec![50.0; 8];
    let run = |cfg: &PackConfig| Pack::new(cfg.clone()).unwrap().step(&currents).unwrap();
    let (a, b) = (run(&cfg), run(&cfg));
    assert_eq!(a, b);
    let mut quiet = cfg.clone();
    quiet.noise.temp_std_k = 0.0;
    let c = run(&quiet);
    assert_eq!(
        a.measurements, c.measurements,
        "noise never reaches the true measurements"
    );
    assert_ne!(a.observations, c.observations);
}

#[test]
fn plating_term_is_the_weight_times_the_shortfall() {
    let mut cfg = config(1);
    // At 1.8C the first minute ends with the overpotential just above 0 V: 0.1 V binds.
    cfg.min_plating_overpotential_v = Some(0.1);
    cfg.reward.plating_weight_per_v = -250.0;
    let mut pack = Pack::new(cfg).unwrap();
    let r = pack.step(&[1.8 * 61.956461]).unwrap();
    let m = &r.measurements;
    let eta = m.plating_overpotential_v[0];
    assert!(eta < 0.1, "the limit binds: {eta}");
    assert_eq!(m.plating_violation_v[0], 0.1 - eta);
    let expected = -0.1 - 250.0 * (0.1 - eta);
    assert_eq!(r.rewards[0], expected);
    // A cell above the limit has no shortfall and no plating term.
    let r = pack
        .reset(&[0], None)
        .and_then(|_| pack.step(&[1.0]))
        .unwrap();
    assert_eq!(
        (r.measurements.plating_violation_v[0], r.rewards[0]),
        (0.0, -0.1)
    );
}

#[test]
fn rewards_are_bit_identical_without_the_new_settings() {
    let mut base = config(2);
    base.soc_target = 0.32; // cell 0 reaches it: reward -0.0 + 0.0 would flip its sign bit
    base.max_voltage_v = 3.9;
    let mut weighted = base.clone();
    weighted.reward.plating_weight_per_v = -1000.0; // without a limit it must do nothing
    let (mut a, mut b) = (Pack::new(base).unwrap(), Pack::new(weighted).unwrap());
    let (mut finished, mut negative_zero, mut over_voltage) = ([false; 2], false, false);
    for _ in 0..3 {
        let (ra, rb) = (
            a.step(&[100.0, 30.0]).unwrap(),
            b.step(&[100.0, 30.0]).unwrap(),
        );
        let m = &ra.measurements;
        for (i, done) in finished.iter_mut().enumerate() {
            // The formula before plating existed, term by term in the same order.
            let mut old = -100.0 * m.voltage_violation_v[i] + -5.0 * m.temp_violation_k[i];
            if m.soc[i] < 0.32 {
                old += -0.1;
            }
            if *done {
                old = 0.0; // finished cells report 0 and are not stepped
            }
            *done = ra.terminated[i];
            negative_zero |= old.to_bits() == (-0.0f64).to_bits();
            over_voltage |= m.voltage_violation_v[i] > 0.0;
            assert_eq!(ra.rewards[i].to_bits(), old.to_bits(), "cell {i}");
            assert_eq!(ra.rewards[i].to_bits(), rb.rewards[i].to_bits());
        }
        assert_eq!(ra.observations, rb.observations);
        assert_eq!(m.plating_violation_v, vec![0.0; 2]);
        assert_eq!(m.ambient_temp_k, vec![298.15; 2]);
    }
    assert!(negative_zero && over_voltage, "both cases are exercised");
}

#[test]
fn random_ambient_follows_the_seed_and_starts_the_cells_there() {
    let mut cfg = config(16);
    cfg.seed = 5;
    cfg.ambient_temp_k_range = Some((283.15, 313.15));
    cfg.initial = InitialSpec::Random {
        start: (Start::Soc(0.2), Start::Soc(0.4)),
        temp_k: None,
    };
    let all: Vec<usize> = (0..16).collect();
    let episode = |cfg: &PackConfig| {
        let mut pack = Pack::new(cfg.clone()).unwrap();
        let first = pack.measurements(&all);
        pack.reset(&all, None).unwrap();
        (first, pack.measurements(&all))
    };
    let (first, second) = episode(&cfg);
    assert_eq!(episode(&cfg), (first.clone(), second.clone()), "same seed");
    for m in [&first, &second] {
        assert!(m
            .ambient_temp_k
            .iter()
            .all(|t| (283.15..=313.15).contains(t)));
        assert_eq!(
            m.temp_k, m.ambient_temp_k,
            "no start temperature: at ambient"
        );
        let spread = m
            .ambient_temp_k
            .iter()
            .fold(0.0f64, |a, t| a.max(t - 283.15));
        assert!(
            spread > 15.0,
            "draws cover the range: {:?}",
            m.ambient_temp_k
        );
    }
    assert_ne!(
        first.ambient_temp_k, second.ambient_temp_k,
        "new draw per episode"
    );
    cfg.seed = 6;
    assert_ne!(episode(&cfg).0.ambient_temp_k, first.ambient_temp_k);
    // A given start temperature wins over the ambient; the ambient still drives cooling.
    cfg.initial = InitialSpec::Fixed(vec![CellStart {
        start: Start::Soc(0.3),
        temp_k: Some(300.0),
    }]);
    let (m, _) = episode(&cfg);
    assert_eq!(m.temp_k, vec![300.0; 16]);
    assert!(m.ambient_temp_k.iter().any(|&t| t != 300.0));
}

#[test]
fn observing_the_ambient_appends_it_in_every_mode() {
    for mode in [
        ObservationMode::Reduced,
        ObservationMode::Outputs,
        ObservationMode::Full,
    ] {
        let mut plain = config(2);
        plain.observation = mode;
        plain.ambient_temp_k = 305.0;
        let mut with = plain.clone();
        with.observe_ambient = true;
        let size = plain.observation_size();
        assert_eq!(with.observation_size(), size + 1);
        let (mut a, mut b) = (Pack::new(plain).unwrap(), Pack::new(with).unwrap());
        let (ra, rb) = (a.step(&[50.0, 0.0]).unwrap(), b.step(&[50.0, 0.0]).unwrap());
        assert_eq!(rb.observations.len(), 2 * (size + 1));
        for (i, row) in rb.observations.chunks(size + 1).enumerate() {
            assert_eq!(&row[..size], &ra.observations[i * size..(i + 1) * size]);
            assert_eq!(row[size], 305.0, "{mode:?}");
        }
    }
}

fn string_config(num_cells: usize, cells_per_string: usize) -> PackConfig {
    let mut cfg = config(num_cells);
    cfg.strings = Some(crate::SeriesStrings::of(cells_per_string));
    cfg
}

#[test]
fn a_string_of_identical_cells_is_one_cell() {
    // Two strings of four identical cells against two single cells, at the same currents:
    // every cell is the single cell bit for bit (same current, state and ageing), so is the
    // reward; the string's voltage is the sum of four equal terms.
    let mut one = config(2);
    one.observation = ObservationMode::Outputs;
    one.soc_target = 0.45;
    one.max_voltage_v = 4.0; // the 1.8C string breaks it: the voltage term is exercised
    let mut string = one.clone();
    string.num_cells = 8;
    string.strings = Some(crate::SeriesStrings::of(4));
    let (mut a, mut b) = (Pack::new(one).unwrap(), Pack::new(string).unwrap());
    assert_eq!(b.config().observation_size(), 4);
    let (mut over_voltage, mut finished) = (false, false);
    for _ in 0..12 {
        let currents = [111.0, 40.0];
        let (ra, rb) = (a.step(&currents).unwrap(), b.step(&currents).unwrap());
        let (ma, mb) = (&ra.measurements, &rb.measurements);
        for u in 0..2 {
            for k in 0..4 {
                let i = 4 * u + k;
                assert_eq!(mb.soc[i].to_bits(), ma.soc[u].to_bits(), "cell {i}");
                assert_eq!(mb.voltage_v[i].to_bits(), ma.voltage_v[u].to_bits());
                assert_eq!(mb.temp_k[i].to_bits(), ma.temp_k[u].to_bits());
            }
            // Three roundings of a sum of positive terms near 4 V: within 3 ulp of 4 V.
            let sum = mb.string_voltage_v[u];
            assert!((sum - 4.0 * ma.voltage_v[u]).abs() <= 3.0 * f64::EPSILON * 16.0);
            assert_eq!(rb.rewards[u].to_bits(), ra.rewards[u].to_bits());
            assert_eq!(rb.terminated[u], ra.terminated[u]);
            // The BMS view: [min_soc, mean_soc, max_v, max_t] of equal cells.
            let view = &rb.observations[4 * u..4 * u + 4];
            let cell = &ra.observations[3 * u..3 * u + 3];
            assert_eq!((view[0], view[2], view[3]), (cell[0], cell[1], cell[2]));
            assert!((view[1] - cell[0]).abs() <= f64::EPSILON);
            over_voltage |= ma.voltage_violation_v[u] > 0.0;
        }
        assert!(
            ma.string_voltage_v.is_empty(),
            "independent cells have no strings"
        );
        finished |= ra.terminated[0];
    }
    assert!(
        over_voltage && finished,
        "both the penalty and the target are exercised"
    );
}

#[test]
fn with_spread_the_worst_cell_ends_the_charge_and_sets_the_reward() {
    let mut cfg = string_config(6, 6);
    cfg.variation.diffusivity_scale_spread = 0.3;
    cfg.variation.heat_generation_spread = 0.3;
    cfg.variation.film_resistance_spread_ohm_m2 = 0.02;
    cfg.initial = InitialSpec::Fixed(
        (0..6)
            .map(|i| CellStart {
                start: Start::Soc(0.3 + 0.01 * i as f64), // an unbalanced string
                temp_k: None,
            })
            .collect(),
    );
    cfg.soc_target = 0.5;
    cfg.max_voltage_v = 3.95;
    cfg.seed = 11;
    let mut mean = cfg.clone();
    mean.strings.as_mut().unwrap().termination = crate::StringTermination::MeanSoc;
    let run = |cfg: PackConfig| {
        let mut pack = Pack::new(cfg).unwrap();
        (1..)
            .find_map(|k| {
                let r = pack.step(&[80.0]).unwrap();
                let m = &r.measurements;
                let max = |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max);
                let low_soc = m.soc.iter().copied().fold(f64::MAX, f64::min);
                let expected = -100.0 * (max(&m.voltage_v) - 3.95).max(0.0)
                    + -5.0 * (max(&m.temp_k) - 320.15).max(0.0)
                    + if r.terminated[0] { 0.0 } else { -0.1 };
                assert_eq!(r.rewards[0], expected, "step {k}");
                assert_eq!(m.current_a, vec![80.0; 6], "one current for the string");
                r.terminated[0].then(|| (k, low_soc, m.soc.clone(), max(&m.voltage_v)))
            })
            .unwrap()
    };
    let (steps, low_soc, socs, max_v) = run(cfg);
    assert!(
        low_soc >= 0.5 && max_v > 3.95,
        "the worst cell set the penalty"
    );
    assert!(
        socs.iter().filter(|&&s| s > 0.5 + 0.01).count() >= 3,
        "the other cells passed the target before the lowest reached it: {socs:?}"
    );
    let (mean_steps, mean_low, ..) = run(mean);
    assert!(
        mean_steps < steps && mean_low < 0.5,
        "the mean finishes first"
    );
}

#[test]
fn a_fault_of_any_cell_ends_the_strings_episode() {
    let mut cfg = string_config(4, 2);
    // Cell 3 has lost most of its anode: a 1.8C minute takes what is left past full.
    let worn = Ageing {
        active_material_loss_n: 0.95,
        ..Ageing::default()
    };
    cfg.ageing = vec![
        Ageing::default(),
        Ageing::default(),
        Ageing::default(),
        worn,
    ];
    let mut pack = Pack::new(cfg).unwrap();
    let r = pack.step(&[111.0, 111.0]).unwrap();
    assert_eq!(r.faults.iter().map(|f| f.0).collect::<Vec<_>>(), vec![3]);
    assert_eq!(
        (r.terminated.clone(), r.faulted.clone()),
        (vec![false, true], vec![false, true])
    );
    assert_eq!(r.rewards[1], -20.0);
    // Only the faulted string stops; its healthy cell stays where the fault left it.
    let before = pack.batch.state(2).to_vec();
    let r = pack.step(&[111.0, 111.0]).unwrap();
    assert_eq!((r.rewards[1], r.terminated[1]), (0.0, true));
    assert_eq!(pack.batch.state(2), before.as_slice());
    assert!(r.faults.is_empty(), "a fault is reported once");
}

#[test]
fn thermal_coupling_keeps_the_heat_and_zero_is_uncoupled() {
    let mut cfg = string_config(8, 8);
    cfg.variation.heat_generation_spread = 0.9;
    cfg.seed = 2;
    let mut zero = cfg.clone();
    zero.strings.as_mut().unwrap().coupling_w_per_k = 0.0;
    let mut coupled = cfg.clone();
    coupled.strings.as_mut().unwrap().coupling_w_per_k = 5.0;
    let step = |c: &PackConfig| Pack::new(c.clone()).unwrap().step(&[111.0]).unwrap();
    let (plain, zero, coupled) = (step(&cfg), step(&zero), step(&coupled));
    assert_eq!(
        plain, zero,
        "zero conductance: bit for bit the uncoupled string"
    );
    let (t0, t1) = (&plain.measurements.temp_k, &coupled.measurements.temp_k);
    let (sum0, sum1): (f64, f64) = (t0.iter().sum(), t1.iter().sum());
    // The same electrochemical step, then an exchange that keeps sum C T: round-off only.
    assert!((sum1 - sum0).abs() < 1e-10 * sum0, "{sum0} vs {sum1}");
    let spread = |t: &[f64]| {
        t.iter().copied().fold(f64::MIN, f64::max) - t.iter().copied().fold(f64::MAX, f64::min)
    };
    assert!(
        spread(t0) > 0.1 && spread(t1) < spread(t0),
        "{t0:?} vs {t1:?}"
    );
    // The outputs follow the new temperatures (re-evaluated, not just relabelled).
    assert_ne!(plain.measurements.voltage_v, coupled.measurements.voltage_v);
}

#[test]
fn strings_draw_one_random_start_and_ambient_each_and_reset_by_string() {
    let mut cfg = string_config(6, 3);
    cfg.seed = 4;
    cfg.ambient_temp_k_range = Some((283.15, 313.15));
    cfg.initial = InitialSpec::Random {
        start: (Start::Soc(0.2), Start::Soc(0.4)),
        temp_k: None,
    };
    cfg.observe_ambient = true;
    let mut pack = Pack::new(cfg).unwrap();
    let m = pack.measurements(&[0, 1]);
    assert_eq!(m.string_voltage_v.len(), 2);
    for u in 0..2 {
        let s = &m.soc[3 * u..3 * u + 3];
        assert!(s.iter().all(|&x| x == s[0]), "balanced at the start: {s:?}");
        let a = &m.ambient_temp_k[3 * u..3 * u + 3];
        assert!(a.iter().all(|&x| x == a[0]));
    }
    assert_ne!(m.soc[0], m.soc[3], "one draw per string");
    let obs = pack.observations(&[1]);
    assert_eq!(obs.len(), 5);
    assert_eq!(obs[4], m.ambient_temp_k[3], "the string's ambient last");
    assert!(pack.reset(&[2], None).unwrap_err().0.contains("string 2"));
    assert!(pack
        .checked_currents(&[1.0; 6])
        .unwrap_err()
        .0
        .contains("charge_current_a: expected 2 currents, one per string"));
}

#[test]
fn fixed_starts_may_be_given_per_string() {
    let mut cfg = string_config(6, 3);
    let at = |soc| CellStart {
        start: Start::Soc(soc),
        temp_k: None,
    };
    cfg.initial = InitialSpec::Fixed(vec![at(0.3), at(0.5)]);
    let pack = Pack::new(cfg.clone()).unwrap();
    let soc = pack.measurements(&[0, 1]).soc;
    // The SOC read back from the stoichiometry: within round-off of the start.
    let expected = [0.3, 0.3, 0.3, 0.5, 0.5, 0.5];
    assert!(
        soc.iter().zip(expected).all(|(a, b)| (a - b).abs() < 1e-12),
        "{soc:?}"
    );
    cfg.initial = InitialSpec::Fixed(vec![at(0.3); 4]);
    let e = Pack::new(cfg).unwrap_err().0;
    assert!(e.contains("one per string (2)"), "{e}");
}

#[test]
fn every_cell_observation_lists_the_cells_in_order() {
    let mut cfg = string_config(4, 2);
    cfg.strings.as_mut().unwrap().observation = crate::StringObservation::EveryCell;
    cfg.observation = ObservationMode::Outputs;
    assert_eq!(cfg.observation_size(), 6);
    let mut pack = Pack::new(cfg).unwrap();
    let r = pack.step(&[50.0, 0.0]).unwrap();
    let m = &r.measurements;
    for i in 0..4 {
        assert_eq!(
            &r.observations[3 * i..3 * i + 3],
            &[m.soc[i], m.voltage_v[i], m.temp_k[i]]
        );
    }
}

#[test]
fn currents_are_checked_and_clamped_within_tolerance() {
    let pack = Pack::new(config(2)).unwrap();
    let hi = pack.config().max_current_a;
    assert_eq!(
        pack.checked_currents(&[hi * (1.0 + 1e-12), 0.0]).unwrap()[0],
        hi
    );
    assert!(pack
        .checked_currents(&[hi * 1.001, 0.0])
        .unwrap_err()
        .0
        .contains("charge_current_a[0]"));
    assert!(pack
        .checked_currents(&[0.0, -1.0])
        .unwrap_err()
        .0
        .contains("charge_current_a[1]"));
}
