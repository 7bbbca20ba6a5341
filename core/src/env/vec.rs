//! The batched environment API: [`VecEnv`] steps many envs of one scenario at once into a
//! caller-owned [`StepOutput`], resetting finished episodes automatically.
//!
//! Layouts are env-major: actions `[env][agent]`, observations `[env][agent][obs_dim]`,
//! personal states `[env][agent][personal_dim]`, global states `[env][global_dim]`.
//! The scenario family is chosen once (enum dispatch); a step allocates nothing.

use super::coopnav::{CoopNavBatch, CoopNavSnapshot};
use super::grid::{GridBatch, GridSnapshot};
use super::output::StepOutput;
use super::smax::{SmaxBatch, SmaxSnapshot, SmaxState};
use super::spec::{EnvError, ScenarioSpec};

/// The envs of a batch, by scenario family.
// A batch is built once per actor, so the size difference between the variants costs nothing;
// boxing would only add an indirection to every step.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
enum Batch {
    Grid(GridBatch),
    CoopNav(CoopNavBatch),
    Smax(SmaxBatch),
}

/// State of one env, for rendering and tests.
// Taken once per rendered frame; an SMAX battle's fixed-size arrays make that variant the
// largest, which costs nothing there.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Snapshot {
    /// A gridworld env.
    Grid(GridSnapshot),
    /// A coopnav env.
    CoopNav(CoopNavSnapshot),
    /// An SMAX battle.
    Smax(SmaxSnapshot),
}

/// A batch of `num_envs` envs of one scenario, seeded and reproducible: the same seed and the
/// same actions give the same trajectories.
#[derive(Debug, Clone)]
pub struct VecEnv {
    spec: ScenarioSpec,
    batch: Batch,
    num_envs: usize,
}

impl VecEnv {
    /// Wraps a gridworld batch.
    pub(crate) fn from_grid(spec: ScenarioSpec, batch: GridBatch) -> Self {
        let num_envs = batch.num_envs();
        VecEnv {
            spec,
            batch: Batch::Grid(batch),
            num_envs,
        }
    }

    /// Wraps a coopnav batch.
    pub(crate) fn from_coopnav(spec: ScenarioSpec, batch: CoopNavBatch) -> Self {
        let num_envs = batch.num_envs();
        VecEnv {
            spec,
            batch: Batch::CoopNav(batch),
            num_envs,
        }
    }

    /// Wraps an SMAX batch.
    pub(crate) fn from_smax(spec: ScenarioSpec, batch: SmaxBatch) -> Self {
        let num_envs = batch.num_envs();
        VecEnv {
            spec,
            batch: Batch::Smax(batch),
            num_envs,
        }
    }

    /// The scenario's dimensions.
    pub fn spec(&self) -> &ScenarioSpec {
        &self.spec
    }

    /// Envs in the batch.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Buffers sized for this batch.
    pub fn new_output(&self) -> StepOutput {
        StepOutput::new(&self.spec, self.num_envs)
    }

    /// Starts a new episode in every env and writes the first states into `out`
    /// (`next_personal` = `personal`, per-step flags cleared).
    pub fn reset(&mut self, out: &mut StepOutput) -> Result<(), EnvError> {
        out.check(&self.spec, self.num_envs)?;
        match &mut self.batch {
            Batch::Grid(b) => b.reset(out),
            Batch::CoopNav(b) => b.reset(out),
            Batch::Smax(b) => b.reset(out),
        }
        Ok(())
    }

    /// Steps every env with `actions` (`num_envs × num_agents`, env-major) and writes the
    /// results into `out`; finished episodes are reset automatically (see [`StepOutput`]).
    /// Rejects a wrong action count or an action id ≥ `num_actions` before touching any env.
    pub fn step(&mut self, actions: &[u8], out: &mut StepOutput) -> Result<(), EnvError> {
        self.check_actions(actions)?;
        out.check(&self.spec, self.num_envs)?;
        match &mut self.batch {
            Batch::Grid(b) => b.step(actions, out),
            Batch::CoopNav(b) => b.step(actions, out),
            Batch::Smax(b) => b.step(actions, out),
        }
        Ok(())
    }

    /// Validates the action slice: one max-reduction (vectorised) on the happy path, a search
    /// for the offending entry only when there is one.
    fn check_actions(&self, actions: &[u8]) -> Result<(), EnvError> {
        let n = self.spec.num_agents;
        let expected = self.num_envs * n;
        if actions.len() != expected {
            return Err(EnvError::ActionCount {
                expected,
                got: actions.len(),
            });
        }
        let max = actions.iter().fold(0u8, |m, &a| m.max(a));
        if (max as usize) < self.spec.num_actions {
            return Ok(());
        }
        let k = actions
            .iter()
            .position(|&a| a as usize >= self.spec.num_actions)
            .unwrap_or(0);
        Err(EnvError::ActionOutOfRange {
            env: k / n,
            agent: k % n,
            action: actions[k],
            num_actions: self.spec.num_actions,
        })
    }

