//! The actor's gRPC link to a learner on another host (`pegmarl.learner.v1`): chunks go out
//! on one long-lived `PushChunks` stream, weights come in on `SubscribePolicy`.
//!
//! The chunk bytes are those of the shared-memory transport (header from
//! [`ChunkHeader::for_chunk`], payload as laid out by the actor), and received weights pass
//! [`check_policy`] like weights from shared memory. The link is driven from the actor's
//! blocking thread; its streams run as tasks on the tokio runtime it was created on.
//!
//! Delivery: a chunk counts as published once the push stream took it. If the stream then
//! breaks before the chunk was transmitted, the chunk is lost with it; the learner sees the
//! hole as a sequence gap on this actor id (counted) and drops the actor from that iteration
//! after `transport.actor_timeout_ms`. The next publish opens a new stream.

use pegmarl_core::config::TransportConfig;
use pegmarl_proto::auth::AttachBearer;
use pegmarl_proto::learner::v1 as pb;
use pegmarl_proto::learner::v1::trajectory_ingest_client::TrajectoryIngestClient;
use pegmarl_proto::prost::bytes::Bytes;
use pegmarl_transport::{
    ChunkDims, ChunkHeader, ChunkLayout, Demand, LayoutError, OutgoingChunk, PolicyCounters,
    PolicyHeader, PolicyRejected, PolicyStamp, check_policy, payload_from_le_bytes,
    payload_to_le_bytes,
};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::runtime::Handle;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio_stream::wrappers::ReceiverStream;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// The ingest client: every call carries `transport.grpc_token` when one is set.
type IngestClient = TrajectoryIngestClient<InterceptedService<Channel, AttachBearer>>;

/// HTTP/2 windows, the same as the learner's ingest (defined once in `pegmarl_proto`).
use pegmarl_proto::{
    INGEST_CONNECTION_WINDOW_BYTES as CONNECTION_WINDOW_BYTES,
    INGEST_STREAM_WINDOW_BYTES as STREAM_WINDOW_BYTES,
};
/// Pause before subscribing again after the policy stream ended or failed; doubled after
/// every failed attempt up to [`RESUBSCRIBE_PAUSE_MAX`], so a learner that is gone for long is
/// not hammered (nor the log filled).
const RESUBSCRIBE_PAUSE: Duration = Duration::from_millis(200);
const RESUBSCRIBE_PAUSE_MAX: Duration = Duration::from_secs(5);
/// Pause after a push stream ended, before the caller's retry opens the next one: a learner
/// that is down refuses connections at once, and retries should not spin.
const REOPEN_PAUSE: Duration = Duration::from_millis(100);

/// Why a gRPC link operation failed.
#[derive(Debug, thiserror::Error)]
pub enum GrpcLinkError {
    /// The learner URL is not a valid endpoint.
    #[error("invalid learner grpc url: transport.learner_grpc = {url}: {reason}")]
    Url {
        /// The URL.
        url: String,
        /// Why.
        reason: String,
    },
    /// The TLS settings of `transport.grpc_tls` cannot be used (the error names field and
    /// file).
    #[error("learner grpc TLS: {0}")]
    Tls(pegmarl_proto::tls::TlsError),
    /// The chunk dims do not give a layout.
    #[error(transparent)]
    Layout(#[from] LayoutError),
    /// A chunk with more steps than the link was created for.
    #[error("chunk exceeds the link's size: steps_per_env = {steps}, max_steps = {max_steps}")]
    ChunkTooLarge {
        /// Requested steps per env.
        steps: u32,
        /// The largest chunk.
        max_steps: u32,
    },
    /// The payload does not match the layout.
    #[error("payload length mismatch: expected = {expected}, got = {got}")]
    PayloadLength {
        /// Layout length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// The encoded chunk exceeds `transport.grpc_max_message_bytes`.
    #[error(
        "chunk message exceeds transport.grpc_max_message_bytes: bytes = {bytes}, limit = {limit}"
    )]
    MessageTooLarge {
        /// Encoded size.
        bytes: usize,
        /// The limit.
        limit: usize,
    },
    /// The push stream to the learner broke (or could not be opened); the chunk was not taken
    /// and the sequence number not advanced: publish it again.
    #[error(
        "chunk not delivered, stream to the learner ended: url = {url}, sequence = {sequence}, reason = {reason}"
    )]
    NotDelivered {
        /// The learner URL.
        url: String,
        /// The sequence number the chunk would have had.
        sequence: u64,
        /// Why the stream ended.
        reason: String,
    },
    /// `transport.grpc_token` cannot travel in a header.
    #[error("invalid transport.grpc_token: {0}")]
    Token(#[from] pegmarl_proto::auth::InvalidToken),
    /// The learner refused this actor's credentials (no or a different `transport.grpc_token`);
    /// retrying cannot help.
    #[error(
        "the learner refused the actor: url = {url}, reason = {reason} (check transport.grpc_token)"
    )]
    Refused {
        /// The learner URL.
        url: String,
        /// The learner's message.
        reason: String,
    },
    /// The push stream took no chunk for `transport.send_timeout_ms` (learner stuck or
    /// overloaded); publish it again.
    #[error(
        "chunk delivery timed out: url = {url}, sequence = {sequence}, waited_ms = {waited_ms}"
    )]
    DeliveryTimedOut {
        /// The learner URL.
        url: String,
        /// The sequence number the chunk would have had.
        sequence: u64,
        /// How long the send waited.
        waited_ms: u64,
    },
}

