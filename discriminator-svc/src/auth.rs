//! Optional bearer-token check on the discriminator RPCs (`service.token`).
//!
//! Health and reflection stay open so that orchestration probes and `buf curl` discovery work
//! without the secret; every `DiscriminatorService` call must carry
//! `authorization: Bearer <token>` when a token is configured.

use std::sync::Arc;
use tonic::{Request, Status, service::Interceptor};

/// Interceptor that admits a request only with the configured bearer token (or always, when no
/// token is configured).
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
            expected: token.map(|t| Arc::from(format!("Bearer {t}").into_bytes())),
        }
    }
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
        match request.metadata().get("authorization") {
            Some(value) if constant_time_eq(value.as_bytes(), expected) => Ok(request),
            Some(_) => Err(Status::unauthenticated("wrong bearer token")),
            None => Err(Status::unauthenticated(
                "missing `authorization: Bearer <token>` metadata",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_auth(value: Option<&str>) -> Request<()> {
        let mut r = Request::new(());
        if let Some(v) = value {
            r.metadata_mut().insert("authorization", v.parse().unwrap());
        }
        r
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
}
