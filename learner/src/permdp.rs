//! Single-agent PPO in a personalized MDP until it solves the task — how the paper makes
//! personalized demonstrations (DESIGN §6, collection (a)).
//!
//! The run is the learner's own [`Trainer`] in mode `mappo` on the one-agent scenario
//! `<scenario>:agent<i>`, fed by in-process rollout workers ([`train_local`]). Every
//! `solve.check_every` iterations the current policy is evaluated in fresh envs
//! (`solve.eval_episodes` episodes, each env with a fixed quota); the run stops as soon as the
//! success rate reaches `solve.success_rate` and the mean return `solve.return_fraction` of the
//! optimal return (where the caller knows one). Not solved within `solve.max_env_steps` is an
//! error.

use crate::in_process::{LocalRunError, train_local};
use crate::trainer::{Trainer, TrainerError};
use pegmarl_core::config::{DemosConfig, RunConfig};
use pegmarl_core::demo::{CollectPlan, EvalStats, NetworkPolicy, evaluate_permdp};
use pegmarl_core::env::{EnvError, scenario_spec_with};
use pegmarl_core::mode::Mode;
use pegmarl_core::policy::{ActionSelection, PolicySet, PolicyWeightsError};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Seed offset of the evaluation envs (independent of the training envs).
const EVAL_SEED_OFFSET: u64 = 0xE7A1_0000;

/// Why a personalized PPO run failed.
#[derive(Debug, thiserror::Error)]
pub enum PerMdpError {
    /// The scenario is unknown or not a personalized MDP.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The run configuration is invalid.
    #[error(transparent)]
    Config(#[from] pegmarl_core::config::ConfigError),
    /// Training failed.
    #[error(transparent)]
    Run(#[from] LocalRunError),
    /// The trainer failed (set-up or checkpoint).
    #[error(transparent)]
    Trainer(#[from] TrainerError),
    /// The weights could not be turned into a policy.
    #[error(transparent)]
    Weights(#[from] PolicyWeightsError),
    /// The step cap was reached before the success criterion.
    #[error(
        "{scenario}: not solved within {env_steps} env steps (solve.max_env_steps, per attempt of solve.attempts); last evaluation: success rate {success_rate:.3}, mean return {mean_return:.3}"
    )]
    NotSolved {
        /// The personalized MDP.
        scenario: String,
        /// Steps trained.
        env_steps: u64,
        /// Success rate of the last evaluation.
        success_rate: f64,
        /// Mean return of the last evaluation.
        mean_return: f64,
    },
    /// No evaluated checkpoint of any attempt had its mean return in the band.
    #[error(
        "{scenario}: no checkpoint with a mean return in [{low:.3}, {high:.3}] (suboptimal.band) in {attempts} runs (suboptimal.attempts, each at most suboptimal.max_env_steps, evaluated every suboptimal.check_every iterations); the closest evaluation's mean return was {closest:.3}"
    )]
    NoCheckpointInBand {
        /// The personalized MDP.
        scenario: String,
        /// Lowest accepted mean return.
        low: f64,
        /// Highest accepted mean return.
        high: f64,
        /// Runs tried.
        attempts: u32,
        /// The evaluated mean return closest to the band.
        closest: f64,
    },
}

/// A solved run: the policy and how it got there.
#[derive(Debug)]
pub struct SolvedPolicy {
    /// The policy network (one agent).
    pub policy: PolicySet,
    /// What the run took and reached.
    pub report: SolveReport,
}

/// Summary of a solved run (recorded in `collection.json`).
#[derive(Debug, Clone, Serialize)]
pub struct SolveReport {
    /// The personalized MDP.
    pub scenario: String,
    /// Seed of the solved run.
    pub seed: u64,
    /// Which attempt solved it (0 = the first).
    pub attempt: u32,
    /// Iterations trained.
    pub iterations: u64,
    /// Env steps trained.
    pub env_steps: u64,
    /// The evaluation that met the criterion.
    pub eval: EvalStats,
    /// The optimal return the criterion used, if any.
    pub optimal_return: Option<f64>,
    /// Wall-clock seconds.
    pub wall_s: f64,
}

/// Whether an evaluation meets the criterion of `config.solve`.
pub fn is_solved(config: &DemosConfig, eval: &EvalStats, optimal_return: Option<f64>) -> bool {
    let s = &config.solve;
    eval.success_rate >= s.success_rate
        && optimal_return.is_none_or(|best| eval.mean_return >= s.return_fraction * best)
}

