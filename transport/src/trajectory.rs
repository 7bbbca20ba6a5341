//! `pegmarl/<run-id>/trajectories`: actors publish chunks, the learner receives and validates
//! them.
//!
//! The stream is lossless: safe overflow is off, so a full learner queue makes the actor's
//! `send` wait (backpressure) instead of overwriting a chunk; the wait is bounded by
//! `send_timeout_ms`, after which the send fails with a retryable error. A send that reaches
//! no subscriber is an error too, and neither failure advances the sequence number, so the
//! learner sees contiguous sequences from every actor. The actor copies each chunk once from
//! its own buffer into shared memory, so a failed send can be repeated with the same data;
//! the learner reads chunks in place (zero copy). The shared memory of each publisher is
//! sized once for its largest chunk with a static allocation strategy, so no chunk is ever
//! reallocated (iceoryx2 may drop samples when it reallocates a data segment).

use super::Ipc;
use super::chunk::{
    ChunkDims, ChunkFlags, ChunkHeader, ChunkLayout, ChunkRejected, ChunkView, EpisodeSummary,
    ExpectedChunks, OutgoingChunk, header_is_ours,
};
use super::counters::{PublisherCounters, ReceiverCounters};
use super::error::TransportError;
use super::node::{TransportNode, service_name};
use super::remote::{RemoteChunk, RemoteChunkSender};
use super::wake::{
    Direction, Waker, deadline_after, event_service, learner_events, notifier, notify, remaining,
};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo, SendError};
use iceoryx2::prelude::{AllocationStrategy, BackpressureStrategy, PortFactory as _};
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use pegmarl_core::env::ValueBounds;
use std::collections::BTreeMap;
use std::ops::RangeInclusive;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// First pause before re-sending to a subscribed but not yet connected learner.
const CONNECT_PAUSE_MIN: Duration = Duration::from_micros(50);
/// Longest such pause; the learner connects on its next receive, so this bounds the delay.
const CONNECT_PAUSE_MAX: Duration = Duration::from_millis(5);

type ChunkService = PortFactory<Ipc, [f32], ChunkHeader>;

/// Opens (or creates) the trajectory service with the settings both sides agree on.
fn trajectory_service(node: &TransportNode) -> Result<(ChunkService, String), TransportError> {
    let name = node.names().trajectories.clone();
    let config = node.config();
    let factory = node
        .node()
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<[f32]>()
        .user_header::<ChunkHeader>()
        .enable_safe_overflow(false)
        .history_size(0)
        .subscriber_max_buffer_size(config.learner_queue_chunks)
        .subscriber_max_borrowed_samples(config.learner_max_borrowed_chunks)
        .max_publishers(node.max_actors())
        // One learner per run: a second one fails to subscribe instead of splitting the
        // stream; a restarted learner first cleans up its dead predecessor.
        .max_subscribers(1)
        .max_nodes(node.max_actors() + 2)
        .open_or_create()
        .map_err(|e| TransportError::Service {
            service: name.clone(),
            reason: e.to_string(),
        })?;
    Ok((factory, name))
}

/// An actor's end of the trajectory stream.
#[derive(Debug)]
pub struct TrajectoryPublisher {
    publisher: Publisher<Ipc, [f32], ChunkHeader>,
    notifier: Notifier<Ipc>,
    service_factory: ChunkService,
    _event_service: EventFactory<Ipc>,
    service: String,
    event_service: String,
    run_id_hash: u64,
    actor_id: u32,
    max_dims: ChunkDims,
    send_timeout: Duration,
    counters: PublisherCounters,
    /// Deliveries that found the learner's queue full; counted by the backpressure handler,
    /// which iceoryx2 owns (hence shared).
    backpressure_waits: Arc<AtomicU64>,
}

impl TrajectoryPublisher {
    /// Tells the learner that this actor stops on purpose, so it asks no more chunks of it
    /// (instead of waiting `transport.actor_timeout_ms` for them). A lost notice only costs
    /// that wait.
    pub fn announce_leaving(&self) {
        let event = learner_events::ACTOR_LEFT_BASE + self.actor_id as usize;
        if let Err(e) = notify(&self.notifier, event, &self.event_service) {
            tracing::warn!(actor = self.actor_id, "leave notice lost: {e}");
        }
    }

