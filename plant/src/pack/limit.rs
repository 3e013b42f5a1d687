//! The BMS's charge-current limit: a step's charging current cut, unit by unit, to the
//! largest whose step keeps every cell of the unit within the pack's limits.

use super::step::per_cell;
use super::Pack;
use crate::config::limit_margin;
use battery_model::{Batch, Cancel};

/// Resolution of a cut current, as a share of the asked current: 2^-20, 0.1 mA at 1.8C
/// (112 A), which moves the voltage by well under a microvolt.
const RESOLUTION: f64 = 1.0 / 1_048_576.0;

/// A cut step ends at most this far inside its binding limit, V or K, unless the current
/// is already resolved: a microvolt, what the resolution above moves the voltage by.
const MARGIN_TOLERANCE: f64 = 1e-6;

/// Probes after the one at the asked current, at most: midpoints alone (the fallback)
/// reach the resolution in 20; the secant and false position take about five.
const MAX_PROBES: usize = 40;

/// One unit's search for its cut current: a bracket [lo, hi] with lo within the limits
/// (0 A assumed, unprobed) and hi over them, and the margins probed at its ends (as false
/// position weighs them).
#[derive(Debug, Clone, Copy)]
struct Search {
    lo_a: f64,
    lo_margin: Option<f64>,
    /// The margin probed at `lo_a`, unweighted (infinite before a probe).
    lo_slack: f64,
    hi_a: f64,
    /// `None` when the cell faulted at `hi_a`.
    hi_margin: Option<f64>,
    /// The upper end before it last moved, with its margin: with `hi` a secant while no
    /// probe has been within.
    prev_hi: Option<(f64, f64)>,
    /// Whether the last probe moved the lower end (else the upper): Illinois halves the
    /// other end's margin when the same end moves twice.
    lo_moved_last: bool,
    /// The last step's current, tried first when it lies in the bracket.
    warm_a: Option<f64>,
    resolution_a: f64,
}

impl Search {
    /// The bracket [0, asked] after the probe at `asked_a` was over by `margin` (`None`: a
    /// fault), warm-started from `last_a`.
    fn new(asked_a: f64, margin: Option<f64>, last_a: f64) -> Self {
        Self {
            lo_a: 0.0,
            lo_margin: None,
            lo_slack: f64::INFINITY,
            hi_a: asked_a,
            hi_margin: margin,
            prev_hi: None,
            lo_moved_last: false,
            warm_a: (last_a > 0.0 && last_a < asked_a).then_some(last_a),
            resolution_a: RESOLUTION * asked_a,
        }
    }

    /// Whether the bracket's lower end is the cut current: within the resolution of the
    /// upper, or within the tolerance of the binding limit.
    fn settled(&self) -> bool {
        self.hi_a - self.lo_a <= self.resolution_a || self.lo_slack <= MARGIN_TOLERANCE
    }

    /// The next current to probe: the last step's first, then false position between
    /// the ends when both margins are known, or the secant through the last two probes
    /// over the limits, else the midpoint; always strictly inside the bracket.
    fn next_a(&mut self) -> f64 {
        let (lo, hi) = (self.lo_a, self.hi_a);
        let mid = 0.5 * (lo + hi);
        let guess = match (self.warm_a.take(), self.lo_margin, self.hi_margin) {
            (Some(warm), _, _) if warm > lo && warm < hi => warm,
            (_, Some(g_lo), Some(g_hi)) => lo + (hi - lo) * g_lo / (g_lo - g_hi),
            (_, None, Some(g_hi)) => match self.prev_hi {
                Some((prev_a, g_prev)) => hi - g_hi * (prev_a - hi) / (g_prev - g_hi),
                None => mid,
            },
            _ => mid,
        };
        // Half the resolution from either end at least, so that the bracket shrinks: a guess
        // closer to an end than that (the root is there) is moved in to it.
        let edge_a = (0.5 * self.resolution_a).min(0.25 * (hi - lo));
        match guess.is_finite() {
            true => guess.clamp(lo + edge_a, hi - edge_a),
            false => mid,
        }
    }

