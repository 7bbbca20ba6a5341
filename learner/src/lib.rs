//! PegMARL learner process.
//!
//! The learner assembles each on-policy iteration from the chunks its actors stream over
//! iceoryx2 (DESIGN §4), asks the discriminator service to update and to shape the rewards
//! (unless mode = mappo), runs MAPPO, publishes the new weights, writes metrics and
//! checkpoints. `src/main.rs` only parses the command line, sets up tracing and signals, and
//! calls [`run`].
//!
//! Modules: [`ppo`] (GAE, losses, the per-agent update), [`mappo`] (all agents, an iteration),
//! [`shaping`] (the discriminator-service client), [`trainer`] (an iteration with metrics and
//! checkpoints, independent of where rollouts come from), [`local`] (in-process rollout
//! workers), [`metrics`] (metrics.csv/jsonl), [`permdp`] (single-agent PPO in a personalized
//! MDP until solved, for demonstrations), [`suboptimal`] (the earliest checkpoint of such a run
//! in a return band, for the paper's suboptimal sets), [`presence`] (which actors an iteration waits for),
//! [`process`] (the learner process over iceoryx2), [`ingest`] (the gRPC chunk and weight
//! streams of actors on other hosts).
#![deny(missing_docs)]

pub mod cli;
pub mod collect;
pub mod ingest;
pub mod local;
pub mod mappo;
pub mod metrics;
pub mod permdp;
pub mod ppo;
pub mod presence;
pub mod report;
pub mod run;
pub mod run_dir;
pub mod shaping;
pub mod suboptimal;
pub mod trainer;

pub use report::LearnerReport;
pub use run::{LearnerOptions, run, run_with_listener};
