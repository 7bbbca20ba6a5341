//! What a demonstration set holds: per agent its size and episode returns (`pegmarl demos
//! inspect`; its visitation heatmap is drawn by `pegmarl_viz::demo_heatmap`).
//!
//! Returns of personalized sets (`view = personal`) are measured in the agent's personalized
//! MDP by replaying every episode's actions from its first state ([`super::replay`]), whatever
//! the file's `reward` column says; a set whose episodes cannot be replayed there is an error.
//! Joint sets (`view = observation`) come from the joint scenario, where other agents make a
//! replay of one agent's actions meaningless: their returns are the sums of the stored `reward`
//! column (the team reward of the joint scenario).

use super::replay::{ReplayMismatch, replay_returns};
use super::{AgentDemos, DemoSet, DemoView, ReturnStats};
use crate::config::EnvConfig;
use crate::env::{EnvError, scenario_spec};
use serde::Serialize;

/// Why a set could not be inspected.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// The set's scenario is unknown.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A personalized episode cannot be replayed in its personalized MDP.
    #[error(transparent)]
    Replay(#[from] ReplayMismatch),
    /// The set's dimensions do not fit its scenario.
    #[error("demonstrations do not fit scenario `{scenario}`: {reason}")]
    Dims {
        /// The scenario.
        scenario: String,
        /// What differs.
        reason: String,
    },
}

/// Where the reported returns come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReturnsFrom {
    /// Replayed in the agent's personalized MDP.
    PermdpReplay,
    /// Sums of the stored `reward` column.
    StoredRewards,
}

/// One agent's line of `pegmarl demos inspect --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AgentReport {
    /// Agent index.
    pub agent: u32,
    /// Rows (state–action samples).
    pub samples: usize,
    /// Episodes.
    pub episodes: usize,
    /// Mean episode return.
    pub mean_return: f64,
    /// Smallest episode return.
    pub min_return: f64,
    /// Largest episode return.
    pub max_return: f64,
    /// Where the returns come from.
    pub returns_from: ReturnsFrom,
    /// Mean of the stored `reward` column's episode sums (equal to `mean_return` for sets this
    /// project collected or imported).
    pub stored_mean_return: f64,
    /// Dimension of the states.
    pub state_dims: usize,
    /// Which view the states are.
    pub view: DemoView,
    /// Number of actions.
    pub num_actions: u32,
    /// Rows per action id.
    pub action_counts: Vec<u64>,
}

/// `pegmarl demos inspect --json`: the scenario and one report per agent.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SetReport {
    /// Scenario of the set.
    pub scenario: String,
    /// Source of the set (manifest).
    pub source: String,
    /// One entry per agent.
    pub agents: Vec<AgentReport>,
}

/// Size and returns of one agent's demonstrations; returns of personalized ones replayed in the
/// personalized MDP with the settings `env`.
pub fn inspect_agent(demos: &AgentDemos, env: &EnvConfig) -> Result<AgentReport, ReplayMismatch> {
    let (returns, from) = match demos.view {
        DemoView::Personal => (replay_returns(demos, env)?, ReturnsFrom::PermdpReplay),
        DemoView::Observation => (demos.episode_returns(), ReturnsFrom::StoredRewards),
    };
    let stats = ReturnStats::of(&returns);
    let mut action_counts = vec![0u64; demos.num_actions as usize];
    for &a in &demos.actions {
        action_counts[a as usize] += 1;
    }
    Ok(AgentReport {
        agent: demos.agent,
        samples: demos.rows(),
        episodes: demos.episodes(),
        mean_return: stats.mean,
        min_return: stats.min,
        max_return: stats.max,
        returns_from: from,
        stored_mean_return: ReturnStats::of(&demos.episode_returns()).mean,
        state_dims: demos.personal_dim,
        view: demos.view,
        num_actions: demos.num_actions,
        action_counts,
    })
}

/// Reports of every agent of a set (after [`check_dims`]), replayed with the settings `env`.
pub fn inspect_set(set: &DemoSet, env: &EnvConfig) -> Result<SetReport, InspectError> {
    check_dims(set)?;
    Ok(SetReport {
        scenario: set.scenario.clone(),
        source: set.source.clone(),
        agents: set
            .agents
            .iter()
            .map(|d| inspect_agent(d, env))
            .collect::<Result<_, _>>()?,
    })
}

/// Checks a set's dimensions against its scenario: agent count, and each agent's state
/// dimension for its view (personal view or observation) and action count.
pub fn check_dims(set: &DemoSet) -> Result<(), InspectError> {
    let spec = scenario_spec(&set.scenario)?;
    let mismatch = |reason: String| InspectError::Dims {
        scenario: spec.name.clone(),
        reason,
    };
    if set.agents.len() != spec.num_agents {
        return Err(mismatch(format!(
            "the set has {} agents, the scenario has {}",
            set.agents.len(),
            spec.num_agents
        )));
    }
    for d in &set.agents {
        let expected = d.view.state_dim(&spec);
        if d.personal_dim != expected || d.num_actions as usize != spec.num_actions {
            return Err(mismatch(format!(
                "agent {}: {} states of {} dims and {} actions, the scenario has {expected} and {}",
                d.agent,
                d.view.as_str(),
                d.personal_dim,
                d.num_actions,
                spec.num_actions
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::bfs_demo_set;

    #[test]
    fn report_counts_rows_and_replays_returns() {
        let set = bfs_demo_set("lava-2", 4, 1).unwrap();
        let r = inspect_set(&set, &EnvConfig::default()).unwrap();
        assert_eq!(r.agents.len(), 2);
        for a in &r.agents {
            assert_eq!((a.samples, a.episodes), (72, 4));
            assert!((a.mean_return - 8.38).abs() < 1e-5);
            assert_eq!(a.min_return, a.max_return);
            assert_eq!(a.returns_from, ReturnsFrom::PermdpReplay);
            assert_eq!(a.action_counts.iter().sum::<u64>(), 72);
            // Around the pond from one corner to the other: 9 moves along each axis.
            assert_eq!(a.action_counts[4], 0);
        }
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["agents"][1]["agent"], 1);
        assert_eq!(json["agents"][0]["samples"], 72);
    }

    #[test]
    fn stored_rewards_that_lie_are_not_reported() {
        let mut set = bfs_demo_set("door-easy", 2, 1).unwrap();
        for r in set.agents[0].rewards.iter_mut() {
            *r = 100.0;
        }
        let r = inspect_set(&set, &EnvConfig::default()).unwrap();
        assert!((r.agents[0].mean_return - 9.46).abs() < 1e-5, "{r:?}");
        assert!(r.agents[0].stored_mean_return > 100.0);
    }

    #[test]
    fn a_set_for_other_dims_is_refused() {
        let mut set = bfs_demo_set("lava-2", 1, 1).unwrap();
        set.scenario = "lava-3".into();
        let e = inspect_set(&set, &EnvConfig::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 agents") && e.contains("lava-3"), "{e}");
        let mut set = bfs_demo_set("lava-2", 1, 1).unwrap();
        set.agents[1].view = DemoView::Observation;
        let e = inspect_set(&set, &EnvConfig::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("agent 1: observation states of 2 dims"), "{e}");
    }
}
