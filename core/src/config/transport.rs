//! iceoryx2 transport between actors and learner (DESIGN §4).

use super::error::Validator;
use serde::{Deserialize, Serialize};

/// Shared-memory service names, sizes and timeouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TransportConfig {
    /// iceoryx2 global prefix; tests give every run its own so parallel runs never share shared
    /// memory. Default `"pegmarl_"`.
    pub prefix: String,
    /// Run id in the service names `pegmarl/<run-id>/trajectories` and `pegmarl/<run-id>/policy`.
    /// Default `"default"`.
    pub run_id: String,
    /// Extra publisher slots beyond the actor count, so restarted actors can join. Default `4`.
    pub publisher_headroom: usize,
    /// Milliseconds the learner waits for an actor's share before dropping it from the
    /// iteration. Default `10000`.
    pub actor_timeout_ms: u64,
    /// Env steps per trajectory chunk (per actor). Default `1024`.
    pub chunk_steps: u32,
}

impl Default for TransportConfig {
    fn default() -> Self {
        TransportConfig {
            prefix: "pegmarl_".to_owned(),
            run_id: "default".to_owned(),
            publisher_headroom: 4,
            actor_timeout_ms: 10_000,
            chunk_steps: 1024,
        }
    }
}

impl TransportConfig {
    pub(crate) fn validate(&self, v: &mut Validator) {
        let name_ok = |s: &str| {
            !s.is_empty()
                && s.len() <= 64
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        };
        v.check(
            name_ok(&self.prefix),
            "transport.prefix",
            format!("must be 1-64 chars of [A-Za-z0-9_-], got `{}`", self.prefix),
        );
        v.check(
            name_ok(&self.run_id),
            "transport.run_id",
            format!("must be 1-64 chars of [A-Za-z0-9_-], got `{}`", self.run_id),
        );
        v.check(
            self.actor_timeout_ms >= 1,
            "transport.actor_timeout_ms",
            "must be >= 1",
        );
        v.check(
            self.chunk_steps >= 1,
            "transport.chunk_steps",
            "must be >= 1",
        );
    }
}
