//! Which actors an on-policy iteration waits for (DESIGN §4): every configured actor, except
//! those that stayed silent past `transport.actor_timeout_ms` in an earlier iteration. Such an
//! actor (killed, hung, not started yet) is *absent*: later iterations do not wait for it, so a
//! dead actor costs one timeout, not one per iteration. It is re-admitted as soon as the learner
//! accepts a chunk of its id (a restarted actor's first chunk collected with the current
//! weights, which it is handed when it joins), and waited for again from then on. A rejected
//! chunk re-admits nothing: one forged 104-byte header for an absent id used to bring it back
//! and cost every following iteration a full `actor_timeout_ms`.

use pegmarl_transport::ReceiverCounters;
use std::collections::BTreeSet;

/// Presence of the actor ids `0..count`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActorPresence {
    /// Per actor id: absent since it timed out.
    absent: Vec<bool>,
    /// Per actor id: chunks of it accepted (the receiver's per-actor count) when it was
    /// marked absent; any accepted since means it is back.
    accepted_at_drop: Vec<u64>,
}

impl ActorPresence {
    /// All `count` actors present (the first iteration waits for every one of them).
    pub fn new(count: usize) -> Self {
        ActorPresence {
            absent: vec![false; count],
            accepted_at_drop: vec![0; count],
        }
    }

    /// Number of configured actors.
    pub fn count(&self) -> usize {
        self.absent.len()
    }

    /// Whether `actor` is a configured actor id.
    pub fn is_known(&self, actor: u32) -> bool {
        (actor as usize) < self.absent.len()
    }

    /// Actors currently absent.
    pub fn absent_count(&self) -> usize {
        self.absent.iter().filter(|&&a| a).count()
    }

    /// Whether the shares in `got` complete the iteration: at least one share, and one from
    /// every present actor.
    pub fn complete(&self, got: &BTreeSet<u32>) -> bool {
        !got.is_empty()
            && self
                .absent
                .iter()
                .enumerate()
                .all(|(id, &absent)| absent || got.contains(&(id as u32)))
    }

    /// Re-admits every absent actor the receiver has heard from since it was dropped; returns
    /// how many came back. Cheap (one map lookup per absent actor), called after every wait.
    pub fn readmit(&mut self, counters: &ReceiverCounters) -> usize {
        let mut back = 0;
        for (id, absent) in self.absent.iter_mut().enumerate() {
            if !*absent {
                continue;
            }
            let accepted = accepted_from(counters, id as u32);
            if accepted > self.accepted_at_drop[id] {
                *absent = false;
                back += 1;
                tracing::info!(
                    actor_id = id,
                    "absent actor is back and is waited for again"
                );
            }
        }
        back
    }

    /// Marks every present actor without a share in `got` absent (it stayed silent past the
    /// timeout); returns their ids.
    pub fn drop_missing(&mut self, got: &BTreeSet<u32>, counters: &ReceiverCounters) -> Vec<u32> {
        let mut dropped = Vec::new();
        for (id, absent) in self.absent.iter_mut().enumerate() {
            if !*absent && !got.contains(&(id as u32)) {
                *absent = true;
                self.accepted_at_drop[id] = accepted_from(counters, id as u32);
                dropped.push(id as u32);
            }
        }
        dropped
    }
}

/// Chunks of `actor` that passed every check.
fn accepted_from(counters: &ReceiverCounters, actor: u32) -> u64 {
    counters.per_actor.get(&actor).map_or(0, |c| c.accepted)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_transport::ActorCounters;

    fn counters(received: &[(u32, u64)]) -> ReceiverCounters {
        let mut c = ReceiverCounters::default();
        for &(actor, n) in received {
            c.per_actor.insert(
                actor,
                ActorCounters {
                    received: n,
                    accepted: n,
                    ..ActorCounters::default()
                },
            );
        }
        c
    }

    fn set(ids: &[u32]) -> BTreeSet<u32> {
        ids.iter().copied().collect()
    }

    #[test]
    fn an_iteration_needs_every_present_actor_and_at_least_one_share() {
        let p = ActorPresence::new(2);
        assert!(!p.complete(&set(&[])));
        assert!(!p.complete(&set(&[1])));
        assert!(p.complete(&set(&[0, 1])));
    }

    #[test]
    fn a_silent_actor_is_dropped_then_readmitted_when_heard_from() {
        let mut p = ActorPresence::new(3);
        let before = counters(&[(0, 5), (1, 5), (2, 4)]);
        assert_eq!(p.drop_missing(&set(&[0, 1]), &before), vec![2]);
        assert_eq!(p.absent_count(), 1);
        // Later iterations complete without it, but never without any share.
        assert!(p.complete(&set(&[0, 1])));
        assert!(!p.complete(&set(&[])));
        // Chunks from the others do not bring it back.
        assert_eq!(p.readmit(&counters(&[(0, 9), (1, 9), (2, 4)])), 0);
        assert!(p.complete(&set(&[0, 1])));
        // A rejected chunk stamped with its id (a forged header) does not ...
        let mut rejected = counters(&[(0, 9), (1, 9), (2, 4)]);
        let a2 = rejected.per_actor.get_mut(&2).unwrap();
        a2.received += 1;
        a2.rejected += 1;
        assert_eq!(p.readmit(&rejected), 0);
        assert!(p.complete(&set(&[0, 1])), "it costs no wait");
        // ... an accepted one does.
        assert_eq!(p.readmit(&counters(&[(0, 9), (1, 9), (2, 5)])), 1);
        assert_eq!(p.absent_count(), 0);
        assert!(!p.complete(&set(&[0, 1])));
    }

    #[test]
    fn an_actor_never_heard_from_is_dropped_with_a_zero_count() {
        let mut p = ActorPresence::new(2);
        assert_eq!(p.drop_missing(&set(&[0]), &counters(&[(0, 1)])), vec![1]);
        assert_eq!(p.readmit(&counters(&[(0, 2), (1, 1)])), 1);
        assert!(p.is_known(1) && !p.is_known(2));
    }
}
