//! Offline simulation: charging protocols on one cell or string; trajectories as CSV and
//! plots with the `io` feature.

#[cfg(feature = "io")]
pub mod csv_io;
#[cfg(feature = "io")]
pub mod cycle_plot;
#[cfg(feature = "io")]
pub mod plot;
pub mod protocols;

pub use protocols::{Bound, Limits, Protocol, Runner, Sample, StopReason, Trajectory};