    /// Writes the current personal state `s_i` of every agent of every env into `out`
    /// (`num_envs × num_agents × personal_dim`), the same values as `StepOutput::personal`.
    pub fn current_personal(&self, out: &mut [f32]) -> Result<(), EnvError> {
        let expected = self.num_envs * self.spec.num_agents * self.spec.personal_dim;
        if out.len() != expected {
            return Err(EnvError::OutputSize {
                buffer: "personal",
                expected,
                got: out.len(),
            });
        }
        match &self.batch {
            Batch::Grid(b) => b.current_personal(out),
            Batch::CoopNav(b) => b.current_personal(out),
            Batch::Smax(b) => b.current_personal(out),
        }
        Ok(())
    }

    /// State of env `env` (positions, door, step counter, ...), for rendering and tests.
    pub fn snapshot(&self, env: usize) -> Snapshot {
        match &self.batch {
            Batch::Grid(b) => Snapshot::Grid(b.snapshot(env)),
            Batch::CoopNav(b) => Snapshot::CoopNav(b.snapshot(env)),
            Batch::Smax(b) => Snapshot::Smax(b.snapshot(env)),
        }
    }

    /// Starts a new episode in env `env` from the personal states `personal` (`num_agents ×
    /// personal_dim`): in a coopnav batch they must be a start state of the scenario within
    /// `tolerance` per value (every agent at rest inside its start region, the landmark values
    /// consistent with its position) and the episode then runs from exactly these values; a
    /// gridworld's only start state is its fixed start, which `personal` must equal. Refreshes
    /// that env's current-state buffers in `out`. Replays of recorded episodes use it.
    pub fn start_episode_at(
        &mut self,
        env: usize,
        personal: &[f32],
        tolerance: f32,
        out: &mut StepOutput,
    ) -> Result<(), EnvError> {
        out.check(&self.spec, self.num_envs)?;
        let refuse = |reason: String| EnvError::NotAStartState {
            scenario: self.spec.name.clone(),
            values: personal.to_vec(),
            reason,
        };
        if env >= self.num_envs {
            return Err(refuse(format!("the batch has {} envs", self.num_envs)));
        }
        match &mut self.batch {
            Batch::CoopNav(b) => b.start_at(env, personal, tolerance, out).map_err(refuse),
            Batch::Smax(_) => Err(refuse(
                "an SMAX battle starts from unit positions: use start_smax_battle".to_owned(),
            )),
            Batch::Grid(b) => {
                let layout = b.layout();
                let start: Vec<f32> = layout
                    .starts
                    .iter()
                    .flat_map(|&c| layout.to_personal(c))
                    .collect();
                let at_start = start.len() == personal.len()
                    && start
                        .iter()
                        .zip(personal)
                        .all(|(x, y)| (x - y).abs() <= tolerance);
                if !at_start {
                    return Err(refuse(format!("the fixed start is {start:?}")));
                }
                b.reset_env(env);
                b.refresh(env, out);
                out.clear_step(env);
                Ok(())
            }
        }
    }

    /// Starts a new episode in SMAX env `env` from `state` (e.g. a reset state recorded from
    /// SMAX) and refreshes that env's current-state buffers in `out`.
    pub fn start_smax_battle(
        &mut self,
        env: usize,
        state: SmaxState,
        out: &mut StepOutput,
    ) -> Result<(), EnvError> {
        self.check_placement(env, out)?;
        let invalid = |reason: String| EnvError::InvalidPlacement { env, reason };
        match &mut self.batch {
            Batch::Smax(b) => {
                b.start_at(env, state, out);
                Ok(())
            }
            _ => Err(invalid(format!(
                "scenario `{}` is not SMAX",
                self.spec.name
            ))),
        }
    }

    /// That `out` fits this batch and `env` is one of its envs, before a placement.
    fn check_placement(&self, env: usize, out: &StepOutput) -> Result<(), EnvError> {
        out.check(&self.spec, self.num_envs)?;
        if env >= self.num_envs {
            return Err(EnvError::InvalidPlacement {
                env,
                reason: format!("the batch has {} envs", self.num_envs),
            });
        }
        Ok(())
    }

    /// The gridworld map, if this is a gridworld.
    pub fn grid_layout(&self) -> Option<&super::grid::GridLayout> {
        match &self.batch {
            Batch::Grid(b) => Some(b.layout()),
            Batch::CoopNav(_) | Batch::Smax(_) => None,
        }
    }

