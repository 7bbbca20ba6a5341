//! In-process tests of the iceoryx2 transport: every test runs its "processes" as threads with
//! their own node, under an iceoryx2 prefix no other test uses.

use pegmarl_core::config::TransportConfig;
use pegmarl_transport::{
    CHUNK_LAYOUT_VERSION, ChunkDims, ChunkFlags, ChunkHeader, ChunkLayout, ChunkRejected,
    ChunkRoute, Demand, DomainRelease, Done, EpisodeSummary, LearnerEndpoint, OutgoingChunk,
    PolicySubscriber, RejectKind, RemoteChunk, Section, TrajectoryPublisher, TrajectoryReceiver,
    TransportError, TransportNode, run_id_hash,
};
use std::thread;
use std::time::{Duration, Instant};

/// Generous bound for waits that end as soon as the awaited event happens; only a broken
/// transport makes a test run into it.
const PATIENCE: Duration = Duration::from_secs(20);

/// A transport config whose iceoryx2 prefix belongs to this test in this process alone.
fn config(test: &str) -> TransportConfig {
    let name: String = test
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .take(40)
        .collect();
    TransportConfig {
        prefix: format!("pt{}_{name}_", std::process::id()),
        run_id: "test-run".to_owned(),
        learner_queue_chunks: 2,
        learner_max_borrowed_chunks: 4,
        send_timeout_ms: 20_000,
        ..TransportConfig::default()
    }
}

/// A node of a run with 10 actor ids: the tests' publishers use ids up to 9, and the
/// receiver counts only the run's ids one by one.
fn node(config: &TransportConfig, name: &str) -> TransportNode {
    TransportNode::create(config, 10, name).unwrap()
}

fn dims(steps: u32) -> ChunkDims {
    ChunkDims {
        num_envs: 2,
        steps_per_env: steps,
        num_agents: 4,
        global_state_dim: 8,
        obs_dim: 8,
        personal_dim: 2,
        num_actions: 5,
    }
}

/// The learner's endpoint of these tests: no value bounds beyond finiteness (their payloads
/// are synthetic).
fn learner_endpoint(
    node: &TransportNode,
    dims: ChunkDims,
    versions: std::ops::RangeInclusive<u64>,
    params: usize,
) -> LearnerEndpoint {
    LearnerEndpoint::create(
        node,
        dims,
        versions,
        params,
        pegmarl_core::env::ValueBounds::ANY,
    )
    .unwrap()
}

/// A trajectory receiver like [`learner_endpoint`]'s.
fn receiver(
    node: &TransportNode,
    dims: ChunkDims,
    versions: std::ops::RangeInclusive<u64>,
) -> TrajectoryReceiver {
    TrajectoryReceiver::create(node, dims, versions, pegmarl_core::env::ValueBounds::ANY).unwrap()
}

/// A valid payload whose global state is filled with `tag`, so a receiver can tell chunks
/// apart and notice any overwrite.
fn payload(layout: &ChunkLayout, tag: f32) -> Vec<f32> {
    let mut data = vec![0.0; layout.total_len()];
    let s = layout.sections_mut(&mut data).unwrap();
    s.global_state.fill(tag);
    s.avail_actions.fill(1.0);
    for (i, a) in s.actions.iter_mut().enumerate() {
        *a = (i % 5) as f32;
    }
    s.log_probs.fill(-1.6);
    // No episode ends: `publish` sends an empty episode summary, which the learner checks
    // against the dones.
    data
}

#[test]
fn endpoints_can_move_to_their_threads() {
    fn assert_send<T: Send>() {}
    assert_send::<TransportNode>();
    assert_send::<TrajectoryPublisher>();
    assert_send::<TrajectoryReceiver>();
    assert_send::<PolicySubscriber>();
    assert_send::<LearnerEndpoint>();
}

