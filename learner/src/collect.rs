//! One on-policy iteration's batch, gathered from the actors' chunks (DESIGN §4): exactly
//! `actors.chunks_per_iteration` chunks of the current policy version, whichever actors
//! collected them, so the batch holds `ppo.buffer_steps` env steps however many actors are
//! present. The weights go out with a [`Demand`] that splits the chunks over the present actors
//! ([`ActorPresence`]); when actors come or go within the iteration the learner re-splits what
//! is not taken yet and publishes the same weights with the new split.

use crate::error::LearnerError;
use crate::links::Links;
use crate::presence::ActorPresence;
use crate::report::UnusedChunks;
use crate::trainer::RolloutTimings;
use pegmarl_core::config::RunConfig;
use pegmarl_core::env::ScenarioSpec;
use pegmarl_core::rollout::{EpisodeStats, Rollout};
use pegmarl_transport::{Demand, LearnerEndpoint, ReceivedChunk, ReceiverCounters, rollout_chunk};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long one wait for chunks blocks before the stop flag is checked again.
const STOP_CHECK: Duration = Duration::from_millis(200);

/// One chunk of a batch: who collected it, and the pool slot it was read into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct TakenChunk {
    /// The actor id.
    pub actor: u32,
    /// The chunk's sequence number from that actor.
    pub sequence: u64,
    /// Its pool slot.
    slot: usize,
}

/// The chunks of one iteration.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// The chunks, in (actor id, sequence) order once collected.
    pub chunks: Vec<TakenChunk>,
    /// Env steps in the chunks (each env's step counted once).
    pub env_steps: u64,
    /// Episodes that ended inside the chunks.
    pub episodes: EpisodeStats,
    /// Where the collection's time went, and the chunks it accepted and rejected.
    pub timings: RolloutTimings,
}

impl Batch {
    /// The actor id of each chunk, ascending (an id once per chunk it delivered).
    pub fn actor_ids(&self) -> Vec<u32> {
        self.chunks.iter().map(|c| c.actor).collect()
    }

    /// Distinct actors that delivered.
    pub fn distinct_actors(&self) -> usize {
        let mut ids = self.actor_ids();
        ids.dedup();
        ids.len()
    }
}

/// One iteration's collection in progress: chunks taken per actor id, and when each present
/// actor was last heard from.
struct Progress {
    taken: Vec<u32>,
    heard: Vec<Option<Instant>>,
    /// When the iteration's first chunk came: actors are timed from then on.
    first: Option<Instant>,
}

impl Progress {
    /// When `actor` counts as silent after `timeout`: timed from its last chunk or the last
    /// re-split, else from the iteration's first chunk; `None` before that first chunk.
    fn silent_at(&self, actor: u32, timeout: Duration) -> Option<Instant> {
        let first = self.first?;
        Some(self.heard[actor as usize].unwrap_or(first) + timeout)
    }
}

/// Gathers iterations' chunks into a pool of `chunks_per_iteration` rollout slots.
#[derive(Debug)]
pub struct ChunkCollector {
    pool: Vec<Rollout>,
    presence: ActorPresence,
    demand: Demand,
    timeout: Duration,
    /// Accepted chunks not trained on, by reason.
    pub unused: UnusedChunks,
    /// Times actors that owed chunks were dropped after the actor timeout.
    pub timed_out_iterations: u64,
    /// Accepted chunks trained on.
    pub chunks_used: u64,
    /// Times the learner re-split an iteration's chunks (actors came or went).
    pub resplits: u64,
}

impl ChunkCollector {
    /// A collector for batches of `chunks` chunks of `envs` envs and `steps` steps per env,
    /// from actor ids `0..max` of which `0..initial` are expected at the start.
    pub fn new(
        spec: &ScenarioSpec,
        chunks: usize,
        (max, initial): (usize, usize),
        (envs, steps): (usize, usize),
        timeout: Duration,
    ) -> Self {
        ChunkCollector {
            pool: (0..chunks)
                .map(|_| Rollout::new(spec, envs, steps))
                .collect(),
            presence: ActorPresence::new(max, initial),
            // Replaced by `next_demand` before the first weights go out.
            demand: Demand::default(),
            timeout,
            unused: UnusedChunks::default(),
            timed_out_iterations: 0,
            chunks_used: 0,
            resplits: 0,
        }
    }

    /// The collector of a run of `config`: `actors.chunks_per_iteration` chunks from ids
    /// `0..actors.max`, of which the `actors.count` launched are expected at the start.
    pub fn for_run(spec: &ScenarioSpec, config: &RunConfig) -> Self {
        let actors = &config.actors;
        ChunkCollector::new(
            spec,
            actors.chunks() as usize,
            (actors.max_ids() as usize, actors.count as usize),
            (actors.envs_per_actor as usize, config.chunk_steps_per_env()),
            Duration::from_millis(config.transport.actor_timeout_ms),
        )
    }

