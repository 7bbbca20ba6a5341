//! `pegmarl demos collect`.

use crate::cmd::eval::{RunPolicies, evaluate, load_run_policies, load_run_policies_from};
use anyhow::{Context, bail, ensure};
use clap::{Args, ValueEnum};
use pegmarl_core::config::DemosConfig;
use pegmarl_core::demo::{
    AgentCollection, BfsPolicy, CollectError, CollectPlan, DemoPolicy, DemoSet, NetworkPolicy,
    Quality, Recipe, ReturnBand, SuboptimalMethod, collect_set, evaluate_permdp, write_demo_set,
    write_provenance,
};
use pegmarl_core::demo::{JointCollection, collect_joint};
use pegmarl_core::env::{ScenarioKind, ScenarioSpec, scenario_spec, scenario_spec_with};
use pegmarl_core::policy::{ActionSelection, PolicySet};
use pegmarl_learner::permdp::train_until_solved;
use pegmarl_learner::suboptimal::earliest_checkpoint_in_band;
use pegmarl_nn::Mlp;
use std::path::{Path, PathBuf};

/// Where demonstrations come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Source {
    /// The exact BFS shortest-path expert of each agent's personalized MDP (gridworlds).
    Bfs,
    /// Single-agent PPO trained in each agent's personalized MDP until it solves it
    /// (`[solve]` and `[ppo]` in --config), then rolled out — or, for --quality suboptimal
    /// with --method checkpoint, until its earliest checkpoint in the return band
    /// (`[suboptimal]`), rolled out from there; the run of agent i is kept in
    /// `OUT/ppo/agent<i>/attempt<k>/` (`metrics.csv`, `learner.ckpt`).
    Ppo,
    /// Joint demonstrations: trained policies of `pegmarl train` run directories (--policy)
    /// acting together in the joint scenario; states are each agent's full observation.
    /// One directory: its jointly trained policies (co-trained). One directory per agent:
    /// agent i's policy from the i-th run (non-co-trained).
    Joint,
}

/// How good the demonstrations are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum QualityArg {
    /// The policy as it is.
    Optimal,
    /// Mean return about half the optimal one (`[suboptimal]` in --config), made as --method
    /// says.
    Suboptimal,
}

/// How a suboptimal set is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// The earliest checkpoint of the agent's single-agent PPO run whose mean return lies in
    /// the band `suboptimal.target_fraction ± suboptimal.band` × the optimal (BFS) return; the
    /// recorded set must lie in the band too (the paper's way; --source ppo, gridworlds).
    Checkpoint,
    /// The optimal policy with ε-random actions, ε searched so the mean return is
    /// `suboptimal.target_fraction` of the optimal one.
    Epsilon,
}

impl From<MethodArg> for SuboptimalMethod {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Checkpoint => SuboptimalMethod::Checkpoint,
            MethodArg::Epsilon => SuboptimalMethod::Epsilon,
        }
    }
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
    /// Optimal or suboptimal demonstrations (personalized sources).
    #[arg(long, value_enum, default_value = "optimal")]
    quality: QualityArg,
    /// How a suboptimal set is made. Default: `checkpoint` for --source ppo (the paper's way),
    /// `epsilon` for --source bfs (the BFS expert has no training run to take a checkpoint of).
    #[arg(long, value_enum)]
    method: Option<MethodArg>,
    /// Episodes per agent (small sets like the paper's Table 5: 10 for door, 20 for lava).
    #[arg(long, default_value_t = 200)]
    episodes: usize,
    /// Seed (agent i uses seed + i).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Collection settings (TOML; every key optional): `envs`, `[suboptimal]`, `[solve]`, `[ppo]`,
    /// `[env.coopnav.personal]` (coopnav's personalized task, episode length, start noise).
    #[arg(long)]
    config: Option<PathBuf>,
    /// `--source joint`: run directories of `pegmarl train`, comma-separated (one, or one per
    /// agent).
    #[arg(long, value_delimiter = ',')]
    policy: Vec<PathBuf>,
    /// `--source joint`: take each policy's most probable action instead of sampling.
    #[arg(long)]
    greedy: bool,
    /// `--source joint`: instead of each run's latest policies, take the kept checkpoint
    /// (`checkpoint_history = true` in the run's config) whose win (success) rate, evaluated with
    /// the run's own team, is closest to this; the paper's joint SMAC demonstrations had ≈ 0.3.
    #[arg(long)]
    target_win_rate: Option<f64>,
    /// `--target-win-rate`: evaluation episodes per kept checkpoint.
    #[arg(long, default_value_t = 200)]
    target_eval_episodes: u64,
    /// Output directory (created).
    #[arg(long)]
    out: PathBuf,
}

