//! `pegmarl bench train`: a real short training run, end to end, and the cost of one of its
//! chunks over each route.
//!
//! The run is launched exactly as `pegmarl train` launches it (the discriminator service,
//! learner and `--actors` actor processes of this executable, iceoryx2 under a prefix of the
//! benchmark's own; the last `--grpc-actors` of them over the learner's gRPC route instead),
//! for `--steps` env steps. Figures, from the run's `metrics.csv`:
//!
//! - `env_steps_per_s`: env steps trained per second of wall time from the end of the first
//!   iteration to the end of the last (the first one also waits for every process to start);
//! - `rollout_s`, `transport_s`, `discriminator_s`, `ppo_s`: the per-iteration wall-time
//!   breakdown, means over the same iterations (see `IterationMetrics`);
//! - `processes_cpu_s`: CPU time (user + system) of all the run's processes, start-up
//!   included, and `env_steps_per_processes_cpu_s`: env steps per such second — on a shared
//!   machine the wall-clock rate includes time spent waiting for a core, this one does not.
//!
//! Then, in this process, the same lava chunk (the run's chunk size: `envs_per_actor` envs ×
//! `chunk_steps_per_env` steps) is delivered `--deliveries` times over each route, and the
//! median of each is reported:
//!
//! - `iceoryx2_chunk_us`: publish into shared memory (copy, send, wake-up), receive and
//!   validate on the learner's receiver, actor and learner on one thread;
//! - `grpc_chunk_us`: publish on a gRPC link (encode, HTTP/2 on loopback), decode on the
//!   learner's ingest service, hand-over to the same receiver, validation there.

use crate::cmd::bench::median;
use crate::cmd::bench::transport::chunk_payload;
use anyhow::{Context, bail, ensure};
use clap::Args;
use pegmarl_actor::grpc::GrpcLink;
use pegmarl_core::config::{RunConfig, TransportConfig};
use pegmarl_core::env::{ScenarioSpec, scenario_spec};
use pegmarl_core::mode::Mode;
use pegmarl_learner::ingest::{IngestOptions, IngestServer};
use pegmarl_learner::metrics::IterationMetrics;
use pegmarl_transport::{
    CHUNK_HEADER_BYTES, ChunkDims, ChunkFlags, ChunkLayout, EpisodeSummary, LearnerEndpoint,
    OutgoingChunk, TrajectoryPublisher, TransportNode,
};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Options of `pegmarl bench train`.
#[derive(Debug, Args)]
pub struct TrainBenchArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Scenario of the run.
    #[arg(long, default_value = "lava-4")]
    scenario: String,
    /// Algorithm of the run.
    #[arg(long, default_value = "pegmarl")]
    mode: Mode,
    /// Actor processes.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=64))]
    actors: u32,
    /// Of the actors, how many reach the learner over its gRPC ingest service (loopback)
    /// instead of shared memory.
    #[arg(long, default_value_t = 0)]
    grpc_actors: u32,
    /// Env steps to train for (the preset's 4096-step iterations: 500,000 is 123 of them).
    #[arg(long, default_value_t = 500_000, value_parser = clap::value_parser!(u64).range(16_384..=100_000_000))]
    steps: u64,
    /// Master seed of the run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Deliveries of the chunk per route for the chunk figures (0: no chunk figures).
    #[arg(long, default_value_t = 300, value_parser = deliveries)]
    deliveries: u32,
    /// Keep the run here instead of in a temporary directory (must not hold a run).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Demonstration set of the run (`pegmarl train --demos`); scenarios without a BFS expert
    /// (coopnav-wall, smax) need one in the modes that use demonstrations.
    #[arg(long)]
    demos: Option<PathBuf>,
    /// Override a field of the preset, as `pegmarl train --set` does (repeatable), e.g.
    /// `--set discriminator.shaping_lag=1` or `--set ppo.threads=1`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

