//! PegMARL rollout actor process.
//!
//! An actor steps `actors.envs_per_actor` environments with the latest policy it received over
//! iceoryx2 (or, from another host, over the learner's gRPC stream: [`grpc`]), and publishes
//! the chunks the learner asks of it for each policy version (the weights' `Demand`), each a
//! trajectory chunk tagged with the version that produced it (DESIGN §4, on-policy sync). It
//! blocks on iceoryx2 WaitSets — never polls — and may join (or rejoin after a crash) a running
//! learner at any time: the policy service keeps the latest weights for late subscribers.
//!
//! `src/main.rs` only parses the command line, sets up tracing and signals, and calls [`run`].
#![deny(missing_docs)]

mod actor_loop;
pub mod cli;
pub mod grpc;
pub mod id_lock;
pub mod link;

use actor_loop::{ActorLoop, Delivery};
pub use link::{Link, LinkError};
use pegmarl_core::config::{ConfigError, ValidConfig};
use pegmarl_core::env::EnvError;
use pegmarl_core::policy::PolicyWeightsError;
use pegmarl_transport::{LayoutError, TransportError};
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Why the actor stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// The configuration was rejected.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The actor id is not below `actors.max` (which defaults to `actors.count`).
    #[error(
        "actor id {id} is out of range: ids are 0..actors.max = {max} (actors.max defaults to actors.count)"
    )]
    ActorId {
        /// The id given.
        id: u32,
        /// The number of actor ids (`actors.max`).
        max: u32,
    },
    /// Another live actor of the run has this id.
    #[error(transparent)]
    IdTaken(#[from] id_lock::ActorIdError),
    /// The scenario could not be built or stepped.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// Shared memory failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// Publishing a chunk failed (either route).
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The gRPC link to the learner failed.
    #[error(transparent)]
    Grpc(#[from] grpc::GrpcLinkError),
    /// A gRPC link was asked for outside a tokio runtime.
    #[error("transport.learner_grpc needs a tokio runtime")]
    NoRuntime,
    /// The chunk layout could not be built.
    #[error(transparent)]
    Layout(#[from] LayoutError),
    /// The learner's weights do not fit this actor's policy shape.
    #[error("weights from the learner do not fit this actor: {0}")]
    Weights(#[from] PolicyWeightsError),
    /// Every weight vector the learner sent was rejected and none fit: the actor runs another
    /// configuration than the learner.
    #[error(
        "the learner's weights do not fit this actor: {rejected} rejected, none accepted (last: {reason}). This actor runs scenario `{scenario}` (mode {mode}) with {num_params} policy parameters under run id `{run_id}`; start it with the learner's config (for `pegmarl train`, the run directory's config.toml)"
    )]
    WeightsNeverFit {
        /// Weight vectors rejected.
        rejected: u64,
        /// Why the last one was.
        reason: String,
        /// The actor's scenario.
        scenario: String,
        /// The actor's mode.
        mode: String,
        /// Parameters of the actor's policies (all agents).
        num_params: usize,
        /// The actor's run id.
        run_id: String,
    },
    /// The blocking worker thread panicked or was cancelled.
    #[error("actor worker thread failed: {0}")]
    Worker(String),
}

/// What an actor did before it stopped.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ActorReport {
    /// Chunks delivered to the learner.
    pub chunks_published: u64,
    /// Environment steps collected and delivered.
    pub env_steps: u64,
    /// Last policy version used.
    pub last_policy_version: Option<u64>,
    /// The learner finished the run (its final weights came): why the actor ended, when it
    /// did not stop on a signal.
    pub run_finished: bool,
    /// The link's publishing counters (undelivered and timed-out sends, retries, waits).
    pub publisher: pegmarl_transport::PublisherCounters,
    /// Weight vectors received, accepted and rejected.
    pub weights: pegmarl_transport::PolicyCounters,
}

/// Runs actor `actor_id` until `shutdown` resolves or the transport fails.
pub async fn run(
    config: ValidConfig,
    actor_id: u32,
    shutdown: impl Future<Output = ()>,
) -> Result<ActorReport, ActorError> {
    let stop = Arc::new(AtomicBool::new(false));
    let worker = {
        let stop = stop.clone();
        let handle = tokio::runtime::Handle::current();
        tokio::task::spawn_blocking(move || run_blocking(&config, actor_id, &stop, Some(&handle)))
    };
    tokio::pin!(worker);
    tokio::select! {
        result = &mut worker => result.map_err(|e| ActorError::Worker(e.to_string()))?,
        () = shutdown => {
            stop.store(true, Ordering::Relaxed);
            worker.await.map_err(|e| ActorError::Worker(e.to_string()))?
        }
    }
}

/// The actor loop on the calling thread (outside the runtime); returns when `stop` is set.
/// `runtime` drives the gRPC link when `transport.learner_grpc` is set.
pub fn run_blocking(
    config: &ValidConfig,
    actor_id: u32,
    stop: &AtomicBool,
    runtime: Option<&tokio::runtime::Handle>,
) -> Result<ActorReport, ActorError> {
    let report = run_loop(config, actor_id, stop, runtime);
    // The actor's node is gone now: if it was the run's last, its shared memory goes too.
    pegmarl_transport::release_if_last(&config.transport);
    report
}

/// The actor's loop until stopped or the run ended; its report.
fn run_loop(
    config: &ValidConfig,
    actor_id: u32,
    stop: &AtomicBool,
    runtime: Option<&tokio::runtime::Handle>,
) -> Result<ActorReport, ActorError> {
    let mut actor = ActorLoop::start(config, actor_id, runtime)?;
    while !stop.load(Ordering::Relaxed) {
        let Some(stamp) = actor.wait_for_weights()? else {
            continue;
        };
        if stamp.is_final() {
            actor.report.run_finished = true;
            break;
        }
        // The chunks asked of this actor with these weights, until newer weights (or a new
        // split of these) come.
        while actor.owes_chunk() && !stop.load(Ordering::Relaxed) {
            actor.collect()?;
            match actor.deliver(stamp.version, stop)? {
                Delivery::Taken => actor.delivered(stamp),
                Delivery::Stopped => break,
                Delivery::RunFinished => {
                    actor.report.run_finished = true;
                    return Ok(actor.finish());
                }
            }
            if actor.newer_weights_here()? {
                break;
            }
        }
    }
    Ok(actor.finish())
}
