//! A batch of SMAX battles behind [`VecEnv`](crate::env::VecEnv): reset, step, and the
//! [`StepOutput`] buffers (observations, world state, personal states = own features,
//! available-action masks, team reward, win flag as `success`).

use super::SmaxLayout;
use super::battle::SmaxBattle;
use super::masks::write_ally_mask;
use super::obs::{
    OWN_FEATURES, obs_dim, state_dim, write_ally_obs, write_own_features, write_world_state,
};
use super::world::{SmaxRules, SmaxState, spawn};
use crate::env::output::{StepOutput, env_rngs};
use rand_xoshiro::Xoshiro256PlusPlus;

/// One env of the batch: the battle, its RNG stream and the episode's running statistics.
#[derive(Debug, Clone)]
struct SmaxEnv {
    battle: SmaxBattle,
    rng: Xoshiro256PlusPlus,
    ret: f32,
}

/// State of one env, for rendering and tests.
#[derive(Debug, Clone, PartialEq)]
pub struct SmaxSnapshot {
    /// The world.
    pub state: SmaxState,
    /// Every unit's action in the last step (allies', then the heuristic enemies').
    pub last_actions: Vec<u8>,
}

/// A batch of SMAX envs. Built and stepped through [`VecEnv`](crate::env::VecEnv), which
/// validates actions and buffers first.
#[derive(Debug, Clone)]
pub struct SmaxBatch {
    layout: SmaxLayout,
    envs: Vec<SmaxEnv>,
}

impl SmaxBatch {
    /// Builds `num_envs` battles of `layout`; env `k` draws from the `k`-th jump of a
    /// Xoshiro256++ stream seeded with `seed` (spawns, cooldown deviations, heuristic targets).
    pub(crate) fn new(layout: SmaxLayout, num_envs: usize, seed: u64) -> Self {
        let envs = env_rngs(seed, num_envs)
            .into_iter()
            .map(|mut rng| SmaxEnv {
                battle: SmaxBattle::new(spawn(&layout.rules, &mut rng)),
                rng,
                ret: 0.0,
            })
            .collect();
        SmaxBatch { layout, envs }
    }

