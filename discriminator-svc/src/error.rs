//! The service's error type and its single mapping to `tonic::Status`.

use pegmarl_core::demo::DemoError;
use tonic::Status;

/// Everything that can go wrong in the discriminator service.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// A request field is invalid; `row` is the 0-based row of a batch where one row is at fault.
    #[error("{field}{}: {reason}", row.map(|r| format!(" row {r}")).unwrap_or_default())]
    InvalidArgument {
        /// Field path in the request, e.g. `batch.states` or `batches[1].actions`.
        field: String,
        /// Offending row, if the problem is in one row.
        row: Option<usize>,
        /// What is wrong.
        reason: String,
    },
    /// The demonstrations could not be read or do not fit the service.
    #[error(transparent)]
    Demo(#[from] DemoError),
    /// The demonstrations or the checkpoint do not fit the service's agents or config.
    #[error("{0}")]
    Mismatch(String),
    /// A checkpoint could not be written or read.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The checkpoint file or directory.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// A checkpoint file could not be written, read or decoded (the error names the file).
    #[error(transparent)]
    CheckpointFile(#[from] pegmarl_core::checkpoint::CheckpointError),
    /// `Checkpoint` was requested but no checkpoint directory is configured.
    #[error("no checkpoint directory configured (service.checkpoint_dir / --checkpoint-dir)")]
    NoCheckpointDir,
    /// Listening or serving failed.
    #[error("transport: {0}")]
    Transport(String),
    /// The TLS files of `[service.tls]` cannot be used (the error names field and file).
    #[error("TLS: {0}")]
    Tls(#[from] pegmarl_proto::tls::TlsError),
    /// `LoadDemonstrations` by path, but the service has no `service.demos_root`.
    #[error(
        "path loads are off: the service has no demonstrations root (service.demos_root); \
         send the rows inline (`rows`)"
    )]
    PathLoadsOff,
    /// A `LoadDemonstrations` path that does not name a set inside the demonstrations root.
    #[error("path `{path}`: {reason}")]
    PathRefused {
        /// The path as the client sent it.
        path: String,
        /// Why, without the host's paths.
        reason: String,
    },
    /// The set at a `LoadDemonstrations` path could not be read; the reason names files
    /// relative to the demonstrations root.
    #[error("path `{path}`: {reason}")]
    PathUnreadable {
        /// The path as the client sent it.
        path: String,
        /// What the reader found, with the root's prefix removed.
        reason: String,
        /// Whether a file was missing (NOT_FOUND) rather than invalid (INVALID_ARGUMENT).
        missing: bool,
    },
    /// A background task failed (panicked or was cancelled).
    #[error("internal: {0}")]
    Internal(String),
}

impl ServiceError {
    /// An [`ServiceError::InvalidArgument`] for `field` (and `row`).
    pub fn invalid(
        field: impl Into<String>,
        row: Option<usize>,
        reason: impl Into<String>,
    ) -> Self {
        ServiceError::InvalidArgument {
            field: field.into(),
            row,
            reason: reason.into(),
        }
    }
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Status {
        let message = e.to_string();
        match e {
            ServiceError::InvalidArgument { .. } | ServiceError::Mismatch(_) => {
                Status::invalid_argument(message)
            }
            ServiceError::Demo(DemoError::Io { .. }) => Status::not_found(message),
            ServiceError::Demo(_) => Status::invalid_argument(message),
            ServiceError::NoCheckpointDir | ServiceError::PathLoadsOff => {
                Status::failed_precondition(message)
            }
            ServiceError::PathRefused { .. } => Status::permission_denied(message),
            ServiceError::PathUnreadable { missing: true, .. } => Status::not_found(message),
            ServiceError::PathUnreadable { .. } => Status::invalid_argument(message),
            ServiceError::Checkpoint { .. }
            | ServiceError::CheckpointFile(_)
            | ServiceError::Transport(_)
            | ServiceError::Tls(_)
            | ServiceError::Internal(_) => Status::internal(message),
        }
    }
}