    /// Creates the publisher for `actor_id`; `max_dims.steps_per_env` is the largest chunk it
    /// will ever send, and its shared memory is sized for exactly that.
    pub fn create(
        node: &TransportNode,
        actor_id: u32,
        max_dims: ChunkDims,
    ) -> Result<TrajectoryPublisher, TransportError> {
        let max_layout = ChunkLayout::new(max_dims)?;
        let (factory, service) = trajectory_service(node)?;
        let send_timeout = Duration::from_millis(node.config().send_timeout_ms);
        let backpressure_waits = Arc::new(AtomicU64::new(0));
        let waits = Arc::clone(&backpressure_waits);
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(max_layout.total_len())
            .allocation_strategy(AllocationStrategy::Static)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                // Called once per retry; the first call of a delivery marks one wait.
                if info.retries == 0 {
                    waits.fetch_add(1, Ordering::Relaxed);
                }
                if info.elapsed_time >= send_timeout {
                    BackpressureAction::DiscardDataAndFail
                } else {
                    BackpressureAction::Retry
                }
            })
            .create()
            .map_err(|e| TransportError::Port {
                port: "publisher",
                service: service.clone(),
                reason: e.to_string(),
            })?;
        let (event_factory, event_service) = event_service(node, Direction::ToLearner)?;
        let notifier = notifier(&event_factory, &event_service)?;
        Ok(TrajectoryPublisher {
            publisher,
            notifier,
            service_factory: factory,
            _event_service: event_factory,
            service,
            event_service,
            run_id_hash: node.run_id_hash(),
            actor_id,
            max_dims,
            send_timeout,
            counters: PublisherCounters::default(),
            backpressure_waits,
        })
    }

    /// The actor id written into every header.
    pub fn actor_id(&self) -> u32 {
        self.actor_id
    }

    /// The dims of the largest chunk this publisher can send.
    pub fn max_dims(&self) -> ChunkDims {
        self.max_dims
    }

    /// Publishing counters.
    pub fn counters(&self) -> PublisherCounters {
        PublisherCounters {
            backpressure_waits: self.backpressure_waits.load(Ordering::Relaxed),
            ..self.counters.clone()
        }
    }

    fn layout_for(&self, steps_per_env: u32) -> Result<ChunkLayout, TransportError> {
        if steps_per_env > self.max_dims.steps_per_env {
            return Err(TransportError::ChunkTooLarge {
                steps: steps_per_env,
                max_steps: self.max_dims.steps_per_env,
            });
        }
        Ok(ChunkLayout::new(self.max_dims.with_steps(steps_per_env))?)
    }

    /// Copies `payload` (laid out for `steps_per_env` steps, e.g. by
    /// [`ChunkLayout::sections_mut`]) into shared memory and sends it; returns its sequence
    /// number. The learner then reads it in place.
    ///
    /// The actor keeps its own buffer and pays one copy so that nothing is lost on failure:
    /// after a retryable error ([`TransportError::is_retryable`]) call it again with the same
    /// payload. While a learner is subscribed but has not yet connected to this publisher
    /// (iceoryx2 connects a subscriber to a new publisher on its next receive, and refuses
    /// to block on a full queue until then) the send is repeated with a short, growing pause
    /// for up to `send_timeout_ms`.
    pub fn publish(
        &mut self,
        steps_per_env: u32,
        payload: &[f32],
        policy_version: u64,
        flags: ChunkFlags,
    ) -> Result<u64, TransportError> {
        self.publish_chunk(OutgoingChunk {
            steps_per_env,
            payload,
            policy_version,
            flags,
            summary: EpisodeSummary::default(),
        })
    }

    /// [`Self::publish`] of a whole [`OutgoingChunk`], with the outcomes of the episodes that
    /// ended inside it in its header.
    pub fn publish_chunk(&mut self, chunk: OutgoingChunk<'_>) -> Result<u64, TransportError> {
        let OutgoingChunk {
            steps_per_env,
            payload,
            policy_version,
            flags,
            summary,
        } = chunk;
        let layout = self.layout_for(steps_per_env)?;
        if payload.len() != layout.total_len() {
            return Err(TransportError::PayloadLength {
                expected: layout.total_len(),
                got: payload.len(),
            });
        }
        let start = Instant::now();
        let mut pause = CONNECT_PAUSE_MIN;
        loop {
            let sample = self
                .publisher
                .loan_slice_uninit(layout.total_len())
                .map_err(|e| TransportError::Loan {
                    service: self.service.clone(),
                    reason: e.to_string(),
                })?
                .write_from_slice(payload);
            match self.send_sample(sample, &layout, policy_version, flags, summary) {
                Err(TransportError::NotDelivered { .. })
                    if self
                        .service_factory
                        .dynamic_config()
                        .number_of_subscribers()
                        > 0
                        && start.elapsed() < self.send_timeout =>
                {
                    self.counters.connect_retries += 1;
                    std::thread::sleep(pause);
                    pause = (pause * 2).min(CONNECT_PAUSE_MAX);
                }
                Err(e @ TransportError::NotDelivered { .. }) => {
                    self.counters.not_delivered += 1;
                    return Err(e);
                }
                Err(e @ TransportError::DeliveryTimedOut { .. }) => {
                    self.counters.timed_out += 1;
                    return Err(e);
                }
                result => return result,
            }
        }
    }

    fn send_sample(
        &mut self,
        mut sample: SampleMut<Ipc, [f32], ChunkHeader>,
        layout: &ChunkLayout,
        policy_version: u64,
        flags: ChunkFlags,
        summary: EpisodeSummary,
    ) -> Result<u64, TransportError> {
        let sequence = self.counters.published;
        *sample.user_header_mut() = ChunkHeader::for_chunk(
            self.run_id_hash,
            self.actor_id,
            sequence,
            policy_version,
            flags,
            layout,
            summary,
        );
        match sample.send() {
            Ok(0) => Err(TransportError::NotDelivered {
                service: self.service.clone(),
                sequence,
            }),
            Ok(_) => {
                self.counters.published += 1;
                // The chunk is delivered; a lost wake-up only delays the learner until its
                // next wake, while an error here would make the caller send it twice.
                if let Err(e) = notify(
                    &self.notifier,
                    learner_events::CHUNK_PUBLISHED,
                    &self.event_service,
                ) {
                    tracing::warn!(actor = self.actor_id, sequence, "chunk wake-up lost: {e}");
                }
                Ok(sequence)
            }
            Err(SendError::UnableToDeliver) => Err(TransportError::DeliveryTimedOut {
                service: self.service.clone(),
                sequence,
                waited_ms: self.send_timeout.as_millis() as u64,
            }),
            Err(e) => Err(TransportError::Send {
                service: self.service.clone(),
                reason: e.to_string(),
            }),
        }
    }
}

