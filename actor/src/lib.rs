//! PegMARL actor process.
//!
//! The library owns the behaviour; `src/main.rs` only parses the command line, sets up tracing
//! and signals, and calls [`run`] with a shutdown future.
#![deny(missing_docs)]

use pegmarl_core::config::RunConfig;
use std::future::Future;

/// Why the actor stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// The configuration was rejected.
    #[error(transparent)]
    Config(#[from] pegmarl_core::config::ConfigError),
}

/// Runs the actor until `shutdown` resolves.
///
/// The rollout/transport behaviour arrives with the actor–learner issue; today the process
/// validates its configuration, reports what it would serve and waits for shutdown.
pub async fn run(config: RunConfig, shutdown: impl Future<Output = ()>) -> Result<(), ActorError> {
    config.validate()?;
    tracing::info!(
        scenario = %config.scenario,
        mode = %config.mode,
        run_id = %config.transport.run_id,
        "actor started"
    );
    shutdown.await;
    tracing::info!("actor stopped");
    Ok(())
}