/// Runs `pegmarl demos collect`.
pub fn run(mut a: CollectArgs) -> anyhow::Result<()> {
    a.episodes = crate::cmd::shortened_episodes(a.episodes, "--episodes")?;
    a.target_eval_episodes =
        crate::cmd::shortened_episodes(a.target_eval_episodes, "--target-eval-episodes")?;
    ensure!(a.episodes > 0, "--episodes must be at least 1");
    let config = match &a.config {
        Some(path) => DemosConfig::load(path)?,
        None => DemosConfig::default(),
    };
    ensure!(
        a.source == Source::Joint || a.policy.is_empty(),
        "--policy is only for --source joint"
    );
    ensure!(
        a.source == Source::Joint || a.target_win_rate.is_none(),
        "--target-win-rate is only for --source joint"
    );
    let method = suboptimal_method(&a)?;
    let (set, collections, training) = match a.source {
        Source::Joint => {
            let (set, record) = collect_joint_set(&a, &config)?;
            return write_set(&a.out, &set, &record);
        }
        Source::Bfs => {
            let recipe = match method {
                Some(SuboptimalMethod::Epsilon) => Recipe::Epsilon,
                _ => Recipe::AsIs,
            };
            let (set, collections) = collect_set::<CollectError>(
                &a.scenario,
                &config,
                a.episodes,
                a.seed,
                "bfs-expert",
                |_, permdp| {
                    Ok((
                        Box::new(BfsPolicy::new(permdp)?) as Box<dyn DemoPolicy>,
                        recipe,
                    ))
                },
            )
            .with_context(|| format!("collecting BFS demonstrations for `{}`", a.scenario))?;
            (set, collections, Vec::new())
        }
        Source::Ppo => collect_ppo(&a, &config, method)?,
    };
    let record = provenance(&a, &config, method, &collections, &training);
    write_set(&a.out, &set, &record)
}

/// The suboptimal method of the command line: `None` for an optimal set; by default the
/// checkpoint method where a training run exists (`--source ppo`), else ε-noise.
fn suboptimal_method(a: &CollectArgs) -> anyhow::Result<Option<SuboptimalMethod>> {
    if a.quality == QualityArg::Optimal {
        ensure!(
            a.method.is_none(),
            "--method applies to --quality suboptimal"
        );
        return Ok(None);
    }
    Ok(Some(match (a.source, a.method) {
        (Source::Joint, _) => bail!(
            "--quality suboptimal applies to personalized sources (bfs, ppo); joint demonstrations are the policies' own rollouts"
        ),
        (Source::Bfs, Some(MethodArg::Checkpoint)) => bail!(
            "--method checkpoint needs a training run to take a checkpoint of: use --source ppo, or --method epsilon with --source bfs"
        ),
        (Source::Bfs, _) => SuboptimalMethod::Epsilon,
        (Source::Ppo, m) => m.map_or(SuboptimalMethod::Checkpoint, SuboptimalMethod::from),
    }))
}

