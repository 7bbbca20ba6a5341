//! The caller-owned buffers a batched step writes into ([`StepOutput`]) and the per-env RNG
//! streams every scenario family seeds from ([`env_rngs`]).
//!
//! Layouts are env-major: observations `[env][agent][obs_dim]`, personal states
//! `[env][agent][personal_dim]`, global states `[env][global_dim]`, available actions
//! `[env][agent][num_actions]`.

use super::spec::{EnvError, ScenarioSpec};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// One RNG per env of a batch: env `k` gets the `k`-th `jump()` of a Xoshiro256++ stream seeded
/// with `seed`, so streams never overlap and a batch is reproducible.
pub(crate) fn env_rngs(seed: u64, num_envs: usize) -> Vec<Xoshiro256PlusPlus> {
    let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..num_envs)
        .map(|_| {
            let rng = master.clone();
            master.jump();
            rng
        })
        .collect()
}

/// Caller-owned buffers one [`VecEnv::step`] writes into; size them once with
/// [`StepOutput::new`].
///
/// After a step, for every env `e`:
/// - `next_personal` holds each agent's personal state right after the step and before any
///   auto-reset — the `s_i'` of the transition;
/// - `global_state`, `obs` and `personal` hold the *current* state, i.e. the first state of
///   the new episode where the episode just ended (`terminated[e] || truncated[e]`); they are
///   the inputs of the next step, and `personal` is its `s_i`;
/// - `terminal_global_state`, `terminal_obs`, `episode_return`, `episode_length` and
///   `episode_collisions` are written only where the episode ended (the last global state, e.g.
///   to bootstrap a truncated episode, every agent's last observation, and the episode's
///   statistics); elsewhere they keep older values;
/// - `avail_actions` holds which actions each agent may take in the *current* state (1 =
///   available), like `obs`: the SMAX scenarios write SMAX's masks (a dead unit can only stop,
///   an attack only on a live enemy in range); every action of the gridworlds and coopnav is
///   always available, so their buffer stays all ones.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    /// Envs in the batch.
    pub num_envs: usize,
    /// Agents per env.
    pub num_agents: usize,
    /// Global state length.
    pub global_dim: usize,
    /// Observation length per agent.
    pub obs_dim: usize,
    /// Personal state length per agent.
    pub personal_dim: usize,
    /// Discrete actions per agent.
    pub num_actions: usize,
    /// Current global state, `num_envs × global_dim`.
    pub global_state: Vec<f32>,
    /// Current observation of every agent, `num_envs × num_agents × obs_dim`.
    pub obs: Vec<f32>,
    /// Current personal state `s_i` of every agent, `num_envs × num_agents × personal_dim`.
    pub personal: Vec<f32>,
    /// Personal state after the step, before auto-reset (`s_i'`), same layout as `personal`.
    pub next_personal: Vec<f32>,
    /// Global state reached by the step where the episode ended, `num_envs × global_dim`.
    pub terminal_global_state: Vec<f32>,
    /// Every agent's observation reached by the step where the episode ended (before the
    /// reset), same layout as `obs`.
    pub terminal_obs: Vec<f32>,
    /// Actions available in the current state, `num_envs × num_agents × num_actions`, 1 where
    /// available and 0 where not.
    pub avail_actions: Vec<u8>,
    /// Team reward of the step, per env.
    pub reward: Vec<f32>,
    /// The episode ended by a terminal event (success, lava).
    pub terminated: Vec<bool>,
    /// The episode hit the step limit without terminating.
    pub truncated: Vec<bool>,
    /// The step reached the scenario's success condition.
    pub success: Vec<bool>,
    /// A collision happened in the step.
    pub collision: Vec<bool>,
    /// Return of the episode that ended in this step (valid where it ended).
    pub episode_return: Vec<f32>,
    /// Length of the episode that ended in this step (valid where it ended).
    pub episode_length: Vec<u32>,
    /// Steps with a collision in the episode that ended in this step (valid where it ended).
    pub episode_collisions: Vec<u32>,
}

impl StepOutput {
    /// Buffers for `num_envs` envs of `spec`.
    pub fn new(spec: &ScenarioSpec, num_envs: usize) -> Self {
        let n = spec.num_agents;
        StepOutput {
            num_envs,
            num_agents: n,
            global_dim: spec.global_state_dim,
            obs_dim: spec.obs_dim,
            personal_dim: spec.personal_dim,
            num_actions: spec.num_actions,
            global_state: vec![0.0; num_envs * spec.global_state_dim],
            obs: vec![0.0; num_envs * n * spec.obs_dim],
            personal: vec![0.0; num_envs * n * spec.personal_dim],
            next_personal: vec![0.0; num_envs * n * spec.personal_dim],
            terminal_global_state: vec![0.0; num_envs * spec.global_state_dim],
            terminal_obs: vec![0.0; num_envs * n * spec.obs_dim],
            avail_actions: vec![1; num_envs * n * spec.num_actions],
            reward: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            success: vec![false; num_envs],
            collision: vec![false; num_envs],
            episode_return: vec![0.0; num_envs],
            episode_length: vec![0; num_envs],
            episode_collisions: vec![0; num_envs],
        }
    }

    /// Whether env `e`'s episode ended in the last step.
    pub fn done(&self, e: usize) -> bool {
        self.terminated[e] || self.truncated[e]
    }

