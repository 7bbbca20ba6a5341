//! The learner's iteration, independent of where rollouts come from: discriminator update and
//! shaped rewards (unless mode = mappo), GAE and PPO for every agent, metrics, checkpoints.
//!
//! The learner process feeds it rollouts received over iceoryx2; tests and experiments may feed
//! it rollouts collected in-process — the training code is the same.

use crate::discriminator_client::{DiscriminatorClient, ShapingError};
use crate::mappo::Mappo;
use crate::metrics::IterationMetrics;
use crate::ppo::update::UpdateStats;
use crate::shaping::Shaper;
use pegmarl_core::checkpoint::{Checkpoint, CheckpointError};
use pegmarl_core::config::RunConfig;
use pegmarl_core::env::{EnvError, ScenarioSpec, scenario_spec_with};
use pegmarl_core::rollout::{EpisodeStats, Rollout};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::path::Path;
use std::time::Instant;

/// Name of agent `agent`'s policy network in a learner checkpoint (evaluation reads it).
pub fn policy_section(agent: usize) -> String {
    format!("agent{agent}/policy")
}

/// Checkpoint kind written by the learner.
pub const CHECKPOINT_KIND: &str = "pegmarl-learner";

/// Why an iteration or the trainer's set-up failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainerError {
    /// The scenario is unknown.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The discriminator service failed or does not match.
    #[error(transparent)]
    Shaping(#[from] ShapingError),
    /// A checkpoint could not be written or restored.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The mode needs a discriminator service but none was given.
    #[error("mode {0} needs a discriminator service endpoint")]
    NoDiscriminator(pegmarl_core::mode::Mode),
    /// A checkpoint belongs to another run configuration.
    #[error("checkpoint {path} does not fit this run: {reason}")]
    CheckpointMismatch {
        /// The file.
        path: String,
        /// What differs.
        reason: String,
    },
    /// Every PPO step of every agent was skipped for `ppo.max_skipped_iterations` iterations
    /// in a row: the rollouts or rewards give only non-finite losses or exploding gradients.
    #[error(
        "every PPO step of the last {iterations} iterations was skipped (non-finite loss or gradient norm above ppo.skip_grad_norm = {limit}): the rollouts or shaped rewards cannot be learned from; see the WARN lines of the learner log"
    )]
    Poisoned {
        /// The consecutive iterations.
        iterations: u32,
        /// `ppo.skip_grad_norm`.
        limit: f64,
    },
    /// A network holds a non-finite value; no checkpoint is written with one.
    #[error("refusing to checkpoint: {section} holds a non-finite value at index {index}")]
    NonFiniteWeights {
        /// The checkpoint section.
        section: String,
        /// Index of the first non-finite parameter.
        index: usize,
    },
}

/// Wall-time the caller spent producing an iteration's rollouts.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RolloutTimings {
    /// Seconds collecting (or waiting for) rollouts.
    pub rollout_s: f64,
    /// Seconds receiving and validating chunks.
    pub transport_s: f64,
    /// Chunks accepted for this iteration.
    pub chunks_accepted: u64,
    /// Chunks rejected while collecting this iteration.
    pub chunks_rejected: u64,
}

/// MAPPO with the optional discriminator service, one iteration at a time.
#[derive(Debug)]
pub struct Trainer {
    config: RunConfig,
    spec: ScenarioSpec,
    mappo: Mappo,
    shaper: Shaper,
    rng: Xoshiro256PlusPlus,
    iteration: u64,
    env_steps: u64,
    wall_offset_s: f64,
    started: Instant,
    weights: Vec<f32>,
    /// Whether to ask the service to checkpoint with the learner (off once it said it cannot).
    discriminator_checkpoints: bool,
    /// Consecutive iterations whose every PPO step was skipped.
    skipped_iterations: u32,
}

