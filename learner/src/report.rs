//! What the learner did, as one serialisable value: the `--report-json` line, the end-of-run
//! log line and the `pegmarl train` summary all come from [`LearnerReport`].

use crate::ingest::IngestSummary;
use pegmarl_transport::ReceiverCounters;
use serde::Serialize;
use std::collections::BTreeMap;

/// What the learner did, for logs, the launcher's summary and tests.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct LearnerReport {
    /// Iterations completed (including those before a resume).
    pub iterations: u64,
    /// Environment steps trained on.
    pub env_steps: u64,
    /// Chunks taken from shared memory.
    pub chunks_received: u64,
    /// Of those, chunks from remote actors (the gRPC stream).
    pub chunks_remote: u64,
    /// Chunks accepted.
    pub chunks_accepted: u64,
    /// Chunks rejected (any reason).
    pub chunks_rejected: u64,
    /// Accepted chunks per actor id.
    pub accepted_per_actor: Vec<(u32, u64)>,
    /// Accepted chunks trained on (`actors.chunks_per_iteration` per iteration).
    pub chunks_used: u64,
    /// Accepted chunks not trained on, by reason; with `chunks_used` they add up to
    /// `chunks_accepted`.
    pub unused: UnusedChunks,
    /// Rejected chunks by reason (`RejectKind::name`), only reasons that occurred.
    pub rejected_by_reason: BTreeMap<&'static str, u64>,
    /// What the learner saw from each actor id of the run (ids of chunks whose header
    /// identified them), at most `actors.max` entries.
    pub per_actor: Vec<ActorSummary>,
    /// Chunks of this run stamped with ids outside `0..actors.max`, all together (their
    /// `actor_id` is `actors.max`).
    pub other_actor_ids: ActorSummary,
    /// Times actors that owed chunks stayed silent past `transport.actor_timeout_ms` and were
    /// dropped (their chunks went to the others; they count again once they send).
    pub timed_out_iterations: u64,
    /// Times an iteration's chunks were re-split because actors came or went within it.
    pub resplits: u64,
    /// Discriminator-service calls repeated because the service was unreachable.
    pub discriminator_retries: u64,
    /// The gRPC ingest's counters (streams, refusals, messages that never became a chunk),
    /// when it was served.
    pub grpc_ingest: Option<IngestSummary>,
}

/// Accepted chunks the learner did not train on, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct UnusedChunks {
    /// Chunks of the previous policy version that came after its batch was full (an actor's
    /// join chunk, or one collected just before a re-split).
    pub surplus: u64,
    /// The header's actor id is not below `actors.max`.
    pub unknown_actor: u64,
    /// Chunks taken when the learner stopped (a stop signal, or the step budget spent): the
    /// iteration in progress and whatever was still queued. A resumed learner collects the
    /// unfinished iteration again.
    pub left_at_stop: u64,
}

/// One actor id's counters in the learner's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ActorSummary {
    /// The actor id.
    pub actor_id: u32,
    /// Chunks received from it.
    pub received: u64,
    /// Of those, accepted.
    pub accepted: u64,
    /// Of those, rejected.
    pub rejected: u64,
    /// Times it came back as a new process.
    pub restarts: u64,
    /// Sequence numbers skipped (chunks lost in transport; 0 on a healthy run).
    pub sequence_gaps: u64,
}

/// What the learner's own loop counted, next to the receiver's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopCounts {
    /// Iterations completed.
    pub iterations: u64,
    /// Environment steps trained on.
    pub env_steps: u64,
    /// Accepted chunks trained on.
    pub chunks_used: u64,
    /// Accepted chunks not trained on.
    pub unused: UnusedChunks,
    /// Times actors were dropped after the actor timeout.
    pub timed_out_iterations: u64,
    /// Times an iteration's chunks were re-split.
    pub resplits: u64,
    /// Repeated discriminator-service calls.
    pub discriminator_retries: u64,
}

impl LearnerReport {
    /// The report of a run from the trajectory receiver's counters and the loop's own.
    pub fn new(c: &ReceiverCounters, counts: LoopCounts) -> Self {
        LearnerReport {
            iterations: counts.iterations,
            env_steps: counts.env_steps,
            chunks_received: c.received,
            chunks_remote: c.remote,
            chunks_accepted: c.accepted,
            chunks_rejected: c.rejected_total(),
            accepted_per_actor: c.per_actor.iter().map(|(&a, s)| (a, s.accepted)).collect(),
            chunks_used: counts.chunks_used,
            unused: counts.unused,
            rejected_by_reason: c
                .rejected_by_kind()
                .map(|(kind, n)| (kind.name(), n))
                .collect(),
            per_actor: c
                .per_actor
                .iter()
                .map(|(&actor_id, s)| ActorSummary {
                    actor_id,
                    received: s.received,
                    accepted: s.accepted,
                    rejected: s.rejected,
                    restarts: s.restarts,
                    sequence_gaps: s.sequence_gaps,
                })
                .collect(),
            other_actor_ids: ActorSummary {
                actor_id: c.known_actors.unwrap_or(u32::MAX),
                received: c.other_ids.received,
                accepted: c.other_ids.accepted,
                rejected: c.other_ids.rejected,
                ..ActorSummary::default()
            },
            timed_out_iterations: counts.timed_out_iterations,
            resplits: counts.resplits,
            discriminator_retries: counts.discriminator_retries,
            grpc_ingest: None,
        }
    }

    /// Logs the report's headline counts at INFO.
    pub fn log(&self) {
        tracing::info!(
            iterations = self.iterations,
            env_steps = self.env_steps,
            chunks_received = self.chunks_received,
            chunks_used = self.chunks_used,
            chunks_rejected = self.chunks_rejected,
            timed_out_iterations = self.timed_out_iterations,
            resplits = self.resplits,
            discriminator_retries = self.discriminator_retries,
            "learner stopped"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serialises_reasons_as_a_map_and_shares_as_pairs() {
        let mut r = LearnerReport {
            accepted_per_actor: vec![(0, 3), (1, 2)],
            ..LearnerReport::default()
        };
        r.rejected_by_reason.insert("stale_policy", 4);
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["rejected_by_reason"]["stale_policy"], 4);
        assert_eq!(v["accepted_per_actor"][1], serde_json::json!([1, 2]));
        assert_eq!(v["unused"]["left_at_stop"], 0);
    }
}
