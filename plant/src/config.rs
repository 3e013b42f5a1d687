//! What a pack is made of: its model, initial conditions, limits, rewards and observations.

use super::string::{SeriesStrings, StringObservation, BMS_VIEW_SIZE};
use battery_model::{Ageing, Model};
use std::sync::Arc;

/// Default control step, s (the paper's is about one minute).
pub const DEFAULT_CONTROL_STEP_S: f64 = 60.0;
/// Longest control step a pack may take, s (an hour).
pub const MAX_CONTROL_STEP_S: f64 = 3_600.0;
/// Default SOC target.
pub const DEFAULT_SOC_TARGET: f64 = 0.8;
/// Default voltage limit, V.
pub const DEFAULT_MAX_VOLTAGE_V: f64 = 4.2;
/// Default temperature limit, K (47 °C).
pub const DEFAULT_MAX_TEMP_K: f64 = 320.15;
/// Default largest charging current, as a C-rate.
pub const DEFAULT_MAX_C_RATE: f64 = 1.8;
/// Default ambient temperature, K.
pub const DEFAULT_AMBIENT_K: f64 = 298.15;
/// Default episode length cap, in simulated seconds (converted to steps per pack).
pub const DEFAULT_EPISODE_CAP_S: f64 = 4.0 * 3600.0;
/// Allowed plating-overpotential limits, V. At rest the overpotential is the anode's OCP,
/// about 0.1 V mid-window and at most 0.8 V near empty, so a limit above 0.5 V forbids
/// almost any charge; below -0.5 V lies far past where the SPMeT's plating estimate means
/// anything (a 1.8C charge reaches about -0.02 V).
pub const PLATING_LIMIT_RANGE_V: (f64, f64) = (-0.5, 0.5);
/// Allowed plating reward weights, per V: a penalty (<= 0), at most 1e4 times the paper's
/// voltage weight, so that rewards stay far from overflow and float noise.
pub const PLATING_WEIGHT_RANGE_PER_V: (f64, f64) = (-1e6, 0.0);

/// Allowed weights on the lithium a step takes, per A h: a penalty (<= 0). A minute at 1C
/// takes about 6e-6 A h from the built-in cell at O'Kane 2022's rates, so about -2e4 per
/// A h weighs it like the time penalty; the bound leaves room for finer steps.
pub const LITHIUM_LOSS_WEIGHT_RANGE_PER_AH: (f64, f64) = (-1e9, 0.0);
/// Default rest after each charge and each discharge of the plant's cycle between
/// episodes, s (as `battery-sim cycle`).
pub const DEFAULT_CYCLE_REST_S: f64 = 600.0;
/// Default discharge of that cycle, as a C-rate.
pub const DEFAULT_DISCHARGE_C_RATE: f64 = 1.0;
/// Default lower cut-off voltage: of the discharge between episodes and of the capacity
/// measurement, V (as `battery-sim cycle`).
pub const DEFAULT_CUTOFF_VOLTAGE_V: f64 = 3.0;

/// What a reset does to a cell's age (its side reactions' toll).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum AgeOnReset {
    /// A fresh cell, as made.
    Fresh,
    /// The same cell at the new SOC and temperature: its lost lithium and grown film kept.
    #[default]
    Keep,
    /// The same cell, brought to the next episode's SOC by the plant itself: a rest, a
    /// discharge to that SOC (or the cut-off voltage), a rest; the episode starts from the
    /// temperature that leaves. A training run then lives through the cell's cycles.
    Cycle,
}

/// How a pack treats cells that age: resets, the cycle between episodes, and the capacity
/// measurement. The side reactions themselves are the model's (its `[degradation]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LifeOptions {
    /// What ResetCells and the auto-reset do to a cell's age.
    pub on_reset: AgeOnReset,
    /// Discharge current of the cycle between episodes, A (positive).
    pub discharge_current_a: f64,
    /// Rest after the charge and after the discharge of that cycle, s.
    pub rest_s: f64,
    /// Lower voltage of that discharge and of the capacity measurement, V.
    pub cutoff_voltage_v: f64,
}

