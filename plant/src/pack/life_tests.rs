//! Packs of cells that age: the lithium each step takes, resets that keep or clear a cell's
//! age, the plant's cycle between episodes, the capacity measurement and the reward term.

use super::*;
use crate::config::{CellStart, LifeOptions, ObservationMode, Start};
use battery_model::degradation::{PlatingLaw, SeiLaw};
use battery_model::{Model, ParameterSet};
use std::sync::Arc;

/// The built-in cell with both side reactions on, `acceleration` times faster than physics.
fn ageing_model(acceleration: f64) -> Arc<Model> {
    let mut params = ParameterSet::nmc_pouch();
    params.degradation.sei = SeiLaw::ReactionLimited;
    params.degradation.plating = PlatingLaw::PartiallyReversible;
    params.degradation.acceleration = acceleration;
    Arc::new(Model::new(params, battery_model::Grid::default()).unwrap())
}

fn ageing_config(num_cells: usize, acceleration: f64) -> PackConfig {
    let model = ageing_model(acceleration);
    let mut cfg = PackConfig::new(model.clone(), "nmc-pouch", num_cells);
    cfg.life = LifeOptions::new(model.one_c_a());
    cfg
}

/// Steps every unit at `current_a` until all have finished; the steps' results.
fn charge(pack: &mut Pack, current_a: f64) -> Vec<StepResult> {
    let n = pack.num_units();
    let mut results = Vec::new();
    for _ in 0..pack.config().max_steps {
        let r = pack.step(&vec![current_a; n]).unwrap();
        let done = r.terminated.iter().zip(&r.truncated).all(|(a, b)| *a || *b);
        results.push(r);
        if done {
            break;
        }
    }
    results
}

/// Lithium in the particles plus all the side reactions took, mol: constant for a cell.
fn total_lithium_mol(pack: &Pack, i: usize) -> f64 {
    let model = &pack.config().model;
    let (state, cfg) = (pack.batch().state(i), &pack.batch().configs()[i]);
    model.solid_lithium_mol(state, &cfg.ageing)
        + model
            .degradation_state(state, cfg)
            .unwrap()
            .lithium_lost_mol()
}

#[test]
fn a_step_books_the_lithium_it_takes_and_the_measurements_add_up() {
    let mut pack = Pack::new(ageing_config(2, 100.0)).unwrap();
    let one_c = pack.config().model.one_c_a();
    let results = charge(&mut pack, 1.5 * one_c);
    // A step's loss is net: plated lithium that strips back later in the charge returns.
    let mut booked = [0.0; 2];
    for r in &results {
        let m = &r.measurements;
        assert_eq!(m.capacity_ah.len(), 2);
        for (i, b) in booked.iter_mut().enumerate() {
            *b += m.lithium_lost_step_ah[i];
        }
    }
    assert!(booked[0] > 0.0);
    let m = &results.last().unwrap().measurements;
    for (i, b) in booked.iter().enumerate() {
        // The steps' losses are differences of the running total: they sum back to it.
        let total = m.lithium_lost_ah[i];
        assert!((b - total).abs() <= 1e-12 * total, "{b} vs {total}");
        let parts = m.sei_lithium_ah[i] + m.plated_lithium_ah[i] + m.dead_lithium_ah[i];
        assert!((parts - total).abs() <= 1e-12 * total);
        assert!(m.sei_lithium_ah[i] > 0.0 && m.plated_lithium_ah[i] + m.dead_lithium_ah[i] > 0.0);
        assert!(
            m.film_resistance_ohm_m2[i] > pack.config().model.params().anode.film_resistance_ohm_m2
        );
    }
    // A pack whose model has no side reactions has no age to measure.
    let mut fresh = Pack::new(PackConfig::new(
        Arc::new(Model::nmc_pouch()),
        "nmc-pouch",
        1,
    ))
    .unwrap();
    let r = fresh.step(&[one_c]).unwrap();
    assert!(r.measurements.capacity_ah.is_empty() && r.measurements.lithium_lost_ah.is_empty());
}

