//! `discriminator.goal_hold_steps`: the service extends personalized sets with "stay on the
//! goal" rows when it loads them, and refuses the setting where the scenario has no stay action.

use crate::support::{Harness, demos, settings};
use pegmarl_core::demo::{AgentDemos, DemoSet};
use pegmarl_discriminator::{Discriminator, ServiceError};
use pegmarl_proto::discriminator::v1 as pb;

#[tokio::test]
async fn loaded_sets_gain_three_stay_rows_per_episode_that_reached_its_goal() {
    let set = demos();
    let plain: Vec<u64> = set.agents.iter().map(|a| a.rows() as u64).collect();
    let episodes: Vec<u64> = set.agents.iter().map(|a| a.episodes() as u64).collect();
    // Every BFS episode of lava-2 ends on its goal.
    for a in &set.agents {
        let last = a.rows() - 1;
        assert!(a.dones[last] && a.rewards[last] > 0.0);
    }
    let mut s = settings();
    s.discriminator.goal_hold_steps = 3;
    let h = Harness::start(s, set).await;
    let info = h
        .client
        .clone()
        .info(pb::InfoRequest {})
        .await
        .unwrap()
        .into_inner();
    for (i, agent) in info.agents.iter().enumerate() {
        assert_eq!(agent.demo_rows, plain[i] + 3 * episodes[i], "agent {i}");
        assert_eq!(agent.demo_episodes, episodes[i], "agent {i}");
    }
    h.stop().await;
}

#[test]
fn a_scenario_without_a_stay_action_refuses_goal_holds() {
    let mut s = settings();
    s.scenario = "coopnav-wall".into();
    s.discriminator.goal_hold_steps = 3;
    let agents = (0..2)
        .map(|i| {
            let mut agent = AgentDemos::new("coopnav-wall", i, 8, 5, "test");
            agent.push_step(&[0.0; 8], 0, &[0.0; 8], 1.0, true);
            agent
        })
        .collect();
    let set = DemoSet {
        scenario: "coopnav-wall".into(),
        source: "test".into(),
        agents,
    };
    let err = Discriminator::new(s, set).unwrap_err();
    assert!(matches!(err, ServiceError::Mismatch(_)), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("goal_hold_steps") && text.contains("coopnav-wall"),
        "{text}"
    );
}
