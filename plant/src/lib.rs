//! The plant: packs of SPMeT cells run as reinforcement-learning episodes (configuration,
//! rewards, observations, random draws, series strings), the offline charging protocols,
//! and the conversion from `battery.v1` messages to plant types. No network here.

pub mod config;
pub mod convert;
pub mod cycle;
pub mod pack;
pub mod reward;
pub mod simulate;
pub mod string;

pub use config::{
    AgeOnReset, CellStart, InitialSpec, LifeOptions, Noise, ObservationMode, PackConfig,
    RewardWeights, Start, Variation,
};
pub use pack::{InvalidRequest, Measurements, Pack, StepResult};
pub use string::{SeriesStrings, StringObservation, StringTermination, StringView};
