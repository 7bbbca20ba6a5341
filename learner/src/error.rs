//! Why the learner process stopped with an error.

use crate::discriminator_client::ShapingError;
use crate::ingest::{IngestError, IngestStartError};
use crate::metrics::MetricsError;
use crate::trainer::TrainerError;
use pegmarl_core::config::ConfigError;
use pegmarl_transport::TransportError;
use std::path::PathBuf;

/// Why the learner stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// The configuration was rejected.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The discriminator service failed or does not fit the run.
    #[error(transparent)]
    Shaping(#[from] ShapingError),
    /// Training failed.
    #[error(transparent)]
    Trainer(#[from] TrainerError),
    /// Shared memory failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// Metrics could not be written.
    #[error(transparent)]
    Metrics(#[from] MetricsError),
    /// The run's ingest token could not be made or written.
    #[error("cannot write the gRPC ingest token {}: {source}", path.display())]
    IngestToken {
        /// The token file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The run directory could not be prepared.
    #[error("cannot prepare run directory {}: {source}", path.display())]
    RunDir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The run directory holds an earlier run and `--resume` was not given.
    #[error(
        "run directory {} already holds a run (metrics.csv); pass --resume to continue it or choose a new directory",
        path.display()
    )]
    RunDirInUse {
        /// The directory.
        path: PathBuf,
    },
    /// `--resume` with a config other than the run's own.
    #[error("cannot resume the run in {}: {reason}", path.display())]
    ResumeConfig {
        /// The directory.
        path: PathBuf,
        /// What differs.
        reason: String,
    },
    /// Another live process owns the run directory.
    #[error(
        "run directory {} is in use by {holder}; wait for it to finish or stop it (a second learner or launcher on a live run would overwrite its metrics and checkpoints)",
        path.display()
    )]
    RunDirLocked {
        /// The directory.
        path: PathBuf,
        /// Who holds it.
        holder: String,
    },
    /// The gRPC ingest address could not be bound.
    #[error("cannot bind the learner's grpc ingest: transport.grpc_bind = {addr}: {source}")]
    GrpcBind {
        /// The configured address.
        addr: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// `--grpc-addr-file` could not be written, or there is no ingest whose address it could hold.
    #[error("cannot write the gRPC ingest's address to {}: {reason}", path.display())]
    GrpcAddrFile {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The gRPC ingest cannot start: its message limit cannot carry this run's chunks or
    /// weights, or its TLS files cannot be used.
    #[error(transparent)]
    IngestStart(#[from] IngestStartError),
    /// The gRPC ingest server failed.
    #[error(transparent)]
    Ingest(#[from] IngestError),
    /// The blocking worker thread panicked.
    #[error("learner worker thread failed: {0}")]
    Worker(String),
}
