//! iceoryx2 transport between actors and learner (DESIGN §4), and the gRPC stream that
//! replaces it for actors on other hosts (DESIGN §9).

use super::error::Validator;
use super::tls::TlsConfig;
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
    /// Milliseconds an actor may owe chunks without sending any before the learner stops
    /// counting it and gives its chunks to the others. Default `10000`.
    pub actor_timeout_ms: u64,
    /// Not used: a chunk is `ppo.buffer_steps / (actors.chunks_per_iteration ×
    /// actors.envs_per_actor)` steps per env. Configs written before it was removed carry
    /// `chunk_steps = 1024`; the key is still read (and ignored) so their runs
    /// load and resume, and it is no longer written.
    #[serde(rename = "chunk_steps", skip_serializing)]
    pub legacy_chunk_steps: Option<u32>,
    /// Chunks the learner's queue holds per actor before backpressure blocks that actor's
    /// `send` (nothing is dropped: the actor waits). Default `4`.
    pub learner_queue_chunks: usize,
    /// Chunks the learner may hold (zero-copy) at the same time before it must release one.
    /// Default `8`.
    pub learner_max_borrowed_chunks: usize,
    /// Milliseconds an actor's `send` waits under backpressure (learner queue full) before it
    /// gives up with a retryable error instead of blocking forever on a stuck learner.
    /// Default `30000`.
    pub send_timeout_ms: u64,
    /// Address the learner serves `pegmarl.learner.v1.TrajectoryIngest` on, for actors on
    /// other hosts (e.g. `"127.0.0.1:50052"`; port 0 picks a free one). `None` serves no gRPC.
    /// Default `None`.
    pub grpc_bind: Option<String>,
    /// Allow a non-loopback `grpc_bind` without TLS (trusted networks only). Default `false`.
    pub grpc_allow_insecure_bind: bool,
    /// TLS of the ingest (`[transport.grpc_tls]`): with `cert` and `key` the learner serves
    /// it with TLS only; gRPC actors verify it with `ca` (or `cert`), and an actor config with
    /// only `ca` connects with TLS. Default: none.
    pub grpc_tls: TlsConfig,
    /// Largest gRPC message (one chunk or one weight vector, encoded) the learner and a
    /// gRPC actor accept or send, in bytes. Default `64 MiB`.
    pub grpc_max_message_bytes: usize,
    /// URL of a learner's gRPC ingest service (`http://HOST:PORT`): an actor with it set
    /// exchanges chunks and weights over gRPC instead of shared memory
    /// (`pegmarl actor --learner-grpc` sets it for one actor). Default `None`.
    pub learner_grpc: Option<String>,
    /// Bearer token of the learner's gRPC ingest: when set, the learner refuses `PushChunks` and
    /// `SubscribePolicy` calls without `authorization: Bearer <token>` and gRPC actors send it.
    /// Without `grpc_tls` it travels in clear text. Default `None`: a learner that serves the
    /// ingest then makes one for the run (`grpc.token` in its run directory, readable by its
    /// owner only) unless `grpc_allow_unauthenticated`.
    pub grpc_token: Option<String>,
    /// Serve the ingest without a token when `grpc_token` is unset
    /// (`--grpc-allow-unauthenticated`): any client that reaches the port may then push chunks
    /// and read every version of the policy. Default `false`.
    pub grpc_allow_unauthenticated: bool,
}

impl Default for TransportConfig {
    fn default() -> Self {
        TransportConfig {
            prefix: "pegmarl_".to_owned(),
            run_id: "default".to_owned(),
            publisher_headroom: 4,
            actor_timeout_ms: 10_000,
            legacy_chunk_steps: None,
            learner_queue_chunks: 4,
            learner_max_borrowed_chunks: 8,
            send_timeout_ms: 30_000,
            grpc_bind: None,
            grpc_allow_insecure_bind: false,
            grpc_tls: TlsConfig::default(),
            grpc_max_message_bytes: 64 << 20,
            learner_grpc: None,
            grpc_token: None,
            grpc_allow_unauthenticated: false,
        }
    }
}

