//! `pegmarl bench discriminator`: the discriminator service end to end over gRPC on loopback.
//!
//! A real server (its own tokio runtime and threads) serves lava-2 BFS-expert demonstrations on
//! `127.0.0.1:0`; a real tonic load generator (a second runtime) measures
//! - `shaped_reward_rows_per_s`: rows per second of 4096-row `ShapedReward` calls from
//!   `--bulk-clients` connections, each sending its next request when the previous one returns;
//! - `update_rows_per_s`: policy rows per second of sequential `Update` calls (4096 rows for each
//!   of the two agents per call, default discriminator config);
//! - `small_handler_us`: microseconds per 16-row `ShapedReward` through the service's handler
//!   in-process (validation, scoring, reward), i.e. the part of a small request that is not gRPC;
//! - `small_p50_ms_c1`, `small_p99_ms_c{1,16,64}`: latency percentiles of 16-row `ShapedReward`
//!   calls with 1, 16 and 64 concurrent clients, each on its own HTTP/2 connection. Each
//!   concurrency runs `--trials` trials on the same connections, round-robin with the other
//!   concurrencies; the figure is the median of the trials' percentiles, and
//!   `small_p99_ms_c{c}_worst` and `steal_ms_c{c}` (CPU time the hypervisor took from this
//!   machine during those trials) show what the median left out.
//!
//! The server and the load generator share the machine, so by default each runtime gets half of
//! the cores: with more busy worker threads than cores, a worker descheduled by the kernel holds
//! the requests queued on it for a time slice (tokio workers steal only when they run dry, which
//! a saturated closed loop never does).

use super::{median, parse_seconds, report};
use anyhow::Context;
use clap::Args;
use pb::discriminator_service_client::DiscriminatorServiceClient;
use pegmarl_core::config::RunConfig;
use pegmarl_core::demo::bfs_demo_set;
use pegmarl_discriminator::{Discriminator, ServiceSettings, serve};
use pegmarl_proto::discriminator::v1 as pb;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tonic::transport::Channel;

/// Options of `pegmarl bench discriminator`.
#[derive(Debug, Args)]
pub struct DiscriminatorArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Seconds per throughput measurement (`ShapedReward` 4096-row batches, `Update`).
    #[arg(long, default_value = "2.0", value_parser = parse_seconds)]
    seconds: f64,
    /// Trials per small-request concurrency (1, 16, 64 clients); the latency figures are the
    /// median over the trials, so one stall of the machine moves one trial, not the figure.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=100))]
    trials: u32,
    /// Seconds per small-request trial.
    #[arg(long, default_value = "1.0", value_parser = parse_seconds)]
    trial_seconds: f64,
    /// Concurrent connections sending the 4096-row batches.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=256))]
    bulk_clients: u32,
    /// Worker threads of the server's runtime [default: half of the available cores, at least 1].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    server_threads: Option<u32>,
    /// Worker threads of the load generator's runtime [default: the other half of the cores, at
    /// least 1].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    client_threads: Option<u32>,
    /// Serve and connect over TLS (a self-signed certificate for 127.0.0.1, made for the run),
    /// to measure what TLS costs against a run without it.
    #[arg(long)]
    tls: bool,
    /// Seed of the demonstrations, networks and request contents.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Where the load generator connects: the server's address and, over TLS, the certificate it
/// trusts.
#[derive(Debug, Clone)]
struct Target {
    addr: SocketAddr,
    ca: Option<std::path::PathBuf>,
}

const BULK_ROWS: usize = 4096;
const SMALL_ROWS: usize = 16;
const SMALL_CONCURRENCY: [usize; 3] = [1, 16, 64];

fn runtime(threads: u32, name: &str) -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(threads as usize)
        .thread_name(name)
        .enable_all()
        .build()
        .with_context(|| format!("building the {name} runtime"))
}

/// Worker threads of the server's and the load generator's runtimes: as given, otherwise half
/// of the cores each (the server gets the odd one).
fn threads(args: &DiscriminatorArgs) -> (u32, u32) {
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get()) as u32;
    let client = args.client_threads.unwrap_or((cores / 2).max(1));
    let server = args
        .server_threads
        .unwrap_or(cores.saturating_sub(client).max(1));
    (server, client)
}

