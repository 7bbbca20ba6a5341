//! `pegmarl-actor`: CLI, tracing and signals around [`pegmarl_actor::run`].

use clap::Parser;
use pegmarl_core::config::RunConfig;
use pegmarl_core::process::{init_tracing, shutdown_signal};
use std::path::PathBuf;

/// PegMARL rollout actor: steps vectorised environments with the learner's latest policy and
/// streams trajectory chunks to it over iceoryx2 shared memory. Start as many as
/// `actors.count` (ids 0..count) against one learner; a restarted actor rejoins on its own.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Run configuration (TOML); must be the learner's. Without it the defaults are used.
    #[arg(long)]
    config: Option<PathBuf>,
    /// This actor's id, in 0..actors.count.
    #[arg(long, default_value_t = 0)]
    actor_id: u32,
    /// Print the final counters as one JSON object on stdout when stopping.
    #[arg(long)]
    report_json: bool,
    /// Log JSON lines instead of human-readable ones.
    #[arg(long)]
    log_json: bool,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    init_tracing(args.log_json);
    let config = match &args.config {
        Some(path) => RunConfig::load(path)?,
        None => RunConfig::default(),
    };
    let report = pegmarl_actor::run(config, args.actor_id, shutdown_signal()).await?;
    if args.report_json {
        println!(
            "{}",
            serde_json::json!({
                "actor_id": args.actor_id,
                "chunks_published": report.chunks_published,
                "env_steps": report.env_steps,
                "last_policy_version": report.last_policy_version,
            })
        );
    }
    Ok(())
}
