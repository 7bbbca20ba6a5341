//! The learner process: iterations assembled from actor chunks received over iceoryx2 (and
//! gRPC), read top to bottom like cleanrl's loop — prepare the run directory, open the links,
//! then per iteration collect a batch of chunks → shaped rewards and update (the [`Trainer`]) → record →
//! publish → checkpoint.

use crate::collect::{Batch, ChunkCollector};
use crate::discriminator_client::{DiscriminatorClient, ShapingError};
use crate::error::LearnerError;
use crate::links::Links;
use crate::metrics::{IterationMetrics, MetricsWriter};
use crate::report::{LearnerReport, LoopCounts};
use crate::run_dir::RunDir;
use crate::trainer::{Trainer, TrainerError};
use pegmarl_core::config::{RunConfig, ValidConfig};
use pegmarl_core::env::scenario_spec_with;
use pegmarl_transport::ReceiverCounters;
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
    /// When serving gRPC, write the ingest's bound address (`ip:port`, one line) to this file
    /// once it serves, so that a script can bind port 0 and read the port.
    pub grpc_addr_file: Option<PathBuf>,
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
    if let (Some(path), None) = (&options.grpc_addr_file, &grpc) {
        return Err(LearnerError::GrpcAddrFile {
            path: path.clone(),
            reason: "no gRPC ingest is served (set --grpc-bind or transport.grpc_bind)".into(),
        });
    }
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

/// Tells where the gRPC ingest listens: the `--grpc-addr-file`, then the `{"grpc_addr"}` line
/// for the launcher.
fn announce_grpc_addr(links: &Links, options: &LearnerOptions) -> Result<(), LearnerError> {
    let Some(addr) = links.grpc_addr() else {
        return Ok(());
    };
    if let Some(path) = &options.grpc_addr_file {
        pegmarl_core::atomic_file::write_addr_file(path, addr).map_err(|e| {
            LearnerError::GrpcAddrFile {
                path: path.clone(),
                reason: e.to_string(),
            }
        })?;
    }
    if options.progress_json {
        println!("{}", serde_json::json!({ "grpc_addr": addr.to_string() }));
    }
    Ok(())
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
    let mut collector = ChunkCollector::for_run(trainer.spec(), &config);
    let mut links = Links::open(&trainer, collector.template(), grpc, run_dir.path(), handle)?;
    announce_grpc_addr(&links, options)?;
    links.publish(
        trainer.iteration(),
        trainer.policy_weights(),
        &collector.next_demand(),
    )?;
    let mut metrics = MetricsWriter::open(run_dir.path(), trainer.config().tensorboard)?;
    log_start(&trainer);

    while !trainer.finished() {
        let version = trainer.iteration();
        let Some(batch) = collector.collect(&mut links, version, stop)? else {
            break;
        };
        let Some(mut row) = iterate(&mut trainer, &collector, &batch, handle)? else {
            collector.left_at_stop(&batch);
            break;
        };
        collector.used(&batch);
        record(
            &mut metrics,
            &mut row,
            &batch,
            &config,
            options.progress_json,
        )?;
        // After the last iteration no actor needs new weights: publishing them would only make
        // actors collect a chunk nobody trains on.
        if !trainer.finished() {
            links.publish(
                trainer.iteration(),
                trainer.policy_weights(),
                &collector.next_demand(),
            )?;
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
    collector: &ChunkCollector,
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
            resplits: collector.resplits,
            discriminator_retries: trainer.discriminator_retries(),
        },
    )
}

/// The learner's start line: scenario, mode, actors, chunk size and the version it starts at.
fn log_start(trainer: &Trainer) {
    let config = trainer.config();
    tracing::info!(
        scenario = %config.scenario,
        mode = %config.mode,
        actors = config.actors.count,
        actors_max = config.actors.max_ids(),
        chunks_per_iteration = config.actors.chunks(),
        steps_per_env = config.chunk_steps_per_env(),
        policy_version = trainer.iteration(),
        "learner started"
    );
}

/// Shaped rewards and the MAPPO update of one iteration's batch. `None` when the learner was
/// stopped while the discriminator service was unreachable: the iteration changed nothing, so
/// it is left for the resumed learner like any other.
fn iterate(
    trainer: &mut Trainer,
    collector: &ChunkCollector,
    batch: &Batch,
    handle: &tokio::runtime::Handle,
) -> Result<Option<IterationMetrics>, LearnerError> {
    let rollouts = collector.rollouts(batch);
    match handle.block_on(trainer.iterate(&rollouts, &batch.episodes, batch.timings)) {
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
    batch: &Batch,
    config: &RunConfig,
    progress_json: bool,
) -> Result<(), LearnerError> {
    row.actors_missing =
        u64::from(config.actors.count).saturating_sub(batch.distinct_actors() as u64);
    row.actor_ids = batch.actor_ids();
    row.batch_steps = batch.env_steps;
    metrics.append(row)?;
    if progress_json {
        println!(
            "{}",
            serde_json::to_string(row).expect("metrics rows serialise")
        );
    }
    Ok(())
}
