//! TLS on the gRPC APIs (DESIGN §8): the discriminator service (`[service.tls]`) and the
//! learner's ingest (`[transport.grpc_tls]`), with rustls (ring).
//!
//! Both ends read PEM files named in the run config once, at start, and every error names the
//! config field and the file. A client given a CA connects with TLS whatever the URL's scheme
//! (`http://` URLs are dialled as `https://`), so the launcher and scripts build one URL for
//! either case; a client without one refuses an `https://` URL instead of sending plain text.

use std::path::{Path, PathBuf};
use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity, ServerTlsConfig};

/// A TLS setting that cannot be used: which config field, which file, why.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    /// A PEM file could not be read.
    #[error("{field} `{}`: {source}", file.display())]
    Read {
        /// The config field that names the file (`service.tls.cert`).
        field: String,
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file holds no usable PEM of the expected kind.
    #[error("{field} `{}`: {reason}", file.display())]
    Pem {
        /// The config field that names the file.
        field: String,
        /// The file.
        file: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The files are each well-formed but do not make a TLS configuration (a key that is not
    /// the certificate's, an unsupported algorithm).
    #[error("{fields}: {reason}")]
    Config {
        /// The fields involved (`service.tls.cert / service.tls.key`).
        fields: String,
        /// What rustls said.
        reason: String,
    },
    /// An `https://` URL without a CA to verify the server with.
    #[error("`{url}` asks for TLS but {section}.ca (or {section}.cert) is not set")]
    HttpsWithoutCa {
        /// The URL.
        url: String,
        /// The config section (`service.tls`).
        section: String,
    },
    /// A URL that is not `http://HOST:PORT` or `https://HOST:PORT`.
    #[error("`{url}`: {reason}")]
    Url {
        /// The URL.
        url: String,
        /// Why it is not usable.
        reason: String,
    },
}

fn read(field: &str, file: &Path) -> Result<Vec<u8>, TlsError> {
    std::fs::read(file).map_err(|source| TlsError::Read {
        field: field.to_owned(),
        file: file.to_path_buf(),
        source,
    })
}

/// Reads `file` and checks it holds at least one PEM certificate.
fn read_certificates(field: &str, file: &Path) -> Result<Vec<u8>, TlsError> {
    use rustls_pki_types::CertificateDer;
    use rustls_pki_types::pem::PemObject;
    let pem = read(field, file)?;
    let bad = |reason: String| TlsError::Pem {
        field: field.to_owned(),
        file: file.to_path_buf(),
        reason,
    };
    let mut count = 0usize;
    for cert in CertificateDer::pem_slice_iter(&pem) {
        cert.map_err(|e| bad(format!("not a PEM certificate: {e}")))?;
        count += 1;
    }
    if count == 0 {
        return Err(bad(
            "no `-----BEGIN CERTIFICATE-----` block (expected a PEM certificate)".to_owned(),
        ));
    }
    Ok(pem)
}

/// Reads `file` and checks it holds a PEM private key.
fn read_key(field: &str, file: &Path) -> Result<Vec<u8>, TlsError> {
    use rustls_pki_types::PrivateKeyDer;
    use rustls_pki_types::pem::PemObject;
    let pem = read(field, file)?;
    PrivateKeyDer::from_pem_slice(&pem).map_err(|e| TlsError::Pem {
        field: field.to_owned(),
        file: file.to_path_buf(),
        reason: format!("no PEM private key (PKCS#8, PKCS#1 or SEC1): {e}"),
    })?;
    Ok(pem)
}

/// Server side: the certificate chain and key of `section` (`service.tls`), checked.
///
/// # Errors
/// [`TlsError`] naming the field and file that cannot be read or parsed.
fn server_config(section: &str, cert: &Path, key: &Path) -> Result<ServerTlsConfig, TlsError> {
    let cert_pem = read_certificates(&format!("{section}.cert"), cert)?;
    let key_pem = read_key(&format!("{section}.key"), key)?;
    Ok(ServerTlsConfig::new().identity(Identity::from_pem(cert_pem, key_pem)))
}

/// Applies `tls` to a server builder, naming `section`'s files when rustls rejects them.
///
/// # Errors
/// [`TlsError::Config`] for a key that does not belong to the certificate and the like.
fn apply_to_server(
    server: tonic::transport::Server,
    section: &str,
    tls: ServerTlsConfig,
) -> Result<tonic::transport::Server, TlsError> {
    server.tls_config(tls).map_err(|e| TlsError::Config {
        fields: format!("{section}.cert / {section}.key"),
        reason: error_chain(&e),
    })
}

/// A server builder for `section` (`service.tls`): with `files` (certificate chain, key) it
/// serves TLS only, the files read and checked here so a bad one fails the start; without,
/// plain HTTP/2.
///
/// # Errors
/// [`TlsError`] naming the field and file that cannot be read or parsed, or both fields for a
/// key that is not the certificate's.
pub fn server_builder(
    section: &str,
    files: Option<(&Path, &Path)>,
) -> Result<tonic::transport::Server, TlsError> {
    let server = tonic::transport::Server::builder();
    match files {
        Some((cert, key)) => {
            let tls = server_config(section, cert, key)?;
            apply_to_server(server, section, tls)
        }
        None => Ok(server),
    }
}

/// The client side: verify the server with the certificates in `ca` (named by config field
/// `ca_field`), against `server_name` when given (else the host of the URL).
///
/// # Errors
/// [`TlsError`] naming the field and file that cannot be read or parsed.
fn client_config(
    ca_field: &str,
    ca: &Path,
    server_name: Option<&str>,
) -> Result<ClientTlsConfig, TlsError> {
    let pem = read_certificates(ca_field, ca)?;
    let config = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem));
    Ok(match server_name {
        Some(name) => config.domain_name(name),
        None => config,
    })
}

