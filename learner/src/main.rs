//! `pegmarl-learner`: CLI, tracing and signals around [`pegmarl_learner::run`].

use clap::Parser;
use pegmarl_core::process::{init_tracing, shutdown_signal};
use pegmarl_learner::cli::{LearnerArgs, run_cli};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "PegMARL MAPPO learner (see `pegmarl learner --help`)"
)]
struct Args {
    #[command(flatten)]
    learner: LearnerArgs,
    /// Log JSON lines instead of human-readable ones.
    #[arg(long)]
    log_json: bool,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    init_tracing(args.log_json);
    run_cli(args.learner, shutdown_signal()).await
}
