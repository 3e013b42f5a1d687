//! Cycling cells through life: charge, rest, discharge, rest, cycle after cycle, with the
//! cell's degradation carried over, [`LANE_COUNT`] cells at a time in the vector stepper.

use crate::config::keeps_limits;
use crate::simulate::protocols::profile_segment;
use battery_model::{CellConfig, Fault, LaneStep, Lanes, Model, Real, LANE_COUNT};
use rayon::prelude::*;

/// SOC within which a discharge to an SOC counts as arrived: its last step lands on it by
/// its current, so only rounding separates them (the plant's own cycle uses the same).
pub(crate) const ARRIVED_SOC: f64 = 1e-9;

/// How a cycle's charge chooses its current.
#[derive(Debug, Clone, PartialEq)]
pub enum Charge {
    /// Constant current until the SOC target or the voltage limit.
    Cc,
    /// Constant current, then the voltage held at its limit until the SOC target or C/20.
    Cccv,
    /// The largest current in [0, max] that keeps V, T and (with a plating limit) the plating
    /// overpotential within their limits at the end of each step.
    Governor,
    /// A piecewise-constant profile: `(start time s, charging current A)`, played until the
    /// SOC target or its end.
    Profile(Vec<(f64, f64)>),
}

/// One cycle's protocol and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleProtocol {
    /// How the charge chooses its current.
    pub charge: Charge,
    /// Largest charging current, A.
    pub charge_current_a: f64,
    /// SOC at which the charge is done.
    pub soc_target: f64,
    /// Terminal-voltage limit of the charge, V.
    pub v_max: f64,
    /// Temperature limit of the governor, K.
    pub t_max_k: f64,
    /// Lower limit on the plating overpotential for the governor, V.
    pub min_plating_overpotential_v: Option<f64>,
    /// The CV phase ends when its current falls below this, A.
    pub cv_cutoff_a: f64,
    /// Discharge current, A (positive).
    pub discharge_current_a: f64,
    /// Discharge cut-off voltage, V; also the lower end of each cycle's OCV capacity.
    pub v_min: f64,
    /// Where the discharge ends: at this SOC, landed on by its last step's current, as the
    /// plant's own cycle between episodes does (or at the cut-off, if that comes first);
    /// `None`: at the cut-off.
    pub discharge_to_soc: Option<f64>,
    /// Rest after each charge and each discharge, s.
    pub rest_s: f64,
    /// Control step, s.
    pub dt_s: f64,
    /// Longest a charge or a discharge may take, s.
    pub max_phase_s: f64,
}

impl CycleProtocol {
    /// The cycle a pack of `pack` lives through with auto-reset and `on_reset = cycle`: a
    /// charge by `charge` (at most `charge_current_a`) to the pack's SOC target within its
    /// limits, then the plant's own rest, discharge to `start_soc` and rest, at the pack's
    /// control step. The capacity window is the pack's cut-off to its voltage limit.
    pub fn between_episodes(
        pack: &crate::PackConfig,
        charge: Charge,
        charge_current_a: f64,
        start_soc: f64,
    ) -> Self {
        let one_c = pack.model.one_c_a();
        Self {
            charge,
            charge_current_a,
            soc_target: pack.soc_target,
            v_max: pack.max_voltage_v,
            t_max_k: pack.max_temp_k,
            min_plating_overpotential_v: pack.min_plating_overpotential_v,
            cv_cutoff_a: crate::simulate::protocols::CV_CUTOFF_C * one_c,
            discharge_current_a: pack.life.discharge_current_a,
            v_min: pack.life.cutoff_voltage_v,
            discharge_to_soc: Some(start_soc),
            rest_s: pack.life.rest_s,
            dt_s: pack.control_step_s,
            max_phase_s: pack.max_steps as f64 * pack.control_step_s,
        }
    }
}

