//! Rollout actors (DESIGN §4).
//!
//! An iteration's batch is `chunks_per_iteration` chunks of `envs_per_actor` envs each, however
//! many actor processes collect them: with fewer actors each collects more chunks per policy
//! version, with more the chunks are spread wider. `count` says how many the launcher starts;
//! `max` how many may be connected at once (actors started by hand join a running learner).

use super::error::Validator;
use serde::{Deserialize, Serialize};

/// Most actor ids a run can have (the policy header's quota table has one entry per id).
pub const MAX_ACTOR_IDS: u32 = 256;

/// How many actor processes run, how many environments each steps, and how an iteration's
/// batch is cut into chunks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActorConfig {
    /// Number of actor processes `pegmarl train` starts (ids `0..count`), and the default of
    /// `max` and `chunks_per_iteration`. Default `2`.
    pub count: u32,
    /// Vectorised environments per actor (and per chunk). Default `16`.
    pub envs_per_actor: u32,
    /// Actor ids that may be connected to the learner at once: ids `0..max`. Actors beyond
    /// `count` are started by hand and join a running learner. `0` (the default) means `count`.
    pub max: u32,
    /// Chunks in one iteration's batch: `ppo.buffer_steps` is split into this many chunks of
    /// `envs_per_actor` envs, and the learner trains once it holds them all, whichever actors
    /// collected them. It fixes the batch's shape, so the number of actors present changes
    /// only the speed; it is also the most actors that collect at once. `0` (the default)
    /// means `count`.
    pub chunks_per_iteration: u32,
}

impl Default for ActorConfig {
    fn default() -> Self {
        ActorConfig {
            count: 2,
            envs_per_actor: 16,
            max: 0,
            chunks_per_iteration: 0,
        }
    }
}

impl ActorConfig {
    /// Actor ids `0..max_ids()` may connect: `max`, or `count` when it is 0.
    pub fn max_ids(&self) -> u32 {
        if self.max == 0 { self.count } else { self.max }
    }

    /// Chunks per iteration: `chunks_per_iteration`, or `count` when it is 0.
    pub fn chunks(&self) -> u32 {
        if self.chunks_per_iteration == 0 {
            self.count
        } else {
            self.chunks_per_iteration
        }
    }

    pub(crate) fn validate(&self, v: &mut Validator) {
        v.check(
            (1..=MAX_ACTOR_IDS).contains(&self.count),
            "actors.count",
            format!("must be in [1, {MAX_ACTOR_IDS}]"),
        );
        v.check(
            (1..=4096).contains(&self.envs_per_actor),
            "actors.envs_per_actor",
            "must be in [1, 4096]",
        );
        v.check(
            self.max == 0 || (self.count..=MAX_ACTOR_IDS).contains(&self.max),
            "actors.max",
            format!(
                "must be 0 (= actors.count) or in [actors.count = {}, {MAX_ACTOR_IDS}]",
                self.count
            ),
        );
        v.check(
            self.chunks_per_iteration <= 4096,
            "actors.chunks_per_iteration",
            "must be 0 (= actors.count) or in [1, 4096]",
        );
    }
}
