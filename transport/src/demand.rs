//! The learner's demand for chunks of one policy version: how many chunks each actor id is to
//! collect with it. It travels in every [`super::PolicyHeader`], so an actor learns its quota
//! from the weights it collects with, on either route, and a late actor gets it with them.
//!
//! The learner splits an iteration's `chunks` over the actors it counts as present (ids in
//! order, the first `chunks % present` one more), so a run whose actors stay is deterministic:
//! with as many actors as chunks each collects one, as before chunks were counted. An id not
//! counted as present is [`ChunkQuota::Join`]: such an actor (new, or back after a silence)
//! collects one chunk to make itself known, and is counted from then on. When actors come or
//! go within an iteration, the learner publishes the same weights again with a new
//! [`Demand::revision`]: chunks already taken stay where they are and the rest are split over
//! the actors present now.

use iceoryx2::prelude::ZeroCopySend;

/// Actor ids a demand has a quota for (ids `0..MAX_DEMAND_IDS`).
pub const MAX_DEMAND_IDS: usize = 256;

/// Quota entry of an id not counted as present ([`ChunkQuota::Join`]).
pub const QUOTA_JOIN: u16 = u16::MAX;

/// An actor's part of a [`Demand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkQuota {
    /// Collect this many chunks with the weights (0: wait for the next ones).
    Chunks(u32),
    /// Not counted as present: collect one chunk, which makes the learner count it.
    Join,
}

impl ChunkQuota {
    /// Chunks to collect with the weights in all.
    pub fn chunks(self) -> u32 {
        match self {
            ChunkQuota::Chunks(n) => n,
            ChunkQuota::Join => 1,
        }
    }
}

/// How many chunks of one policy version each actor id is to collect. 520 bytes, no padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("pegmarl.Demand.v1")]
#[repr(C)]
pub struct Demand {
    /// Raised each time the learner re-splits the same version's chunks (actors came or went).
    pub revision: u32,
    /// Chunks the iteration needs in all.
    pub chunks: u32,
    /// Per actor id: chunks to collect, or [`QUOTA_JOIN`].
    pub quota: [u16; MAX_DEMAND_IDS],
}

/// Size of a [`Demand`] on the wire.
pub const DEMAND_BYTES: usize = 8 + 2 * MAX_DEMAND_IDS;

impl Default for Demand {
    /// No chunks asked of anyone; every id joins.
    fn default() -> Self {
        Demand {
            revision: 0,
            chunks: 0,
            quota: [QUOTA_JOIN; MAX_DEMAND_IDS],
        }
    }
}

impl Demand {
    /// `chunks` split over the `present` ids (ascending, each `< MAX_DEMAND_IDS`), after
    /// `taken[id]` chunks already taken from each id (present or not): the untaken ones go to
    /// the present ids
    /// in id order, the first `untaken % present` one more. Every other id joins. With no id
    /// present every id joins.
    pub fn split(revision: u32, chunks: u32, present: &[u32], taken: &[u32]) -> Demand {
        let mut demand = Demand {
            revision,
            chunks,
            ..Demand::default()
        };
        if present.is_empty() {
            return demand;
        }
        let mut quota: Vec<u32> = present
            .iter()
            .map(|&id| taken.get(id as usize).copied().unwrap_or(0))
            .collect();
        // One untaken chunk at a time to the present id with the fewest so far (the lowest id
        // among equals): totals as even as what was taken allows.
        for _ in 0..chunks.saturating_sub(taken.iter().sum()) {
            let fewest = (0..quota.len())
                .min_by_key(|&i| quota[i])
                .expect("present is not empty");
            quota[fewest] += 1;
        }
        for (&id, &q) in present.iter().zip(&quota) {
            demand.quota[id as usize] = q.min(u32::from(QUOTA_JOIN - 1)) as u16;
        }
        demand
    }

    /// The quota of `actor`; [`ChunkQuota::Join`] for an id beyond the table.
    pub fn quota_of(&self, actor: u32) -> ChunkQuota {
        match self.quota.get(actor as usize) {
            Some(&QUOTA_JOIN) | None => ChunkQuota::Join,
            Some(&n) => ChunkQuota::Chunks(u32::from(n)),
        }
    }