impl LifeOptions {
    /// The defaults for a cell whose 1C is `one_c_a`.
    pub fn new(one_c_a: f64) -> Self {
        Self {
            on_reset: AgeOnReset::default(),
            discharge_current_a: DEFAULT_DISCHARGE_C_RATE * one_c_a,
            rest_s: DEFAULT_CYCLE_REST_S,
            cutoff_voltage_v: DEFAULT_CUTOFF_VOLTAGE_V,
        }
    }
}

/// How a cell starts: relaxed at a state of charge or at an open-circuit voltage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// Anode state of charge.
    Soc(f64),
    /// Open-circuit voltage, V.
    OcvV(f64),
}

/// One cell's initial condition; `temp_k = None` means the ambient temperature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellStart {
    /// Where it starts.
    pub start: Start,
    /// Initial temperature, K.
    pub temp_k: Option<f64>,
}

/// Initial conditions for every cell of a pack.
#[derive(Debug, Clone, PartialEq)]
pub enum InitialSpec {
    /// One entry for all cells, or one per cell.
    Fixed(Vec<CellStart>),
    /// Uniform draws per cell and episode.
    Random {
        /// Range of SOC (`Start::Soc`) or OCV (`Start::OcvV`), as (low, high) starts.
        start: (Start, Start),
        /// Range of initial temperature, K; `None` starts each cell at its ambient.
        temp_k: Option<(f64, f64)>,
    },
}

impl Default for InitialSpec {
    /// Every cell at SOC 0.3 and ambient temperature, the paper's case study.
    fn default() -> Self {
        Self::Fixed(vec![CellStart {
            start: Start::Soc(0.3),
            temp_k: None,
        }])
    }
}

/// What an observation vector holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObservationMode {
    /// Every model state as a physical quantity (61 on the default grid).
    Full,
    /// `[soc, temp_k]`.
    Reduced,
    /// `[soc, voltage_v, temp_k]`.
    Outputs,
}

/// Reward terms; see the protocol's `RewardWeights`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardWeights {
    /// Added on every step that ends below the SOC target.
    pub step_reward: f64,
    /// Times the voltage excess over the limit, per V.
    pub voltage_weight_per_v: f64,
    /// Times the temperature excess over the limit, per K.
    pub temp_weight_per_k: f64,
    /// Added on the step a cell faults.
    pub fault_reward: f64,
    /// Times the plating-overpotential shortfall below its limit, per V (only with a limit).
    pub plating_weight_per_v: f64,
    /// Times the cyclable lithium the step took (SEI, plated and dead), per A h (only when
    /// the model has side reactions).
    pub lithium_loss_weight_per_ah: f64,
}

impl Default for RewardWeights {
    /// The paper's weights, and the authors' -20 for a solver failure.
    fn default() -> Self {
        Self {
            step_reward: -0.1,
            voltage_weight_per_v: -100.0,
            temp_weight_per_k: -5.0,
            fault_reward: -20.0,
            plating_weight_per_v: 0.0,
            lithium_loss_weight_per_ah: 0.0,
        }
    }
}

/// Standard deviations of Gaussian noise on observations.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Noise {
    /// On voltage, V.
    pub voltage_std_v: f64,
    /// On temperature, K.
    pub temp_std_k: f64,
    /// On SOC.
    pub soc_std: f64,
}

/// Random spread of ageing between the cells of a pack.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Variation {
    /// Relative half-width on the diffusivity scale.
    pub diffusivity_scale_spread: f64,
    /// Relative half-width on the heat-generation factor.
    pub heat_generation_spread: f64,
    /// Absolute half-width on both film resistances, Ohm m^2.
    pub film_resistance_spread_ohm_m2: f64,
}

