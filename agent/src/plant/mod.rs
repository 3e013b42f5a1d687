//! The plant side of the agent: a pack on a plant server as an environment, the requests
//! that create a run's packs, and the training and evaluation packs over one or more
//! servers, created again when a server goes away.

pub mod env;
pub mod layout;
pub mod reconnect;
pub mod requests;
