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
    /// Make demonstration sets.
    #[command(subcommand)]
    Demos(cmd::demos::DemosCommand),
    /// Environment tools: replay recorded SMAX episodes (the cross-check with JaxMARL).
    #[command(subcommand)]
    Env(cmd::env::EnvCommand),
    /// Look inside a trained run (discriminator maps).
    #[command(subcommand)]
    Inspect(cmd::inspect::InspectCommand),
    /// Run every agent's personalized BFS expert together, uncoordinated; report collision and
    /// failure rates.
    EvalExperts(cmd::eval_experts::EvalExpertsArgs),
    /// Certificates for TLS on the gRPC endpoints (`[service.tls]`, `[transport.grpc_tls]`).
    #[command(subcommand)]
    Tls(cmd::tls::TlsCommand),
    /// Render an episode (GIF, PNG, ASCII) or a state-visitation heatmap (PNG).
    Render(cmd::render::RenderArgs),
    /// Train: launch the discriminator service, the learner and N actors as local processes.
    Train(cmd::train::TrainArgs),
    /// Evaluate a run's latest checkpoint: mean return and success rate over N episodes.
    Eval(cmd::eval::EvalArgs),
    /// Plot learning curves of run directories (mean ± std across seeds, per mode).
    Plot(cmd::plot::PlotArgs),
    /// Run the learner process on its own (what `train` launches).
    Learner(pegmarl_learner::cli::LearnerArgs),
    /// Run one actor process on its own (what `train` launches; ids 0..actors.max, one
    /// started while the learner runs joins it, one started again under its id rejoins).
    Actor(pegmarl_actor::cli::ActorArgs),
    /// Run the discriminator gRPC service on its own (what `train` launches).
    Discriminator(pegmarl_discriminator::cli::DiscriminatorArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    pegmarl_core::process::init_tracing(cli.log_json);
    let runtime = || tokio::runtime::Runtime::new().map_err(anyhow::Error::from);
    match cli.command {
        Command::Train(a) => runtime()?.block_on(cmd::train::run(a)),
        Command::Plot(a) => cmd::plot::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Learner(a) => serve(|stop| pegmarl_learner::cli::run_cli(a, stop)),
        Command::Actor(a) => serve(|stop| pegmarl_actor::cli::run_cli(a, stop)),
        Command::Discriminator(a) => serve(|stop| pegmarl_discriminator::cli::run_cli(a, stop)),
        Command::Bench(c) => cmd::bench::run(c),
        Command::Config(c) => cmd::config::run(c),
        Command::Demos(c) => cmd::demos::run(c),
        Command::Env(c) => cmd::env::run(c),
        Command::EvalExperts(a) => cmd::eval_experts::run(a),
        Command::Inspect(c) => cmd::inspect::run(c),
        Command::Render(a) => cmd::render::run(a),
        Command::Tls(c) => cmd::tls::run(c),
    }
}

/// Runs a process subcommand on a new runtime, with its SIGINT/SIGTERM handlers installed
/// before it starts (a signal sent right after it announced itself stops it cleanly).
fn serve<F, Fut>(run: F) -> anyhow::Result<()>
where
    F: FnOnce(std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send>>) -> Fut,
    Fut: std::future::Future<Output = anyhow::Result<()>>,
{
    let runtime = tokio::runtime::Runtime::new()?;
    let stop = {
        let _inside = runtime.enter();
        Box::pin(pegmarl_core::process::shutdown_signal())
    };
    runtime.block_on(run(stop))
}
