//! Every setting of a training run in one place, with its default; loadable from TOML and
//! recorded in the run directory.

use crate::ddpg::learner::LearnerConfig;
use crate::ddpg::noise::NoiseConfig;
use crate::env::ObsMode;
use serde::{Deserialize, Serialize};

/// The cell the agent charges: fresh, or the `aged` preset of the ageing study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum CellPreset {
    /// The nominal nmc-pouch cell.
    Fresh,
    /// Film resistance and heat generation raised (see [`aged_cell`]).
    Aged,
}

/// The `aged` preset: film resistance 0.02 Ohm m^2 on each electrode and heat generation
/// x2.5. `R_f / (a L A)` is 0.38 mOhm for the anode (a L A = 53.1 m^2) and 0.78 mOhm for
/// the cathode (25.6 m^2): +129 mV at 1.8C. The paper's 1e-4 Ohm m^2 changes this model's
/// voltage by 0.6 mV at 1.8C, too little to make a fresh policy break a constraint.
pub fn aged_cell() -> battery_proto::v1::Ageing {
    battery_proto::v1::Ageing {
        film_resistance_n_ohm_m2: 0.02,
        film_resistance_p_ohm_m2: 0.02,
        heat_generation_factor: Some(2.5),
        ..Default::default()
    }
}

/// A training run's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Observation mode.
    pub obs: ObsMode,
    /// Training episodes (completed cell episodes, summed over the pack).
    pub episodes: usize,
    /// Cells stepped in lock-step, each its own episode.
    pub cells: u32,
    /// Seed of everything random: networks, noise, replay sampling, initial conditions.
    pub seed: u64,
    /// Control step, s.
    pub control_step_s: f64,
    /// Cell preset.
    pub cell: CellPreset,
    /// Network and optimiser settings.
    pub learner: LearnerConfig,
    /// Exploration noise.
    pub noise: NoiseConfig,
    /// Replay memory size, transitions.
    pub replay_capacity: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Gradient updates per transition collected.
    pub updates_per_transition: usize,
    /// Evaluate without noise after every this many training episodes.
    pub eval_every: usize,
    /// Random initial conditions in the fixed evaluation set, besides the validation one.
    pub eval_random_cells: usize,
    /// Validation start: open-circuit voltage, V.
    pub validation_ocv_v: f64,
    /// Validation start: temperature, K (27 °C).
    pub validation_temp_k: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            obs: ObsMode::Reduced,
            episodes: 3000,
            cells: 16,
            seed: 0,
            control_step_s: 60.0,
            cell: CellPreset::Fresh,
            learner: LearnerConfig::default(),
            noise: NoiseConfig::default(),
            replay_capacity: 100_000,
            batch_size: 64,
            updates_per_transition: 1,
            eval_every: 10,
            eval_random_cells: 4,
            validation_ocv_v: 3.6,
            validation_temp_k: 300.15,
        }
    }
}