/// An endpoint for `url`: with `tls`, a TLS connection verified by it (the scheme becomes
/// `https`); without, plain HTTP/2 and an `https://` URL is an error.
///
/// # Errors
/// [`TlsError::Url`] for an unusable URL, [`TlsError::HttpsWithoutCa`] for `https://` without
/// TLS settings, [`TlsError::Config`] when the TLS settings cannot be built.
fn endpoint(url: &str, section: &str, tls: Option<ClientTlsConfig>) -> Result<Endpoint, TlsError> {
    let url_error = |reason: String| TlsError::Url {
        url: url.to_owned(),
        reason,
    };
    let rest = if let Some(rest) = url.strip_prefix("https://") {
        rest
    } else if let Some(rest) = url.strip_prefix("http://") {
        rest
    } else {
        return Err(url_error(
            "must start with `http://` or `https://`".to_owned(),
        ));
    };
    match tls {
        None if url.starts_with("https://") => Err(TlsError::HttpsWithoutCa {
            url: url.to_owned(),
            section: section.to_owned(),
        }),
        None => Endpoint::from_shared(url.to_owned()).map_err(|e| url_error(error_chain(&e))),
        Some(tls) => Endpoint::from_shared(format!("https://{rest}"))
            .map_err(|e| url_error(error_chain(&e)))?
            .tls_config(tls)
            .map_err(|e| TlsError::Config {
                fields: format!("{section}.ca / {section}.server_name"),
                reason: error_chain(&e),
            }),
    }
}

/// A client endpoint for `url` under the TLS settings of `section` (`service.tls`): with `ca`
/// (the field it came from, `ca` or `cert`, and the file) a TLS connection verified by it,
/// without plain HTTP/2. With a CA the URL's `http://` is dialled as `https://`; without one an
/// `https://` URL is an error.
///
/// # Errors
/// [`TlsError`] for a CA file that cannot be read or parsed ([`TlsError::Read`],
/// [`TlsError::Pem`]), an unusable URL ([`TlsError::Url`]) or `https://` without a CA
/// ([`TlsError::HttpsWithoutCa`]).
pub fn client_endpoint(
    url: &str,
    section: &str,
    ca: Option<(&str, &Path)>,
    server_name: Option<&str>,
) -> Result<Endpoint, TlsError> {
    let tls = ca
        .map(|(field, file)| client_config(&format!("{section}.{field}"), file, server_name))
        .transpose()?;
    endpoint(url, section, tls)
}

/// A new self-signed certificate and its private key (both PEM) for `names` (DNS names or IP
/// addresses, e.g. `localhost`, `127.0.0.1`): `pegmarl tls self-signed` and the tests.
///
/// # Errors
/// [`TlsError::Config`] for a name that cannot be a subject alternative name.
pub fn self_signed(names: &[String]) -> Result<SelfSigned, TlsError> {
    let certified =
        rcgen::generate_simple_self_signed(names.to_vec()).map_err(|e| TlsError::Config {
            fields: "names".to_owned(),
            reason: e.to_string(),
        })?;
    Ok(SelfSigned {
        cert_pem: certified.cert.pem(),
        key_pem: certified.signing_key.serialize_pem(),
    })
}

