//! The learner's discriminator client against a real in-process service on 127.0.0.1:0.

use pegmarl_core::config::{RunConfig, ServiceConfig};
use pegmarl_core::env::scenario_spec;
use pegmarl_core::mode::Mode;
use pegmarl_core::policy::{ActionSelection, PolicySet};
use pegmarl_core::rollout::{Rollout, RolloutWorker};
use pegmarl_discriminator::test_util::LocalService;
use pegmarl_learner::discriminator_client::{DiscriminatorClient, ShapingError, agent_batch};
use pegmarl_nn::{Activation, Mlp, MlpSpec};
use pegmarl_proto::discriminator::v1 as pb;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// A service for `scenario` in `mode` with 20 BFS episodes per agent.
async fn start_service(scenario: &str, mode: Mode) -> LocalService {
    LocalService::bfs(&RunConfig::preset(scenario, mode), 20, "127.0.0.1:0").await
}

fn rollout(scenario: &str, num_envs: usize, steps: usize) -> Rollout {
    let mut worker = RolloutWorker::new(scenario, num_envs, 3).unwrap();
    let spec = worker.spec().clone();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    let mlp = MlpSpec {
        input: spec.obs_dim,
        hidden: vec![16],
        output: spec.num_actions,
        activation: Activation::Tanh,
    };
    let mut policies = PolicySet::new(
        (0..spec.num_agents)
            .map(|_| Mlp::new(mlp.clone(), 1.0, 0.01, &mut rng))
            .collect(),
    );
    let mut r = Rollout::new(&spec, num_envs, steps);
    worker
        .collect(&mut policies, ActionSelection::Sample, &mut r)
        .unwrap();
    r
}

#[tokio::test]
async fn update_and_shape_returns_a_reward_per_agent_and_row() {
    let service = start_service("lava-2", Mode::Pegmarl).await;
    let endpoint = service.endpoint();
    let spec = scenario_spec("lava-2").unwrap();
    let mut client =
        DiscriminatorClient::connect(&endpoint, &ServiceConfig::default(), &spec, Mode::Pegmarl)
            .await
            .unwrap();
    let (a, b) = (rollout("lava-2", 4, 50), rollout("lava-2", 2, 30));
    let (rewards, stats) = client.update_and_shape(&[&a, &b]).await.unwrap();
    assert_eq!(rewards.per_rollout.len(), 2);
    assert_eq!(rewards.per_rollout[0].len(), 2 * a.rows());
    assert_eq!(rewards.per_rollout[1].len(), 2 * b.rows());
    assert!(rewards.per_rollout.iter().flatten().all(|r| r.is_finite()));
    // pegmarl: r̂ = r − η·D̄·log(1 − D) ≥ r, since −log(1 − D) > 0 and D̄ > 0.
    for (r, shaped) in [(&a, &rewards.per_rollout[0]), (&b, &rewards.per_rollout[1])] {
        for agent in 0..2 {
            for i in 0..r.rows() {
                assert!(
                    shaped[agent * r.rows() + i] > r.rewards[i],
                    "agent {agent} row {i}"
                );
            }
        }
    }
    assert!(
        stats.d_behavior_mean > 0.0 && stats.d_behavior_mean < 1.0,
        "{stats:?}"
    );
    assert!(
        stats.d_transition_mean > 0.0 && stats.d_transition_mean < 1.0,
        "{stats:?}"
    );
    assert!(
        stats.behavior_loss.is_finite() && stats.model_version >= 1,
        "{stats:?}"
    );
    // Per agent, the fraction of rows with D̄ < 0.5, against the service's own answer for the
    // same rows (ShapedReward does not change the model).
    assert_eq!(stats.d_transition_below_half.len(), 2, "{stats:?}");
    let mut raw = pb::discriminator_service_client::DiscriminatorServiceClient::connect(endpoint)
        .await
        .unwrap();
    for agent in 0..2 {
        let batch = agent_batch(&[&a, &b], agent);
        let rows = batch.actions.len();
        let response = raw
            .shaped_reward(pb::ShapedRewardRequest {
                batch: Some(batch),
                env_rewards: vec![0.0; rows],
                eta: None,
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(response.model_version, stats.model_version);
        let below = response.d_transition.iter().filter(|&&d| d < 0.5).count();
        assert_eq!(
            stats.d_transition_below_half[agent],
            below as f64 / rows as f64,
            "agent {agent}"
        );
    }
    service.stop().await;
}

#[tokio::test]
async fn a_service_for_other_dimensions_or_mode_is_refused_at_connect() {
    let service = start_service("lava-2", Mode::Pegmarl).await;
    let endpoint = service.endpoint();
    let lava3 = scenario_spec("lava-3").unwrap();
    let err =
        DiscriminatorClient::connect(&endpoint, &ServiceConfig::default(), &lava3, Mode::Pegmarl)
            .await
            .unwrap_err();
    assert!(
        matches!(&err, ShapingError::Mismatch(m) if m.contains("2 agents") && m.contains("lava-3")),
        "{err}"
    );
    let coop = scenario_spec("coopnav-wall").unwrap();
    let err =
        DiscriminatorClient::connect(&endpoint, &ServiceConfig::default(), &coop, Mode::Pegmarl)
            .await
            .unwrap_err();
    assert!(
        matches!(&err, ShapingError::Mismatch(m) if m.contains("personal_dim")),
        "{err}"
    );
    let lava2 = scenario_spec("lava-2").unwrap();
    let err = DiscriminatorClient::connect(&endpoint, &ServiceConfig::default(), &lava2, Mode::Dm2)
        .await
        .unwrap_err();
    assert!(
        matches!(&err, ShapingError::Mismatch(m) if m.contains("mode")),
        "{err}"
    );
    service.stop().await;
}

#[tokio::test]
async fn an_unreachable_service_is_retried_until_the_timeout_or_a_stop() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Duration;
    let service = start_service("lava-2", Mode::Pegmarl).await;
    let endpoint = service.endpoint();
    let spec = scenario_spec("lava-2").unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let client =
        DiscriminatorClient::connect(&endpoint, &ServiceConfig::default(), &spec, Mode::Pegmarl)
            .await
            .unwrap();
    service.stop().await;
    let r = rollout("lava-2", 2, 10);

    // Retried for the timeout, then the transport error itself.
    let mut retrying = client
        .clone()
        .with_reconnect(Duration::from_millis(200), stop.clone());
    let err = retrying.update_and_shape(&[&r]).await.unwrap_err();
    assert!(
        matches!(&err, ShapingError::Rpc { rpc: "Update", status } if status.code() == pegmarl_proto::tonic::Code::Unavailable),
        "{err}"
    );
    assert!(retrying.retries() >= 2, "{}", retrying.retries());

    // A stop request ends the retries early with a distinct error.
    stop.store(true, Ordering::Relaxed);
    let mut stopping = client.with_reconnect(Duration::from_secs(600), stop);
    let err = stopping.update_and_shape(&[&r]).await.unwrap_err();
    assert!(matches!(err, ShapingError::Stopped), "{err}");
    assert_eq!(stopping.retries(), 1);
}