/// Random lava-2 personal transitions (cells of the 10×10 grid, normalised).
fn request(agent: u32, rows: usize, rng: &mut impl Rng) -> pb::ShapedRewardRequest {
    let mut cell = || rng.random_range(0..10u32) as f32 / 9.0;
    let states: Vec<f32> = (0..rows * 2).map(|_| cell()).collect();
    let next_states: Vec<f32> = (0..rows * 2).map(|_| cell()).collect();
    pb::ShapedRewardRequest {
        batch: Some(pb::TransitionBatch {
            agent,
            states,
            actions: (0..rows).map(|_| rng.random_range(0..5)).collect(),
            next_states,
        }),
        env_rewards: (0..rows).map(|_| rng.random_range(-1.0..1.0)).collect(),
        eta: None,
    }
}

async fn connect(target: &Target) -> anyhow::Result<DiscriminatorServiceClient<Channel>> {
    let addr = target.addr;
    let channel = pegmarl_proto::tls::client_endpoint(
        &format!("http://{addr}"),
        "service.tls",
        target.ca.as_deref().map(|ca| ("cert", ca)),
        None,
    )?
    .tcp_nodelay(true)
    .connect()
    .await
    .with_context(|| format!("connecting to {addr}"))?;
    Ok(DiscriminatorServiceClient::new(channel)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20))
}

/// `clients` connections to `target`, each warmed with one call of `req` (connection, server
/// buffers, scorer pool).
async fn connect_warm(
    target: &Target,
    clients: usize,
    req: &pb::ShapedRewardRequest,
) -> anyhow::Result<Vec<DiscriminatorServiceClient<Channel>>> {
    let mut conns = Vec::with_capacity(clients);
    for _ in 0..clients {
        let mut c = connect(target).await?;
        c.shaped_reward(req.clone()).await?;
        conns.push(c);
    }
    Ok(conns)
}

/// One closed-loop load: every connection calls `ShapedReward` with `req` back to back for
/// `seconds`.
struct Load {
    /// The connections, handed back for the next load.
    conns: Vec<DiscriminatorServiceClient<Channel>>,
    /// Rows answered.
    rows: u64,
    /// Wall-clock seconds from the first call to the last answer.
    secs: f64,
    /// Latency of every call, sorted.
    latencies: Vec<Duration>,
}

async fn shaped_load(
    conns: Vec<DiscriminatorServiceClient<Channel>>,
    req: &pb::ShapedRewardRequest,
    seconds: f64,
) -> anyhow::Result<Load> {
    let deadline = Instant::now() + Duration::from_secs_f64(seconds);
    let start = Instant::now();
    let tasks: Vec<_> = conns
        .into_iter()
        .map(|mut c| {
            let req = req.clone();
            tokio::spawn(async move {
                let mut latencies = Vec::with_capacity(1 << 14);
                let mut rows = 0u64;
                while Instant::now() < deadline {
                    let t = Instant::now();
                    let r = c.shaped_reward(req.clone()).await?.into_inner();
                    latencies.push(t.elapsed());
                    rows += r.shaped_rewards.len() as u64;
                }
                anyhow::Ok((c, rows, latencies))
            })
        })
        .collect();
    let mut load = Load {
        conns: Vec::with_capacity(tasks.len()),
        rows: 0,
        secs: 0.0,
        latencies: Vec::new(),
    };
    for t in tasks {
        let (c, r, l) = t.await??;
        load.conns.push(c);
        load.rows += r;
        load.latencies.extend(l);
    }
    load.secs = start.elapsed().as_secs_f64();
    load.latencies.sort_unstable();
    Ok(load)
}

/// Microseconds per call of the service's `ShapedReward` handler called in-process with `req`
/// (validation, scoring, reward; no transport), over `seconds` after 100 warm-up calls.
async fn handler_us(
    discriminator: &Discriminator,
    req: &pb::ShapedRewardRequest,
    seconds: f64,
) -> anyhow::Result<f64> {
    use pb::discriminator_service_server::DiscriminatorService;
    for _ in 0..100 {
        discriminator
            .shaped_reward(tonic::Request::new(req.clone()))
            .await?;
    }
    let (mut calls, start) = (0u64, Instant::now());
    while start.elapsed().as_secs_f64() < seconds {
        std::hint::black_box(
            discriminator
                .shaped_reward(tonic::Request::new(req.clone()))
                .await?,
        );
        calls += 1;
    }
    Ok(start.elapsed().as_secs_f64() * 1e6 / calls as f64)
}

