//! `pegmarl eval`: runs a trained run's latest policies for N episodes and reports mean return
//! and success rate.

use anyhow::{Context, ensure};
use clap::Args;
use pegmarl_core::checkpoint::Checkpoint;
use pegmarl_core::config::RunConfig;
use pegmarl_core::env::{scenario_spec, scenario_spec_with};
use pegmarl_core::policy::{ActionSelection, PolicySet};
use pegmarl_core::rollout::{EpisodeStats, Rollout, RolloutWorker};
use pegmarl_nn::Mlp;
use std::path::{Path, PathBuf};

/// Arguments of `pegmarl eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Run directory of `pegmarl train` (its config.toml and checkpoints/learner.ckpt are used).
    #[arg(long)]
    run_dir: PathBuf,
    /// Episodes to run.
    #[arg(long, default_value_t = 100)]
    episodes: u64,
    /// Take the most probable action instead of sampling from the policy.
    #[arg(long)]
    greedy: bool,
    /// Seed of the evaluation envs and action sampling.
    #[arg(long, default_value_t = 12345)]
    seed: u64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// A run directory's latest policies: its resolved config, every agent's policy network from
/// `checkpoints/learner.ckpt`, and the checkpoint's version.
pub struct RunPolicies {
    /// The run's config.toml.
    pub config: RunConfig,
    /// One network per agent of the run's scenario.
    pub policies: Vec<Mlp>,
    /// Policy version (learner iteration) of the checkpoint.
    pub version: u64,
}

/// Reads a `pegmarl train` run directory's latest policies.
pub fn load_run_policies(run_dir: &Path) -> anyhow::Result<RunPolicies> {
    let config = RunConfig::load(&run_dir.join("config.toml"))?;
    let spec = scenario_spec(&config.scenario)?;
    let ckpt_path = pegmarl_learner::run_dir::checkpoint_path(run_dir);
    let ckpt = Checkpoint::read(&ckpt_path)?;
    let mlp = config.ppo.policy_spec(spec.obs_dim, spec.num_actions);
    let policies = (0..spec.num_agents)
        .map(|a| ckpt.mlp(&pegmarl_learner::trainer::policy_section(a), &mlp))
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("reading the policies from {}", ckpt_path.display()))?;
    Ok(RunPolicies {
        config,
        policies,
        version: ckpt.version,
    })
}

/// Runs `pegmarl eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    ensure!(args.episodes >= 1, "--episodes must be at least 1");
    let RunPolicies {
        config,
        policies,
        version,
    } = load_run_policies(&args.run_dir)?;
    let spec = scenario_spec_with(&config.scenario, &config.env)?;
    let mut policies = PolicySet::new(policies);
    // Enough envs to finish the episodes in a few rollouts; extra episodes are not counted.
    let num_envs = args.episodes.min(64) as usize;
    let mut worker = RolloutWorker::with_env(&config.scenario, &config.env, num_envs, args.seed)?;
    let mut rollout = Rollout::new(&spec, num_envs, spec.episode_limit);
    let selection = if args.greedy {
        ActionSelection::Greedy
    } else {
        ActionSelection::Sample
    };
    let mut stats = EpisodeStats::default();
    while stats.count < args.episodes {
        worker.collect(&mut policies, selection, &mut rollout)?;
        stats.merge(&rollout.episodes);
    }
    let report = serde_json::json!({
        "mean_return": stats.mean_return(),
        "success_rate": stats.success_rate(),
        "collisions_per_episode": stats.collisions_per_episode(),
        "episodes": stats.count,
        "policy_version": version,
        "scenario": config.scenario,
        "mode": config.mode.as_str(),
        "greedy": args.greedy,
    });
    if args.json {
        println!("{report}");
    } else {
        println!(
            "{} {} (policy version {}): mean return {:.3}, success rate {:.3} over {} episodes",
            config.scenario,
            config.mode,
            version,
            stats.mean_return(),
            stats.success_rate(),
            stats.count
        );
    }
    Ok(())
}
