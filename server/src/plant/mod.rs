//! The plant: packs of cells run as reinforcement-learning episodes (no network here).

pub mod config;
pub mod pack;
pub mod string;

pub use config::{
    CellStart, InitialSpec, Noise, ObservationMode, PackConfig, RewardWeights, Start, Variation,
};
pub use pack::{InvalidRequest, Measurements, Pack, StepResult};
pub use string::{SeriesStrings, StringObservation, StringTermination, StringView};
