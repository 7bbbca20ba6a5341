//! Suboptimal personalized demonstrations the paper's way (Section 5, Appendix
//! "Demonstrations"): the policy of an **earlier checkpoint** of the single-agent RL run in the
//! agent's personalized MDP — the earliest whose mean return lies in the band around half the
//! optimal one (`[suboptimal]`, [`ReturnBand`]).
//!
//! The run is [`crate::permdp`]'s: the learner's own trainer in mode `mappo` on
//! `<scenario>:agent<i>`, its policy evaluated every `suboptimal.check_every` iterations on
//! `suboptimal.search_episodes` fresh episodes (sampled actions unless `solve.greedy`). The
//! first evaluation inside the band stops the run and is the checkpoint. A run that gets past
//! the band without an evaluation in it (solved by the `[solve]` criterion, so it will not come
//! back) or spends `suboptimal.max_env_steps` starts over with a new seed,
//! `suboptimal.attempts` runs in all. Every evaluation of every attempt is kept for
//! `collection.json`.

use crate::permdp::{
    Checks, Evaluation, PerMdpError, attempt, is_solved, policy_of, train_evaluated,
};
use pegmarl_core::config::DemosConfig;
use pegmarl_core::demo::ReturnBand;
use pegmarl_core::policy::PolicySet;
use serde::Serialize;
use std::path::Path;

/// How one run of the search ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SearchOutcome {
    /// An evaluation lay in the band: the run stopped there.
    InBand,
    /// The run was solved (`[solve]`) before any evaluation lay in the band.
    SolvedBeforeBand,
    /// The step cap came first.
    BudgetSpent,
}

/// One run of the search.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SearchAttempt {
    /// Its seed.
    pub seed: u64,
    /// How it ended.
    pub outcome: SearchOutcome,
    /// Every evaluation, in order.
    pub evaluations: Vec<Evaluation>,
}

/// The chosen checkpoint and the whole search (recorded in `collection.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckpointReport {
    /// The personalized MDP.
    pub scenario: String,
    /// The band searched.
    pub band: ReturnBand,
    /// Which attempt found it (0 = the first).
    pub attempt: u32,
    /// The run's seed.
    pub seed: u64,
    /// The checkpoint: iterations and env steps trained, its evaluation.
    pub checkpoint: Evaluation,
    /// Every run of the search.
    pub attempts: Vec<SearchAttempt>,
    /// Wall-clock seconds of the whole search.
    pub wall_s: f64,
}

/// The checkpoint's policy and the report.
#[derive(Debug)]
pub struct BandCheckpoint {
    /// The policy network of the checkpoint (one agent).
    pub policy: PolicySet,
    /// How it was found.
    pub report: CheckpointReport,
}

/// Trains PPO in the personalized MDP `permdp` (seed `seed`, attempt `k` with `seed + 1000·k`)
/// until an evaluation's mean return lies in `band`; returns that checkpoint. With `run_dir`,
/// attempt `k`'s metrics go to `run_dir/attempt<k>/` and the checkpoint (`learner.ckpt`) next
/// to the run that found it.
///
/// # Errors
/// [`PerMdpError::NoCheckpointInBand`] when no attempt had an evaluation in the band.
pub async fn earliest_checkpoint_in_band(
    permdp: &str,
    config: &DemosConfig,
    seed: u64,
    band: ReturnBand,
    run_dir: Option<&Path>,
) -> Result<BandCheckpoint, PerMdpError> {
    let started = std::time::Instant::now();
    let checks = Checks {
        max_env_steps: config.suboptimal.max_env_steps,
        every: config.suboptimal.check_every,
        episodes: config.suboptimal.search_episodes,
    };
    let past_band = |e: &Evaluation| is_solved(config, &e.eval, Some(band.optimal_return));
    let mut attempts = Vec::new();
    for k in 0..config.suboptimal.attempts.max(1) {
        let (attempt_seed, dir) = attempt(seed, run_dir, k);
        let (trainer, evaluations) = train_evaluated(
            permdp,
            config,
            attempt_seed,
            dir.as_deref(),
            checks,
            |_, e| band.contains(e.eval.mean_return) || past_band(e),
        )
        .await?;
        let last = evaluations.last().copied();
        let outcome = match last {
            Some(e) if band.contains(e.eval.mean_return) => SearchOutcome::InBand,
            Some(e) if past_band(&e) => SearchOutcome::SolvedBeforeBand,
            _ => SearchOutcome::BudgetSpent,
        };
        attempts.push(SearchAttempt {
            seed: attempt_seed,
            outcome,
            evaluations,
        });
        match (outcome, last) {
            (SearchOutcome::InBand, Some(checkpoint)) => {
                if let Some(dir) = &dir {
                    trainer.save_checkpoint(&dir.join("learner.ckpt"))?;
                }
                tracing::info!(
                    scenario = permdp,
                    attempt = k,
                    iteration = checkpoint.iteration,
                    env_steps = checkpoint.env_steps,
                    mean_return = checkpoint.eval.mean_return,
                    "checkpoint in the band"
                );
                return Ok(BandCheckpoint {
                    policy: policy_of(&trainer)?,
                    report: CheckpointReport {
                        scenario: permdp.to_owned(),
                        band,
                        attempt: k,
                        seed: attempt_seed,
                        checkpoint,
                        attempts,
                        wall_s: started.elapsed().as_secs_f64(),
                    },
                });
            }
            _ => {
                tracing::warn!(scenario = permdp, attempt = k, seed = attempt_seed, outcome = ?outcome, "no checkpoint in the band, starting over")
            }
        }
    }
    Err(PerMdpError::NoCheckpointInBand {
        scenario: permdp.to_owned(),
        low: band.low,
        high: band.high,
        attempts: attempts.len() as u32,
        closest: closest_return(&attempts, &band),
    })
}

