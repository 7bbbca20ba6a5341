//! PPO for one agent, as the learner runs it for every agent (MAPPO): GAE, the clipped losses
//! with their gradients, and the minibatch update loop.

pub mod gae;
pub mod loss;
pub mod update;