/// A validated chunk: still in shared memory (zero copy) for a same-host actor, or the owned
/// payload of a remote actor's message. Dropping a shared-memory chunk returns the memory to
/// its actor; the learner may hold at most `learner_max_borrowed_chunks` of those at once.
#[derive(Debug)]
pub struct ReceivedChunk {
    data: ChunkData,
    layout: ChunkLayout,
}

#[derive(Debug)]
enum ChunkData {
    Shared(Sample<Ipc, [f32], ChunkHeader>),
    Remote(RemoteChunk),
}

/// How a chunk reached the learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkRoute {
    /// iceoryx2 shared memory (same host).
    SharedMemory,
    /// The learner's gRPC stream (a remote actor).
    Remote,
}

impl ReceivedChunk {
    /// The header.
    pub fn header(&self) -> &ChunkHeader {
        match &self.data {
            ChunkData::Shared(sample) => sample.user_header(),
            ChunkData::Remote(chunk) => &chunk.header,
        }
    }

    /// How the chunk came.
    pub fn route(&self) -> ChunkRoute {
        match self.data {
            ChunkData::Shared(_) => ChunkRoute::SharedMemory,
            ChunkData::Remote(_) => ChunkRoute::Remote,
        }
    }

    /// The validated view of header and sections.
    pub fn view(&self) -> ChunkView<'_> {
        let payload = match &self.data {
            ChunkData::Shared(sample) => sample.payload(),
            ChunkData::Remote(chunk) => &chunk.payload,
        };
        ChunkView::from_validated(self.header(), self.layout, payload)
    }
}

/// Where the latest chunk of an actor id came from, to tell a restarted actor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Origin {
    Publisher(UniquePublisherId),
    Stream(u64),
}

/// The learner's end of the trajectory stream.
#[derive(Debug)]
pub struct TrajectoryReceiver {
    subscriber: Subscriber<Ipc, [f32], ChunkHeader>,
    waker: Waker,
    _service: ChunkService,
    event_factory: EventFactory<Ipc>,
    service: String,
    event_service: String,
    expected: ExpectedChunks,
    counters: ReceiverCounters,
    origins: BTreeMap<u32, Origin>,
    last_rejection: Option<ChunkRejected>,
    /// Rejections are logged at most [`RejectionLog::PER_SECOND`] a second; every one is counted.
    rejection_log: RejectionLog,
    remote: Option<mpsc::Receiver<RemoteChunk>>,
    /// Actor ids whose leave notice came since [`Self::take_departed`] was last called.
    departed: Vec<u32>,
}

/// A budget for rejection log lines: a flood of bad chunks (one stream can send thousands a
/// second) writes [`RejectionLog::PER_SECOND`] lines a second and one line saying how many more
/// it left out; the counters have them all.
#[derive(Debug)]
struct RejectionLog {
    window: std::time::Instant,
    logged: u32,
    left_out: u64,
}

