//! The SPMeT cell model: parameters, correlations, discretisation and the batched stepper.
//!
//! Sign convention: every public API takes and reports currents **positive when charging**
//! (`charge_current_a`, `Outputs::current_a`). The equations of `shared/reference/spmet.md`
//! use the opposite, electrochemists' convention; [`spmet`] converts once, at its edge.

pub mod ageing;
pub mod batch;
pub mod bpx;
pub mod cancel;
pub mod constants;
pub mod correlations;
pub mod coupling;
pub mod degradation;
pub mod electrolyte;
mod exp_table;
pub mod forms;
pub mod isa;
pub mod lanes;
pub mod outputs;
pub mod params;
pub mod particle;
pub mod quote;
pub mod spmet;

pub use ageing::{Ageing, CellConfig};
pub use batch::{Batch, Stepper};
pub use cancel::{Cancel, CancelOnDrop};
pub use isa::VectorIsa;
pub use lanes::{Lanes, Real, LANE_COUNT};
pub use outputs::{Fault, Outputs};
pub use params::{ParameterSet, ReferenceCodeDefects};
pub use spmet::{Grid, LaneOutcome, LaneStep, Model, Scratch, DEFAULT_MAX_SUBSTEP_S, TEMP_RANGE_K};