/// A self-signed certificate and its key, PEM.
#[derive(Clone)]
pub struct SelfSigned {
    /// The certificate (also what clients trust: `ca`, or `cert` itself).
    pub cert_pem: String,
    /// The private key (PKCS#8). A secret.
    pub key_pem: String,
}

impl std::fmt::Debug for SelfSigned {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SelfSigned")
            .field("cert_pem", &self.cert_pem)
            .field("key_pem", &"<secret>")
            .finish()
    }
}

/// An error with its sources, as one line (tonic's transport errors say little on their own).
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let s_text = s.to_string();
        if !text.contains(&s_text) {
            text.push_str(": ");
            text.push_str(&s_text);
        }
        source = s.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn a_self_signed_pair_makes_a_server_and_a_client_config() {
        let dir = tempfile::tempdir().unwrap();
        let pair = self_signed(&["localhost".to_owned(), "127.0.0.1".to_owned()]).unwrap();
        let cert = write(dir.path(), "cert.pem", &pair.cert_pem);
        let key = write(dir.path(), "key.pem", &pair.key_pem);
        let server = server_config("service.tls", &cert, &key).unwrap();
        apply_to_server(tonic::transport::Server::builder(), "service.tls", server).unwrap();
        let client = client_config("service.tls.cert", &cert, None).unwrap();
        let e = endpoint("http://127.0.0.1:50051", "service.tls", Some(client)).unwrap();
        assert_eq!(e.uri().scheme_str(), Some("https"));
        assert!(
            !format!("{pair:?}").contains("PRIVATE KEY"),
            "the key is not logged"
        );
    }

    #[test]
    fn unusable_files_are_errors_naming_field_and_file() {
        let dir = tempfile::tempdir().unwrap();
        let pair = self_signed(&["localhost".to_owned()]).unwrap();
        let cert = write(dir.path(), "cert.pem", &pair.cert_pem);
        let key = write(dir.path(), "key.pem", &pair.key_pem);
        let missing = dir.path().join("missing.pem");
        let garbage = write(dir.path(), "garbage.pem", "not pem at all\n");

        let e = server_config("service.tls", &missing, &key).unwrap_err();
        assert!(matches!(e, TlsError::Read { .. }), "{e}");
        assert!(e.to_string().starts_with("service.tls.cert `"), "{e}");
        assert!(e.to_string().contains("missing.pem"), "{e}");

        let e = server_config("service.tls", &garbage, &key).unwrap_err();
        assert!(e.to_string().contains("service.tls.cert"), "{e}");
        assert!(e.to_string().contains("BEGIN CERTIFICATE"), "{e}");

        // A certificate where the key belongs.
        let e = server_config("transport.grpc_tls", &cert, &cert).unwrap_err();
        assert!(e.to_string().contains("transport.grpc_tls.key"), "{e}");
        assert!(e.to_string().contains("private key"), "{e}");

        let e = client_config("service.tls.ca", &key, None).unwrap_err();
        assert!(e.to_string().contains("service.tls.ca"), "{e}");
        assert!(e.to_string().contains("key.pem"), "{e}");
    }

    #[test]
    fn a_key_of_another_certificate_is_refused_at_start() {
        let dir = tempfile::tempdir().unwrap();
        let a = self_signed(&["localhost".to_owned()]).unwrap();
        let b = self_signed(&["localhost".to_owned()]).unwrap();
        let cert = write(dir.path(), "a.pem", &a.cert_pem);
        let key = write(dir.path(), "b.key", &b.key_pem);
        let server = server_config("service.tls", &cert, &key).unwrap();
        let e = apply_to_server(tonic::transport::Server::builder(), "service.tls", server)
            .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("service.tls.cert / service.tls.key:"),
            "{e}"
        );
    }

    #[test]
    fn https_without_a_ca_and_odd_schemes_are_errors() {
        let e = endpoint("https://127.0.0.1:1", "service.tls", None).unwrap_err();
        assert!(matches!(e, TlsError::HttpsWithoutCa { .. }), "{e}");
        assert!(e.to_string().contains("service.tls.ca"), "{e}");
        let e = endpoint("grpc://127.0.0.1:1", "service.tls", None).unwrap_err();
        assert!(matches!(e, TlsError::Url { .. }), "{e}");
        let plain = endpoint("http://127.0.0.1:1", "service.tls", None).unwrap();
        assert_eq!(plain.uri().scheme_str(), Some("http"));
    }
}