/// The run configuration of a personalized PPO run: mode mappo on `permdp`, `config.ppo`,
/// `config.env` (the personalized MDP's task, length and start noise), one in-process worker
/// with `solve.train_envs` envs, `solve.max_env_steps` as the budget.
pub fn run_config(permdp: &str, config: &DemosConfig, seed: u64) -> RunConfig {
    let mut run = RunConfig::preset(permdp, Mode::Mappo);
    run.seed = seed;
    run.ppo = config.ppo.clone();
    run.total_env_steps = config.solve.max_env_steps;
    run.actors.count = 1;
    run.actors.envs_per_actor = config.solve.train_envs;
    run.env = config.env.clone();
    run
}

/// Seed offset between two attempts.
const ATTEMPT_SEED_STRIDE: u64 = 1000;

/// Seed and metrics directory of attempt `k` of a run with seed `seed`: `seed + 1000·k` and
/// `run_dir/attempt<k>/`.
pub(crate) fn attempt(seed: u64, run_dir: Option<&Path>, k: u32) -> (u64, Option<PathBuf>) {
    (
        seed.wrapping_add(ATTEMPT_SEED_STRIDE * u64::from(k)),
        run_dir.map(|d| d.join(format!("attempt{k}"))),
    )
}

/// Trains PPO in the personalized MDP `permdp` until the criterion of `config.solve` holds.
/// A run that reaches the step cap unsolved (sparse rewards: PPO can miss the goal entirely) is
/// started over with seed `seed + 1000·k`, up to `solve.attempts` runs in all. With `run_dir`,
/// attempt `k`'s metrics go to `run_dir/attempt<k>/` and the solved run's checkpoint
/// (`learner.ckpt`) next to them.
pub async fn train_until_solved(
    permdp: &str,
    config: &DemosConfig,
    seed: u64,
    optimal_return: Option<f64>,
    run_dir: Option<&Path>,
) -> Result<SolvedPolicy, PerMdpError> {
    let mut last_error = None;
    for k in 0..config.solve.attempts.max(1) {
        let (attempt_seed, dir) = attempt(seed, run_dir, k);
        match train_once(permdp, config, attempt_seed, optimal_return, dir.as_deref()).await {
            Ok(mut solved) => {
                solved.report.attempt = k;
                return Ok(solved);
            }
            Err(e @ PerMdpError::NotSolved { .. }) => {
                tracing::warn!(scenario = permdp, attempt = k, seed = attempt_seed, error = %e, "personalized ppo not solved, starting over");
                last_error = Some(e);
            }
            Err(e) => return Err(e),
        }
    }
    Err(last_error.expect("at least one attempt ran"))
}

/// One attempt of [`train_until_solved`].
async fn train_once(
    permdp: &str,
    config: &DemosConfig,
    seed: u64,
    optimal_return: Option<f64>,
    run_dir: Option<&Path>,
) -> Result<SolvedPolicy, PerMdpError> {
    let started = std::time::Instant::now();
    let checks = Checks {
        max_env_steps: config.solve.max_env_steps,
        every: config.solve.check_every,
        episodes: config.solve.eval_episodes,
    };
    let solved = |e: &Evaluation| is_solved(config, &e.eval, optimal_return);
    let (trainer, evaluations) =
        train_evaluated(permdp, config, seed, run_dir, checks, |_, e| solved(e)).await?;
    let last = evaluations.last();
    let Some(&Evaluation { eval, .. }) = last.filter(|e| solved(e)) else {
        return Err(PerMdpError::NotSolved {
            scenario: permdp.to_owned(),
            env_steps: trainer.env_steps(),
            success_rate: last.map_or(f64::NAN, |e| e.eval.success_rate),
            mean_return: last.map_or(f64::NAN, |e| e.eval.mean_return),
        });
    };
    if let Some(dir) = run_dir {
        trainer.save_checkpoint(&dir.join("learner.ckpt"))?;
    }
    Ok(SolvedPolicy {
        policy: policy_of(&trainer)?,
        report: SolveReport {
            scenario: permdp.to_owned(),
            seed,
            attempt: 0,
            iterations: trainer.iteration(),
            env_steps: trainer.env_steps(),
            eval,
            optimal_return,
            wall_s: started.elapsed().as_secs_f64(),
        },
    })
}

