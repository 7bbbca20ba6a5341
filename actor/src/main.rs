//! `pegmarl-actor`: CLI, tracing and signals around [`pegmarl_actor::run`].

use clap::Parser;
use pegmarl_core::config::RunConfig;
use pegmarl_core::process::{init_tracing, shutdown_signal};
use std::path::PathBuf;

/// PegMARL actor process.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Run configuration (TOML). Without it the defaults are used.
    #[arg(long)]
    config: Option<PathBuf>,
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
    pegmarl_actor::run(config, shutdown_signal()).await?;
    Ok(())
}
