//! `pegmarl demos`: make, import and inspect demonstration sets (docs/DEMONSTRATIONS.md).

mod collect;
mod import;
mod inspect;

use clap::Subcommand;

/// Subcommands of `pegmarl demos`.
#[derive(Debug, Subcommand)]
pub enum DemosCommand {
    /// Collect demonstrations of every agent of a scenario into a directory: personalized ones
    /// (each agent alone in its personalized MDP; BFS expert or single-agent PPO), optimal or
    /// suboptimal, or joint ones (rollouts of trained policies acting together).
    Collect(collect::CollectArgs),
    /// Import one agent's demonstrations from the plain format (a states file and an actions
    /// file), checked and completed by a replay in the agent's personalized MDP.
    Import(import::ImportArgs),
    /// Print each agent's samples, episodes and returns (measured in its personalized MDP) and
    /// write a state-visitation heatmap.
    Inspect(inspect::InspectArgs),
}

/// Runs a `pegmarl demos` subcommand.
pub fn run(command: DemosCommand) -> anyhow::Result<()> {
    match command {
        DemosCommand::Collect(a) => collect::run(a),
        DemosCommand::Import(a) => import::run(a),
        DemosCommand::Inspect(a) => inspect::run(a),
    }
}
