//! battery-sim: the `battery.v1` gRPC plant server over the SPMeT model and the plant
//! (service, registry, limits, auth, metrics, listener); the binary adds the CLI.

pub mod listener;
pub mod service;
