//! DDPG as small separate pieces: networks, replay memory, exploration noise, optimiser,
//! learner.

pub mod files;
pub mod learner;
pub mod networks;
pub mod noise;
pub mod optim;
pub mod replay;