#[test]
fn thousand_chunks_arrive_in_order_through_a_slow_learner() {
    const CHUNKS: u64 = 1000;
    let cfg = config("thousand_chunks");
    let _release = DomainRelease::new(&cfg);
    let learner_node = node(&cfg, "learner");
    let mut learner = learner_endpoint(&learner_node, dims(4), 0..=0, 16);

    let actor_cfg = cfg.clone();
    let actor = thread::spawn(move || {
        let node = node(&actor_cfg, "actor-0");
        let mut publisher = TrajectoryPublisher::create(&node, 0, dims(4)).unwrap();
        let layout = ChunkLayout::new(dims(4)).unwrap();
        let mut data = payload(&layout, 0.0);
        for i in 0..CHUNKS {
            let tag = i as f32;
            layout
                .sections_mut(&mut data)
                .unwrap()
                .global_state
                .fill(tag);
            let sequence = publisher
                .publish(4, &data, 0, ChunkFlags::NONE)
                .expect("a connected learner takes every chunk");
            assert_eq!(sequence, i);
        }
        publisher.counters()
    });

    // The learner queue holds 2 chunks and the learner checks every value of each chunk
    // while the actor only copies, so the actor runs into backpressure whenever it is ahead
    // (how often depends on scheduling; the backpressure test pins the mechanism itself).
    let mut next = 0u64;
    while next < CHUNKS {
        let chunk = learner
            .recv_timeout(PATIENCE)
            .unwrap()
            .expect("the actor is still publishing");
        let view = chunk.view();
        assert_eq!(view.header().sequence, next);
        assert!(
            view.sections()
                .global_state
                .iter()
                .all(|&v| v == next as f32)
        );
        next += 1;
    }
    let published = actor.join().unwrap();
    assert_eq!(published.published, CHUNKS);
    assert_eq!(published.not_delivered + published.timed_out, 0);
    let counters = learner.trajectories().counters();
    assert_eq!(counters.received, CHUNKS);
    assert_eq!(counters.accepted, CHUNKS);
    assert_eq!(counters.rejected_total(), 0);
    let actor0 = &counters.per_actor[&0];
    assert_eq!(actor0.accepted, published.published);
    assert_eq!(actor0.sequence_gaps, 0);
    assert_eq!(actor0.last_sequence, Some(CHUNKS - 1));
    // Nothing is left behind.
    assert!(learner.trajectories_mut().try_recv().unwrap().is_none());
}

#[test]
fn full_learner_queue_blocks_the_actor_and_a_retry_keeps_the_sequence() {
    let cfg = TransportConfig {
        send_timeout_ms: 50,
        ..config("backpressure")
    };
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut receiver = receiver(&n, dims(3), 0..=0);
    let mut publisher = TrajectoryPublisher::create(&n, 5, dims(3)).unwrap();
    // The learner connects to a new publisher on its next receive.
    assert!(receiver.try_recv().unwrap().is_none());
    let layout = ChunkLayout::new(dims(3)).unwrap();
    for tag in [0.0, 1.0] {
        publisher
            .publish(3, &payload(&layout, tag), 0, ChunkFlags::NONE)
            .unwrap();
    }
    // The queue (2) is full: the third send waits for the learner, then gives up without
    // overwriting anything.
    let third = payload(&layout, 2.0);
    let start = Instant::now();
    let err = publisher
        .publish(3, &third, 0, ChunkFlags::END_OF_SHARE)
        .unwrap_err();
    assert!(start.elapsed() >= Duration::from_millis(50));
    assert!(
        matches!(err, TransportError::DeliveryTimedOut { sequence: 2, .. }),
        "{err}"
    );
    assert!(err.is_retryable());
    assert_eq!(publisher.counters().timed_out, 1);
    assert_eq!(publisher.counters().backpressure_waits, 1);

    let first = receiver.recv_timeout(PATIENCE).unwrap().unwrap();
    assert_eq!(first.view().sections().global_state[0], 0.0);
    drop(first);
    assert_eq!(
        publisher
            .publish(3, &third, 0, ChunkFlags::END_OF_SHARE)
            .unwrap(),
        2
    );
    let tags: Vec<(u64, f32, bool)> = (0..2)
        .map(|_| {
            let c = receiver.recv_timeout(PATIENCE).unwrap().unwrap();
            let v = c.view();
            (
                v.header().sequence,
                v.sections().global_state[0],
                v.flags().contains(ChunkFlags::END_OF_SHARE),
            )
        })
        .collect();
    assert_eq!(tags, vec![(1, 1.0, false), (2, 2.0, true)]);
    assert_eq!(receiver.counters().per_actor[&5].sequence_gaps, 0);
}

