//! Network settings of the discriminator service (DESIGN §5, §8).

use super::error::Validator;
use super::tls::TlsConfig;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// How the discriminator service listens and what it accepts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    /// Listen address. Default `"127.0.0.1:50051"` (loopback only).
    pub bind: String,
    /// Allow a non-loopback bind address without TLS. Default `false`.
    pub allow_insecure_bind: bool,
    /// TLS of the service (`[service.tls]`): with `cert` and `key` the service speaks TLS
    /// only, and the learner verifies it with `ca` (or `cert`). Default: none.
    pub tls: TlsConfig,
    /// Optional bearer token every request must carry (`authorization: Bearer <token>`).
    /// Default `None`.
    pub token: Option<String>,
    /// Largest encoded gRPC message accepted or sent, in bytes, in `[1024, 2^30]`. Default
    /// unset: sized from the scenario by [`sized_message_limit`] — twice the largest valid
    /// request (an `Update` with every agent's batch at `max_rows_per_request` rows), so an
    /// invalid message cannot make the service buffer much more than a valid one.
    pub max_message_bytes: Option<usize>,
    /// Largest number of rows in one request (per batch). Default `65536`.
    pub max_rows_per_request: u32,
    /// Directory under which `LoadDemonstrations` may read sets by path (a request's `path` is
    /// relative to it; absolute paths, `..` and links may not leave it); `None` refuses path
    /// loads (inline `rows` always work). The demonstrations a service starts with (`--demos`)
    /// are not affected. Default `None`.
    pub demos_root: Option<PathBuf>,
    /// Directory of the service's checkpoints; `None` disables checkpoints. Default `None`.
    pub checkpoint_dir: Option<PathBuf>,
    /// Seconds between metric log lines. Default `10`.
    pub metrics_interval_s: u64,
    /// `ShapedReward` batches of at most this many rows are scored on the async worker that
    /// received them; larger ones on a blocking thread so they never stall other requests.
    /// Default `1024`.
    pub inline_rows: u32,
    /// Milliseconds the learner keeps retrying a discriminator service that is unreachable
    /// (restarting from its checkpoint on the same address) before it gives up; `0` fails on
    /// the first error. The iteration waits meanwhile. Default `60000`.
    pub reconnect_timeout_ms: u64,
    /// Threads an `Update` (or `UpdateAndShape`) trains the agents' discriminators on; the
    /// agents are independent (each has its own random stream), so the result is the same for
    /// any value. `0` = one per core the service may use, capped at the number of agents.
    /// Default `0`.
    pub threads: u32,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            bind: "127.0.0.1:50051".to_owned(),
            allow_insecure_bind: false,
            tls: TlsConfig::default(),
            token: None,
            max_message_bytes: None,
            max_rows_per_request: 65_536,
            demos_root: None,
            checkpoint_dir: None,
            metrics_interval_s: 10,
            inline_rows: 1024,
            reconnect_timeout_ms: 60_000,
            threads: 0,
        }
    }
}

/// Largest message limit a config may set (1 GiB).
pub const MAX_MESSAGE_LIMIT: usize = 1 << 30;

/// Twice the largest valid request of a service with `agents` agents of `personal_dim`-long
/// personal states and `max_rows` rows per batch (each row at most: states and next states as
/// `f32`, an action varint of ≤ 5 bytes, an environment reward; plus framing), at least 64 KiB
/// and at most [`MAX_MESSAGE_LIMIT`]. lava-2 (2 agents, 2-long states) with the default 65,536
/// rows: 6,555,904 bytes.
pub fn sized_message_limit(max_rows: u32, agents: usize, personal_dim: usize) -> usize {
    let per_row = 8 * personal_dim as u64 + 9;
    let agents = agents.max(1) as u64;
    let largest = u64::from(max_rows) * per_row * agents + 64 * agents + 1024;
    usize::try_from(2 * largest)
        .unwrap_or(MAX_MESSAGE_LIMIT)
        .clamp(64 << 10, MAX_MESSAGE_LIMIT)
}

impl ServiceConfig {
    /// The message limit of a service (or its client) for `agents` agents of `personal_dim`-long
    /// personal states: `max_message_bytes` if set, else [`sized_message_limit`].
    pub fn message_limit(&self, agents: usize, personal_dim: usize) -> usize {
        self.max_message_bytes
            .unwrap_or_else(|| sized_message_limit(self.max_rows_per_request, agents, personal_dim))
    }

    pub(crate) fn validate(&self, v: &mut Validator) {
        match self.bind.parse::<std::net::SocketAddr>() {
            Ok(addr) => v.check(
                addr.ip().is_loopback()
                    || self.tls.server_files().is_some()
                    || self.allow_insecure_bind,
                "service.bind",
                format!(
                    "`{}` is not a loopback address; give the service a certificate \
                     (service.tls.cert and service.tls.key), or set \
                     service.allow_insecure_bind = true to expose it without TLS",
                    self.bind
                ),
            ),
            Err(e) => v.check(false, "service.bind", format!("`{}`: {e}", self.bind)),
        }
        self.tls.validate(v, "service.tls");
        if let Some(max) = self.max_message_bytes {
            v.check(
                (1024..=MAX_MESSAGE_LIMIT).contains(&max),
                "service.max_message_bytes",
                format!("must be in [1024, 2^30], got {max}"),
            );
        }
        v.check(
            self.max_rows_per_request >= 1,
            "service.max_rows_per_request",
            "must be >= 1",
        );
        v.check(
            self.token.as_deref().is_none_or(super::is_valid_token),
            "service.token",
            super::TOKEN_RULE,
        );
        v.check(
            self.metrics_interval_s >= 1,
            "service.metrics_interval_s",
            "must be >= 1",
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unset, the limit follows the scenario (hand-computed for lava-2 and a one-row service);
    /// set, it is taken as is and checked.
    #[test]
    fn the_message_limit_is_sized_from_the_scenario_unless_set() {
        let c = ServiceConfig::default();
        // 2 · (65,536 rows · (8·2 + 9) bytes · 2 agents + 64 · 2 + 1,024).
        assert_eq!(c.message_limit(2, 2), 6_555_904);
        assert_eq!(sized_message_limit(1, 1, 2), 64 << 10);
        assert_eq!(sized_message_limit(u32::MAX, 5, 10), MAX_MESSAGE_LIMIT);
        let set = ServiceConfig {
            max_message_bytes: Some(4096),
            ..ServiceConfig::default()
        };
        assert_eq!(set.message_limit(2, 2), 4096);
        let mut v = Validator::default();
        ServiceConfig {
            max_message_bytes: Some(100),
            ..ServiceConfig::default()
        }
        .validate(&mut v);
        let e = v.finish().unwrap_err().to_string();
        assert!(e.contains("service.max_message_bytes"), "{e}");
    }
}
