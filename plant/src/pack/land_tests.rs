//! Landing on the SOC target: the last step carries just the charge that is left, and the
//! charge's time counts that step by its share of the current the pack would have carried.

use super::*;
use battery_model::Model;
use std::sync::Arc;

/// The paper's cell from SOC 0.3, landing on the target or not, under the BMS's limit or not.
fn config(land: bool, bms_current_limit: bool) -> PackConfig {
    let mut cfg = PackConfig::new(Arc::new(Model::nmc_pouch()), "nmc-pouch", 1);
    cfg.land_on_soc_target = land;
    cfg.bms_current_limit = bms_current_limit;
    cfg
}

/// Cell 0's measurements at each step of one charge at `current_a` to its SOC target.
fn charge(cfg: PackConfig, current_a: f64) -> Vec<Measurements> {
    let mut pack = Pack::new(cfg).unwrap();
    let mut steps = Vec::new();
    loop {
        let r = pack.step(&[current_a]).unwrap();
        assert!(!r.truncated[0] && !r.faulted[0], "{r:?}");
        steps.push(r.measurements);
        if r.terminated[0] {
            return steps;
        }
    }
}

#[test]
fn a_landing_charge_ends_on_the_target_and_counts_the_coulombs_it_carried() {
    let cfg = config(true, false);
    // 1.3C: the 0.5 of the window takes 23.1 minutes, so the last step is a part of one
    // (at 1C it would take 30 whole steps).
    let current_a = 1.3 * cfg.model.one_c_a();
    let window_ah = cfg.model.params().anode_window_capacity_ah();
    let landed = charge(cfg, current_a);
    let last = landed.last().unwrap();
    // The landing step aims 1e-6 past 0.8: 1e-5 still fails a step that carried its whole
    // minute (1.3C moves SOC 2.2e-2 a minute).
    assert!(
        (last.soc[0] - 0.8).abs() < 1e-5,
        "ends on the target: {}",
        last.soc[0]
    );
    assert!(last.current_a[0] < 0.5 * current_a && last.current_a[0] > 0.0);
    // Coulomb counting: half the window at 1.3C; the 1e-6 aim moves it by 2 ms, and these
    // cells have no side reactions, so 0.01 s fails a landing share off by 1e-4 of a step.
    let expected_s = 0.5 * window_ah / current_a * 3600.0;
    let charge_s = last.charge_time_s[0];
    assert!(
        (charge_s - expected_s).abs() < 0.01,
        "{charge_s} s against {expected_s} s by coulomb counting"
    );
    assert!(charge_s < last.episode_time_s[0] - 1.0);
    let free = charge(config(false, false), current_a);
    let free_last = free.last().unwrap();
    assert!(
        free_last.soc[0] > 0.8 + 1e-3,
        "without landing it overshoots"
    );
    assert_eq!(free_last.charge_time_s, free_last.episode_time_s);
}

#[test]
fn under_the_bms_limit_the_landing_step_counts_against_the_current_the_limit_allowed() {
    // At 25 C 1.8C reaches 4.2 V before SOC 0.8, so the limit cuts the landing step: its
    // share is of the cut current, which a pack that does not land carries in that step.
    let asked_a = config(true, true).max_current_a;
    let landed = charge(config(true, true), asked_a);
    let cut = charge(config(false, true), asked_a);
    let n = landed.len();
    for k in 0..n - 1 {
        assert_eq!(landed[k], cut[k], "identical until the landing step {k}");
    }
    let (l, c) = (&landed[n - 1], &cut[n - 1]);
    let allowed_a = c.current_a[0];
    assert!(allowed_a < asked_a - 1.0, "the limit binds: {allowed_a} A");
    assert!(l.current_a[0] < allowed_a, "the landing step carries less");
    let dt_s = 60.0;
    let share_s = l.charge_time_s[0] - landed[n - 2].charge_time_s[0];
    // The share by the asked current would be 1.8C / allowed shorter: the test tells them
    // apart by far more than rounding.
    let expected_s = l.current_a[0] / allowed_a * dt_s;
    assert!(
        (share_s - expected_s).abs() < 1e-9,
        "{share_s} s, expected {expected_s} s"
    );
    assert!(l.voltage_v[0] <= 4.2 && l.soc[0] >= 0.8);
}
