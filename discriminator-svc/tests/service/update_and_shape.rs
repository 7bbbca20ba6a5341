//! `UpdateAndShape` is Algorithm 1's two discriminator steps in one round trip: it must answer
//! exactly what `Update` followed by one `ShapedReward` per agent answers, and an update must not
//! depend on how many threads the agents are trained on.

use crate::support::{Harness, batch, bits, demos, settings};
use pegmarl_core::config::{EtaSchedule, RunConfig};
use pegmarl_core::demo::bfs_demo_set;
use pegmarl_core::mode::Mode;
use pegmarl_discriminator::ServiceSettings;
use pegmarl_proto::discriminator::v1 as pb;

fn team_rewards(rows: usize, salt: u32) -> Vec<f32> {
    (0..rows)
        .map(|r| ((r as u32 + salt) % 4) as f32 - 1.5)
        .collect()
}

fn request(agents: u32, rows: usize, salt: u32, rewards: bool) -> pb::UpdateAndShapeRequest {
    pb::UpdateAndShapeRequest {
        batches: (0..agents).map(|a| batch(a, rows, salt + a)).collect(),
        env_rewards: if rewards {
            team_rewards(rows, salt)
        } else {
            Vec::new()
        },
    }
}

/// Three iterations on two services from the same seed: one called with `Update` then
/// `ShapedReward` per agent, the other with `UpdateAndShape`; every figure must agree bit for bit.
async fn compare_with_separate_calls(s: ServiceSettings, with_rewards: bool) {
    let separate = Harness::start(s.clone(), demos()).await;
    let joint = Harness::start(s, demos()).await;
    let (mut a, mut b) = (separate.client.clone(), joint.client.clone());
    for k in 0..3 {
        let req = request(2, 700, 3 * k, with_rewards);
        let update = a
            .update(pb::UpdateRequest {
                batches: req.batches.clone(),
            })
            .await
            .unwrap()
            .into_inner();
        let mut shaped = Vec::new();
        for batch in &req.batches {
            let r = a
                .shaped_reward(pb::ShapedRewardRequest {
                    batch: Some(batch.clone()),
                    env_rewards: req.env_rewards.clone(),
                    eta: None,
                })
                .await
                .unwrap()
                .into_inner();
            shaped.push(r);
        }
        let both = b.update_and_shape(req).await.unwrap().into_inner();
        assert_eq!(
            both.update.as_ref(),
            Some(&update),
            "update figures, k = {k}"
        );
        assert_eq!(both.shaped.len(), shaped.len());
        for (one, other) in both.shaped.iter().zip(&shaped) {
            assert_eq!(bits(one), bits(other), "shaped rows, k = {k}");
            assert_eq!(
                (
                    one.agent,
                    one.model_version,
                    one.iteration,
                    one.eta.to_bits()
                ),
                (
                    other.agent,
                    other.model_version,
                    other.iteration,
                    other.eta.to_bits()
                ),
                "k = {k}"
            );
            assert_eq!(one.shaped_rewards.len(), 700);
        }
    }
    separate.stop().await;
    joint.stop().await;
}

#[tokio::test]
async fn update_and_shape_answers_what_update_then_shaped_reward_answer() {
    let mut s = settings();
    // η changes with every update, so the shaping must use the iteration after it.
    s.discriminator.eta_schedule = EtaSchedule::Exponential { rate: 0.5 };
    s.discriminator.eta = 0.3;
    compare_with_separate_calls(s, true).await;
}

#[tokio::test]
async fn update_and_shape_agrees_in_dm2_and_in_magail_without_rewards() {
    let mut s = settings();
    s.mode = Mode::Dm2;
    compare_with_separate_calls(s, true).await;
    let mut s = settings();
    s.mode = Mode::Magail;
    compare_with_separate_calls(s, false).await;
}

#[tokio::test]
async fn update_is_the_same_on_one_thread_and_on_several() {
    let mut config = RunConfig::preset("lava-4", Mode::Pegmarl);
    config.service.max_rows_per_request = 8192;
    let demos = bfs_demo_set("lava-4", 5, 1).unwrap();
    let mut answers = Vec::new();
    for threads in [1, 2, 3] {
        config.service.threads = threads;
        let h = Harness::start(ServiceSettings::from_run_config(&config), demos.clone()).await;
        let mut c = h.client.clone();
        let mut responses = Vec::new();
        for k in 0..2 {
            let r = c.update_and_shape(request(4, 1500, k, true)).await.unwrap();
            responses.push(r.into_inner());
        }
        answers.push((threads, responses));
        h.stop().await;
    }
    let (_, serial) = &answers[0];
    for (threads, parallel) in &answers[1..] {
        for (p, s) in parallel.iter().zip(serial) {
            assert_eq!(p.update, s.update, "update figures with {threads} threads");
            for (pa, sa) in p.shaped.iter().zip(&s.shaped) {
                assert_eq!(bits(pa), bits(sa), "shaped rows with {threads} threads");
            }
        }
    }
}

#[tokio::test]
async fn bad_update_and_shape_requests_name_the_field() {
    let h = Harness::start(settings(), demos()).await;
    let mut c = h.client.clone();
    let expect_invalid = |r: Result<_, tonic::Status>, needle: &str| match r {
        Ok(_) => panic!("accepted; expected an error naming {needle}"),
        Err(status) => {
            assert_eq!(status.code(), tonic::Code::InvalidArgument, "{status:?}");
            assert!(status.message().contains(needle), "{status:?}");
        }
    };
    let mut uneven = request(2, 50, 0, true);
    uneven.batches[1] = batch(1, 49, 0);
    expect_invalid(c.update_and_shape(uneven).await, "batches[1].actions");
    let mut short = request(2, 50, 0, true);
    short.env_rewards.pop();
    expect_invalid(c.update_and_shape(short).await, "env_rewards");
    expect_invalid(
        c.update_and_shape(request(2, 50, 0, false)).await,
        "env_rewards",
    );
    let mut huge = request(2, 50, 0, true);
    huge.env_rewards[7] = 3.0e38;
    expect_invalid(c.update_and_shape(huge).await, "row 7");
    expect_invalid(
        c.update_and_shape(pb::UpdateAndShapeRequest::default())
            .await,
        "batches",
    );
    // Nothing was trained by the refused requests.
    let info = c.info(pb::InfoRequest {}).await.unwrap().into_inner();
    assert_eq!(info.model_version, 0);
    h.stop().await;
}
