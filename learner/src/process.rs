//! The learner process: iterations assembled from actor chunks received over iceoryx2.

use crate::ingest::{IngestError, IngestOptions, IngestServer, IngestStartError};
use crate::metrics::{IterationMetrics, MetricsError, MetricsWriter};
use crate::presence::ActorPresence;
use crate::shaping::{DiscriminatorClient, ShapingError};
use crate::trainer::{RolloutTimings, Trainer, TrainerError};
use pegmarl_core::config::{ConfigError, RunConfig};
use pegmarl_core::env::{EnvError, scenario_spec_with};
use pegmarl_core::rollout::{EpisodeStats, Rollout};
use pegmarl_transport::rollout_chunk;
use pegmarl_transport::{LearnerEndpoint, TransportError, TransportNode};
use std::collections::BTreeSet;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tokio::net::TcpListener;

/// How long one wait for chunks blocks before the stop flag is checked again.
const STOP_CHECK: Duration = Duration::from_millis(200);

/// File name of the learner's checkpoint inside `<run-dir>/checkpoints/`.
pub const CHECKPOINT_FILE: &str = "learner.ckpt";

/// Why the learner stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// The configuration was rejected.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The scenario is unknown.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The discriminator service failed or does not fit the run.
    #[error(transparent)]
    Shaping(#[from] ShapingError),
    /// Training failed.
    #[error(transparent)]
    Trainer(#[from] TrainerError),
    /// Shared memory failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// Metrics could not be written.
    #[error(transparent)]
    Metrics(#[from] MetricsError),
    /// The run directory could not be prepared.
    #[error("cannot prepare run directory {}: {source}", path.display())]
    RunDir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The run directory holds an earlier run and `--resume` was not given.
    #[error(
        "run directory {} already holds a run (metrics.csv); pass --resume to continue it or choose a new directory",
        path.display()
    )]
    RunDirInUse {
        /// The directory.
        path: PathBuf,
    },
    /// The gRPC ingest address could not be bound.
    #[error("cannot bind the learner's grpc ingest: transport.grpc_bind = {addr}: {source}")]
    GrpcBind {
        /// The configured address.
        addr: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The gRPC ingest cannot start: its message limit cannot carry this run's chunks or
    /// weights, or its TLS files cannot be used.
    #[error(transparent)]
    IngestStart(#[from] IngestStartError),
    /// The gRPC ingest server failed.
    #[error(transparent)]
    Ingest(#[from] IngestError),
    /// The blocking worker thread panicked.
    #[error("learner worker thread failed: {0}")]
    Worker(String),
}

/// Where the learner writes and what it connects to.
#[derive(Debug, Clone)]
pub struct LearnerOptions {
    /// Run directory: `config.toml`, `metrics.csv`, `metrics.jsonl`, `checkpoints/`.
    pub run_dir: PathBuf,
    /// Discriminator service endpoint (`http://127.0.0.1:50051`); required unless mode = mappo.
    pub discriminator: Option<String>,
    /// Continue from `<run-dir>/checkpoints/learner.ckpt`.
    pub resume: bool,
    /// Print every metrics row as one JSON line on stdout (the `pegmarl train` launcher reads
    /// them for its progress bar), and first, when serving gRPC, `{"grpc_addr": "HOST:PORT"}`.
    pub progress_json: bool,
}

/// What the learner did, for logs and tests.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LearnerReport {
    /// Iterations completed (including those before a resume).
    pub iterations: u64,
    /// Environment steps trained on.
    pub env_steps: u64,
    /// Chunks taken from shared memory.
    pub chunks_received: u64,
    /// Of those, chunks from remote actors (the gRPC stream).
    pub chunks_remote: u64,
    /// Chunks accepted.
    pub chunks_accepted: u64,
    /// Chunks rejected (any reason).
    pub chunks_rejected: u64,
    /// Accepted chunks per actor id.
    pub accepted_per_actor: Vec<(u32, u64)>,
    /// Accepted chunks trained on (one per actor and iteration).
    pub chunks_used: u64,
    /// Accepted chunks not trained on, by reason; with `chunks_used` they add up to
    /// `chunks_accepted`.
    pub unused: UnusedChunks,
    /// Rejected chunks by reason (`RejectKind::name`), only reasons that occurred.
    pub rejected_by_reason: Vec<(&'static str, u64)>,
    /// What the learner saw from each actor id (ids of chunks whose header identified them).
    pub per_actor: Vec<ActorSummary>,
    /// Iterations that waited out `transport.actor_timeout_ms` for a silent actor (which is
    /// then absent: later iterations do not wait for it until it sends again).
    pub timed_out_iterations: u64,
    /// Discriminator-service calls repeated because the service was unreachable.
    pub discriminator_retries: u64,
}

/// Accepted chunks the learner did not train on, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct UnusedChunks {
    /// A second share of one actor for one policy version (an actor restarted right after
    /// its predecessor delivered).
    pub duplicate_share: u64,
    /// The header's actor id is not below `actors.count`.
    pub unknown_actor: u64,
    /// Shares taken when the learner stopped (a stop signal, or the step budget spent): the
    /// iteration in progress and whatever was still queued. A resumed learner collects the
    /// unfinished iteration again.
    pub left_at_stop: u64,
}

/// One actor id's counters in the learner's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ActorSummary {
    /// The actor id.
    pub actor_id: u32,
    /// Chunks received from it.
    pub received: u64,
    /// Of those, accepted.
    pub accepted: u64,
    /// Of those, rejected.
    pub rejected: u64,
    /// Times it came back as a new process.
    pub restarts: u64,
    /// Sequence numbers skipped (chunks lost in transport; 0 on a healthy run).
    pub sequence_gaps: u64,
}

/// Path of the learner checkpoint in a run directory.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join(CHECKPOINT_FILE)
}