/// Everything that defines a pack.
#[derive(Debug, Clone)]
pub struct PackConfig {
    /// Number of cells.
    pub num_cells: usize,
    /// Name of the parameter set (or `custom` for TOML text).
    pub parameter_set: String,
    /// The model all cells share.
    pub model: Arc<Model>,
    /// Initial conditions.
    pub initial: InitialSpec,
    /// Ageing: empty (fresh), one for all, or one per cell.
    pub ageing: Vec<Ageing>,
    /// Random spread on top of `ageing`.
    pub variation: Variation,
    /// Ambient temperature, K (every cell's, unless `ambient_temp_k_range` is set).
    pub ambient_temp_k: f64,
    /// Range each cell's ambient temperature is drawn from at every reset, K.
    pub ambient_temp_k_range: Option<(f64, f64)>,
    /// Control step, s.
    pub control_step_s: f64,
    /// Smallest allowed charging current, A.
    pub min_current_a: f64,
    /// Largest allowed charging current, A.
    pub max_current_a: f64,
    /// Voltage limit, V.
    pub max_voltage_v: f64,
    /// Temperature limit, K.
    pub max_temp_k: f64,
    /// Lower limit on the plating overpotential, V; `None`: not enforced.
    pub min_plating_overpotential_v: Option<f64>,
    /// Whether the pack cuts each step's charging current to what keeps its cells within
    /// the limits, as a BMS's current limit does ([`crate::pack`]'s `limit` module).
    pub bms_current_limit: bool,
    /// Whether a unit's step that would carry it past the SOC target carries just the
    /// current that lands it there, as a charger that stops on the target does
    /// ([`crate::pack`]'s `land` module).
    pub land_on_soc_target: bool,
    /// SOC at which an episode terminates.
    pub soc_target: f64,
    /// Steps after which an episode is truncated.
    pub max_steps: u32,
    /// Reward weights.
    pub reward: RewardWeights,
    /// Observation mode.
    pub observation: ObservationMode,
    /// Whether each observation ends with the cell's ambient temperature, K.
    pub observe_ambient: bool,
    /// Whether each observation ends (after any ambient) with the unit's capacity, A h: a
    /// cell's, or a string's lowest cell's. Only for cells that age.
    pub observe_capacity: bool,
    /// Observation noise.
    pub noise: Noise,
    /// Whether finished cells start a new episode within the same step.
    pub auto_reset: bool,
    /// Seed of the pack's random draws.
    pub seed: u64,
    /// Per-cell random streams: `Some(k)` makes the pack's cell `i` the global cell `k + i`,
    /// and each unit draw from streams of its own keyed by the seed and the global index of
    /// its first cell, so that packs splitting a range of cells draw what one pack of them
    /// draws. `None`: one stream for the whole pack (draws depend on the pack's size).
    pub first_cell_index: Option<u64>,
    /// Series strings, one current per string; `None`: independent cells.
    pub strings: Option<SeriesStrings>,
    /// Resets, the cycle between episodes and the capacity measurement of cells that age.
    pub life: LifeOptions,
}

impl PackConfig {
    /// The paper's setting for `num_cells` cells of `model`: every default filled in.
    pub fn new(model: Arc<Model>, parameter_set: &str, num_cells: usize) -> Self {
        let one_c = model.one_c_a();
        Self {
            num_cells,
            parameter_set: parameter_set.to_string(),
            model,
            initial: InitialSpec::default(),
            ageing: Vec::new(),
            variation: Variation::default(),
            ambient_temp_k: DEFAULT_AMBIENT_K,
            ambient_temp_k_range: None,
            control_step_s: DEFAULT_CONTROL_STEP_S,
            min_current_a: 0.0,
            max_current_a: DEFAULT_MAX_C_RATE * one_c,
            max_voltage_v: DEFAULT_MAX_VOLTAGE_V,
            max_temp_k: DEFAULT_MAX_TEMP_K,
            min_plating_overpotential_v: None,
            bms_current_limit: false,
            land_on_soc_target: false,
            soc_target: DEFAULT_SOC_TARGET,
            max_steps: (DEFAULT_EPISODE_CAP_S / DEFAULT_CONTROL_STEP_S).ceil() as u32,
            reward: RewardWeights::default(),
            observation: ObservationMode::Reduced,
            observe_ambient: false,
            observe_capacity: false,
            noise: Noise::default(),
            auto_reset: false,
            seed: 0,
            first_cell_index: None,
            strings: None,
            life: LifeOptions::new(one_c),
        }
    }

    /// Cells per unit (what one current drives): the string length, or 1.
    pub fn cells_per_unit(&self) -> usize {
        self.strings.map_or(1, |s| s.cells_per_string)
    }

    /// Number of units: strings, or cells.
    pub fn num_units(&self) -> usize {
        self.num_cells / self.cells_per_unit()
    }