/// What one cell did in one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleRecord {
    /// Cycle number, from 1.
    pub cycle: u32,
    /// Cell index in the batch.
    pub cell: u32,
    /// Charge passed in the discharge, A h.
    pub capacity_ah: f64,
    /// The cell's capacity at a vanishing current between `v_min` and `v_max` at the end
    /// of the cycle, from the lithium it holds then (what the plant's packs report), A h.
    pub ocv_capacity_ah: f64,
    /// Duration of the charge, s; a last step cut short to land on the SOC target counts
    /// by the share of the protocol's own current it carried (the time that current
    /// would have taken to the target), so that charge times are no multiple of a step.
    pub charge_time_s: f64,
    /// Lithium lost for good (to SEI and dead lithium) during the charge, A h.
    pub charge_lithium_lost_ah: f64,
    /// Lithium lost to SEI since the cell was made, A h.
    pub lli_sei_ah: f64,
    /// Lithium held by plating (reversible and dead) since the cell was made, A h.
    pub lli_plating_ah: f64,
    /// Dead lithium since the cell was made, A h.
    pub dead_lithium_ah: f64,
    /// The first discharge step's voltage drop over its current (from the rest), Ohm.
    pub resistance_ohm: f64,
    /// Highest temperature in the cycle, K.
    pub max_temp_k: f64,
    /// Highest voltage in the cycle, V.
    pub max_voltage_v: f64,
    /// Lowest plating overpotential in the charge, V.
    pub min_plating_overpotential_v: f64,
    /// SEI thickness at the end of the cycle, m.
    pub sei_thickness_m: f64,
}

/// The cycling of one cell: its records, and why it stopped early, if it did.
#[derive(Debug, Clone, PartialEq)]
pub struct CellLife {
    /// One record per cycle completed.
    pub cycles: Vec<CycleRecord>,
    /// A fault or the end-of-life capacity that stopped it before the last cycle.
    pub stopped: Option<String>,
}

/// Where a cell is within its cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Charge,
    RestCharged,
    Discharge,
    RestDischarged,
    Done,
}

/// One cell's place in its cycle and what the cycle has measured so far.
#[derive(Debug, Clone, Copy)]
struct Lane {
    phase: Phase,
    t_phase_s: f64,
    in_cv: bool,
    record: CycleRecord,
    rest_v: f64,
    /// The current of the lane's last charging step, A (the CV search's first guess).
    last_current_a: f64,
    /// The voltage at the end of the lane's previous step, V.
    prev_v: f64,
    /// The SOC at the end of the lane's previous step.
    soc: f64,
    first_capacity_ah: Option<f64>,
    /// Where the lane's OCV capacity window lay at its last cycle's end.
    capacity_window: Option<battery_model::spmet::CapacityWindow>,
    /// The lithium the cell had lost for good when its charge began, mol.
    lost_at_charge_start_mol: f64,
}

/// Cycles `cells` of `model` (each its configuration and starting state, as
/// [`crate::Pack::unit_cells`] gives them) for `cycles` cycles of `protocol`, or until a
/// cell's capacity falls below `until_capacity` of its first cycle's. Groups of
/// [`LANE_COUNT`] cells run in parallel.
pub fn cycle_cells(
    model: &Model,
    cells: &[(CellConfig, Vec<f64>)],
    protocol: &CycleProtocol,
    cycles: u32,
    until_capacity: Option<f64>,
) -> Vec<CellLife> {
    cells
        .par_chunks(LANE_COUNT)
        .enumerate()
        .flat_map_iter(|(g, group)| {
            Group::new(model, group, g * LANE_COUNT).run(protocol, cycles, until_capacity)
        })
        .collect()
}

/// Up to [`LANE_COUNT`] cells in the lanes of one vector (idle lanes copy the first cell).
struct Group<'a> {
    model: &'a Model,
    cfgs: [&'a CellConfig; LANE_COUNT],
    used: usize,
    first_cell: usize,
    states: Vec<Lanes>,
    probe: Vec<Lanes>,
    scratch: battery_model::Scratch<Lanes>,
    /// The last probe's currents and result: the step itself when the search settles on
    /// the currents it probed last (the full current, most steps of a charge).
    last: Option<([f64; LANE_COUNT], Probed)>,
}

/// A probe's outputs and each lane's fault.
type Probed = (battery_model::Outputs<Lanes>, [Option<Fault>; LANE_COUNT]);

