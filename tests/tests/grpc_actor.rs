//! A training run whose two actors reach the learner by different routes: actor 0 over iceoryx2
//! shared memory, actor 1 over the learner's gRPC ingest stream on 127.0.0.1:0. Both shares
//! go into every iteration, through the same validation.

use pegmarl_core::config::RunConfig;
use pegmarl_core::mode::Mode;
use pegmarl_learner::{LearnerOptions, run_with_listener};
use tokio::net::TcpListener;
use tokio::sync::oneshot;

const ITERATIONS: u64 = 3;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn one_actor_over_grpc_and_one_over_shared_memory_train_together() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = RunConfig::preset("lava-2", Mode::Mappo);
    config.actors.count = 2;
    config.actors.envs_per_actor = 4;
    config.ppo.buffer_steps = 1024;
    config.total_env_steps = ITERATIONS * 1024;
    config.transport.prefix = format!("pg{}_mixed_", std::process::id());
    config.transport.run_id = "mixed-routes".to_owned();
    // Generous: no actor may be dropped from an iteration on a loaded machine.
    config.transport.actor_timeout_ms = 60_000;

    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let options = LearnerOptions {
        run_dir: dir.path().join("run"),
        discriminator: None,
        resume: false,
        progress_json: false,
    };
    let learner = tokio::spawn(run_with_listener(
        config.clone(),
        options,
        Some(listener),
        std::future::pending(),
    ));

    let mut stops = Vec::new();
    let mut actors = Vec::new();
    for (id, learner_grpc) in [(0, None), (1, Some(url))] {
        let mut actor_config = config.clone();
        actor_config.transport.learner_grpc = learner_grpc;
        let (stop, stopped) = oneshot::channel::<()>();
        stops.push(stop);
        actors.push(tokio::spawn(pegmarl_actor::run(actor_config, id, async {
            let _ = stopped.await;
        })));
    }

    let report = learner.await.unwrap().unwrap();
    for stop in stops {
        stop.send(()).unwrap();
    }
    let mut published = Vec::new();
    for actor in actors {
        published.push(actor.await.unwrap().unwrap().chunks_published);
    }

    assert_eq!(report.iterations, ITERATIONS, "{report:?}");
    assert_eq!(report.env_steps, ITERATIONS * 1024, "{report:?}");
    assert_eq!(report.chunks_rejected, 0, "{report:?}");
    assert_eq!(
        report.accepted_per_actor,
        vec![(0, ITERATIONS), (1, ITERATIONS)],
        "every iteration has both shares: {report:?}"
    );
    assert_eq!(report.chunks_remote, ITERATIONS, "actor 1 came over gRPC");
    assert_eq!(published, vec![ITERATIONS, ITERATIONS]);
    assert_eq!(report.chunks_received, published.iter().sum::<u64>());
}
