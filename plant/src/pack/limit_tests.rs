//! The BMS's current limit: steps it cuts end at the limit that binds, the rest as asked.

use super::*;
use battery_model::Model;
use std::sync::Arc;

/// What cell 0 of a pack of `cfg` measured in each step of one charge at its largest
/// current (to its SOC target or step cap): (current asked, measurements).
fn charge(cfg: PackConfig) -> Vec<(f64, Measurements)> {
    let asked = cfg.max_current_a;
    let mut pack = Pack::new(cfg).unwrap();
    let mut steps = Vec::new();
    loop {
        let r = pack.step(&vec![asked; pack.num_units()]).unwrap();
        let over = r.terminated[0] || r.truncated[0];
        steps.push((asked, r.measurements));
        if over {
            return steps;
        }
    }
}

/// The paper's cell at `ambient_k`, the plating limit `plating_v`, the BMS's limit on or
/// off.
fn config(ambient_k: f64, plating_v: Option<f64>, bms_current_limit: bool) -> PackConfig {
    let mut cfg = PackConfig::new(Arc::new(Model::nmc_pouch()), "nmc-pouch", 1);
    cfg.ambient_temp_k = ambient_k;
    cfg.min_plating_overpotential_v = plating_v;
    cfg.bms_current_limit = bms_current_limit;
    cfg
}

/// A cut step's bound on how far it may end inside the limit that binds: the search stops
/// within a microvolt of it or at 2^-20 of 1.8C (112 A), 0.1 mA, which moves the voltage by
/// well under a microvolt (the cell's slope is a few mV per A over a minute); 10 uV still
/// fails a cut 0.01 % too deep.
const CUT_TIGHT: f64 = 1e-5;

#[test]
fn at_25_c_the_limit_holds_the_voltage_where_the_asked_current_would_break_it() {
    let free = charge(config(298.15, None, false));
    let free_max_v = free
        .iter()
        .map(|(_, m)| m.voltage_v[0])
        .fold(f64::MIN, f64::max);
    assert!(
        free_max_v > 4.2 + 0.01,
        "1.8C alone overshoots: {free_max_v}"
    );
    let limited = charge(config(298.15, None, true));
    let (mut cut, mut as_asked) = (0, 0);
    for (asked, m) in &limited {
        let (v, current) = (m.voltage_v[0], m.current_a[0]);
        assert!(
            v <= 4.2 && m.voltage_violation_v[0] == 0.0,
            "{v} V at {current} A"
        );
        if current < *asked {
            cut += 1;
            assert!(v >= 4.2 - CUT_TIGHT, "a cut step ends at the limit: {v} V");
        } else {
            as_asked += 1;
            assert_eq!(current, *asked);
        }
    }
    assert!(cut > 0 && as_asked > 0, "cut {cut}, as asked {as_asked}");
    let last = &limited.last().unwrap().1;
    assert!(
        last.soc[0] >= 0.8 - 1e-9,
        "the charge still ends: {}",
        last.soc[0]
    );
}

#[test]
fn at_10_c_with_a_plating_limit_the_cut_keeps_the_overpotential_above_it() {
    let free = charge(config(283.15, Some(0.0), false));
    let free_min = free
        .iter()
        .map(|(_, m)| m.plating_overpotential_v[0])
        .fold(f64::MAX, f64::min);
    assert!(free_min < -0.01, "1.8C at 10 C plates: {free_min} V");
    let limited = charge(config(283.15, Some(0.0), true));
    let mut binding = 0;
    for (asked, m) in &limited {
        let eta = m.plating_overpotential_v[0];
        assert!(eta >= 0.0 && m.plating_violation_v[0] == 0.0, "{eta} V");
        assert!(m.voltage_v[0] <= 4.2 && m.temp_k[0] <= 320.15);
        if m.current_a[0] < *asked {
            // Whichever limit binds, the step ends at it.
            let at_plating = eta <= CUT_TIGHT;
            binding += usize::from(at_plating);
            assert!(at_plating || m.voltage_v[0] >= 4.2 - CUT_TIGHT, "{m:?}");
        }
    }
    assert!(binding > 0, "the plating limit binds at 10 C");
}

#[test]
fn a_cell_that_no_current_keeps_within_is_given_none() {
    // At 50 C ambient the cell starts above the 47 C limit: no charging current keeps it.
    let mut cfg = config(323.15, None, true);
    cfg.max_steps = 3;
    let steps = charge(cfg);
    assert!(
        steps.iter().all(|(_, m)| m.current_a[0] == 0.0),
        "{steps:?}"
    );
}
