//! `pegmarl eval`: runs a trained run's latest policies for exactly N episodes and reports mean
//! return and success rate.

use anyhow::{Context, ensure};
use clap::Args;
use pegmarl_core::checkpoint::Checkpoint;
use pegmarl_core::config::{EnvConfig, RunConfig};
use pegmarl_core::env::{make_vec_env_with, scenario_spec};
use pegmarl_core::policy::{ActionSelection, PolicySet};
use pegmarl_core::rollout::EpisodeStats;
use pegmarl_nn::Mlp;
use std::path::{Path, PathBuf};

/// Arguments of `pegmarl eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Run directory of `pegmarl train` (its config.toml and checkpoints/learner.ckpt are used).
    #[arg(long)]
    run_dir: PathBuf,
    /// Episodes to run; exactly this many are counted.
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
    load_run_policies_from(run_dir, &pegmarl_learner::run_dir::checkpoint_path(run_dir))
}

/// A run directory's policies from one of its checkpoints, `ckpt_path` (the latest, or a kept
/// one of `checkpoints/history/`).
pub fn load_run_policies_from(run_dir: &Path, ckpt_path: &Path) -> anyhow::Result<RunPolicies> {
    let config = RunConfig::load(&run_dir.join("config.toml"))?;
    let spec = scenario_spec(&config.scenario)?;
    let ckpt = Checkpoint::read(ckpt_path)?;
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
pub fn run(mut args: EvalArgs) -> anyhow::Result<()> {
    args.episodes = super::shortened_episodes(args.episodes, "--episodes")?;
    ensure!(args.episodes >= 1, "--episodes must be at least 1");
    let RunPolicies {
        config,
        policies,
        version,
    } = load_run_policies(&args.run_dir)?;
    let mut policies = PolicySet::new(policies);
    let selection = if args.greedy {
        ActionSelection::Greedy
    } else {
        ActionSelection::Sample
    };
    let stats = evaluate(
        &config.scenario,
        &config.env,
        &mut policies,
        selection,
        args.episodes,
        args.seed,
    )?;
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

/// Most envs stepped together by [`evaluate`].
const MAX_ENVS: u64 = 64;

/// Plays exactly `episodes` episodes of `scenario` (with the settings `env`) with `policies`
/// and returns their outcomes. Up to [`MAX_ENVS`] envs run together, each with a quota of
/// episodes fixed in advance; episodes an env ends beyond its quota are not counted. (Counting
/// the first `episodes` episodes to end instead would under-count long episodes, still running
/// when the count is reached.) Envs and action sampling are seeded from `seed` as a
/// [`pegmarl_core::rollout::RolloutWorker`] seeds them.
pub fn evaluate(
    scenario: &str,
    env: &EnvConfig,
    policies: &mut PolicySet,
    selection: ActionSelection,
    episodes: u64,
    seed: u64,
) -> anyhow::Result<EpisodeStats> {
    let mut stats = EpisodeStats::default();
    if episodes == 0 {
        return Ok(stats);
    }
    let num_envs = episodes.min(MAX_ENVS) as usize;
    let mut quota = pegmarl_core::env::episode_quotas(episodes as usize, num_envs);
    let mut vec_env = make_vec_env_with(scenario, env, num_envs, seed)?;
    let mut out = vec_env.new_output();
    vec_env.reset(&mut out)?;
    // The stream a RolloutWorker of this seed samples actions from.
    let mut rng = pegmarl_core::rollout::action_rng(seed);
    let n = vec_env.spec().num_agents;
    let mut actions = vec![0u8; num_envs * n];
    let mut log_probs = vec![0.0f32; num_envs * n];
    while stats.count < episodes {
        policies.act(
            (&out).into(),
            selection,
            &mut rng,
            &mut actions,
            &mut log_probs,
        );
        vec_env.step(&actions, &mut out)?;
        for (e, left) in quota.iter_mut().enumerate() {
            if !out.done(e) || *left == 0 {
                continue;
            }
            *left -= 1;
            stats.add_ended(&out, e);
        }
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_nn::{Activation, MlpSpec};
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn random_policies(scenario: &str) -> PolicySet {
        let spec = scenario_spec(scenario).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let mlp = MlpSpec {
            input: spec.obs_dim,
            hidden: vec![8],
            output: spec.num_actions,
            activation: Activation::Tanh,
        };
        PolicySet::new(
            (0..spec.num_agents)
                .map(|_| Mlp::new(mlp.clone(), 1.0, 0.01, &mut rng))
                .collect(),
        )
    }

    #[test]
    fn exactly_the_requested_episodes_are_counted() {
        let mut policies = random_policies("lava-2");
        let limit = scenario_spec("lava-2").unwrap().episode_limit as u64;
        // Fewer, as many as and more than the envs stepped together, and not a multiple of them.
        for episodes in [1, 7, 64, 65, 100, 129] {
            let stats = evaluate(
                "lava-2",
                &EnvConfig::default(),
                &mut policies,
                ActionSelection::Sample,
                episodes,
                12345,
            )
            .unwrap();
            assert_eq!(stats.count, episodes);
            // Every counted episode lasted at least one step and at most the step limit.
            assert!(
                (episodes..=limit * episodes).contains(&stats.length_sum),
                "{episodes} episodes, {} steps",
                stats.length_sum
            );
            assert!(stats.successes <= episodes);
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_outcomes() {
        let run = |seed| {
            evaluate(
                "lava-2",
                &EnvConfig::default(),
                &mut random_policies("lava-2"),
                ActionSelection::Sample,
                100,
                seed,
            )
            .unwrap()
        };
        let a = run(5);
        assert_eq!(a, run(5));
        // Not a degenerate case where every episode looks alike: some end before the limit.
        let limit = scenario_spec("lava-2").unwrap().episode_limit as u64;
        assert!(a.length_sum < limit * a.count, "{a:?}");
        assert_ne!(a, run(6));
    }
}