impl Trainer {
    /// Fresh networks for `config.scenario`. `discriminator` is required unless mode = mappo.
    pub fn new(
        config: RunConfig,
        discriminator: Option<DiscriminatorClient>,
    ) -> Result<Self, TrainerError> {
        if config.mode.uses_discriminator() && discriminator.is_none() {
            return Err(TrainerError::NoDiscriminator(config.mode));
        }
        let spec = scenario_spec_with(&config.scenario, &config.env)?;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(config.seed);
        let mappo = Mappo::new(&spec, &config.ppo, &mut rng);
        let mut weights = Vec::new();
        mappo.write_policy_weights(&mut weights);
        let shaper = Shaper::new(discriminator, config.mode, config.discriminator.shaping_lag);
        Ok(Trainer {
            config,
            spec,
            mappo,
            shaper,
            rng,
            iteration: 0,
            env_steps: 0,
            wall_offset_s: 0.0,
            started: Instant::now(),
            weights,
            discriminator_checkpoints: true,
            skipped_iterations: 0,
        })
    }

    /// The scenario's dimensions.
    pub fn spec(&self) -> &ScenarioSpec {
        &self.spec
    }

    /// The run configuration.
    pub fn config(&self) -> &RunConfig {
        &self.config
    }

    /// Discriminator-service calls repeated because the service was unreachable (0 without
    /// a service).
    pub fn discriminator_retries(&self) -> u64 {
        self.shaper.retries()
    }

    /// The MAPPO networks.
    pub fn mappo(&self) -> &Mappo {
        &self.mappo
    }

    /// Iterations done; also the version of the current policy weights (0 = initial).
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    /// Environment steps trained on so far.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Whether the configured step budget is spent.
    pub fn finished(&self) -> bool {
        self.env_steps >= self.config.total_env_steps
    }

    /// The current policies as the broadcast weight vector (version [`Self::iteration`]).
    pub fn policy_weights(&self) -> &[f32] {
        &self.weights
    }

    /// One iteration on `rollouts` (all collected with the current policy). `episodes` are the
    /// episodes that ended while collecting them.
    pub async fn iterate(
        &mut self,
        rollouts: &[&Rollout],
        episodes: &EpisodeStats,
        timings: RolloutTimings,
    ) -> Result<IterationMetrics, TrainerError> {
        let iteration_start = Instant::now();
        let steps: u64 = rollouts.iter().map(|r| r.rows() as u64).sum();

        let disc_start = Instant::now();
        let (rewards, disc) = self.shaper.rewards(rollouts).await?;
        let discriminator_s = disc_start.elapsed().as_secs_f64();

        let ppo_start = Instant::now();
        let stats = self.mappo.update(rollouts, &rewards, &mut self.rng).mean();
        self.mappo.write_policy_weights(&mut self.weights);
        let ppo_s = ppo_start.elapsed().as_secs_f64();
        self.count_skips(&stats)?;

        self.iteration += 1;
        self.env_steps += steps;
        let iteration_s = timings.rollout_s + iteration_start.elapsed().as_secs_f64();
        let mut m = IterationMetrics::empty(self.iteration);
        m.env_steps = self.env_steps;
        m.wall_s = self.wall_offset_s + self.started.elapsed().as_secs_f64();
        m.mean_return = episodes.mean_return();
        m.success_rate = episodes.success_rate();
        m.collisions_per_episode = episodes.collisions_per_episode();
        m.episodes = episodes.count;
        m.env_steps_per_s = steps as f64 / iteration_s.max(1e-9);
        m.set_ppo(&stats);
        m.train_reward_mean = rewards.mean();
        if let Some(d) = disc {
            m.set_discriminator(&d);
        }
        m.rollout_s = timings.rollout_s;
        m.transport_s = timings.transport_s;
        m.discriminator_s = discriminator_s;
        m.ppo_s = ppo_s;
        m.chunks_accepted = timings.chunks_accepted;
        m.chunks_rejected = timings.chunks_rejected;
        tracing::info!(
            iteration = m.iteration,
            env_steps = m.env_steps,
            mean_return = m.mean_return,
            success_rate = m.success_rate,
            entropy = m.entropy,
            approx_kl = m.approx_kl,
            steps_per_s = m.env_steps_per_s,
            "iteration done"
        );
        Ok(m)
    }