    /// The first rollout slot (every slot has the same dims).
    pub fn template(&self) -> &Rollout {
        &self.pool[0]
    }

    /// The split the next weights go out with: the chunks over the actors present now.
    pub fn next_demand(&mut self) -> Demand {
        self.split(&self.presence.present_ids(), &[]);
        self.demand
    }

    /// Splits the iteration's chunks over `present`, after `taken` per actor id, as the next
    /// revision of the demand.
    fn split(&mut self, present: &[u32], taken: &[u32]) {
        self.demand = Demand::split(
            self.demand.revision.wrapping_add(1),
            self.pool.len() as u32,
            present,
            taken,
        );
    }

    /// The batch's chunks as rollouts, in (actor id, sequence) order, so that an iteration's
    /// batch does not depend on arrival order.
    pub fn rollouts(&self, batch: &Batch) -> Vec<&Rollout> {
        batch.chunks.iter().map(|c| &self.pool[c.slot]).collect()
    }

    /// Collects a batch of policy `version`: waits without limit for the first chunk (there is
    /// nothing to train on before it), then until the batch is full, re-splitting what is
    /// left when an actor joins or an actor that owes chunks stays silent for the timeout.
    /// `None` when `stop` was raised meanwhile (the chunks taken count as left at stop).
    pub fn collect(
        &mut self,
        links: &mut Links,
        version: u64,
        stop: &AtomicBool,
    ) -> Result<Option<Batch>, LearnerError> {
        // Chunks of the previous version still arriving are taken from the queue and counted
        // as surplus (they came after its batch was full), not as stale.
        links
            .endpoint
            .trajectories_mut()
            .set_policy_versions(version.saturating_sub(1)..=version);
        let rejected_before = links.endpoint.trajectories().counters().rejected_total();
        let start = Instant::now();
        let mut batch = Batch::default();
        let mut progress = Progress {
            taken: vec![0; self.presence.max()],
            heard: vec![None; self.presence.max()],
            first: None,
        };
        while batch.chunks.len() < self.pool.len() {
            if stop.load(Ordering::Relaxed) {
                self.left_at_stop(&batch);
                return Ok(None);
            }
            let wait = self.next_wait(&progress);
            match links.endpoint.recv_timeout(wait)? {
                Some(chunk) => self.receive(links, &chunk, version, &mut batch, &mut progress)?,
                None => self.drop_silent(links, version, &mut progress)?,
            }
            self.take_leaves(links, version, &batch, &mut progress)?;
        }
        batch.chunks.sort();
        batch.timings.rollout_s = start.elapsed().as_secs_f64() - batch.timings.transport_s;
        batch.timings.chunks_accepted = batch.chunks.len() as u64;
        batch.timings.chunks_rejected =
            links.endpoint.trajectories().counters().rejected_total() - rejected_before;
        Ok(Some(batch))
    }

    /// Records that `batch` was trained on.
    pub fn used(&mut self, batch: &Batch) {
        self.chunks_used += batch.chunks.len() as u64;
    }

