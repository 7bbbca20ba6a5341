//! The learner's gRPC service for actors on other hosts (DESIGN §4 last bullet, §9):
//! `pegmarl.learner.v1.TrajectoryIngest`.
//!
//! `PushChunks` decodes each message into the same `(ChunkHeader, [f32])` pair a same-host
//! actor puts into shared memory and forwards it to the learner's
//! [`TrajectoryReceiver`](pegmarl_transport::TrajectoryReceiver) through its remote
//! inbox: validation, reject counting and iteration assembly are the shared-memory path's own.
//! `SubscribePolicy` streams the latest weights, then every new version, from a
//! [`PolicyBroadcast`] that the learner publishes to next to its iceoryx2 policy service.
//!
//! The service binds loopback unless it has TLS (`transport.grpc_tls`) or
//! `transport.grpc_allow_insecure_bind` is set, and both
//! directions are limited to `transport.grpc_max_message_bytes`.

use pegmarl_core::config::{TlsConfig, TransportConfig};
use pegmarl_proto::auth::BearerAuth;
use pegmarl_proto::learner::v1 as pb;
use pegmarl_proto::prost::bytes::Bytes;
use pegmarl_proto::tls::TlsError;
use pegmarl_transport::{
    CHUNK_HEADER_BYTES, ChunkHeader, Demand, PolicyHeader, RemoteChunk, RemoteChunkSender,
    payload_from_le_bytes, payload_to_le_bytes,
};
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::server::TcpIncoming;
use tonic::{Request, Response, Status, Streaming};

use pegmarl_proto::{
    INGEST_CONNECTION_WINDOW_BYTES as CONNECTION_WINDOW_BYTES,
    INGEST_STREAM_WINDOW_BYTES as STREAM_WINDOW_BYTES,
};

/// Why a `PushChunks` message is not a chunk at all (it never reaches validation).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MalformedChunk {
    /// The header is not [`CHUNK_HEADER_BYTES`] long.
    #[error("field = header, expected_bytes = {CHUNK_HEADER_BYTES}, got = {0}")]
    HeaderLength(usize),
    /// The payload is not a whole number of `f32`.
    #[error("field = payload, reason = length is not a multiple of 4, got = {0}")]
    PayloadLength(usize),
}

/// Decodes one message into the chunk the receiver validates.
pub fn decode_chunk(
    message: &pb::TrajectoryChunk,
    stream_id: u64,
) -> Result<RemoteChunk, MalformedChunk> {
    let header = ChunkHeader::from_le_bytes(&message.header)
        .ok_or(MalformedChunk::HeaderLength(message.header.len()))?;
    let mut payload = Vec::new();
    if !payload_from_le_bytes(&message.payload, &mut payload) {
        return Err(MalformedChunk::PayloadLength(message.payload.len()));
    }
    Ok(RemoteChunk {
        header,
        payload,
        stream_id,
    })
}

/// Encoded size of a chunk message with `payload_len` values, for checking it against
/// `transport.grpc_max_message_bytes` before a run starts (two length-delimited fields: a tag
/// byte and at most 10 varint bytes each).
pub fn chunk_message_bytes(payload_len: usize) -> usize {
    CHUNK_HEADER_BYTES + payload_len * 4 + 2 * 11
}

/// Encoded size of a weights message with `num_params` values.
pub fn policy_message_bytes(num_params: usize) -> usize {
    pegmarl_transport::POLICY_HEADER_BYTES + num_params * 4 + 2 * 11
}

/// Bytes allowed above the largest message a run can produce (protobuf framing, a larger
/// field tag): the ingest's message limit is that much over its largest chunk or weights.
pub const MESSAGE_HEADROOM_BYTES: usize = 4096;

/// How long a policy stream may take, at stop, to hand over weights published just before.
const FLUSH_AT_STOP: std::time::Duration = std::time::Duration::from_secs(2);

/// The learner's side of `SubscribePolicy`: every published version, encoded once and shared
/// by all subscribers.
#[derive(Debug)]
pub struct PolicyBroadcast {
    tx: watch::Sender<Option<pb::PolicyWeights>>,
    run_id_hash: u64,
}

impl PolicyBroadcast {
    /// Publishes weights `version` with `demand` to every current and future subscriber;
    /// `last`: a finished run's last weights ([`PolicyHeader::new_final`]).
    pub fn publish(&self, version: u64, weights: &[f32], last: bool, demand: &Demand) {
        let header =
            PolicyHeader::for_version(self.run_id_hash, version, weights.len(), last, demand);
        let mut bytes = Vec::with_capacity(weights.len() * 4);
        payload_to_le_bytes(weights, &mut bytes);
        self.tx.send_replace(Some(pb::PolicyWeights {
            header: Bytes::copy_from_slice(&header.to_le_bytes()),
            weights: Bytes::from(bytes),
        }));
    }

    /// Publishes the last weights again with `demand` (the same weights bytes, a new
    /// header); nothing before any weights were published.
    pub fn revise(&self, demand: &Demand) {
        self.tx.send_if_modified(|current| {
            let Some(message) = current.as_mut() else {
                return false;
            };
            let Some(mut header) = PolicyHeader::from_le_bytes(&message.header) else {
                return false;
            };
            header.demand = *demand;
            message.header = Bytes::copy_from_slice(&header.to_le_bytes());
            true
        });
    }

    /// Subscribers connected right now.
    pub fn subscribers(&self) -> usize {
        // The service keeps one receiver of its own.
        self.tx.receiver_count().saturating_sub(1)
    }
}

/// Counters of the ingest service (chunk outcomes are counted by the receiver).
#[derive(Debug, Default)]
pub struct IngestCounters {
    /// `PushChunks` streams opened.
    pub streams: AtomicU64,
    /// Chunks forwarded to the receiver's validation.
    pub forwarded: AtomicU64,
    /// Messages that were not a chunk at all ([`MalformedChunk`]); each ended its stream.
    pub malformed: AtomicU64,
    /// `SubscribePolicy` streams opened.
    pub policy_subscriptions: AtomicU64,
    /// `PushChunks` streams refused because a live stream holds their actor id (or because
    /// they switched ids).
    pub refused_streams: AtomicU64,
    /// `PushChunks` streams refused on arrival, before any message was read, because
    /// [`IngestOptions::max_chunk_streams`] streams were open.
    pub over_capacity_streams: AtomicU64,
    /// `PushChunks` messages that were not a protobuf encoding of a chunk (the codec's
    /// INVALID_ARGUMENT); each ended its stream.
    pub undecodable: AtomicU64,
    /// `PushChunks` messages above the message limit, refused from their length prefix before
    /// their body was read (OUT_OF_RANGE, or RESOURCE_EXHAUSTED for a compressed one); each
    /// ended its stream.
    pub over_limit: AtomicU64,
    /// Connections closed as they were accepted because [`IngestOptions::max_connections`]
    /// were open.
    pub refused_connections: Arc<AtomicU64>,
}

