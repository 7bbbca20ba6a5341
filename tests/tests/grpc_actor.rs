//! A training run whose two actors reach the learner by different routes: actor 0 over iceoryx2
//! shared memory, actor 1 over the learner's gRPC ingest stream on 127.0.0.1:0. Both shares
//! go into every iteration, through the same validation. Once in plain text, once over TLS
//! with the actor holding only the CA certificate, as an actor on another host would.

use pegmarl_core::config::{RunConfig, TlsConfig, ValidConfig};
use pegmarl_core::mode::Mode;
use pegmarl_learner::{LearnerOptions, run_with_listener};
use tokio::net::TcpListener;
use tokio::sync::oneshot;

const ITERATIONS: u64 = 3;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn one_actor_over_grpc_and_one_over_shared_memory_train_together() {
    let dir = tempfile::tempdir().unwrap();
    train_over_both_routes(dir.path(), "mixed", |_| {}, |_| {}).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_grpc_actor_reaches_a_tls_learner_with_the_ca_alone() {
    let dir = tempfile::tempdir().unwrap();
    let pair = pegmarl_proto::tls::self_signed(&["127.0.0.1".to_owned()]).unwrap();
    let cert = dir.path().join("learner.pem");
    let key = dir.path().join("learner.key");
    std::fs::write(&cert, &pair.cert_pem).unwrap();
    std::fs::write(&key, &pair.key_pem).unwrap();
    train_over_both_routes(
        dir.path(),
        "mixedtls",
        |learner| {
            learner.transport.grpc_tls = TlsConfig {
                cert: Some(cert.clone()),
                key: Some(key.clone()),
                ..TlsConfig::default()
            };
        },
        |actor| {
            // The actor's host has the CA certificate, not the learner's key; the URL stays
            // `http://`, the TLS settings decide.
            actor.transport.grpc_tls = TlsConfig {
                ca: Some(cert.clone()),
                ..TlsConfig::default()
            };
        },
    )
    .await;
}

/// Trains `ITERATIONS` iterations of lava-2 mappo with actor 0 on iceoryx2 and actor 1 on the
/// gRPC ingest, `learner` and `grpc_actor` adjusting their configs, and checks that every
/// iteration had both shares.
async fn train_over_both_routes(
    dir: &std::path::Path,
    tag: &str,
    learner: impl FnOnce(&mut RunConfig),
    grpc_actor: impl FnOnce(&mut RunConfig),
) {
    let mut config = RunConfig::preset("lava-2", Mode::Mappo);
    config.actors.count = 2;
    config.actors.envs_per_actor = 4;
    config.ppo.buffer_steps = 1024;
    config.total_env_steps = ITERATIONS * 1024;
    config.transport.prefix = format!("pg{}_{tag}_", std::process::id());
    config.transport.run_id = format!("{tag}-routes");
    let _release = pegmarl_transport::DomainRelease::new(&config.transport);
    // Generous: no actor may be dropped from an iteration on a loaded machine.
    config.transport.actor_timeout_ms = 60_000;
    // The run's token, which both sides read from the config (a learner without one makes its
    // own: `subscribe_policy_without_the_runs_token_is_unauthenticated_by_default`).
    config.transport.grpc_token = Some(format!("{tag}-token"));
    learner(&mut config);
    let mut grpc_actor_config = config.clone();
    grpc_actor(&mut grpc_actor_config);

    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let options = LearnerOptions {
        run_dir: dir.join("run"),
        discriminator: None,
        resume: false,
        progress_json: false,
        run_dir_locked: false,
        grpc_addr_file: None,
    };
    let learner = tokio::spawn(run_with_listener(
        ValidConfig::new(config.clone()).unwrap(),
        options,
        Some(listener),
        std::future::pending(),
    ));

    let mut stops = Vec::new();
    let mut actors = Vec::new();
    for (id, mut actor_config) in [(0, config.clone()), (1, grpc_actor_config)] {
        if id == 1 {
            actor_config.transport.learner_grpc = Some(url.clone());
        }
        let (stop, stopped) = oneshot::channel::<()>();
        stops.push(stop);
        actors.push(tokio::spawn(pegmarl_actor::run(
            ValidConfig::new(actor_config).unwrap(),
            id,
            async {
                let _ = stopped.await;
            },
        )));
    }

    let report = learner.await.unwrap().unwrap();
    // The actors end on the learner's final weights (the end-of-run notice) by themselves; an
    // actor that has already ended no longer listens for the stop.
    for stop in stops {
        let _ = stop.send(());
    }
    let mut published = Vec::new();
    for actor in actors {
        let report = actor.await.unwrap().unwrap();
        assert!(report.run_finished, "{report:?}");
        published.push(report.chunks_published);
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

/// The ingest is closed by default: with no token in the config, the learner makes one for the
/// run (`grpc.token` in its run directory) before it serves, and a `SubscribePolicy` without it
/// is UNAUTHENTICATED; with it, the stream hands over the weights.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn subscribe_policy_without_the_runs_token_is_unauthenticated_by_default() {
    use pegmarl_proto::learner::v1 as pb;
    use pegmarl_proto::tonic;
    let dir = tempfile::tempdir().unwrap();
    let mut config = RunConfig::preset("lava-2", Mode::Mappo);
    config.actors.count = 1;
    config.actors.envs_per_actor = 4;
    config.ppo.buffer_steps = 1024;
    config.transport.prefix = format!("pg{}_closed_", std::process::id());
    config.transport.run_id = "closed".to_owned();
    let _release = pegmarl_transport::DomainRelease::new(&config.transport);
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let run_dir = dir.path().join("run");
    let (stop, stopped) = oneshot::channel::<()>();
    let learner = tokio::spawn(run_with_listener(
        ValidConfig::new(config).unwrap(),
        LearnerOptions {
            run_dir: run_dir.clone(),
            discriminator: None,
            resume: false,
            progress_json: false,
            run_dir_locked: false,
            grpc_addr_file: None,
        },
        Some(listener),
        async {
            let _ = stopped.await;
        },
    ));
    // Connections wait in the bound listener's backlog until the learner serves.
    let channel = tonic::transport::Endpoint::from_shared(url)
        .unwrap()
        .connect_lazy();
    let mut client = pb::trajectory_ingest_client::TrajectoryIngestClient::new(channel);
    let refused = client
        .subscribe_policy(pb::SubscribePolicyRequest { actor_id: 0 })
        .await
        .expect_err("served without the token");
    assert_eq!(refused.code(), tonic::Code::Unauthenticated, "{refused:?}");

    let token = std::fs::read_to_string(run_dir.join("grpc.token")).unwrap();
    let mut request = tonic::Request::new(pb::SubscribePolicyRequest { actor_id: 0 });
    request.metadata_mut().insert(
        "authorization",
        format!("Bearer {}", token.trim()).parse().unwrap(),
    );
    let mut stream = client.subscribe_policy(request).await.unwrap().into_inner();
    let weights = stream
        .message()
        .await
        .unwrap()
        .expect("the current weights");
    assert_eq!(weights.header.len(), pegmarl_transport::POLICY_HEADER_BYTES);
    stop.send(()).unwrap();
    learner.await.unwrap().unwrap();
}