    /// Books the probe at `current_a`, whose margin is `margin` (`None`: a fault).
    fn book(&mut self, current_a: f64, margin: Option<f64>) {
        let within = margin.is_some_and(|m| m >= 0.0);
        if within == self.lo_moved_last {
            // Illinois: the end that stayed twice counts half, so the next guess moves it.
            let stale = if within {
                &mut self.hi_margin
            } else {
                &mut self.lo_margin
            };
            *stale = stale.map(|m| 0.5 * m);
        }
        self.lo_moved_last = within;
        if within {
            (self.lo_a, self.lo_margin) = (current_a, margin);
            self.lo_slack = margin.unwrap_or(f64::INFINITY);
        } else {
            self.prev_hi = self.hi_margin.map(|m| (self.hi_a, m));
            (self.hi_a, self.hi_margin) = (current_a, margin);
        }
    }
}

impl Pack {
    /// Cuts `unit_currents` (checked, one per unit) where the step at them would take a cell
    /// of an active unit past a limit or into a fault: to the largest in [0, asked] that
    /// keeps all its cells within (0 if none does), to 2^-20 of the asked current or a
    /// microvolt of the limit. Voltage and temperature rise and the plating overpotential
    /// falls with the current, so the currents that keep the limits are an interval from 0,
    /// and false position within a shrinking bracket finds its end. False when `cancel`
    /// stopped the search.
    pub(super) fn limit_currents(
        &self,
        unit_currents: &mut [f64],
        active: &[bool],
        cancel: &Cancel,
    ) -> bool {
        let units = self.num_units();
        let charging: Vec<bool> = (0..units)
            .map(|u| active[u] && unit_currents[u] > 0.0)
            .collect();
        let Some(at_asked) = self.probe(unit_currents, &charging, cancel) else {
            return false;
        };
        let mut searches: Vec<Option<Search>> = (0..units)
            .map(|u| {
                let margin = self.margin(&at_asked, u);
                let over = charging[u] && !margin.is_some_and(|m| m >= 0.0);
                let last_a = self.batch.outputs()[self.cells_of(u).start].current_a;
                over.then(|| Search::new(unit_currents[u], margin, last_a))
            })
            .collect();
        let mut probe_a = unit_currents.to_vec();
        for _ in 0..MAX_PROBES {
            let moving: Vec<bool> = searches
                .iter()
                .map(|s| s.is_some_and(|s| !s.settled()))
                .collect();
            if !moving.contains(&true) {
                break;
            }
            for u in (0..units).filter(|&u| moving[u]) {
                probe_a[u] = searches[u].as_mut().map_or(0.0, Search::next_a);
            }
            let Some(b) = self.probe(&probe_a, &moving, cancel) else {
                return false;
            };
            for u in (0..units).filter(|&u| moving[u]) {
                let margin = self.margin(&b, u);
                if let Some(s) = searches[u].as_mut() {
                    s.book(probe_a[u], margin);
                }
            }
        }
        for (current, s) in unit_currents.iter_mut().zip(&searches) {
            if let Some(s) = s {
                *current = s.lo_a;
            }
        }
        true
    }

    /// A copy of the cells after a step of the units `moving` at `unit_currents` (the
    /// others stay); `None` when `cancel` stopped it.
    fn probe(&self, unit_currents: &[f64], moving: &[bool], cancel: &Cancel) -> Option<Batch> {
        let s = self.config.cells_per_unit();
        let mut copy = self.batch.clone();
        copy.step_where(
            &per_cell(unit_currents, s),
            self.config.control_step_s,
            Some(&per_cell(moving, s)),
            cancel,
        );
        (!cancel.is_cancelled()).then_some(copy)
    }

    /// How far inside the pack's limits the nearest cell of unit `u` in `batch` is, V or K
    /// (negative: over); `None` when a cell of it faulted or an output is not a number.
    fn margin(&self, batch: &Batch, u: usize) -> Option<f64> {
        let cfg = &self.config;
        self.cells_of(u)
            .map(|i| {
                let o = &batch.outputs()[i];
                let m = limit_margin(
                    o,
                    cfg.max_voltage_v,
                    cfg.max_temp_k,
                    cfg.min_plating_overpotential_v,
                );
                (batch.faults()[i].is_none() && !m.is_nan()).then_some(m)
            })
            .try_fold(f64::INFINITY, |acc, m| m.map(|m| acc.min(m)))
    }
}
