//! Charging protocols played against one cell: CC, CC-CV, the model-based governor, a profile.

use crate::config::plating_violation_v;
use crate::string::{StringTermination, StringView};
use battery_model::coupling::exchange_heat;
use battery_model::{CellConfig, Fault, Model, Outputs, Scratch};

/// Limits a charge must respect and the SOC at which it is done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest charging current, A.
    pub max_current_a: f64,
    /// Terminal-voltage limit, V.
    pub v_max: f64,
    /// Temperature limit, K.
    pub t_max_k: f64,
    /// Lower limit on the lithium-plating overpotential, V; `None`: not enforced.
    pub min_plating_overpotential_v: Option<f64>,
    /// SOC at which the charge is complete.
    pub soc_target: f64,
}

impl Limits {
    /// The first limit that end-of-step outputs `o` break, in the order V, T, plating.
    fn broken_by(&self, o: &Outputs) -> Option<Bound> {
        if o.voltage_v > self.v_max {
            Some(Bound::Voltage)
        } else if o.temp_k > self.t_max_k {
            Some(Bound::Temperature)
        } else if self.plating_violation_v(o.plating_overpotential_v) > 0.0 {
            Some(Bound::Plating)
        } else {
            None
        }
    }

    /// How far the plating overpotential `eta_v` lies below its limit, V (0 without one).
    pub fn plating_violation_v(&self, eta_v: f64) -> f64 {
        plating_violation_v(self.min_plating_overpotential_v, eta_v)
    }
}

/// What set the charging current of a step: the CSV's `limit` column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bound {
    /// The protocol's current (the maximum, or the profile's value) was applied.
    Current,
    /// A larger current would end the step above the voltage limit.
    Voltage,
    /// A larger current would end the step above the temperature limit.
    Temperature,
    /// A larger current would take the plating overpotential below its limit (the governor
    /// checks both ends of the step).
    Plating,
    /// A larger current would take the cell out of the model's physical domain (a fault).
    Domain,
}

impl Bound {
    /// Every bound, in the order of the CSV's documentation and the plot's legend.
    pub const ALL: [Bound; 5] = [
        Bound::Current,
        Bound::Voltage,
        Bound::Temperature,
        Bound::Plating,
        Bound::Domain,
    ];

    /// The name written to the CSV's `limit` column.
    pub fn name(self) -> &'static str {
        match self {
            Self::Current => "current",
            Self::Voltage => "voltage",
            Self::Temperature => "temperature",
            Self::Plating => "plating",
            Self::Domain => "domain",
        }
    }
}

/// How the charging current is chosen each control step.
#[derive(Debug, Clone, PartialEq)]
pub enum Protocol {
    /// Constant current until the voltage limit or the SOC target.
    ConstantCurrent,
    /// Constant current, then the voltage held at its limit until the SOC target.
    ConstantCurrentConstantVoltage,
    /// Largest current in [0, max] keeping V and T within limits at the end of each step
    /// and (if limited) the plating overpotential at both its ends.
    Governor,
    /// A piecewise-constant current profile: `(start time s, charging current A)`.
    Profile(Vec<(f64, f64)>),
    /// Constant discharge at the limits' largest current until the lowest cell's voltage
    /// falls to `cutoff_v` (the SOC target plays no part).
    Discharge {
        /// Lower voltage cut-off, V.
        cutoff_v: f64,
    },
}

/// Why a simulation ended.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// The SOC target was reached.
    SocTarget,
    /// The voltage limit was reached (CC only).
    VoltageLimit,
    /// A discharge reached its lower voltage cut-off.
    VoltageCutoff,
    /// The profile ran out.
    ProfileEnd,
    /// The CV phase current fell to the cut-off before the SOC target.
    CurrentCutoff,
    /// The time cap was reached.
    TimeLimit,
    /// The cell's state left the physical domain.
    Fault(Fault),
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::SocTarget => write!(f, "soc-target"),
            Self::VoltageLimit => write!(f, "voltage-limit"),
            Self::VoltageCutoff => write!(f, "voltage-cutoff"),
            Self::ProfileEnd => write!(f, "profile-end"),
            Self::CurrentCutoff => write!(f, "current-cutoff"),
            Self::TimeLimit => write!(f, "time-limit"),
            Self::Fault(e) => write!(f, "fault ({e})"),
        }
    }
}

