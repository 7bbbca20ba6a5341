//! Demonstration sets from the gridworld BFS experts (DESIGN §6, collection (b)).
//!
//! Each agent's rows come from the expert of its personalized MDP (`<scenario>:agent<i>`). In a
//! personalized MDP every step's reward is 0 except the last one (success pays `10 − 9·t/T`; there
//! is no other agent to collide with), so each episode's return is the reward of its last row and
//! the per-step rewards of the file are exact. `done` is set on the last row of an episode that
//! terminated (goal or lava) and left at 0 on a time-limit truncation.

use super::{AgentDemos, DemoSet};
use crate::env::{EnvError, ExpertRollout, expert::rollout_expert, scenario_spec};

/// Converts one expert rollout into an agent's demonstrations.
pub fn from_rollout(
    scenario: &str,
    rollout: &ExpertRollout,
    num_actions: u32,
    episode_limit: usize,
    source: &str,
) -> AgentDemos {
    let p = rollout.personal_dim;
    let mut demos = AgentDemos::new(scenario, rollout.agent as u32, p, num_actions, source);
    for e in 0..rollout.episodes() {
        let rows = rollout.episode_starts[e]..rollout.episode_starts[e + 1];
        let last = rows.end - 1;
        let truncated = !rollout.successes[e] && rows.len() >= episode_limit;
        demos.begin_episode();
        for r in rows {
            let is_last = r == last;
            demos.push_step(
                &rollout.states[r * p..(r + 1) * p],
                u32::from(rollout.actions[r]),
                &rollout.next_states[r * p..(r + 1) * p],
                if is_last { rollout.returns[e] } else { 0.0 },
                is_last && !truncated,
            );
        }
    }
    demos
}

/// `episodes` BFS-expert episodes for every agent of the joint gridworld `scenario`, seeded with
/// `seed` (agent `i` uses `seed + i`).
pub fn bfs_demo_set(scenario: &str, episodes: usize, seed: u64) -> Result<DemoSet, EnvError> {
    let joint = scenario_spec(scenario)?;
    let source = format!("bfs-expert episodes={episodes} seed={seed}");
    let mut agents = Vec::with_capacity(joint.num_agents);
    for i in 0..joint.num_agents {
        let name = format!("{}:agent{i}", joint.name);
        let spec = scenario_spec(&name)?;
        let rollout = rollout_expert(&name, episodes, seed.wrapping_add(i as u64))?;
        agents.push(from_rollout(
            &joint.name,
            &rollout,
            spec.num_actions as u32,
            spec.episode_limit,
            &source,
        ));
    }
    Ok(DemoSet {
        scenario: joint.name,
        source,
        agents,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::{read_demo_set, write_demo_set};

    #[test]
    fn lava_expert_demos_are_optimal_and_round_trip() {
        let set = bfs_demo_set("lava-2", 3, 1).unwrap();
        assert_eq!(set.agents.len(), 2);
        for (i, a) in set.agents.iter().enumerate() {
            assert_eq!((a.agent as usize, a.personal_dim, a.num_actions), (i, 2, 5));
            assert_eq!(a.episodes(), 3);
            // The corner-to-corner shortest path is 18 steps: return 10 − 9·18/100.
            let m = a.meta();
            assert!((m.returns.mean - 8.38).abs() < 1e-5, "{m:?}");
            assert_eq!(a.rows(), 3 * 18);
            let last = a.episode_rows(0).end - 1;
            assert!(a.dones[last] && !a.dones[0]);
        }
        let dir = tempfile::tempdir().unwrap();
        write_demo_set(dir.path(), &set).unwrap();
        assert_eq!(read_demo_set(dir.path()).unwrap(), set);
    }

    #[test]
    fn unknown_scenario_is_an_error() {
        assert!(bfs_demo_set("lava-9", 1, 1).is_err());
    }
}