/// The ingest's counters at one moment, as the learner's report carries them
/// (`grpc_ingest` in `--report-json` and summary.json).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct IngestSummary {
    /// `PushChunks` streams opened (refused ones included).
    pub streams: u64,
    /// Chunks forwarded to validation (accepted or rejected there, by reason).
    pub forwarded: u64,
    /// Messages that were not a chunk (header or payload length).
    pub malformed: u64,
    /// Messages that were not a protobuf encoding of a chunk.
    pub undecodable: u64,
    /// Messages above the message limit.
    pub over_limit: u64,
    /// Streams refused because a live stream held their actor id.
    pub refused_streams: u64,
    /// Streams refused because `max_chunk_streams` were open.
    pub over_capacity_streams: u64,
    /// Connections closed on arrival because `max_connections` were open.
    pub refused_connections: u64,
    /// `SubscribePolicy` streams opened.
    pub policy_subscriptions: u64,
}

impl IngestCounters {
    /// The counters now.
    pub fn summary(&self) -> IngestSummary {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        IngestSummary {
            streams: get(&self.streams),
            forwarded: get(&self.forwarded),
            malformed: get(&self.malformed),
            undecodable: get(&self.undecodable),
            over_limit: get(&self.over_limit),
            refused_streams: get(&self.refused_streams),
            over_capacity_streams: get(&self.over_capacity_streams),
            refused_connections: get(&self.refused_connections),
            policy_subscriptions: get(&self.policy_subscriptions),
        }
    }
}

#[derive(Debug)]
struct Inner {
    chunks: RemoteChunkSender,
    policy: watch::Receiver<Option<pb::PolicyWeights>>,
    stop: watch::Receiver<bool>,
    next_stream: AtomicU64,
    counters: IngestCounters,
    /// The run's hash: only a chunk of this run claims an actor id.
    run_id_hash: u64,
    /// Actor id → the live `PushChunks` stream that holds it ([`IdClaim`]).
    owners: std::sync::Mutex<std::collections::HashMap<u32, u64>>,
    /// One permit per `PushChunks` stream that may be open at once.
    chunk_streams: Arc<tokio::sync::Semaphore>,
    max_chunk_streams: usize,
}

impl Inner {
    /// Takes a stream slot, or refuses the stream before any of its messages is read.
    fn admit_stream(&self, stream_id: u64) -> Result<tokio::sync::OwnedSemaphorePermit, Status> {
        self.chunk_streams.clone().try_acquire_owned().map_err(|_| {
            self.counters
                .over_capacity_streams
                .fetch_add(1, Ordering::Relaxed);
            tracing::warn!(
                stream_id,
                max_chunk_streams = self.max_chunk_streams,
                "remote actor stream refused: the ingest's chunk streams are all open"
            );
            Status::resource_exhausted(format!(
                "at most {} chunk streams at once (actors.max + 1); this one is refused",
                self.max_chunk_streams
            ))
        })
    }

    /// Counts a `PushChunks` message that tonic could not hand over (undecodable, over the
    /// limit); other stream errors (a reset, a closed connection) end the stream uncounted.
    fn count_stream_error(&self, status: &Status, stream_id: u64, message_index: u64) {
        let counter = match status.code() {
            tonic::Code::InvalidArgument => &self.counters.undecodable,
            tonic::Code::OutOfRange | tonic::Code::ResourceExhausted => &self.counters.over_limit,
            _ => return,
        };
        counter.fetch_add(1, Ordering::Relaxed);
        tracing::warn!(stream_id, message_index, code = ?status.code(), error = status.message(), "chunk message refused before decoding");
    }
}

/// A stream's hold on its actor id: the first chunk claims it, and it is released when the
/// stream ends however it ends. While held, a second stream claiming the id is refused, so a
/// live actor's shares cannot be raced by a stream stamping its id.
struct IdClaim<'a> {
    inner: &'a Inner,
    stream_id: u64,
    actor_id: Option<u32>,
}

impl IdClaim<'_> {
    /// Claims `actor_id` for this stream, or refuses: the id is another live stream's, or this
    /// stream already carries another id.
    fn claim(&mut self, actor_id: u32) -> Result<(), Status> {
        match self.actor_id {
            Some(held) if held == actor_id => return Ok(()),
            Some(held) => {
                return Err(self.refuse(format!(
                    "a stream carries one actor id: this one holds {held}, got a chunk of {actor_id}"
                )));
            }
            None => {}
        }
        let mut owners = self.inner.owners.lock().unwrap_or_else(|p| p.into_inner());
        match owners.get(&actor_id) {
            Some(&other) if other != self.stream_id => {
                drop(owners);
                Err(self.refuse(format!(
                    "actor id {actor_id} is held by a live stream (stream {other}) of this run; \
                     a second actor with this id is refused while it lives"
                )))
            }
            _ => {
                owners.insert(actor_id, self.stream_id);
                self.actor_id = Some(actor_id);
                Ok(())
            }
        }
    }

    fn refuse(&self, reason: String) -> Status {
        self.inner
            .counters
            .refused_streams
            .fetch_add(1, Ordering::Relaxed);
        tracing::warn!(
            stream_id = self.stream_id,
            "remote actor stream refused: {reason}"
        );
        Status::failed_precondition(reason)
    }
}

impl Drop for IdClaim<'_> {
    fn drop(&mut self) {
        if let Some(id) = self.actor_id {
            let mut owners = self.inner.owners.lock().unwrap_or_else(|p| p.into_inner());
            if owners.get(&id) == Some(&self.stream_id) {
                owners.remove(&id);
            }
        }
    }
}

/// The tonic service. Cheap to clone.
#[derive(Debug, Clone)]
pub struct IngestService {
    inner: Arc<Inner>,
}

/// Ends every stream of an [`IngestService`] and lets [`serve`] return: long-lived actor
/// streams would otherwise keep a graceful shutdown waiting forever.
#[derive(Debug)]
pub struct IngestStop(watch::Sender<bool>);

impl IngestStop {
    /// Stops the service's streams (idempotent).
    pub fn stop(&self) {
        self.0.send_replace(true);
    }
}