/// One recorded instant: time and the cell's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time since the start, s.
    pub t_s: f64,
    /// Outputs at that time.
    pub outputs: Outputs,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Samples of the first cell (the only one, for one cell), the first at t = 0 with the
    /// first step's current applied.
    pub samples: Vec<Sample>,
    /// For a string of several cells: every cell's outputs at each sample (empty for one).
    pub cells: Vec<Vec<Outputs>>,
    /// Physical state vectors at each sample, when requested (of the first cell).
    pub states: Option<Vec<Vec<f64>>>,
    /// What set the current of each sample (of the step that ends there; the first sample
    /// shares the first step's).
    pub bounds: Vec<Bound>,
    /// Why it ended.
    pub stop: StopReason,
}

/// Where a profile `(start time s, charging current A)` stands at `t_s`: the current that
/// holds then and the time it holds until, or `None` before its first point or from its
/// last on.
pub fn profile_segment(points: &[(f64, f64)], t_s: f64) -> Option<(f64, f64)> {
    let k = points.partition_point(|p| p.0 <= t_s + 1e-9);
    (k > 0 && k < points.len()).then(|| (points[k - 1].1, points[k].0))
}

/// The CV phase ends when its current falls below this fraction of 1C (C/20).
pub const CV_CUTOFF_C: f64 = 0.05;

/// Bisection iterations for the current search: 2^-40 of the range, far below any sensor.
const SEARCH_ITERS: usize = 40;

/// A cell, or a series string of cells carrying one current, driven by a protocol. Every
/// limit applies to every cell; the charge is done when the string's SOC (its lowest
/// cell's, or the mean, see [`StringTermination`]) reaches the target.
pub struct Runner<'a> {
    model: &'a Model,
    cfgs: Vec<CellConfig>,
    states: Vec<Vec<f64>>,
    scratch: Scratch,
    probes: Vec<Vec<f64>>,
    probe_outputs: Vec<Outputs>,
    coupling_w_per_k: f64,
    termination: StringTermination,
}

impl<'a> Runner<'a> {
    /// A relaxed cell at `soc0` and `t0_k`.
    pub fn new(model: &'a Model, cfg: CellConfig, soc0: f64, t0_k: f64) -> Result<Self, String> {
        let state = model.initial_state(soc0, t0_k, &cfg)?;
        Ok(Self::string(
            model,
            vec![(cfg, state)],
            0.0,
            StringTermination::LowestSoc,
        ))
    }

    /// A series string of `cells` (each its configuration and model state, in order) with
    /// `coupling_w_per_k` between neighbours, done by `termination`.
    pub fn string(
        model: &'a Model,
        cells: Vec<(CellConfig, Vec<f64>)>,
        coupling_w_per_k: f64,
        termination: StringTermination,
    ) -> Self {
        let (cfgs, states): (Vec<_>, Vec<_>) = cells.into_iter().unzip();
        Self {
            model,
            probes: states.clone(),
            probe_outputs: vec![Outputs::default(); cfgs.len()],
            cfgs,
            states,
            scratch: model.scratch(),
            coupling_w_per_k,
            termination,
        }
    }

    /// End-of-step outputs of every cell (into `probe_outputs`, states into `probes`) if
    /// `current_a` were applied for `dt_s`, without committing.
    fn try_step(&mut self, current_a: f64, dt_s: f64) -> Result<(), Fault> {
        for ((probe, state), (cfg, out)) in self
            .probes
            .iter_mut()
            .zip(&self.states)
            .zip(self.cfgs.iter().zip(&mut self.probe_outputs))
        {
            probe.copy_from_slice(state);
            *out = self
                .model
                .step(probe, cfg, current_a, dt_s, &mut self.scratch)?;
        }
        if self.coupling_w_per_k > 0.0 {
            let last = self.model.state_len() - 1;
            let mut temps: Vec<f64> = self.probes.iter().map(|p| p[last]).collect();
            exchange_heat(
                &mut temps,
                self.coupling_w_per_k,
                self.model.heat_capacity_j_per_k(),
                dt_s,
            );
            for ((probe, t), (cfg, out)) in self
                .probes
                .iter_mut()
                .zip(temps)
                .zip(self.cfgs.iter().zip(&mut self.probe_outputs))
            {
                probe[last] = t;
                *out = self
                    .model
                    .evaluate(probe, cfg, current_a, &mut self.scratch);
            }
        }
        Ok(())
    }