    /// Length of one cell's own observation in the pack's mode (without the ambient).
    pub fn cell_observation_size(&self) -> usize {
        match self.observation {
            ObservationMode::Full => self.model.state_len(),
            ObservationMode::Reduced => 2,
            ObservationMode::Outputs => 3,
        }
    }

    /// Length of one unit's (cell's or string's) observation vector.
    pub fn observation_size(&self) -> usize {
        let unit = match self.strings {
            None => self.cell_observation_size(),
            Some(s) => match s.observation {
                StringObservation::Bms => BMS_VIEW_SIZE,
                StringObservation::EveryCell => s.cells_per_string * self.cell_observation_size(),
            },
        };
        unit + usize::from(self.observe_ambient) + usize::from(self.observe_capacity)
    }

    /// Checks every setting, naming the first that is out of range.
    pub fn validate(&self) -> Result<(), String> {
        self.validate_size_and_finiteness()?;
        self.validate_ambient_and_plating()?;
        self.validate_limits()?;
        self.validate_life()?;
        self.validate_cells()?;
        validate_initial(&self.initial, self.num_cells, self.num_units())
    }

    /// The cell count, the topology, and that every number is finite.
    fn validate_size_and_finiteness(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} is not finite"))
            }
        };
        validate_num_cells(self.num_cells)?;
        if let Some(strings) = &self.strings {
            strings.validate(self.num_cells)?;
        }
        for (name, v) in [
            ("ambient_temp_k", self.ambient_temp_k),
            ("control_step_s", self.control_step_s),
            ("current_limits.min_current_a", self.min_current_a),
            ("current_limits.max_current_a", self.max_current_a),
            ("constraints.max_voltage_v", self.max_voltage_v),
            ("constraints.max_temp_k", self.max_temp_k),
            ("soc_target", self.soc_target),
            ("reward.step_reward", self.reward.step_reward),
            (
                "reward.voltage_weight_per_v",
                self.reward.voltage_weight_per_v,
            ),
            ("reward.temp_weight_per_k", self.reward.temp_weight_per_k),
            ("reward.fault_reward", self.reward.fault_reward),
        ] {
            finite(name, v)?;
        }
        Ok(())
    }

    /// The ambient (fixed or its range), the plating limit and its reward weight.
    fn validate_ambient_and_plating(&self) -> Result<(), String> {
        let (lo_t, hi_t) = battery_model::TEMP_RANGE_K;
        if !(lo_t..=hi_t).contains(&self.ambient_temp_k) {
            return Err(format!(
                "ambient_temp_k must lie in [{lo_t}, {hi_t}] K, got {}",
                self.ambient_temp_k
            ));
        }
        if let Some((lo, hi)) = self.ambient_temp_k_range {
            if !(temp_in_range(lo) && temp_in_range(hi) && lo <= hi) {
                return Err(format!(
                    "ambient_temp_k_range must satisfy {lo_t} <= min <= max <= {hi_t} K, got [{lo}, {hi}]"
                ));
            }
        }
        if let Some(limit) = self.min_plating_overpotential_v {
            let (lo, hi) = PLATING_LIMIT_RANGE_V;
            if !(limit.is_finite() && (lo..=hi).contains(&limit)) {
                return Err(format!(
                    "constraints.min_plating_overpotential_v must lie in [{lo}, {hi}] V, got {limit}"
                ));
            }
        }
        let weight = self.reward.plating_weight_per_v;
        let (lo_w, hi_w) = PLATING_WEIGHT_RANGE_PER_V;
        if !(weight.is_finite() && (lo_w..=hi_w).contains(&weight)) {
            return Err(format!(
                "reward.plating_weight_per_v must lie in [{lo_w:e}, {hi_w}] per V (a penalty is negative), got {weight}"
            ));
        }
        Ok(())
    }

    /// The control step, the current limits, the SOC target and the step cap.
    fn validate_limits(&self) -> Result<(), String> {
        if self.control_step_s <= 0.0 {
            return Err(format!(
                "control_step_s must be > 0, got {}",
                self.control_step_s
            ));
        }
        let limit = 20.0 * self.model.one_c_a();
        if self.min_current_a > self.max_current_a
            || self.min_current_a < -limit
            || self.max_current_a > limit
        {
            return Err(format!(
                "current_limits must satisfy -20C <= min <= max <= 20C ({limit:.1} A), got [{}, {}] A",
                self.min_current_a, self.max_current_a
            ));
        }
        if !(0.0..=1.0).contains(&self.soc_target) {
            return Err(format!(
                "soc_target must lie in [0, 1], got {}",
                self.soc_target
            ));
        }
        if self.max_steps == 0 {
            return Err("max_steps must be at least 1".into());
        }
        Ok(())
    }

    /// The lithium-loss weight and the options of cells that age.
    fn validate_life(&self) -> Result<(), String> {
        if self.observe_capacity && !self.model.params().degradation.is_on() {
            return Err(
                "observe_capacity needs cells that age: turn on a side reaction (degradation)"
                    .into(),
            );
        }
        let w = self.reward.lithium_loss_weight_per_ah;
        let (lo, hi) = LITHIUM_LOSS_WEIGHT_RANGE_PER_AH;
        if !(w.is_finite() && (lo..=hi).contains(&w)) {
            return Err(format!(
                "reward.lithium_loss_weight_per_ah must lie in [{lo:e}, {hi}] per A h (a penalty is negative), got {w}"
            ));
        }
        let l = &self.life;
        let limit = 20.0 * self.model.one_c_a();
        if !(l.discharge_current_a.is_finite()
            && l.discharge_current_a > 0.0
            && l.discharge_current_a <= limit)
        {
            return Err(format!(
                "degradation.discharge_c_rate must lie in (0, 20], got {}",
                l.discharge_current_a / self.model.one_c_a()
            ));
        }
        if !(l.rest_s.is_finite() && (0.0..=86_400.0).contains(&l.rest_s)) {
            return Err(format!(
                "degradation.rest_s must lie in [0, 86400] s, got {}",
                l.rest_s
            ));
        }
        if !(l.cutoff_voltage_v.is_finite()
            && l.cutoff_voltage_v > 0.0
            && l.cutoff_voltage_v < self.max_voltage_v)
        {
            return Err(format!(
                "degradation.cutoff_voltage_v must lie in (0, constraints.max_voltage_v = {}) V, got {}",
                self.max_voltage_v, l.cutoff_voltage_v
            ));
        }
        Ok(())
    }

    /// The cells' ageing, their spread and the observation noise.
    fn validate_cells(&self) -> Result<(), String> {
        if !(self.ageing.is_empty()
            || self.ageing.len() == 1
            || self.ageing.len() == self.num_cells)
        {
            return Err(format!(
                "ageing has {} entries; give none, one, or one per cell ({})",
                self.ageing.len(),
                self.num_cells
            ));
        }
        for (i, a) in self.ageing.iter().enumerate() {
            a.validate().map_err(|e| format!("ageing[{i}]: {e}"))?;
        }
        let v = &self.variation;
        for (name, x) in [
            (
                "variation.diffusivity_scale_spread",
                v.diffusivity_scale_spread,
            ),
            ("variation.heat_generation_spread", v.heat_generation_spread),
        ] {
            if !(x.is_finite() && (0.0..1.0).contains(&x)) {
                return Err(format!("{name} must lie in [0, 1), got {x}"));
            }
        }
        if !(v.film_resistance_spread_ohm_m2.is_finite() && v.film_resistance_spread_ohm_m2 >= 0.0)
        {
            return Err(format!(
                "variation.film_resistance_spread_ohm_m2 must be >= 0, got {}",
                v.film_resistance_spread_ohm_m2
            ));
        }
        let n = &self.noise;
        for (name, x) in [
            ("noise.voltage_std_v", n.voltage_std_v),
            ("noise.temp_std_k", n.temp_std_k),
            ("noise.soc_std", n.soc_std),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                return Err(format!("{name} must be a finite number >= 0, got {x}"));
            }
        }
        Ok(())
    }
}

