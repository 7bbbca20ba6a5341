//! The learner process: iterations assembled from actor chunks received over iceoryx2 (and
//! gRPC), read top to bottom like cleanrl's loop — prepare the run directory, open the links,
//! then per iteration collect shares → shaped rewards and update (the [`Trainer`]) → record →
//! publish → checkpoint.

use crate::collect::{ShareCollector, Shares};
use crate::discriminator_client::{DiscriminatorClient, ShapingError};
use crate::error::LearnerError;
use crate::ingest::{IngestOptions, IngestServer, IngestSummary};
use crate::metrics::{IterationMetrics, MetricsWriter};
use crate::report::{LearnerReport, LoopCounts};
use crate::run_dir::RunDir;
use crate::trainer::{Trainer, TrainerError};
use pegmarl_core::config::{RunConfig, ValidConfig};
use pegmarl_core::env::scenario_spec_with;
use pegmarl_core::rollout::Rollout;
use pegmarl_transport::{
    ChunkLayout, LearnerEndpoint, ReceiverCounters, TransportError, TransportNode, rollout_chunk,
};
use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tokio::net::TcpListener;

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
    /// The process that started this learner holds the run directory's lock
    /// ([`crate::run_lock`]); otherwise the learner takes it itself.
    pub run_dir_locked: bool,
}