/// `--deliveries`: 0, or 10 to 100,000 (a median of fewer than 10 says little).
fn deliveries(s: &str) -> Result<u32, String> {
    match s.parse::<u32>() {
        Ok(n) if n == 0 || (10..=100_000).contains(&n) => Ok(n),
        Ok(n) => Err(format!("{n} is neither 0 nor in 10..=100000")),
        Err(e) => Err(e.to_string()),
    }
}

/// How long one delivery may take before the benchmark calls the route broken.
const DELIVERY_PATIENCE: Duration = Duration::from_secs(10);
/// Deliveries before the timed ones (connection set-up, first-touch of buffers).
const WARM_UP_DELIVERIES: u32 = 10;

/// Runs the benchmark and prints the figures.
pub fn run(args: &TrainBenchArgs) -> anyhow::Result<()> {
    let spec = scenario_spec(&args.scenario)?;
    let mut config = RunConfig::preset(&args.scenario, args.mode);
    config.actors.count = args.actors;
    config.total_env_steps = args.steps;
    config.seed = args.seed;
    if let Some(d) = &args.demos {
        config.demos = Some(d.clone());
    }
    for assignment in &args.set {
        config.set(assignment)?;
    }
    let tag = format!("{}", std::process::id());
    config.transport.prefix = format!("pmbt{tag}_");
    config.transport.run_id = format!("bench-train-{tag}");
    let config =
        pegmarl_core::config::ValidConfig::new(config).context("benchmark run configuration")?;

    let temp = tempfile::tempdir().context("creating a temporary run directory")?;
    let run_dir = args
        .run_dir
        .clone()
        .unwrap_or_else(|| temp.path().join("run"));
    if run_dir.join("metrics.csv").exists() {
        bail!("run directory {} already holds a run", run_dir.display());
    }
    let runtime = tokio::runtime::Runtime::new()?;
    let launched = Instant::now();
    let cpu_before = children_cpu_seconds();
    let summary = runtime.block_on(crate::cmd::train::launch(
        &config,
        &run_dir,
        false,
        false,
        args.grpc_actors,
    ))?;
    let launch_wall_s = launched.elapsed().as_secs_f64();
    // Every child has been waited for by now, so its CPU time is in the count.
    let processes_cpu_s = children_cpu_seconds() - cpu_before;
    ensure!(
        summary["learner"]["chunks_rejected"] == 0,
        "the run rejected chunks: {summary}"
    );
    let chunks_remote = summary["learner"]["chunks_remote"].as_u64().unwrap_or(0);
    ensure!(
        (chunks_remote > 0) == (args.grpc_actors > 0),
        "{chunks_remote} chunks came over grpc with --grpc-actors {}: {summary}",
        args.grpc_actors
    );
    let rows = read_metrics(&run_dir.join("metrics.csv"))?;
    ensure!(
        rows.len() >= 3,
        "the run made {} iterations; raise --steps for at least 3",
        rows.len()
    );
    let (first, last) = (&rows[0], &rows[rows.len() - 1]);
    let timed = &rows[1..];
    let mean = |field: fn(&IterationMetrics) -> f64| {
        timed.iter().map(field).sum::<f64>() / timed.len() as f64
    };
    let env_steps_per_s =
        (last.env_steps - first.env_steps) as f64 / (last.wall_s - first.wall_s).max(1e-9);

    let chunk = chunk_figures(args, &spec, &config, &runtime, &tag)?;
    let peaks = peak_rss(&summary);
    let figures = serde_json::json!({
        "scenario": args.scenario,
        "mode": args.mode.as_str(),
        "actors": args.actors,
        "grpc_actors": args.grpc_actors,
        "steps": last.env_steps,
        "iterations": rows.len(),
        "env_steps_per_s": env_steps_per_s,
        "rollout_s": mean(|r| r.rollout_s),
        "transport_s": mean(|r| r.transport_s),
        "discriminator_s": mean(|r| r.discriminator_s),
        "ppo_s": mean(|r| r.ppo_s),
        "iceoryx2_chunk_us": chunk.iceoryx2_us,
        "grpc_chunk_us": chunk.grpc_us,
        "grpc_over_iceoryx2": chunk.iceoryx2_us.zip(chunk.grpc_us).map(|(i, g)| g / i),
        "chunk_bytes": chunk.bytes,
        "launch_wall_s": launch_wall_s,
        "processes_cpu_s": processes_cpu_s,
        "env_steps_per_processes_cpu_s": last.env_steps as f64 / processes_cpu_s.max(1e-9),
        "rss_peak_mib_total": peaks.values().sum::<f64>(),
        "rss_peak_mib": peaks,
        "overrides": args.set,
        "demos": args.demos.as_ref().map(|d| d.display().to_string()),
    });
    if args.json {
        println!("{}", serde_json::to_string(&figures)?);
    } else {
        for (name, value) in figures.as_object().expect("an object") {
            println!("{name:<20}  {value}");
        }
    }
    Ok(())
}

