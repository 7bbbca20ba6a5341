//! `pegmarl demos`: make demonstration sets.

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use pegmarl_core::demo::{bfs_demo_set, write_demo_set};
use std::path::PathBuf;

/// Subcommands of `pegmarl demos`.
#[derive(Debug, Subcommand)]
pub enum DemosCommand {
    /// Collect personalized demonstrations of every agent of a scenario into a directory
    /// (format: docs/DEMONSTRATIONS.md).
    Collect(CollectArgs),
}

/// Where demonstrations come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Source {
    /// The exact BFS shortest-path expert of each agent's personalized MDP (gridworlds).
    Bfs,
}

/// Arguments of `pegmarl demos collect`.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Joint scenario, e.g. lava-4 or door-hard.
    #[arg(long)]
    scenario: String,
    /// Demonstration source.
    #[arg(long, value_enum, default_value = "bfs")]
    source: Source,
    /// Episodes per agent.
    #[arg(long, default_value_t = 200)]
    episodes: usize,
    /// Seed (agent i uses seed + i).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output directory (created).
    #[arg(long)]
    out: PathBuf,
}

/// Runs a `pegmarl demos` subcommand.
pub fn run(command: DemosCommand) -> anyhow::Result<()> {
    match command {
        DemosCommand::Collect(a) => {
            anyhow::ensure!(a.episodes > 0, "--episodes must be at least 1");
            let set = match a.source {
                Source::Bfs => {
                    bfs_demo_set(&a.scenario, a.episodes, a.seed).with_context(|| {
                        format!("collecting BFS demonstrations for `{}`", a.scenario)
                    })?
                }
            };
            write_demo_set(&a.out, &set)?;
            let manifest = set.manifest();
            println!("{}", serde_json::to_string(&manifest)?);
            Ok(())
        }
    }
}
