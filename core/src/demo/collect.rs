//! Recording personalized demonstrations: any [`DemoPolicy`] acting alone in an agent's
//! personalized MDP (`<scenario>:agent<i>`), optionally with ε-random actions, rows recorded
//! exactly as the environment produced them.
//!
//! Every row's `reward` and `done` come from the personalized MDP's step (so an episode's return
//! is the return in that MDP); `done` is 1 where the episode terminated (goal, lava) and 0 at a
//! time-limit truncation. A batch of envs runs together and each env plays a quota of episodes
//! fixed in advance: counting the first episodes to finish instead would under-represent long
//! episodes. Episodes are stored in the order they finish (deterministic for a seed).

use super::AgentDemos;
use crate::config::EnvConfig;
use crate::env::{EnvError, GridExpert, StepOutput, make_vec_env_with, scenario_spec_with};
use crate::policy::{ActionSelection, PolicySet};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// A policy that chooses every env's action from the current step output of a single-agent
/// (personalized) batch.
pub trait DemoPolicy {
    /// Writes one action per env into `actions` (`out.num_envs` entries).
    fn act(
        &mut self,
        out: &StepOutput,
        rng: &mut Xoshiro256PlusPlus,
        actions: &mut [u8],
    ) -> Result<(), EnvError>;
}

/// The BFS shortest-path expert of a gridworld personalized MDP (ties broken at random).
#[derive(Debug, Clone)]
pub struct BfsPolicy {
    expert: GridExpert,
}

impl BfsPolicy {
    /// The expert of the personalized gridworld MDP `permdp` (`NotGrid` for coopnav).
    pub fn new(permdp: &str) -> Result<Self, EnvError> {
        Ok(BfsPolicy {
            expert: GridExpert::for_scenario(permdp)?,
        })
    }
}

impl DemoPolicy for BfsPolicy {
    fn act(
        &mut self,
        out: &StepOutput,
        rng: &mut Xoshiro256PlusPlus,
        actions: &mut [u8],
    ) -> Result<(), EnvError> {
        self.expert
            .actions_from_personal(&out.personal, rng, actions)
    }
}

/// A trained policy network acting on its observation.
#[derive(Debug)]
pub struct NetworkPolicy {
    policies: PolicySet,
    selection: ActionSelection,
    log_probs: Vec<f32>,
}

impl NetworkPolicy {
    /// `policies` must hold exactly one network (the agent of a personalized MDP).
    pub fn new(policies: PolicySet, selection: ActionSelection) -> Self {
        assert_eq!(policies.num_agents(), 1, "a personalized MDP has one agent");
        NetworkPolicy {
            policies,
            selection,
            log_probs: Vec::new(),
        }
    }
}

impl DemoPolicy for NetworkPolicy {
    fn act(
        &mut self,
        out: &StepOutput,
        rng: &mut Xoshiro256PlusPlus,
        actions: &mut [u8],
    ) -> Result<(), EnvError> {
        self.log_probs.resize(actions.len(), 0.0);
        self.policies.act(
            out.into(),
            self.selection,
            rng,
            actions,
            &mut self.log_probs,
        );
        Ok(())
    }
}

/// How many episodes to record, from which seed, in how many envs at once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollectPlan {
    /// Episodes to record.
    pub episodes: usize,
    /// Seed of the envs and of the action randomness.
    pub seed: u64,
    /// Envs stepped together (at most `episodes` are used).
    pub num_envs: usize,
    /// Probability of replacing each action by a uniformly random one.
    pub epsilon: f64,
}

/// The rows of one env's episode in progress (buffers reused across episodes).
#[derive(Debug, Default)]
struct EpisodeBuffer {
    states: Vec<f32>,
    actions: Vec<u32>,
    next_states: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
}

impl EpisodeBuffer {
    fn clear(&mut self) {
        self.states.clear();
        self.actions.clear();
        self.next_states.clear();
        self.rewards.clear();
        self.dones.clear();
    }