    /// The rules.
    pub fn layout(&self) -> &SmaxLayout {
        &self.layout
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Snapshot of env `env`.
    pub fn snapshot(&self, env: usize) -> SmaxSnapshot {
        let b = &self.envs[env].battle;
        SmaxSnapshot {
            state: b.state.clone(),
            last_actions: b.last_actions[..self.layout.rules.num_units].to_vec(),
        }
    }

    fn reset_env(&mut self, e: usize) {
        let env = &mut self.envs[e];
        env.battle = SmaxBattle::new(spawn(&self.layout.rules, &mut env.rng));
        env.ret = 0.0;
    }

    /// Starts env `e`'s episode from `state` (e.g. a state recorded from SMAX) with fresh
    /// heuristic memories; refreshes its current-state buffers.
    pub(crate) fn start_at(&mut self, e: usize, state: SmaxState, out: &mut StepOutput) {
        self.envs[e].battle = SmaxBattle::new(state);
        self.envs[e].ret = 0.0;
        self.write_current(e, out);
        out.clear_step(e);
    }

    /// Writes env `e`'s current observations, personal states, world state and masks.
    fn write_current(&self, e: usize, out: &mut StepOutput) {
        let rules = &self.layout.rules;
        let s = &self.envs[e].battle.state;
        let (n, od, gd, na) = (
            rules.num_allies,
            obs_dim(rules),
            state_dim(rules),
            out.num_actions,
        );
        write_world_state(rules, s, &mut out.global_state[e * gd..(e + 1) * gd]);
        for a in 0..n {
            let k = e * n + a;
            let obs = &mut out.obs[k * od..(k + 1) * od];
            write_ally_obs(rules, s, a, obs);
            out.personal[k * OWN_FEATURES..(k + 1) * OWN_FEATURES]
                .copy_from_slice(&obs[od - OWN_FEATURES..]);
            write_ally_mask(rules, s, a, &mut out.avail_actions[k * na..(k + 1) * na]);
        }
    }

    /// Writes the current personal state of every agent of every env.
    pub(crate) fn current_personal(&self, out: &mut [f32]) {
        let rules = &self.layout.rules;
        let n = rules.num_allies;
        for (e, env) in self.envs.iter().enumerate() {
            for a in 0..n {
                let k = (e * n + a) * OWN_FEATURES;
                write_own_features(rules, &env.battle.state, a, &mut out[k..k + OWN_FEATURES]);
            }
        }
    }

    /// Resets every env and writes the first states.
    pub(crate) fn reset(&mut self, out: &mut StepOutput) {
        for e in 0..self.envs.len() {
            self.reset_env(e);
            self.write_current(e, out);
            out.clear_step(e);
        }
        out.next_personal.copy_from_slice(&out.personal);
    }

    /// Steps every env with `actions` (env-major, already validated), auto-resetting
    /// finished episodes.
    pub(crate) fn step(&mut self, actions: &[u8], out: &mut StepOutput) {
        let n = self.layout.rules.num_allies;
        for e in 0..self.envs.len() {
            let env = &mut self.envs[e];
            let step = env.battle.step(
                &self.layout.rules,
                self.layout.reward,
                &actions[e * n..(e + 1) * n],
                &mut env.rng,
            );
            env.ret += step.reward;
            out.reward[e] = step.reward;
            out.terminated[e] = step.terminated;
            out.truncated[e] = step.truncated;
            out.success[e] = step.won;
            out.collision[e] = false;
            self.record_transition(e, out);
            if step.terminated || step.truncated {
                self.reset_env(e);
            }
            self.write_current(e, out);
        }
    }

    /// Writes env `e`'s `s'` and, where the episode ended, its last states and statistics.
    fn record_transition(&self, e: usize, out: &mut StepOutput) {
        let rules = &self.layout.rules;
        let env = &self.envs[e];
        let s = &env.battle.state;
        let n = rules.num_allies;
        for a in 0..n {
            let k = (e * n + a) * OWN_FEATURES;
            write_own_features(rules, s, a, &mut out.next_personal[k..k + OWN_FEATURES]);
        }
        if !out.done(e) {
            return;
        }
        let (od, gd) = (obs_dim(rules), state_dim(rules));
        for a in 0..n {
            let k = e * n + a;
            write_ally_obs(rules, s, a, &mut out.terminal_obs[k * od..(k + 1) * od]);
        }
        write_world_state(
            rules,
            s,
            &mut out.terminal_global_state[e * gd..(e + 1) * gd],
        );
        out.episode_return[e] = env.ret;
        out.episode_length[e] = s.step;
        out.episode_collisions[e] = 0;
    }

    /// The rules (for replays that drive single battles).
    pub fn rules(&self) -> &SmaxRules {
        &self.layout.rules
    }
}

#[cfg(test)]
mod tests {
    use crate::env::{Snapshot, StepOutput, VecEnv, make_vec_env};
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// Steps `env` with random *available* actions; calls `check` after every step.
    fn play(env: &mut VecEnv, steps: usize, mut check: impl FnMut(&VecEnv, &StepOutput)) {
        let spec = env.spec().clone();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let mut actions = vec![0u8; env.num_envs() * spec.num_agents];
        for _ in 0..steps {
            for (k, a) in actions.iter_mut().enumerate() {
                let (e, agent) = (k / spec.num_agents, k % spec.num_agents);
                let avail: Vec<u8> = (0..spec.num_actions as u8)
                    .filter(|&x| out.avail_actions_of(e, agent)[x as usize] == 1)
                    .collect();
                *a = avail[rng.random_range(0..avail.len())];
            }
            env.step(&actions, &mut out).unwrap();
            check(env, &out);
        }
    }

    fn trace(name: &str, seed: u64) -> Vec<f32> {
        let mut env = make_vec_env(name, 4, seed).unwrap();
        let mut trace = Vec::new();
        play(&mut env, 150, |_, out| {
            trace.extend_from_slice(&out.global_state);
            trace.extend_from_slice(&out.reward);
        });
        trace
    }

