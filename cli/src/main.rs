//! `pegmarl`: the user-facing command line of the PegMARL service.
//!
//! Only argument parsing and dispatch live here; every subcommand is a module of [`cmd`] that
//! calls into the libraries.

mod cmd;

use clap::{Parser, Subcommand};

/// PegMARL: multi-agent reinforcement learning from personalized demonstrations.
///
/// Actors step vectorised environments and stream trajectories over shared memory to a MAPPO
/// learner; a gRPC discriminator service reshapes rewards with behavior and transition
/// discriminators trained on each agent's own demonstrations.
#[derive(Debug, Parser)]
#[command(name = "pegmarl", version, about, long_about)]
struct Cli {
    /// Log JSON lines instead of human-readable ones (stderr; filter with RUST_LOG).
    #[arg(long, global = true)]
    log_json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Measure throughput; `--json` prints one JSON object.
    #[command(subcommand)]
    Bench(cmd::bench::BenchCommand),
    /// Inspect, check and generate run configurations.
    #[command(subcommand)]
    Config(cmd::config::ConfigCommand),
    /// Run every agent's personalized BFS expert together, uncoordinated; report collision and
    /// failure rates.
    EvalExperts(cmd::eval_experts::EvalExpertsArgs),
    /// Render an episode (GIF, PNG, ASCII) or a state-visitation heatmap (PNG).
    Render(cmd::render::RenderArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    pegmarl_core::process::init_tracing(cli.log_json);
    match cli.command {
        Command::Bench(c) => cmd::bench::run(c),
        Command::Config(c) => cmd::config::run(c),
        Command::EvalExperts(a) => cmd::eval_experts::run(a),
        Command::Render(a) => cmd::render::run(a),
    }
}
