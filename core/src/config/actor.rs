//! Rollout actors (DESIGN §4).

use super::error::Validator;
use serde::{Deserialize, Serialize};

/// How many actor processes run and how many environments each steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActorConfig {
    /// Number of actor processes. Default `2`.
    pub count: u32,
    /// Vectorised environments per actor. Default `16`.
    pub envs_per_actor: u32,
}

impl Default for ActorConfig {
    fn default() -> Self {
        ActorConfig {
            count: 2,
            envs_per_actor: 16,
        }
    }
}

impl ActorConfig {
    pub(crate) fn validate(&self, v: &mut Validator) {
        v.check(
            (1..=256).contains(&self.count),
            "actors.count",
            "must be in [1, 256]",
        );
        v.check(
            (1..=4096).contains(&self.envs_per_actor),
            "actors.envs_per_actor",
            "must be in [1, 4096]",
        );
    }
}
