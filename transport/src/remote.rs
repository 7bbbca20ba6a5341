//! Chunks that reach the learner by another route than shared memory: cross-host actors
//! stream them over gRPC (DESIGN §9), the learner's gRPC service decodes each message into a
//! [`RemoteChunk`] and hands it to the [`super::TrajectoryReceiver`] through a
//! [`RemoteChunkSender`].
//!
//! The receiver validates and counts remote chunks with the very code it applies to chunks in
//! shared memory, so a chunk is accepted or rejected (with the same counted reason) whichever
//! way it came. The sender wakes the receiver through the run's `trajectories/event` service,
//! so the learner keeps blocking on one WaitSet and never polls the gRPC side.

use super::Ipc;
use super::chunk::ChunkHeader;
use super::error::TransportError;
use super::wake::{learner_events, notify};
use iceoryx2::port::notifier::Notifier;
use std::sync::{Arc, Mutex};
use tokio::sync::mpsc;

/// A chunk decoded from a remote actor's message, not yet validated.
#[derive(Debug, Clone, PartialEq)]
pub struct RemoteChunk {
    /// The header as sent (decoded with [`ChunkHeader::from_le_bytes`]).
    pub header: ChunkHeader,
    /// The payload as sent.
    pub payload: Vec<f32>,
    /// Identifies the stream (connection) the chunk came on: a new stream for the same actor
    /// id counts as a restart, like a new shared-memory publisher.
    pub stream_id: u64,
}

/// The learner's gRPC side of the inbox: forwards remote chunks to the receiver, waiting
/// while its queue is full (backpressure reaches the actor through HTTP/2 flow control).
#[derive(Debug, Clone)]
pub struct RemoteChunkSender {
    tx: mpsc::Sender<RemoteChunk>,
    // The notifier is used from whichever runtime thread handles a stream.
    notifier: Arc<Mutex<Notifier<Ipc>>>,
    event_service: String,
}

/// The receiver is gone (the learner stopped); the chunk comes back unsent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the learner no longer receives chunks")]
pub struct InboxClosed(pub Box<RemoteChunk>);

impl RemoteChunkSender {
    pub(crate) fn new(
        tx: mpsc::Sender<RemoteChunk>,
        notifier: Notifier<Ipc>,
        event_service: String,
    ) -> Self {
        RemoteChunkSender {
            tx,
            notifier: Arc::new(Mutex::new(notifier)),
            event_service,
        }
    }

    /// Queues `chunk` for the receiver (waiting for room) and wakes it.
    pub async fn send(&self, chunk: RemoteChunk) -> Result<(), InboxClosed> {
        self.send_then(chunk, || ()).await
    }

    /// [`send`](Self::send), running `queued` once the queue has room for `chunk` and before
    /// the receiver can take it: a counter that `queued` bumps is never behind the chunks the
    /// receiver holds. Nothing runs when the receiver is gone or the wait is cancelled.
    pub async fn send_then(
        &self,
        chunk: RemoteChunk,
        queued: impl FnOnce(),
    ) -> Result<(), InboxClosed> {
        let Ok(permit) = self.tx.reserve().await else {
            return Err(InboxClosed(Box::new(chunk)));
        };
        queued();
        permit.send(chunk);
        self.wake();
        Ok(())
    }

    /// Tells the receiver that remote actor `actor_id` leaves (its stream ended cleanly), like
    /// a shared-memory actor's leave notice; chunks it queued before are still taken.
    pub fn announce_leaving(&self, actor_id: u32) {
        self.notify(learner_events::ACTOR_LEFT_BASE + actor_id as usize);
    }

    /// Chunks the queue can take right now without waiting.
    pub fn capacity(&self) -> usize {
        self.tx.capacity()
    }

    fn wake(&self) {
        self.notify(learner_events::CHUNK_PUBLISHED);
    }

    fn notify(&self, event: usize) {
        let result = match self.notifier.lock() {
            Ok(notifier) => notify(&notifier, event, &self.event_service),
            Err(_) => Err(TransportError::Notify {
                service: self.event_service.clone(),
                reason: "notifier lock poisoned".to_owned(),
            }),
        };
        // The chunk is queued; a lost wake-up only delays the learner until its next wake (a
        // lost leave notice, until the actor's timeout).
        if let Err(e) = result {
            tracing::warn!(event, "remote actor wake-up lost: {e}");
        }
    }
}
