//! Learner and actor in separate processes: this test binary runs the learner and starts
//! itself again as an actor (selected by environment variables), under a prefix of its own.
//! The first actor is killed with SIGKILL halfway through its share; a replacement cleans up
//! after it, gets the current weights and delivers the whole share.

use pegmarl_core::config::TransportConfig;
use pegmarl_transport::{
    ChunkDims, ChunkFlags, ChunkLayout, Demand, DomainRelease, LearnerEndpoint, PolicySubscriber,
    TrajectoryPublisher, TransportNode,
};
use std::process::{Child, Command, ExitCode};
use std::time::Duration;

/// Set (to the iceoryx2 prefix) in the child process: it runs the actor.
const ACTOR_PREFIX_ENV: &str = "PEGMARL_TEST_ACTOR_PREFIX";
/// Set in a child that is to publish [`CHUNKS_BEFORE_KILL`] chunks and then wait to be killed.
const ACTOR_DOOMED_ENV: &str = "PEGMARL_TEST_ACTOR_DOOMED";
const CHUNKS: u64 = 200;
const CHUNKS_BEFORE_KILL: u64 = 3;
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

fn actor(prefix: String, doomed: bool) {
    let node = TransportNode::create(&config(prefix), 1, "actor-0").unwrap();
    let mut policy = PolicySubscriber::create(&node, PARAMS).unwrap();
    let current = policy.wait_for_version(1, PATIENCE).unwrap().unwrap();
    assert_eq!(current.weights(), &weights(1)[..]);
    let mut publisher = TrajectoryPublisher::create(&node, 0, dims()).unwrap();
    let layout = ChunkLayout::new(dims()).unwrap();
    let mut data = vec![0.0; layout.total_len()];
    layout
        .sections_mut(&mut data)
        .unwrap()
        .avail_actions
        .fill(1.0);
    let share = if doomed { CHUNKS_BEFORE_KILL } else { CHUNKS };
    for i in 0..share {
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
    if doomed {
        // Never published: the learner kills this process while it waits.
        let _ = policy.wait_for_version(u64::MAX, PATIENCE);
        return;
    }
    // Version 2 is the learner's answer to the whole share: only then may the actor go.
    let next = policy.wait_for_version(2, PATIENCE).unwrap().unwrap();
    assert_eq!(next.weights(), &weights(2)[..]);
}

fn spawn_actor(prefix: &str, doomed: bool) -> Child {
    let mut command = Command::new(std::env::current_exe().unwrap());
    command.env(ACTOR_PREFIX_ENV, prefix);
    if doomed {
        command.env(ACTOR_DOOMED_ENV, "1");
    }
    command.spawn().unwrap()
}

/// Receives chunks `0..count` of one actor process in order.
fn receive_share(learner: &mut LearnerEndpoint, count: u64) {
    for next in 0..count {
        let chunk = learner
            .recv_timeout(PATIENCE)
            .unwrap()
            .expect("the actor process sends its share");
        let view = chunk.view();
        assert_eq!(view.header().sequence, next);
        assert!(view.sections().rewards.iter().all(|&r| r == next as f32));
        assert_eq!(
            view.flags().contains(ChunkFlags::END_OF_SHARE),
            next + 1 == CHUNKS
        );
    }
}

fn learner() {
    let prefix = format!("pp{}_", std::process::id());
    // Released last: after the learner's node and the actors (the killed one's resources too).
    let _release = DomainRelease::new(&config(prefix.clone()));
    let node = TransportNode::create(&config(prefix.clone()), 1, "learner").unwrap();
    let mut learner = LearnerEndpoint::create(
        &node,
        dims(),
        1..=1,
        PARAMS,
        pegmarl_core::env::ValueBounds::ANY,
    )
    .unwrap();
    learner
        .publish_policy(1, &weights(1), &Demand::default())
        .unwrap();

    let mut doomed = spawn_actor(&prefix, true);
    receive_share(&mut learner, CHUNKS_BEFORE_KILL);
    doomed.kill().unwrap();
    doomed.wait().unwrap();

    let mut replacement = spawn_actor(&prefix, false);
    receive_share(&mut learner, CHUNKS);
    learner
        .publish_policy(2, &weights(2), &Demand::default())
        .unwrap();
    let status = replacement.wait().unwrap();
    assert!(status.success(), "actor process failed: {status}");

    let counters = learner.trajectories().counters();
    let total = CHUNKS_BEFORE_KILL + CHUNKS;
    assert_eq!((counters.received, counters.accepted), (total, total));
    let actor0 = &counters.per_actor[&0];
    assert_eq!(actor0.restarts, 1);
    assert_eq!(actor0.sequence_gaps, 0);
    assert!(counters.policy_joins >= 2);
}

fn main() -> ExitCode {
    match std::env::var(ACTOR_PREFIX_ENV) {
        Ok(prefix) => actor(prefix, std::env::var_os(ACTOR_DOOMED_ENV).is_some()),
        Err(_) => {
            learner();
            println!("test killed_actor_is_replaced_while_the_learner_keeps_receiving ... ok");
        }
    }
    ExitCode::SUCCESS
}
