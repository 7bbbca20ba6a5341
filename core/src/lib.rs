//! The PegMARL domain: what the actors, the learner and the discriminator service have in common,
//! one module per concept. It builds on the leaf `pegmarl-nn` (networks) and links no transport or
//! image library; `pegmarl-transport` and `pegmarl-viz` build on it.
//!
//! - [`env`](mod@env): the paper's environments (lava, door, coopnav-wall and every personalized MDP),
//!   batched and seeded, with BFS experts and scripted oracle plans;
//! - [`policy`]: the agents' policies as actors run them and the broadcast weight layout;
//! - [`rollout`]: on-policy rollout collection into time-major buffers;
//! - [`checkpoint`]: versioned, checksummed checkpoint files written atomically;
//! - [`atomic_file`]: whole-file writes that concurrent readers never see half-done;
//! - [`config`]: TOML configuration with documented defaults, checked once with the command-line
//!   flags into a [`config::ValidConfig`];
//! - [`demo`]: personalized demonstration sets (per-agent `(s, a, s')` rows) and their file format;
//! - [`mode`]: the algorithm modes (mappo, magail, dm2, pegmarl) and reward forms;
//! - [`parallel`]: independent per-agent work spread over a few threads;
//! - [`process`]: tracing set-up and shutdown signals shared by every binary;
#![deny(missing_docs)]

pub mod atomic_file;
pub mod checkpoint;
pub mod config;
pub mod demo;
pub mod env;
pub mod lock_file;
pub mod mode;
pub mod parallel;
pub mod policy;
pub mod process;
pub mod rollout;