/// `--source joint`: the policies of `--policy` run directories acting together.
fn collect_joint_set(
    a: &CollectArgs,
    config: &DemosConfig,
) -> anyhow::Result<(DemoSet, serde_json::Value)> {
    let spec = scenario_spec(&a.scenario)?;
    ensure!(
        !spec.is_personalized(),
        "--source joint needs a joint scenario, got `{}`",
        a.scenario
    );
    let target = match a.target_win_rate {
        Some(rate) => {
            ensure!(
                (0.0..=1.0).contains(&rate),
                "--target-win-rate must lie in [0, 1], got {rate}"
            );
            ensure!(
                a.target_eval_episodes >= 1,
                "--target-eval-episodes must be at least 1"
            );
            Some(TargetRate {
                rate,
                episodes: a.target_eval_episodes,
                seed: a.seed,
            })
        }
        None => None,
    };
    let runs = load_joint_runs(&a.policy, &spec, target)?;
    let policies = joint_policies(&runs, spec.num_agents)?;
    let kind = if runs.len() == 1 {
        "co-trained"
    } else {
        "non-co-trained"
    };
    let selection = if a.greedy {
        ActionSelection::Greedy
    } else {
        ActionSelection::Sample
    };
    let source = format!(
        "joint {kind} {} episodes={} seed={}",
        if a.greedy { "greedy" } else { "sampled" },
        a.episodes,
        a.seed
    );
    let collected = collect_joint(
        &spec.name,
        &mut PolicySet::new(policies.clone()),
        selection,
        a.episodes,
        a.seed,
        config.envs as usize,
        &source,
    )?;
    let record = joint_record(a, &spec.name, kind, &runs, &policies, &collected);
    Ok((collected.set, record))
}

/// The `--policy` run directories, each checked to be a run of `spec`, with their latest
/// policies or, for `target` = `(win rate, eval episodes)`, their kept checkpoint closest to it.
fn load_joint_runs(
    dirs: &[PathBuf],
    spec: &ScenarioSpec,
    target: Option<TargetRate>,
) -> anyhow::Result<Vec<JointRun>> {
    let n = spec.num_agents;
    ensure!(
        dirs.len() == 1 || dirs.len() == n,
        "--policy takes one run directory (co-trained) or {n} (one per agent, non-co-trained), got {}",
        dirs.len()
    );
    dirs.iter()
        .map(|dir| {
            let run = load_run_policies(dir)
                .with_context(|| format!("loading the policies of {}", dir.display()))?;
            ensure!(
                run.config.scenario == spec.name,
                "{} is a run of `{}`, not `{}`",
                dir.display(),
                run.config.scenario,
                spec.name
            );
            let (run, chosen) = match target {
                Some(t) => {
                    let (run, chosen) = checkpoint_at_rate(dir, t)?;
                    (run, Some(chosen))
                }
                None => (run, None),
            };
            Ok(JointRun {
                dir: dir.clone(),
                run,
                chosen,
            })
        })
        .collect()
}

/// A run directory of `--policy` and its policies.
pub(crate) struct JointRun {
    dir: PathBuf,
    run: RunPolicies,
    /// The checkpoint choice of `--target-win-rate`, if asked.
    chosen: Option<ChosenCheckpoint>,
}

/// `--target-win-rate` and its evaluation budget.
#[derive(Debug, Clone, Copy)]
struct TargetRate {
    rate: f64,
    episodes: u64,
    seed: u64,
}

/// The kept checkpoint a run contributes: its iteration, its win rate, and every candidate's.
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct ChosenCheckpoint {
    iteration: u64,
    win_rate: f64,
    /// `(iteration, win rate)` of every kept checkpoint evaluated.
    candidates: Vec<(u64, f64)>,
}

/// Among `dir`'s kept checkpoints, the one whose win (success) rate with the run's own team —
/// `target.episodes` sampled episodes — is closest to `target.rate` (the earliest on a tie).
fn checkpoint_at_rate(
    dir: &Path,
    target: TargetRate,
) -> anyhow::Result<(RunPolicies, ChosenCheckpoint)> {
    let kept = pegmarl_learner::run_dir::history_checkpoints(dir)
        .with_context(|| format!("listing the kept checkpoints of {}", dir.display()))?;
    ensure!(
        !kept.is_empty(),
        "{} keeps no checkpoints to choose from (--target-win-rate): train it with `--set checkpoint_history=true`",
        dir.display()
    );
    let mut best: Option<(f64, RunPolicies, u64, f64)> = None;
    let mut candidates = Vec::with_capacity(kept.len());
    for (iteration, path) in kept {
        let run = load_run_policies_from(dir, &path)
            .with_context(|| format!("loading {}", path.display()))?;
        let stats = evaluate(
            &run.config.scenario,
            &run.config.env,
            &mut PolicySet::new(run.policies.clone()),
            ActionSelection::Sample,
            target.episodes,
            target.seed,
        )?;
        let rate = stats.success_rate();
        candidates.push((iteration, rate));
        let distance = (rate - target.rate).abs();
        if best.as_ref().is_none_or(|b| distance < b.0) {
            best = Some((distance, run, iteration, rate));
        }
    }
    let (_, run, iteration, win_rate) = best.expect("at least one kept checkpoint");
    tracing::info!(run_dir = %dir.display(), iteration, win_rate, "checkpoint at the target win rate");
    Ok((
        run,
        ChosenCheckpoint {
            iteration,
            win_rate,
            candidates,
        },
    ))
}

