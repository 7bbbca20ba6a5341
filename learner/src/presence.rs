//! Which actor ids an iteration's chunks are asked of (DESIGN §4): the ids the learner counts
//! as *present*. At the start these are `0..actors.count` (the actors the launcher starts).
//! An id stops counting when it owed chunks and stayed silent past
//! `transport.actor_timeout_ms` (killed, hung, never started), so its chunks go to the others
//! and later iterations do not wait for it. An id counts again, or for the first time, when
//! the learner accepts a chunk of it (an actor started by hand or restarted joins with one
//! chunk collected with the current weights). A rejected chunk admits nothing: one forged
//! header for an absent id must not make the iteration wait for it.

/// Presence of the actor ids `0..max`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActorPresence {
    present: Vec<bool>,
}

impl ActorPresence {
    /// Ids `0..max`, of which `0..initial` count as present.
    pub fn new(max: usize, initial: usize) -> Self {
        ActorPresence {
            present: (0..max).map(|id| id < initial).collect(),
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

    /// Counts `actor` as present (a chunk of it was accepted); whether it was not before.
    pub fn admit(&mut self, actor: u32) -> bool {
        match self.present.get_mut(actor as usize) {
            Some(p) if !*p => {
                *p = true;
                tracing::info!(actor_id = actor, "actor joined: chunks are asked of it");
                true
            }
            _ => false,
        }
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
        assert!(p.admit(3));
        assert!(!p.admit(3), "admitted once");
        assert!(!p.admit(4), "not an id of the run");
        assert_eq!(p.present_ids(), vec![0, 1, 3]);
        p.drop_actor(0);
        assert_eq!(p.present_ids(), vec![1, 3]);
        assert!(p.is_known(3) && !p.is_known(4));
        assert!(!p.is_present(0) && p.is_present(1));
        assert_eq!(p.max(), 4);
    }
}