impl<'a> Group<'a> {
    fn new(model: &'a Model, cells: &'a [(CellConfig, Vec<f64>)], first_cell: usize) -> Self {
        let used = cells.len();
        let states: Vec<Lanes> = (0..model.state_len())
            .map(|s| Lanes::from_fn(|i| cells[i.min(used - 1)].1[s]))
            .collect();
        Self {
            model,
            cfgs: std::array::from_fn(|i| &cells[i.min(used - 1)].0),
            used,
            first_cell,
            probe: states.clone(),
            states,
            scratch: model.lane_scratch(),
            last: None,
        }
    }

    /// Steps the probe copy of every lane at `currents`; each lane's outputs or fault.
    fn probe(&mut self, currents: [f64; LANE_COUNT], dt_s: f64) -> Probed {
        self.probe.copy_from_slice(&self.states);
        let result = self.model.step_lanes(LaneStep {
            states: &mut self.probe,
            cfgs: self.cfgs,
            charge_current_a: currents,
            dt_s,
            scratch: &mut self.scratch,
        });
        self.last = Some((currents, result.clone()));
        result
    }

    /// The charging current of each searching lane: the largest in [0, hi] whose step keeps
    /// `ok` (monotone in the current), by bisection over all lanes at once; other lanes keep
    /// `fixed`.
    fn search(
        &mut self,
        searching: [bool; LANE_COUNT],
        fixed: [f64; LANE_COUNT],
        hi: f64,
        dt_s: f64,
        ok: impl Fn(&battery_model::Outputs) -> bool,
    ) -> [f64; LANE_COUNT] {
        /// 2^-30 of the range: 0.1 mA at 100 A.
        const ITERATIONS: usize = 30;
        let mut lo = [0.0; LANE_COUNT];
        let mut up = [hi; LANE_COUNT];
        let pick = |lo: &[f64; LANE_COUNT], up: &[f64; LANE_COUNT], mid: bool| {
            std::array::from_fn(|i| match (searching[i], mid) {
                (false, _) => fixed[i],
                (true, true) => 0.5 * (lo[i] + up[i]),
                (true, false) => up[i],
            })
        };
        // The full current first: a lane that keeps its limits at it needs no search.
        let (out, faults) = self.probe(pick(&lo, &up, false), dt_s);
        let mut done = [false; LANE_COUNT];
        for i in 0..LANE_COUNT {
            done[i] = !searching[i] || (faults[i].is_none() && ok(&out.lane(i)));
        }
        if done.iter().all(|d| *d) {
            return pick(&lo, &up, false);
        }
        for _ in 0..ITERATIONS {
            let mid: [f64; LANE_COUNT] = pick(&lo, &up, true);
            let (out, faults) = self.probe(mid, dt_s);
            for i in 0..LANE_COUNT {
                if done[i] {
                    continue;
                }
                if faults[i].is_none() && ok(&out.lane(i)) {
                    lo[i] = mid[i];
                } else {
                    up[i] = mid[i];
                }
            }
        }
        std::array::from_fn(|i| {
            if done[i] {
                pick(&lo, &up, false)[i]
            } else {
                lo[i]
            }
        })
    }