    fn append_to(&self, demos: &mut AgentDemos) {
        let p = demos.personal_dim;
        demos.begin_episode();
        for r in 0..self.actions.len() {
            demos.push_step(
                &self.states[r * p..(r + 1) * p],
                self.actions[r],
                &self.next_states[r * p..(r + 1) * p],
                self.rewards[r],
                self.dones[r],
            );
        }
    }
}

/// Records `plan.episodes` episodes of `policy` in the personalized MDP `permdp`
/// (`<scenario>:agent<i>`) with the settings `env`. The rows are agent `i`'s demonstrations of
/// the joint scenario.
pub fn collect_permdp(
    permdp: &str,
    env: &EnvConfig,
    policy: &mut dyn DemoPolicy,
    plan: CollectPlan,
    source: &str,
) -> Result<AgentDemos, EnvError> {
    record(permdp, env, policy, plan, source).map(|(demos, _)| demos)
}

/// Outcome of evaluation episodes in a personalized MDP.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EvalStats {
    /// Episodes run.
    pub episodes: usize,
    /// Mean return.
    pub mean_return: f64,
    /// Fraction of episodes whose last step met the success condition (gridworld: goal
    /// reached; coopnav: its landmark within 0.1).
    pub success_rate: f64,
}

/// Runs `plan.episodes` episodes of `policy` in `permdp` with the settings `env` and reports
/// return and success rate.
pub fn evaluate_permdp(
    permdp: &str,
    env: &EnvConfig,
    policy: &mut dyn DemoPolicy,
    plan: CollectPlan,
) -> Result<EvalStats, EnvError> {
    let (demos, successes) = record(permdp, env, policy, plan, "evaluation")?;
    let n = successes.len().max(1) as f64;
    Ok(EvalStats {
        episodes: successes.len(),
        mean_return: super::ReturnStats::of(&demos.episode_returns()).mean,
        success_rate: successes.iter().filter(|&&s| s).count() as f64 / n,
    })
}