/// Runs the learner until the step budget is spent or `shutdown` resolves; writes a final
/// checkpoint either way. With `transport.grpc_bind` set it also serves actors on other hosts
/// over gRPC ([`crate::ingest`]).
pub async fn run(
    config: RunConfig,
    options: LearnerOptions,
    shutdown: impl Future<Output = ()>,
) -> Result<LearnerReport, LearnerError> {
    config.validate()?;
    let grpc = match &config.transport.grpc_bind {
        Some(addr) => {
            Some(
                TcpListener::bind(addr)
                    .await
                    .map_err(|source| LearnerError::GrpcBind {
                        addr: addr.clone(),
                        source,
                    })?,
            )
        }
        None => None,
    };
    run_with_listener(config, options, grpc, shutdown).await
}

/// [`run`] with the gRPC ingest served on a listener the caller bound (instead of
/// `transport.grpc_bind`), so that it can learn the port first, e.g. of `127.0.0.1:0`.
pub async fn run_with_listener(
    config: RunConfig,
    options: LearnerOptions,
    grpc: Option<TcpListener>,
    shutdown: impl Future<Output = ()>,
) -> Result<LearnerReport, LearnerError> {
    config.validate()?;
    let spec = scenario_spec_with(&config.scenario, &config.env)?;
    let stop = Arc::new(AtomicBool::new(false));
    let client = match (&options.discriminator, config.mode.uses_discriminator()) {
        (Some(endpoint), true) => Some(
            DiscriminatorClient::connect(endpoint, &config.service, &spec, config.mode)
                .await?
                .with_reconnect(
                    Duration::from_millis(config.service.reconnect_timeout_ms),
                    stop.clone(),
                ),
        ),
        _ => None,
    };
    let trainer = Trainer::new(config, client)?;
    let handle = tokio::runtime::Handle::current();
    let worker = {
        let stop = stop.clone();
        tokio::task::spawn_blocking(move || run_blocking(trainer, &options, grpc, &stop, &handle))
    };
    tokio::pin!(worker);
    tokio::select! {
        result = &mut worker => result.map_err(|e| LearnerError::Worker(e.to_string()))?,
        () = shutdown => {
            stop.store(true, Ordering::Relaxed);
            worker.await.map_err(|e| LearnerError::Worker(e.to_string()))?
        }
    }
}

fn prepare_run_dir(trainer: &Trainer, run_dir: &Path, resume: bool) -> Result<(), LearnerError> {
    if !resume && run_dir.join("metrics.csv").exists() {
        return Err(LearnerError::RunDirInUse {
            path: run_dir.to_path_buf(),
        });
    }
    let io = |source| LearnerError::RunDir {
        path: run_dir.to_path_buf(),
        source,
    };
    std::fs::create_dir_all(run_dir.join("checkpoints")).map_err(io)?;
    // Atomically: actors started with this file may be reading it right now (a truncated read
    // parsed as another run's config and left the actor listening to the wrong services).
    trainer
        .config()
        .write_toml(&run_dir.join("config.toml"))
        .map_err(io)?;
    Ok(())
}

