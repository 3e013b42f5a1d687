//! Offline simulation: charging protocols on one cell, trajectories as CSV and plots.

pub mod csv_io;
pub mod plot;
pub mod protocols;

pub use protocols::{Bound, Limits, Protocol, Runner, Sample, StopReason, Trajectory};
