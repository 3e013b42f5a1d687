//! battery-sim: an SPMeT lithium-ion cell model, batched for many cells, with offline
//! simulation protocols and the `battery.v1` gRPC plant server.

pub mod credentials;
pub mod model;
pub mod plant;
pub mod quote;
pub mod service;
pub mod simulate;
pub mod transport;