    /// Records that `batch` was taken but not trained on (the learner stopped).
    pub fn left_at_stop(&mut self, batch: &Batch) {
        self.unused.left_at_stop += batch.chunks.len() as u64;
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

    /// How long the next wait may block: until the first present actor that owes chunks
    /// reaches the timeout, at most [`STOP_CHECK`].
    fn next_wait(&self, progress: &Progress) -> Duration {
        self.silent_deadline(progress).map_or(STOP_CHECK, |d| {
            d.saturating_duration_since(Instant::now()).min(STOP_CHECK)
        })
    }

    /// When the earliest present actor that still owes chunks times out; `None` before the
    /// iteration's first chunk or when nobody owes any.
    fn silent_deadline(&self, progress: &Progress) -> Option<Instant> {
        self.owing(progress)
            .filter_map(|id| progress.silent_at(id, self.timeout))
            .min()
    }

    /// Present ids whose quota exceeds what was taken from them.
    fn owing<'a>(&'a self, progress: &'a Progress) -> impl Iterator<Item = u32> + 'a {
        self.presence
            .present_ids()
            .into_iter()
            .filter(|&id| self.demand.quota_of(id).chunks() > progress.taken[id as usize])
    }

    /// One accepted chunk: admits its actor if it did not count as present, then takes it into
    /// the batch unless it is of the previous version or the batch is full.
    fn receive(
        &mut self,
        links: &mut Links,
        chunk: &ReceivedChunk,
        version: u64,
        batch: &mut Batch,
        progress: &mut Progress,
    ) -> Result<(), LearnerError> {
        let header = chunk.header();
        let actor = header.actor_id;
        if !self.presence.is_known(actor) {
            self.unused.unknown_actor += 1;
            tracing::warn!(
                actor_id = actor,
                actors = self.presence.max(),
                "chunk from an actor id outside 0..actors.max not used"
            );
            return Ok(());
        }
        let joined = self.presence.admit(
            actor,
            restarts_of(links.endpoint.trajectories().counters(), actor),
        );
        if header.policy_version != version {
            self.unused.surplus += 1;
        } else {
            self.take(chunk, batch, progress);
        }
        if joined && batch.chunks.len() < self.pool.len() {
            self.resplit(links, version, progress)?;
        }
        Ok(())
    }

    /// Reads a chunk of the current version into the next free slot.
    fn take(&mut self, chunk: &ReceivedChunk, batch: &mut Batch, progress: &mut Progress) {
        let t0 = Instant::now();
        let header = chunk.header();
        let slot = batch.chunks.len();
        rollout_chunk::read_view(&chunk.view(), &mut self.pool[slot]);
        batch.chunks.push(TakenChunk {
            actor: header.actor_id,
            sequence: header.sequence,
            slot,
        });
        batch.env_steps += u64::from(header.num_envs) * u64::from(header.steps_per_env);
        batch
            .episodes
            .merge(&EpisodeStats::from(header.episode_summary()));
        let now = Instant::now();
        progress.taken[header.actor_id as usize] += 1;
        progress.heard[header.actor_id as usize] = Some(now);
        progress.first.get_or_insert(now);
        batch.timings.transport_s += t0.elapsed().as_secs_f64();
    }

    /// Stops counting the actors that announced they leave; their chunks not taken go to the
    /// others at once.
    fn take_leaves(
        &mut self,
        links: &mut Links,
        version: u64,
        batch: &Batch,
        progress: &mut Progress,
    ) -> Result<(), LearnerError> {
        let departed = links.endpoint.trajectories_mut().take_departed();
        let counters = links.endpoint.trajectories().counters();
        let mut left = Vec::new();
        for id in departed {
            let sent = counters
                .per_actor
                .get(&id)
                .filter(|c| c.last_sequence.is_some());
            if self.presence.leave(id, sent.map(|c| c.restarts)) {
                left.push(id);
            }
        }
        if left.is_empty() {
            return Ok(());
        }
        tracing::info!(
            policy_version = version,
            ?left,
            "actors left: chunks are no longer asked of them"
        );
        if batch.chunks.len() < self.pool.len() {
            self.resplit(links, version, progress)?;
        }
        Ok(())
    }

    /// After a wait with no chunk: stops counting the present actors that owe chunks and were
    /// silent for the timeout, and gives their chunks to the others.
    fn drop_silent(
        &mut self,
        links: &mut Links,
        version: u64,
        progress: &mut Progress,
    ) -> Result<(), LearnerError> {
        let now = Instant::now();
        let silent: Vec<u32> = self
            .owing(progress)
            .filter(|&id| {
                progress
                    .silent_at(id, self.timeout)
                    .is_some_and(|t| now >= t)
            })
            .collect();
        if silent.is_empty() {
            return Ok(());
        }
        for &id in &silent {
            self.presence.drop_actor(id);
        }
        self.timed_out_iterations += 1;
        tracing::warn!(
            policy_version = version,
            missing = ?silent,
            timeout_ms = self.timeout.as_millis() as u64,
            "actors silent past the timeout: their chunks go to the others until they send again"
        );
        self.resplit(links, version, progress)
    }

    /// Splits the chunks not taken yet over the actors present now, publishes the same weights
    /// with the new split, and times every present actor from now on.
    fn resplit(
        &mut self,
        links: &mut Links,
        version: u64,
        progress: &mut Progress,
    ) -> Result<(), LearnerError> {
        let present = self.presence.present_ids();
        self.split(&present, &progress.taken);
        // Each present actor is timed afresh for what it is asked now: one that had delivered
        // everything it owed is not silent for not having sent more.
        let now = Instant::now();
        for &id in &present {
            progress.heard[id as usize] = Some(now);
        }
        self.resplits += 1;
        tracing::info!(
            policy_version = version,
            revision = self.demand.revision,
            ?present,
            "chunks re-split over the present actors"
        );
        links.revise(&self.demand)
    }
}

/// The receiver's count of new processes (publisher ports, streams) under `actor`.
fn restarts_of(counters: &ReceiverCounters, actor: u32) -> u64 {
    counters.per_actor.get(&actor).map_or(0, |c| c.restarts)
}
