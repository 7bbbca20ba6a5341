//! PegMARL learner process.
//!
//! The learner assembles each on-policy iteration from the chunks its actors stream over
//! iceoryx2 (DESIGN §4), asks the discriminator service to update and to shape the rewards
//! (unless mode = mappo), runs MAPPO, publishes the new weights, writes metrics and
//! checkpoints. `src/main.rs` only parses the command line, sets up tracing and signals, and
//! calls [`run`].
//!
//! Modules, in the order an iteration meets them:
//! - [`run`]: the learner process over iceoryx2 (and gRPC) — its loop reads top to bottom:
//!   [`run_dir`] (prepare, resume, checkpoint) → [`collect`] (one iteration's shares, with
//!   [`presence`] deciding whom to wait for) → [`trainer`] (shaped rewards and MAPPO, metrics and
//!   checkpoints, independent of where rollouts come from) → [`metrics`] (metrics.csv/jsonl) →
//!   publish → [`report`] (what the learner did), with [`error`] for why it stopped;
//! - [`shaping`]: the discriminator phase of an iteration (Algorithm 1's update-then-shape, or
//!   the lagged variant) over [`discriminator_client`], the gRPC client of the service; the
//!   shaping math lives in the service;
//! - [`mappo`] (all agents, an iteration) and [`ppo`] (GAE, losses, the per-agent update);
//! - [`in_process`]: rollout workers inside the learner's own process (tests, `pegmarl
//!   demos`), not the separate actor processes;
//! - [`ingest`]: the gRPC chunk and weight streams of actors on other hosts;
//! - [`permdp`] (single-agent PPO in a personalized MDP until solved, for demonstrations) and
//!   [`suboptimal`] (the earliest checkpoint of such a run in a return band, for the paper's
//!   suboptimal sets);
//! - [`cli`]: the `pegmarl-learner` command line.
#![deny(missing_docs)]

pub mod cli;
pub mod collect;
pub mod connection_cap;
pub mod discriminator_client;
pub mod error;
pub mod in_process;
pub mod ingest;
pub mod ingest_token;
pub mod links;
pub mod mappo;
pub mod metrics;
pub mod permdp;
pub mod ppo;
pub mod presence;
pub mod report;
pub mod run;
pub mod run_dir;
pub mod run_lock;
pub mod shaping;
pub mod suboptimal;
pub mod tensorboard;
pub mod trainer;

pub use error::LearnerError;
pub use report::LearnerReport;
pub use run::{LearnerOptions, run, run_with_listener};