impl GrpcLinkError {
    /// Whether publishing the same chunk again may succeed.
    pub fn is_retryable(&self) -> bool {
        matches!(
            self,
            GrpcLinkError::NotDelivered { .. } | GrpcLinkError::DeliveryTimedOut { .. }
        )
    }
}

/// Weights an actor takes (on either route): their stamp, the chunks the learner asks for
/// with them, and the values.
pub(crate) type NewWeights<'a> = (PolicyStamp, &'a Demand, &'a [f32]);

/// Weights received and validated.
#[derive(Debug)]
struct Weights {
    header: PolicyHeader,
    /// Number of the policy stream they came on (1, 2, ...): a new stream is a new (or
    /// restarted) learner as far as the actor can tell, the gRPC route's [`PolicyStamp`] source.
    stream: u64,
    values: Vec<f32>,
}

impl Weights {
    fn stamp(&self) -> PolicyStamp {
        PolicyStamp::of(&self.header, u128::from(self.stream))
    }
}

/// Counters of one gRPC link.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct GrpcLinkCounters {
    /// Chunks taken by a push stream (also the next sequence number).
    pub published: u64,
    /// Publish attempts that found the stream ended.
    pub not_delivered: u64,
    /// Publish attempts that timed out.
    pub timed_out: u64,
    /// Push streams opened.
    pub streams_opened: u64,
}

/// An actor's connection to the learner's `TrajectoryIngest` service.
#[derive(Debug)]
pub struct GrpcLink {
    handle: Handle,
    url: String,
    client: IngestClient,
    run_id_hash: u64,
    actor_id: u32,
    max_dims: ChunkDims,
    max_message_bytes: usize,
    send_timeout: Duration,
    push: Option<PushStream>,
    policy: watch::Receiver<Option<Arc<Weights>>>,
    policy_task: JoinHandle<()>,
    policy_counters: Arc<Mutex<PolicyCounters>>,
    /// Set by the policy follower when the learner refused the credentials.
    refused: Arc<Mutex<Option<String>>>,
    current: Option<Arc<Weights>>,
    counters: GrpcLinkCounters,
}

#[derive(Debug)]
struct PushStream {
    tx: mpsc::Sender<pb::TrajectoryChunk>,
    call: JoinHandle<Result<pb::PushChunksResponse, tonic::Status>>,
}

impl GrpcLink {
    /// Connects (lazily: the first stream opens the connection, and a broken one is opened
    /// again) to the learner at `transport.learner_grpc` and subscribes to its weights of
    /// `num_params` values. `max_dims` is the largest chunk the actor sends.
    pub fn connect(
        handle: &Handle,
        transport: &TransportConfig,
        url: &str,
        actor_id: u32,
        max_dims: ChunkDims,
        num_params: usize,
    ) -> Result<GrpcLink, GrpcLinkError> {
        ChunkLayout::new(max_dims)?;
        let url_error = |reason: String| GrpcLinkError::Url {
            url: url.to_owned(),
            reason,
        };
        let endpoint = pegmarl_proto::tls::client_endpoint(
            url,
            "transport.grpc_tls",
            transport.grpc_tls.client_ca(),
            transport.grpc_tls.server_name.as_deref(),
        )
        .map_err(|e| match e {
            pegmarl_proto::tls::TlsError::Url { reason, .. } => url_error(reason),
            other => GrpcLinkError::Tls(other),
        })?
        .tcp_nodelay(true)
        .initial_stream_window_size(Some(STREAM_WINDOW_BYTES))
        .initial_connection_window_size(Some(CONNECTION_WINDOW_BYTES));
        let channel = {
            let _runtime = handle.enter();
            endpoint.connect_lazy()
        };
        let max_message_bytes = transport.grpc_max_message_bytes;
        let auth = AttachBearer::new(transport.grpc_token.as_deref())?;
        let client = TrajectoryIngestClient::with_interceptor(channel, auth)
            .max_decoding_message_size(max_message_bytes)
            .max_encoding_message_size(max_message_bytes);
        let run_id_hash = pegmarl_transport::run_id_hash(&transport.run_id);
        let (policy_tx, policy) = watch::channel(None);
        let policy_counters = Arc::new(Mutex::new(PolicyCounters::default()));
        let refused = Arc::new(Mutex::new(None));
        let policy_task = handle.spawn(follow_policy(
            client.clone(),
            actor_id,
            run_id_hash,
            num_params,
            policy_tx,
            policy_counters.clone(),
            refused.clone(),
        ));
        Ok(GrpcLink {
            handle: handle.clone(),
            url: url.to_owned(),
            client,
            run_id_hash,
            actor_id,
            max_dims,
            max_message_bytes,
            send_timeout: Duration::from_millis(transport.send_timeout_ms),
            push: None,
            policy,
            policy_task,
            policy_counters,
            refused,
            current: None,
            counters: GrpcLinkCounters::default(),
        })
    }