impl TransportConfig {
    /// Checks this section on its own, as [`super::RunConfig::validate`] does; for processes
    /// that are handed a transport config without a whole run config.
    pub fn check(&self) -> Result<(), super::ConfigError> {
        let v = &mut Validator::default();
        self.validate(v);
        v.finish()
    }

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
            (1..=1024).contains(&self.learner_queue_chunks),
            "transport.learner_queue_chunks",
            format!("must be in [1, 1024], got {}", self.learner_queue_chunks),
        );
        v.check(
            (1..=4096).contains(&self.learner_max_borrowed_chunks),
            "transport.learner_max_borrowed_chunks",
            format!(
                "must be in [1, 4096], got {}",
                self.learner_max_borrowed_chunks
            ),
        );
        v.check(
            self.send_timeout_ms >= 1,
            "transport.send_timeout_ms",
            "must be >= 1",
        );
        if let Some(bind) = &self.grpc_bind {
            match bind.parse::<std::net::SocketAddr>() {
                Ok(addr) => v.check(
                    addr.ip().is_loopback()
                        || self.grpc_tls.server_files().is_some()
                        || self.grpc_allow_insecure_bind,
                    "transport.grpc_bind",
                    format!(
                        "`{bind}` is not a loopback address; give the ingest a certificate \
                         (transport.grpc_tls.cert and transport.grpc_tls.key), or set \
                         transport.grpc_allow_insecure_bind = true to expose it without TLS"
                    ),
                ),
                Err(e) => v.check(false, "transport.grpc_bind", format!("`{bind}`: {e}")),
            }
        }
        self.grpc_tls.validate(v, "transport.grpc_tls");
        v.check(
            (1024..=(1 << 30)).contains(&self.grpc_max_message_bytes),
            "transport.grpc_max_message_bytes",
            format!(
                "must be in [1024, 2^30], got {}",
                self.grpc_max_message_bytes
            ),
        );
        v.check(
            self.grpc_token.as_deref().is_none_or(super::is_valid_token),
            "transport.grpc_token",
            super::TOKEN_RULE,
        );
        if let Some(url) = &self.learner_grpc {
            let rest = url
                .strip_prefix("http://")
                .or_else(|| url.strip_prefix("https://"))
                .unwrap_or("");
            v.check(
                !rest.is_empty() && !rest.contains(char::is_whitespace),
                "transport.learner_grpc",
                format!("must be `http://HOST:PORT` or `https://HOST:PORT`, got `{url}`"),
            );
        }
        v.check(
            self.publisher_headroom <= 1024,
            "transport.publisher_headroom",
            format!("must be <= 1024, got {}", self.publisher_headroom),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigError;

    fn field_of(config: &TransportConfig) -> String {
        match config.check() {
            Err(ConfigError::Invalid { field, .. }) => field,
            other => panic!("expected an invalid field, got {other:?}"),
        }
    }

    #[test]
    fn defaults_are_valid() {
        TransportConfig::default().check().unwrap();
    }

    #[test]
    fn grpc_binds_loopback_unless_allowed() {
        let loopback = TransportConfig {
            grpc_bind: Some("127.0.0.1:0".to_owned()),
            learner_grpc: Some("http://10.0.0.2:50052".to_owned()),
            ..TransportConfig::default()
        };
        loopback.check().unwrap();
        let exposed = TransportConfig {
            grpc_bind: Some("0.0.0.0:50052".to_owned()),
            grpc_allow_insecure_bind: true,
            ..TransportConfig::default()
        };
        exposed.check().unwrap();
    }

    #[test]
    fn limits_name_their_field() {
        let d = TransportConfig::default;
        let cases = [
            (
                TransportConfig {
                    learner_queue_chunks: 0,
                    ..d()
                },
                "transport.learner_queue_chunks",
            ),
            (
                TransportConfig {
                    learner_max_borrowed_chunks: 0,
                    ..d()
                },
                "transport.learner_max_borrowed_chunks",
            ),
            (
                TransportConfig {
                    send_timeout_ms: 0,
                    ..d()
                },
                "transport.send_timeout_ms",
            ),
            (
                TransportConfig {
                    publisher_headroom: 5000,
                    ..d()
                },
                "transport.publisher_headroom",
            ),
            (
                TransportConfig {
                    run_id: "a/b".to_owned(),
                    ..d()
                },
                "transport.run_id",
            ),
            (
                TransportConfig {
                    grpc_bind: Some("0.0.0.0:50052".to_owned()),
                    ..d()
                },
                "transport.grpc_bind",
            ),
            (
                TransportConfig {
                    grpc_bind: Some("localhost".to_owned()),
                    ..d()
                },
                "transport.grpc_bind",
            ),
            (
                TransportConfig {
                    grpc_max_message_bytes: 10,
                    ..d()
                },
                "transport.grpc_max_message_bytes",
            ),
            (
                TransportConfig {
                    learner_grpc: Some("10.0.0.2:50052".to_owned()),
                    ..d()
                },
                "transport.learner_grpc",
            ),
        ];
        for (config, field) in cases {
            assert_eq!(field_of(&config), field);
        }
    }
}
