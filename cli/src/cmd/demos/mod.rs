//! `pegmarl demos`: make, import and inspect demonstration sets (docs/DEMONSTRATIONS.md).

mod collect;

use clap::Subcommand;

/// Subcommands of `pegmarl demos`.
#[derive(Debug, Subcommand)]
pub enum DemosCommand {
    /// Collect demonstrations of every agent of a scenario into a directory: personalized ones
    /// (each agent alone in its personalized MDP; BFS expert or single-agent PPO), optimal or
    /// suboptimal, or joint ones (rollouts of trained policies acting together).
    Collect(collect::CollectArgs),
}

/// Runs a `pegmarl demos` subcommand.
pub fn run(command: DemosCommand) -> anyhow::Result<()> {
    match command {
        DemosCommand::Collect(a) => collect::run(a),
    }
}
