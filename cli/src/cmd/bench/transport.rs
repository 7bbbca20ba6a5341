//! `pegmarl bench transport`: one trajectory chunk through iceoryx2 shared memory.
//!
//! The chunk has the lava-4 shape (4 agents, global state and observation of 8, personal state
//! of 2, 5 actions) with `--envs` × `--steps` steps (default 16 × 256, about 1 MiB). Figures:
//!
//! - `iceoryx2_chunk_us`: publish (copy into shared memory, send, notify) + wake-up + receive +
//!   full validation + release of one chunk, actor and learner on one thread, so no scheduling
//!   between processes is in the figure; `iceoryx2_chunk_mb_per_s` is the same as bandwidth;
//! - `iceoryx2_stream_chunk_us`: per chunk when an actor thread streams chunks to a learner
//!   thread that blocks on its WaitSet (pipelined, with backpressure);
//! - `validate_chunk_us`: validation alone on a chunk in ordinary memory, for the share of the
//!   round trip that is checking every value.

use super::{measure, parse_seconds, report};
use clap::Args;
use pegmarl_core::config::TransportConfig;
use pegmarl_transport::{
    ChunkDims, ChunkFlags, ChunkHeader, ChunkLayout, ChunkView, Done, ExpectedChunks,
    LearnerEndpoint, TrajectoryPublisher, TransportNode, run_id_hash,
};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Options of `pegmarl bench transport`.
#[derive(Debug, Args)]
pub struct TransportArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Seconds per measurement.
    #[arg(long, default_value = "1.0", value_parser = parse_seconds)]
    seconds: f64,
    /// Environments per chunk.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=4096))]
    envs: u32,
    /// Steps per environment per chunk.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(1..=65_536))]
    steps: u32,
    /// Seed of the chunk contents.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// How long the learner side waits for a chunk before the benchmark calls the transport
/// broken.
const RECV_PATIENCE: Duration = Duration::from_secs(10);

fn lava4(envs: u32, steps: u32) -> ChunkDims {
    ChunkDims {
        num_envs: envs,
        steps_per_env: steps,
        num_agents: 4,
        global_state_dim: 8,
        obs_dim: 8,
        personal_dim: 2,
        num_actions: 5,
    }
}

/// A chunk with plausible, valid contents.
pub(crate) fn chunk_payload(layout: &ChunkLayout, rng: &mut Xoshiro256PlusPlus) -> Vec<f32> {
    let mut data: Vec<f32> = (0..layout.total_len())
        .map(|_| rng.random_range(0.0..1.0))
        .collect();
    let s = layout
        .sections_mut(&mut data)
        .expect("buffer sized by its layout");
    s.avail_actions.fill(1.0);
    for a in s.actions.iter_mut() {
        *a = rng.random_range(0..layout.dims().num_actions) as f32;
    }
    for l in s.log_probs.iter_mut() {
        *l = -rng.random_range(0.0..3.0f32);
    }
    // No episode ends inside: the benchmarks send the empty episode summary, which the learner
    // checks against the dones.
    s.dones.fill(Done::Running.as_f32());
    data
}

fn bench_config(tag: &str) -> TransportConfig {
    TransportConfig {
        prefix: format!("pmbench{}_{tag}_", std::process::id()),
        run_id: "bench".to_owned(),
        ..TransportConfig::default()
    }
}

