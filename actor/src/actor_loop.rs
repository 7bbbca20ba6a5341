//! One actor's state across iterations and the steps of its loop: wait for newer weights (or
//! a new split of their chunks) → collect a chunk → deliver it (retrying while no learner takes
//! it) → record, as many chunks as the learner's [`Demand`] asks of this actor for the weights.
//!
//! [`Demand`]: pegmarl_transport::Demand

use crate::id_lock::ActorIdLock;
use crate::link::{Link, LinkError};
use crate::{ActorError, ActorReport};
use pegmarl_core::config::ValidConfig;
use pegmarl_core::env::{ScenarioSpec, scenario_spec_with};
use pegmarl_core::policy::{ActionSelection, PolicySet};
use pegmarl_core::rollout::{Rollout, RolloutWorker};
use pegmarl_nn::MlpSpec;
use pegmarl_transport::{
    ChunkFlags, ChunkQuota, EpisodeSummary, OutgoingChunk, PolicyStamp, TransportError,
    rollout_chunk,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long one wait for new weights blocks before the stop flag is checked again.
const STOP_CHECK: Duration = Duration::from_millis(200);

/// Weight vectors rejected before any fit after which an actor gives up: its config is not
/// the learner's (≈ 10 s: a waiting actor gets the learner's weights again every second).
pub(crate) const MAX_REJECTED_BEFORE_FIT: u64 = 10;

/// Shortest wait for weights after which an actor subscribes again.
const RESUBSCRIBE_MIN: Duration = Duration::from_secs(1);

/// How a chunk's delivery ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Delivery {
    /// A learner took the chunk.
    Taken,
    /// The actor was stopped while no learner took it.
    Stopped,
    /// While no learner took it, the learner's final weights came: the run is over.
    RunFinished,
}

/// An actor between iterations: its environments, rollout buffer, policies and link.
pub(crate) struct ActorLoop<'a> {
    config: &'a ValidConfig,
    actor_id: u32,
    spec: ScenarioSpec,
    mlp: MlpSpec,
    worker: RolloutWorker,
    rollout: Rollout,
    link: Link,
    policies: Option<PolicySet>,
    payload: Vec<f32>,
    /// The weights (and revision of their demand) last received: the actor waits for newer
    /// ones, or any from a restarted learner (which waits for chunks of its checkpoint's
    /// version, possibly ones this actor already delivered to its predecessor).
    last_seen: Option<PolicyStamp>,
    /// Chunks the learner asks of this actor with the loaded weights.
    quota: u32,
    /// Chunks delivered with the loaded weights.
    delivered_with_these: u32,
    /// A subscriber that joined while the learner was being created can miss its hand-over of
    /// the weights; one that has waited this long without any re-subscribes (a new join
    /// announcement the learner answers).
    resubscribe_after: Duration,
    waiting_since: Instant,
    pub(crate) report: ActorReport,
    /// This actor's id, held for as long as it runs.
    _id: ActorIdLock,
}

impl<'a> ActorLoop<'a> {
    /// Checks the actor id against the (already checked) config, builds the envs (seeded per actor) and opens the link.
    pub(crate) fn start(
        config: &'a ValidConfig,
        actor_id: u32,
        runtime: Option<&tokio::runtime::Handle>,
    ) -> Result<Self, ActorError> {
        if actor_id >= config.actors.max_ids() {
            return Err(ActorError::ActorId {
                id: actor_id,
                max: config.actors.max_ids(),
            });
        }
        // Before anything reaches the learner: a second live actor with this id stops here.
        let id = ActorIdLock::acquire(&config.transport, actor_id)?;
        let spec = scenario_spec_with(&config.scenario, &config.env)?;
        let envs = config.actors.envs_per_actor as usize;
        let steps = config.chunk_steps_per_env();
        // Every actor explores differently; a restarted actor continues with fresh episodes.
        let seed = config
            .seed
            .wrapping_mul(0x9e37_79b9)
            .wrapping_add(u64::from(actor_id));
        let worker = RolloutWorker::with_env(&config.scenario, &config.env, envs, seed)?;
        let rollout = Rollout::new(&spec, envs, steps);
        let mlp = config.ppo.policy_spec(spec.obs_dim, spec.num_actions);
        let num_params = spec.num_agents * mlp.num_params();
        let max_dims = rollout_chunk::dims_of(&rollout);
        let link = Link::open(config, actor_id, max_dims, num_params, runtime)?;
        tracing::info!(actor_id, scenario = %config.scenario, envs, steps_per_env = steps, route = link.route(), "actor started");
        Ok(ActorLoop {
            config,
            actor_id,
            spec,
            mlp,
            worker,
            rollout,
            link,
            policies: None,
            payload: Vec::new(),
            last_seen: None,
            quota: 0,
            delivered_with_these: 0,
            resubscribe_after: Duration::from_millis(config.transport.actor_timeout_ms)
                .max(RESUBSCRIBE_MIN),
            waiting_since: Instant::now(),
            report: ActorReport::default(),
            _id: id,
        })
    }

