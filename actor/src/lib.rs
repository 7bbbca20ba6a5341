//! PegMARL rollout actor process.
//!
//! An actor steps `actors.envs_per_actor` environments with the latest policy it received over
//! iceoryx2 (or, from another host, over the learner's gRPC stream: [`grpc`]), and publishes its share of each iteration's buffer as one trajectory chunk tagged
//! with the policy version that produced it (DESIGN §4, on-policy sync). It blocks on iceoryx2
//! WaitSets — never polls — and may join (or rejoin after a crash) a running learner at any
//! time: the policy service keeps the latest weights for late subscribers.
//!
//! `src/main.rs` only parses the command line, sets up tracing and signals, and calls [`run`].
#![deny(missing_docs)]

pub mod cli;
pub mod grpc;
pub mod link;

pub use link::{Link, LinkError};
use pegmarl_core::config::{ConfigError, RunConfig};
use pegmarl_core::env::{EnvError, scenario_spec_with};
use pegmarl_core::policy::{ActionSelection, PolicySet, PolicyWeightsError};
use pegmarl_core::rollout::{Rollout, RolloutWorker};
use pegmarl_transport::rollout_chunk;
use pegmarl_transport::{
    ChunkFlags, EpisodeSummary, LayoutError, PolicyStamp, TransportError,
};
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long one wait for new weights blocks before the stop flag is checked again.
const STOP_CHECK: Duration = Duration::from_millis(200);

/// Shortest wait for weights after which an actor subscribes again.
const RESUBSCRIBE_MIN: Duration = Duration::from_secs(1);

/// Why the actor stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// The configuration was rejected.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The actor id is not below `actors.count`.
    #[error("actor id {id} is out of range: actors.count = {count}")]
    ActorId {
        /// The id given.
        id: u32,
        /// The configured actor count.
        count: u32,
    },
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
}

/// Runs actor `actor_id` until `shutdown` resolves or the transport fails.
pub async fn run(
    config: RunConfig,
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
    config: &RunConfig,
    actor_id: u32,
    stop: &AtomicBool,
    runtime: Option<&tokio::runtime::Handle>,
) -> Result<ActorReport, ActorError> {
    config.validate()?;
    if actor_id >= config.actors.count {
        return Err(ActorError::ActorId {
            id: actor_id,
            count: config.actors.count,
        });
    }
    let spec = scenario_spec_with(&config.scenario, &config.env)?;
    let envs = config.actors.envs_per_actor as usize;
    let steps = config.share_steps_per_env();
    // Every actor explores differently; a restarted actor continues with fresh episodes.
    let seed = config
        .seed
        .wrapping_mul(0x9e37_79b9)
        .wrapping_add(u64::from(actor_id));
    let mut worker = RolloutWorker::with_env(&config.scenario, &config.env, envs, seed)?;
    let mut rollout = Rollout::new(&spec, envs, steps);
    let mlp = config.ppo.policy_spec(spec.obs_dim, spec.num_actions);
    let num_params = spec.num_agents * mlp.num_params();
    let max_dims = rollout_chunk::dims_of(&rollout, spec.num_actions);
    let mut link = Link::open(config, actor_id, max_dims, num_params, runtime)?;
    let mut policies: Option<PolicySet> = None;
    let mut payload = Vec::new();
    let mut report = ActorReport::default();
    // The weights the last share was collected with: the actor collects again for newer
    // ones, or for any from a restarted learner (which waits for a share of its checkpoint's
    // version, possibly one this actor already delivered to its predecessor).
    let mut last_used: Option<PolicyStamp> = None;
    tracing::info!(actor_id, scenario = %config.scenario, envs, steps_per_env = steps, route = link.route(), "actor started");

    // A subscriber that joined while the learner was being created can miss its hand-over of
    // the weights; one that has waited this long without any re-subscribes (a new join
    // announcement the learner answers).
    let resubscribe_after =
        Duration::from_millis(config.transport.actor_timeout_ms).max(RESUBSCRIBE_MIN);
    let mut waiting_since = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let Some((stamp, weights)) = link.wait_for_newer(last_used.as_ref(), STOP_CHECK)? else {
            // Before the first weights the learner answers within a second; afterwards an
            // iteration may legitimately take up to the actor timeout.
            let patience = if policies.is_none() {
                RESUBSCRIBE_MIN
            } else {
                resubscribe_after
            };
            if waiting_since.elapsed() >= patience {
                if link.resubscribe()? {
                    // The run id and scenario say which services it listens to: an actor
                    // started with another run's config waits here forever.
                    tracing::warn!(
                        actor_id,
                        run_id = %config.transport.run_id,
                        scenario = %config.scenario,
                        last_policy_version = last_used.map(|s| s.version),
                        "no weights for a while, subscribed again"
                    );
                }
                waiting_since = Instant::now();
            }
            continue;
        };
        let version = stamp.version;
        match policies.as_mut() {
            Some(p) => p.set_weights(weights)?,
            None => policies = Some(PolicySet::from_weights(&mlp, spec.num_agents, weights)?),
        }
        let policy_set = policies.as_mut().expect("set above");
        worker.collect(policy_set, ActionSelection::Sample, &mut rollout)?;
        rollout_chunk::write_payload(
            &rollout,
            spec.num_actions,
            worker.current_obs(),
            &mut payload,
        )?;
        let summary = EpisodeSummary::from(&rollout.episodes);
        // Retry while no learner listens (it may be restarting); give up only on stop.
        let mut warned = false;
        loop {
            match link.publish(
                steps as u32,
                &payload,
                version,
                ChunkFlags::END_OF_SHARE,
                summary,
            ) {
                Ok(_) => break,
                Err(err) if err.is_retryable() && !stop.load(Ordering::Relaxed) => {
                    if !warned {
                        tracing::warn!(actor_id, policy_version = version, error = %err, "chunk not delivered, retrying until a learner takes it");
                        warned = true;
                    }
                    if matches!(
                        err,
                        LinkError::Transport(TransportError::NotDelivered { .. })
                    ) {
                        // No learner at all: block until one publishes (a restarted learner
                        // does so right after subscribing) instead of spinning on `send`.
                        link.wait_for_learner(STOP_CHECK)?;
                    }
                }
                Err(err) if err.is_retryable() => return Ok(report),
                Err(err) => return Err(err.into()),
            }
        }
        report.chunks_published = link.published();
        report.env_steps += rollout.rows() as u64;
        report.last_policy_version = Some(version);
        last_used = Some(stamp);
        waiting_since = Instant::now();
    }
    link.close();
    tracing::info!(
        actor_id,
        chunks_published = report.chunks_published,
        env_steps = report.env_steps,
        "actor stopped"
    );
    Ok(report)
}