impl Default for RejectionLog {
    fn default() -> Self {
        RejectionLog {
            window: std::time::Instant::now(),
            logged: 0,
            left_out: 0,
        }
    }
}

impl RejectionLog {
    const PER_SECOND: u32 = 10;

    /// Whether this rejection gets its log line.
    fn allow(&mut self) -> bool {
        if self.window.elapsed() >= Duration::from_secs(1) {
            if self.left_out > 0 {
                tracing::warn!(
                    left_out = self.left_out,
                    "more trajectory chunks rejected than logged (every one is counted by reason)"
                );
            }
            *self = RejectionLog::default();
        }
        if self.logged < Self::PER_SECOND {
            self.logged += 1;
            true
        } else {
            self.left_out += 1;
            false
        }
    }
}

impl TrajectoryReceiver {
    /// Subscribes to the run's trajectories. `dims.steps_per_env` is the largest chunk
    /// accepted; `policy_versions` the versions accepted until [`Self::set_policy_versions`];
    /// `values` the scenario's value ranges ([`ValueBounds::ANY`] only where nothing trains on
    /// the chunks).
    pub fn create(
        node: &TransportNode,
        dims: ChunkDims,
        policy_versions: RangeInclusive<u64>,
        values: ValueBounds,
    ) -> Result<TrajectoryReceiver, TransportError> {
        ChunkLayout::new(dims)?;
        let (factory, service) = trajectory_service(node)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(node.config().learner_queue_chunks)
            .create()
            .map_err(|e| match e {
                // The run's trajectory service takes one subscriber: the learner.
                iceoryx2::port::subscriber::SubscriberCreateError::ExceedsMaxSupportedSubscribers => {
                    TransportError::LearnerRunning {
                        run_id: node.config().run_id.clone(),
                        prefix: node.config().prefix.clone(),
                    }
                }
                e => TransportError::Port {
                    port: "subscriber",
                    service: service.clone(),
                    reason: e.to_string(),
                },
            })?;
        let (event_factory, event_service) = event_service(node, Direction::ToLearner)?;
        let waker = Waker::create(&event_factory, &event_service)?;
        Ok(TrajectoryReceiver {
            subscriber,
            waker,
            _service: factory,
            event_factory,
            service,
            event_service,
            expected: ExpectedChunks {
                run_id_hash: node.run_id_hash(),
                dims,
                policy_versions,
                values,
            },
            counters: ReceiverCounters::for_actors(node.actor_count()),
            origins: BTreeMap::new(),
            last_rejection: None,
            rejection_log: RejectionLog::default(),
            remote: None,
            departed: Vec::new(),
        })
    }

    /// Opens the inbox for chunks of remote actors (see [`RemoteChunkSender`](super::RemoteChunkSender)): what is sent
    /// through the returned sender is validated, counted and handed out by this receiver like
    /// a chunk from shared memory. `capacity` chunks wait at most; further sends wait for
    /// room. Opening it again replaces the previous inbox (its senders then fail).
    pub fn open_remote_inbox(
        &mut self,
        capacity: usize,
    ) -> Result<RemoteChunkSender, TransportError> {
        let (tx, rx) = mpsc::channel(capacity.max(1));
        let notifier = notifier(&self.event_factory, &self.event_service)?;
        self.remote = Some(rx);
        Ok(RemoteChunkSender::new(
            tx,
            notifier,
            self.event_service.clone(),
        ))
    }

    /// Sets the policy versions accepted from now on (on-policy sync: just the current one).
    pub fn set_policy_versions(&mut self, versions: RangeInclusive<u64>) {
        self.expected.policy_versions = versions;
    }

    /// What chunks must look like to be accepted.
    pub fn expected(&self) -> &ExpectedChunks {
        &self.expected
    }

    /// Receive counters.
    pub fn counters(&self) -> &ReceiverCounters {
        &self.counters
    }

    /// The most recent rejection, if any.
    pub fn last_rejection(&self) -> Option<&ChunkRejected> {
        self.last_rejection.as_ref()
    }

