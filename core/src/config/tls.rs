//! TLS on a gRPC endpoint (DESIGN §8): `[service.tls]` for the discriminator service,
//! `[transport.grpc_tls]` for the learner's ingest. One section serves both sides, since every
//! process of a run reads the same config: the server process uses `cert` and `key`, clients
//! use `ca` (or, for a self-signed certificate, `cert` itself) to verify it.

use super::error::Validator;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// PEM files of one endpoint's TLS. Every field defaults to `None`: no TLS.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TlsConfig {
    /// The server's certificate chain (PEM). With `key`, the server serves TLS only, and a
    /// non-loopback bind needs no `allow_insecure_bind`. Default `None`.
    pub cert: Option<PathBuf>,
    /// The server's private key (PEM, PKCS#8, PKCS#1 or SEC1), for `cert`. Default `None`.
    pub key: Option<PathBuf>,
    /// CA certificate(s) (PEM) clients verify the server with; setting it alone (a client on
    /// another host, without the server's key) makes clients connect with TLS. Default `None`:
    /// clients trust `cert` itself (a self-signed certificate).
    pub ca: Option<PathBuf>,
    /// Name clients check the certificate against, when it is not the host of the URL they
    /// dial (a certificate for `learner.internal` reached at `10.0.0.2`). Default `None`.
    pub server_name: Option<String>,
}

impl TlsConfig {
    /// Certificate and key of the server side, when it serves TLS.
    pub fn server_files(&self) -> Option<(&Path, &Path)> {
        Some((self.cert.as_deref()?, self.key.as_deref()?))
    }

    /// What clients verify the server with, when they connect with TLS: `ca`, else `cert`,
    /// with the name of the field it came from (for errors).
    pub fn client_ca(&self) -> Option<(&'static str, &Path)> {
        match (&self.ca, &self.cert) {
            (Some(ca), _) => Some(("ca", ca.as_path())),
            (None, Some(cert)) => Some(("cert", cert.as_path())),
            (None, None) => None,
        }
    }

    pub(crate) fn validate(&self, v: &mut Validator, section: &str) {
        v.check(
            self.cert.is_some() == self.key.is_some(),
            &format!(
                "{section}.{}",
                if self.cert.is_some() { "key" } else { "cert" }
            ),
            "cert and key go together: set both for a TLS server, neither for a client",
        );
        for (name, path) in [("cert", &self.cert), ("key", &self.key), ("ca", &self.ca)] {
            if let Some(path) = path {
                v.check(
                    !path.as_os_str().is_empty(),
                    &format!("{section}.{name}"),
                    "must be a file path, got an empty string",
                );
            }
        }
        if let Some(name) = &self.server_name {
            v.check(
                !name.is_empty() && name.bytes().all(|b| b.is_ascii_graphic()),
                &format!("{section}.server_name"),
                format!("must be a DNS name or IP address, got `{name}`"),
            );
            v.check(
                self.client_ca().is_some(),
                &format!("{section}.server_name"),
                "applies to TLS clients only: set ca (or cert) too, or clients connect in plain \
                 text",
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigError;

    fn field_of(tls: &TlsConfig) -> String {
        let v = &mut Validator::default();
        tls.validate(v, "service.tls");
        match v.finish() {
            Err(ConfigError::Invalid { field, .. }) => field,
            other => panic!("expected an invalid field, got {other:?}"),
        }
    }

    #[test]
    fn cert_and_key_go_together_and_the_error_names_the_missing_one() {
        let cert_only = TlsConfig {
            cert: Some("server.pem".into()),
            ..TlsConfig::default()
        };
        assert_eq!(field_of(&cert_only), "service.tls.key");
        let key_only = TlsConfig {
            key: Some("server.key".into()),
            ..TlsConfig::default()
        };
        assert_eq!(field_of(&key_only), "service.tls.cert");
        let empty_ca = TlsConfig {
            ca: Some(PathBuf::new()),
            ..TlsConfig::default()
        };
        assert_eq!(field_of(&empty_ca), "service.tls.ca");
        let bad_name = TlsConfig {
            ca: Some("ca.pem".into()),
            server_name: Some("two words".into()),
            ..TlsConfig::default()
        };
        assert_eq!(field_of(&bad_name), "service.tls.server_name");
        let name_without_ca = TlsConfig {
            server_name: Some("learner.internal".into()),
            ..TlsConfig::default()
        };
        assert_eq!(field_of(&name_without_ca), "service.tls.server_name");
    }

    #[test]
    fn a_certificate_lets_a_service_bind_beyond_loopback() {
        use crate::config::RunConfig;
        let pair = TlsConfig {
            cert: Some("server.pem".into()),
            key: Some("server.key".into()),
            ..TlsConfig::default()
        };
        let mut config = RunConfig::default();
        config.service.bind = "0.0.0.0:50051".into();
        config.transport.grpc_bind = Some("0.0.0.0:50052".into());
        let field = |c: &RunConfig| match c.validate() {
            Err(ConfigError::Invalid { field, reason, .. }) => (field, reason),
            other => panic!("expected an invalid field, got {other:?}"),
        };
        let (f, reason) = field(&config);
        assert_eq!(f, "service.bind");
        assert!(reason.contains("service.tls.cert"), "{reason}");
        config.service.tls = pair.clone();
        let (f, reason) = field(&config);
        assert_eq!(f, "transport.grpc_bind");
        assert!(reason.contains("transport.grpc_tls.cert"), "{reason}");
        config.transport.grpc_tls = pair;
        config.validate().unwrap();
    }

    #[test]
    fn clients_trust_the_ca_or_else_the_servers_own_certificate() {
        let none = TlsConfig::default();
        assert_eq!(none.server_files(), None);
        assert_eq!(none.client_ca(), None);
        let self_signed = TlsConfig {
            cert: Some("server.pem".into()),
            key: Some("server.key".into()),
            ..TlsConfig::default()
        };
        assert_eq!(
            self_signed.server_files(),
            Some((Path::new("server.pem"), Path::new("server.key")))
        );
        assert_eq!(
            self_signed.client_ca(),
            Some(("cert", Path::new("server.pem")))
        );
        let remote_client = TlsConfig {
            ca: Some("ca.pem".into()),
            ..TlsConfig::default()
        };
        assert_eq!(remote_client.server_files(), None);
        assert_eq!(remote_client.client_ca(), Some(("ca", Path::new("ca.pem"))));
    }
}