    /// Publishing counters.
    pub fn counters(&self) -> &GrpcLinkCounters {
        &self.counters
    }

    /// Weights received, accepted and rejected.
    pub fn policy_counters(&self) -> PolicyCounters {
        self.policy_counters
            .lock()
            .map(|c| c.clone())
            .unwrap_or_default()
    }

    /// Blocks until weights newer than `last` are here ([`PolicyStamp::is_newer_than`]: a higher
    /// version, or any from a new policy stream, i.e. a learner that may have restarted) or
    /// `timeout` passed; their stamp and values, `None` on timeout. Call from outside the
    /// runtime.
    ///
    /// # Errors
    /// [`GrpcLinkError::Refused`] once the learner has refused the credentials.
    pub fn wait_for_newer(
        &mut self,
        last: Option<&PolicyStamp>,
        timeout: Duration,
    ) -> Result<Option<NewWeights<'_>>, GrpcLinkError> {
        self.check_refused()?;
        let mut policy = self.policy.clone();
        let last = last.copied();
        let ready = self.handle.block_on(async move {
            let wait = policy.wait_for(|w| {
                w.as_ref()
                    .is_some_and(|w| w.stamp().is_newer_than(last.as_ref()))
            });
            match tokio::time::timeout(timeout, wait).await {
                Ok(Ok(weights)) => weights.clone(),
                // Closed (the follower task ended) or timed out: nothing new.
                _ => None,
            }
        });
        let Some(ready) = ready else {
            self.check_refused()?;
            return Ok(None);
        };
        self.current = Some(ready);
        Ok(self
            .current
            .as_ref()
            .map(|w| (w.stamp(), &w.header.demand, &w.values[..])))
    }

    /// [`GrpcLinkError::Refused`] if the learner has refused this actor's credentials.
    fn check_refused(&self) -> Result<(), GrpcLinkError> {
        let refused = self
            .refused
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone();
        match refused {
            Some(reason) => Err(GrpcLinkError::Refused {
                url: self.url.clone(),
                reason,
            }),
            None => Ok(()),
        }
    }

    /// Sends one chunk (laid out for `steps_per_env` steps) on the push stream, opening one if
    /// needed; returns its sequence number. After a retryable error call it again with the
    /// same data. Call from outside the runtime.
    pub fn publish(&mut self, chunk: OutgoingChunk<'_>) -> Result<u64, GrpcLinkError> {
        let sequence = self.counters.published;
        let message = self.encode(sequence, chunk)?;
        self.check_refused()?;
        let tx = self.push_stream();
        let send_timeout = self.send_timeout;
        let sent = self
            .handle
            .block_on(async move { tokio::time::timeout(send_timeout, tx.send(message)).await });
        match sent {
            Ok(Ok(())) => {
                self.counters.published += 1;
                Ok(sequence)
            }
            Ok(Err(_)) => {
                self.counters.not_delivered += 1;
                let (reason, refused) = self.close_push_stream();
                if refused {
                    return Err(GrpcLinkError::Refused {
                        url: self.url.clone(),
                        reason,
                    });
                }
                std::thread::sleep(REOPEN_PAUSE);
                Err(GrpcLinkError::NotDelivered {
                    url: self.url.clone(),
                    sequence,
                    reason,
                })
            }
            Err(_) => {
                self.counters.timed_out += 1;
                Err(GrpcLinkError::DeliveryTimedOut {
                    url: self.url.clone(),
                    sequence,
                    waited_ms: send_timeout.as_millis() as u64,
                })
            }
        }
    }

    /// The wire message of `chunk` with sequence number `sequence`, checked against the link's
    /// dims and message limit.
    fn encode(
        &self,
        sequence: u64,
        chunk: OutgoingChunk<'_>,
    ) -> Result<pb::TrajectoryChunk, GrpcLinkError> {
        let steps_per_env = chunk.steps_per_env;
        if steps_per_env > self.max_dims.steps_per_env {
            return Err(GrpcLinkError::ChunkTooLarge {
                steps: steps_per_env,
                max_steps: self.max_dims.steps_per_env,
            });
        }
        let layout = ChunkLayout::new(self.max_dims.with_steps(steps_per_env))?;
        if chunk.payload.len() != layout.total_len() {
            return Err(GrpcLinkError::PayloadLength {
                expected: layout.total_len(),
                got: chunk.payload.len(),
            });
        }
        let header = ChunkHeader::for_chunk(
            self.run_id_hash,
            self.actor_id,
            sequence,
            chunk.policy_version,
            chunk.flags,
            &layout,
            chunk.summary,
        );
        let mut bytes = Vec::with_capacity(chunk.payload.len() * 4);
        payload_to_le_bytes(chunk.payload, &mut bytes);
        let message = pb::TrajectoryChunk {
            header: Bytes::copy_from_slice(&header.to_le_bytes()),
            payload: Bytes::from(bytes),
        };
        let size = message.header.len() + message.payload.len();
        if size > self.max_message_bytes {
            return Err(GrpcLinkError::MessageTooLarge {
                bytes: size,
                limit: self.max_message_bytes,
            });
        }
        Ok(message)
    }

    /// The sender of the open push stream, opening one first if there is none.
    fn push_stream(&mut self) -> mpsc::Sender<pb::TrajectoryChunk> {
        if let Some(push) = &self.push {
            return push.tx.clone();
        }
        // One chunk in flight: `send` waits while the stream (and HTTP/2 flow control) has not
        // taken the previous one, which is the backpressure of this route.
        let (tx, rx) = mpsc::channel(1);
        let mut client = self.client.clone();
        let call = self.handle.spawn(async move {
            client
                .push_chunks(ReceiverStream::new(rx))
                .await
                .map(tonic::Response::into_inner)
        });
        self.counters.streams_opened += 1;
        self.push = Some(PushStream {
            tx: tx.clone(),
            call,
        });
        tx
    }

    /// Drops the push stream and says why it ended, and whether the learner refused the
    /// credentials.
    fn close_push_stream(&mut self) -> (String, bool) {
        let Some(push) = self.push.take() else {
            return ("no stream".to_owned(), false);
        };
        drop(push.tx);
        match self.handle.block_on(push.call) {
            Ok(Ok(response)) => (
                format!(
                    "the learner closed the stream after {} chunks",
                    response.chunks_forwarded
                ),
                false,
            ),
            Ok(Err(status)) => (status.to_string(), is_refusal(&status)),
            Err(e) => (e.to_string(), false),
        }
    }

    /// Closes the push stream cleanly (the learner answers with the chunks it took) and stops
    /// following the policy. Returns that count, if the learner answered.
    pub fn close(mut self) -> Option<u64> {
        self.policy_task.abort();
        let push = self.push.take()?;
        drop(push.tx);
        match self.handle.block_on(push.call) {
            Ok(Ok(response)) => Some(response.chunks_forwarded),
            _ => None,
        }
    }
}

