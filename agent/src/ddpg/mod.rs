//! DDPG as small separate pieces: networks, replay memory, exploration noise, learner.

pub mod learner;
pub mod networks;
pub mod noise;
pub mod replay;
