//! PegMARL learner process.
//!
//! The library owns the behaviour; `src/main.rs` only parses the command line, sets up tracing
//! and signals, and calls [`run`] with a shutdown future.
#![deny(missing_docs)]

pub mod local;
pub mod mappo;
pub mod metrics;
pub mod ppo;
pub mod shaping;
pub mod trainer;

use pegmarl_core::config::RunConfig;
use std::future::Future;

/// Why the learner stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// The configuration was rejected.
    #[error(transparent)]
    Config(#[from] pegmarl_core::config::ConfigError),
}

/// Runs the learner until `shutdown` resolves.
///
/// The rollout/transport behaviour arrives with the actor–learner issue; today the process
/// validates its configuration, reports what it would serve and waits for shutdown.
pub async fn run(
    config: RunConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<(), LearnerError> {
    config.validate()?;
    tracing::info!(
        scenario = %config.scenario,
        mode = %config.mode,
        run_id = %config.transport.run_id,
        "learner started"
    );
    shutdown.await;
    tracing::info!("learner stopped");
    Ok(())
}