/// The run's chunk delivered over each route: median microseconds (`None` where skipped).
struct ChunkFigures {
    bytes: usize,
    iceoryx2_us: Option<f64>,
    grpc_us: Option<f64>,
}

/// Delivers one chunk of the run's share size `--deliveries` times over iceoryx2 and over gRPC
/// (none with `--deliveries 0`; no gRPC figure for a chunk above the run's gRPC message limit,
/// e.g. SMAX's 51,200-step shares, which a gRPC actor could not send either).
fn chunk_figures(
    args: &TrainBenchArgs,
    spec: &ScenarioSpec,
    config: &RunConfig,
    runtime: &tokio::runtime::Runtime,
    tag: &str,
) -> anyhow::Result<ChunkFigures> {
    let dims = pegmarl_transport::rollout_chunk::chunk_dims(spec, config);
    let layout = ChunkLayout::new(dims)?;
    let bytes = CHUNK_HEADER_BYTES + layout.total_len() * 4;
    if args.deliveries == 0 {
        return Ok(ChunkFigures {
            bytes,
            iceoryx2_us: None,
            grpc_us: None,
        });
    }
    let payload = chunk_payload(&layout, &mut Xoshiro256PlusPlus::seed_from_u64(args.seed));
    let iceoryx2_us = median_us(iceoryx2_deliveries(tag, dims, &payload, args.deliveries)?);
    let fits_grpc = bytes < config.transport.grpc_max_message_bytes;
    if !fits_grpc {
        tracing::info!(
            chunk_bytes = bytes,
            grpc_max_message_bytes = config.transport.grpc_max_message_bytes,
            "no gRPC chunk figure: the run's chunk is above the gRPC message limit"
        );
    }
    let grpc_us = if fits_grpc {
        Some(median_us(grpc_deliveries(
            runtime,
            tag,
            dims,
            &payload,
            args.deliveries,
        )?))
    } else {
        None
    };
    Ok(ChunkFigures {
        bytes,
        iceoryx2_us: Some(iceoryx2_us),
        grpc_us,
    })
}

/// Each process's peak resident set (MiB) from the run's summary: the learner, every actor,
/// the discriminator service and the launcher (this process, whose figure is read after the
/// run and before the chunk deliveries).
fn peak_rss(summary: &serde_json::Value) -> std::collections::BTreeMap<String, f64> {
    let mut peaks = std::collections::BTreeMap::new();
    let mut add = |name: String, report: &serde_json::Value| {
        if let Some(mib) = report["rss_peak_mib"].as_f64() {
            peaks.insert(name, mib);
        }
    };
    add("learner".into(), &summary["learner"]);
    add("discriminator".into(), &summary["discriminator"]);
    add("launcher".into(), &summary["launcher"]);
    for actor in summary["actors"].as_array().into_iter().flatten() {
        add(format!("actor-{}", actor["actor_id"]), actor);
    }
    peaks
}