impl Drop for GrpcLink {
    fn drop(&mut self) {
        self.policy_task.abort();
    }
}

/// Follows `SubscribePolicy` for as long as anyone holds the link: validates every message
/// and publishes accepted weights to `tx`; subscribes again when the stream ends or fails.
async fn follow_policy(
    mut client: IngestClient,
    actor_id: u32,
    run_id_hash: u64,
    num_params: usize,
    tx: watch::Sender<Option<Arc<Weights>>>,
    counters: Arc<Mutex<PolicyCounters>>,
    refused: Arc<Mutex<Option<String>>>,
) {
    let count = |f: &dyn Fn(&mut PolicyCounters)| {
        if let Ok(mut c) = counters.lock() {
            f(&mut c);
        }
    };
    let mut pause = RESUBSCRIBE_PAUSE;
    let mut stream_no = 0u64;
    while !tx.is_closed() {
        match client
            .subscribe_policy(pb::SubscribePolicyRequest { actor_id })
            .await
        {
            Ok(response) => {
                pause = RESUBSCRIBE_PAUSE;
                stream_no += 1;
                let mut stream = response.into_inner();
                loop {
                    let message = match stream.message().await {
                        Ok(Some(message)) => message,
                        Ok(None) => break,
                        Err(status) => {
                            tracing::warn!(actor_id, %status, "policy stream failed");
                            break;
                        }
                    };
                    count(&|c| c.received += 1);
                    match decode_weights(&message, run_id_hash, num_params) {
                        Ok(mut weights) => {
                            weights.stream = stream_no;
                            count(&|c| c.accepted += 1);
                            tx.send_replace(Some(Arc::new(weights)));
                        }
                        Err(reason) => {
                            count(&|c| {
                                c.rejected += 1;
                                c.last_rejection = Some(reason.to_string());
                            });
                            tracing::warn!(actor_id, "rejected policy weights: {reason}");
                        }
                    }
                }
            }
            Err(status) if is_refusal(&status) => {
                tracing::error!(actor_id, %status, "the learner refused the actor's credentials (transport.grpc_token)");
                *refused
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(status.to_string());
                // Dropping `tx` wakes every waiter; retrying cannot help.
                return;
            }
            Err(status) => {
                tracing::warn!(actor_id, %status, retry_in_ms = pause.as_millis() as u64, "cannot subscribe to the learner's policy");
                // A pause, not a synchronisation: the learner may be restarting.
                tokio::time::sleep(pause).await;
                pause = (pause * 2).min(RESUBSCRIBE_PAUSE_MAX);
                continue;
            }
        }
        tokio::time::sleep(pause).await;
    }
}