/// Checks a pack's cell count: a pack has at least one cell.
pub fn validate_num_cells(num_cells: usize) -> Result<(), String> {
    if num_cells == 0 {
        return Err("num_cells must be at least 1".into());
    }
    Ok(())
}

/// How far `plating_overpotential_v` lies below `min_plating_overpotential_v`, V: 0 when
/// it does not, or when there is no limit.
pub fn plating_violation_v(
    min_plating_overpotential_v: Option<f64>,
    plating_overpotential_v: f64,
) -> f64 {
    min_plating_overpotential_v.map_or(0.0, |limit| (limit - plating_overpotential_v).max(0.0))
}

/// Whether end-of-step outputs `o` keep the voltage and temperature limits and, when one is
/// set, the plating limit: what the cycler's governor and the BMS's current limit hold.
pub fn keeps_limits(
    o: &battery_model::Outputs,
    max_voltage_v: f64,
    max_temp_k: f64,
    min_plating_overpotential_v: Option<f64>,
) -> bool {
    limit_margin(o, max_voltage_v, max_temp_k, min_plating_overpotential_v) >= 0.0
}

/// How far inside its nearest limit end-of-step outputs `o` are, V or K (negative: over
/// it by that much): the smallest of V_max - V, T_max - T and, with a plating limit, the
/// overpotential less the limit. NaN when an output is.
pub fn limit_margin(
    o: &battery_model::Outputs,
    max_voltage_v: f64,
    max_temp_k: f64,
    min_plating_overpotential_v: Option<f64>,
) -> f64 {
    let plating =
        min_plating_overpotential_v.map_or(f64::INFINITY, |m| o.plating_overpotential_v - m);
    let margins = [max_voltage_v - o.voltage_v, max_temp_k - o.temp_k, plating];
    match margins.iter().any(|m| m.is_nan()) {
        true => f64::NAN,
        false => margins.into_iter().fold(f64::INFINITY, f64::min),
    }
}

