//! What a pack answers: measurements, a step's result, and why a request was refused.

/// True measurements of some cells, one entry per cell listed (in a series pack, every
/// cell of each string listed).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Measurements {
    /// Terminal voltage, V.
    pub voltage_v: Vec<f64>,
    /// Temperature, K.
    pub temp_k: Vec<f64>,
    /// State of charge.
    pub soc: Vec<f64>,
    /// Applied current, A (charging positive).
    pub current_a: Vec<f64>,
    /// Lithium-plating overpotential, V.
    pub plating_overpotential_v: Vec<f64>,
    /// max(0, limit - plating overpotential), V; 0 without a plating limit.
    pub plating_violation_v: Vec<f64>,
    /// The cell's ambient temperature in this episode, K.
    pub ambient_temp_k: Vec<f64>,
    /// max(0, V - V_max), V.
    pub voltage_violation_v: Vec<f64>,
    /// max(0, T - T_max), K.
    pub temp_violation_k: Vec<f64>,
    /// Time since the episode began, s.
    pub episode_time_s: Vec<f64>,
    /// Time the episode's charge has taken, s: `episode_time_s`, less what steps cut to
    /// land on the SOC target left of theirs (see [`crate::config::PackConfig`]'s
    /// `land_on_soc_target`).
    pub charge_time_s: Vec<f64>,
    /// Steps since the episode began.
    pub episode_steps: Vec<u32>,
    /// Terminal voltage of each string listed, V (series packs only; empty otherwise).
    pub string_voltage_v: Vec<f64>,
    /// The cells' age, when the model has side reactions (empty otherwise): capacity
    /// between the cut-off and the voltage limit at a vanishing current, A h.
    pub capacity_ah: Vec<f64>,
    /// Cyclable lithium the last step took, A h (0 after a reset).
    pub lithium_lost_step_ah: Vec<f64>,
    /// Cyclable lithium lost since the cell was made, A h: SEI + plated + dead.
    pub lithium_lost_ah: Vec<f64>,
    /// Lithium bound in SEI grown since the cell was made, A h.
    pub sei_lithium_ah: Vec<f64>,
    /// Plated lithium that can still strip back, A h.
    pub plated_lithium_ah: Vec<f64>,
    /// Dead lithium, A h.
    pub dead_lithium_ah: Vec<f64>,
    /// The anode film's resistance, set plus SEI growth, Ohm m^2.
    pub film_resistance_ohm_m2: Vec<f64>,
}

impl Measurements {
    /// Empty, with room for `cells` cells and `strings` string voltages (the age columns
    /// grow when they are filled).
    pub(super) fn with_capacity(cells: usize, strings: usize) -> Self {
        let column = || Vec::with_capacity(cells);
        Self {
            voltage_v: column(),
            temp_k: column(),
            soc: column(),
            current_a: column(),
            plating_overpotential_v: column(),
            plating_violation_v: column(),
            ambient_temp_k: column(),
            voltage_violation_v: column(),
            temp_violation_k: column(),
            episode_time_s: column(),
            charge_time_s: column(),
            episode_steps: Vec::with_capacity(cells),
            string_voltage_v: Vec::with_capacity(strings),
            ..Self::default()
        }
    }
}

/// What one step of a pack returns.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepResult {
    /// Steps the pack has taken so far.
    pub step: u64,
    /// Observations after the step (after any auto-reset), row-major.
    pub observations: Vec<f64>,
    /// Reward of each unit (cell, or string).
    pub rewards: Vec<f64>,
    /// SOC target reached, or faulted.
    pub terminated: Vec<bool>,
    /// Step cap reached first.
    pub truncated: Vec<bool>,
    /// Whether each unit is faulted (a string when any of its cells is).
    pub faulted: Vec<bool>,
    /// Cells that faulted in this step, with the reason.
    pub faults: Vec<(usize, String)>,
    /// Measurements of the step just taken.
    pub measurements: Measurements,
    /// Units that were reset after finishing (auto-reset).
    pub reset_cells: Vec<usize>,
    /// Their final observations, row-major.
    pub final_observations: Vec<f64>,
}

/// Why a request to a pack was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidRequest(pub String);
