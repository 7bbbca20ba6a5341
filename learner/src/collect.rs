//! One on-policy iteration's shares, gathered from the actors' chunks (DESIGN §4): at most one
//! share per actor id for the current policy version, from every present actor, with actors
//! silent past `transport.actor_timeout_ms` left out until they send again ([`ActorPresence`]).

use crate::error::LearnerError;
use crate::presence::ActorPresence;
use crate::report::UnusedChunks;
use crate::trainer::RolloutTimings;
use pegmarl_core::env::ScenarioSpec;
use pegmarl_core::rollout::{EpisodeStats, Rollout};
use pegmarl_transport::{LearnerEndpoint, ReceivedChunk, rollout_chunk};
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long one wait for chunks blocks before the stop flag is checked again.
const STOP_CHECK: Duration = Duration::from_millis(200);

/// The shares of one iteration.
#[derive(Debug, Clone, Default)]
pub struct Shares {
    /// The actor ids that delivered, in id order.
    pub actors: BTreeSet<u32>,
    /// Episodes that ended inside the shares.
    pub episodes: EpisodeStats,
    /// Where the collection's time went, and the chunks it accepted and rejected.
    pub timings: RolloutTimings,
}

/// Gathers iterations' shares into one rollout slot per actor id.
#[derive(Debug)]
pub struct ShareCollector {
    pool: Vec<Rollout>,
    presence: ActorPresence,
    timeout: Duration,
    /// Accepted chunks not trained on, by reason.
    pub unused: UnusedChunks,
    /// Iterations that waited out the actor timeout.
    pub timed_out_iterations: u64,
    /// Accepted chunks trained on.
    pub chunks_used: u64,
}

impl ShareCollector {
    /// A collector for `actors` actors of `envs` envs and `steps` steps per env each.
    pub fn new(
        spec: &ScenarioSpec,
        actors: usize,
        envs: usize,
        steps: usize,
        timeout: Duration,
    ) -> Self {
        ShareCollector {
            pool: (0..actors)
                .map(|_| Rollout::new(spec, envs, steps))
                .collect(),
            presence: ActorPresence::new(actors),
            timeout,
            unused: UnusedChunks::default(),
            timed_out_iterations: 0,
            chunks_used: 0,
        }
    }

    /// The rollout slot of actor 0 (every slot has the same dims).
    pub fn template(&self) -> &Rollout {
        &self.pool[0]
    }

    /// The delivered shares as rollouts, in actor-id order, so that an iteration's batch does
    /// not depend on arrival order.
    pub fn rollouts(&self, shares: &Shares) -> Vec<&Rollout> {
        shares
            .actors
            .iter()
            .map(|&a| &self.pool[a as usize])
            .collect()
    }

    /// Collects the shares of policy `version`: waits without limit for the first share (there
    /// is nothing to train on before it), then until every present actor delivered or
    /// `timeout` after the first share. `None` when `stop` was raised meanwhile (the shares
    /// taken count as left at stop).
    pub fn collect(
        &mut self,
        endpoint: &mut LearnerEndpoint,
        version: u64,
        stop: &AtomicBool,
    ) -> Result<Option<Shares>, LearnerError> {
        endpoint
            .trajectories_mut()
            .set_policy_versions(version..=version);
        let rejected_before = endpoint.trajectories().counters().rejected_total();
        let start = Instant::now();
        let mut shares = Shares::default();
        let mut deadline: Option<Instant> = None;
        while !self.presence.complete(&shares.actors) {
            if stop.load(Ordering::Relaxed) {
                self.left_at_stop(&shares);
                return Ok(None);
            }
            let wait = deadline.map_or(STOP_CHECK, |d| {
                d.saturating_duration_since(Instant::now()).min(STOP_CHECK)
            });
            let received = endpoint.recv_timeout(wait)?;
            if self.presence.readmit(endpoint.trajectories().counters()) > 0 && deadline.is_some() {
                // A returning actor is collecting with the current weights: give it a full
                // timeout, so it is not dropped again straight away.
                deadline = Some(Instant::now() + self.timeout);
            }
            match received {
                Some(chunk) if self.take(&chunk, version, &mut shares) => {
                    deadline.get_or_insert_with(|| Instant::now() + self.timeout);
                }
                Some(_) => {}
                None if deadline.is_some_and(|d| Instant::now() >= d) => {
                    self.drop_silent(endpoint, &shares.actors, version);
                }
                None => {}
            }
        }
        shares.timings.rollout_s = start.elapsed().as_secs_f64() - shares.timings.transport_s;
        shares.timings.chunks_accepted = shares.actors.len() as u64;
        shares.timings.chunks_rejected =
            endpoint.trajectories().counters().rejected_total() - rejected_before;
        Ok(Some(shares))
    }

    /// Records that `shares` were trained on.
    pub fn used(&mut self, shares: &Shares) {
        self.chunks_used += shares.actors.len() as u64;
    }

    /// Records that `shares` were taken but not trained on (the learner stopped).
    pub fn left_at_stop(&mut self, shares: &Shares) {
        self.unused.left_at_stop += shares.actors.len() as u64;
    }

    /// Takes what is still queued so that it is counted (accepted chunks as unused, the rest as
    /// rejected): it would vanish with this process's subscriber. A stopped learner's unfinished
    /// iteration is collected again by the resumed one.
    pub fn drain(&mut self, endpoint: &mut LearnerEndpoint) -> Result<(), LearnerError> {
        while endpoint.trajectories_mut().try_recv()?.is_some() {
            self.unused.left_at_stop += 1;
        }
        Ok(())
    }

    /// Takes an accepted chunk as its actor's share; `false` when it cannot be one (an id
    /// outside `0..actors.count`, or a second share of one actor for one version).
    fn take(&mut self, chunk: &ReceivedChunk, version: u64, shares: &mut Shares) -> bool {
        let t0 = Instant::now();
        let actor = chunk.header().actor_id;
        if !self.presence.is_known(actor) {
            self.unused.unknown_actor += 1;
            tracing::warn!(
                actor_id = actor,
                actors = self.presence.count(),
                "chunk from an actor id outside 0..actors.count not used"
            );
            return false;
        }
        if !shares.actors.insert(actor) {
            self.unused.duplicate_share += 1;
            tracing::warn!(
                actor_id = actor,
                policy_version = version,
                "second share from one actor for one policy version not used"
            );
            return false;
        }
        rollout_chunk::read_view(&chunk.view(), &mut self.pool[actor as usize]);
        shares
            .episodes
            .merge(&EpisodeStats::from(chunk.header().episode_summary()));
        shares.timings.transport_s += t0.elapsed().as_secs_f64();
        true
    }

    /// Leaves out the actors that stayed silent past the timeout, until they send again.
    fn drop_silent(&mut self, endpoint: &LearnerEndpoint, got: &BTreeSet<u32>, version: u64) {
        let missing = self
            .presence
            .drop_missing(got, endpoint.trajectories().counters());
        self.timed_out_iterations += 1;
        tracing::warn!(
            policy_version = version,
            ?missing,
            timeout_ms = self.timeout.as_millis() as u64,
            "actors silent past the timeout are left out until they send again"
        );
    }
}
