//! The gRPC ingest is closed by default: a learner that serves it with no `transport.grpc_token`
//! makes a token for the run, `grpc.token` in its run directory (readable by its owner only; a
//! resumed learner keeps the file's), and requires it on `PushChunks` and `SubscribePolicy`.
//! Local actors read it with `pegmarl actor --grpc-token-file`; `pegmarl train` puts one into
//! the run's config.toml itself. `transport.grpc_allow_unauthenticated` serves without one.

use crate::error::LearnerError;
use pegmarl_core::config::TransportConfig;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The run's token file, under the run directory.
pub const TOKEN_FILE: &str = "grpc.token";

/// The token the ingest requires: the config's, else the run's (made once), else none when
/// unauthenticated serving is allowed.
pub fn ingest_token(
    transport: &TransportConfig,
    run_dir: &Path,
) -> Result<Option<String>, LearnerError> {
    if let Some(token) = &transport.grpc_token {
        return Ok(Some(token.clone()));
    }
    if transport.grpc_allow_unauthenticated {
        tracing::warn!(
            "the gRPC ingest serves without a token (transport.grpc_allow_unauthenticated): \
             any client that reaches it can push chunks and read the policy"
        );
        return Ok(None);
    }
    let path = token_file(run_dir);
    let io = |source| LearnerError::IngestToken {
        path: path.clone(),
        source,
    };
    let token = match std::fs::read_to_string(&path) {
        Ok(text) if pegmarl_core::config::is_valid_token(text.trim()) => text.trim().to_owned(),
        Ok(_) | Err(_) => {
            let token = random_token().map_err(io)?;
            pegmarl_core::atomic_file::write_atomic_private(&path, format!("{token}\n").as_bytes())
                .map_err(|e| io(e.into()))?;
            token
        }
    };
    tracing::info!(
        token_file = %path.display(),
        "the gRPC ingest requires the run's token: start remote actors with --grpc-token-file {}",
        path.display()
    );
    Ok(Some(token))
}

/// Where a run directory's token lives.
pub fn token_file(run_dir: &Path) -> PathBuf {
    run_dir.join(TOKEN_FILE)
}

/// 32 hex digits from the OS's random source.
fn random_token() -> std::io::Result<String> {
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_without_a_configured_token_gets_one_of_its_own_and_keeps_it() {
        let dir = tempfile::tempdir().unwrap();
        let transport = TransportConfig::default();
        let first = ingest_token(&transport, dir.path()).unwrap().unwrap();
        assert_eq!(first.len(), 32);
        assert!(pegmarl_core::config::is_valid_token(&first));
        let file = token_file(dir.path());
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&file).unwrap().permissions().mode();
        assert_eq!(mode & 0o077, 0, "readable by its owner only: {mode:o}");
        // A resumed learner keeps the run's token; another run gets another.
        assert_eq!(
            ingest_token(&transport, dir.path()).unwrap().unwrap(),
            first
        );
        let other = tempfile::tempdir().unwrap();
        assert_ne!(
            ingest_token(&transport, other.path()).unwrap().unwrap(),
            first
        );
        // A configured token wins; unauthenticated only when asked for.
        let named = TransportConfig {
            grpc_token: Some("abc".into()),
            ..TransportConfig::default()
        };
        assert_eq!(
            ingest_token(&named, dir.path()).unwrap().as_deref(),
            Some("abc")
        );
        let open = TransportConfig {
            grpc_allow_unauthenticated: true,
            ..TransportConfig::default()
        };
        assert_eq!(ingest_token(&open, dir.path()).unwrap(), None);
    }
}
