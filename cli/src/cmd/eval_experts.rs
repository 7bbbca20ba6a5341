//! `pegmarl eval-experts`: runs every agent's personalized BFS expert together in a joint
//! gridworld, without coordination, and reports how often they collide or fail.

use clap::Args;
use pegmarl_core::env::expert::evaluate_independent_experts;

/// Most episodes one evaluation may run.
const MAX_EPISODES: usize = 1_000_000;

/// Options of `pegmarl eval-experts`.
#[derive(Debug, Args)]
pub struct EvalExpertsArgs {
    /// Joint gridworld scenario, e.g. `lava-4`.
    #[arg(long, default_value = "lava-4")]
    pub scenario: String,
    /// Episodes to run.
    #[arg(long, default_value_t = 1000)]
    pub episodes: usize,
    /// Seed of the envs and of the experts' tie-breaking.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `pegmarl eval-experts`.
pub fn run(mut args: EvalExpertsArgs) -> anyhow::Result<()> {
    args.episodes = crate::cmd::shortened_episodes(args.episodes, "--episodes")?;
    anyhow::ensure!(
        (1..=MAX_EPISODES).contains(&args.episodes),
        "--episodes must be in 1..={MAX_EPISODES}, got {}",
        args.episodes
    );
    let r = evaluate_independent_experts(&args.scenario, args.episodes, args.seed)?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "{}: {} episodes (seed {}): collision in {:.1}% of episodes, failure {:.1}% \
             (lava {:.1}%, time limit {:.1}%), success {:.1}%, mean return {:.3}, \
             mean collision steps {:.2}",
            r.scenario,
            r.episodes,
            r.seed,
            100.0 * r.collision_rate,
            100.0 * r.failure_rate,
            100.0 * r.lava_rate,
            100.0 * r.timeout_rate,
            100.0 * r.success_rate,
            r.mean_return,
            r.mean_collision_steps
        );
    }
    Ok(())
}
