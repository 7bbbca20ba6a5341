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

/// Encoded `FileDescriptorSet` of every proto in this crate, for `tonic-reflection`.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("pegmarl_descriptor");