/// Whether the learner refused the credentials (as opposed to a transient failure).
fn is_refusal(status: &tonic::Status) -> bool {
    matches!(
        status.code(),
        tonic::Code::Unauthenticated | tonic::Code::PermissionDenied
    )
}

/// Why a weights message was ignored.
#[derive(Debug, thiserror::Error)]
enum WeightsRejected {
    #[error("malformed weights message: field = {0}")]
    Malformed(&'static str),
    #[error(transparent)]
    Policy(#[from] PolicyRejected),
}

fn decode_weights(
    message: &pb::PolicyWeights,
    run_id_hash: u64,
    num_params: usize,
) -> Result<Weights, WeightsRejected> {
    let header =
        PolicyHeader::from_le_bytes(&message.header).ok_or(WeightsRejected::Malformed("header"))?;
    let mut values = Vec::new();
    if !payload_from_le_bytes(&message.weights, &mut values) {
        return Err(WeightsRejected::Malformed("weights"));
    }
    check_policy(&header, &values, run_id_hash, num_params)?;
    Ok(Weights {
        header,
        stream: 0,
        values,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(header: &PolicyHeader, weights: &[f32]) -> pb::PolicyWeights {
        let mut bytes = Vec::new();
        payload_to_le_bytes(weights, &mut bytes);
        pb::PolicyWeights {
            header: Bytes::copy_from_slice(&header.to_le_bytes()),
            weights: Bytes::from(bytes),
        }
    }

    #[test]
    fn weights_are_decoded_and_checked_like_shared_memory_ones() {
        let header = PolicyHeader::new(11, 4, 3);
        let w = decode_weights(&message(&header, &[1.0, -2.0, 0.5]), 11, 3).unwrap();
        assert_eq!(
            (w.header.policy_version, w.values),
            (4, vec![1.0, -2.0, 0.5])
        );
        assert!(matches!(
            decode_weights(&message(&header, &[1.0, 2.0]), 11, 3),
            Err(WeightsRejected::Policy(PolicyRejected::ParamCount {
                payload: 2,
                ..
            }))
        ));
        assert!(matches!(
            decode_weights(&message(&header, &[1.0, 2.0, 3.0]), 12, 3),
            Err(WeightsRejected::Policy(PolicyRejected::WrongRun { .. }))
        ));
        let mut short = message(&header, &[1.0, 2.0, 3.0]);
        short.header = short.header.slice(..31);
        assert!(matches!(
            decode_weights(&short, 11, 3),
            Err(WeightsRejected::Malformed("header"))
        ));
        let mut ragged = message(&header, &[1.0, 2.0, 3.0]);
        ragged.weights = ragged.weights.slice(..11);
        assert!(matches!(
            decode_weights(&ragged, 11, 3),
            Err(WeightsRejected::Malformed("weights"))
        ));
    }
}