    /// The CV current of each searching lane: the one whose step ends at `v_max`, by the
    /// secant method from `guess` (last step's current), at most `hi`; other lanes keep
    /// `fixed`. The voltage is smooth and monotone in the current, so a few probes settle it
    /// to 1 uV where bisection took 30.
    fn hold_voltage(
        &mut self,
        searching: [bool; LANE_COUNT],
        fixed: [f64; LANE_COUNT],
        guess: [f64; LANE_COUNT],
        hi: f64,
        v_max: f64,
        dt_s: f64,
    ) -> [f64; LANE_COUNT] {
        const TOLERANCE_V: f64 = 1e-6;
        const ITERATIONS: usize = 12;
        let mut x: [f64; LANE_COUNT] = std::array::from_fn(|i| {
            if searching[i] {
                guess[i].clamp(0.0, hi)
            } else {
                fixed[i]
            }
        });
        let excess = |g: &mut Self, x: [f64; LANE_COUNT]| {
            let (out, faults) = g.probe(x, dt_s);
            // A fault at a current counts as far too much of it.
            std::array::from_fn(|i| match faults[i] {
                None => out.lane(i).voltage_v - v_max,
                Some(_) => 1.0,
            })
        };
        let mut f: [f64; LANE_COUNT] = excess(self, x);
        let mut done: [bool; LANE_COUNT] = std::array::from_fn(|i| {
            !searching[i] || f[i].abs() < TOLERANCE_V || (x[i] >= hi && f[i] <= 0.0)
        });
        let mut prev_x = x;
        let mut prev_f = f;
        for _ in 0..ITERATIONS {
            if done.iter().all(|d| *d) {
                break;
            }
            let next: [f64; LANE_COUNT] = std::array::from_fn(|i| {
                if done[i] {
                    return x[i];
                }
                let slope = (f[i] - prev_f[i]) / (x[i] - prev_x[i]);
                let step = if slope.is_finite() && slope > 0.0 && x[i] != prev_x[i] {
                    -f[i] / slope
                } else {
                    // No slope yet: 1 % of the range towards the limit.
                    -f[i].signum() * 0.01 * hi
                };
                (x[i] + step).clamp(0.0, hi)
            });
            let fn_: [f64; LANE_COUNT] = excess(self, next);
            for i in 0..LANE_COUNT {
                if done[i] {
                    continue;
                }
                (prev_x[i], prev_f[i], x[i], f[i]) = (x[i], f[i], next[i], fn_[i]);
                done[i] = f[i].abs() < TOLERANCE_V || (x[i] >= hi && f[i] <= 0.0) || x[i] == 0.0;
            }
        }
        x
    }

    fn run(mut self, p: &CycleProtocol, cycles: u32, until: Option<f64>) -> Vec<CellLife> {
        let fresh = Lane {
            phase: Phase::Charge,
            t_phase_s: 0.0,
            in_cv: false,
            record: CycleRecord {
                cycle: 1,
                min_plating_overpotential_v: f64::INFINITY,
                ..CycleRecord::default()
            },
            rest_v: 0.0,
            last_current_a: 0.0,
            prev_v: 0.0,
            soc: 0.0,
            first_capacity_ah: None,
            capacity_window: None,
            lost_at_charge_start_mol: 0.0,
        };
        let mut lanes = [fresh; LANE_COUNT];
        let mut lives: Vec<CellLife> = (0..self.used)
            .map(|_| CellLife {
                cycles: Vec::new(),
                stopped: None,
            })
            .collect();
        for lane in lanes.iter_mut().skip(self.used) {
            lane.phase = Phase::Done;
        }
        for (i, lane) in lanes.iter_mut().enumerate().take(self.used) {
            lane.lost_at_charge_start_mol = self.lost_for_good_mol(i);
        }
        while lanes.iter().any(|l| l.phase != Phase::Done) {
            self.last = None;
            let (currents, chosen) = self.currents(&lanes, p);
            let (out, faults) = match self.last.take() {
                Some((probed, result)) if probed == currents => result,
                _ => self.probe(currents, p.dt_s),
            };
            std::mem::swap(&mut self.states, &mut self.probe);
            for i in 0..self.used {
                let lane = &mut lanes[i];
                if lane.phase == Phase::Done {
                    continue;
                }
                if let Some(f) = &faults[i] {
                    lives[i].stopped = Some(format!("cycle {}: {f}", lane.record.cycle));
                    lane.phase = Phase::Done;
                    continue;
                }
                let o = out.lane(i);
                let share = match chosen[i] > currents[i] {
                    true => currents[i] / chosen[i],
                    false => 1.0,
                };
                let step = (currents[i], share);
                self.advance(i, lane, &o, step, p, cycles, until, &mut lives[i]);
            }
        }
        lives
    }

