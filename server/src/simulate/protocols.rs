//! Charging protocols played against one cell: CC, CC-CV, the model-based governor, a profile.

use crate::model::{CellConfig, Fault, Model, Outputs, Scratch};

/// Limits a charge must respect and the SOC at which it is done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest charging current, A.
    pub max_current_a: f64,
    /// Terminal-voltage limit, V.
    pub v_max: f64,
    /// Temperature limit, K.
    pub t_max_k: f64,
    /// SOC at which the charge is complete.
    pub soc_target: f64,
}

/// How the charging current is chosen each control step.
#[derive(Debug, Clone, PartialEq)]
pub enum Protocol {
    /// Constant current until the voltage limit or the SOC target.
    ConstantCurrent,
    /// Constant current, then the voltage held at its limit until the SOC target.
    ConstantCurrentConstantVoltage,
    /// Largest current in [0, max] keeping V and T within limits at the end of each step.
    Governor,
    /// A piecewise-constant current profile: `(start time s, charging current A)`.
    Profile(Vec<(f64, f64)>),
}

/// Why a simulation ended.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// The SOC target was reached.
    SocTarget,
    /// The voltage limit was reached (CC only).
    VoltageLimit,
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
    /// Samples, the first at t = 0 with the first step's current applied.
    pub samples: Vec<Sample>,
    /// Physical state vectors at each sample, when requested.
    pub states: Option<Vec<Vec<f64>>>,
    /// Why it ended.
    pub stop: StopReason,
}

/// The CV phase ends when its current falls below this fraction of 1C (C/20).
pub const CV_CUTOFF_C: f64 = 0.05;

/// Bisection iterations for the current search: 2^-40 of the range, far below any sensor.
const SEARCH_ITERS: usize = 40;

/// A cell being driven by a protocol.
pub struct Runner<'a> {
    model: &'a Model,
    cfg: CellConfig,
    state: Vec<f64>,
    scratch: Scratch,
    probe: Vec<f64>,
}

impl<'a> Runner<'a> {
    /// A relaxed cell at `soc0` and `t0_k`.
    pub fn new(model: &'a Model, cfg: CellConfig, soc0: f64, t0_k: f64) -> Result<Self, String> {
        let state = model.initial_state(soc0, t0_k, &cfg)?;
        Ok(Self {
            model,
            cfg,
            probe: state.clone(),
            state,
            scratch: model.scratch(),
        })
    }

    /// End-of-step outputs if `current_a` were applied for `dt_s`, without committing.
    fn try_step(&mut self, current_a: f64, dt_s: f64) -> Result<Outputs, Fault> {
        self.probe.copy_from_slice(&self.state);
        self.model.step(
            &mut self.probe,
            &self.cfg,
            current_a,
            dt_s,
            &mut self.scratch,
        )
    }

    /// Largest current in [lo, hi] whose end-of-step outputs satisfy `ok` (monotone in I).
    fn largest_current(
        &mut self,
        lo: f64,
        hi: f64,
        dt_s: f64,
        ok: impl Fn(&Outputs) -> bool,
    ) -> f64 {
        if self.try_step(hi, dt_s).is_ok_and(|o| ok(&o)) {
            return hi;
        }
        let (mut lo, mut hi) = (lo, hi);
        for _ in 0..SEARCH_ITERS {
            let mid = 0.5 * (lo + hi);
            if self.try_step(mid, dt_s).is_ok_and(|o| ok(&o)) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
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
        let stop = loop {
            let (current, step_dt) = match protocol {
                Protocol::ConstantCurrent => (limits.max_current_a, dt_s),
                Protocol::ConstantCurrentConstantVoltage => {
                    // CC while the full current keeps V within its limit, then hold V at it.
                    let v_max = limits.v_max;
                    let i = self
                        .largest_current(0.0, limits.max_current_a, dt_s, |o| o.voltage_v <= v_max);
                    in_cv |= i < limits.max_current_a;
                    if in_cv && i < CV_CUTOFF_C * one_c {
                        break StopReason::CurrentCutoff;
                    }
                    (i, dt_s)
                }
                Protocol::Governor => {
                    let (v_max, t_max) = (limits.v_max, limits.t_max_k);
                    let i = self.largest_current(0.0, limits.max_current_a, dt_s, |o| {
                        o.voltage_v <= v_max && o.temp_k <= t_max
                    });
                    (i, dt_s)
                }
                Protocol::Profile(points) => {
                    let k = points.partition_point(|p| p.0 <= t + 1e-9);
                    if k == 0 || k >= points.len() {
                        break StopReason::ProfileEnd;
                    }
                    let until = points[k].0;
                    (points[k - 1].1, (until - t).min(dt_s))
                }
            };
            if samples.is_empty() {
                let o = model.evaluate(&self.state, &self.cfg, current, &mut self.scratch);
                record(0.0, o, &self.state, &mut samples, &mut states);
            }
            match model.step(
                &mut self.state,
                &self.cfg,
                current,
                step_dt,
                &mut self.scratch,
            ) {
                Ok(o) => {
                    t += step_dt;
                    record(t, o, &self.state, &mut samples, &mut states);
                    let is_profile = matches!(protocol, Protocol::Profile(_));
                    if !is_profile && o.soc >= limits.soc_target {
                        break StopReason::SocTarget;
                    }
                    if matches!(protocol, Protocol::ConstantCurrent) && o.voltage_v >= limits.v_max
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
            states,
            stop,
        }
    }
}

impl Trajectory {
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

    /// The one-line summary `battery-sim simulate` prints.
    pub fn summary(&self) -> String {
        let last = self.samples.last().map(|s| s.outputs).unwrap_or_default();
        format!(
            "stop={} t_s={:.1} ({:.1} min) soc={:.4} max_voltage_v={:.4} max_temp_k={:.2}",
            self.stop,
            self.final_time_s(),
            self.final_time_s() / 60.0,
            last.soc,
            self.max_voltage_v(),
            self.max_temp_k()
        )
    }
}