    /// Outputs of every cell now, carrying `current_a`.
    fn evaluate(&mut self, current_a: f64) -> Vec<Outputs> {
        self.states
            .iter()
            .zip(&self.cfgs)
            .map(|(state, cfg)| {
                self.model
                    .evaluate(state, cfg, current_a, &mut self.scratch)
            })
            .collect()
    }

    /// Which limit (if any) a step at `current_a` breaks in any cell; a fault breaks the
    /// model's domain.
    ///
    /// V and T are checked at the end of the step, where a charging step takes them
    /// highest. The plating overpotential is checked at both ends: it does not simply fall
    /// within a constant-current step. Replayed at 1/100 of a step
    /// (`plating_between_the_governors_samples` in tests/physics.rs), the plating-limited
    /// 1.8C charge from SOC 0.3 at 25 °C has it falling within only 370 of its 1168 1 s
    /// steps; in the second half of its plating phase it rises within each step while the
    /// current is raised from step to step, so each step starts (the higher current just
    /// applied) up to 0.1 mV below where the previous one ended. With the start checked as
    /// well, what is left between samples is 0.3 uV at 1 s steps (2.0 mV at 60 s steps,
    /// where the overpotential turns inside a step).
    fn probe(&mut self, current_a: f64, dt_s: f64, limits: &Limits) -> Option<Bound> {
        if self.try_step(current_a, dt_s).is_err() {
            return Some(Bound::Domain);
        }
        let end = self.probe_outputs.iter().find_map(|o| limits.broken_by(o));
        end.or_else(|| {
            limits.min_plating_overpotential_v?;
            let start = self.evaluate(current_a);
            start
                .iter()
                .any(|o| limits.plating_violation_v(o.plating_overpotential_v) > 0.0)
                .then_some(Bound::Plating)
        })
    }
    /// Largest current in [0, hi] whose step keeps `limits` (see [`Runner::probe`]), by
    /// bisection (every limit is monotone in the current), and what bounds it: `Current`
    /// when `hi` itself is allowed, else the limit broken just above the answer.
    fn largest_current(&mut self, hi: f64, dt_s: f64, limits: &Limits) -> (f64, Bound) {
        let Some(mut bound) = self.probe(hi, dt_s, limits) else {
            return (hi, Bound::Current);
        };
        let (mut lo, mut hi) = (0.0, hi);
        for _ in 0..SEARCH_ITERS {
            let mid = 0.5 * (lo + hi);
            match self.probe(mid, dt_s, limits) {
                None => lo = mid,
                Some(b) => (hi, bound) = (mid, b),
            }
        }
        (lo, bound)
    }