    /// The demand's bytes, little-endian, in field order (as in shared memory).
    pub fn to_le_bytes(&self) -> [u8; DEMAND_BYTES] {
        let mut out = [0u8; DEMAND_BYTES];
        out[0..4].copy_from_slice(&self.revision.to_le_bytes());
        out[4..8].copy_from_slice(&self.chunks.to_le_bytes());
        for (i, q) in self.quota.iter().enumerate() {
            out[8 + 2 * i..10 + 2 * i].copy_from_slice(&q.to_le_bytes());
        }
        out
    }

    /// Reads [`Self::to_le_bytes`]'s bytes.
    pub fn from_le_bytes(bytes: &[u8; DEMAND_BYTES]) -> Demand {
        let le32 = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
        let mut quota = [0u16; MAX_DEMAND_IDS];
        for (i, q) in quota.iter_mut().enumerate() {
            *q = u16::from_le_bytes([bytes[8 + 2 * i], bytes[9 + 2 * i]]);
        }
        Demand {
            revision: le32(0),
            chunks: le32(4),
            quota,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quotas(d: &Demand, ids: u32) -> Vec<ChunkQuota> {
        (0..ids).map(|id| d.quota_of(id)).collect()
    }

    #[test]
    fn chunks_are_split_in_id_order_with_the_remainder_first() {
        use ChunkQuota::{Chunks, Join};
        let d = Demand::split(0, 4, &[0, 1, 2, 3], &[]);
        assert_eq!(
            quotas(&d, 5),
            [Chunks(1), Chunks(1), Chunks(1), Chunks(1), Join]
        );
        let d = Demand::split(0, 4, &[0], &[]);
        assert_eq!(quotas(&d, 2), [Chunks(4), Join]);
        let d = Demand::split(0, 4, &[1, 3, 4], &[]);
        assert_eq!(quotas(&d, 5), [Join, Chunks(2), Join, Chunks(1), Chunks(1)]);
        // More actors than chunks: the last wait.
        let d = Demand::split(0, 2, &[0, 1, 2], &[]);
        assert_eq!(quotas(&d, 3), [Chunks(1), Chunks(1), Chunks(0)]);
        // Every id joins when none is present.
        assert_eq!(quotas(&Demand::split(0, 4, &[], &[]), 2), [Join, Join]);
        // The quotas add up to the chunks.
        for present in 1..=9u32 {
            let ids: Vec<u32> = (0..present).collect();
            let d = Demand::split(0, 7, &ids, &[]);
            let sum: u32 = ids.iter().map(|&i| d.quota_of(i).chunks()).sum();
            assert_eq!(sum, 7, "{present} present");
        }
    }

    #[test]
    fn a_resplit_keeps_what_was_taken_and_spreads_the_rest() {
        use ChunkQuota::{Chunks, Join};
        // Four present, each owed one; actor 0 delivered, 2 and 3 went silent: the three chunks
        // left make the totals even, two each.
        let d = Demand::split(1, 4, &[0, 1], &[1, 0, 0, 0]);
        assert_eq!(d.revision, 1);
        assert_eq!(quotas(&d, 4), [Chunks(2), Chunks(2), Join, Join]);
        // What was taken is kept even where it is uneven.
        let d = Demand::split(1, 4, &[0, 1], &[3, 0]);
        assert_eq!(quotas(&d, 2), [Chunks(3), Chunks(1)]);
        // A silent actor's taken chunks still count: only the untaken are spread.
        let d = Demand::split(2, 4, &[1], &[1, 0, 1, 0]);
        assert_eq!(quotas(&d, 3), [Join, Chunks(2), Join]);
        // Taken beyond the chunks (a join chunk on top): nobody is asked for more.
        let d = Demand::split(3, 2, &[0, 1], &[2, 1]);
        assert_eq!(quotas(&d, 2), [Chunks(2), Chunks(1)]);
    }

    #[test]
    fn the_wire_bytes_round_trip_and_are_little_endian() {
        let d = Demand::split(7, 5, &[0, 2, 255], &[]);
        let bytes = d.to_le_bytes();
        assert_eq!(&bytes[0..8], &[7, 0, 0, 0, 5, 0, 0, 0]);
        assert_eq!(&bytes[8..14], &[2, 0, 0xff, 0xff, 2, 0]);
        assert_eq!(&bytes[DEMAND_BYTES - 2..], &[1, 0]);
        assert_eq!(Demand::from_le_bytes(&bytes), d);
        assert_eq!(std::mem::size_of::<Demand>(), DEMAND_BYTES);
    }
}
