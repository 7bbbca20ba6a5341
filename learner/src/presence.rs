//! Which actor ids an iteration's chunks are asked of (DESIGN §4): the ids the learner counts
//! as *present*. At the start these are `0..actors.count` (the actors the launcher starts).
//! An id stops counting when it owed chunks and stayed silent past
//! `transport.actor_timeout_ms` (killed, hung, never started), so its chunks go to the others
//! and later iterations do not wait for it. An id counts again, or for the first time, when
//! the learner accepts a chunk of it (an actor started by hand or restarted joins with one
//! chunk collected with the current weights). A rejected chunk admits nothing: one forged
//! header for an absent id must not make the iteration wait for it. An actor that announced it
//! leaves stops counting at once, and only a new process under its id (a restart, as the
//! receiver counts them) counts again: chunks its predecessor queued before it left do not.

/// Presence of the actor ids `0..max`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActorPresence {
    present: Vec<bool>,
    /// Per id that announced it leaves: the receiver's restart count of the id then.
    left_at: Vec<Option<u64>>,
}

impl ActorPresence {
    /// Ids `0..max`, of which `0..initial` count as present.
    pub fn new(max: usize, initial: usize) -> Self {
        ActorPresence {
            present: (0..max).map(|id| id < initial).collect(),
            left_at: vec![None; max],
        }
    }

    /// Number of actor ids (`actors.max`).
    pub fn max(&self) -> usize {
        self.present.len()
    }

    /// Whether `actor` is an id of the run (`0..actors.max`).
    pub fn is_known(&self, actor: u32) -> bool {
        (actor as usize) < self.present.len()
    }

    /// Whether `actor` counts as present.
    pub fn is_present(&self, actor: u32) -> bool {
        self.present.get(actor as usize).copied().unwrap_or(false)
    }

    /// The present ids, ascending.
    pub fn present_ids(&self) -> Vec<u32> {
        (0..self.present.len() as u32)
            .filter(|&id| self.present[id as usize])
            .collect()
    }

    /// Ids that do not count as present.
    pub fn absent_count(&self) -> usize {
        self.present.iter().filter(|&&p| !p).count()
    }

    /// Counts `actor` as present (a chunk of it was accepted, with the receiver's restart
    /// count of the id at `restarts`); whether it was not before. An id that announced it
    /// leaves counts again only for a chunk of a later process under it.
    pub fn admit(&mut self, actor: u32, restarts: u64) -> bool {
        let id = actor as usize;
        if id >= self.present.len()
            || self.present[id]
            || self.left_at[id].is_some_and(|r| restarts <= r)
        {
            return false;
        }
        self.present[id] = true;
        self.left_at[id] = None;
        tracing::info!(actor_id = actor, "actor joined: chunks are asked of it");
        true
    }

    /// `actor` announced it leaves: stops counting it; whether it counted. `restarts` is the
    /// receiver's restart count of the id when its current process has sent chunks (they may
    /// still be queued: they do not bring it back), `None` when it has sent none.
    pub fn leave(&mut self, actor: u32, restarts: Option<u64>) -> bool {
        let id = actor as usize;
        if id >= self.present.len() {
            return false;
        }
        self.left_at[id] = restarts;
        std::mem::replace(&mut self.present[id], false)
    }

    /// Stops counting `actor` as present.
    pub fn drop_actor(&mut self, actor: u32) {
        if let Some(p) = self.present.get_mut(actor as usize) {
            *p = false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_launched_ids_start_present_and_others_join_by_a_chunk() {
        let mut p = ActorPresence::new(4, 2);
        assert_eq!(p.present_ids(), vec![0, 1]);
        assert_eq!(p.absent_count(), 2);
        assert!(p.admit(3, 0));
        assert!(!p.admit(3, 0), "admitted once");
        assert!(!p.admit(4, 0), "not an id of the run");
        assert_eq!(p.present_ids(), vec![0, 1, 3]);
        p.drop_actor(0);
        assert_eq!(p.present_ids(), vec![1, 3]);
        assert!(p.is_known(3) && !p.is_known(4));
        assert!(!p.is_present(0) && p.is_present(1));
        assert_eq!(p.max(), 4);
    }

    #[test]
    fn an_actor_that_left_counts_again_only_as_a_new_process() {
        let mut p = ActorPresence::new(2, 2);
        assert!(p.leave(1, Some(3)));
        assert!(!p.leave(1, Some(3)), "it no longer counted");
        assert_eq!(p.present_ids(), vec![0]);
        // A chunk it queued before it left is no return ...
        assert!(!p.admit(1, 3));
        // ... one of its restarted successor is.
        assert!(p.admit(1, 4));
        assert_eq!(p.present_ids(), vec![0, 1]);
        // One that sent nothing before it left: the next chunk under its id is a new process.
        assert!(p.leave(0, None));
        assert!(p.admit(0, 0));
        // A leave notice for an id outside the run changes nothing.
        assert!(!p.leave(2, None));
    }
}