    /// Observation of `agent` in env `e`.
    pub fn obs_of(&self, e: usize, agent: usize) -> &[f32] {
        let k = (e * self.num_agents + agent) * self.obs_dim;
        &self.obs[k..k + self.obs_dim]
    }

    /// Current personal state `s_i` of `agent` in env `e`.
    pub fn personal_of(&self, e: usize, agent: usize) -> &[f32] {
        let k = (e * self.num_agents + agent) * self.personal_dim;
        &self.personal[k..k + self.personal_dim]
    }

    /// Personal state `s_i'` reached by `agent` in env `e` in the last step (before reset).
    pub fn next_personal_of(&self, e: usize, agent: usize) -> &[f32] {
        let k = (e * self.num_agents + agent) * self.personal_dim;
        &self.next_personal[k..k + self.personal_dim]
    }

    /// Available actions of `agent` in env `e` (1 = available), in the current state.
    pub fn avail_actions_of(&self, e: usize, agent: usize) -> &[u8] {
        let k = (e * self.num_agents + agent) * self.num_actions;
        &self.avail_actions[k..k + self.num_actions]
    }

    /// A uniformly random action among those `agent` may take in env `e` (the ε draws of
    /// demonstration collection): [`random_available_action`] of its mask.
    pub fn random_available_action(&self, e: usize, agent: usize, rng: &mut impl Rng) -> u8 {
        random_available_action(self.avail_actions_of(e, agent), rng)
    }

    /// Clears the per-step fields of env `e` (after a reset).
    pub(crate) fn clear_step(&mut self, e: usize) {
        self.reward[e] = 0.0;
        self.terminated[e] = false;
        self.truncated[e] = false;
        self.success[e] = false;
        self.collision[e] = false;
    }

    /// Checks every buffer against the batch it is used with.
    pub(crate) fn check(&self, spec: &ScenarioSpec, num_envs: usize) -> Result<(), EnvError> {
        let n = spec.num_agents;
        let expect = |buffer: &'static str, got: usize, expected: usize| {
            if got == expected {
                Ok(())
            } else {
                Err(EnvError::OutputSize {
                    buffer,
                    expected,
                    got,
                })
            }
        };
        expect("num_envs", self.num_envs, num_envs)?;
        expect("num_agents", self.num_agents, n)?;
        expect(
            "global_state",
            self.global_state.len(),
            num_envs * spec.global_state_dim,
        )?;
        expect("obs", self.obs.len(), num_envs * n * spec.obs_dim)?;
        expect(
            "personal",
            self.personal.len(),
            num_envs * n * spec.personal_dim,
        )?;
        expect(
            "next_personal",
            self.next_personal.len(),
            num_envs * n * spec.personal_dim,
        )?;
        expect(
            "terminal_global_state",
            self.terminal_global_state.len(),
            num_envs * spec.global_state_dim,
        )?;
        expect(
            "terminal_obs",
            self.terminal_obs.len(),
            num_envs * n * spec.obs_dim,
        )?;
        expect("num_actions", self.num_actions, spec.num_actions)?;
        expect(
            "avail_actions",
            self.avail_actions.len(),
            num_envs * n * spec.num_actions,
        )?;
        expect("reward", self.reward.len(), num_envs)?;
        expect("terminated", self.terminated.len(), num_envs)?;
        expect("truncated", self.truncated.len(), num_envs)?;
        expect("success", self.success.len(), num_envs)?;
        expect("collision", self.collision.len(), num_envs)?;
        expect("episode_return", self.episode_return.len(), num_envs)?;
        expect("episode_length", self.episode_length.len(), num_envs)?;
        expect(
            "episode_collisions",
            self.episode_collisions.len(),
            num_envs,
        )
    }
}

/// A uniformly random action `a` with `avail[a] != 0` (the random policy of render and
/// baselines, the ε draws of demonstration collection). Every scenario keeps one action always
/// available; with none, action 0.
pub fn random_available_action(avail: &[u8], rng: &mut impl Rng) -> u8 {
    let count = avail.iter().filter(|&&a| a != 0).count();
    if count == 0 {
        return 0;
    }
    let pick = rng.random_range(0..count);
    let action = avail
        .iter()
        .enumerate()
        .filter(|&(_, &a)| a != 0)
        .nth(pick)
        .map_or(0, |(j, _)| j);
    action as u8
}

#[cfg(test)]
mod tests {
    use crate::env::make_vec_env;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// Random actions come only from the available ones, each of them drawn.
    #[test]
    fn random_available_actions_respect_the_mask() {
        let env = make_vec_env("lava-2", 1, 0).unwrap();
        let mut out = env.new_output();
        let k = out.num_actions;
        out.avail_actions[..k].copy_from_slice(&[0, 1, 0, 1, 0]);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
        let mut seen = [0u32; 5];
        for _ in 0..400 {
            seen[usize::from(out.random_available_action(0, 0, &mut rng))] += 1;
        }
        assert_eq!((seen[0], seen[2], seen[4]), (0, 0, 0));
        assert!(seen[1] > 100 && seen[3] > 100, "{seen:?}");
        out.avail_actions[..k].fill(0);
        assert_eq!(out.random_available_action(0, 0, &mut rng), 0);
    }
}