    /// The current each lane carries this step, and the protocol's own choice before a
    /// phase's last step is cut short to land on its SOC.
    fn currents(
        &mut self,
        lanes: &[Lane; LANE_COUNT],
        p: &CycleProtocol,
    ) -> ([f64; LANE_COUNT], [f64; LANE_COUNT]) {
        let mut fixed = [0.0; LANE_COUNT];
        let mut searching = [false; LANE_COUNT];
        for (i, l) in lanes.iter().enumerate() {
            fixed[i] = match l.phase {
                Phase::Charge => match &p.charge {
                    Charge::Cc => p.charge_current_a,
                    Charge::Cccv => {
                        searching[i] = true;
                        p.charge_current_a
                    }
                    Charge::Governor => {
                        searching[i] = true;
                        p.charge_current_a
                    }
                    Charge::Profile(points) => {
                        profile_segment(points, l.t_phase_s).map_or(0.0, |(current, _)| current)
                    }
                },
                Phase::Discharge => -p.discharge_current_a,
                _ => 0.0,
            };
        }
        // SOC is coulomb counting in the anode: the charge's last step carries just the
        // current that lands it on the target, so that no cycle ends a step's worth past it;
        // a discharge to an SOC lands on it the same way.
        let window_as = self.model.params().anode_window_capacity_ah() * 3600.0;
        let land = |i: usize, current_a: f64| -> f64 {
            let soc = lanes[i].soc;
            match (lanes[i].phase, p.discharge_to_soc) {
                (Phase::Charge, _) => {
                    current_a.min((p.soc_target - soc).max(0.0) * window_as / p.dt_s)
                }
                (Phase::Discharge, Some(to)) => {
                    current_a.max(-(soc - to).max(0.0) * window_as / p.dt_s)
                }
                _ => current_a,
            }
        };
        let capped = |c: [f64; LANE_COUNT]| (std::array::from_fn(|i| land(i, c[i])), c);
        if !searching.iter().any(|s| *s) {
            return capped(fixed);
        }
        capped(match p.charge {
            Charge::Governor => self.search(searching, fixed, p.charge_current_a, p.dt_s, |o| {
                keeps_limits(o, p.v_max, p.t_max_k, p.min_plating_overpotential_v)
            }),
            _ => {
                let guess = std::array::from_fn(|i| lanes[i].last_current_a);
                self.hold_voltage(searching, fixed, guess, p.charge_current_a, p.v_max, p.dt_s)
            }
        })
    }