/// The service feeding `chunks` (the learner receiver's inbox), the broadcast the learner
/// publishes weights of run `run_id_hash` to, and the switch that stops it; at most
/// `max_chunk_streams` `PushChunks` streams at once.
pub fn ingest_service(
    chunks: RemoteChunkSender,
    run_id_hash: u64,
    max_chunk_streams: usize,
) -> (IngestService, PolicyBroadcast, IngestStop) {
    let (policy_tx, policy_rx) = watch::channel(None);
    let (stop_tx, stop_rx) = watch::channel(false);
    let service = IngestService {
        inner: Arc::new(Inner {
            chunks,
            policy: policy_rx,
            stop: stop_rx,
            next_stream: AtomicU64::new(0),
            counters: IngestCounters::default(),
            run_id_hash,
            owners: std::sync::Mutex::new(std::collections::HashMap::new()),
            chunk_streams: Arc::new(tokio::sync::Semaphore::new(max_chunk_streams)),
            max_chunk_streams,
        }),
    };
    let broadcast = PolicyBroadcast {
        tx: policy_tx,
        run_id_hash,
    };
    (service, broadcast, IngestStop(stop_tx))
}

impl IngestService {
    /// The service's counters.
    pub fn counters(&self) -> &IngestCounters {
        &self.inner.counters
    }

    /// The tonic server with explicit message size limits.
    pub fn into_server(
        self,
        max_message_bytes: usize,
    ) -> pb::trajectory_ingest_server::TrajectoryIngestServer<Self> {
        pb::trajectory_ingest_server::TrajectoryIngestServer::new(self)
            .max_decoding_message_size(max_message_bytes)
            .max_encoding_message_size(max_message_bytes)
    }
}

/// Why the ingest server stopped with an error.
#[derive(Debug, thiserror::Error)]
#[error("learner grpc ingest failed: addr = {addr}, reason = {reason}")]
pub struct IngestError {
    /// The listen address.
    pub addr: String,
    /// What failed.
    pub reason: String,
}

/// How the ingest server accepts calls.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IngestOptions {
    /// Largest message in either direction (`transport.grpc_max_message_bytes`).
    pub max_message_bytes: usize,
    /// Bearer token every call must carry (`transport.grpc_token`), or `None`.
    pub token: Option<String>,
    /// TLS of the ingest (`transport.grpc_tls`): served with TLS only when it has a
    /// certificate and key.
    pub tls: TlsConfig,
    /// Most `PushChunks` streams open at once: `actors.max + 1` (every actor one, plus one
    /// for an actor that reconnects before the server has seen its old stream end). A stream
    /// beyond it is refused with RESOURCE_EXHAUSTED before any of its messages is read, so the
    /// messages being decoded at once are bounded by it.
    pub max_chunk_streams: usize,
    /// Most connections open at once: `actors.max + 4` (an actor holds one; the rest for
    /// health checks, reflection and an actor whose old connection is still being torn
    /// down). A connection beyond it is closed as it is accepted.
    pub max_connections: usize,
}

impl IngestOptions {
    /// The options of `transport` for a run of at most `actors` actors at once (`actors.max`).
    pub fn from_transport(transport: &TransportConfig, actors: u32) -> Self {
        IngestOptions {
            max_message_bytes: transport.grpc_max_message_bytes,
            token: transport.grpc_token.clone(),
            tls: transport.grpc_tls.clone(),
            max_chunk_streams: actors as usize + 1,
            max_connections: actors as usize + 4,
        }
    }
}

/// Most HTTP/2 streams open at once on one connection: an actor uses two (`PushChunks`,
/// `SubscribePolicy`), health checks and reflection one each; more are refused by HTTP/2
/// (REFUSED_STREAM) before they reach a handler.
pub const MAX_STREAMS_PER_CONNECTION: u32 = 8;

