//! A training run: the loop, its evaluations, the policy it selects, its resume
//! checkpoints, and the records and progress it writes.

pub mod checkpoint;
pub mod evaluation;
pub mod files;
pub mod progress;
pub mod records;
pub mod selection;
pub mod source;
pub mod tensorboard;
pub mod train;