/// Milliseconds of CPU time the hypervisor has given to other guests since boot (`steal` in
/// `/proc/stat`, summed over all CPUs); `None` where that is unavailable. Differences of two
/// readings give the steal time in between.
fn steal_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let ticks: u64 = stat
        .lines()
        .next()?
        .strip_prefix("cpu ")?
        .split_whitespace()
        .nth(7)?
        .parse()
        .ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| ticks as f64 * 1e3 / hz as f64)
}

/// The small-request measurements of one concurrency.
struct SmallPhase {
    clients: usize,
    conns: Vec<DiscriminatorServiceClient<Channel>>,
    /// Sorted latencies of each trial so far.
    trials: Vec<Vec<Duration>>,
    /// Steal time summed over its trials (`None` where unavailable).
    steal_ms: Option<f64>,
}

/// Latency figures of one concurrency over several trials.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TrialFigures {
    /// Median over the trials of each trial's median latency (ms).
    p50_ms: f64,
    /// Median over the trials of each trial's 99th percentile (ms).
    p99_ms: f64,
    /// Largest 99th percentile of any trial (ms).
    p99_worst_ms: f64,
}

/// Summarises trials given as the sorted latencies of each.
fn trial_figures(trials: &[Vec<Duration>]) -> TrialFigures {
    let mut p50: Vec<f64> = trials.iter().map(|l| percentile_ms(l, 0.50)).collect();
    let mut p99: Vec<f64> = trials.iter().map(|l| percentile_ms(l, 0.99)).collect();
    TrialFigures {
        p50_ms: median(&mut p50),
        p99_ms: median(&mut p99),
        p99_worst_ms: p99.iter().copied().fold(f64::NAN, f64::max),
    }
}

fn percentile_ms(sorted: &[Duration], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i].as_secs_f64() * 1e3
}