    #[test]
    fn same_seed_same_battles_other_seed_other_battles() {
        for name in ["smax-5m_vs_6m", "smax-3s_vs_4z"] {
            assert_eq!(trace(name, 3), trace(name, 3), "{name}");
            assert_ne!(trace(name, 3), trace(name, 4), "{name}");
        }
    }

    #[test]
    fn step_output_masks_personal_states_and_episode_ends_follow_the_battle() {
        let mut env = make_vec_env("smax-5m_vs_6m", 6, 1).unwrap();
        let spec = env.spec().clone();
        let (mut ended, mut won) = (0, 0);
        play(&mut env, 400, |env, out| {
            for e in 0..out.num_envs {
                let Snapshot::Smax(snap) = env.snapshot(e) else {
                    panic!("not smax")
                };
                let s = &snap.state;
                for a in 0..spec.num_agents {
                    let mask = out.avail_actions_of(e, a);
                    assert_eq!(mask[4], 1);
                    if !s.alive[a] {
                        assert_eq!(mask.iter().map(|&m| u32::from(m)).sum::<u32>(), 1);
                    }
                    for k in 0..6 {
                        let d = super::super::world::distance(s.pos[a], s.pos[5 + k]);
                        let shootable = s.alive[a] && s.alive[5 + k] && d < 5.0;
                        assert_eq!(mask[5 + k] == 1, shootable);
                    }
                    let range = spec.personal_range(a);
                    assert_eq!(out.personal_of(e, a), &out.obs_of(e, a)[range]);
                }
                if out.done(e) {
                    ended += 1;
                    won += usize::from(out.success[e]);
                    assert!(out.terminated[e] != out.truncated[e]);
                    assert!(!out.success[e] || out.terminated[e]);
                    assert!(out.episode_length[e] as usize <= spec.episode_limit);
                    // A fresh battle: step 0, everyone at full health.
                    assert_eq!(s.step, 0);
                    assert!(s.alive[..11].iter().all(|&x| x));
                }
            }
        });
        assert!(ended >= 20, "{ended} episodes ended");
        // Random play against the heuristic rarely wins 5m_vs_6m; the flag must still agree
        // with the outcome, which the asserts above check.
        assert!(won <= ended);
    }

    #[test]
    fn a_battle_starts_from_a_given_state_and_other_families_refuse() {
        use super::super::world::tests::lined_up;
        let mut env = make_vec_env("smax-5m_vs_6m", 2, 0).unwrap();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        let (_, mut state) = lined_up();
        state.pos[5] = [14.0, 4.0]; // enemy 0 in range of ally 0
        env.start_smax_battle(1, state.clone(), &mut out).unwrap();
        let Snapshot::Smax(snap) = env.snapshot(1) else {
            panic!("not smax")
        };
        assert_eq!(snap.state, state);
        // Ally 0's own features and its mask come from the given state.
        assert_eq!(&out.personal_of(1, 0)[..3], &[1.0, 10.0 / 32.0, 4.0 / 32.0]);
        assert_eq!(out.avail_actions_of(1, 0)[5], 1);
        assert!(env.start_smax_battle(2, state.clone(), &mut out).is_err());
        let mut grid = make_vec_env("lava-2", 1, 0).unwrap();
        let mut grid_out = grid.new_output();
        let e = grid.start_smax_battle(0, state, &mut grid_out).unwrap_err();
        assert!(e.to_string().contains("not SMAX"), "{e}");
    }

    #[test]
    fn gridworlds_and_coopnav_have_every_action_available() {
        for name in ["lava-4", "coopnav-wall", "door-easy:agent0"] {
            let mut env = make_vec_env(name, 3, 0).unwrap();
            let mut out = env.new_output();
            env.reset(&mut out).unwrap();
            env.step(&vec![1; 3 * env.spec().num_agents], &mut out)
                .unwrap();
            assert_eq!(out.avail_actions.len(), 3 * env.spec().num_agents * 5);
            assert!(out.avail_actions.iter().all(|&m| m == 1), "{name}");
        }
    }
}
