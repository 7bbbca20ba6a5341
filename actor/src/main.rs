//! `pegmarl-actor`: CLI, tracing and signals around [`pegmarl_actor::run`].

use clap::Parser;
use pegmarl_actor::cli::{ActorArgs, run_cli};
use pegmarl_core::process::{init_tracing, shutdown_signal};

#[derive(Debug, Parser)]
#[command(version, about = "PegMARL rollout actor (see `pegmarl actor --help`)")]
struct Args {
    #[command(flatten)]
    actor: ActorArgs,
    /// Log JSON lines instead of human-readable ones.
    #[arg(long)]
    log_json: bool,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    init_tracing(args.log_json);
    run_cli(args.actor, shutdown_signal()).await
}