/// One evaluation of a personalized PPO run's policy: a candidate checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Evaluation {
    /// Iterations trained when it was evaluated.
    pub iteration: u64,
    /// Env steps trained when it was evaluated.
    pub env_steps: u64,
    /// What it reached.
    #[serde(flatten)]
    pub eval: EvalStats,
}

/// How long a run trains and how often and how long its policy is evaluated.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Checks {
    /// Step cap of the run.
    pub(crate) max_env_steps: u64,
    /// Iterations between evaluations.
    pub(crate) every: u32,
    /// Episodes per evaluation.
    pub(crate) episodes: u32,
}

/// The trainer of a PPO run in the personalized MDP `permdp` (refused for a joint scenario)
/// with at most `max_env_steps` steps.
fn permdp_trainer(
    permdp: &str,
    config: &DemosConfig,
    seed: u64,
    max_env_steps: u64,
) -> Result<Trainer, PerMdpError> {
    let spec = scenario_spec_with(permdp, &config.env)?;
    if !spec.is_personalized() {
        return Err(EnvError::NotPersonalized {
            scenario: permdp.to_owned(),
            what: "personalized PPO",
        }
        .into());
    }
    let mut run = run_config(permdp, config, seed);
    run.total_env_steps = max_env_steps;
    run.validate()?;
    Ok(Trainer::new(run, None)?)
}

/// A PPO run in the personalized MDP `permdp` with seed `seed` for at most
/// `checks.max_env_steps` (metrics into `run_dir`), its policy evaluated in fresh envs every `checks.every` iterations, and once more when the
/// budget ends between two checks. Stops as soon as `judge` says so (it sees the trainer with
/// the weights it evaluated). Returns the trainer as it stopped and every evaluation.
pub(crate) async fn train_evaluated(
    permdp: &str,
    config: &DemosConfig,
    seed: u64,
    run_dir: Option<&Path>,
    checks: Checks,
    mut judge: impl FnMut(&Trainer, &Evaluation) -> bool,
) -> Result<(Trainer, Vec<Evaluation>), PerMdpError> {
    let mut trainer = permdp_trainer(permdp, config, seed, checks.max_env_steps)?;
    let selection = if config.solve.greedy {
        ActionSelection::Greedy
    } else {
        ActionSelection::Sample
    };
    let plan = CollectPlan {
        episodes: checks.episodes as usize,
        seed: seed ^ EVAL_SEED_OFFSET,
        num_envs: config.envs as usize,
        epsilon: 0.0,
    };
    if let Some(dir) = run_dir {
        std::fs::create_dir_all(dir).map_err(|e| {
            LocalRunError::Metrics(crate::metrics::MetricsError {
                path: dir.to_path_buf(),
                source: e,
            })
        })?;
    }
    // 2. Train, evaluating every `checks.every` iterations until judged done.
    let every = u64::from(checks.every.max(1));
    let mut evaluations: Vec<Evaluation> = Vec::new();
    let mut failure = None;
    let mut stopped = false;
    train_local(
        &mut trainer,
        run_dir,
        |_| {},
        |t| {
            if t.iteration() == 0 || t.iteration() % every != 0 {
                return false;
            }
            match evaluation(t, permdp, selection, plan) {
                Ok(e) => {
                    evaluations.push(e);
                    stopped = judge(t, &e);
                    stopped
                }
                // Stop and report the error below.
                Err(e) => {
                    failure = Some(e);
                    true
                }
            }
        },
    )
    .await?;
    if let Some(e) = failure {
        return Err(e);
    }
    // 3. The budget ran out after the last check: the final policy gets its evaluation too.
    if !stopped
        && evaluations
            .last()
            .is_none_or(|e| e.iteration != trainer.iteration())
    {
        let e = evaluation(&trainer, permdp, selection, plan)?;
        evaluations.push(e);
        judge(&trainer, &e);
    }
    Ok((trainer, evaluations))
}

/// The trainer's current policy network.
pub(crate) fn policy_of(trainer: &Trainer) -> Result<PolicySet, PerMdpError> {
    Ok(PolicySet::from_weights(
        &trainer.mappo().policy_spec(),
        1,
        trainer.policy_weights(),
    )?)
}