#[test]
fn chunk_without_a_learner_is_not_delivered_and_can_be_retried() {
    let cfg = config("not_delivered");
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut publisher = TrajectoryPublisher::create(&n, 1, dims(2)).unwrap();
    let layout = ChunkLayout::new(dims(2)).unwrap();
    let data = payload(&layout, 7.0);
    let err = publisher
        .publish(2, &data, 0, ChunkFlags::NONE)
        .unwrap_err();
    assert!(
        matches!(err, TransportError::NotDelivered { sequence: 0, .. }),
        "{err}"
    );
    assert!(err.is_retryable());
    assert_eq!(publisher.counters().not_delivered, 1);
    assert_eq!(publisher.counters().published, 0);

    let mut receiver = receiver(&n, dims(2), 0..=0);
    assert_eq!(publisher.publish(2, &data, 0, ChunkFlags::NONE).unwrap(), 0);
    let chunk = receiver.recv_timeout(PATIENCE).unwrap().unwrap();
    assert_eq!(chunk.header().sequence, 0);
}

#[test]
fn shorter_chunk_round_trip_and_size_limit() {
    let cfg = config("round_trip");
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut receiver = receiver(&n, dims(6), 3..=3);
    let mut publisher = TrajectoryPublisher::create(&n, 2, dims(6)).unwrap();
    let too_long = ChunkLayout::new(dims(7)).unwrap();
    assert!(matches!(
        publisher.publish(7, &vec![0.0; too_long.total_len()], 3, ChunkFlags::NONE),
        Err(TransportError::ChunkTooLarge {
            steps: 7,
            max_steps: 6
        })
    ));
    // A shorter chunk than the largest one.
    let layout = ChunkLayout::new(dims(4)).unwrap();
    assert!(matches!(
        publisher.publish(4, &[0.0; 3], 3, ChunkFlags::NONE),
        Err(TransportError::PayloadLength { got: 3, .. })
    ));
    let mut data = vec![0.0; layout.total_len()];
    {
        let s = layout.sections_mut(&mut data).unwrap();
        for (i, v) in s.obs.iter_mut().enumerate() {
            *v = i as f32;
        }
        s.avail_actions.fill(1.0);
        s.actions.fill(4.0);
        s.rewards[3] = -1.0;
        s.dones[5] = Done::Truncated.as_f32();
        s.next_personal.fill(0.25);
        s.bootstrap_global_state.fill(0.5);
    }
    // One episode ended (the truncated row), as the header's summary says.
    let summary = EpisodeSummary {
        episodes: 1,
        length_sum: 7,
        return_sum: -1.0,
        ..EpisodeSummary::default()
    };
    let chunk = OutgoingChunk {
        steps_per_env: 4,
        payload: &data,
        policy_version: 3,
        flags: ChunkFlags::NONE,
        summary,
    };
    assert_eq!(publisher.publish_chunk(chunk).unwrap(), 0);
    let chunk = receiver.recv_timeout(PATIENCE).unwrap().unwrap();
    let view = chunk.view();
    let s = view.sections();
    assert_eq!(view.dims(), dims(4));
    assert_eq!(view.header().actor_id, 2);
    assert_eq!(view.header().policy_version, 3);
    assert_eq!(s.obs.len(), 4 * 2 * 4 * 8);
    assert!(s.obs.iter().enumerate().all(|(i, &v)| v == i as f32));
    assert_eq!(view.action(3, 1, 3), 4);
    assert_eq!(s.rewards[3], -1.0);
    assert_eq!(view.done(2, 1), Done::Truncated);
    assert!(s.next_personal.iter().all(|&v| v == 0.25));
    assert_eq!(s.bootstrap_global_state, &[0.5; 16][..]);
}