/// User + system CPU seconds of every child process this process has waited for.
fn children_cpu_seconds() -> f64 {
    // SAFETY: getrusage writes into the zeroed struct we pass; RUSAGE_CHILDREN is valid.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) != 0 {
            return f64::NAN;
        }
        usage
    };
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    seconds(usage.ru_utime) + seconds(usage.ru_stime)
}

/// The rows of a run's `metrics.csv` (empty cells, i.e. quantities the mode does not produce,
/// read as `NaN`).
fn read_metrics(path: &Path) -> anyhow::Result<Vec<IterationMetrics>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|c| *c == name)
            .with_context(|| format!("{} has no column `{name}`", path.display()))
    };
    let [
        iteration,
        env_steps,
        wall_s,
        rollout_s,
        transport_s,
        discriminator_s,
        ppo_s,
    ] = [
        "iteration",
        "env_steps",
        "wall_s",
        "rollout_s",
        "transport_s",
        "discriminator_s",
        "ppo_s",
    ]
    .map(column);
    let (iteration, env_steps, wall_s) = (iteration?, env_steps?, wall_s?);
    let (rollout_s, transport_s, discriminator_s, ppo_s) =
        (rollout_s?, transport_s?, discriminator_s?, ppo_s?);
    lines
        .enumerate()
        .map(|(i, line)| {
            let cells: Vec<&str> = line.split(',').collect();
            let cell = |c: usize| -> anyhow::Result<f64> {
                let raw = cells
                    .get(c)
                    .with_context(|| format!("{} row {}: too few cells", path.display(), i + 1))?;
                if raw.is_empty() {
                    return Ok(f64::NAN);
                }
                raw.parse()
                    .with_context(|| format!("{} row {}: `{raw}`", path.display(), i + 1))
            };
            let mut row = IterationMetrics::empty(cell(iteration)? as u64);
            row.env_steps = cell(env_steps)? as u64;
            row.wall_s = cell(wall_s)?;
            row.rollout_s = cell(rollout_s)?;
            row.transport_s = cell(transport_s)?;
            row.discriminator_s = cell(discriminator_s)?;
            row.ppo_s = cell(ppo_s)?;
            Ok(row)
        })
        .collect()
}

fn median_us(mut seconds: Vec<f64>) -> f64 {
    median(&mut seconds) * 1e6
}

fn bench_transport(tag: &str, route: &str) -> TransportConfig {
    TransportConfig {
        prefix: format!("pmbt{tag}_{route}_"),
        run_id: "bench-chunk".to_owned(),
        ..TransportConfig::default()
    }
}

