//! Bearer tokens on the gRPC APIs (`service.token` on the discriminator service,
//! `transport.grpc_token` on the learner's ingest): the server-side check and the client-side
//! header, so both ends of every API agree on the metadata.
//!
//! A request carries `authorization: Bearer <token>`. Health and reflection stay open so that
//! orchestration probes and `buf curl` discovery work without the secret. Without TLS
//! ([`crate::tls`]) the token is sent in clear text: it keeps other programs on a trusted
//! network out, not an eavesdropper.

use std::sync::Arc;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::{Request, Status, service::Interceptor};

/// The metadata key of the token.
pub const AUTHORIZATION: &str = "authorization";

/// Whether `token` can travel in the header: non-empty visible ASCII (no spaces or control
/// characters). The run config checks tokens with the same rule.
pub fn is_valid_token(token: &str) -> bool {
    !token.is_empty() && token.bytes().all(|b| b.is_ascii_graphic())
}

/// The header value `Bearer <token>`, or `None` for a token [`is_valid_token`] rejects.
pub fn bearer_value(token: &str) -> Option<MetadataValue<Ascii>> {
    if !is_valid_token(token) {
        return None;
    }
    format!("Bearer {token}").parse().ok()
}

/// Server interceptor that admits a request only with the configured bearer token (or always,
/// when no token is configured).
#[derive(Clone)]
pub struct BearerAuth {
    expected: Option<Arc<[u8]>>,
}

impl std::fmt::Debug for BearerAuth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print the token.
        f.debug_struct("BearerAuth")
            .field("enabled", &self.expected.is_some())
            .finish()
    }
}

impl BearerAuth {
    /// Checks for `token` if it is set.
    pub fn new(token: Option<&str>) -> Self {
        BearerAuth {
            expected: token.map(|t| Arc::from(t.as_bytes())),
        }
    }
}

/// The credentials of an `authorization` value whose scheme is `Bearer`, matched
/// case-insensitively as RFC 7235 has it (`bearer x`, `BEARER x`); `None` for any other
/// scheme or a bare token.
fn bearer_credentials(value: &[u8]) -> Option<&[u8]> {
    let space = value.iter().position(|&b| b == b' ')?;
    let (scheme, rest) = value.split_at(space);
    if !scheme.eq_ignore_ascii_case(b"bearer") {
        return None;
    }
    let start = rest.iter().position(|&b| b != b' ')?;
    Some(&rest[start..])
}

/// Comparison whose time does not depend on where the inputs first differ.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Interceptor for BearerAuth {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let Some(expected) = &self.expected else {
            return Ok(request);
        };
        let Some(value) = request.metadata().get(AUTHORIZATION) else {
            return Err(Status::unauthenticated(
                "missing `authorization: Bearer <token>` metadata",
            ));
        };
        match bearer_credentials(value.as_bytes()) {
            Some(token) if constant_time_eq(token, expected) => Ok(request),
            Some(_) => Err(Status::unauthenticated("wrong bearer token")),
            None => Err(Status::unauthenticated(
                "the `authorization` metadata has no `Bearer` scheme: send `authorization: Bearer <token>`",
            )),
        }
    }
}

/// Client interceptor that puts `authorization: Bearer <token>` on every request (nothing when
/// built without a token).
#[derive(Clone, Default)]
pub struct AttachBearer {
    value: Option<MetadataValue<Ascii>>,
}

impl std::fmt::Debug for AttachBearer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AttachBearer")
            .field("enabled", &self.value.is_some())
            .finish()
    }
}

/// A token that cannot travel in a header (see [`is_valid_token`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidToken;

impl std::fmt::Display for InvalidToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the token must be non-empty visible ASCII (no spaces or control characters)")
    }
}

impl std::error::Error for InvalidToken {}

impl AttachBearer {
    /// Attaches `token` when it is set.
    ///
    /// # Errors
    /// [`InvalidToken`] for a token [`is_valid_token`] rejects (never silently dropped).
    pub fn new(token: Option<&str>) -> Result<Self, InvalidToken> {
        let value = token
            .map(|t| bearer_value(t).ok_or(InvalidToken))
            .transpose()?;
        Ok(AttachBearer { value })
    }
}

impl Interceptor for AttachBearer {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(value) = &self.value {
            request.metadata_mut().insert(AUTHORIZATION, value.clone());
        }
        Ok(request)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_auth(value: Option<&str>) -> Request<()> {
        let mut r = Request::new(());
        if let Some(v) = value {
            r.metadata_mut().insert(AUTHORIZATION, v.parse().unwrap());
        }
        r
    }

    #[test]
    fn the_scheme_is_case_insensitive_and_a_bare_token_is_named() {
        let mut auth = BearerAuth::new(Some("s3cret"));
        for ok in ["bearer s3cret", "BEARER s3cret", "Bearer  s3cret"] {
            assert!(auth.call(with_auth(Some(ok))).is_ok(), "{ok}");
        }
        for bare in ["s3cret", "Basic s3cret", "Bearer"] {
            let e = auth.call(with_auth(Some(bare))).unwrap_err();
            assert_eq!(e.code(), tonic::Code::Unauthenticated);
            assert!(e.message().contains("no `Bearer` scheme"), "{bare}: {e}");
        }
        let e = auth.call(with_auth(Some("Bearer s3cre"))).unwrap_err();
        assert_eq!(e.message(), "wrong bearer token");
    }

    #[test]
    fn admits_only_the_right_token() {
        let mut auth = BearerAuth::new(Some("s3cret"));
        assert!(auth.call(with_auth(Some("Bearer s3cret"))).is_ok());
        let e = auth.call(with_auth(Some("Bearer nope"))).unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated);
        assert!(auth.call(with_auth(None)).is_err());
        let mut open = BearerAuth::new(None);
        assert!(open.call(with_auth(None)).is_ok());
    }

    #[test]
    fn the_attached_header_is_the_one_the_server_admits() {
        let mut attach = AttachBearer::new(Some("s3cret")).unwrap();
        let request = attach.call(Request::new(())).unwrap();
        assert_eq!(
            request.metadata().get(AUTHORIZATION).unwrap(),
            "Bearer s3cret"
        );
        assert!(BearerAuth::new(Some("s3cret")).call(request).is_ok());
        let bare = AttachBearer::new(None)
            .unwrap()
            .call(Request::new(()))
            .unwrap();
        assert!(bare.metadata().get(AUTHORIZATION).is_none());
    }

    #[test]
    fn tokens_that_cannot_travel_in_a_header_are_refused() {
        for bad in ["", "has space", "new\nline", "tab\t", "é"] {
            assert!(!is_valid_token(bad), "{bad:?}");
            assert_eq!(AttachBearer::new(Some(bad)).unwrap_err(), InvalidToken);
        }
        assert!(is_valid_token("A-z_0.9~+/="));
    }
}