#[test]
fn bad_chunks_are_rejected_counted_and_the_next_good_one_arrives() {
    let cfg = config("rejections");
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut receiver = receiver(&n, dims(3), 1..=1);
    let layout = ChunkLayout::new(dims(3)).unwrap();
    let good = payload(&layout, 1.0);

    // 1. An action outside [0, 5) from actor 9.
    let mut bad_action = good.clone();
    bad_action[layout.range(Section::Actions).start + 1] = 5.0;
    let mut actor9 = TrajectoryPublisher::create(&n, 9, dims(3)).unwrap();
    actor9.publish(3, &bad_action, 1, ChunkFlags::NONE).unwrap();
    // 2. An actor with another observation size.
    let wrong_dims = ChunkDims {
        obs_dim: 9,
        ..dims(3)
    };
    let mut wrong = TrajectoryPublisher::create(&n, 1, wrong_dims).unwrap();
    let wrong_layout = ChunkLayout::new(wrong_dims).unwrap();
    wrong
        .publish(3, &payload(&wrong_layout, 2.0), 1, ChunkFlags::NONE)
        .unwrap();
    assert_eq!(
        receiver
            .recv_timeout(Duration::from_millis(50))
            .unwrap()
            .map(|c| c.header().sequence),
        None,
        "neither bad chunk is handed out"
    );

    // 3. A NaN reward and 4. a stale policy from a good actor, then 5. a good chunk.
    let mut publisher = TrajectoryPublisher::create(&n, 0, dims(3)).unwrap();
    assert!(receiver.try_recv().unwrap().is_none(), "connects to it");
    let mut nan = good.clone();
    nan[layout.range(Section::Rewards).start + 4] = f32::NAN;
    publisher.publish(3, &nan, 1, ChunkFlags::NONE).unwrap();
    publisher.publish(3, &good, 0, ChunkFlags::NONE).unwrap();
    // Both are rejected; the queue (2 chunks) is empty again.
    assert!(receiver.try_recv().unwrap().is_none());
    publisher.publish(3, &good, 1, ChunkFlags::NONE).unwrap();
    let chunk = receiver.recv_timeout(PATIENCE).unwrap().unwrap();
    assert_eq!((chunk.header().actor_id, chunk.header().sequence), (0, 2));

    let c = receiver.counters();
    assert_eq!(c.received, 5);
    assert_eq!(c.accepted, 1);
    assert_eq!(c.rejected(RejectKind::ActionOutOfRange), 1);
    assert_eq!(c.rejected(RejectKind::DimsMismatch), 1);
    assert_eq!(c.rejected(RejectKind::NonFinite), 1);
    assert_eq!(c.rejected(RejectKind::StalePolicy), 1);
    assert_eq!(c.rejected_total(), 4);
    assert_eq!(c.per_actor[&9].rejected, 1);
    assert_eq!(c.per_actor[&1].rejected, 1);
    assert_eq!((c.per_actor[&0].received, c.per_actor[&0].accepted), (3, 1));
    assert_eq!(
        receiver.last_rejection(),
        Some(&ChunkRejected::StalePolicy { got: 0, min: 1 })
    );
}

/// The header a remote actor writes for a chunk of `layout`.
fn remote_header(actor_id: u32, sequence: u64, version: u64, layout: &ChunkLayout) -> ChunkHeader {
    ChunkHeader::for_chunk(
        run_id_hash("test-run"),
        actor_id,
        sequence,
        version,
        ChunkFlags::END_OF_SHARE,
        layout,
        EpisodeSummary::default(),
    )
}

#[test]
fn remote_inbox_wakes_the_receiver_and_validates_like_shared_memory() {
    let cfg = config("remote_inbox");
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut receiver = receiver(&n, dims(3), 1..=1);
    let inbox = receiver.open_remote_inbox(2).unwrap();
    let layout = ChunkLayout::new(dims(3)).unwrap();
    let good = payload(&layout, 4.0);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap();

    // A sender on another thread while the receiver blocks on its WaitSet: the inbox's
    // wake-up must end the wait (the patience is far longer than the test's bound).
    let sender = {
        let inbox = inbox.clone();
        let mut wrong_version = remote_header(3, 0, 1, &layout);
        wrong_version.layout_version = CHUNK_LAYOUT_VERSION + 1;
        let mut wrong_dims = remote_header(3, 1, 1, &layout);
        wrong_dims.obs_dim = 9;
        let chunks = [
            (wrong_version, good.clone()),
            (wrong_dims, good.clone()),
            (remote_header(3, 2, 1, &layout), good.clone()),
        ];
        thread::spawn(move || {
            runtime.block_on(async {
                for (header, payload) in chunks {
                    inbox
                        .send(RemoteChunk {
                            header,
                            payload,
                            stream_id: 1,
                        })
                        .await
                        .unwrap();
                }
            })
        })
    };
    let chunk = receiver.recv_timeout(PATIENCE).unwrap().unwrap();
    sender.join().unwrap();
    assert_eq!(chunk.route(), ChunkRoute::Remote);
    assert_eq!((chunk.header().actor_id, chunk.header().sequence), (3, 2));
    assert_eq!(
        chunk.view().sections().global_state,
        &good[..layout.range(Section::GlobalState).end]
    );
    let c = receiver.counters();
    assert_eq!((c.received, c.remote, c.accepted), (3, 3, 1));
    assert_eq!(c.rejected(RejectKind::WrongLayoutVersion), 1);
    assert_eq!(c.rejected(RejectKind::DimsMismatch), 1);
    // The wrong-version header does not identify its actor; the wrong-dims one does.
    assert_eq!(
        (
            c.per_actor[&3].received,
            c.per_actor[&3].rejected,
            c.per_actor[&3].accepted
        ),
        (2, 1, 1)
    );
    assert_eq!(
        c.per_actor[&3].sequence_gaps, 1,
        "sequence 0 never identified actor 3"
    );
}

