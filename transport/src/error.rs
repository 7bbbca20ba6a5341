//! Errors of the shared-memory transport. Rejected chunks are not errors (the learner counts
//! them and goes on, see [`super::chunk::ChunkRejected`]); these are failures of the transport
//! itself or of the caller's input.

use super::chunk::LayoutError;

/// A transport operation failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The transport config is invalid (the message names the field).
    #[error(transparent)]
    Config(#[from] pegmarl_core::config::ConfigError),
    /// A name built from the config is not a valid iceoryx2 name.
    #[error("invalid transport name: field = {field}, value = `{value}`, reason = {reason}")]
    InvalidName {
        /// The config field or name kind.
        field: &'static str,
        /// The offending value.
        value: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The iceoryx2 node (one per process) could not be created.
    #[error("cannot create iceoryx2 node: name = {name}, reason = {reason}")]
    Node {
        /// The node name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A service could not be opened or created (for instance because it exists with
    /// incompatible settings from a process with another config).
    #[error("cannot open or create service: service = {service}, reason = {reason}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create {port}: service = {service}, reason = {reason}")]
    Port {
        /// The port kind.
        port: &'static str,
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Another learner of the same run id and prefix runs on this host (one learner per run).
    #[error(
        "another learner of run `{run_id}` (transport.prefix `{prefix}`) is running on this host: one learner per run id. Stop it, or give this run an id of its own (transport.run_id; `pegmarl config preset` writes a fresh one)"
    )]
    LearnerRunning {
        /// The run id.
        run_id: String,
        /// The iceoryx2 prefix.
        prefix: String,
    },
    /// The dims do not give a valid chunk layout.
    #[error(transparent)]
    Layout(#[from] LayoutError),
    /// A chunk with more steps than the publisher was sized for (the shared memory is sized
    /// once, at creation, so that nothing is ever reallocated).
    #[error("chunk exceeds the publisher's size: steps_per_env = {steps}, max_steps = {max_steps}")]
    ChunkTooLarge {
        /// Requested steps per env.
        steps: u32,
        /// The publisher's largest chunk.
        max_steps: u32,
    },
    /// The payload given to a copying publish does not match the layout.
    #[error("payload length mismatch: expected = {expected}, got = {got}")]
    PayloadLength {
        /// Layout length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// No shared-memory sample could be loaned.
    #[error("cannot loan a sample: service = {service}, reason = {reason}")]
    Loan {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The chunk reached no subscriber (no learner is connected). Nothing was consumed on the
    /// learner's side and the sequence number was not advanced: publish the same data again.
    #[error(
        "chunk not delivered, no subscriber connected: service = {service}, sequence = {sequence}"
    )]
    NotDelivered {
        /// The service name.
        service: String,
        /// The sequence number the chunk would have had.
        sequence: u64,
    },
    /// The learner's queue stayed full for `send_timeout_ms`; the chunk was not delivered and
    /// the sequence number was not advanced: publish the same data again.
    #[error(
        "chunk delivery timed out under backpressure: service = {service}, sequence = {sequence}, waited_ms = {waited_ms}"
    )]
    DeliveryTimedOut {
        /// The service name.
        service: String,
        /// The sequence number the chunk would have had.
        sequence: u64,
        /// How long the send waited.
        waited_ms: u64,
    },
    /// Sending failed for another reason (corrupted connection, internal failure).
    #[error("send failed: service = {service}, reason = {reason}")]
    Send {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Receiving failed; `ExceedsMaxBorrows` means the caller holds
    /// `learner_max_borrowed_chunks` chunks and must drop one first.
    #[error("receive failed: service = {service}, reason = {reason}")]
    Receive {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// An event notification could not be sent.
    #[error("notify failed: service = {service}, reason = {reason}")]
    Notify {
        /// The event service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Waiting on the WaitSet or draining a listener failed.
    #[error("wait failed: service = {service}, reason = {reason}")]
    Wait {
        /// The event service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Policy weights of the wrong length were given to the publisher.
    #[error("policy weights length mismatch: expected = {expected}, got = {got}")]
    WeightsLength {
        /// The publisher's parameter count.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// Policy weights contain NaN or infinity; they are never published.
    #[error("non-finite policy weight: index = {index}, value = {value}")]
    NonFiniteWeights {
        /// Index of the first bad weight.
        index: usize,
        /// Its value.
        value: f32,
    },
}

impl TransportError {
    /// Whether publishing the same data again may succeed (no learner yet, or a learner that
    /// was busy past the send timeout).
    pub fn is_retryable(&self) -> bool {
        matches!(
            self,
            TransportError::NotDelivered { .. } | TransportError::DeliveryTimedOut { .. }
        )
    }
}
