//! `pegmarl-discriminator`: the discriminator gRPC service as a process — CLI, tracing and
//! signals around [`pegmarl_discriminator::cli::run_cli`].

use clap::Parser;
use pegmarl_discriminator::cli::{DiscriminatorArgs, run_cli};

#[derive(Debug, Parser)]
#[command(
    name = "pegmarl-discriminator",
    version,
    about = "PegMARL discriminator gRPC service (see `pegmarl discriminator --help`)"
)]
struct Args {
    #[command(flatten)]
    service: DiscriminatorArgs,
    /// Log JSON lines instead of human-readable ones.
    #[arg(long)]
    log_json: bool,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    pegmarl_core::process::init_tracing(args.log_json);
    run_cli(args.service, pegmarl_core::process::shutdown_signal()).await
}