#[test]
fn the_capacity_falls_by_the_lithium_lost_where_lithium_limits_it() {
    // The built-in cell's 3.0-4.2 V window ends on the steep end of the anode's OCP at the
    // bottom, so a mole of cyclable lithium lost is nearly a mole of capacity lost; the rest
    // (3 % on this cell) is the top of the window moving with it.
    let mut pack = Pack::new(ageing_config(1, 1000.0)).unwrap();
    let one_c = pack.config().model.one_c_a();
    let before = pack.measurements(&[0]).capacity_ah[0];
    let results = charge(&mut pack, one_c);
    let m = &results.last().unwrap().measurements;
    let (fade, lost) = (before - m.capacity_ah[0], m.lithium_lost_ah[0]);
    assert!(
        lost > 1e-3,
        "accelerated ageing takes a measurable share: {lost} A h"
    );
    assert!(
        (fade - lost).abs() < 0.05 * lost,
        "fade {fade} A h, lost {lost} A h"
    );
}

#[test]
fn the_capacity_is_what_a_slow_discharge_between_the_cut_offs_delivers() {
    // A C/50 discharge from a relaxed 4.2 V to 3.0 V: its overpotentials are a few mV, worth
    // well under 1 % of the charge against the OCV's slope over the window.
    let mut cfg = ageing_config(1, 1.0);
    let one_c = cfg.model.one_c_a();
    cfg.initial = InitialSpec::Fixed(vec![CellStart {
        start: Start::OcvV(4.2),
        temp_k: None,
    }]);
    cfg.min_current_a = -one_c;
    cfg.control_step_s = 300.0;
    cfg.max_steps = 1000;
    cfg.soc_target = 1.0;
    let mut pack = Pack::new(cfg).unwrap();
    let capacity_ah = pack.measurements(&[0]).capacity_ah[0];
    let mut delivered_ah = 0.0;
    loop {
        let r = pack.step(&[-one_c / 50.0]).unwrap();
        if r.measurements.voltage_v[0] <= 3.0 {
            break;
        }
        delivered_ah += one_c / 50.0 * 300.0 / 3600.0;
        assert!(r.measurements.episode_steps[0] < 1000);
    }
    let share = (delivered_ah - capacity_ah).abs() / capacity_ah;
    assert!(
        share < 0.01,
        "delivered {delivered_ah} A h, capacity {capacity_ah} A h"
    );
}

#[test]
fn a_reset_keeps_the_age_or_makes_a_fresh_cell_as_asked() {
    let mut pack = Pack::new(ageing_config(1, 1000.0)).unwrap();
    let one_c = pack.config().model.one_c_a();
    let total = total_lithium_mol(&pack, 0);
    charge(&mut pack, 1.5 * one_c);
    let lost = pack.measurements(&[0]).lithium_lost_ah[0];
    let capacity = pack.measurements(&[0]).capacity_ah[0];
    // Keep (the default): the same lithium lost, nothing created, a new start.
    pack.reset(&[0], None).unwrap();
    let m = pack.measurements(&[0]);
    assert_eq!(m.lithium_lost_ah[0], lost);
    assert_eq!(m.lithium_lost_step_ah[0], 0.0);
    assert!((m.soc[0] - 0.3).abs() < 1e-12 && m.episode_steps[0] == 0);
    assert!((m.capacity_ah[0] - capacity).abs() < 1e-9 * capacity);
    let after = total_lithium_mol(&pack, 0);
    assert!(
        (after - total).abs() < 1e-12 * total,
        "{after} vs {total} mol"
    );
    // An aged cell at the same SOC sits at a lower OCV: its cathode holds less lithium.
    let aged_v = m.voltage_v[0];
    pack.reset_with_age(&[0], None, AgeOnReset::Fresh).unwrap();
    let m = pack.measurements(&[0]);
    assert_eq!(m.lithium_lost_ah[0], 0.0);
    assert!(
        m.voltage_v[0] < aged_v,
        "fresh {} V, aged {aged_v} V",
        m.voltage_v[0]
    );
    assert!(m.capacity_ah[0] > capacity);
}

