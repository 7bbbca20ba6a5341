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
    /// Largest encoded gRPC message accepted or sent, in bytes. Default `64 MiB`.
    pub max_message_bytes: usize,
    /// Largest number of rows in one request (per batch). Default `65536`.
    pub max_rows_per_request: u32,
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
}

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            bind: "127.0.0.1:50051".to_owned(),
            allow_insecure_bind: false,
            tls: TlsConfig::default(),
            token: None,
            max_message_bytes: 64 << 20,
            max_rows_per_request: 65_536,
            checkpoint_dir: None,
            metrics_interval_s: 10,
            inline_rows: 1024,
            reconnect_timeout_ms: 60_000,
        }
    }
}

impl ServiceConfig {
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
        v.check(
            (1024..=(1 << 30)).contains(&self.max_message_bytes),
            "service.max_message_bytes",
            format!("must be in [1024, 2^30], got {}", self.max_message_bytes),
        );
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