/// The rows and, per episode, whether it ended in success.
fn record(
    permdp: &str,
    env_config: &EnvConfig,
    policy: &mut dyn DemoPolicy,
    plan: CollectPlan,
    source: &str,
) -> Result<(AgentDemos, Vec<bool>), EnvError> {
    let spec = scenario_spec_with(permdp, env_config)?;
    let Some(agent) = spec.personal_agent else {
        return Err(EnvError::NotPersonalized {
            scenario: permdp.to_owned(),
            what: "demonstration collection",
        });
    };
    let p = spec.personal_dim;
    let mut demos = AgentDemos::new(&spec.base, agent as u32, p, spec.num_actions as u32, source);
    let mut successes = Vec::with_capacity(plan.episodes);
    if plan.episodes == 0 {
        return Ok((demos, successes));
    }
    let num_envs = plan.num_envs.clamp(1, plan.episodes);
    let mut env = make_vec_env_with(permdp, env_config, num_envs, plan.seed)?;
    let mut out = env.new_output();
    env.reset(&mut out)?;
    // A stream of its own: action randomness must not be correlated with the envs' draws.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(plan.seed ^ 0xD3E0_5C01_1EC7);
    let mut quota = crate::env::episode_quotas(plan.episodes, num_envs);
    let mut buffers: Vec<EpisodeBuffer> = (0..num_envs).map(|_| EpisodeBuffer::default()).collect();
    let mut actions = vec![0u8; num_envs];
    let mut recorded = 0;
    while recorded < plan.episodes {
        policy.act(&out, &mut rng, &mut actions)?;
        if plan.epsilon > 0.0 {
            for (e, a) in actions.iter_mut().enumerate() {
                if rng.random::<f64>() < plan.epsilon {
                    *a = out.random_available_action(e, 0, &mut rng);
                }
            }
        }
        for (e, buf) in buffers.iter_mut().enumerate() {
            buf.states.extend_from_slice(out.personal_of(e, 0));
        }
        env.step(&actions, &mut out)?;
        for (e, buf) in buffers.iter_mut().enumerate() {
            buf.actions.push(u32::from(actions[e]));
            buf.next_states
                .extend_from_slice(out.next_personal_of(e, 0));
            buf.rewards.push(out.reward[e]);
            buf.dones.push(out.terminated[e]);
            if out.done(e) {
                if quota[e] > 0 {
                    quota[e] -= 1;
                    recorded += 1;
                    buf.append_to(&mut demos);
                    successes.push(out.success[e]);
                }
                buf.clear();
            }
        }
    }
    Ok((demos, successes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(episodes: usize, epsilon: f64) -> CollectPlan {
        CollectPlan {
            episodes,
            seed: 3,
            num_envs: 4,
            epsilon,
        }
    }

    /// `plan`'s episodes of the BFS expert of `permdp`, default settings.
    fn bfs_rows(permdp: &str, plan: CollectPlan) -> Result<AgentDemos, EnvError> {
        let mut bfs = BfsPolicy::new(permdp)?;
        collect_permdp(permdp, &EnvConfig::default(), &mut bfs, plan, "t")
    }

    #[test]
    fn bfs_rows_are_optimal_chained_and_reproducible() {
        let d = bfs_rows("lava-4:agent1", plan(10, 0.0)).unwrap();
        assert_eq!(
            (d.scenario.as_str(), d.agent, d.episodes()),
            ("lava-4", 1, 10)
        );
        // (0,9) → (9,0) around the pond: 18 moves, return 10 − 9·18/100.
        assert_eq!(d.rows(), 180);
        for (e, ret) in d.episode_returns().into_iter().enumerate() {
            assert!((ret - 8.38).abs() < 1e-5, "episode {e}: {ret}");
            let rows = d.episode_rows(e);
            assert_eq!(&d.states[2 * rows.start..2 * rows.start + 2], &[0.0, 1.0]);
            assert!(d.dones[rows.end - 1]);
            for r in rows.start + 1..rows.end {
                assert_eq!(
                    &d.states[2 * r..2 * r + 2],
                    &d.next_states[2 * r - 2..2 * r]
                );
                assert!(!d.dones[r - 1]);
            }
        }
        let again = bfs_rows("lava-4:agent1", plan(10, 0.0)).unwrap();
        assert_eq!(again, d);
    }

    #[test]
    fn random_actions_lower_the_return_and_truncations_are_not_done() {
        let noisy = bfs_rows("door-hard:agent0", plan(40, 0.9)).unwrap();
        let returns = noisy.episode_returns();
        let mean = returns.iter().sum::<f64>() / returns.len() as f64;
        assert!(mean < 8.65 - 1.0, "mean = {mean}");
        // Some episodes hit the 100-step limit: 100 rows, last one not done, return 0.
        let truncated: Vec<usize> = (0..noisy.episodes())
            .filter(|&e| !noisy.dones[noisy.episode_rows(e).end - 1])
            .collect();
        assert!(!truncated.is_empty(), "no truncated episode at ε = 0.9");
        for e in truncated {
            assert_eq!(noisy.episode_rows(e).len(), 100);
            assert_eq!(returns[e], 0.0);
        }
    }

    #[test]
    fn collection_needs_a_personalized_mdp() {
        let mut bfs = BfsPolicy::new("lava-2:agent0").unwrap();
        let env = EnvConfig::default();
        assert!(matches!(
            collect_permdp("lava-2", &env, &mut bfs, plan(1, 0.0), "t"),
            Err(EnvError::NotPersonalized { .. })
        ));
        assert!(matches!(
            BfsPolicy::new("coopnav-wall:agent0"),
            Err(EnvError::NotGrid { .. })
        ));
    }
}