    /// Plays `protocol` with control step `dt_s` until it stops or `max_time_s` passes.
    pub fn run(
        mut self,
        protocol: &Protocol,
        limits: Limits,
        dt_s: f64,
        max_time_s: f64,
        record_states: bool,
    ) -> Trajectory {
        let model = self.model;
        let mut samples = Vec::new();
        let mut bounds = Vec::new();
        let mut states = record_states.then(Vec::new);
        let mut t = 0.0;
        let mut in_cv = false;
        let one_c = model.one_c_a();
        let record = |t: f64,
                      o: Outputs,
                      state: &[f64],
                      samples: &mut Vec<Sample>,
                      states: &mut Option<Vec<Vec<f64>>>| {
            samples.push(Sample { t_s: t, outputs: o });
            if let Some(s) = states {
                let mut phys = vec![0.0; state.len()];
                model.physical_state(state, &mut phys);
                s.push(phys);
            }
        };
        let string = self.cfgs.len() > 1;
        let mut cells = Vec::new();
        let stop = loop {
            let (current, step_dt, bound) = match protocol {
                Protocol::ConstantCurrent => (limits.max_current_a, dt_s, Bound::Current),
                Protocol::ConstantCurrentConstantVoltage => {
                    // CC while the full current keeps V within its limit, then hold V at it.
                    let voltage_only = Limits {
                        t_max_k: f64::INFINITY,
                        min_plating_overpotential_v: None,
                        ..limits
                    };
                    let (i, bound) =
                        self.largest_current(limits.max_current_a, dt_s, &voltage_only);
                    in_cv |= i < limits.max_current_a;
                    if in_cv && i < CV_CUTOFF_C * one_c {
                        break StopReason::CurrentCutoff;
                    }
                    (i, dt_s, bound)
                }
                Protocol::Governor => {
                    let (i, bound) = self.largest_current(limits.max_current_a, dt_s, &limits);
                    (i, dt_s, bound)
                }
                Protocol::Profile(points) => {
                    let Some((current, until)) = profile_segment(points, t) else {
                        break StopReason::ProfileEnd;
                    };
                    (current, (until - t).min(dt_s), Bound::Current)
                }
                Protocol::Discharge { .. } => (-limits.max_current_a, dt_s, Bound::Current),
            };
            if samples.is_empty() {
                let now = self.evaluate(current);
                record(0.0, now[0], &self.states[0], &mut samples, &mut states);
                if string {
                    cells.push(now);
                }
                bounds.push(bound);
            }
            match self.try_step(current, step_dt) {
                Ok(()) => {
                    std::mem::swap(&mut self.states, &mut self.probes);
                    t += step_dt;
                    let now = &self.probe_outputs;
                    record(t, now[0], &self.states[0], &mut samples, &mut states);
                    if string {
                        cells.push(now.clone());
                    }
                    bounds.push(bound);
                    let view = StringView::of(now);
                    if let Protocol::Discharge { cutoff_v } = protocol {
                        let lowest_v = now.iter().map(|o| o.voltage_v).fold(f64::MAX, f64::min);
                        if lowest_v <= *cutoff_v {
                            break StopReason::VoltageCutoff;
                        }
                    }
                    let charging =
                        !matches!(protocol, Protocol::Profile(_) | Protocol::Discharge { .. });
                    if charging && view.soc(self.termination) >= limits.soc_target {
                        break StopReason::SocTarget;
                    }
                    if matches!(protocol, Protocol::ConstantCurrent)
                        && view.max_voltage_v >= limits.v_max
                    {
                        break StopReason::VoltageLimit;
                    }
                    if t >= max_time_s {
                        break StopReason::TimeLimit;
                    }
                }
                Err(f) => break StopReason::Fault(f),
            }
        };
        Trajectory {
            samples,
            cells,
            states,
            bounds,
            stop,
        }
    }
}

impl Trajectory {
    /// Every cell's outputs at each sample: the string's, or the one cell's.
    fn cell_outputs(&self) -> Vec<&[Outputs]> {
        if self.cells.is_empty() {
            self.samples
                .iter()
                .map(|s| std::slice::from_ref(&s.outputs))
                .collect()
        } else {
            self.cells.iter().map(Vec::as_slice).collect()
        }
    }

    /// The string's BMS view at each sample (for one cell, that cell's values).
    pub fn string_views(&self) -> Vec<StringView> {
        self.cell_outputs()
            .into_iter()
            .map(StringView::of)
            .collect()
    }

    /// The spread of the cells at each sample, quantity by quantity: the worst (highest
    /// voltage and temperature, lowest SOC and plating overpotential) and the best (the
    /// other extremes), each with the string's current. Other outputs are the first cell's.
    pub fn spread(&self) -> (Vec<Sample>, Vec<Sample>) {
        let extreme = |cells: &[Outputs], worst: bool| {
            let pick = |f: fn(&Outputs) -> f64, high: bool| {
                let values = cells.iter().map(f);
                if high {
                    values.fold(f64::NEG_INFINITY, f64::max)
                } else {
                    values.fold(f64::INFINITY, f64::min)
                }
            };
            Outputs {
                voltage_v: pick(|o| o.voltage_v, worst),
                temp_k: pick(|o| o.temp_k, worst),
                soc: pick(|o| o.soc, !worst),
                plating_overpotential_v: pick(|o| o.plating_overpotential_v, !worst),
                ..cells[0]
            }
        };
        let sample = |(s, cells): (&Sample, &[Outputs]), worst| Sample {
            t_s: s.t_s,
            outputs: extreme(cells, worst),
        };
        let rows: Vec<_> = self.samples.iter().zip(self.cell_outputs()).collect();
        (
            rows.iter().map(|&r| sample(r, true)).collect(),
            rows.iter().map(|&r| sample(r, false)).collect(),
        )
    }