/// [`evaluate`], logged and stamped with the trainer's progress.
fn evaluation(
    trainer: &Trainer,
    permdp: &str,
    selection: ActionSelection,
    plan: CollectPlan,
) -> Result<Evaluation, PerMdpError> {
    let e = Evaluation {
        iteration: trainer.iteration(),
        env_steps: trainer.env_steps(),
        eval: evaluate(trainer, permdp, selection, plan)?,
    };
    tracing::info!(
        scenario = permdp,
        iteration = e.iteration,
        env_steps = e.env_steps,
        success_rate = e.eval.success_rate,
        mean_return = e.eval.mean_return,
        "personalized ppo evaluation"
    );
    Ok(e)
}

/// Evaluates the trainer's current policy in fresh envs of `permdp`.
fn evaluate(
    trainer: &Trainer,
    permdp: &str,
    selection: ActionSelection,
    plan: CollectPlan,
) -> Result<EvalStats, PerMdpError> {
    let mut policy = NetworkPolicy::new(policy_of(trainer)?, selection);
    Ok(evaluate_permdp(
        permdp,
        &trainer.config().env,
        &mut policy,
        plan,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::config::SolveConfig;

    fn eval(success_rate: f64, mean_return: f64) -> EvalStats {
        EvalStats {
            episodes: 100,
            mean_return,
            success_rate,
        }
    }

    #[test]
    fn criterion_needs_both_success_and_return() {
        let c = DemosConfig::default();
        assert!(is_solved(&c, &eval(0.95, 7.6), Some(8.38)));
        assert!(!is_solved(&c, &eval(0.94, 8.38), Some(8.38)));
        // 0.9 × 8.38 = 7.542.
        assert!(!is_solved(&c, &eval(1.0, 7.5), Some(8.38)));
        assert!(is_solved(&c, &eval(1.0, 0.1), None));
    }

    #[test]
    fn run_config_is_single_agent_mappo_with_the_cap() {
        let c = DemosConfig {
            solve: SolveConfig {
                max_env_steps: 12345,
                train_envs: 8,
                ..SolveConfig::default()
            },
            ..DemosConfig::default()
        };
        let r = run_config("lava-4:agent2", &c, 9);
        assert_eq!(r.mode, Mode::Mappo);
        assert_eq!((r.total_env_steps, r.seed), (12345, 9));
        assert_eq!((r.actors.count, r.actors.envs_per_actor), (1, 8));
        assert_eq!(r.env, c.env);
        r.validate().unwrap();
    }

    /// A tiny run on the shortest personalized task (door-easy green: 8 moves to the right).
    /// The buffer is small and the criterion loose, so it finishes in a few seconds.
    #[tokio::test]
    async fn door_easy_green_is_solved_on_a_small_budget() {
        let mut c = DemosConfig::default();
        c.ppo.buffer_steps = 1024;
        c.ppo.lr = 3e-3;
        c.solve = SolveConfig {
            success_rate: 0.9,
            return_fraction: 0.8,
            eval_episodes: 20,
            check_every: 2,
            max_env_steps: 400_000,
            greedy: true,
            train_envs: 16,
            attempts: 1,
        };
        let dir = tempfile::tempdir().unwrap();
        let solved = train_until_solved("door-easy:agent1", &c, 1, Some(9.28), Some(dir.path()))
            .await
            .unwrap();
        assert!(
            solved.report.eval.success_rate >= 0.9,
            "{:?}",
            solved.report
        );
        assert!(solved.report.env_steps <= 400_000);
        assert_eq!(solved.report.attempt, 0);
        assert!(dir.path().join("attempt0/learner.ckpt").exists());
        assert!(dir.path().join("attempt0/metrics.csv").exists());
        // The step cap is an error naming the field.
        c.solve.max_env_steps = 1024;
        c.solve.check_every = 1;
        c.solve.success_rate = 1.0;
        c.solve.return_fraction = 1.0;
        c.solve.attempts = 2;
        let e = train_until_solved("door-easy:agent1", &c, 1, Some(9.28), Some(dir.path()))
            .await
            .unwrap_err();
        assert!(matches!(e, PerMdpError::NotSolved { .. }), "{e}");
        assert!(e.to_string().contains("solve.max_env_steps"), "{e}");
        // Both attempts ran, each in its own directory.
        assert!(dir.path().join("attempt1/metrics.csv").exists());
    }
}
