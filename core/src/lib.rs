//! Shared library of the PegMARL service.
//!
//! Everything the three processes (actors, learner, discriminator service) have in common lives
//! here, one module per concept:
//!
//! - [`env`](mod@env): the paper's environments (lava, door, coopnav-wall and every personalized MDP),
//!   batched and seeded, with BFS experts and scripted oracle plans;
//! - [`render`]: ASCII frames, PNG frames, animated GIFs and visitation heatmaps;
//! - [`plot`]: learning-curve PNGs (mean ± std across seeds);
//! - [`policy`]: the agents' policies as actors run them and the broadcast weight layout;
//! - [`rollout`]: on-policy rollout collection into time-major buffers;
//! - [`checkpoint`]: versioned, checksummed checkpoint files written atomically;
//! - [`atomic_file`]: whole-file writes that concurrent readers never see half-done;
//! - [`config`]: TOML configuration with documented defaults, validated once at load;
//! - [`demo`]: personalized demonstration sets (per-agent `(s, a, s')` rows) and their file format;
//! - [`mode`]: the algorithm modes (mappo, magail, dm2, pegmarl) and reward forms;
//! - [`process`]: tracing set-up and shutdown signals shared by every binary;
#![deny(missing_docs)]

pub mod atomic_file;
pub mod checkpoint;
pub mod config;
pub mod demo;
pub mod env;
pub mod mode;
pub mod plot;
pub mod policy;
pub mod process;
pub mod render;
pub mod rollout;