#[test]
fn the_weight_per_ah_lost_adds_exactly_its_term_to_the_reward() {
    let run = |weight: f64| {
        let mut cfg = ageing_config(1, 100.0);
        cfg.reward.lithium_loss_weight_per_ah = weight;
        let mut pack = Pack::new(cfg).unwrap();
        let one_c = pack.config().model.one_c_a();
        charge(&mut pack, one_c)
    };
    let (plain, weighted) = (run(0.0), run(-1e4));
    assert_eq!(plain.len(), weighted.len());
    let mut terms = 0.0;
    let mut for_good_before_ah = 0.0;
    let mut plated_more = false;
    for (a, b) in plain.iter().zip(&weighted) {
        // The price is on the lithium lost for good: SEI and dead lithium, not plated
        // lithium that may strip back.
        let m = &b.measurements;
        let for_good_ah = m.sei_lithium_ah[0] + m.dead_lithium_ah[0];
        let term = -1e4 * (for_good_ah - for_good_before_ah);
        for_good_before_ah = for_good_ah;
        plated_more |= m.lithium_lost_step_ah[0] > 2.0 * (term / -1e4);
        assert_eq!(
            a.measurements, b.measurements,
            "the weight changes no physics"
        );
        assert!(term != 0.0);
        // One addition's rounding, and the step's loss taken back out of the running totals
        // in A h (their rounding, 1e-16 of the totals, times the weight).
        let slack = 1e-15 * b.rewards[0].abs() + 1e4 * 1e-15 * for_good_ah;
        assert!((b.rewards[0] - (a.rewards[0] + term)).abs() <= slack);
        terms += term;
    }
    assert!(terms < 0.0, "over a charge the cell loses lithium for good");
    assert!(plated_more, "some steps plate more than they lose for good");
}

#[test]
fn the_cycle_between_episodes_brings_the_cell_back_to_its_start_older() {
    let mut cfg = ageing_config(3, 10.0);
    cfg.auto_reset = true;
    cfg.life.on_reset = AgeOnReset::Cycle;
    cfg.ambient_temp_k = 288.15;
    let mut pack = Pack::new(cfg).unwrap();
    let one_c = pack.config().model.one_c_a();
    let totals: Vec<f64> = (0..3).map(|i| total_lithium_mol(&pack, i)).collect();
    let (mut episodes, mut last_lost, mut last_capacity) = (0, 0.0, f64::INFINITY);
    for _ in 0..400 {
        let r = pack.step(&[1.5 * one_c; 3]).unwrap();
        if r.reset_cells.is_empty() {
            continue;
        }
        assert_eq!(r.reset_cells, vec![0, 1, 2], "equal cells finish together");
        episodes += 1;
        let m = pack.measurements(&[0, 1, 2]);
        for (i, total) in totals.iter().enumerate() {
            // Discharged to the pack's start and rested towards the ambient, not set to it.
            // The discharge lands on the start by its last step's current; the side
            // reactions in that step and the rest after it move the anode's lithium (SEI
            // takes, plated lithium strips back): 2.5e-4 of the window here at 10x physics,
            // against the 1.7e-2 of a whole 1C step that a missed landing would leave.
            assert!(
                (m.soc[i] - 0.3).abs() < 1e-3,
                "SOC {} after the cycle",
                m.soc[i]
            );
            assert!(m.temp_k[i] > 288.15 + 1e-3 && m.temp_k[i] < 288.15 + 15.0);
            assert_eq!(m.episode_steps[i], 0);
            let t = total_lithium_mol(&pack, i);
            assert!((t - total).abs() < 1e-9 * total);
        }
        assert!(m.lithium_lost_ah[0] > last_lost && m.capacity_ah[0] < last_capacity);
        (last_lost, last_capacity) = (m.lithium_lost_ah[0], m.capacity_ah[0]);
        if episodes == 5 {
            break;
        }
    }
    assert_eq!(episodes, 5);
}

#[test]
fn the_full_observation_carries_the_degradation_states() {
    let mut cfg = ageing_config(1, 1000.0);
    cfg.observation = ObservationMode::Full;
    let model = cfg.model.clone();
    let mut pack = Pack::new(cfg).unwrap();
    assert_eq!(pack.config().observation_size(), model.state_len());
    assert_eq!(model.state_len(), 64);
    charge(&mut pack, model.one_c_a());
    let obs = pack.observations(&[0]);
    let d = model
        .degradation_state(pack.batch().state(0), &pack.batch().configs()[0])
        .unwrap();
    let p = model.params();
    let volume_m3 = p.anode.thickness_m * p.cell.area_m2;
    assert!((obs[61] * volume_m3 - d.sei_lithium_mol).abs() < 1e-12 * d.sei_lithium_mol);
    assert!(obs[62] * volume_m3 >= 0.0 && obs[63] * volume_m3 >= 0.0);
}

