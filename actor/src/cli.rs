//! The actor's command line, shared by the `pegmarl-actor` binary and `pegmarl actor`.

use pegmarl_core::config::{RunConfig, ValidConfig};
use std::future::Future;
use std::path::PathBuf;

/// PegMARL rollout actor: steps vectorised environments with the learner's latest policy and
/// streams trajectory chunks to it over iceoryx2 shared memory. Start up to `actors.max` of them
/// (ids 0..max; `max` defaults to `actors.count`) against one learner, at any time: an actor
/// joins a running learner, and a restarted one rejoins, on its own.
#[derive(Debug, Clone, clap::Args)]
pub struct ActorArgs {
    /// Run configuration (TOML); must be the learner's. Without it the defaults are used.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// This actor's id, in 0..actors.max (which defaults to actors.count).
    #[arg(long, default_value_t = 0)]
    pub actor_id: u32,
    /// Print the final counters as one JSON object on stdout when stopping.
    #[arg(long)]
    pub report_json: bool,
    /// Reach the learner over gRPC at this URL (http://HOST:PORT, the learner's
    /// --grpc-bind) instead of shared memory: for an actor on another host. Overrides
    /// transport.learner_grpc.
    #[arg(long)]
    pub learner_grpc: Option<String>,
    /// File holding the learner's ingest token (overrides transport.grpc_token), e.g. the
    /// `grpc.token` a learner started with --grpc-bind writes into its run directory.
    #[arg(long)]
    pub grpc_token_file: Option<PathBuf>,
}

/// Loads the config and runs the actor until `shutdown`.
pub async fn run_cli(args: ActorArgs, shutdown: impl Future<Output = ()>) -> anyhow::Result<()> {
    let config = ValidConfig::resolve(args.config.as_deref(), RunConfig::default, |config| {
        if let Some(url) = &args.learner_grpc {
            config.transport.learner_grpc = Some(url.clone());
        }
        if let Some(path) = &args.grpc_token_file {
            config.transport.grpc_token = Some(read_token(path)?);
        }
        Ok(())
    })?;
    let report = crate::run(config, args.actor_id, shutdown).await?;
    if args.report_json {
        println!(
            "{}",
            serde_json::json!({
                "report": "actor",
                "actor_id": args.actor_id,
                "chunks_published": report.chunks_published,
                "env_steps": report.env_steps,
                "last_policy_version": report.last_policy_version,
                "run_finished": report.run_finished,
                "not_delivered": report.publisher.not_delivered,
                "timed_out": report.publisher.timed_out,
                "connect_retries": report.publisher.connect_retries,
                "backpressure_waits": report.publisher.backpressure_waits,
                "weights_received": report.weights.received,
                "weights_rejected": report.weights.rejected,
                "rss_peak_mib": pegmarl_core::process::own_peak_rss_mib(),
            })
        );
    }
    Ok(())
}

/// The token in `path` (surrounding whitespace dropped); an unreadable file is a config error
/// naming it.
fn read_token(path: &std::path::Path) -> Result<String, pegmarl_core::config::ConfigError> {
    std::fs::read_to_string(path)
        .map(|t| t.trim().to_owned())
        .map_err(|source| pegmarl_core::config::ConfigError::Io {
            file: path.to_path_buf(),
            source,
        })
}
