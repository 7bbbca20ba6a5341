//! `pegmarl bench discriminator`: the discriminator service end to end over gRPC on loopback.
//!
//! A real server (its own tokio runtime and threads) serves lava-2 BFS-expert demonstrations on
//! `127.0.0.1:0`; a real tonic load generator (a second runtime) measures
//! - `shaped_reward_rows_per_s`: rows per second of 4096-row `ShapedReward` calls from
//!   `--bulk-clients` connections, each sending its next request when the previous one returns;
//! - `update_rows_per_s`: policy rows per second of sequential `Update` calls (4096 rows for each
//!   of the two agents per call, default discriminator config);
//! - `small_p50_ms_c1`, `small_p99_ms_c{1,16,64}`: latency percentiles of 16-row `ShapedReward`
//!   calls with 1, 16 and 64 concurrent clients, each on its own HTTP/2 connection.

use super::{parse_seconds, report};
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
use tonic::transport::{Channel, Endpoint};

/// Options of `pegmarl bench discriminator`.
#[derive(Debug, Args)]
pub struct DiscriminatorArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Seconds per measurement.
    #[arg(long, default_value = "2.0", value_parser = parse_seconds)]
    seconds: f64,
    /// Concurrent connections sending the 4096-row batches.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=256))]
    bulk_clients: u32,
    /// Worker threads of the server's runtime.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=256))]
    server_threads: u32,
    /// Worker threads of the load generator's runtime.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=256))]
    client_threads: u32,
    /// Seed of the demonstrations, networks and request contents.
    #[arg(long, default_value_t = 1)]
    seed: u64,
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

async fn connect(addr: SocketAddr) -> anyhow::Result<DiscriminatorServiceClient<Channel>> {
    let channel = Endpoint::from_shared(format!("http://{addr}"))?
        .tcp_nodelay(true)
        .connect()
        .await
        .with_context(|| format!("connecting to {addr}"))?;
    Ok(DiscriminatorServiceClient::new(channel)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20))
}

/// `clients` connections each calling `ShapedReward` with `req` back to back for `seconds`;
/// returns (rows answered, elapsed seconds, every latency).
async fn shaped_load(
    addr: SocketAddr,
    clients: usize,
    req: pb::ShapedRewardRequest,
    seconds: f64,
) -> anyhow::Result<(u64, f64, Vec<Duration>)> {
    let mut conns = Vec::with_capacity(clients);
    for _ in 0..clients {
        let mut c = connect(addr).await?;
        // Warm-up call: connection, server buffers and scorer pool.
        c.shaped_reward(req.clone()).await?;
        conns.push(c);
    }
    let deadline = Instant::now() + Duration::from_secs_f64(seconds);
    let start = Instant::now();
    let tasks: Vec<_> = conns
        .into_iter()
        .map(|mut c| {
            let req = req.clone();
            tokio::spawn(async move {
                let mut latencies = Vec::new();
                let mut rows = 0u64;
                while Instant::now() < deadline {
                    let t = Instant::now();
                    let r = c.shaped_reward(req.clone()).await?.into_inner();
                    latencies.push(t.elapsed());
                    rows += r.shaped_rewards.len() as u64;
                }
                anyhow::Ok((rows, latencies))
            })
        })
        .collect();
    let mut rows = 0;
    let mut latencies = Vec::new();
    for t in tasks {
        let (r, l) = t.await??;
        rows += r;
        latencies.extend(l);
    }
    Ok((rows, start.elapsed().as_secs_f64(), latencies))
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
    let settings = ServiceSettings::from_run_config(&config);
    let demos = bfs_demo_set(&config.scenario, 20, args.seed)?;
    let discriminator = Discriminator::new(settings, demos)?;

    let server_rt = runtime(args.server_threads, "disc-server")?;
    let listener = server_rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))?;
    let addr = listener.local_addr()?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = server_rt.spawn(serve(discriminator, listener, async {
        let _ = stopped.await;
    }));

    let client_rt = runtime(args.client_threads, "disc-load")?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(args.seed ^ 0xbe9c);
    let figures = client_rt.block_on(async {
        let mut figures = Vec::new();
        let bulk = request(0, BULK_ROWS, &mut rng);
        let (rows, secs, _) =
            shaped_load(addr, args.bulk_clients as usize, bulk, args.seconds).await?;
        figures.push(("shaped_reward_rows_per_s".to_owned(), rows as f64 / secs));
        figures.push((
            "shaped_reward_clients".to_owned(),
            f64::from(args.bulk_clients),
        ));

        let mut client = connect(addr).await?;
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
        for c in SMALL_CONCURRENCY {
            let (_, _, mut latencies) = shaped_load(addr, c, small.clone(), args.seconds).await?;
            latencies.sort_unstable();
            figures.push((
                format!("small_p50_ms_c{c}"),
                percentile_ms(&latencies, 0.50),
            ));
            figures.push((
                format!("small_p99_ms_c{c}"),
                percentile_ms(&latencies, 0.99),
            ));
        }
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
}