    /// Counts an update whose every step was skipped; fails once
    /// `ppo.max_skipped_iterations` of them come in a row.
    fn count_skips(&mut self, stats: &UpdateStats) -> Result<(), TrainerError> {
        if !stats.all_skipped() {
            self.skipped_iterations = 0;
            return Ok(());
        }
        self.skipped_iterations += 1;
        tracing::warn!(
            iteration = self.iteration + 1,
            consecutive = self.skipped_iterations,
            "every PPO step of this iteration was skipped"
        );
        if self.skipped_iterations >= self.config.ppo.max_skipped_iterations {
            return Err(TrainerError::Poisoned {
                iterations: self.skipped_iterations,
                limit: self.config.ppo.skip_grad_norm,
            });
        }
        Ok(())
    }

    /// Writes every agent's networks and optimiser state, the counters and the RNG seed stream
    /// position to `path` atomically. Refuses (and writes nothing) if any network holds a
    /// non-finite value, so a checkpoint can always be resumed.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), TrainerError> {
        for (a, nets) in self.mappo.agents().iter().enumerate() {
            for (section, params) in [
                (policy_section(a), nets.policy.params()),
                (format!("agent{a}/critic"), nets.critic.params()),
            ] {
                if let Some(index) = params.iter().position(|v| !v.is_finite()) {
                    return Err(TrainerError::NonFiniteWeights { section, index });
                }
            }
        }
        let meta = serde_json::json!({
            "scenario": self.config.scenario,
            "mode": self.config.mode.as_str(),
            "seed": self.config.seed,
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "wall_s": self.wall_offset_s + self.started.elapsed().as_secs_f64(),
        });
        let mut ckpt = Checkpoint::new(CHECKPOINT_KIND, self.iteration, meta.to_string());
        for (a, nets) in self.mappo.agents().iter().enumerate() {
            ckpt.insert_mlp(policy_section(a), &nets.policy)?;
            ckpt.insert_mlp(format!("agent{a}/critic"), &nets.critic)?;
            ckpt.insert_adam(&format!("agent{a}/policy_adam"), &nets.policy_opt)?;
            ckpt.insert_adam(&format!("agent{a}/critic_adam"), &nets.critic_opt)?;
        }
        ckpt.write_atomic(path)?;
        Ok(())
    }

    /// Asks the discriminator service (if any) to checkpoint too, right after
    /// [`Self::save_checkpoint`], so that both restart from the same iteration. Not fatal: a
    /// service without a checkpoint directory, or one that is unreachable, is logged (the
    /// former once; the trainer stops asking it).
    pub async fn checkpoint_discriminator(&mut self) {
        if !self.discriminator_checkpoints {
            return;
        }
        // The service checkpoints after it has trained on every iteration handed to it.
        let client = match self.shaper.settled_client().await {
            Ok(Some(client)) => client,
            Ok(None) => return,
            Err(e) => {
                tracing::warn!(error = %e, "discriminator service update failed before its checkpoint");
                return;
            }
        };
        match client.checkpoint().await {
            Ok(model_version) => {
                tracing::debug!(model_version, "discriminator service checkpointed");
            }
            Err(ShapingError::Rpc { status, .. })
                if status.code() == pegmarl_proto::tonic::Code::FailedPrecondition =>
            {
                tracing::warn!(
                    reason = status.message(),
                    "the discriminator service keeps no checkpoints; a restarted service starts afresh"
                );
                self.discriminator_checkpoints = false;
            }
            Err(e) => tracing::warn!(error = %e, "discriminator service checkpoint failed"),
        }
    }

    /// Restores networks, optimiser states and counters from a checkpoint of the same scenario
    /// and network shapes. The RNG restarts from a stream derived from the iteration, so a
    /// resumed run is reproducible from its checkpoint.
    pub fn restore_checkpoint(&mut self, path: &Path) -> Result<(), TrainerError> {
        let ckpt = Checkpoint::read(path)?;
        let mismatch = |reason: String| TrainerError::CheckpointMismatch {
            path: path.display().to_string(),
            reason,
        };
        let meta: serde_json::Value = serde_json::from_str(&ckpt.meta)
            .map_err(|e| mismatch(format!("metadata is not JSON: {e}")))?;
        if meta["scenario"] != self.config.scenario.as_str() {
            return Err(mismatch(format!(
                "scenario {} vs {}",
                meta["scenario"], self.config.scenario
            )));
        }
        let iteration = meta["iteration"]
            .as_u64()
            .ok_or_else(|| mismatch("metadata lacks `iteration`".into()))?;
        let env_steps = meta["env_steps"]
            .as_u64()
            .ok_or_else(|| mismatch("metadata lacks `env_steps`".into()))?;
        let wall_s = meta["wall_s"].as_f64().unwrap_or(0.0);
        let mut restored = Vec::new();
        for (a, nets) in self.mappo.agents().iter().enumerate() {
            let policy = ckpt.mlp(&policy_section(a), nets.policy.spec())?;
            let critic = ckpt.mlp(&format!("agent{a}/critic"), nets.critic.spec())?;
            let policy_opt = ckpt.adam(&format!("agent{a}/policy_adam"), policy.num_params())?;
            let critic_opt = ckpt.adam(&format!("agent{a}/critic_adam"), critic.num_params())?;
            restored.push((policy, critic, policy_opt, critic_opt));
        }
        for (nets, (policy, critic, policy_opt, critic_opt)) in
            self.mappo.agents_mut().iter_mut().zip(restored)
        {
            nets.policy = policy;
            nets.critic = critic;
            nets.policy_opt = policy_opt;
            nets.critic_opt = critic_opt;
        }
        self.iteration = iteration;
        self.env_steps = env_steps;
        self.wall_offset_s = wall_s;
        self.started = Instant::now();
        self.rng = Xoshiro256PlusPlus::seed_from_u64(
            self.config.seed ^ iteration.wrapping_mul(0x9e37_79b9_7f4a_7c15),
        );
        self.mappo.write_policy_weights(&mut self.weights);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::mode::Mode;
    use pegmarl_core::policy::{ActionSelection, PolicySet};
    use pegmarl_core::rollout::RolloutWorker;

    async fn iterate_on(
        trainer: &mut Trainer,
        rollout: &Rollout,
    ) -> Result<IterationMetrics, TrainerError> {
        let timings = RolloutTimings::default();
        trainer
            .iterate(&[rollout], &EpisodeStats::default(), timings)
            .await
    }

    /// A chunk-poisoned run: rewards of 1e15 (finite) make every PPO step's critic gradient
    /// explode; each iteration is skipped and counted, weights stay finite (a checkpoint can be
    /// written), and after `ppo.max_skipped_iterations` such iterations the trainer stops with
    /// the reason.
    #[tokio::test]
    async fn a_run_fed_only_unlearnable_rewards_stops_with_the_reason() {
        let mut config = RunConfig::preset("lava-2", Mode::Mappo);
        config.ppo.max_skipped_iterations = 3;
        let mut trainer = Trainer::new(config.clone(), None).unwrap();
        let spec = trainer.spec().clone();
        let mut worker = RolloutWorker::new("lava-2", 4, 1).unwrap();
        let mut policies = PolicySet::from_weights(
            &trainer.mappo().policy_spec(),
            spec.num_agents,
            trainer.policy_weights(),
        )
        .unwrap();
        let mut rollout = Rollout::new(&spec, 4, 64);
        worker
            .collect(&mut policies, ActionSelection::Sample, &mut rollout)
            .unwrap();
        rollout.rewards.fill(1e15);
        let steps = u64::from(config.ppo.epochs * config.ppo.minibatches) * 2;
        let dir = tempfile::tempdir().unwrap();
        for _ in 0..2 {
            let m = iterate_on(&mut trainer, &rollout).await.unwrap();
            assert_eq!(m.ppo_skipped_steps, steps, "both agents' steps skipped");
            trainer.save_checkpoint(&dir.path().join("c.ckpt")).unwrap();
        }
        let err = iterate_on(&mut trainer, &rollout).await.unwrap_err();
        assert!(
            matches!(err, TrainerError::Poisoned { iterations: 3, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("ppo.skip_grad_norm"), "{err}");
        // Sane rewards again: the trainer learns (nothing skipped) and the count restarts.
        rollout.rewards.fill(0.0);
        let m = iterate_on(&mut trainer, &rollout).await.unwrap();
        assert_eq!(m.ppo_skipped_steps, 0);
    }
}