fn run_blocking(
    mut trainer: Trainer,
    options: &LearnerOptions,
    grpc: Option<TcpListener>,
    stop: &AtomicBool,
    handle: &tokio::runtime::Handle,
) -> Result<LearnerReport, LearnerError> {
    let config = trainer.config().clone();
    prepare_run_dir(&trainer, &options.run_dir, options.resume)?;
    let ckpt = checkpoint_path(&options.run_dir);
    if options.resume && ckpt.exists() {
        trainer.restore_checkpoint(&ckpt)?;
        tracing::info!(
            iteration = trainer.iteration(),
            env_steps = trainer.env_steps(),
            "resumed from checkpoint"
        );
    }
    if options.resume {
        let dropped = MetricsWriter::truncate_after(&options.run_dir, trainer.iteration())?;
        if dropped > 0 {
            tracing::warn!(
                dropped,
                iteration = trainer.iteration(),
                "metrics rows after the checkpoint dropped; those iterations run again"
            );
        }
    }
    let spec = trainer.spec().clone();
    let actors = config.actors.count as usize;
    let envs = config.actors.envs_per_actor as usize;
    let steps = config.share_steps_per_env();
    // One slot per actor id: an iteration holds at most one share of each actor.
    let mut pool: Vec<Rollout> = (0..actors)
        .map(|_| Rollout::new(&spec, envs, steps))
        .collect();
    let max_dims = rollout_chunk::dims_of(&pool[0], spec.num_actions);

    let node = TransportNode::create(&config.transport, config.actors.count, "learner")?;
    let version = trainer.iteration();
    let mut endpoint = LearnerEndpoint::create(
        &node,
        max_dims,
        version..=version,
        trainer.policy_weights().len(),
    )?;
    let remote = match grpc {
        Some(listener) => Some(IngestServer::start(
            handle,
            listener,
            endpoint.open_remote_inbox(config.transport.learner_queue_chunks)?,
            node.run_id_hash(),
            pegmarl_transport::ChunkLayout::new(max_dims)
                .map_err(TransportError::from)?
                .total_len(),
            trainer.policy_weights().len(),
            IngestOptions::from_transport(&config.transport),
        )?),
        None => None,
    };
    if let (Some(server), true) = (&remote, options.progress_json) {
        println!(
            "{}",
            serde_json::json!({ "grpc_addr": server.local_addr().to_string() })
        );
    }
    publish_policy(
        &mut endpoint,
        remote.as_ref(),
        version,
        trainer.policy_weights(),
    )?;
    let mut metrics = MetricsWriter::open(&options.run_dir)?;
    let timeout = Duration::from_millis(config.transport.actor_timeout_ms);
    let mut chunks_used = 0u64;
    tracing::info!(
        scenario = %config.scenario,
        mode = %config.mode,
        actors,
        steps_per_env = steps,
        policy_version = version,
        "learner started"
    );

    let mut presence = ActorPresence::new(actors);
    let mut unused = UnusedChunks::default();
    let mut timed_out_iterations = 0u64;
    'training: while !trainer.finished() {
        let version = trainer.iteration();
        endpoint
            .trajectories_mut()
            .set_policy_versions(version..=version);
        let rejected_before = rejected_total(&endpoint);
        let start = Instant::now();
        let mut transport_s = 0.0;
        let mut got: BTreeSet<u32> = BTreeSet::new();
        let mut used = 0usize;
        let mut episodes = EpisodeStats::default();
        // Present actors are waited for until `timeout` after the first share (or after an
        // absent actor came back); before any share the learner waits without limit, blocked
        // in the WaitSet: there is nothing to train on.
        let mut deadline: Option<Instant> = None;
        while !presence.complete(&got) {
            if stop.load(Ordering::Relaxed) {
                unused.left_at_stop += used as u64;
                break 'training;
            }
            let wait = deadline.map_or(STOP_CHECK, |d| {
                d.saturating_duration_since(Instant::now()).min(STOP_CHECK)
            });
            let received = endpoint.recv_timeout(wait)?;
            if presence.readmit(endpoint.trajectories().counters()) > 0 && deadline.is_some() {
                // A returning actor is collecting with the current weights: give it a full
                // timeout, so it is not dropped again straight away.
                deadline = Some(Instant::now() + timeout);
            }
            match received {
                Some(chunk) => {
                    let t0 = Instant::now();
                    let actor = chunk.header().actor_id;
                    if !presence.is_known(actor) {
                        unused.unknown_actor += 1;
                        tracing::warn!(
                            actor_id = actor,
                            actors,
                            "chunk from an actor id outside 0..actors.count not used"
                        );
                        continue;
                    }
                    if !got.insert(actor) {
                        unused.duplicate_share += 1;
                        tracing::warn!(
                            actor_id = actor,
                            policy_version = version,
                            "second share from one actor for one policy version not used"
                        );
                        continue;
                    }
                    rollout_chunk::read_view(&chunk.view(), &mut pool[actor as usize]);
                    episodes.merge(&EpisodeStats::from(chunk.header().episode_summary()));
                    used += 1;
                    deadline.get_or_insert_with(|| Instant::now() + timeout);
                    transport_s += t0.elapsed().as_secs_f64();
                }
                None => {
                    if deadline.is_some_and(|d| Instant::now() >= d) {
                        let missing =
                            presence.drop_missing(&got, endpoint.trajectories().counters());
                        timed_out_iterations += 1;
                        tracing::warn!(
                            policy_version = version,
                            ?missing,
                            timeout_ms = config.transport.actor_timeout_ms,
                            "actors silent past the timeout are left out until they send again"
                        );
                    }
                }
            }
        }
        let rollout_s = start.elapsed().as_secs_f64() - transport_s;
        let timings = RolloutTimings {
            rollout_s,
            transport_s,
            chunks_accepted: used as u64,
            chunks_rejected: rejected_total(&endpoint) - rejected_before,
        };
        // Shares in actor-id order, so that an iteration's batch does not depend on arrival
        // order.
        let refs: Vec<&Rollout> = got.iter().map(|&a| &pool[a as usize]).collect();
        let mut row: IterationMetrics =
            match handle.block_on(trainer.iterate(&refs, &episodes, timings)) {
                Ok(row) => row,
                // Stopped while the discriminator service was unreachable: the iteration
                // changed nothing, so it is left for the resumed learner like any other.
                Err(TrainerError::Shaping(ShapingError::Stopped)) => {
                    unused.left_at_stop += used as u64;
                    break 'training;
                }
                Err(e) => return Err(e.into()),
            };
        row.actors_missing = (actors - got.len()) as u64;
        row.actor_ids = got.iter().copied().collect();
        chunks_used += used as u64;
        metrics.append(&row)?;
        if options.progress_json {
            println!(
                "{}",
                serde_json::to_string(&row).expect("metrics rows serialise")
            );
        }
        // After the last iteration no actor needs new weights: publishing them would only make
        // actors collect a share nobody trains on.
        if !trainer.finished() {
            publish_policy(
                &mut endpoint,
                remote.as_ref(),
                trainer.iteration(),
                trainer.policy_weights(),
            )?;
        }
        if trainer.iteration() % config.checkpoint_every == 0 {
            trainer.save_checkpoint(&ckpt)?;
            handle.block_on(trainer.checkpoint_discriminator());
        }
    }
    // What is still queued would vanish with this process's subscriber: take it so that it
    // is counted (accepted chunks as unused, the rest as rejected). A stopped learner's
    // unfinished iteration is collected again by the resumed one.
    while endpoint.trajectories_mut().try_recv()?.is_some() {
        unused.left_at_stop += 1;
    }
    trainer.save_checkpoint(&ckpt)?;
    handle.block_on(trainer.checkpoint_discriminator());
    if let Some(server) = remote {
        server.shutdown_blocking(handle)?;
    }
    let c = endpoint.trajectories().counters();
    let report = LearnerReport {
        iterations: trainer.iteration(),
        env_steps: trainer.env_steps(),
        chunks_received: c.received,
        chunks_remote: c.remote,
        chunks_accepted: c.accepted,
        chunks_rejected: c.rejected_total(),
        accepted_per_actor: c.per_actor.iter().map(|(&a, s)| (a, s.accepted)).collect(),
        chunks_used,
        unused,
        rejected_by_reason: c
            .rejected_by_kind()
            .map(|(kind, n)| (kind.name(), n))
            .collect(),
        per_actor: c
            .per_actor
            .iter()
            .map(|(&actor_id, s)| ActorSummary {
                actor_id,
                received: s.received,
                accepted: s.accepted,
                rejected: s.rejected,
                restarts: s.restarts,
                sequence_gaps: s.sequence_gaps,
            })
            .collect(),
        timed_out_iterations,
        discriminator_retries: trainer.discriminator_retries(),
    };
    tracing::info!(
        iterations = report.iterations,
        env_steps = report.env_steps,
        chunks_received = report.chunks_received,
        chunks_used = report.chunks_used,
        chunks_rejected = report.chunks_rejected,
        timed_out_iterations = report.timed_out_iterations,
        discriminator_retries = report.discriminator_retries,
        "learner stopped"
    );
    Ok(report)
}

/// Publishes weights to the same-host actors (iceoryx2) and, if served, the remote ones.
fn publish_policy(
    endpoint: &mut LearnerEndpoint,
    remote: Option<&IngestServer>,
    version: u64,
    weights: &[f32],
) -> Result<(), LearnerError> {
    endpoint.publish_policy(version, weights)?;
    if let Some(server) = remote {
        server.publish_policy(version, weights);
    }
    Ok(())
}

fn rejected_total(endpoint: &LearnerEndpoint) -> u64 {
    endpoint.trajectories().counters().rejected_total()
}