/// The evaluated mean return closest to the band (`NaN` without evaluations).
fn closest_return(attempts: &[SearchAttempt], band: &ReturnBand) -> f64 {
    let distance = |r: f64| (band.low - r).max(r - band.high).max(0.0);
    attempts
        .iter()
        .flat_map(|a| &a.evaluations)
        .map(|e| e.eval.mean_return)
        .min_by(|a, b| distance(*a).total_cmp(&distance(*b)))
        .unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::config::{SolveConfig, SuboptimalConfig};

    /// door-easy green (8 moves through the gap at (0, 7), BFS return 9.28) on a small budget: the search
    /// stops at the first evaluation in the band, and every earlier one is outside it.
    #[tokio::test]
    async fn the_first_evaluation_in_the_band_is_the_checkpoint() {
        let mut c = DemosConfig::default();
        c.ppo.buffer_steps = 1024;
        c.ppo.lr = 3e-3;
        c.solve = SolveConfig {
            train_envs: 16,
            ..SolveConfig::default()
        };
        c.suboptimal = SuboptimalConfig {
            search_episodes: 40,
            max_env_steps: 400_000,
            attempts: 2,
            ..SuboptimalConfig::default()
        };
        let band = ReturnBand::new(9.28, &c.suboptimal);
        let dir = tempfile::tempdir().unwrap();
        let found = earliest_checkpoint_in_band("door-easy:agent1", &c, 2, band, Some(dir.path()))
            .await
            .unwrap();
        let r = &found.report;
        assert!(band.contains(r.checkpoint.eval.mean_return), "{r:?}");
        let run = r.attempts.last().unwrap();
        assert_eq!(run.outcome, SearchOutcome::InBand);
        assert_eq!(run.evaluations.last(), Some(&r.checkpoint));
        let earlier = &run.evaluations[..run.evaluations.len() - 1];
        assert!(
            earlier.iter().all(|e| !band.contains(e.eval.mean_return)),
            "{r:?}"
        );
        // Evaluated every iteration: the checkpoint's iteration is its position.
        assert_eq!(r.checkpoint.iteration, run.evaluations.len() as u64);
        assert_eq!(r.checkpoint.env_steps, 1024 * r.checkpoint.iteration);
        let ckpt = dir
            .path()
            .join(format!("attempt{}/learner.ckpt", r.attempt));
        assert!(ckpt.exists());
        assert_eq!(found.policy.num_agents(), 1);
    }

    #[test]
    fn closest_return_measures_the_distance_to_the_band() {
        let band = ReturnBand::new(10.0, &SuboptimalConfig::default());
        let eval = |r| Evaluation {
            iteration: 1,
            env_steps: 1,
            eval: pegmarl_core::demo::EvalStats {
                episodes: 1,
                mean_return: r,
                success_rate: 0.0,
            },
        };
        let attempts = [SearchAttempt {
            seed: 1,
            outcome: SearchOutcome::BudgetSpent,
            evaluations: vec![eval(0.5), eval(7.0), eval(3.5)],
        }];
        // Band [4, 6]: 3.5 is 0.5 away, 7 is 1 away.
        assert_eq!(closest_return(&attempts, &band), 3.5);
        assert!(closest_return(&[], &band).is_nan());
    }
}