#[test]
fn bad_ageing_options_are_refused_by_name() {
    let check = |edit: &dyn Fn(&mut PackConfig), field: &str| {
        let mut cfg = ageing_config(1, 1.0);
        edit(&mut cfg);
        let e = Pack::new(cfg).unwrap_err().0;
        assert!(e.contains(field), "{e}");
    };
    check(
        &|c| c.reward.lithium_loss_weight_per_ah = 1.0,
        "reward.lithium_loss_weight_per_ah",
    );
    check(
        &|c| c.reward.lithium_loss_weight_per_ah = f64::NAN,
        "reward.lithium_loss_weight_per_ah",
    );
    check(
        &|c| c.life.discharge_current_a = 0.0,
        "degradation.discharge_c_rate",
    );
    check(&|c| c.life.rest_s = -1.0, "degradation.rest_s");
    check(
        &|c| c.life.cutoff_voltage_v = 4.3,
        "degradation.cutoff_voltage_v",
    );
}

#[test]
fn the_capacity_searched_from_the_last_window_is_the_one_searched_from_scratch() {
    let mut pack = Pack::new(ageing_config(1, 1000.0)).unwrap();
    let one_c = pack.config().model.one_c_a();
    charge(&mut pack, one_c);
    let model = pack.config().model.clone();
    let (state, ageing) = (pack.batch().state(0), &pack.batch().configs()[0].ageing);
    let scratch = model.ocv_capacity(state, ageing, (3.0, 4.2), None);
    let warm = pack.measurements(&[0]).capacity_ah[0];
    // Both stop within 1e-12 V of each cut-off: 1e-9 A h at the OCV's flattest slope here.
    assert!(
        (warm - scratch.capacity_ah).abs() < 1e-9,
        "{warm} vs {}",
        scratch.capacity_ah
    );
    // And from a window far off (another cell's, a fresh one's), the same.
    let far = battery_model::spmet::CapacityWindow {
        theta_n_low: 0.2,
        theta_n_high: 0.3,
        slopes_v: [1.0, 1.0],
    };
    let from_far = model.ocv_capacity(state, ageing, (3.0, 4.2), Some(far));
    assert!((from_far.capacity_ah - scratch.capacity_ah).abs() < 1e-9);
}

/// Each of a cycling pack's units charged at `current_a` (a step's current, landing on the
/// SOC target) for `cycles` charges: per unit, each charge's time (the plant's
/// `charge_time_s`) and the capacity after the cycle that followed it.
fn cycle_in_pack(pack: &mut Pack, current_a: f64, cycles: usize) -> Vec<Vec<(f64, f64)>> {
    let units = pack.num_units();
    let mut done: Vec<Vec<(f64, f64)>> = vec![Vec::new(); units];
    for _ in 0..10_000 {
        let currents: Vec<f64> = done
            .iter()
            .map(|d| if d.len() < cycles { current_a } else { 0.0 })
            .collect();
        let r = pack.step(&currents).unwrap();
        for &u in &r.reset_cells {
            if done[u].len() < cycles {
                // The measurements are the finished episode's; the capacity the cycle's.
                let capacity = pack.measurements(&[u]).capacity_ah[0];
                done[u].push((r.measurements.charge_time_s[u], capacity));
            }
        }
        if done.iter().all(|d| d.len() == cycles) {
            return done;
        }
    }
    panic!("the pack did not finish {cycles} cycles: {done:?}");
}

/// A pack of two cells that age at `acceleration`x physics (a diffusivity spread between
/// them) at `ambient_k`, whose auto-reset cycles them and whose charges land on the target.
fn cycling_config(acceleration: f64, ambient_k: f64) -> PackConfig {
    let mut cfg = ageing_config(2, acceleration);
    cfg.auto_reset = true;
    cfg.life.on_reset = AgeOnReset::Cycle;
    cfg.land_on_soc_target = true;
    cfg.ambient_temp_k = ambient_k;
    cfg.variation.diffusivity_scale_spread = 0.1;
    cfg
}