/// The policies that act together: one run's own (co-trained), or agent `i`'s policy from the
/// `i`-th run (non-co-trained). Refuses networks of different shapes.
pub(crate) fn joint_policies(runs: &[JointRun], n: usize) -> anyhow::Result<Vec<Mlp>> {
    let policies: Vec<Mlp> = if runs.len() == 1 {
        runs[0].run.policies.clone()
    } else {
        (0..n).map(|i| runs[i].run.policies[i].clone()).collect()
    };
    ensure!(
        policies.windows(2).all(|w| w[0].spec() == w[1].spec()),
        "the runs' policy networks differ in shape ([ppo] hidden/activation); they cannot act as one set"
    );
    Ok(policies)
}

/// FNV-1a over a network's parameters' bits: which weights acted, for the collection record.
pub(crate) fn policy_fingerprint(policy: &Mlp) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in policy.params() {
        for b in v.to_bits().to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

/// `collection.json` of a joint set: the runs, which run and agent each policy came from (with
/// its fingerprint), the recorded episodes' win (success) rate, return and length.
fn joint_record(
    a: &CollectArgs,
    scenario: &str,
    kind: &str,
    runs: &[JointRun],
    policies: &[Mlp],
    collected: &JointCollection,
) -> serde_json::Value {
    let run_json: Vec<serde_json::Value> = runs
        .iter()
        .map(|r| {
            serde_json::json!({
                "run_dir": r.dir.display().to_string(),
                "mode": r.run.config.mode.as_str(),
                "seed": r.run.config.seed,
                "policy_version": r.run.version,
                "target_win_rate_choice": r.chosen,
            })
        })
        .collect();
    let agents: Vec<serde_json::Value> = collected
        .set
        .agents
        .iter()
        .zip(policies)
        .enumerate()
        .map(|(i, (d, policy))| {
            let m = d.meta();
            let from = if runs.len() == 1 { &runs[0] } else { &runs[i] };
            serde_json::json!({
                "agent": m.agent, "rows": m.rows, "episodes": m.episodes, "returns": m.returns,
                "policy_from": {"run_dir": from.dir.display().to_string(), "agent": i},
                "policy_fingerprint": policy_fingerprint(policy),
            })
        })
        .collect();
    let e = &collected.episodes;
    serde_json::json!({
        "scenario": scenario,
        "source": "joint",
        "kind": kind,
        "view": "observation",
        "greedy": a.greedy,
        "episodes": a.episodes,
        "seed": a.seed,
        "runs": run_json,
        "agents": agents,
        "success_rate": e.success_rate(),
        "mean_return": e.mean_return(),
        "mean_length": if e.count == 0 { f64::NAN } else { e.length_sum as f64 / e.count as f64 },
    })
}

/// `--source ppo`: per agent, PPO in its personalized MDP — until solved, then its rollouts
/// (optimal, or ε-noisy), or until its earliest checkpoint in the band (checkpoint method).
/// Returns the set, its collections and each agent's training report.
fn collect_ppo(
    a: &CollectArgs,
    config: &DemosConfig,
    method: Option<SuboptimalMethod>,
) -> anyhow::Result<(DemoSet, Vec<AgentCollection>, Vec<serde_json::Value>)> {
    let runtime = tokio::runtime::Runtime::new()?;
    let selection = if config.solve.greedy {
        ActionSelection::Greedy
    } else {
        ActionSelection::Sample
    };
    let mut reports = Vec::new();
    let label = format!(
        "ppo-permdp {}",
        if config.solve.greedy {
            "greedy"
        } else {
            "sampled"
        }
    );
    let (set, collections) = collect_set::<anyhow::Error>(
        &a.scenario,
        config,
        a.episodes,
        a.seed,
        &label,
        |agent, permdp| {
            let optimal = optimal_return(permdp, config)?;
            let run_dir = a.out.join("ppo").join(format!("agent{agent}"));
            let seed = a.seed.wrapping_add(agent as u64);
            let (policy, recipe) = if method == Some(SuboptimalMethod::Checkpoint) {
                let optimal = optimal.with_context(|| {
                    format!("`{permdp}`: --method checkpoint needs the optimal return, known for gridworlds (the BFS return); use --method epsilon")
                })?;
                let band = ReturnBand::new(optimal, &config.suboptimal);
                eprintln!(
                    "training ppo in {permdp} (seed {seed}) until a checkpoint's mean return lies in [{:.3}, {:.3}]",
                    band.low, band.high
                );
                let found = runtime
                    .block_on(earliest_checkpoint_in_band(
                        permdp,
                        config,
                        seed,
                        band,
                        Some(&run_dir),
                    ))
                    .with_context(|| format!("searching a checkpoint of ppo in `{permdp}`"))?;
                let c = &found.report.checkpoint;
                eprintln!(
                    "{permdp}: checkpoint at {} env steps (iteration {}): mean return {:.3}, success rate {:.3}",
                    c.env_steps, c.iteration, c.eval.mean_return, c.eval.success_rate
                );
                reports.push(serde_json::json!(found.report));
                (found.policy, Recipe::InBand(band))
            } else {
                eprintln!(
                    "training ppo in {permdp} (seed {seed}, at most {} env steps)",
                    config.solve.max_env_steps
                );
                let solved = runtime
                    .block_on(train_until_solved(
                        permdp,
                        config,
                        seed,
                        optimal,
                        Some(&run_dir),
                    ))
                    .with_context(|| format!("training ppo in `{permdp}`"))?;
                eprintln!(
                    "{permdp}: solved after {} env steps ({:.0} s): success rate {:.3}, mean return {:.3}",
                    solved.report.env_steps,
                    solved.report.wall_s,
                    solved.report.eval.success_rate,
                    solved.report.eval.mean_return
                );
                reports.push(serde_json::json!(solved.report));
                let recipe = match method {
                    Some(_) => Recipe::Epsilon,
                    None => Recipe::AsIs,
                };
                (solved.policy, recipe)
            };
            Ok((
                Box::new(NetworkPolicy::new(policy, selection)) as Box<dyn DemoPolicy>,
                recipe,
            ))
        },
    )?;
    Ok((set, collections, reports))
}

/// The optimal return of a personalized MDP where it is known: the BFS expert's (gridworld).
fn optimal_return(permdp: &str, config: &DemosConfig) -> anyhow::Result<Option<f64>> {
    let spec = scenario_spec_with(permdp, &config.env)?;
    if !matches!(spec.kind, ScenarioKind::Grid { .. }) {
        return Ok(None);
    }
    let mut bfs = BfsPolicy::new(permdp)?;
    // Every shortest path has the same length, so one episode per env is exact.
    let plan = CollectPlan {
        episodes: 1,
        seed: 0,
        num_envs: config.envs as usize,
        epsilon: 0.0,
    };
    Ok(Some(
        evaluate_permdp(permdp, &config.env, &mut bfs, plan)?.mean_return,
    ))
}

/// The `collection.json` record: the command's settings and, per agent, the achieved return,
/// the ε search (epsilon method) or the band, the checkpoint and every recording (checkpoint
/// method); `training` holds each agent's PPO report (`--source ppo`; for the checkpoint
/// method the whole search).
fn provenance(
    a: &CollectArgs,
    config: &DemosConfig,
    method: Option<SuboptimalMethod>,
    collections: &[AgentCollection],
    training: &[serde_json::Value],
) -> serde_json::Value {
    let agents: Vec<serde_json::Value> = collections
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let m = c.demos.meta();
            serde_json::json!({
                "agent": m.agent,
                "rows": m.rows,
                "episodes": m.episodes,
                "returns": m.returns,
                "epsilon": c.search.as_ref().map_or(0.0, |s| s.epsilon),
                "search": c.search,
                "band": c.band.as_ref().map(|b| b.band),
                "recordings": c.band.as_ref().map(|b| &b.recordings),
                "checkpoint": c.band.as_ref().and_then(|_| training.get(i)).map(|r| &r["checkpoint"]),
            })
        })
        .collect();
    let quality = if method.is_some() {
        Quality::Suboptimal
    } else {
        Quality::Optimal
    };
    serde_json::json!({
        "scenario": a.scenario,
        "source": format!("{:?}", a.source).to_lowercase(),
        "quality": quality,
        "method": method,
        "episodes": a.episodes,
        "seed": a.seed,
        "config": config,
        "agents": agents,
        "training": if training.is_empty() { serde_json::Value::Null } else { serde_json::json!(training) },
    })
}