    /// Takes queued chunks without blocking until one is accepted; rejected ones are logged,
    /// counted and released. Shared memory is drained first, then the remote inbox. `None`
    /// when both are empty.
    pub fn try_recv(&mut self) -> Result<Option<ReceivedChunk>, TransportError> {
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(sample)) => sample,
                Ok(None) => break,
                Err(e) => {
                    return Err(TransportError::Receive {
                        service: self.service.clone(),
                        reason: e.to_string(),
                    });
                }
            };
            let header = *sample.user_header();
            let origin = Origin::Publisher(sample.origin());
            if let Some(layout) = self.admit(&header, sample.payload(), origin) {
                return Ok(Some(ReceivedChunk {
                    data: ChunkData::Shared(sample),
                    layout,
                }));
            }
        }
        while let Some(chunk) = self.remote.as_mut().and_then(|rx| rx.try_recv().ok()) {
            self.counters.remote += 1;
            let origin = Origin::Stream(chunk.stream_id);
            if let Some(layout) = self.admit(&chunk.header, &chunk.payload, origin) {
                return Ok(Some(ReceivedChunk {
                    data: ChunkData::Remote(chunk),
                    layout,
                }));
            }
        }
        Ok(None)
    }

    /// Validates one received chunk, counts the outcome and logs a rejection; the layout of
    /// an accepted one. The one place where chunks of either route are judged.
    fn admit(
        &mut self,
        header: &ChunkHeader,
        payload: &[f32],
        origin: Origin,
    ) -> Option<ChunkLayout> {
        let identified = header_is_ours(header, self.expected.run_id_hash);
        // Publishers are followed for the run's ids only, so stamped ids cannot grow the map.
        let new_publisher = identified
            && self.counters.is_known(header.actor_id)
            && self.origins.insert(header.actor_id, origin) != Some(origin);
        match ChunkView::parse(header, payload, &self.expected) {
            Ok(view) => {
                let layout = *view.layout();
                self.counters
                    .record(header, identified, new_publisher, Ok(()));
                Some(layout)
            }
            Err(reason) => {
                self.counters
                    .record(header, identified, new_publisher, Err(&reason));
                if self.rejection_log.allow() {
                    tracing::warn!(
                        actor = header.actor_id,
                        sequence = header.sequence,
                        policy_version = header.policy_version,
                        reason = reason.kind().name(),
                        remote = matches!(origin, Origin::Stream(_)),
                        "rejected trajectory chunk: {reason}"
                    );
                }
                self.last_rejection = Some(reason);
                None
            }
        }
    }

    /// Blocks (on a WaitSet, without polling) until a chunk is accepted, an actor's leave
    /// notice came ([`Self::take_departed`]) or `timeout` passed; `Ok(None)` but for a chunk.
    /// Notifications that an actor joined the policy stream are
    /// counted and otherwise ignored here; [`super::LearnerEndpoint::recv_timeout`] answers
    /// them with the latest weights.
    pub fn recv_timeout(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<ReceivedChunk>, TransportError> {
        self.recv_timeout_with(timeout, &mut || Ok(()))
    }

    /// The actor ids that announced they stop ([`TrajectoryPublisher::announce_leaving`])
    /// since the last call, as the waits drained them.
    pub fn take_departed(&mut self) -> Vec<u32> {
        std::mem::take(&mut self.departed)
    }

    /// [`Self::recv_timeout`], calling `on_join` whenever a policy subscriber announced itself.
    pub(crate) fn recv_timeout_with(
        &mut self,
        timeout: Duration,
        on_join: &mut dyn FnMut() -> Result<(), TransportError>,
    ) -> Result<Option<ReceivedChunk>, TransportError> {
        let deadline = deadline_after(timeout);
        loop {
            let mut joins = 0u64;
            let departed = &mut self.departed;
            self.waker.drain(|event| {
                if event == learner_events::POLICY_SUBSCRIBER_JOINED {
                    joins += 1;
                } else if let Some(id) = event.checked_sub(learner_events::ACTOR_LEFT_BASE) {
                    departed.push(id as u32);
                }
            })?;
            if joins > 0 {
                self.counters.policy_joins += joins;
                on_join()?;
            }
            if let Some(chunk) = self.try_recv()? {
                return Ok(Some(chunk));
            }
            if !self.departed.is_empty() {
                // A leave notice ends the wait: the caller re-splits the chunks now.
                return Ok(None);
            }
            let left = remaining(deadline);
            if left.is_zero() {
                return Ok(None);
            }
            self.waker.wait(left)?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::RejectionLog;

    #[test]
    fn a_flood_of_rejections_is_logged_ten_a_second_and_the_rest_counted() {
        let mut log = RejectionLog::default();
        let allowed = (0..10_000).filter(|_| log.allow()).count();
        assert_eq!(allowed, RejectionLog::PER_SECOND as usize);
        assert_eq!(log.left_out, 10_000 - u64::from(RejectionLog::PER_SECOND));
        // A new second starts a new budget.
        log.window -= std::time::Duration::from_secs(1);
        assert!(log.allow());
        assert_eq!((log.logged, log.left_out), (1, 0));
    }
}