#[test]
fn a_new_remote_stream_for_an_actor_counts_as_a_restart() {
    let cfg = config("remote_restart");
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut receiver = receiver(&n, dims(2), 0..=0);
    let inbox = receiver.open_remote_inbox(4).unwrap();
    let layout = ChunkLayout::new(dims(2)).unwrap();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap();
    runtime.block_on(async {
        for (sequence, stream_id) in [(0, 1), (1, 1), (0, 2)] {
            inbox
                .send(RemoteChunk {
                    header: remote_header(0, sequence, 0, &layout),
                    payload: payload(&layout, 1.0),
                    stream_id,
                })
                .await
                .unwrap();
        }
    });
    for _ in 0..3 {
        receiver.recv_timeout(PATIENCE).unwrap().unwrap();
    }
    let a = &receiver.counters().per_actor[&0];
    assert_eq!((a.accepted, a.restarts, a.sequence_gaps), (3, 1, 0));
    drop(receiver);
    let closed = runtime.block_on(inbox.send(RemoteChunk {
        header: remote_header(0, 1, 0, &layout),
        payload: Vec::new(),
        stream_id: 2,
    }));
    assert!(closed.is_err(), "a dropped receiver closes the inbox");
}

#[test]
fn recv_timeout_returns_none_when_nothing_is_sent() {
    let cfg = config("recv_timeout");
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut learner = learner_endpoint(&n, dims(2), 0..=0, 4);
    let timeout = Duration::from_millis(50);
    let start = Instant::now();
    assert!(learner.recv_timeout(timeout).unwrap().is_none());
    assert!(start.elapsed() >= timeout);
    let mut actor = PolicySubscriber::create(&n, 4).unwrap();
    let start = Instant::now();
    assert!(actor.wait_for_version(0, timeout).unwrap().is_none());
    assert!(start.elapsed() >= timeout);
}

#[test]
fn an_actors_leave_notice_wakes_the_learner_and_names_the_actor() {
    let cfg = config("leave_notice");
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut learner = learner_endpoint(&n, dims(2), 0..=0, 4);
    let publisher = TrajectoryPublisher::create(&n, 7, dims(2)).unwrap();
    assert!(learner.trajectories_mut().take_departed().is_empty());
    publisher.announce_leaving();
    // The notice ends the wait (with no chunk), long before the timeout.
    let start = Instant::now();
    assert!(learner.recv_timeout(PATIENCE).unwrap().is_none());
    assert!(start.elapsed() < PATIENCE);
    assert_eq!(learner.trajectories_mut().take_departed(), vec![7]);
    assert!(
        learner.trajectories_mut().take_departed().is_empty(),
        "taken once"
    );
}

