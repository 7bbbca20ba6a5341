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

/// The learner's client of `endpoint` for `spec` in `mode`, default service settings and view.
async fn connect(
    endpoint: &str,
    spec: &pegmarl_core::env::ScenarioSpec,
    mode: Mode,
) -> Result<DiscriminatorClient, ShapingError> {
    DiscriminatorClient::connect(
        endpoint,
        &ServiceConfig::default(),
        spec,
        mode,
        Default::default(),
    )
    .await
}

/// One randomly initialised policy of `hidden` units per agent of `spec`.
fn random_policies(spec: &pegmarl_core::env::ScenarioSpec, hidden: usize, seed: u64) -> PolicySet {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mlp = MlpSpec {
        input: spec.obs_dim,
        hidden: vec![hidden],
        output: spec.num_actions,
        activation: Activation::Tanh,
    };
    PolicySet::new(
        (0..spec.num_agents)
            .map(|_| Mlp::new(mlp.clone(), 1.0, 0.01, &mut rng))
            .collect(),
    )
}

fn rollout(scenario: &str, num_envs: usize, steps: usize) -> Rollout {
    let mut worker = RolloutWorker::new(scenario, num_envs, 3).unwrap();
    let spec = worker.spec().clone();
    let mut policies = random_policies(&spec, 16, 0);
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
    let mut client = connect(&endpoint, &spec, Mode::Pegmarl).await.unwrap();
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
        let batch = agent_batch(&[&a, &b], agent, pegmarl_core::demo::DemoView::Personal);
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
    let err = connect(&endpoint, &lava3, Mode::Pegmarl).await.unwrap_err();
    assert!(
        matches!(&err, ShapingError::Mismatch(m) if m.contains("2 agents") && m.contains("lava-3")),
        "{err}"
    );
    let coop = scenario_spec("coopnav-wall").unwrap();
    let err = connect(&endpoint, &coop, Mode::Pegmarl).await.unwrap_err();
    assert!(
        matches!(&err, ShapingError::Mismatch(m) if m.contains("personal-view states of 2 dims")),
        "{err}"
    );
    let lava2 = scenario_spec("lava-2").unwrap();
    let err = connect(&endpoint, &lava2, Mode::Dm2).await.unwrap_err();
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
    let client = connect(&endpoint, &spec, Mode::Pegmarl).await.unwrap();
    service.stop().await;
    let r = rollout("lava-2", 2, 10);

    // Retried for the timeout, then the transport error itself.
    let mut retrying = client
        .clone()
        .with_reconnect(Duration::from_millis(200), stop.clone());
    let err = retrying.update_and_shape(&[&r]).await.unwrap_err();
    assert!(
        matches!(&err, ShapingError::Rpc { rpc: "UpdateAndShape", status } if status.code() == pegmarl_proto::tonic::Code::Unavailable),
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

/// A joint lava-2 set (full observations, 4 dims) from two policies acting together.
fn joint_set() -> pegmarl_core::demo::DemoSet {
    let spec = scenario_spec("lava-2").unwrap();
    let mut policies = random_policies(&spec, 8, 1);
    pegmarl_core::demo::collect_joint(
        "lava-2",
        &mut policies,
        ActionSelection::Sample,
        4,
        2,
        4,
        "joint co-trained test",
    )
    .unwrap()
    .set
}

/// The state view comes from the set's manifest, once at start: a joint set makes the learner
/// send full observations (`o_i`, `o_i'`, the observation reached where an episode ended), a
/// learner set to the personal view is refused naming both views, and a personalized set
/// with `discriminator.view = "observation"` likewise.
#[tokio::test]
async fn the_state_view_is_the_sets_and_a_learner_insisting_on_another_is_refused() {
    use pegmarl_core::config::StateViewSetting;
    use pegmarl_core::demo::DemoView;
    let config = RunConfig::preset("lava-2", Mode::Pegmarl);
    let service = LocalService::start(
        pegmarl_discriminator::settings::ServiceSettings::from_run_config(&config),
        joint_set(),
    )
    .await;
    let endpoint = service.endpoint();
    let spec = scenario_spec("lava-2").unwrap();
    let service_config = ServiceConfig::default();

    // Refused at connect: the learner insists on personal states.
    let err = DiscriminatorClient::connect(
        &endpoint,
        &service_config,
        &spec,
        Mode::Pegmarl,
        StateViewSetting::Personal,
    )
    .await
    .unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, ShapingError::Mismatch(_)), "{text}");
    assert!(
        text.contains("`observation` view")
            && text.contains("discriminator.view = \"personal\"")
            && text.contains("agent 0"),
        "{text}"
    );

    // Auto (and observation) take the set's view: the service reports it, and the learner's
    // requests carry observations, which the service accepts (4 values a row).
    for setting in [StateViewSetting::Auto, StateViewSetting::Observation] {
        let mut client =
            DiscriminatorClient::connect(&endpoint, &service_config, &spec, Mode::Pegmarl, setting)
                .await
                .unwrap();
        let r = rollout("lava-2", 4, 120);
        let (shaped, stats) = client.update_and_shape(&[&r]).await.unwrap();
        assert_eq!(shaped.per_rollout.len(), 1);
        assert_eq!(shaped.per_rollout[0].len(), r.rows() * 2);
        assert!(stats.model_version >= 1, "{stats:?}");
    }
    let mut raw = pb::discriminator_service_client::DiscriminatorServiceClient::connect(endpoint)
        .await
        .unwrap();
    let info = raw.info(pb::InfoRequest {}).await.unwrap().into_inner();
    for a in &info.agents {
        assert_eq!(a.view, pb::StateView::Observation as i32);
        assert_eq!(a.personal_dim as usize, spec.obs_dim);
    }
    // The batch of the observation view is o_i, o_i' of every row.
    let r = rollout("lava-2", 2, 110);
    let batch = agent_batch(&[&r], 1, DemoView::Observation);
    let o = spec.obs_dim;
    assert_eq!(batch.states.len(), r.rows() * o);
    for i in 0..r.rows() {
        let k = i * 2 + 1;
        assert_eq!(batch.states[i * o..(i + 1) * o], r.obs[k * o..(k + 1) * o]);
        assert_eq!(
            batch.next_states[i * o..(i + 1) * o],
            r.next_obs[k * o..(k + 1) * o]
        );
    }
    service.stop().await;

    // A personalized set with a learner insisting on observations: refused the other way.
    let personal = start_service("lava-2", Mode::Pegmarl).await;
    let err = DiscriminatorClient::connect(
        &personal.endpoint(),
        &service_config,
        &spec,
        Mode::Pegmarl,
        StateViewSetting::Observation,
    )
    .await
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("`personal` view") && err.contains("discriminator.view = \"observation\""),
        "{err}"
    );
    personal.stop().await;
}