/// Whether `t` is a finite temperature the model accepts, K.
fn temp_in_range(t: f64) -> bool {
    let (lo, hi) = battery_model::TEMP_RANGE_K;
    t.is_finite() && (lo..=hi).contains(&t)
}

/// Checks initial conditions for a pack of `num_cells` in `num_units` units (strings, or
/// the cells themselves): fixed starts are one for all, one per cell, or one per string.
pub fn validate_initial(
    spec: &InitialSpec,
    num_cells: usize,
    num_units: usize,
) -> Result<(), String> {
    match spec {
        InitialSpec::Fixed(cells) => {
            let n = cells.len();
            if !(n == 1 || n == num_cells || n == num_units) {
                let strings = if num_units < num_cells {
                    format!(", or one per string ({num_units})")
                } else {
                    String::new()
                };
                return Err(format!(
                    "initial.fixed has {n} cells; give one, or one per cell ({num_cells}){strings}"
                ));
            }
            for (i, c) in cells.iter().enumerate() {
                match c.start {
                    Start::Soc(s) if !(s.is_finite() && (0.0..=1.0).contains(&s)) => {
                        return Err(format!(
                            "initial.fixed.cells[{i}].soc must lie in [0, 1], got {s}"
                        ))
                    }
                    Start::OcvV(v) if !v.is_finite() => {
                        return Err(format!("initial.fixed.cells[{i}].ocv_v is not finite"))
                    }
                    _ => {}
                }
                if let Some(t) = c.temp_k {
                    if !temp_in_range(t) {
                        return Err(format!(
                            "initial.fixed.cells[{i}].temp_k {t} is out of range"
                        ));
                    }
                }
            }
        }
        InitialSpec::Random { start, temp_k } => {
            let (lo, hi) = match start {
                (Start::Soc(a), Start::Soc(b)) => {
                    if !(0.0..=1.0).contains(a) || !(0.0..=1.0).contains(b) {
                        return Err(format!(
                            "initial.random.soc must lie within [0, 1], got [{a}, {b}]"
                        ));
                    }
                    (*a, *b)
                }
                (Start::OcvV(a), Start::OcvV(b)) => (*a, *b),
                _ => return Err("initial.random needs a soc or an ocv_v range".into()),
            };
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(format!(
                    "initial.random start range [{lo}, {hi}] is empty or not finite"
                ));
            }
            if let Some((lo_t, hi_t)) = *temp_k {
                if !(temp_in_range(lo_t) && temp_in_range(hi_t) && lo_t <= hi_t) {
                    return Err(format!(
                        "initial.random.temp_k range [{lo_t}, {hi_t}] K is invalid"
                    ));
                }
            }
        }
    }
    Ok(())
}
