//! PPO for one agent, as the learner runs it for every agent (MAPPO): GAE, the clipped losses
//! with their gradients, and the minibatch update loop.

pub mod gae;
pub mod loss;
pub mod update;

/// Largest forward pass of the critic outside the minibatch steps (values for GAE, explained
/// variance), in rows: every agent has buffers of its own, and at a whole iteration's rows
/// (4,096) they made the lava-4 learner ~18 MiB larger.
pub const FORWARD_CHUNK_ROWS: usize = 1024;
