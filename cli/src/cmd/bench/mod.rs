//! `pegmarl bench <target>`: throughput measurements; with `--json` each prints exactly one
//! JSON object on stdout.

pub mod envs;

use clap::Subcommand;

/// Targets of `pegmarl bench`.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Environment steps per second (random actions, batched and single env, one thread).
    Envs(envs::EnvsArgs),
}

/// Runs a `pegmarl bench` target.
pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Envs(args) => envs::run(args),
    }
}