    /// Books lane `i`'s step (outputs `o` at `current_a`, `share` of the protocol's own
    /// current) and moves it on in its cycle.
    #[allow(clippy::too_many_arguments)]
    fn advance(
        &self,
        i: usize,
        lane: &mut Lane,
        o: &battery_model::Outputs,
        (current_a, share): (f64, f64),
        p: &CycleProtocol,
        cycles: u32,
        until: Option<f64>,
        life: &mut CellLife,
    ) {
        lane.t_phase_s += p.dt_s;
        lane.last_current_a = if lane.t_phase_s == p.dt_s {
            p.charge_current_a // the first step of a phase: no history
        } else {
            current_a
        };
        let r = &mut lane.record;
        r.max_temp_k = r.max_temp_k.max(o.temp_k);
        r.max_voltage_v = r.max_voltage_v.max(o.voltage_v);
        let timed_out = lane.t_phase_s >= p.max_phase_s;
        match lane.phase {
            Phase::Charge => {
                r.min_plating_overpotential_v =
                    r.min_plating_overpotential_v.min(o.plating_overpotential_v);
                let cv_over = lane.in_cv && current_a < p.cv_cutoff_a;
                let cc_over = p.charge == Charge::Cc && o.voltage_v >= p.v_max;
                let profile_over = matches!(&p.charge, Charge::Profile(pts)
                    if lane.t_phase_s >= pts.last().map_or(0.0, |l| l.0));
                lane.in_cv |= p.charge == Charge::Cccv && current_a < p.charge_current_a;
                // 1e-5 of the window: above what the side reactions take from the anode in a
                // step (about 3e-7 at 1C and 10 s), below anything a cycle measures.
                let landed = o.soc >= p.soc_target - 1e-5;
                if landed || cv_over || cc_over || profile_over || timed_out {
                    r.charge_time_s = match landed {
                        true => lane.t_phase_s - (1.0 - share) * p.dt_s,
                        false => lane.t_phase_s,
                    };
                    let lost_mol = self.lost_for_good_mol(i) - lane.lost_at_charge_start_mol;
                    r.charge_lithium_lost_ah =
                        lost_mol * battery_model::params::FARADAY_C_MOL / 3600.0;
                    lane.phase = Phase::RestCharged;
                    lane.t_phase_s = 0.0;
                    lane.in_cv = false;
                }
            }
            Phase::RestCharged => {
                lane.rest_v = o.voltage_v;
                if lane.t_phase_s >= p.rest_s {
                    lane.phase = Phase::Discharge;
                    lane.t_phase_s = 0.0;
                }
            }
            Phase::Discharge => {
                if lane.t_phase_s == p.dt_s {
                    r.resistance_ohm = (lane.rest_v - o.voltage_v) / current_a.abs();
                }
                // The step that crosses the cut-off counts up to the crossing, the voltage
                // taken as linear within the step: capacity is then no multiple of a step.
                let share = if o.voltage_v < p.v_min && lane.prev_v > o.voltage_v {
                    ((lane.prev_v - p.v_min) / (lane.prev_v - o.voltage_v)).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                r.capacity_ah += current_a.abs() * p.dt_s * share / 3600.0;
                let arrived = p
                    .discharge_to_soc
                    .is_some_and(|to| o.soc - to <= ARRIVED_SOC);
                if o.voltage_v <= p.v_min || arrived || timed_out {
                    lane.phase = Phase::RestDischarged;
                    lane.t_phase_s = 0.0;
                }
            }
            Phase::RestDischarged => {
                if lane.t_phase_s >= p.rest_s {
                    self.end_cycle(i, lane, p, cycles, until, life);
                }
            }
            Phase::Done => {}
        }
        lane.prev_v = o.voltage_v;
        lane.soc = o.soc;
    }

    /// The lithium lane `i`'s cell has lost for good (to SEI and dead lithium) so far, mol.
    fn lost_for_good_mol(&self, i: usize) -> f64 {
        let state: Vec<f64> = self.states.iter().map(|s| s.lane(i)).collect();
        self.model
            .degradation_state(&state, self.cfgs[i])
            .map_or(0.0, |d| d.lithium_lost_for_good_mol())
    }

    /// Closes lane `i`'s cycle: its degradation read off the state, the record kept, and
    /// the next cycle begun unless the cell is done.
    fn end_cycle(
        &self,
        i: usize,
        lane: &mut Lane,
        p: &CycleProtocol,
        cycles: u32,
        until: Option<f64>,
        life: &mut CellLife,
    ) {
        let state: Vec<f64> = self.states.iter().map(|s| s.lane(i)).collect();
        let mut r = lane.record;
        r.cell = (self.first_cell + i) as u32;
        let degradation = self.model.degradation_state(&state, self.cfgs[i]);
        if let Some(d) = degradation {
            let to_ah = battery_model::params::FARADAY_C_MOL / 3600.0;
            r.lli_sei_ah = d.sei_lithium_mol * to_ah;
            r.lli_plating_ah = (d.plated_lithium_mol + d.dead_lithium_mol) * to_ah;
            r.dead_lithium_ah = d.dead_lithium_mol * to_ah;
            r.sei_thickness_m = d.sei_thickness_m;
        }
        let ageing = &self.cfgs[i].ageing;
        let window = (p.v_min, p.v_max);
        let capacity = self
            .model
            .ocv_capacity(&state, ageing, window, lane.capacity_window);
        r.ocv_capacity_ah = capacity.capacity_ah;
        lane.capacity_window = Some(capacity.window);
        // The next charge starts from the state this cycle ends in.
        lane.lost_at_charge_start_mol = degradation.map_or(0.0, |d| d.lithium_lost_for_good_mol());
        life.cycles.push(r);
        let first = *lane.first_capacity_ah.get_or_insert(r.capacity_ah);
        let worn = until.filter(|u| r.capacity_ah < u * first);
        if let Some(u) = worn {
            life.stopped = Some(format!(
                "cycle {}: capacity {:.4} A h is below {u} of the first cycle's {first:.4} A h",
                r.cycle, r.capacity_ah
            ));
        }
        if worn.is_some() || r.cycle >= cycles {
            lane.phase = Phase::Done;
            return;
        }
        lane.phase = Phase::Charge;
        lane.t_phase_s = 0.0;
        lane.record = CycleRecord {
            cycle: r.cycle + 1,
            min_plating_overpotential_v: f64::INFINITY,
            ..CycleRecord::default()
        };
    }
}
