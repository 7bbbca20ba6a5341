//! Versioned model state: immutable snapshots for readers, one training state for the writer.
//!
//! Readers (`ShapedReward`, `Info`) take an `Arc` of the current [`Snapshot`] under a read lock
//! held only for the clone, then score with it lock-free: a concurrent `Update` trains its own
//! copy of the weights ([`Training`]) and publishes a complete new snapshot with a new version in
//! one pointer swap. A reader therefore never sees half-updated weights, and every answer names
//! the version of the snapshot it used.

use crate::model::{AgentLayout, AgentTrainer, DiscriminatorPair};
use pegmarl_core::demo::AgentDemos;
use std::sync::{Arc, RwLock};

/// Demonstration counts of one agent, for `Info`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DemoCounts {
    /// Rows.
    pub rows: u64,
    /// Episodes (0 for inline rows without boundaries).
    pub episodes: u64,
}

impl DemoCounts {
    /// Counts of a demonstration set.
    pub fn of(demos: &AgentDemos) -> Self {
        DemoCounts {
            rows: demos.rows() as u64,
            episodes: demos.episodes() as u64,
        }
    }
}

/// What readers see: the weights of one model version.
#[derive(Debug)]
pub struct Snapshot {
    /// Model version: 0 for freshly initialised weights, +1 per `Update`.
    pub version: u64,
    /// Number of updates applied (the η schedule's `k`).
    pub iteration: u64,
    /// Per agent, the two discriminators.
    pub models: Vec<Arc<DiscriminatorPair>>,
    /// Per agent, the demonstration counts.
    pub demo_counts: Vec<DemoCounts>,
}

/// The current snapshot, swapped atomically.
#[derive(Debug)]
pub struct SnapshotCell {
    current: RwLock<Arc<Snapshot>>,
}

impl SnapshotCell {
    /// A cell holding `initial`.
    pub fn new(initial: Snapshot) -> Self {
        SnapshotCell {
            current: RwLock::new(Arc::new(initial)),
        }
    }

    /// The current snapshot.
    pub fn load(&self) -> Arc<Snapshot> {
        // A poisoned lock only means a writer panicked between two whole-pointer states; the
        // pointer inside is still a complete snapshot.
        self.current
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// Replaces the current snapshot.
    pub fn publish(&self, next: Snapshot) {
        let next = Arc::new(next);
        *self
            .current
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = next;
    }
}

/// The writer side: trainers (weights + optimisers) and demonstrations of every agent.
#[derive(Debug)]
pub struct Training {
    /// Per agent, its trainer.
    pub agents: Vec<AgentTrainer>,
    /// Per agent, its demonstrations.
    pub demos: Vec<Arc<AgentDemos>>,
    /// Version of the weights held by the trainers.
    pub version: u64,
    /// Updates applied so far.
    pub iteration: u64,
}

impl Training {
    /// The agents' layouts.
    pub fn layouts(&self) -> Vec<AgentLayout> {
        self.agents.iter().map(|a| a.layout).collect()
    }

    /// A snapshot of the current weights. `previous` lets agents whose weights did not change
    /// (not in the last update) share their `Arc` instead of being copied.
    pub fn snapshot(&self, previous: Option<(&Snapshot, &[bool])>) -> Snapshot {
        let models = self
            .agents
            .iter()
            .enumerate()
            .map(|(i, a)| match previous {
                Some((prev, changed)) if !changed[i] => prev.models[i].clone(),
                _ => Arc::new(a.pair()),
            })
            .collect();
        Snapshot {
            version: self.version,
            iteration: self.iteration,
            models,
            demo_counts: self.demos.iter().map(|d| DemoCounts::of(d)).collect(),
        }
    }
}
