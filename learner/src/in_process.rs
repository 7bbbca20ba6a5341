//! Training with the rollout workers inside the learner's process: the same [`Trainer`], fed by
//! [`RolloutWorker`]s instead of actor processes. Used by tests, by quick experiments
//! (`pegmarl train --in-process`) and wherever shared memory is not available.

use crate::metrics::{IterationMetrics, MetricsWriter};
use crate::trainer::{RolloutTimings, Trainer, TrainerError};
use pegmarl_core::policy::{ActionSelection, PolicySet, PolicyWeightsError};
use pegmarl_core::rollout::{EpisodeStats, Rollout, RolloutWorker};
use std::path::Path;
use std::time::Instant;

/// Why a local run stopped.
#[derive(Debug, thiserror::Error)]
pub enum LocalRunError {
    /// The trainer failed.
    #[error(transparent)]
    Trainer(#[from] TrainerError),
    /// An environment failed.
    #[error(transparent)]
    Env(#[from] pegmarl_core::env::EnvError),
    /// Weights could not be loaded into the workers' policies.
    #[error(transparent)]
    Weights(#[from] PolicyWeightsError),
    /// Metrics could not be written.
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsError),
}

/// Trains until the step budget is spent, `stop(trainer)` says so, or an error. Each iteration
/// every worker collects its chunk with the current policy; `on_iteration` sees every metrics
/// row (progress bars, logs) after it was written to `run_dir`'s metrics files (if given).
/// `stop` is asked before every iteration and sees the trainer with its current weights, so it
/// can evaluate them (a success criterion).
pub async fn train_local(
    trainer: &mut Trainer,
    run_dir: Option<&Path>,
    mut on_iteration: impl FnMut(&IterationMetrics),
    mut stop: impl FnMut(&Trainer) -> bool,
) -> Result<(), LocalRunError> {
    let config = trainer.config().clone();
    let spec = trainer.spec().clone();
    // One worker per chunk of the batch (`actors.chunks_per_iteration`, default
    // `actors.count`), as many envs each as an actor steps.
    let (workers, envs) = (config.actors.chunks(), config.actors.envs_per_actor);
    let steps = config.chunk_steps_per_env();
    let mut pool: Vec<(RolloutWorker, Rollout)> = (0..workers)
        .map(|w| {
            let seed = config.seed.wrapping_mul(1000).wrapping_add(u64::from(w));
            RolloutWorker::with_env(&config.scenario, &config.env, envs as usize, seed)
                .map(|worker| (worker, Rollout::new(&spec, envs as usize, steps)))
        })
        .collect::<Result<_, _>>()?;
    let mut policies = PolicySet::from_weights(
        &trainer.mappo().policy_spec(),
        spec.num_agents,
        trainer.policy_weights(),
    )?;
    let mut metrics = run_dir
        .map(|d| MetricsWriter::open(d, config.tensorboard))
        .transpose()?;
    while !trainer.finished() && !stop(trainer) {
        policies.set_weights(trainer.policy_weights())?;
        let start = Instant::now();
        let mut episodes = EpisodeStats::default();
        for (worker, rollout) in &mut pool {
            worker.collect(&mut policies, ActionSelection::Sample, rollout)?;
            episodes.merge(&rollout.episodes);
        }
        let timings = RolloutTimings {
            rollout_s: start.elapsed().as_secs_f64(),
            ..RolloutTimings::default()
        };
        let rollouts: Vec<&Rollout> = pool.iter().map(|(_, r)| r).collect();
        let mut row = trainer.iterate(&rollouts, &episodes, timings).await?;
        row.actor_ids = (0..workers).collect();
        row.batch_steps = rollouts.iter().map(|r| r.rows() as u64).sum();
        if let Some(m) = metrics.as_mut() {
            m.append(&row)?;
        }
        on_iteration(&row);
    }
    Ok(())
}