#[test]
fn late_policy_subscriber_gets_the_latest_weights_then_follows_updates() {
    const PARAMS: usize = 32;
    let weights = |version: u64| vec![version as f32 * 0.5; PARAMS];
    let cfg = config("late_policy");
    let _release = DomainRelease::new(&cfg);
    let learner_node = node(&cfg, "learner");
    let mut learner = learner_endpoint(&learner_node, dims(2), 3..=3, PARAMS);
    for version in 1..=3 {
        // Nobody listens yet: not an error, the history keeps the last one.
        assert_eq!(
            learner
                .publish_policy(version, &weights(version), &Demand::default())
                .unwrap(),
            0
        );
    }
    assert!(matches!(
        learner.publish_policy(4, &[1.0; 3], &Demand::default()),
        Err(TransportError::WeightsLength {
            expected: PARAMS,
            got: 3
        })
    ));
    let mut nan = weights(4);
    nan[7] = f32::NAN;
    assert!(matches!(
        learner.publish_policy(4, &nan, &Demand::default()),
        Err(TransportError::NonFiniteWeights { index: 7, .. })
    ));

    let actor_cfg = cfg.clone();
    let actor = thread::spawn(move || {
        let node = node(&actor_cfg, "actor-0");
        let mut policy = PolicySubscriber::create(&node, PARAMS).unwrap();
        let latest = policy.wait_for_version(3, PATIENCE).unwrap().unwrap();
        assert_eq!(latest.version(), 3);
        assert_eq!(latest.weights(), &weights(3)[..]);
        // History 1: versions 1 and 2 were never delivered.
        assert_eq!(policy.counters().received, 1);

        let dims = dims(2);
        let layout = ChunkLayout::new(dims).unwrap();
        let mut publisher = TrajectoryPublisher::create(&node, 0, dims).unwrap();
        publisher
            .publish(2, &payload(&layout, 3.0), 3, ChunkFlags::END_OF_SHARE)
            .unwrap();
        let next = policy.wait_for_version(4, PATIENCE).unwrap().unwrap();
        assert_eq!(next.version(), 4);
        assert_eq!(next.weights(), &weights(4)[..]);
        policy.counters().clone()
    });

    // While waiting for the actor's chunk the learner answers its join with version 3.
    let chunk = learner.recv_timeout(PATIENCE).unwrap().unwrap();
    assert_eq!(chunk.header().policy_version, 3);
    assert!(learner.trajectories().counters().policy_joins >= 1);
    drop(chunk);
    learner.trajectories_mut().set_policy_versions(4..=4);
    assert_eq!(
        learner
            .publish_policy(4, &weights(4), &Demand::default())
            .unwrap(),
        1
    );
    let counters = actor.join().unwrap();
    assert_eq!((counters.accepted, counters.rejected), (2, 0));
}

#[test]
fn weights_of_a_restarted_learner_count_as_new_even_for_a_used_version() {
    const PARAMS: usize = 8;
    let cfg = config("restarted_learner");
    let _release = DomainRelease::new(&cfg);
    let actor_node = node(&cfg, "actor-0");
    let mut policy = PolicySubscriber::create(&actor_node, PARAMS).unwrap();
    let stamp = {
        let learner_node = node(&cfg, "learner");
        let mut learner = learner_endpoint(&learner_node, dims(2), 5..=5, PARAMS);
        learner
            .publish_policy(5, &[1.0; PARAMS], &Demand::default())
            .unwrap();
        let used = policy.wait_for_newer(None, PATIENCE).unwrap().unwrap();
        assert_eq!(used.version(), 5);
        let stamp = used.stamp();
        // The same weights again (a re-subscription's history) are not new.
        learner
            .publish_policy(5, &[1.0; PARAMS], &Demand::default())
            .unwrap();
        let wait = Duration::from_millis(50);
        assert!(policy.wait_for_newer(Some(&stamp), wait).unwrap().is_none());
        stamp
    };
    // No learner now: waiting for one blocks until the timeout.
    let wait = Duration::from_millis(50);
    let start = Instant::now();
    policy.wait_for_learner(wait).unwrap();
    assert!(start.elapsed() >= wait);

    // A learner resumed from the checkpoint of version 5 publishes version 5 again; the
    // actor must collect for it (the new learner waits for exactly that version).
    let learner_node = node(&cfg, "learner-resumed");
    let mut learner = learner_endpoint(&learner_node, dims(2), 5..=5, PARAMS);
    learner
        .publish_policy(5, &[2.0; PARAMS], &Demand::default())
        .unwrap();
    let resumed = policy
        .wait_for_newer(Some(&stamp), PATIENCE)
        .unwrap()
        .unwrap();
    assert_eq!(resumed.version(), 5);
    assert_ne!(resumed.stamp(), stamp);
    assert_eq!(resumed.weights(), &[2.0; PARAMS][..]);
    assert!(resumed.stamp().is_newer_than(Some(&stamp)));
    assert!(!resumed.stamp().is_newer_than(Some(&resumed.stamp())));
}