/// Serves `service` on `listener` with `server` (a builder carrying the TLS of
/// `options.tls`, from [`server_builder`]) until [`IngestStop::stop`] is called.
pub async fn serve(
    server: tonic::transport::Server,
    service: IngestService,
    listener: TcpListener,
    options: IngestOptions,
) -> Result<(), IngestError> {
    let addr = listener
        .local_addr()
        .map(|a| a.to_string())
        .unwrap_or_default();
    let mut stop = service.inner.stop.clone();
    let incoming = crate::connection_cap::capped(
        TcpIncoming::from(listener).with_nodelay(Some(true)),
        options.max_connections.max(1),
        service.inner.counters.refused_connections.clone(),
    );
    // Health and reflection as on the discriminator's port, without the token (they reveal
    // that the ingest is served, nothing of the run).
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<pb::trajectory_ingest_server::TrajectoryIngestServer<IngestService>>()
        .await;
    let (reflection_v1, reflection_v1alpha) = pegmarl_proto::reflection::servers(
        <pb::trajectory_ingest_server::TrajectoryIngestServer<IngestService> as tonic::server::NamedService>::NAME,
    )
    .map_err(|e| IngestError {
        addr: addr.clone(),
        reason: format!("reflection: {e}"),
    })?;
    server
        .max_concurrent_streams(Some(MAX_STREAMS_PER_CONNECTION))
        .initial_stream_window_size(Some(STREAM_WINDOW_BYTES))
        .initial_connection_window_size(Some(CONNECTION_WINDOW_BYTES))
        .add_service(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(InterceptedService::new(
            service.into_server(options.max_message_bytes),
            BearerAuth::new(options.token.as_deref()),
        ))
        .serve_with_incoming_shutdown(incoming, async move {
            // An error means the switch was dropped: stop as well.
            let _ = stop.wait_for(|stopped| *stopped).await;
        })
        .await
        .map_err(|e| IngestError {
            addr,
            reason: e.to_string(),
        })
}

type PolicyStream = Pin<Box<dyn Stream<Item = Result<pb::PolicyWeights, Status>> + Send>>;

#[tonic::async_trait]
impl pb::trajectory_ingest_server::TrajectoryIngest for IngestService {
    async fn push_chunks(
        &self,
        request: Request<Streaming<pb::TrajectoryChunk>>,
    ) -> Result<Response<pb::PushChunksResponse>, Status> {
        let inner = &self.inner;
        let stream_id = inner.next_stream.fetch_add(1, Ordering::Relaxed) + 1;
        inner.counters.streams.fetch_add(1, Ordering::Relaxed);
        let peer = request.remote_addr();
        let _slot = inner.admit_stream(stream_id)?;
        tracing::info!(stream_id, ?peer, "remote actor stream opened");
        let mut inbound = request.into_inner();
        let mut stop = inner.stop.clone();
        let mut forwarded = 0u64;
        let mut claim = IdClaim {
            inner,
            stream_id,
            actor_id: None,
        };
        loop {
            let message = tokio::select! {
                message = inbound.message() => message.inspect_err(|status| {
                    inner.count_stream_error(status, stream_id, forwarded);
                })?,
                _ = stop.wait_for(|stopped| *stopped) => {
                    return Err(Status::unavailable("the learner is stopping"));
                }
            };
            let Some(message) = message else { break };
            let chunk = decode_chunk(&message, stream_id).map_err(|e| {
                inner.counters.malformed.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(stream_id, message_index = forwarded, error = %e, "malformed chunk message");
                Status::invalid_argument(format!("message {forwarded}: {e}"))
            })?;
            // A chunk of another run (or none at all) claims nothing; the receiver rejects it.
            if chunk.header.run_id_hash == inner.run_id_hash {
                claim.claim(chunk.header.actor_id)?;
            }
            // Counted before the receiver can take it, so the counters never trail the chunks
            // the learner holds.
            let count = || {
                inner.counters.forwarded.fetch_add(1, Ordering::Relaxed);
            };
            tokio::select! {
                sent = inner.chunks.send_then(chunk, count) => sent
                    .map_err(|_| Status::unavailable("the learner no longer receives chunks"))?,
                _ = stop.wait_for(|stopped| *stopped) => {
                    return Err(Status::unavailable("the learner is stopping"));
                }
            }
            forwarded += 1;
        }
        tracing::info!(stream_id, forwarded, "remote actor stream closed");
        // Ended by the actor (it stops): the learner asks no more chunks of it.
        if let Some(actor_id) = claim.actor_id {
            inner.chunks.announce_leaving(actor_id);
        }
        Ok(Response::new(pb::PushChunksResponse {
            chunks_forwarded: forwarded,
        }))
    }

    type SubscribePolicyStream = PolicyStream;

    async fn subscribe_policy(
        &self,
        request: Request<pb::SubscribePolicyRequest>,
    ) -> Result<Response<Self::SubscribePolicyStream>, Status> {
        let actor_id = request.get_ref().actor_id;
        self.inner
            .counters
            .policy_subscriptions
            .fetch_add(1, Ordering::Relaxed);
        tracing::info!(actor_id, "remote actor subscribed to the policy");
        let mut policy = self.inner.policy.clone();
        let mut stop = self.inner.stop.clone();
        // One message in flight: a slow subscriber then skips to the newest weights.
        let (tx, rx) = mpsc::channel(1);
        tokio::spawn(async move {
            loop {
                let current = policy.borrow_and_update().clone();
                if let Some(weights) = current {
                    let stopped = tokio::select! {
                        biased;
                        sent = tx.send(Ok(weights.clone())) => if sent.is_err() { return } else { false },
                        _ = stop.wait_for(|stopped| *stopped) => true,
                    };
                    if stopped {
                        // Stopped while these weights waited for room (they may be a finished
                        // run's last ones): they still go out, within a bound.
                        let _ = tokio::time::timeout(FLUSH_AT_STOP, tx.send(Ok(weights))).await;
                        return;
                    }
                }
                let stopped = tokio::select! {
                    changed = policy.changed() => if changed.is_err() { return } else { false },
                    () = tx.closed() => return,
                    _ = stop.wait_for(|stopped| *stopped) => true,
                };
                if stopped {
                    // Weights published just before the stop (a finished run's last ones, on
                    // which the actor exits) still go out, within a bound.
                    let unsent = policy.has_changed().unwrap_or(false);
                    let latest = policy.borrow_and_update().clone();
                    if let (true, Some(weights)) = (unsent, latest) {
                        let _ = tokio::time::timeout(FLUSH_AT_STOP, tx.send(Ok(weights))).await;
                    }
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }
}

/// A running ingest server inside the learner process.
#[derive(Debug)]
pub struct IngestServer {
    broadcast: PolicyBroadcast,
    stop: IngestStop,
    service: IngestService,
    task: tokio::task::JoinHandle<Result<(), IngestError>>,
    addr: std::net::SocketAddr,
    max_message_bytes: usize,
}

/// The configured message limit cannot carry the run's chunks or weights.
#[derive(Debug, thiserror::Error)]
#[error(
    "transport.grpc_max_message_bytes = {limit} is too small for this run's {what}: needs {needed} bytes"
)]
pub struct MessageLimitTooSmall {
    /// `chunk` or `policy weights`.
    pub what: &'static str,
    /// Encoded size of the largest such message.
    pub needed: usize,
    /// The configured limit.
    pub limit: usize,
}

/// A server builder with the TLS of `tls` when it has a certificate and key: the files are
/// read and checked here, so [`IngestServer::start`] fails on a bad one.
pub fn server_builder(tls: &TlsConfig) -> Result<tonic::transport::Server, TlsError> {
    pegmarl_proto::tls::server_builder("transport.grpc_tls", tls.server_files())
}

/// Why [`IngestServer::start`] refused to start.
#[derive(Debug, thiserror::Error)]
pub enum IngestStartError {
    /// The message limit cannot carry this run's chunks or weights.
    #[error(transparent)]
    MessageLimit(#[from] MessageLimitTooSmall),
    /// The TLS files cannot be used (the error names field and file).
    #[error("learner grpc ingest TLS: {0}")]
    Tls(#[from] TlsError),
}

impl IngestServer {
    /// Checks that the largest chunk (`max_payload_len` values) and the weights
    /// (`num_params` values) fit `options.max_message_bytes` and that the TLS files (if any)
    /// can be used, then serves on `listener` on the runtime of `handle`, feeding `chunks`;
    /// with `options.token`, only calls carrying it.
    pub fn start(
        handle: &tokio::runtime::Handle,
        listener: TcpListener,
        chunks: RemoteChunkSender,
        run_id_hash: u64,
        max_payload_len: usize,
        num_params: usize,
        options: IngestOptions,
    ) -> Result<IngestServer, IngestStartError> {
        let max_message_bytes = options.max_message_bytes;
        for (what, needed) in [
            ("chunk", chunk_message_bytes(max_payload_len)),
            ("policy weights", policy_message_bytes(num_params)),
        ] {
            if needed > max_message_bytes {
                return Err(MessageLimitTooSmall {
                    what,
                    needed,
                    limit: max_message_bytes,
                }
                .into());
            }
        }
        // Sized from the run: a message above its largest chunk (or weight vector) plus a little
        // headroom is refused from its length prefix, before its body is read or allocated.
        let sized = chunk_message_bytes(max_payload_len)
            .max(policy_message_bytes(num_params))
            .saturating_add(MESSAGE_HEADROOM_BYTES);
        let options = IngestOptions {
            max_message_bytes: max_message_bytes.min(sized),
            ..options
        };
        let max_message_bytes = options.max_message_bytes;
        let server = server_builder(&options.tls)?;
        let addr = listener
            .local_addr()
            .unwrap_or_else(|_| std::net::SocketAddr::from(([127, 0, 0, 1], 0)));
        let (service, broadcast, stop) =
            ingest_service(chunks, run_id_hash, options.max_chunk_streams.max(1));
        let auth = options.token.is_some();
        let tls = options.tls.server_files().is_some();
        let task = handle.spawn(serve(server, service.clone(), listener, options));
        tracing::info!(%addr, max_message_bytes, auth, tls, "learner grpc ingest listening");
        Ok(IngestServer {
            broadcast,
            stop,
            service,
            task,
            addr,
            max_message_bytes,
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> std::net::SocketAddr {
        self.addr
    }

    /// The largest message it takes: the configured limit, or less when the run's largest
    /// chunk (or weight vector) plus [`MESSAGE_HEADROOM_BYTES`] is smaller.
    pub fn max_message_bytes(&self) -> usize {
        self.max_message_bytes
    }

    /// Publishes weights to the remote actors.
    pub fn publish_policy(&self, version: u64, weights: &[f32], demand: &Demand) {
        self.broadcast.publish(version, weights, false, demand);
    }

    /// Publishes the last weights again to the remote actors with `demand`.
    pub fn revise_demand(&self, demand: &Demand) {
        self.broadcast.revise(demand);
    }

    /// Publishes a finished run's last weights: remote actors exit on them.
    pub fn publish_final_policy(&self, version: u64, weights: &[f32]) {
        self.broadcast
            .publish(version, weights, true, &Demand::default());
    }

    /// The service's counters.
    pub fn counters(&self) -> &IngestCounters {
        self.service.counters()
    }

    /// Ends every stream, stops the server and waits for it (from a thread outside the
    /// runtime, e.g. the learner's blocking worker); the counters at the end.
    pub fn shutdown_blocking(
        self,
        handle: &tokio::runtime::Handle,
    ) -> Result<IngestSummary, IngestError> {
        self.stop.stop();
        let addr = self.addr.to_string();
        handle.block_on(self.task).map_err(|e| IngestError {
            addr,
            reason: e.to_string(),
        })??;
        Ok(self.service.counters().summary())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pb::trajectory_ingest_client::TrajectoryIngestClient;
    use pegmarl_core::config::{TlsConfig, TransportConfig};
    use pegmarl_transport::{
        ChunkDims, ChunkFlags, ChunkLayout, ChunkRoute, Done, EpisodeSummary, LearnerEndpoint,
        RejectKind, Section, TrajectoryPublisher, TransportNode, check_policy,
    };
    use std::time::Duration;

    /// A chunk as a `PushChunks` message, the way a remote actor encodes it.
    fn encode_chunk(header: &ChunkHeader, payload: &[f32]) -> pb::TrajectoryChunk {
        let mut bytes = Vec::new();
        payload_to_le_bytes(payload, &mut bytes);
        pb::TrajectoryChunk {
            header: Bytes::copy_from_slice(&header.to_le_bytes()),
            payload: Bytes::from(bytes),
        }
    }

    /// The header of a valid end-of-share chunk of the test run from `actor`.
    fn share_header(layout: &ChunkLayout, actor: u32, sequence: u64) -> ChunkHeader {
        ChunkHeader::for_chunk(
            pegmarl_transport::run_id_hash("ingest-test"),
            actor,
            sequence,
            0,
            ChunkFlags::END_OF_SHARE,
            layout,
            one_episode(),
        )
    }

    /// A valid end-of-share chunk of the test run from `actor`, as a gRPC message.
    fn share_message(layout: &ChunkLayout, actor: u32, sequence: u64) -> pb::TrajectoryChunk {
        encode_chunk(&share_header(layout, actor, sequence), &payload(layout))
    }

    /// Bound for waits that end as soon as the awaited event happens.
    const PATIENCE: Duration = Duration::from_secs(20);
    const NUM_PARAMS: usize = 6;

    fn transport(test: &str) -> TransportConfig {
        TransportConfig {
            prefix: format!("pi{}_{test}_", std::process::id()),
            run_id: "ingest-test".to_owned(),
            ..TransportConfig::default()
        }
    }

    /// lava-4 dims, 2 envs × 3 steps.
    fn dims() -> ChunkDims {
        ChunkDims {
            num_envs: 2,
            steps_per_env: 3,
            num_agents: 4,
            global_state_dim: 8,
            obs_dim: 8,
            personal_dim: 2,
            num_actions: 5,
        }
    }

    /// The summary of a [`payload`]: its one truncated row ends one one-step episode.
    fn one_episode() -> EpisodeSummary {
        EpisodeSummary {
            episodes: 1,
            length_sum: 1,
            ..EpisodeSummary::default()
        }
    }

    fn payload(layout: &ChunkLayout) -> Vec<f32> {
        let mut data: Vec<f32> = (0..layout.total_len()).map(|i| i as f32 * 0.25).collect();
        let s = layout.sections_mut(&mut data).unwrap();
        s.avail_actions.fill(1.0);
        for (i, a) in s.actions.iter_mut().enumerate() {
            *a = (i % 5) as f32;
        }
        s.dones.fill(Done::Running.as_f32());
        s.dones[1] = Done::Truncated.as_f32();
        data
    }

    /// The learner's endpoint the tests serve: [`dims`] chunks of version 0, any values.
    fn endpoint(node: &TransportNode) -> LearnerEndpoint {
        LearnerEndpoint::create(
            node,
            dims(),
            0..=0,
            NUM_PARAMS,
            pegmarl_core::env::ValueBounds::ANY,
        )
        .unwrap()
    }

    struct Fixture {
        runtime: tokio::runtime::Runtime,
        _node: TransportNode,
        endpoint: LearnerEndpoint,
        server: Option<IngestServer>,
        node_for_actor: TransportConfig,
        /// Last, so it runs after the nodes are gone.
        _release: pegmarl_transport::DomainRelease,
    }

    impl Fixture {
        fn new(test: &str) -> Fixture {
            Fixture::with_token(test, None)
        }

        fn with_token(test: &str, token: Option<&str>) -> Fixture {
            let runtime = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .unwrap();
            let config = transport(test);
            let node = TransportNode::create(&config, 4, "learner").unwrap();
            let mut endpoint = endpoint(&node);
            let inbox = endpoint.open_remote_inbox(4).unwrap();
            let listener = runtime.block_on(TcpListener::bind("127.0.0.1:0")).unwrap();
            let server = IngestServer::start(
                runtime.handle(),
                listener,
                inbox,
                node.run_id_hash(),
                ChunkLayout::new(dims()).unwrap().total_len(),
                NUM_PARAMS,
                IngestOptions {
                    max_message_bytes: 1 << 20,
                    token: token.map(str::to_owned),
                    tls: TlsConfig::default(),
                    max_chunk_streams: 4,
                    max_connections: 16,
                },
            )
            .unwrap();
            Fixture {
                runtime,
                _node: node,
                endpoint,
                server: Some(server),
                _release: pegmarl_transport::DomainRelease::new(&config),
                node_for_actor: config,
            }
        }

        fn client(&self) -> TrajectoryIngestClient<tonic::transport::Channel> {
            TrajectoryIngestClient::new(self.channel())
        }

        /// A channel to the server, for clients with an interceptor.
        fn channel(&self) -> tonic::transport::Channel {
            let url = format!("http://{}", self.server().local_addr());
            self.runtime
                .block_on(
                    tonic::transport::Endpoint::from_shared(url)
                        .unwrap()
                        .connect(),
                )
                .unwrap()
        }

        fn server(&self) -> &IngestServer {
            self.server.as_ref().unwrap()
        }

        fn push(&self, messages: Vec<pb::TrajectoryChunk>) -> Result<u64, Status> {
            let mut client = self.client();
            self.runtime
                .block_on(client.push_chunks(tokio_stream::iter(messages)))
                .map(|r| r.into_inner().chunks_forwarded)
        }
    }

    impl Drop for Fixture {
        fn drop(&mut self) {
            if let Some(server) = self.server.take() {
                server.shutdown_blocking(self.runtime.handle()).unwrap();
            }
        }
    }

    #[test]
    fn a_chunk_over_grpc_is_accepted_and_equals_the_shared_memory_one() {
        let mut f = Fixture::new("equal");
        let layout = ChunkLayout::new(dims()).unwrap();
        let data = payload(&layout);
        let actor_node = TransportNode::create(&f.node_for_actor, 2, "actor-0").unwrap();
        let mut publisher = TrajectoryPublisher::create(&actor_node, 0, dims()).unwrap();
        let summary = EpisodeSummary {
            episodes: 1,
            successes: 1,
            collision_steps: 0,
            return_sum: 8.25,
            length_sum: 17,
        };
        publisher
            .publish_chunk(pegmarl_transport::OutgoingChunk {
                steps_per_env: 3,
                payload: &data,
                policy_version: 0,
                flags: ChunkFlags::END_OF_SHARE,
                summary,
            })
            .unwrap();
        let shared = f.endpoint.recv_timeout(PATIENCE).unwrap().unwrap();
        assert_eq!(shared.route(), ChunkRoute::SharedMemory);
        let shared_header = *shared.header();
        let shared_sections: Vec<Vec<f32>> = Section::ALL
            .iter()
            .map(|&s| shared.view().sections().get(s).to_vec())
            .collect();
        drop(shared);

        // The same header bytes and payload over the gRPC stream.
        let forwarded = f.push(vec![encode_chunk(&shared_header, &data)]).unwrap();
        assert_eq!(forwarded, 1);
        let remote = f.endpoint.recv_timeout(PATIENCE).unwrap().unwrap();
        assert_eq!(remote.route(), ChunkRoute::Remote);
        assert_eq!(remote.header(), &shared_header);
        for (section, values) in Section::ALL.iter().zip(&shared_sections) {
            assert_eq!(
                remote.view().sections().get(*section),
                &values[..],
                "section {section}"
            );
        }
        let c = f.endpoint.trajectories().counters();
        assert_eq!((c.received, c.remote, c.accepted), (2, 1, 2));
        assert_eq!(c.per_actor[&0].restarts, 1, "a new stream for actor 0");
        // The stream ended cleanly (the actor stopped): its leave notice came with it.
        assert_eq!(f.endpoint.trajectories_mut().take_departed(), vec![0]);
    }

    /// Health and reflection are served on the ingest's port (without the token, like on the
    /// discriminator's): SERVING for the ingest, and reflection lists it.
    #[test]
    fn the_ingest_serves_health_and_reflection_without_the_token() {
        use tonic_health::pb::health_check_response::ServingStatus;
        use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};
        let f = Fixture::with_token("health", Some("s3cret"));
        let mut health = HealthClient::new(f.channel());
        let status = f
            .runtime
            .block_on(health.check(HealthCheckRequest {
                service: "pegmarl.learner.v1.TrajectoryIngest".to_owned(),
            }))
            .unwrap()
            .into_inner()
            .status;
        assert_eq!(status, ServingStatus::Serving as i32);
    }

    #[test]
    fn with_a_token_only_calls_that_carry_it_are_served() {
        use pegmarl_proto::auth::AttachBearer;
        let f = Fixture::with_token("token", Some("s3cret"));
        // Without the token, and with a wrong one: UNAUTHENTICATED on both RPCs.
        for token in [None, Some("wrong")] {
            let mut client = TrajectoryIngestClient::with_interceptor(
                f.channel(),
                AttachBearer::new(token).unwrap(),
            );
            let push = f
                .runtime
                .block_on(client.push_chunks(tokio_stream::iter(Vec::new())))
                .unwrap_err();
            assert_eq!(
                push.code(),
                tonic::Code::Unauthenticated,
                "{token:?}: {push}"
            );
            let sub = f
                .runtime
                .block_on(client.subscribe_policy(pb::SubscribePolicyRequest { actor_id: 0 }))
                .unwrap_err();
            assert_eq!(sub.code(), tonic::Code::Unauthenticated, "{token:?}: {sub}");
        }
        assert_eq!(f.server().counters().streams.load(Ordering::Relaxed), 0);
        // With it, the calls go through.
        let mut client = TrajectoryIngestClient::with_interceptor(
            f.channel(),
            AttachBearer::new(Some("s3cret")).unwrap(),
        );
        let forwarded = f
            .runtime
            .block_on(client.push_chunks(tokio_stream::iter(Vec::new())))
            .unwrap()
            .into_inner()
            .chunks_forwarded;
        assert_eq!(forwarded, 0);
        assert_eq!(f.server().counters().streams.load(Ordering::Relaxed), 1);
        f.runtime
            .block_on(client.subscribe_policy(pb::SubscribePolicyRequest { actor_id: 0 }))
            .unwrap();
    }

    /// A live stream owns its actor id: a second stream stamping the same id is refused with
    /// FAILED_PRECONDITION (counted) while the first goes on; once the first ends, the id is free.
    #[test]
    fn a_second_stream_claiming_a_live_actor_id_is_refused_while_the_first_keeps_its_share() {
        let mut f = Fixture::new("owner");
        let layout = ChunkLayout::new(dims()).unwrap();
        let chunk = |sequence| share_message(&layout, 1, sequence);
        // The real actor's stream stays open between its chunks.
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let mut client = f.client();
        let live = f.runtime.spawn(async move {
            client
                .push_chunks(tokio_stream::wrappers::ReceiverStream::new(rx))
                .await
        });
        tx.blocking_send(chunk(0)).unwrap();
        drop(f.endpoint.recv_timeout(PATIENCE).unwrap().unwrap());

        let forged = f.push(vec![chunk(1)]).unwrap_err();
        assert_eq!(forged.code(), tonic::Code::FailedPrecondition, "{forged:?}");
        assert!(
            forged
                .message()
                .contains("actor id 1 is held by a live stream"),
            "{forged:?}"
        );
        assert_eq!(
            f.server()
                .counters()
                .refused_streams
                .load(Ordering::Relaxed),
            1
        );

        // The real actor's next chunk is taken as before.
        tx.blocking_send(chunk(1)).unwrap();
        let next = f.endpoint.recv_timeout(PATIENCE).unwrap().unwrap();
        assert_eq!(next.header().sequence, 1);
        drop(next);
        drop(tx);
        let done = f.runtime.block_on(live).unwrap().unwrap();
        assert_eq!(done.into_inner().chunks_forwarded, 2);
        // Its stream ended: the id is free for a restarted actor.
        assert_eq!(f.push(vec![chunk(0)]).unwrap(), 1);
    }

    #[test]
    fn chunk_streams_beyond_the_cap_are_refused_before_a_message_is_read() {
        let mut f = Fixture::new("cap");
        let layout = ChunkLayout::new(dims()).unwrap();
        let chunk = |actor| share_message(&layout, actor, 0);
        // The fixture's cap is 4: four actors' streams stay open, each proven admitted by its
        // first chunk reaching the receiver.
        let mut open = Vec::new();
        for actor in 0..4 {
            let (tx, rx) = tokio::sync::mpsc::channel(1);
            let mut client = f.client();
            let task = f.runtime.spawn(async move {
                client
                    .push_chunks(tokio_stream::wrappers::ReceiverStream::new(rx))
                    .await
            });
            tx.blocking_send(chunk(actor)).unwrap();
            drop(f.endpoint.recv_timeout(PATIENCE).unwrap().unwrap());
            open.push((tx, task));
        }
        let refused = f.push(vec![chunk(0)]).unwrap_err();
        assert_eq!(
            refused.code(),
            tonic::Code::ResourceExhausted,
            "{refused:?}"
        );
        assert!(
            refused.message().contains("at most 4 chunk streams"),
            "{refused:?}"
        );
        let counters = f.server().counters().summary();
        assert_eq!(
            (counters.over_capacity_streams, counters.forwarded),
            (1, 4),
            "the refused stream's chunk was never read: {counters:?}"
        );
        // A stream that ends frees its slot.
        let (tx, task) = open.pop().unwrap();
        drop(tx);
        assert_eq!(
            f.runtime
                .block_on(task)
                .unwrap()
                .unwrap()
                .into_inner()
                .chunks_forwarded,
            1
        );
        assert_eq!(f.push(vec![chunk(3)]).unwrap(), 1);
        drop(open);
    }

    #[test]
    fn undecodable_and_oversized_messages_end_their_stream_and_are_counted() {
        let f = Fixture::new("undecodable");
        let limit = f.server().max_message_bytes();
        let path = tonic::codegen::http::uri::PathAndQuery::from_static(
            "/pegmarl.learner.v1.TrajectoryIngest/PushChunks",
        );
        let send = |body: Vec<u8>| {
            let path = path.clone();
            let channel = f.channel();
            f.runtime.block_on(async {
                let mut grpc = tonic::client::Grpc::new(channel);
                grpc.ready().await.unwrap();
                grpc.client_streaming(
                    tonic::Request::new(tokio_stream::iter(vec![body])),
                    path,
                    pegmarl_proto::codec::RawBytesCodec,
                )
                .await
                .unwrap_err()
            })
        };
        // Field 1 with wire type 7, which does not exist.
        let undecodable = send(vec![0x0f, 0xff, 0xff]);
        assert_eq!(
            undecodable.code(),
            tonic::Code::InvalidArgument,
            "{undecodable:?}"
        );
        let oversized = send(vec![0; limit + 1]);
        assert_eq!(oversized.code(), tonic::Code::OutOfRange, "{oversized:?}");
        let counters = f.server().counters().summary();
        assert_eq!(
            (
                counters.undecodable,
                counters.over_limit,
                counters.malformed,
                counters.forwarded
            ),
            (1, 1, 0, 0),
            "{counters:?}"
        );
    }

    #[test]
    fn bad_chunks_are_rejected_counted_and_the_stream_keeps_working() {
        let mut f = Fixture::new("bad");
        let layout = ChunkLayout::new(dims()).unwrap();
        let header = |sequence| share_header(&layout, 1, sequence);
        let mut wrong_version = header(0);
        wrong_version.layout_version = 9;
        let wrong_dims_layout = ChunkLayout::new(ChunkDims {
            obs_dim: 9,
            ..dims()
        })
        .unwrap();
        let mut wrong_dims = ChunkHeader::for_chunk(
            pegmarl_transport::run_id_hash("ingest-test"),
            1,
            1,
            0,
            ChunkFlags::END_OF_SHARE,
            &wrong_dims_layout,
            one_episode(),
        );
        wrong_dims.obs_dim = 9;
        let forwarded = f
            .push(vec![
                encode_chunk(&wrong_version, &payload(&layout)),
                encode_chunk(&wrong_dims, &payload(&wrong_dims_layout)),
                encode_chunk(&header(2), &payload(&layout)),
            ])
            .unwrap();
        assert_eq!(forwarded, 3, "the stream went on after both bad chunks");
        let good = f.endpoint.recv_timeout(PATIENCE).unwrap().unwrap();
        assert_eq!(good.header().sequence, 2);
        drop(good);
        let c = f.endpoint.trajectories().counters();
        assert_eq!((c.received, c.accepted), (3, 1));
        assert_eq!(c.rejected(RejectKind::WrongLayoutVersion), 1);
        assert_eq!(c.rejected(RejectKind::DimsMismatch), 1);
        assert!(
            f.endpoint
                .trajectories()
                .last_rejection()
                .unwrap()
                .to_string()
                .contains("field = obs_dim")
        );

        // A message that is no chunk at all ends its stream with INVALID_ARGUMENT naming
        // the field; the service keeps serving new streams.
        let mut short = encode_chunk(&header(3), &payload(&layout));
        short.header = short.header.slice(..100);
        let status = f.push(vec![short]).unwrap_err();
        assert_eq!(status.code(), tonic::Code::InvalidArgument);
        assert!(status.message().contains("field = header"), "{status:?}");
        assert_eq!(f.server().counters().malformed.load(Ordering::Relaxed), 1);
        assert_eq!(
            f.push(vec![encode_chunk(&header(3), &payload(&layout))])
                .unwrap(),
            1
        );
        assert_eq!(
            f.endpoint
                .recv_timeout(PATIENCE)
                .unwrap()
                .unwrap()
                .header()
                .sequence,
            3
        );
    }

    #[test]
    fn an_actor_whose_stream_breaks_rejoins_on_a_new_stream() {
        let mut f = Fixture::new("rejoin");
        let layout = ChunkLayout::new(dims()).unwrap();
        let header = |sequence| share_header(&layout, 2, sequence);
        // A stream that delivers one chunk, then dies without ending (the actor was killed).
        let (tx, rx) = mpsc::channel(1);
        let mut client = f.client();
        let call = f
            .runtime
            .spawn(async move { client.push_chunks(ReceiverStream::new(rx)).await });
        f.runtime
            .block_on(tx.send(encode_chunk(&header(0), &payload(&layout))))
            .unwrap();
        let first = f.endpoint.recv_timeout(PATIENCE).unwrap().unwrap();
        assert_eq!(first.header().sequence, 0);
        drop(first);
        call.abort();
        drop(tx);
        // The restarted actor numbers its chunks from 0 again, on a new stream. Until the server
        // has seen the dead stream end, that stream still holds the id and the new one is
        // refused; the actor retries, as a real one does.
        let deadline = std::time::Instant::now() + PATIENCE;
        let forwarded = loop {
            match f.push(vec![
                encode_chunk(&header(0), &payload(&layout)),
                encode_chunk(&header(1), &payload(&layout)),
            ]) {
                Ok(n) => break n,
                Err(s)
                    if s.code() == tonic::Code::FailedPrecondition
                        && std::time::Instant::now() < deadline =>
                {
                    std::thread::yield_now()
                }
                Err(s) => panic!("{s:?}"),
            }
        };
        assert_eq!(forwarded, 2);
        for sequence in [0, 1] {
            let chunk = f.endpoint.recv_timeout(PATIENCE).unwrap().unwrap();
            assert_eq!(chunk.header().sequence, sequence);
        }
        let a = &f.endpoint.trajectories().counters().per_actor[&2];
        assert_eq!((a.accepted, a.restarts, a.sequence_gaps), (3, 1, 0));
        let streams = f.server().counters().streams.load(Ordering::Relaxed);
        let refused = f
            .server()
            .counters()
            .refused_streams
            .load(Ordering::Relaxed);
        assert_eq!(
            streams,
            2 + refused,
            "one live stream, then the restarted actor's"
        );
    }

    /// The message limit is sized from the run, not the configured 64 MiB: a message just over
    /// it is refused from its length prefix (before its body is allocated), the largest valid
    /// chunk still passes.
    #[test]
    fn the_message_limit_is_the_runs_largest_chunk_plus_headroom() {
        let f = Fixture::new("sized");
        let layout = ChunkLayout::new(dims()).unwrap();
        let limit = f.server().max_message_bytes();
        assert_eq!(
            limit,
            chunk_message_bytes(layout.total_len()) + MESSAGE_HEADROOM_BYTES
        );
        assert!(limit < 1 << 20, "below the configured limit: {limit}");
        assert_eq!(f.push(vec![share_message(&layout, 0, 0)]).unwrap(), 1);
        let too_big = pb::TrajectoryChunk {
            header: Bytes::copy_from_slice(&share_header(&layout, 0, 0).to_le_bytes()),
            payload: Bytes::from(vec![0u8; limit]),
        };
        let refused = f.push(vec![too_big]).unwrap_err();
        assert!(
            matches!(
                refused.code(),
                tonic::Code::OutOfRange | tonic::Code::ResourceExhausted
            ),
            "{refused:?}"
        );
    }

    #[test]
    fn a_message_limit_below_the_largest_chunk_is_refused_at_start() {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        let config = transport("limit");
        let _release = pegmarl_transport::DomainRelease::new(&config);
        let node = TransportNode::create(&config, 1, "learner").unwrap();
        let mut endpoint = endpoint(&node);
        let payload_len = ChunkLayout::new(dims()).unwrap().total_len();
        let needed = chunk_message_bytes(payload_len);
        let start = |limit: usize, endpoint: &mut LearnerEndpoint| {
            let listener = runtime.block_on(TcpListener::bind("127.0.0.1:0")).unwrap();
            IngestServer::start(
                runtime.handle(),
                listener,
                endpoint.open_remote_inbox(1).unwrap(),
                node.run_id_hash(),
                payload_len,
                NUM_PARAMS,
                IngestOptions {
                    max_message_bytes: limit,
                    token: None,
                    tls: TlsConfig::default(),
                    max_chunk_streams: 4,
                    max_connections: 16,
                },
            )
        };
        let err = match start(needed - 1, &mut endpoint) {
            Err(IngestStartError::MessageLimit(err)) => err,
            other => panic!("expected a message limit error, got {:?}", other.err()),
        };
        assert_eq!(
            (err.what, err.needed, err.limit),
            ("chunk", needed, needed - 1)
        );
        assert!(
            err.to_string().contains("transport.grpc_max_message_bytes"),
            "{err}"
        );
        let server = start(needed, &mut endpoint).unwrap();
        server.shutdown_blocking(runtime.handle()).unwrap();
    }

    #[test]
    fn policy_subscribers_get_the_latest_weights_then_every_new_version() {
        let f = Fixture::new("policy");
        let run_hash = pegmarl_transport::run_id_hash("ingest-test");
        f.server()
            .publish_policy(0, &[0.5; NUM_PARAMS], &Demand::default());
        f.server()
            .publish_policy(1, &[1.5; NUM_PARAMS], &Demand::default());
        let mut client = f.client();
        let mut stream = f
            .runtime
            .block_on(client.subscribe_policy(pb::SubscribePolicyRequest { actor_id: 3 }))
            .unwrap()
            .into_inner();
        let mut next = || {
            let message = f
                .runtime
                .block_on(async { tokio::time::timeout(PATIENCE, stream.message()).await })
                .unwrap()
                .unwrap()
                .unwrap();
            let header = PolicyHeader::from_le_bytes(&message.header).unwrap();
            let mut weights = Vec::new();
            assert!(payload_from_le_bytes(&message.weights, &mut weights));
            check_policy(&header, &weights, run_hash, NUM_PARAMS).unwrap();
            (header.policy_version, weights[0])
        };
        assert_eq!(next(), (1, 1.5), "the latest version first");
        f.server()
            .publish_policy(2, &[2.5; NUM_PARAMS], &Demand::default());
        assert_eq!(next(), (2, 2.5));
        f.server()
            .publish_policy(3, &[3.5; NUM_PARAMS], &Demand::default());
        assert_eq!(next(), (3, 3.5));
    }
}
