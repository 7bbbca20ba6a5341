//! Replaying an agent's actions in its personalized MDP.
//!
//! A personalized MDP has one agent, and with one agent every scenario's steps are
//! deterministic (the gridworlds' only randomness is the move order of several agents; coopnav's
//! is only where an episode starts). So the actions of an episode, replayed from its first
//! state, reproduce its states, rewards and end exactly: the importer uses this to derive what a
//! plain states/actions pair lacks (the last `s'` of an episode, rewards, `done`), and
//! `pegmarl demos inspect` to measure returns in the personalized MDP whatever a file's `reward`
//! column says.

use super::AgentDemos;
use crate::config::EnvConfig;
use crate::env::{EnvError, ScenarioSpec, StepOutput, VecEnv, make_vec_env_with};

/// Default largest difference per value between a row and the replayed state (coopnav files
/// written by other simulators differ in the last float digits; gridworld states are exact).
pub const DEFAULT_TOLERANCE: f32 = 1e-4;

/// One env of a personalized MDP, stepped one action at a time.
#[derive(Debug)]
pub struct Replayer {
    env: VecEnv,
    out: StepOutput,
    action: [u8; 1],
}

/// What one replayed step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayStep {
    /// Reward of the step.
    pub reward: f32,
    /// The episode terminated (goal, lava).
    pub terminated: bool,
    /// The episode hit the step limit.
    pub truncated: bool,
}

impl Replayer {
    /// A replayer of the personalized MDP `permdp` (`<scenario>:agent<i>`) with the default
    /// settings, at a start state.
    pub fn new(permdp: &str) -> Result<Self, EnvError> {
        Self::with_env(permdp, &EnvConfig::default())
    }

    /// A replayer of the personalized MDP `permdp` with the settings `env`, at a start state.
    pub fn with_env(permdp: &str, env: &EnvConfig) -> Result<Self, EnvError> {
        let mut env = make_vec_env_with(permdp, env, 1, 0)?;
        if !env.spec().is_personalized() {
            return Err(EnvError::NotPersonalized {
                scenario: permdp.to_owned(),
                what: "a replay",
            });
        }
        let mut out = env.new_output();
        env.reset(&mut out)?;
        Ok(Replayer {
            env,
            out,
            action: [0],
        })
    }

    /// The personalized MDP's spec (its `episode_limit` is the replayed episodes' length).
    pub fn spec(&self) -> &ScenarioSpec {
        self.env.spec()
    }

    /// Starts a new episode at a start state of the MDP's own choosing.
    pub fn reset(&mut self) -> Result<(), EnvError> {
        self.env.reset(&mut self.out)
    }

    /// Starts a new episode at `state`, which must be a start state within `tolerance` per
    /// value (coopnav: at rest in the start region; gridworld: the fixed start; see
    /// [`VecEnv::start_episode_at`]). The replay continues from exactly `state`.
    pub fn start_at(&mut self, state: &[f32], tolerance: f32) -> Result<(), EnvError> {
        self.env
            .start_episode_at(0, state, tolerance, &mut self.out)
    }

    /// The current personal state (the start state after [`Self::reset`] or an ended episode).
    pub fn state(&self) -> &[f32] {
        self.out.personal_of(0, 0)
    }

    /// The personal state reached by the last step (before any automatic reset).
    pub fn next_state(&self) -> &[f32] {
        self.out.next_personal_of(0, 0)
    }

    /// Steps with `action` (an ended episode starts over from the start state).
    pub fn step(&mut self, action: u8) -> Result<ReplayStep, EnvError> {
        self.action[0] = action;
        self.env.step(&self.action, &mut self.out)?;
        Ok(ReplayStep {
            reward: self.out.reward[0],
            terminated: self.out.terminated[0],
            truncated: self.out.truncated[0],
        })
    }
}

/// Return of every episode of `demos` measured by replaying its actions in the agent's
/// personalized MDP with the settings `env`, each from the episode's first state (which must be
/// a start state of the MDP within the import tolerance). Where an episode's rows outlast the
/// replayed episode (it ended earlier in the replay: the rows do not come from this MDP), the
/// error names the episode.
pub fn replay_returns(demos: &AgentDemos, env: &EnvConfig) -> Result<Vec<f64>, ReplayMismatch> {
    let permdp = format!("{}:agent{}", demos.scenario, demos.agent);
    let mut replayer = Replayer::with_env(&permdp, env).map_err(|e| ReplayMismatch {
        agent: demos.agent,
        episode: 0,
        reason: e.to_string(),
    })?;
    let mut returns = Vec::with_capacity(demos.episodes());
    let p = demos.personal_dim;
    for e in 0..demos.episodes() {
        let rows = demos.episode_rows(e);
        let first = &demos.states[rows.start * p..(rows.start + 1) * p];
        replayer
            .start_at(first, DEFAULT_TOLERANCE)
            .map_err(|err| ReplayMismatch {
                agent: demos.agent,
                episode: e,
                reason: err.to_string(),
            })?;
        let (first, last) = (rows.start, rows.end - 1);
        let mut total = 0.0f64;
        for r in rows {
            let step = replayer
                .step(demos.actions[r] as u8)
                .map_err(|err| ReplayMismatch {
                    agent: demos.agent,
                    episode: e,
                    reason: err.to_string(),
                })?;
            total += f64::from(step.reward);
            if (step.terminated || step.truncated) && r != last {
                return Err(ReplayMismatch {
                    agent: demos.agent,
                    episode: e,
                    reason: format!(
                        "the replayed episode ends after {} steps, the demonstrations have {}",
                        r - first + 1,
                        last - first + 1
                    ),
                });
            }
        }
        returns.push(total);
    }
    Ok(returns)
}

/// Demonstrations that cannot be replayed in their personalized MDP.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("agent {agent}, episode {episode}: cannot replay in the personalized mdp: {reason}")]
pub struct ReplayMismatch {
    /// Agent.
    pub agent: u32,
    /// Episode (0-based).
    pub episode: usize,
    /// What went wrong.
    pub reason: String,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::bfs_demo_set;

    #[test]
    fn replayed_returns_equal_the_recorded_ones() {
        let set = bfs_demo_set("door-hard", 5, 2).unwrap();
        for a in &set.agents {
            assert_eq!(
                replay_returns(a, &EnvConfig::default()).unwrap(),
                a.episode_returns()
            );
        }
    }

    #[test]
    fn rows_past_the_replayed_end_are_a_mismatch() {
        let mut set = bfs_demo_set("lava-2", 1, 1).unwrap();
        let a = &mut set.agents[0];
        // Continue the episode after the goal: the replay ended there.
        let s = a.next_states[a.next_states.len() - 2..].to_vec();
        a.push_step(&s, 4, &s, 0.0, false);
        let e = replay_returns(a, &EnvConfig::default()).unwrap_err();
        assert_eq!((e.agent, e.episode), (0, 0));
        assert!(e.to_string().contains("ends after 18 steps"), "{e}");
    }
}
