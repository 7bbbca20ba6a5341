//! How an actor reaches its learner: iceoryx2 shared memory on the same host (the default), or
//! the learner's gRPC ingest service from another host (`transport.learner_grpc`). The actor
//! loop is the same for both; only where weights come from and chunks go differs.

use crate::grpc::{GrpcLink, GrpcLinkError};
use pegmarl_core::config::RunConfig;
use pegmarl_transport::{
    ChunkDims, OutgoingChunk, PolicyCounters, PolicyStamp, PolicySubscriber, PublisherCounters,
    TrajectoryPublisher, TransportError, TransportNode,
};
use std::time::Duration;

/// A publish that failed; [`LinkError::is_retryable`] says whether to send the same chunk again.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Shared memory failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The gRPC link failed.
    #[error(transparent)]
    Grpc(#[from] GrpcLinkError),
}

impl LinkError {
    /// Whether publishing the same data again may succeed.
    pub fn is_retryable(&self) -> bool {
        match self {
            LinkError::Transport(e) => e.is_retryable(),
            LinkError::Grpc(e) => e.is_retryable(),
        }
    }
}

/// Same host: the iceoryx2 ports of an actor.
#[derive(Debug)]
pub struct SharedMemoryLink {
    /// Weights in.
    subscriber: PolicySubscriber,
    /// Chunks out.
    publisher: TrajectoryPublisher,
    /// Weight vector length (to subscribe again).
    num_params: usize,
    /// Counters of the subscribers replaced by [`Link::resubscribe`].
    earlier: PolicyCounters,
    /// The process's node; must outlive the ports above (declared last, dropped last).
    node: TransportNode,
}

/// The actor's end of the chunk and weight streams.
#[derive(Debug)]
pub enum Link {
    /// Same host: iceoryx2 services of the run.
    SharedMemory(Box<SharedMemoryLink>),
    /// Another host: the learner's gRPC ingest service.
    Grpc(Box<GrpcLink>),
}

impl Link {
    /// Opens the link `config` asks for: gRPC when `transport.learner_grpc` is set, otherwise
    /// shared memory. gRPC needs a tokio runtime (`Handle::try_current`).
    pub fn open(
        config: &RunConfig,
        actor_id: u32,
        max_dims: ChunkDims,
        num_params: usize,
        runtime: Option<&tokio::runtime::Handle>,
    ) -> Result<Link, crate::ActorError> {
        if let Some(url) = &config.transport.learner_grpc {
            let handle = runtime.ok_or(crate::ActorError::NoRuntime)?;
            let link = GrpcLink::connect(
                handle,
                &config.transport,
                url,
                actor_id,
                max_dims,
                num_params,
            )?;
            return Ok(Link::Grpc(Box::new(link)));
        }
        let node = TransportNode::create(
            &config.transport,
            config.actors.max_ids(),
            &format!("actor-{actor_id}"),
        )?;
        let subscriber = PolicySubscriber::create(&node, num_params)?;
        let publisher = TrajectoryPublisher::create(&node, actor_id, max_dims)?;
        Ok(Link::SharedMemory(Box::new(SharedMemoryLink {
            subscriber,
            publisher,
            num_params,
            earlier: PolicyCounters::default(),
            node,
        })))
    }

    /// Which route, for logs.
    pub fn route(&self) -> &'static str {
        match self {
            Link::SharedMemory(_) => "iceoryx2",
            Link::Grpc(_) => "grpc",
        }
    }

    /// Blocks until weights newer than `last` ([`PolicyStamp::is_newer_than`]) are here or
    /// `timeout` passed: their stamp, the chunks the learner asks for with them, and values.
    pub fn wait_for_newer(
        &mut self,
        last: Option<&PolicyStamp>,
        timeout: Duration,
    ) -> Result<Option<crate::grpc::NewWeights<'_>>, LinkError> {
        match self {
            Link::SharedMemory(shm) => Ok(shm
                .subscriber
                .wait_for_newer(last, timeout)?
                .map(|view| (view.stamp(), &view.header().demand, view.weights()))),
            Link::Grpc(link) => Ok(link.wait_for_newer(last, timeout)?),
        }
    }

    /// After a chunk found no learner: blocks until a learner publishes weights (a restarted one
    /// does right after subscribing) or `timeout` passed, instead of retrying in a loop. The
    /// gRPC link's publish already waits for its stream, so there it returns at once.
    pub fn wait_for_learner(&mut self, timeout: Duration) -> Result<(), TransportError> {
        match self {
            Link::SharedMemory(shm) => shm.subscriber.wait_for_learner(timeout),
            Link::Grpc(_) => Ok(()),
        }
    }

    /// Subscribes to the weights again: shared memory needs a new join announcement for the
    /// learner to answer; the gRPC link re-subscribes on its own whenever its stream ends, so
    /// there is nothing to do. Whether it subscribed again.
    pub fn resubscribe(&mut self) -> Result<bool, TransportError> {
        match self {
            Link::SharedMemory(shm) => {
                let old = std::mem::replace(
                    &mut shm.subscriber,
                    PolicySubscriber::create(&shm.node, shm.num_params)?,
                );
                shm.earlier = shm.earlier.then(old.counters());
                Ok(true)
            }
            Link::Grpc(_) => Ok(false),
        }
    }

    /// Publishing counters on either route: on gRPC, `connect_retries` counts push streams
    /// opened after the first and `backpressure_waits` is 0 (HTTP/2 flow control waits inside
    /// the send).
    pub fn publisher_counters(&self) -> PublisherCounters {
        match self {
            Link::SharedMemory(shm) => shm.publisher.counters(),
            Link::Grpc(link) => {
                let c = link.counters();
                PublisherCounters {
                    published: c.published,
                    not_delivered: c.not_delivered,
                    timed_out: c.timed_out,
                    connect_retries: c.streams_opened.saturating_sub(1),
                    backpressure_waits: 0,
                }
            }
        }
    }

    /// Weights received, accepted and rejected on either route (with the last reason).
    pub fn policy_counters(&self) -> PolicyCounters {
        match self {
            Link::SharedMemory(shm) => shm.earlier.then(shm.subscriber.counters()),
            Link::Grpc(link) => link.policy_counters(),
        }
    }

    /// Publishes one chunk; its sequence number.
    pub fn publish(&mut self, chunk: OutgoingChunk<'_>) -> Result<u64, LinkError> {
        match self {
            Link::SharedMemory(shm) => Ok(shm.publisher.publish_chunk(chunk)?),
            Link::Grpc(link) => Ok(link.publish(chunk)?),
        }
    }

    /// Chunks delivered so far.
    pub fn published(&self) -> u64 {
        match self {
            Link::SharedMemory(shm) => shm.publisher.counters().published,
            Link::Grpc(link) => link.counters().published,
        }
    }

    /// Closes the link: on shared memory the learner is told this actor leaves (it asks no
    /// more chunks of it); a gRPC push stream is ended cleanly so the learner has every chunk.
    pub fn close(self) {
        match self {
            Link::SharedMemory(shm) => shm.publisher.announce_leaving(),
            Link::Grpc(link) => {
                link.close();
            }
        }
    }
}