/// Writes the set and its provenance, then prints the manifest and per-agent returns.
fn write_set(out: &Path, set: &DemoSet, record: &serde_json::Value) -> anyhow::Result<()> {
    write_demo_set(out, set)?;
    write_provenance(out, record)?;
    let returns: Vec<serde_json::Value> = set
        .agents
        .iter()
        .map(|d| {
            let m = d.meta();
            serde_json::json!({"agent": m.agent, "rows": m.rows, "mean_return": m.returns.mean})
        })
        .collect();
    println!(
        "{}",
        serde_json::json!({"manifest": set.manifest(), "agents": returns})
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::config::RunConfig;
    use pegmarl_nn::{Activation, MlpSpec};
    use rand::SeedableRng;

    /// A run of `n` agents whose policies have weights of their own (seeded with `seed`).
    fn run(seed: u64, n: usize) -> JointRun {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let spec = MlpSpec {
            input: 4,
            hidden: vec![8],
            output: 5,
            activation: Activation::Tanh,
        };
        JointRun {
            chosen: None,
            dir: PathBuf::from(format!("runs/seed{seed}")),
            run: RunPolicies {
                config: RunConfig::default(),
                policies: (0..n)
                    .map(|_| Mlp::new(spec.clone(), 1.0, 1.0, &mut rng))
                    .collect(),
                version: seed,
            },
        }
    }

    /// Non-co-trained: agent i acts with run i's agent-i weights, never another run's or
    /// another agent's; co-trained: every agent with its own run's weights.
    #[test]
    fn non_co_trained_takes_agent_i_from_run_i() {
        let runs: Vec<JointRun> = (1..=3).map(|s| run(s, 3)).collect();
        let acting = joint_policies(&runs, 3).unwrap();
        for (i, policy) in acting.iter().enumerate() {
            for (k, r) in runs.iter().enumerate() {
                for (j, theirs) in r.run.policies.iter().enumerate() {
                    let same = policy.params() == theirs.params();
                    assert_eq!(same, k == i && j == i, "agent {i} vs run {k} agent {j}");
                }
            }
            assert_eq!(
                policy_fingerprint(policy),
                policy_fingerprint(&runs[i].run.policies[i])
            );
        }
        let fingerprints: std::collections::HashSet<String> =
            acting.iter().map(policy_fingerprint).collect();
        assert_eq!(fingerprints.len(), 3, "three different networks act");

        let co = joint_policies(&runs[1..2], 3).unwrap();
        for (i, policy) in co.iter().enumerate() {
            assert_eq!(policy.params(), runs[1].run.policies[i].params());
        }
    }

    #[test]
    fn policies_of_different_shapes_cannot_act_together() {
        let mut runs: Vec<JointRun> = (1..=2).map(|s| run(s, 2)).collect();
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(9);
        let wider = MlpSpec {
            input: 4,
            hidden: vec![16],
            output: 5,
            activation: Activation::Tanh,
        };
        runs[1].run.policies[1] = Mlp::new(wider, 1.0, 1.0, &mut rng);
        let err = joint_policies(&runs, 2).unwrap_err().to_string();
        assert!(err.contains("differ in shape"), "{err}");
    }
}