/// Runs the transport benchmarks and prints the figures.
pub fn run(args: &TransportArgs) -> anyhow::Result<()> {
    let dims = lava4(args.envs, args.steps);
    let layout = ChunkLayout::new(dims)?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(args.seed);
    let payload = chunk_payload(&layout, &mut rng);
    let chunk_bytes = (layout.total_len() * 4 + size_of::<ChunkHeader>()) as f64;
    let mut figures = vec![("chunk_bytes".to_owned(), chunk_bytes)];

    // Actor and learner on one thread: every chunk goes all the way before the next.
    {
        let config = bench_config("one");
        let _release = pegmarl_transport::DomainRelease::new(&config);
        let node = TransportNode::create(&config, 1, "bench")?;
        let mut learner =
            LearnerEndpoint::create(&node, dims, 0..=0, 1, pegmarl_core::env::ValueBounds::ANY)?;
        let mut actor = TrajectoryPublisher::create(&node, 0, dims)?;
        let mut failure = None;
        let m = measure(args.seconds, || {
            if failure.is_some() {
                return;
            }
            let round_trip = actor
                .publish(args.steps, &payload, 0, ChunkFlags::NONE)
                .and_then(|_| learner.recv_timeout(RECV_PATIENCE));
            match round_trip {
                Ok(Some(chunk)) => {
                    black_box(chunk.view().sections().rewards[0]);
                }
                Ok(None) => failure = Some("no chunk within the receive patience".to_owned()),
                Err(e) => failure = Some(e.to_string()),
            }
        });
        if let Some(reason) = failure {
            anyhow::bail!("transport benchmark failed: {reason}");
        }
        let accepted = learner.trajectories().counters().accepted;
        anyhow::ensure!(
            accepted == m.calls + 1,
            "learner accepted {accepted} of {} chunks",
            m.calls + 1
        );
        let seconds_per_chunk = m.wall_s / m.calls as f64;
        figures.push(("iceoryx2_chunk_us".to_owned(), seconds_per_chunk * 1e6));
        figures.push((
            "iceoryx2_chunk_mb_per_s".to_owned(),
            chunk_bytes / seconds_per_chunk / 1e6,
        ));
    }

    // Actor thread streaming to the learner thread.
    {
        let config = bench_config("stream");
        let _release = pegmarl_transport::DomainRelease::new(&config);
        let node = TransportNode::create(&config, 1, "bench-learner")?;
        let mut learner =
            LearnerEndpoint::create(&node, dims, 0..=0, 1, pegmarl_core::env::ValueBounds::ANY)?;
        let budget = Duration::from_secs_f64(args.seconds);
        let actor_payload = payload.clone();
        let steps = args.steps;
        let actor = std::thread::spawn(move || -> anyhow::Result<u64> {
            let node = TransportNode::create(&config, 1, "bench-actor")?;
            let mut publisher = TrajectoryPublisher::create(&node, 0, dims)?;
            let start = Instant::now();
            let mut sent = 0u64;
            while start.elapsed() < budget {
                publisher.publish(steps, &actor_payload, 0, ChunkFlags::NONE)?;
                sent += 1;
            }
            // The end marker: the learner stops at the first chunk flagged END_OF_SHARE.
            publisher.publish(steps, &actor_payload, 0, ChunkFlags::END_OF_SHARE)?;
            Ok(sent + 1)
        });
        let mut received = 0u64;
        let mut start = None;
        loop {
            let Some(chunk) = learner.recv_timeout(RECV_PATIENCE)? else {
                anyhow::bail!("transport benchmark failed: the actor thread stopped sending");
            };
            // Timed from the first chunk on, so the actor's set-up is not in the figure.
            start.get_or_insert_with(Instant::now);
            received += 1;
            if chunk.view().flags().contains(ChunkFlags::END_OF_SHARE) {
                break;
            }
        }
        let elapsed = start.map_or(0.0, |s| s.elapsed().as_secs_f64());
        let sent = actor
            .join()
            .map_err(|_| anyhow::anyhow!("actor thread panicked"))??;
        anyhow::ensure!(
            sent == received,
            "actor sent {sent}, learner got {received}"
        );
        if received > 1 {
            figures.push((
                "iceoryx2_stream_chunk_us".to_owned(),
                elapsed / (received - 1) as f64 * 1e6,
            ));
        }
    }

    // Validation alone.
    {
        let header = ChunkHeader {
            magic: pegmarl_transport::CHUNK_MAGIC,
            layout_version: pegmarl_transport::CHUNK_LAYOUT_VERSION,
            run_id_hash: run_id_hash("bench"),
            num_envs: dims.num_envs,
            steps_per_env: dims.steps_per_env,
            num_agents: dims.num_agents,
            global_state_dim: dims.global_state_dim,
            obs_dim: dims.obs_dim,
            personal_dim: dims.personal_dim,
            num_actions: dims.num_actions,
            payload_len: layout.total_len() as u64,
            ..ChunkHeader::default()
        };
        let expected = ExpectedChunks {
            run_id_hash: run_id_hash("bench"),
            dims,
            policy_versions: 0..=0,
            values: pegmarl_core::env::ValueBounds::ANY,
        };
        ChunkView::parse(&header, &payload, &expected)?;
        let m = measure(args.seconds, || {
            black_box(ChunkView::parse(&header, black_box(&payload), &expected).is_ok());
        });
        figures.push((
            "validate_chunk_us".to_owned(),
            m.wall_s / m.calls as f64 * 1e6,
        ));
    }
    report(&figures, args.json)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn benchmark_payload_is_a_valid_chunk() {
        let dims = lava4(3, 5);
        let layout = ChunkLayout::new(dims).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let payload = chunk_payload(&layout, &mut rng);
        let header = ChunkHeader {
            magic: pegmarl_transport::CHUNK_MAGIC,
            layout_version: pegmarl_transport::CHUNK_LAYOUT_VERSION,
            run_id_hash: 7,
            num_envs: 3,
            steps_per_env: 5,
            num_agents: 4,
            global_state_dim: 8,
            obs_dim: 8,
            personal_dim: 2,
            num_actions: 5,
            payload_len: layout.total_len() as u64,
            ..ChunkHeader::default()
        };
        let expected = ExpectedChunks {
            run_id_hash: 7,
            dims,
            policy_versions: 0..=0,
            values: pegmarl_core::env::ValueBounds::ANY,
        };
        ChunkView::parse(&header, &payload, &expected).unwrap();
    }
}