/// Runs the learner until the step budget is spent or `shutdown` resolves; writes a final
/// checkpoint either way. With `transport.grpc_bind` set it also serves actors on other hosts
/// over gRPC ([`crate::ingest`]).
pub async fn run(
    config: ValidConfig,
    options: LearnerOptions,
    shutdown: impl Future<Output = ()>,
) -> Result<LearnerReport, LearnerError> {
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
    config: ValidConfig,
    options: LearnerOptions,
    grpc: Option<TcpListener>,
    shutdown: impl Future<Output = ()>,
) -> Result<LearnerReport, LearnerError> {
    // An unknown scenario is reported as the trainer reports it (one error path per cause).
    let spec = scenario_spec_with(&config.scenario, &config.env).map_err(TrainerError::from)?;
    let stop = Arc::new(AtomicBool::new(false));
    let client = match (&options.discriminator, config.mode.uses_discriminator()) {
        (Some(endpoint), true) => Some(
            DiscriminatorClient::connect(
                endpoint,
                &config.service,
                &spec,
                config.mode,
                config.discriminator.view,
            )
            .await?
            .with_reconnect(
                Duration::from_millis(config.service.reconnect_timeout_ms),
                stop.clone(),
            ),
        ),
        _ => None,
    };
    let trainer = Trainer::new(config.into_inner(), client)?;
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

fn run_blocking(
    mut trainer: Trainer,
    options: &LearnerOptions,
    grpc: Option<TcpListener>,
    stop: &AtomicBool,
    handle: &tokio::runtime::Handle,
) -> Result<LearnerReport, LearnerError> {
    let run_dir = RunDir::prepare(
        &options.run_dir,
        &trainer,
        options.resume,
        options.run_dir_locked,
    )?;
    if options.resume {
        run_dir.resume(&mut trainer)?;
    }
    let config = trainer.config().clone();
    let mut collector = ShareCollector::new(
        trainer.spec(),
        config.actors.count as usize,
        config.actors.envs_per_actor as usize,
        config.share_steps_per_env(),
        Duration::from_millis(config.transport.actor_timeout_ms),
    );
    let mut links = Links::open(&trainer, collector.template(), grpc, run_dir.path(), handle)?;
    if let (Some(addr), true) = (links.grpc_addr(), options.progress_json) {
        println!("{}", serde_json::json!({ "grpc_addr": addr.to_string() }));
    }
    links.publish(trainer.iteration(), trainer.policy_weights())?;
    let mut metrics = MetricsWriter::open(run_dir.path(), trainer.config().tensorboard)?;
    log_start(&trainer);

    while !trainer.finished() {
        let version = trainer.iteration();
        let Some(shares) = collector.collect(&mut links.endpoint, version, stop)? else {
            break;
        };
        let Some(mut row) = iterate(&mut trainer, &collector, &shares, handle)? else {
            collector.left_at_stop(&shares);
            break;
        };
        collector.used(&shares);
        record(
            &mut metrics,
            &mut row,
            &shares,
            &config,
            options.progress_json,
        )?;
        // After the last iteration no actor needs new weights: publishing them would only make
        // actors collect a share nobody trains on.
        if !trainer.finished() {
            links.publish(trainer.iteration(), trainer.policy_weights())?;
        }
        if trainer.iteration().is_multiple_of(config.checkpoint_every) {
            run_dir.checkpoint_all(&mut trainer, handle)?;
        }
    }
    collector.drain(&mut links.endpoint)?;
    run_dir.checkpoint_all(&mut trainer, handle)?;
    if trainer.finished() {
        // The end-of-run notice: actors exit 0 instead of waiting for weights that never come.
        // A stopped learner (Ctrl-C) publishes none: its actors wait for it to be resumed.
        links.publish_final(trainer.iteration(), trainer.policy_weights())?;
    }
    let (counters, ingest) = links.shutdown(handle)?;
    // The learner's node is gone: if it was the run's last, its shared memory goes too.
    pegmarl_transport::release_if_last(&config.transport);
    let report = LearnerReport {
        grpc_ingest: ingest,
        ..final_report(&trainer, &collector, &counters)
    };
    report.log();
    Ok(report)
}

/// The learner's report at the end: the receiver's counters and the loop's.
fn final_report(
    trainer: &Trainer,
    collector: &ShareCollector,
    counters: &ReceiverCounters,
) -> LearnerReport {
    LearnerReport::new(
        counters,
        LoopCounts {
            iterations: trainer.iteration(),
            env_steps: trainer.env_steps(),
            chunks_used: collector.chunks_used,
            unused: collector.unused,
            timed_out_iterations: collector.timed_out_iterations,
            discriminator_retries: trainer.discriminator_retries(),
        },
    )
}

/// The learner's start line: scenario, mode, actors, share size and the version it starts at.
fn log_start(trainer: &Trainer) {
    let config = trainer.config();
    tracing::info!(
        scenario = %config.scenario,
        mode = %config.mode,
        actors = config.actors.count,
        steps_per_env = config.share_steps_per_env(),
        policy_version = trainer.iteration(),
        "learner started"
    );
}

/// Shaped rewards and the MAPPO update of one iteration's shares. `None` when the learner was
/// stopped while the discriminator service was unreachable: the iteration changed nothing, so
/// it is left for the resumed learner like any other.
fn iterate(
    trainer: &mut Trainer,
    collector: &ShareCollector,
    shares: &Shares,
    handle: &tokio::runtime::Handle,
) -> Result<Option<IterationMetrics>, LearnerError> {
    let rollouts = collector.rollouts(shares);
    match handle.block_on(trainer.iterate(&rollouts, &shares.episodes, shares.timings)) {
        Ok(row) => Ok(Some(row)),
        Err(TrainerError::Shaping(ShapingError::Stopped)) => Ok(None),
        Err(e) => Err(e.into()),
    }
}

/// Writes an iteration's metrics row (with who delivered) to metrics.csv/jsonl and, for the
/// launcher's progress bar, as a JSON line on stdout.
fn record(
    metrics: &mut MetricsWriter,
    row: &mut IterationMetrics,
    shares: &Shares,
    config: &RunConfig,
    progress_json: bool,
) -> Result<(), LearnerError> {
    row.actors_missing = u64::from(config.actors.count) - shares.actors.len() as u64;
    row.actor_ids = shares.actors.iter().copied().collect();
    metrics.append(row)?;
    if progress_json {
        println!(
            "{}",
            serde_json::to_string(row).expect("metrics rows serialise")
        );
    }
    Ok(())
}

/// The learner's links to its actors: the iceoryx2 endpoint (chunks in, weights out) and, when
/// served, the gRPC ingest of actors on other hosts.
struct Links {
    endpoint: LearnerEndpoint,
    remote: Option<IngestServer>,
    // Dropped last: the endpoint's ports belong to this node.
    _node: TransportNode,
}

impl Links {
    /// Opens the run's iceoryx2 services for chunks laid out like `template` and, with a
    /// listener, starts the gRPC ingest feeding the same receiver, requiring the run's token
    /// ([`crate::ingest_token`], under `run_dir`).
    fn open(
        trainer: &Trainer,
        template: &Rollout,
        grpc: Option<TcpListener>,
        run_dir: &std::path::Path,
        handle: &tokio::runtime::Handle,
    ) -> Result<Links, LearnerError> {
        let config = trainer.config();
        let token = match grpc {
            Some(_) => crate::ingest_token::ingest_token(&config.transport, run_dir)?,
            None => None,
        };
        let max_dims = rollout_chunk::dims_of(template);
        let node = TransportNode::create(&config.transport, config.actors.count, "learner")?;
        let version = trainer.iteration();
        let weights_len = trainer.policy_weights().len();
        // Chunks whose rewards, states or episode summaries no env of the scenario could have
        // produced are rejected (and counted) like malformed ones.
        let values = trainer.spec().value_bounds;
        let mut endpoint =
            LearnerEndpoint::create(&node, max_dims, version..=version, weights_len, values)?;
        let remote = match grpc {
            Some(listener) => Some(IngestServer::start(
                handle,
                listener,
                endpoint.open_remote_inbox(config.transport.learner_queue_chunks)?,
                node.run_id_hash(),
                ChunkLayout::new(max_dims)
                    .map_err(TransportError::from)?
                    .total_len(),
                weights_len,
                IngestOptions {
                    token,
                    ..IngestOptions::from_transport(&config.transport, config.actors.count)
                },
            )?),
            None => None,
        };
        Ok(Links {
            endpoint,
            remote,
            _node: node,
        })
    }

    /// Where the gRPC ingest listens, when served.
    fn grpc_addr(&self) -> Option<std::net::SocketAddr> {
        self.remote.as_ref().map(IngestServer::local_addr)
    }

    /// Publishes weights to the same-host actors (iceoryx2) and, if served, the remote ones.
    fn publish(&mut self, version: u64, weights: &[f32]) -> Result<(), LearnerError> {
        self.endpoint.publish_policy(version, weights)?;
        if let Some(server) = &self.remote {
            server.publish_policy(version, weights);
        }
        Ok(())
    }

    /// Publishes the finished run's last weights to every actor of both routes: they exit.
    fn publish_final(&mut self, version: u64, weights: &[f32]) -> Result<(), LearnerError> {
        self.endpoint.publish_final_policy(version, weights)?;
        if let Some(server) = &self.remote {
            server.publish_final_policy(version, weights);
        }
        Ok(())
    }

    /// Stops the gRPC ingest; returns the receiver's final counters and, if it was served,
    /// the ingest's.
    fn shutdown(
        self,
        handle: &tokio::runtime::Handle,
    ) -> Result<(ReceiverCounters, Option<IngestSummary>), LearnerError> {
        let ingest = match self.remote {
            Some(server) => Some(server.shutdown_blocking(handle)?),
            None => None,
        };
        Ok((self.endpoint.trajectories().counters().clone(), ingest))
    }
}