    /// The one-line summary of a string's charge: its time, and each limit's worst cell
    /// with the largest spread between cells over the run.
    pub fn string_summary(&self) -> String {
        let (worst, best) = self.spread();
        let largest = |f: fn(&Outputs) -> f64| {
            worst
                .iter()
                .zip(&best)
                .map(|(w, b)| (f(&w.outputs) - f(&b.outputs)).abs())
                .fold(0.0, f64::max)
        };
        let views = self.string_views();
        let last = views.last().copied();
        let peak =
            |f: fn(&StringView) -> f64| views.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        format!(
            "stop={} t_s={:.1} ({:.1} min) cells={} min_soc={:.4} mean_soc={:.4} max_voltage_v={:.4} max_temp_k={:.2} min_plating_overpotential_v={:.5} voltage_spread_mv={:.1} temp_spread_k={:.2}",
            self.stop,
            self.final_time_s(),
            self.final_time_s() / 60.0,
            self.cells.first().map_or(1, Vec::len),
            last.map_or(f64::NAN, |v| v.min_soc),
            last.map_or(f64::NAN, |v| v.mean_soc),
            peak(|v| v.max_voltage_v),
            peak(|v| v.max_temp_k),
            -peak(|v| -v.min_plating_overpotential_v),
            1e3 * largest(|o| o.voltage_v),
            largest(|o| o.temp_k),
        )
    }

    /// Final time, s.
    pub fn final_time_s(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.t_s)
    }

    /// Highest terminal voltage over the run, V.
    pub fn max_voltage_v(&self) -> f64 {
        self.samples
            .iter()
            .map(|s| s.outputs.voltage_v)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Highest temperature over the run, K.
    pub fn max_temp_k(&self) -> f64 {
        self.samples
            .iter()
            .map(|s| s.outputs.temp_k)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Lowest plating overpotential over the run, V.
    pub fn min_plating_overpotential_v(&self) -> f64 {
        self.samples
            .iter()
            .map(|s| s.outputs.plating_overpotential_v)
            .fold(f64::INFINITY, f64::min)
    }

    /// Simulated time during which each bound set the current, s (bounds that never did
    /// are left out): each step counts for the bound of the sample that ends it.
    pub fn time_by_bound_s(&self) -> Vec<(Bound, f64)> {
        let mut time = [0.0; Bound::ALL.len()];
        for (pair, bound) in self.samples.windows(2).zip(&self.bounds[1..]) {
            time[*bound as usize] += pair[1].t_s - pair[0].t_s;
        }
        Bound::ALL
            .into_iter()
            .zip(time)
            .filter(|&(_, t)| t > 0.0)
            .collect()
    }

    /// The one-line summary `battery-sim simulate` prints; with a plating limit it adds the
    /// lowest plating overpotential, the largest shortfall below the limit and the time
    /// each bound set the current.
    pub fn summary(&self, limits: &Limits) -> String {
        let last = self.samples.last().map(|s| s.outputs).unwrap_or_default();
        let mut line = format!(
            "stop={} t_s={:.1} ({:.1} min) soc={:.4} max_voltage_v={:.4} max_temp_k={:.2}",
            self.stop,
            self.final_time_s(),
            self.final_time_s() / 60.0,
            last.soc,
            self.max_voltage_v(),
            self.max_temp_k()
        );
        if limits.min_plating_overpotential_v.is_some() {
            let min_eta = self.min_plating_overpotential_v();
            line += &format!(
                " min_plating_overpotential_v={min_eta:.5} max_plating_violation_v={:.5} limit_s={}",
                limits.plating_violation_v(min_eta),
                self.time_by_bound_s()
                    .iter()
                    .map(|(b, t)| format!("{}:{t:.0}", b.name()))
                    .collect::<Vec<_>>()
                    .join(",")
            );
        }
        line
    }
}