    /// Puts the agents of gridworld env `env` on `positions` (keeping its step counter) and
    /// refreshes that env's current-state buffers in `out`. For tests and scripted set-ups.
    pub fn place_grid_agents(
        &mut self,
        env: usize,
        positions: &[(usize, usize)],
        out: &mut StepOutput,
    ) -> Result<(), EnvError> {
        self.check_placement(env, out)?;
        let invalid = |reason: String| EnvError::InvalidPlacement { env, reason };
        match &mut self.batch {
            Batch::Grid(b) => {
                b.place_agents(env, positions).map_err(invalid)?;
                b.refresh(env, out);
                Ok(())
            }
            Batch::CoopNav(_) | Batch::Smax(_) => Err(invalid(format!(
                "scenario `{}` is not a gridworld",
                self.spec.name
            ))),
        }
    }
}

/// How many episodes each of `num_envs` envs plays so that together they play `episodes`: an
/// even split, the first `episodes % num_envs` envs one more. Fixed in advance, so long
/// (failing) episodes are not under-counted, as counting the first `episodes` completions would.
pub fn episode_quotas(episodes: usize, num_envs: usize) -> Vec<usize> {
    let num_envs = num_envs.max(1);
    (0..num_envs)
        .map(|e| episodes / num_envs + usize::from(e < episodes % num_envs))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::make_vec_env;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn an_episode_starts_at_a_given_start_state_or_is_refused() {
        // coopnav PerMDP: a start −0.15 / −0.1 off the fixed one, at rest, clear of the wall.
        use crate::env::coopnav::{AGENT_STARTS, personal_state};
        let mut env = make_vec_env("coopnav-wall:agent1", 2, 0).unwrap();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        let p = [AGENT_STARTS[1][0] - 0.15, AGENT_STARTS[1][1] - 0.1];
        let start = personal_state(p, [0.0, 0.0]);
        env.step(&[1, 1], &mut out).unwrap();
        env.start_episode_at(1, &start, 1e-5, &mut out).unwrap();
        assert_eq!(out.personal_of(1, 0), &start[..]);
        env.step(&[2, 2], &mut out).unwrap();
        // One step from rest with −x: v = (−0.5, 0), p moves by −0.05; env 1's step counter
        // restarted (the episode now ends 25 steps after the restart, not after env 0's).
        let next = out.next_personal_of(1, 0);
        assert!((next[0] + 0.5).abs() < 1e-6 && (next[2] - (start[2] - 0.05)).abs() < 1e-6);
        let Snapshot::CoopNav(s) = env.snapshot(1) else {
            panic!("not coopnav")
        };
        assert_eq!(s.t, 1);
        // Moving, or outside the start box: refused, naming why.
        let mut moving = start;
        moving[0] = 0.3;
        let e = env
            .start_episode_at(1, &moving, 1e-5, &mut out)
            .unwrap_err();
        assert!(matches!(e, EnvError::NotAStartState { .. }), "{e}");
        assert!(e.to_string().contains("not at rest"), "{e}");
        // Gridworld: only the fixed start.
        let mut grid = make_vec_env("lava-2:agent0", 1, 0).unwrap();
        let mut out = grid.new_output();
        grid.reset(&mut out).unwrap();
        grid.step(&[1], &mut out).unwrap();
        grid.start_episode_at(0, &[0.0, 0.0], 0.0, &mut out)
            .unwrap();
        assert_eq!(out.personal_of(0, 0), &[0.0, 0.0]);
        let e = grid
            .start_episode_at(0, &[0.0, 1.0 / 9.0], 1e-4, &mut out)
            .unwrap_err();
        assert!(e.to_string().contains("not a start state"), "{e}");
    }

    /// Runs `steps` random joint actions; returns every output buffer concatenated.
    fn trajectory(name: &str, seed: u64, steps: usize) -> Vec<f32> {
        let mut env = make_vec_env(name, 8, seed).unwrap();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(99);
        let mut actions = vec![0u8; 8 * env.spec().num_agents];
        let mut trace = Vec::new();
        for _ in 0..steps {
            for a in &mut actions {
                *a = rng.random_range(0..5);
            }
            env.step(&actions, &mut out).unwrap();
            trace.extend_from_slice(&out.global_state);
            trace.extend_from_slice(&out.next_personal);
            trace.extend_from_slice(&out.reward);
            trace.extend(out.collision.iter().map(|&c| f32::from(u8::from(c))));
            trace.extend(out.terminated.iter().map(|&c| f32::from(u8::from(c))));
        }
        trace
    }

    #[test]
    fn same_seed_gives_the_same_trajectories() {
        for name in ["lava-4", "door-hard", "coopnav-wall", "lava-3:agent1"] {
            let a = trajectory(name, 5, 300);
            assert_eq!(a, trajectory(name, 5, 300), "{name}");
        }
        // Gridworlds with several agents draw move orders: another seed changes them.
        assert_ne!(trajectory("lava-4", 5, 300), trajectory("lava-4", 6, 300));
    }

    #[test]
    fn auto_reset_keeps_s_prime_and_writes_the_new_first_state() {
        let mut env = make_vec_env("lava-2:agent0", 2, 0).unwrap();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        assert_eq!(out.next_personal, out.personal);
        // Env 0 steps into lava at (2,2) from (1,2); env 1 just moves.
        env.place_grid_agents(0, &[(1, 2)], &mut out).unwrap();
        let before = out.personal.clone();
        env.step(&[2, 1], &mut out).unwrap();
        let layout = env.grid_layout().unwrap().clone();
        assert!(out.done(0) && !out.done(1));
        assert_eq!(&before[..2], &layout.to_personal((1, 2)));
        assert_eq!(out.next_personal_of(0, 0), &layout.to_personal((2, 2)));
        assert_eq!(out.personal_of(0, 0), &layout.to_personal((0, 0)));
        assert_eq!(&out.global_state[..2], &layout.to_personal((0, 0)));
        assert_eq!(out.obs_of(0, 0), &layout.to_personal((0, 0)));
        assert_eq!(&out.terminal_global_state[..2], &layout.to_personal((2, 2)));
        assert_eq!(out.next_personal_of(1, 0), &layout.to_personal((0, 1)));
        assert_eq!(out.personal_of(1, 0), &layout.to_personal((0, 1)));
    }

    #[test]
    fn personal_states_are_the_declared_projection_of_the_observations() {
        for name in [
            "lava-3",
            "door-hard",
            "coopnav-wall",
            "coopnav-wall:agent1",
            "lava-2:agent1",
        ] {
            let mut env = make_vec_env(name, 3, 2).unwrap();
            let spec = env.spec().clone();
            let mut out = env.new_output();
            env.reset(&mut out).unwrap();
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
            let mut actions = vec![0u8; 3 * spec.num_agents];
            for _ in 0..60 {
                for a in &mut actions {
                    *a = rng.random_range(0..5);
                }
                env.step(&actions, &mut out).unwrap();
                for e in 0..3 {
                    for a in 0..spec.num_agents {
                        let range = spec.personal_range(a);
                        assert_eq!(range.len(), spec.personal_dim);
                        assert_eq!(out.personal_of(e, a), &out.obs_of(e, a)[range], "{name}");
                    }
                }
            }
        }
    }

    #[test]
    fn bad_actions_and_buffers_are_errors_not_panics() {
        let mut env = make_vec_env("lava-4", 3, 0).unwrap();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        let mut actions = vec![4u8; 12];
        actions[7] = 5;
        assert_eq!(
            env.step(&actions, &mut out),
            Err(EnvError::ActionOutOfRange {
                env: 1,
                agent: 3,
                action: 5,
                num_actions: 5
            })
        );
        assert_eq!(
            env.step(&[0; 11], &mut out),
            Err(EnvError::ActionCount {
                expected: 12,
                got: 11
            })
        );
        let mut small = make_vec_env("lava-4", 2, 0).unwrap().new_output();
        assert!(matches!(
            env.step(&[4; 12], &mut small),
            Err(EnvError::OutputSize { .. })
        ));
        small.obs.pop();
        assert!(matches!(
            env.reset(&mut small),
            Err(EnvError::OutputSize { .. })
        ));
        assert!(env.current_personal(&mut [0.0; 3]).is_err());
        // The env was not touched by the rejected calls.
        assert_eq!(out.personal_of(0, 0), &[0.0, 0.0]);
        env.step(&[4; 12], &mut out).unwrap();
    }

    #[test]
    fn terminal_obs_is_the_observation_reached_before_the_reset() {
        for name in ["lava-2", "coopnav-wall"] {
            let mut env = make_vec_env(name, 3, 5).unwrap();
            let spec = env.spec().clone();
            let mut out = env.new_output();
            env.reset(&mut out).unwrap();
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
            let mut actions = vec![0u8; 3 * spec.num_agents];
            let mut ended = 0;
            for _ in 0..120 {
                for a in actions.iter_mut() {
                    *a = rng.random_range(0..5);
                }
                env.step(&actions, &mut out).unwrap();
                for e in 0..3 {
                    if !out.done(e) {
                        continue;
                    }
                    ended += 1;
                    for agent in 0..spec.num_agents {
                        let k = (e * spec.num_agents + agent) * spec.obs_dim;
                        let obs = &out.terminal_obs[k..k + spec.obs_dim];
                        // The personal state is a projection of the observation.
                        let range = spec.personal_range(agent);
                        assert_eq!(&obs[range], out.next_personal_of(e, agent), "{name}");
                        if name == "lava-2" {
                            let g = &out.terminal_global_state[e * 4..(e + 1) * 4];
                            assert_eq!(obs, g);
                        }
                    }
                }
            }
            assert!(ended >= 3, "{name}: {ended} episodes ended");
        }
    }
}
