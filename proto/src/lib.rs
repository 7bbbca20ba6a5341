//! The gRPC API of the PegMARL service.
//!
//! `pegmarl.discriminator.v1` is generated from `proto/pegmarl/discriminator/v1/discriminator.proto`,
//! `pegmarl.learner.v1` (chunk and weight streams of cross-host actors) from
//! `proto/pegmarl/learner/v1/ingest.proto`.
//! The crate re-exports `tonic` and `prost` so that every user of the API builds against the same
//! versions, and exports the encoded file descriptor set for gRPC reflection.
#![deny(missing_docs)]

pub use prost;
pub use tonic;

pub mod auth;
pub mod codec;
pub mod reflection;
pub mod tls;

/// `pegmarl.discriminator.v1`: behavior/transition discriminators and shaped rewards.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod discriminator {
    /// Version 1 of the discriminator API.
    pub mod v1 {
        tonic::include_proto!("pegmarl.discriminator.v1");
    }
}

/// `pegmarl.learner.v1`: trajectory chunks in and policy weights out for actors on other hosts.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod learner {
    /// Version 1 of the learner's ingest API.
    pub mod v1 {
        tonic::include_proto!("pegmarl.learner.v1");
    }
}

/// HTTP/2 flow-control window per stream of the `pegmarl.learner.v1` ingest, on both ends (the
/// learner's server and the gRPC actors). A chunk is about a megabyte; with HTTP/2's default
/// 64 KiB window every chunk would wait for a dozen window updates.
pub const INGEST_STREAM_WINDOW_BYTES: u32 = 8 << 20;

/// Connection-level window of the ingest (all streams of one actor together), both ends.
pub const INGEST_CONNECTION_WINDOW_BYTES: u32 = 16 << 20;

/// Encoded `FileDescriptorSet` of every proto in this crate, for `tonic-reflection`.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("pegmarl_descriptor");