    /// Waits up to [`STOP_CHECK`] for weights newer than the last ones seen (or the same with
    /// a new split of their chunks), loads them into the policies when they are new, and takes
    /// this actor's quota from their demand; `None` when none came (after re-subscribing if
    /// the wait grew too long).
    pub(crate) fn wait_for_weights(&mut self) -> Result<Option<PolicyStamp>, ActorError> {
        let Some((stamp, demand, weights)) = self
            .link
            .wait_for_newer(self.last_seen.as_ref(), STOP_CHECK)?
        else {
            self.give_up_if_nothing_fits()?;
            self.resubscribe_if_waited_too_long()?;
            return Ok(None);
        };
        // The loaded weights again with a new split of their chunks, or weights to load.
        let new_weights =
            self.policies.is_none() || !self.last_seen.is_some_and(|l| l.same_weights(&stamp));
        self.last_seen = Some(stamp);
        if new_weights {
            self.delivered_with_these = 0;
        }
        self.quota = match demand.quota_of(self.actor_id) {
            ChunkQuota::Chunks(n) => n,
            // Not counted by the learner (new, or dropped while it went on delivering): one
            // chunk more makes it count again.
            ChunkQuota::Join => self.delivered_with_these + 1,
        };
        if new_weights {
            match self.policies.as_mut() {
                Some(p) => p.set_weights(weights)?,
                None => {
                    self.policies = Some(PolicySet::from_weights(
                        &self.mlp,
                        self.spec.num_agents,
                        weights,
                    )?)
                }
            }
        }
        Ok(Some(stamp))
    }

    /// Before any weights fit: an error once [`MAX_REJECTED_BEFORE_FIT`] were rejected, naming
    /// what this actor runs (the rejection names what the learner sent).
    fn give_up_if_nothing_fits(&self) -> Result<(), ActorError> {
        let counters = self.link.policy_counters();
        if self.policies.is_some()
            || counters.accepted > 0
            || counters.rejected < MAX_REJECTED_BEFORE_FIT
        {
            return Ok(());
        }
        Err(ActorError::WeightsNeverFit {
            rejected: counters.rejected,
            reason: counters.last_rejection.unwrap_or_default(),
            scenario: self.config.scenario.clone(),
            mode: self.config.mode.to_string(),
            num_params: self.spec.num_agents * self.mlp.num_params(),
            run_id: self.config.transport.run_id.clone(),
        })
    }

    /// Before the first weights the learner answers within a second; afterwards an iteration
    /// may legitimately take up to the actor timeout.
    fn resubscribe_if_waited_too_long(&mut self) -> Result<(), ActorError> {
        let patience = if self.policies.is_none() {
            RESUBSCRIBE_MIN
        } else {
            self.resubscribe_after
        };
        if self.waiting_since.elapsed() >= patience {
            if self.link.resubscribe()? {
                // The run id and scenario say which services it listens to: an actor started
                // with another run's config waits here forever.
                tracing::warn!(
                    actor_id = self.actor_id,
                    run_id = %self.config.transport.run_id,
                    scenario = %self.config.scenario,
                    last_policy_version = self.last_seen.map(|s| s.version),
                    "no weights for a while, subscribed again"
                );
            }
            self.waiting_since = Instant::now();
        }
        Ok(())
    }

