//! Joint demonstrations (DESIGN §6): rollouts of trained policies acting together in the joint
//! scenario, every agent's rows with its **full observation** as the state
//! (`view = observation`), the view the discriminators take for joint demonstrations.
//!
//! Where the policies come from decides the kind: one jointly trained run (co-trained), or
//! each agent's policy from a separate run, executed together (non-co-trained). This module
//! only records; the caller assembles the [`PolicySet`].
//!
//! Row `(o_i, a_i, o_i')`: `o_i'` is the observation after the step (at an episode's last
//! row the observation the step reached, before the reset); `reward` is the team reward of the
//! step (every agent gets the same), `done` is 1 where the episode terminated. Episodes are
//! recorded as in [`super::collect`]: a batch of envs, each with a quota fixed in advance.

use super::{AgentDemos, DemoSet, DemoView};
use crate::env::{EnvError, make_vec_env, scenario_spec};
use crate::policy::{ActionSelection, PolicySet};
use crate::rollout::EpisodeStats;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// A joint set and the outcomes of its episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct JointCollection {
    /// The demonstrations.
    pub set: DemoSet,
    /// The recorded episodes' returns, successes (a combat map's wins) and lengths.
    pub episodes: EpisodeStats,
}

/// Records `episodes` episodes of `policies` (one per agent) in the joint `scenario` with
/// `num_envs` envs at once, seeded with `seed`.
pub fn collect_joint(
    scenario: &str,
    policies: &mut PolicySet,
    selection: ActionSelection,
    episodes: usize,
    seed: u64,
    num_envs: usize,
    source: &str,
) -> Result<JointCollection, EnvError> {
    let spec = scenario_spec(scenario)?;
    if spec.is_personalized() {
        return Err(EnvError::NotJoint {
            scenario: scenario.to_owned(),
            what: "joint demonstrations",
        });
    }
    let (n, o) = (spec.num_agents, spec.obs_dim);
    assert_eq!(policies.num_agents(), n, "one policy per agent");
    let mut agents: Vec<AgentDemos> = (0..n)
        .map(|i| {
            let mut d = AgentDemos::new(&spec.name, i as u32, o, spec.num_actions as u32, source);
            d.view = DemoView::Observation;
            d
        })
        .collect();
    let mut stats = EpisodeStats::default();
    let set = |agents| DemoSet {
        scenario: spec.name.clone(),
        source: source.to_owned(),
        agents,
    };
    if episodes == 0 {
        return Ok(JointCollection {
            set: set(agents),
            episodes: stats,
        });
    }
    let num_envs = num_envs.clamp(1, episodes);
    let mut env = make_vec_env(scenario, num_envs, seed)?;
    let mut out = env.new_output();
    env.reset(&mut out)?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x101E_7DE3_0000);
    let mut quota = crate::env::episode_quotas(episodes, num_envs);
    // Per env and agent: the rows of the episode in progress.
    let mut buffers: Vec<AgentDemos> = (0..num_envs * n)
        .map(|k| AgentDemos::new(&spec.name, (k % n) as u32, o, spec.num_actions as u32, ""))
        .collect();
    let mut actions = vec![0u8; num_envs * n];
    let mut log_probs = vec![0.0f32; num_envs * n];
    let mut before = vec![0.0f32; num_envs * n * o];
    let mut recorded = 0;
    while recorded < episodes {
        before.copy_from_slice(&out.obs);
        policies.act(
            (&out).into(),
            selection,
            &mut rng,
            &mut actions,
            &mut log_probs,
        );
        env.step(&actions, &mut out)?;
        for e in 0..num_envs {
            let done = out.done(e);
            let next = if done { &out.terminal_obs } else { &out.obs };
            for a in 0..n {
                let k = (e * n + a) * o;
                buffers[e * n + a].push_step(
                    &before[k..k + o],
                    u32::from(actions[e * n + a]),
                    &next[k..k + o],
                    out.reward[e],
                    out.terminated[e],
                );
            }
            if done {
                if quota[e] > 0 {
                    quota[e] -= 1;
                    recorded += 1;
                    stats.add_ended(&out, e);
                    for a in 0..n {
                        append_episode(&mut agents[a], &buffers[e * n + a]);
                    }
                }
                for a in 0..n {
                    clear(&mut buffers[e * n + a]);
                }
            }
        }
    }
    Ok(JointCollection {
        set: set(agents),
        episodes: stats,
    })
}

/// Appends the one episode held in `episode` to `demos`.
fn append_episode(demos: &mut AgentDemos, episode: &AgentDemos) {
    let p = demos.personal_dim;
    demos.begin_episode();
    for r in 0..episode.rows() {
        demos.push_step(
            &episode.states[r * p..(r + 1) * p],
            episode.actions[r],
            &episode.next_states[r * p..(r + 1) * p],
            episode.rewards[r],
            episode.dones[r],
        );
    }
}

fn clear(d: &mut AgentDemos) {
    d.states.clear();
    d.actions.clear();
    d.next_states.clear();
    d.rewards.clear();
    d.dones.clear();
    d.episode_starts.clear();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::{inspect_set, read_demo_set, write_demo_set};
    use pegmarl_nn::{Activation, Mlp, MlpSpec};

    fn random_policies(obs_dim: usize, agents: usize) -> PolicySet {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let spec = MlpSpec {
            input: obs_dim,
            hidden: vec![8],
            output: 5,
            activation: Activation::Tanh,
        };
        PolicySet::new(
            (0..agents)
                .map(|_| Mlp::new(spec.clone(), 1.0, 0.01, &mut rng))
                .collect(),
        )
    }

    #[test]
    fn joint_rows_hold_full_observations_chained_within_episodes() {
        for (name, obs_dim, agents) in [("lava-3", 6, 3), ("coopnav-wall", 12, 2)] {
            let mut policies = random_policies(obs_dim, agents);
            let collected =
                collect_joint(name, &mut policies, ActionSelection::Sample, 6, 2, 4, "t").unwrap();
            let set = collected.set;
            assert_eq!(collected.episodes.count, 6);
            // The outcomes are the recorded episodes' own: the same returns.
            let stored: f64 = set.agents[0].episode_returns().iter().sum();
            assert!((collected.episodes.return_sum - stored).abs() < 1e-3 * (1.0 + stored.abs()));
            assert_eq!(set.agents.len(), agents);
            let returns0 = set.agents[0].episode_returns();
            for d in &set.agents {
                assert_eq!(
                    (d.view, d.personal_dim, d.episodes()),
                    (DemoView::Observation, obs_dim, 6)
                );
                // Team reward: every agent's episodes have the same returns.
                assert_eq!(d.episode_returns(), returns0);
                for e in 0..d.episodes() {
                    let rows = d.episode_rows(e);
                    for r in rows.start + 1..rows.end {
                        let p = obs_dim;
                        assert_eq!(
                            &d.states[r * p..(r + 1) * p],
                            &d.next_states[(r - 1) * p..r * p]
                        );
                    }
                }
            }
            // Gridworld observations are the global state: agent 0's and agent 1's agree.
            if name == "lava-3" {
                assert_eq!(set.agents[0].states, set.agents[1].states);
                assert_eq!(set.agents[0].next_states, set.agents[2].next_states);
            }
            let dir = tempfile::tempdir().unwrap();
            write_demo_set(dir.path(), &set).unwrap();
            let back = read_demo_set(dir.path()).unwrap();
            assert_eq!(back, set);
            let report = inspect_set(&back, &crate::config::EnvConfig::default()).unwrap();
            assert_eq!(report.agents[0].state_dims, obs_dim);
        }
    }
}