/// Runs the discriminator service benchmarks and prints the figures.
pub fn run(args: &DiscriminatorArgs) -> anyhow::Result<()> {
    let mut config = RunConfig::default();
    config.service.bind = "127.0.0.1:0".into();
    config.service.metrics_interval_s = 3600;
    config.seed = args.seed;
    // Over TLS: a certificate made for this run, in a directory removed at the end.
    let tls_dir = tempfile::tempdir()?;
    let ca = if args.tls {
        let (cert, key) =
            crate::cmd::tls::write_self_signed(tls_dir.path(), &["127.0.0.1".to_owned()])?;
        config.service.tls.cert = Some(cert.clone());
        config.service.tls.key = Some(key);
        Some(cert)
    } else {
        None
    };
    let settings = ServiceSettings::from_run_config(&config);
    let demos = bfs_demo_set(&config.scenario, 20, args.seed)?;
    let discriminator = Discriminator::new(settings, demos)?;
    let in_process = discriminator.clone();

    let (server_threads, client_threads) = threads(args);
    let server_rt = runtime(server_threads, "disc-server")?;
    let listener = server_rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))?;
    let target = Target {
        addr: listener.local_addr()?,
        ca,
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = server_rt.spawn(serve(discriminator, listener, async {
        let _ = stopped.await;
    }));

    let client_rt = runtime(client_threads, "disc-load")?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(args.seed ^ 0xbe9c);
    let figures = client_rt.block_on(async {
        let mut figures = vec![
            ("server_threads".to_owned(), f64::from(server_threads)),
            ("client_threads".to_owned(), f64::from(client_threads)),
            ("tls".to_owned(), f64::from(u8::from(args.tls))),
        ];
        let bulk = request(0, BULK_ROWS, &mut rng);
        let conns = connect_warm(&target, args.bulk_clients as usize, &bulk).await?;
        let load = shaped_load(conns, &bulk, args.seconds).await?;
        figures.push((
            "shaped_reward_rows_per_s".to_owned(),
            load.rows as f64 / load.secs,
        ));
        figures.push((
            "shaped_reward_clients".to_owned(),
            f64::from(args.bulk_clients),
        ));

        let mut client = connect(&target).await?;
        let update = pb::UpdateRequest {
            batches: (0..2)
                .map(|agent| {
                    request(agent, BULK_ROWS, &mut rng)
                        .batch
                        .expect("built with a batch")
                })
                .collect(),
        };
        client.update(update.clone()).await?;
        let (mut calls, start) = (0u64, Instant::now());
        while start.elapsed().as_secs_f64() < args.seconds {
            client.update(update.clone()).await?;
            calls += 1;
        }
        let secs = start.elapsed().as_secs_f64();
        figures.push((
            "update_rows_per_s".to_owned(),
            (calls * 2 * BULK_ROWS as u64) as f64 / secs,
        ));

        let small = request(1, SMALL_ROWS, &mut rng);
        figures.push((
            "small_handler_us".to_owned(),
            handler_us(&in_process, &small, args.trial_seconds).await?,
        ));
        let mut phases = Vec::with_capacity(SMALL_CONCURRENCY.len());
        for c in SMALL_CONCURRENCY {
            phases.push(SmallPhase {
                clients: c,
                conns: connect_warm(&target, c, &small).await?,
                trials: Vec::with_capacity(args.trials as usize),
                steal_ms: Some(0.0),
            });
        }
        // Round-robin over the concurrencies, so that a slow spell of the machine lands on one
        // trial of each rather than on every trial of one.
        for trial in 0..args.trials {
            for phase in &mut phases {
                let before = steal_ms();
                let load =
                    shaped_load(std::mem::take(&mut phase.conns), &small, args.trial_seconds)
                        .await?;
                let steal = before.zip(steal_ms()).map(|(a, b)| b - a);
                tracing::debug!(
                    clients = phase.clients,
                    trial,
                    calls = load.latencies.len(),
                    p50_ms = percentile_ms(&load.latencies, 0.50),
                    p99_ms = percentile_ms(&load.latencies, 0.99),
                    steal_ms = steal,
                    "small-request trial"
                );
                phase.conns = load.conns;
                phase.trials.push(load.latencies);
                phase.steal_ms = phase.steal_ms.zip(steal).map(|(a, b)| a + b);
            }
        }
        for phase in &phases {
            let (c, t) = (phase.clients, trial_figures(&phase.trials));
            figures.push((format!("small_p50_ms_c{c}"), t.p50_ms));
            figures.push((format!("small_p99_ms_c{c}"), t.p99_ms));
            figures.push((format!("small_p99_ms_c{c}_worst"), t.p99_worst_ms));
            if let Some(steal) = phase.steal_ms {
                figures.push((format!("steal_ms_c{c}"), steal));
            }
        }
        figures.push(("trials".to_owned(), f64::from(args.trials)));
        anyhow::Ok(figures)
    })?;
    let _ = stop.send(());
    server_rt
        .block_on(server)
        .context("server task")?
        .context("server")?;
    report(&figures, args.json)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_hand() {
        let d: Vec<Duration> = (1..=100).map(Duration::from_millis).collect();
        assert_eq!(percentile_ms(&d, 0.5), 50.0);
        assert_eq!(percentile_ms(&d, 0.99), 99.0);
        assert_eq!(percentile_ms(&d[..1], 0.99), 1.0);
        assert!(percentile_ms(&[], 0.5).is_nan());
    }

    #[test]
    fn trial_figures_take_the_median_trial_and_keep_the_worst() {
        // Five trials of 100 calls at 1..=100 µs times a per-trial scale; one stalled trial.
        let trial = |scale: u64| -> Vec<Duration> {
            (1..=100)
                .map(|i| Duration::from_micros(i * scale))
                .collect()
        };
        let trials = [trial(10), trial(20), trial(1000), trial(30), trial(40)];
        let t = trial_figures(&trials);
        // p99 of each trial: 0.99, 1.98, 99, 2.97, 3.96 ms; p50: 0.5, 1, 50, 1.5, 2 ms.
        assert!((t.p99_ms - 2.97).abs() < 1e-9, "{t:?}");
        assert!((t.p50_ms - 1.5).abs() < 1e-9, "{t:?}");
        assert!((t.p99_worst_ms - 99.0).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn steal_time_reads_and_grows_monotonically() {
        let (a, b) = (steal_ms(), steal_ms());
        if cfg!(target_os = "linux") {
            let (a, b) = (a.expect("/proc/stat steal"), b.expect("/proc/stat steal"));
            assert!(a >= 0.0 && b >= a, "{a} then {b}");
        }
    }
}