    /// Whether the learner asks this actor for another chunk with the loaded weights.
    pub(crate) fn owes_chunk(&self) -> bool {
        self.delivered_with_these < self.quota
    }

    /// Whether newer weights, or a new split of these weights' chunks, are already here.
    pub(crate) fn newer_weights_here(&mut self) -> Result<bool, ActorError> {
        Ok(self
            .link
            .wait_for_newer(self.last_seen.as_ref(), Duration::ZERO)?
            .is_some())
    }

    /// Collects one chunk with the loaded policies into the chunk payload.
    pub(crate) fn collect(&mut self) -> Result<(), ActorError> {
        let policies = self
            .policies
            .as_mut()
            .expect("weights loaded before collect");
        self.worker
            .collect(policies, ActionSelection::Sample, &mut self.rollout)?;
        rollout_chunk::write_payload(&self.rollout, &mut self.payload)?;
        Ok(())
    }

    /// Publishes the collected chunk; retries while no learner listens (it may be restarting)
    /// and gives up only on stop.
    pub(crate) fn deliver(
        &mut self,
        version: u64,
        stop: &AtomicBool,
    ) -> Result<Delivery, ActorError> {
        let chunk = OutgoingChunk {
            // The steps the payload was laid out for (`write_payload` used the rollout's dims).
            steps_per_env: self.rollout.steps as u32,
            payload: &self.payload,
            policy_version: version,
            flags: ChunkFlags::END_OF_SHARE,
            summary: EpisodeSummary::from(&self.rollout.episodes),
        };
        let mut warned = false;
        loop {
            match self.link.publish(chunk) {
                Ok(_) => return Ok(Delivery::Taken),
                Err(err) if err.is_retryable() && !stop.load(Ordering::Relaxed) => {
                    if !warned {
                        tracing::warn!(actor_id = self.actor_id, policy_version = version, error = %err, "chunk not delivered, retrying until a learner takes it");
                        warned = true;
                    }
                    if matches!(
                        err,
                        LinkError::Transport(TransportError::NotDelivered { .. })
                    ) {
                        // No learner at all: block until one publishes (a restarted learner
                        // does so right after subscribing) instead of spinning on `send`.
                        self.link.wait_for_learner(STOP_CHECK)?;
                    }
                    if final_weights_here(&mut self.link, self.last_seen.as_ref())? {
                        return Ok(Delivery::RunFinished);
                    }
                }
                Err(err) if err.is_retryable() => return Ok(Delivery::Stopped),
                Err(err) => return Err(err.into()),
            }
        }
    }

    /// Records a delivered chunk collected with `stamp`'s weights.
    pub(crate) fn delivered(&mut self, stamp: PolicyStamp) {
        self.report.chunks_published = self.link.published();
        self.report.env_steps += self.rollout.rows() as u64;
        self.report.last_policy_version = Some(stamp.version);
        self.delivered_with_these += 1;
        self.waiting_since = Instant::now();
    }

    /// The report with the link's counters as they are now.
    pub(crate) fn report_now(&self) -> ActorReport {
        ActorReport {
            publisher: self.link.publisher_counters(),
            weights: self.link.policy_counters(),
            ..self.report.clone()
        }
    }

    /// Closes the link; the actor's report.
    pub(crate) fn finish(self) -> ActorReport {
        let report = self.report_now();
        self.link.close();
        let why = if self.report.run_finished {
            "the learner finished the run"
        } else {
            "stopped"
        };
        tracing::info!(
            actor_id = self.actor_id,
            chunks_published = self.report.chunks_published,
            env_steps = self.report.env_steps,
            why,
            "actor stopped"
        );
        report
    }
}

/// Whether the learner's final weights are on `link` (without waiting): the run the actor was
/// collecting for is over.
fn final_weights_here(link: &mut Link, last: Option<&PolicyStamp>) -> Result<bool, ActorError> {
    Ok(link
        .wait_for_newer(last, Duration::ZERO)?
        .is_some_and(|(stamp, _, _)| stamp.is_final()))
}
