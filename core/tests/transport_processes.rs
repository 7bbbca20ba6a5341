//! Learner and actor in two processes: this test binary runs the learner and starts itself
//! again as the actor (selected by an environment variable), under a prefix of its own.

use pegmarl_core::config::TransportConfig;
use pegmarl_core::transport::{
    ChunkDims, ChunkFlags, ChunkLayout, LearnerEndpoint, PolicySubscriber, TrajectoryPublisher,
    TransportNode,
};
use std::process::{Command, ExitCode};
use std::time::Duration;

/// Set (to the iceoryx2 prefix) in the child process: it runs the actor.
const ACTOR_PREFIX_ENV: &str = "PEGMARL_TEST_ACTOR_PREFIX";
const CHUNKS: u64 = 200;
const PARAMS: usize = 64;
/// Bound for waits that end as soon as the other process acts.
const PATIENCE: Duration = Duration::from_secs(30);

fn config(prefix: String) -> TransportConfig {
    TransportConfig {
        prefix,
        run_id: "two-processes".to_owned(),
        learner_queue_chunks: 2,
        ..TransportConfig::default()
    }
}

fn dims() -> ChunkDims {
    ChunkDims {
        num_envs: 4,
        steps_per_env: 8,
        num_agents: 2,
        global_state_dim: 4,
        obs_dim: 4,
        personal_dim: 2,
        num_actions: 5,
    }
}

fn weights(version: u64) -> Vec<f32> {
    (0..PARAMS)
        .map(|i| version as f32 + i as f32 * 1e-3)
        .collect()
}

fn actor(prefix: String) {
    let node = TransportNode::create(&config(prefix), 1, "actor-0").unwrap();
    let mut policy = PolicySubscriber::create(&node, PARAMS).unwrap();
    let current = policy.wait_for_version(1, PATIENCE).unwrap().unwrap();
    assert_eq!(current.weights(), &weights(1)[..]);
    let mut publisher = TrajectoryPublisher::create(&node, 0, dims()).unwrap();
    let layout = ChunkLayout::new(dims()).unwrap();
    let mut data = vec![0.0; layout.total_len()];
    for i in 0..CHUNKS {
        layout
            .sections_mut(&mut data)
            .unwrap()
            .rewards
            .fill(i as f32);
        let flags = if i + 1 == CHUNKS {
            ChunkFlags::END_OF_SHARE
        } else {
            ChunkFlags::NONE
        };
        assert_eq!(publisher.publish(8, &data, 1, flags).unwrap(), i);
    }
    // Version 2 is the learner's answer to the whole share: only then may the actor go.
    let next = policy.wait_for_version(2, PATIENCE).unwrap().unwrap();
    assert_eq!(next.weights(), &weights(2)[..]);
}

fn learner() {
    let prefix = format!("pp{}_", std::process::id());
    let node = TransportNode::create(&config(prefix.clone()), 1, "learner").unwrap();
    let mut learner = LearnerEndpoint::create(&node, dims(), 1..=1, PARAMS).unwrap();
    learner.publish_policy(1, &weights(1)).unwrap();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .env(ACTOR_PREFIX_ENV, &prefix)
        .spawn()
        .unwrap();
    let mut next = 0;
    loop {
        let chunk = learner
            .recv_timeout(PATIENCE)
            .unwrap()
            .expect("the actor process sends its share");
        let view = chunk.view();
        assert_eq!(view.header().sequence, next);
        assert!(view.sections().rewards.iter().all(|&r| r == next as f32));
        next += 1;
        if view.flags().contains(ChunkFlags::END_OF_SHARE) {
            break;
        }
    }
    assert_eq!(next, CHUNKS);
    learner.publish_policy(2, &weights(2)).unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "actor process failed: {status}");
    let counters = learner.trajectories().counters();
    assert_eq!((counters.received, counters.accepted), (CHUNKS, CHUNKS));
    assert_eq!(counters.per_actor[&0].sequence_gaps, 0);
    assert!(counters.policy_joins >= 1);
}

fn main() -> ExitCode {
    match std::env::var(ACTOR_PREFIX_ENV) {
        Ok(prefix) => actor(prefix),
        Err(_) => {
            learner();
            println!("test learner_and_actor_in_two_processes ... ok");
        }
    }
    ExitCode::SUCCESS
}
