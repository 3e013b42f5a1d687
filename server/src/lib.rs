//! battery-sim: an SPMeT lithium-ion cell model, batched for many cells, with offline
//! simulation protocols and (in later modules) a gRPC plant server.

pub mod model;
pub mod simulate;