#[test]
fn the_cycler_lives_through_the_cycles_a_cycling_pack_does() {
    // The same two cells through three cycles: in a pack whose auto-reset cycles them,
    // charged at C/2 (below the voltage limit all the way), and in `cycle_cells` with the
    // pack's own cycle.
    const CYCLES: usize = 3;
    let cfg = cycling_config(10.0, 288.15);
    let mut pack = Pack::new(cfg.clone()).unwrap();
    let model = cfg.model.clone();
    let current_a = 0.5 * model.one_c_a();
    let cells: Vec<_> = (0..2).flat_map(|u| pack.unit_cells(u)).collect();
    let protocol = crate::cycle::CycleProtocol::between_episodes(
        &cfg,
        crate::cycle::Charge::Cc,
        current_a,
        0.3,
    );
    let lives = crate::cycle::cycle_cells(&model, &cells, &protocol, CYCLES as u32, None);
    let done = cycle_in_pack(&mut pack, current_a, CYCLES);
    for (i, life) in lives.iter().enumerate() {
        assert_eq!(life.stopped, None);
        assert_eq!(life.cycles.len(), CYCLES);
        // A charge loses lithium for good, less than its whole cycle does.
        let mut before_ah = 0.0;
        for r in &life.cycles {
            let after_ah = r.lli_sei_ah + r.dead_lithium_ah;
            assert!(r.charge_lithium_lost_ah > 0.0, "{r:?}");
            assert!(r.charge_lithium_lost_ah < after_ah - before_ah, "{r:?}");
            before_ah = after_ah;
        }
        for (c, (r, (t_s, capacity_ah))) in life.cycles.iter().zip(&done[i]).enumerate() {
            // The charge times differ by the 1e-6 of the window the pack's steps aim past
            // the target (7.2 ms at C/2); the capacities by the ageing that adds and by the
            // rests' steps (the pack rests in one step, the cycler in control steps):
            // 1.7e-9 of the capacity after three cycles at 10x physics.
            assert!(
                (r.charge_time_s - t_s).abs() < 0.02,
                "cell {i} cycle {c}: charge {} s vs the pack's {t_s} s",
                r.charge_time_s
            );
            assert!(
                (r.ocv_capacity_ah - capacity_ah).abs() < 1e-8 * capacity_ah,
                "cell {i} cycle {c}: capacity {} A h vs the pack's {capacity_ah} A h",
                r.ocv_capacity_ah
            );
        }
    }
}

#[test]
fn the_bms_limit_at_full_current_charges_as_the_governor_does() {
    // Both take, every step, the largest current whose step ends within V and T (searched
    // to 2^-20 of 1.8C or 1 uV in the pack, bisected 30 times in the governor) and land on
    // the target: over three cycles of two cells at 25 C (where the voltage limit binds
    // from mid-charge) their charge times agree to far under a second.
    const CYCLES: usize = 3;
    let mut cfg = cycling_config(10.0, 298.15);
    cfg.bms_current_limit = true;
    let mut pack = Pack::new(cfg.clone()).unwrap();
    let model = cfg.model.clone();
    let cells: Vec<_> = (0..2).flat_map(|u| pack.unit_cells(u)).collect();
    let protocol = crate::cycle::CycleProtocol::between_episodes(
        &cfg,
        crate::cycle::Charge::Governor,
        cfg.max_current_a,
        0.3,
    );
    let lives = crate::cycle::cycle_cells(&model, &cells, &protocol, CYCLES as u32, None);
    let done = cycle_in_pack(&mut pack, cfg.max_current_a, CYCLES);
    for (i, life) in lives.iter().enumerate() {
        assert_eq!(life.stopped, None);
        for (c, (r, (t_s, _))) in life.cycles.iter().zip(&done[i]).enumerate() {
            assert!(
                (r.charge_time_s - t_s).abs() < 0.1,
                "cell {i} cycle {c}: the governor's charge {} s vs the limited pack's {t_s} s",
                r.charge_time_s
            );
        }
    }
}

#[test]
fn the_observation_can_carry_the_capacity_of_a_cell_that_ages() {
    let mut cfg = ageing_config(2, 1000.0);
    cfg.observe_ambient = true;
    cfg.observe_capacity = true;
    let mut pack = Pack::new(cfg.clone()).unwrap();
    assert_eq!(
        cfg.observation_size(),
        4,
        "SOC, T, the ambient and the capacity"
    );
    let one_c = pack.config().model.one_c_a();
    let made = pack.measurements(&[0, 1]).capacity_ah;
    assert_eq!(pack.observations(&[0])[3], made[0]);
    let r = pack.step(&[one_c, 0.5 * one_c]).unwrap();
    for i in 0..2 {
        let o = &r.observations[4 * i..4 * (i + 1)];
        assert_eq!(o[2], 298.15);
        assert_eq!(o[3], r.measurements.capacity_ah[i]);
    }
    // It falls as the cell ages (at 1000x physics), the faster charge's cell the more.
    assert!(r.observations[3] < made[0] && r.observations[7] < made[1]);
    assert!(made[0] - r.observations[3] > made[1] - r.observations[7]);
    let mut fresh = PackConfig::new(Arc::new(Model::nmc_pouch()), "nmc-pouch", 1);
    fresh.observe_capacity = true;
    let err = Pack::new(fresh).err().unwrap().0;
    assert!(err.contains("observe_capacity"), "{err}");
}