#[test]
fn foreign_publisher_with_another_layout_version_is_rejected() {
    use pegmarl_transport::{CHUNK_LAYOUT_VERSION, CHUNK_MAGIC, ChunkHeader, run_id_hash};
    let cfg = config("foreign_publisher");
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut receiver = receiver(&n, dims(3), 0..=0);
    let layout = ChunkLayout::new(dims(3)).unwrap();
    let good = payload(&layout, 1.0);
    // What another implementation of the wire format would do, through iceoryx2 directly.
    let service = n
        .node()
        .service_builder(&n.names().trajectories.as_str().try_into().unwrap())
        .publish_subscribe::<[f32]>()
        .user_header::<ChunkHeader>()
        .open()
        .unwrap();
    let foreign = service
        .publisher_builder()
        .initial_max_slice_len(good.len())
        .create()
        .unwrap();
    let d = dims(3);
    let header = ChunkHeader {
        magic: CHUNK_MAGIC,
        layout_version: CHUNK_LAYOUT_VERSION + 1,
        run_id_hash: run_id_hash(&cfg.run_id),
        actor_id: 9,
        flags: 0,
        policy_version: 0,
        sequence: 0,
        num_envs: d.num_envs,
        steps_per_env: d.steps_per_env,
        num_agents: d.num_agents,
        global_state_dim: d.global_state_dim,
        obs_dim: d.obs_dim,
        personal_dim: d.personal_dim,
        num_actions: d.num_actions,
        payload_len: good.len() as u64,
        ..ChunkHeader::default()
    };
    let mut sample = foreign
        .loan_slice_uninit(good.len())
        .unwrap()
        .write_from_slice(&good);
    *sample.user_header_mut() = header;
    assert_eq!(sample.send().unwrap(), 1);
    assert!(receiver.try_recv().unwrap().is_none());
    let c = receiver.counters();
    assert_eq!((c.received, c.accepted), (1, 0));
    assert_eq!(c.rejected(RejectKind::WrongLayoutVersion), 1);
    // Not attributed to actor 9: the header's identity is not trusted.
    assert!(!c.per_actor.contains_key(&9));

    // The same data with the right version is accepted.
    let mut sample = foreign
        .loan_slice_uninit(good.len())
        .unwrap()
        .write_from_slice(&good);
    *sample.user_header_mut() = ChunkHeader {
        layout_version: CHUNK_LAYOUT_VERSION,
        sequence: 1,
        ..header
    };
    assert_eq!(sample.send().unwrap(), 1);
    let chunk = receiver.try_recv().unwrap().unwrap();
    assert_eq!(chunk.header().actor_id, 9);
}

/// CPU time (user + system, in clock ticks) this thread has used so far.
#[cfg(target_os = "linux")]
fn thread_cpu_ticks() -> u64 {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let after_name = &stat[stat.rfind(')').unwrap() + 2..];
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    fields[11].parse::<u64>().unwrap() + fields[12].parse::<u64>().unwrap()
}

#[cfg(target_os = "linux")]
#[test]
fn waiting_learner_and_actor_do_not_burn_cpu() {
    let cfg = config("no_busy_wait");
    let _release = DomainRelease::new(&cfg);
    let n = node(&cfg, "both");
    let mut learner = learner_endpoint(&n, dims(2), 0..=0, 4);
    let mut actor = PolicySubscriber::create(&n, 4).unwrap();
    let wait = Duration::from_millis(400);
    let before = thread_cpu_ticks();
    assert!(learner.recv_timeout(wait).unwrap().is_none());
    assert!(actor.wait_for_version(1, wait).unwrap().is_none());
    // 800 ms of waiting; polling would use most of it (tens of 10 ms ticks even when
    // sharing a busy core), blocking uses next to none.
    let used = thread_cpu_ticks() - before;
    assert!(used <= 3, "waiting used {used} CPU ticks");
}

/// A second learner of a run (same prefix and run id) is refused with a message that says so,
/// not iceoryx2's `ExceedsMaxSupportedSubscribers`.
#[test]
fn a_second_learner_of_a_run_is_refused_naming_the_run() {
    let cfg = config("second_learner");
    let _release = DomainRelease::new(&cfg);
    let first_node = node(&cfg, "learner");
    let _first = receiver(&first_node, dims(4), 0..=0);
    let second_node = node(&cfg, "learner-2");
    let Err(err) = TrajectoryReceiver::create(
        &second_node,
        dims(4),
        0..=0,
        pegmarl_core::env::ValueBounds::ANY,
    ) else {
        panic!("a second learner subscribed");
    };
    let msg = err.to_string();
    assert!(
        msg.contains("another learner of run `test-run`") && msg.contains("one learner per run id"),
        "{msg}"
    );
}
