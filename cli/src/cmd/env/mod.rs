//! `pegmarl env …`: tools around the environments — `replay` (the SMAX cross-check's Rust side)
//! and `baseline` (scripted policies' win rates, the reference rows of a learning curve).

mod baseline;
mod replay;

use clap::Subcommand;

/// `pegmarl env …`: tools around the environments.
#[derive(Debug, Subcommand)]
pub enum EnvCommand {
    /// Replay recorded SMAX episodes (reset states + actions + random draws); print JSON.
    Replay(replay::ReplayArgs),
    /// Win rate, return and length of a scripted policy (SMAX's heuristic or uniformly random
    /// available actions) playing the allies of an SMAX scenario: the baseline a learned
    /// policy is compared with.
    Baseline(baseline::BaselineArgs),
}

/// Runs `pegmarl env …`.
pub fn run(command: EnvCommand) -> anyhow::Result<()> {
    match command {
        EnvCommand::Replay(args) => replay::run(&args),
        EnvCommand::Baseline(args) => baseline::run(&args),
    }
}