/// Seconds from each `publish` to the chunk's arrival, validated, at `learner`, after
/// [`WARM_UP_DELIVERIES`] untimed ones; the same loop for both routes.
fn time_deliveries(
    learner: &mut LearnerEndpoint,
    deliveries: u32,
    route: &str,
    mut publish: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<Vec<f64>> {
    let mut times = Vec::with_capacity(deliveries as usize);
    for i in 0..WARM_UP_DELIVERIES + deliveries {
        let start = Instant::now();
        publish()?;
        let chunk = learner
            .recv_timeout(DELIVERY_PATIENCE)?
            .with_context(|| format!("{route}: no chunk within the delivery patience"))?;
        black_box(chunk.view().sections().rewards[0]);
        drop(chunk);
        if i >= WARM_UP_DELIVERIES {
            times.push(start.elapsed().as_secs_f64());
        }
    }
    Ok(times)
}

/// Seconds per delivery of `payload` through shared memory, actor and learner on this thread.
fn iceoryx2_deliveries(
    tag: &str,
    dims: ChunkDims,
    payload: &[f32],
    deliveries: u32,
) -> anyhow::Result<Vec<f64>> {
    let config = bench_transport(tag, "shm");
    let _release = pegmarl_transport::DomainRelease::new(&config);
    let node = TransportNode::create(&config, 1, "bench")?;
    let mut learner =
        LearnerEndpoint::create(&node, dims, 0..=0, 1, pegmarl_core::env::ValueBounds::ANY)?;
    let mut actor = TrajectoryPublisher::create(&node, 0, dims)?;
    let times = time_deliveries(&mut learner, deliveries, "iceoryx2", || {
        actor.publish_chunk(end_of_share(dims, payload))?;
        Ok(())
    })?;
    let c = learner.trajectories().counters();
    ensure!(
        c.accepted == u64::from(WARM_UP_DELIVERIES + deliveries) && c.remote == 0,
        "iceoryx2: accepted {} of {} chunks",
        c.accepted,
        WARM_UP_DELIVERIES + deliveries
    );
    Ok(times)
}

/// Seconds per delivery of `payload` over a gRPC link to an ingest server on loopback, into
/// a receiver on this thread.
fn grpc_deliveries(
    runtime: &tokio::runtime::Runtime,
    tag: &str,
    dims: ChunkDims,
    payload: &[f32],
    deliveries: u32,
) -> anyhow::Result<Vec<f64>> {
    let config = bench_transport(tag, "grpc");
    let _release = pegmarl_transport::DomainRelease::new(&config);
    let node = TransportNode::create(&config, 1, "bench")?;
    let mut learner =
        LearnerEndpoint::create(&node, dims, 0..=0, 1, pegmarl_core::env::ValueBounds::ANY)?;
    let inbox = learner.open_remote_inbox(config.learner_queue_chunks)?;
    let listener = runtime.block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))?;
    let server = IngestServer::start(
        runtime.handle(),
        listener,
        inbox,
        node.run_id_hash(),
        payload.len(),
        1,
        IngestOptions::from_transport(&config, 1),
    )?;
    let url = format!("http://{}", server.local_addr());
    let mut link = GrpcLink::connect(runtime.handle(), &config, &url, 0, dims, 1)?;
    let times = time_deliveries(&mut learner, deliveries, "grpc", || {
        link.publish(end_of_share(dims, payload))?;
        Ok(())
    })?;
    let forwarded = link.close();
    server.shutdown_blocking(runtime.handle())?;
    let c = learner.trajectories().counters();
    let sent = u64::from(WARM_UP_DELIVERIES + deliveries);
    ensure!(
        c.accepted == sent && c.remote == sent && forwarded == Some(sent),
        "grpc: accepted {} of {sent} chunks (forwarded {forwarded:?})",
        c.accepted
    );
    Ok(times)
}

/// A whole share of policy version 0, as the benchmarked actors send it.
fn end_of_share(dims: ChunkDims, payload: &[f32]) -> OutgoingChunk<'_> {
    OutgoingChunk {
        steps_per_env: dims.steps_per_env,
        payload,
        policy_version: 0,
        flags: ChunkFlags::END_OF_SHARE,
        summary: EpisodeSummary::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_learner::metrics::MetricsWriter;

    #[test]
    fn metrics_written_by_the_learner_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let mut writer = MetricsWriter::open(dir.path(), false).unwrap();
        for i in 1..=3u64 {
            let mut row = IterationMetrics::empty(i);
            row.env_steps = i * 4096;
            row.wall_s = 0.5 * i as f64;
            row.rollout_s = 0.01 * i as f64;
            row.ppo_s = 0.25;
            // transport_s and discriminator_s stay NaN: empty cells.
            writer.append(&row).unwrap();
        }
        let rows = read_metrics(&dir.path().join("metrics.csv")).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!((rows[2].iteration, rows[2].env_steps), (3, 12_288));
        assert_eq!(
            (rows[1].wall_s, rows[1].rollout_s, rows[1].ppo_s),
            (1.0, 0.02, 0.25)
        );
        assert!(rows[0].transport_s.is_nan() && rows[0].discriminator_s.is_nan());
    }
}
