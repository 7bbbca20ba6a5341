//! Shared-memory transport between rollout actors and the learner (DESIGN §4), on iceoryx2.
//!
//! Four services per run, all under the config's iceoryx2 `prefix`:
//!
//! | service | direction | what |
//! |---|---|---|
//! | `pegmarl/<run-id>/trajectories` | actors → learner | [`ChunkHeader`] + `[f32]` chunk, lossless |
//! | `pegmarl/<run-id>/trajectories/event` | actors → learner | wake-ups ([`learner_events`]) |
//! | `pegmarl/<run-id>/policy` | learner → actors | [`PolicyHeader`] + `[f32]` weights, latest wins |
//! | `pegmarl/<run-id>/policy/event` | learner → actors | wake-ups ([`actor_events`]) |
//!
//! A process creates one [`TransportNode`]; an actor then creates a [`TrajectoryPublisher`]
//! and a [`PolicySubscriber`], the learner a [`LearnerEndpoint`]. Waiting is done on iceoryx2
//! WaitSets, never by polling. docs/TRANSPORT.md documents the wire format.
//!
//! Cross-host actors send the same chunk bytes over gRPC; the learner's gRPC service feeds
//! them into the [`TrajectoryReceiver`] through its remote inbox ([`RemoteChunkSender`]), so
//! they are validated and counted by the same code (see `remote`).
//!
//! Endpoints use iceoryx2's thread-safe IPC flavour ([`Ipc`]) so that they can be moved into
//! the thread (or blocking task) that drives them.

mod chunk;
mod counters;
mod demand;
mod domain;
mod error;
mod iceoryx_log;
mod learner;
mod node;
mod remote;
pub mod rollout_chunk;
mod trajectory;
mod wake;
mod weights;

pub use chunk::{
    CHUNK_HEADER_BYTES, CHUNK_LAYOUT_VERSION, CHUNK_MAGIC, ChunkDims, ChunkFlags, ChunkHeader,
    ChunkLayout, ChunkRejected, ChunkSections, ChunkSectionsMut, ChunkView, Done, EpisodeSummary,
    ExpectedChunks, LayoutError, MAX_CHUNK_ELEMENTS, MAX_NUM_ACTIONS, OutgoingChunk, RejectKind,
    Section, payload_from_le_bytes, payload_to_le_bytes, run_id_hash,
};
pub use counters::{ActorCounters, PublisherCounters, ReceiverCounters};
pub use demand::{ChunkQuota, DEMAND_BYTES, Demand, MAX_DEMAND_IDS, QUOTA_JOIN};
pub use domain::{DomainCleanup, DomainRelease, release_if_last, remove_unused_domain};
pub use error::TransportError;
pub use iceoryx_log::route_iceoryx2_log;
pub use learner::LearnerEndpoint;
pub use node::{ServiceNames, TransportNode};
pub use remote::{InboxClosed, RemoteChunk, RemoteChunkSender};
pub use trajectory::{ChunkRoute, ReceivedChunk, TrajectoryPublisher, TrajectoryReceiver};
pub use wake::{actor_events, learner_events};
pub use weights::{
    POLICY_HEADER_BYTES, POLICY_LAYOUT_VERSION, POLICY_MAGIC, PolicyCounters, PolicyHeader,
    PolicyPublisher, PolicyRejected, PolicyStamp, PolicySubscriber, PolicyView, check_policy,
};

/// The iceoryx2 service flavour every endpoint uses: inter-process, with ports that are
/// `Send` (their internals are mutex-protected).
pub type Ipc = iceoryx2::service::ipc_threadsafe::Service;
