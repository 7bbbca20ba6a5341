//! Counters on both ends of the trajectory stream, so that "lose nothing silently" can be
//! checked: every chunk an actor delivered is either accepted by the learner or rejected with
//! a counted reason.

use super::chunk::{ChunkHeader, ChunkRejected, RejectKind};
use std::collections::BTreeMap;

/// An actor's publishing counters.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PublisherCounters {
    /// Chunks delivered to at least one subscriber (also the next sequence number).
    pub published: u64,
    /// Publish attempts that reached no subscriber ([`super::TransportError::NotDelivered`]).
    pub not_delivered: u64,
    /// Publish attempts that timed out under backpressure
    /// ([`super::TransportError::DeliveryTimedOut`]).
    pub timed_out: u64,
    /// Sends repeated because the subscribed learner had not yet connected to this publisher.
    pub connect_retries: u64,
    /// Sends that found the learner's queue full and waited (backpressure); high values mean
    /// the learner is the bottleneck.
    pub backpressure_waits: u64,
}

/// What the learner saw from one actor id.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ActorCounters {
    /// Chunks received whose header identified this actor (right magic, version and run).
    pub received: u64,
    /// Of those, accepted.
    pub accepted: u64,
    /// Of those, rejected.
    pub rejected: u64,
    /// Highest sequence number seen from the current publisher of this actor id.
    pub last_sequence: Option<u64>,
    /// Sequence numbers skipped (chunks lost between actor and learner); 0 on a lossless run.
    pub sequence_gaps: u64,
    /// Times the actor id came back from a new publisher (a restarted actor process); its
    /// sequence numbering restarts at 0.
    pub restarts: u64,
}

/// The learner's trajectory counters.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReceiverCounters {
    /// Every chunk taken from shared memory or the remote inbox.
    pub received: u64,
    /// Of those, chunks that came through the remote inbox (the gRPC stream of a cross-host
    /// actor) rather than shared memory.
    pub remote: u64,
    /// Chunks that passed validation and were handed to the caller.
    pub accepted: u64,
    /// Chunks rejected, by [`RejectKind::index`].
    rejected: [u64; RejectKind::ALL.len()],
    /// Per actor id of the run (`0..actors.count`), for chunks whose header identified the
    /// actor: bounded by the run's actor count, whatever ids senders stamp.
    pub per_actor: BTreeMap<u32, ActorCounters>,
    /// Identified chunks stamped with an id outside the run's ids, all together (their
    /// received/accepted/rejected counts; sequences are not followed).
    pub other_ids: ActorCounters,
    /// The run's actor count: ids below it are counted per id. `None` (the default): every
    /// id is.
    pub known_actors: Option<u32>,
    /// Policy-subscriber join notifications handled (each makes the learner deliver the
    /// latest weights to the newcomer).
    pub policy_joins: u64,
}

impl ReceiverCounters {
    /// Counters of a run with `actors` actor ids.
    pub fn for_actors(actors: u32) -> Self {
        ReceiverCounters {
            known_actors: Some(actors),
            ..ReceiverCounters::default()
        }
    }

    /// Whether `actor_id` is one of the run's ids (counted on its own).
    pub fn is_known(&self, actor_id: u32) -> bool {
        self.known_actors.is_none_or(|n| actor_id < n)
    }

    /// Rejected chunks of one kind.
    pub fn rejected(&self, kind: RejectKind) -> u64 {
        self.rejected[kind.index()]
    }

    /// All rejected chunks.
    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }

    /// `(kind, count)` for every kind with a non-zero count.
    pub fn rejected_by_kind(&self) -> impl Iterator<Item = (RejectKind, u64)> + '_ {
        RejectKind::ALL
            .into_iter()
            .map(|k| (k, self.rejected(k)))
            .filter(|&(_, n)| n > 0)
    }

    /// Records a received chunk. `identified` says whether the header may be attributed to
    /// its actor id; `new_publisher` whether it came from another publisher port than the
    /// previous chunk of that id.
    pub(crate) fn record(
        &mut self,
        header: &ChunkHeader,
        identified: bool,
        new_publisher: bool,
        outcome: Result<(), &ChunkRejected>,
    ) {
        self.received += 1;
        match outcome {
            Ok(()) => self.accepted += 1,
            Err(reason) => self.rejected[reason.kind().index()] += 1,
        }
        if !identified {
            return;
        }
        if !self.is_known(header.actor_id) {
            self.other_ids.received += 1;
            match outcome {
                Ok(()) => self.other_ids.accepted += 1,
                Err(_) => self.other_ids.rejected += 1,
            }
            return;
        }
        let actor = self.per_actor.entry(header.actor_id).or_default();
        actor.received += 1;
        match outcome {
            Ok(()) => actor.accepted += 1,
            Err(_) => actor.rejected += 1,
        }
        if new_publisher && actor.last_sequence.is_some() {
            actor.restarts += 1;
            actor.last_sequence = None;
        }
        let expected_next = actor.last_sequence.map_or(0, |s| s + 1);
        if header.sequence > expected_next {
            actor.sequence_gaps += header.sequence - expected_next;
        }
        actor.last_sequence = Some(
            actor
                .last_sequence
                .map_or(header.sequence, |s| s.max(header.sequence)),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(actor_id: u32, sequence: u64) -> ChunkHeader {
        ChunkHeader {
            actor_id,
            sequence,
            ..ChunkHeader::default()
        }
    }

    /// A sender stamping 100,000 ids outside the run's leaves two per-id entries and one
    /// aggregate, not 100,000 entries.
    #[test]
    fn fake_actor_ids_are_counted_together_and_the_report_stays_bounded() {
        let mut c = ReceiverCounters::for_actors(2);
        let bad = ChunkRejected::StalePolicy { got: 0, min: 1 };
        c.record(&header(0, 0), true, true, Ok(()));
        for id in 2..100_002 {
            c.record(&header(id, 0), true, true, Err(&bad));
        }
        assert_eq!(c.per_actor.len(), 1);
        assert_eq!(
            (c.other_ids.received, c.other_ids.rejected),
            (100_000, 100_000)
        );
        assert!(c.is_known(1) && !c.is_known(2));
        assert!(ReceiverCounters::default().is_known(u32::MAX));
    }

    #[test]
    fn counts_gaps_and_restarts() {
        let mut c = ReceiverCounters::default();
        let bad = ChunkRejected::StalePolicy { got: 0, min: 1 };
        c.record(&header(0, 0), true, true, Ok(()));
        c.record(&header(0, 1), true, false, Err(&bad));
        c.record(&header(0, 4), true, false, Ok(()));
        c.record(&header(1, 0), true, true, Ok(()));
        // Actor 0 restarted: a new publisher starts again at 0, which is no gap.
        c.record(&header(0, 0), true, true, Ok(()));
        c.record(&header(9, 5), false, true, Err(&bad));
        assert_eq!(c.received, 6);
        assert_eq!(c.accepted, 4);
        assert_eq!(c.rejected(RejectKind::StalePolicy), 2);
        assert_eq!(c.rejected_total(), 2);
        let a0 = &c.per_actor[&0];
        assert_eq!((a0.received, a0.accepted, a0.rejected), (4, 3, 1));
        assert_eq!(a0.sequence_gaps, 2);
        assert_eq!(a0.restarts, 1);
        assert_eq!(a0.last_sequence, Some(0));
        assert_eq!(c.per_actor[&1].sequence_gaps, 0);
        assert!(!c.per_actor.contains_key(&9));
        assert_eq!(
            c.rejected_by_kind().collect::<Vec<_>>(),
            vec![(RejectKind::StalePolicy, 2)]
        );
    }
}
