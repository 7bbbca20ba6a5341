//! Collecting on-policy rollouts: a [`RolloutWorker`] steps a [`VecEnv`] with a [`PolicySet`]
//! and records every transition into a [`Rollout`], the time-major buffer the learner trains on
//! (and the transport ships, section by section).
//!
//! Layouts are time-major: row `t * E + e` for per-env values, `(t * E + e) * N + agent` for
//! per-agent values, with `E` envs and `N` agents. Nothing allocates per step once the buffers
//! have their size.

use crate::config::EnvConfig;
use crate::env::{EnvError, ScenarioSpec, StepOutput, VecEnv, make_vec_env_with};
use crate::policy::{ActionSelection, PolicySet};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// `steps × num_envs` transitions of one scenario.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rollout {
    /// Steps per env (T).
    pub steps: usize,
    /// Envs (E).
    pub num_envs: usize,
    /// Agents (N).
    pub num_agents: usize,
    /// Global state length (G).
    pub global_dim: usize,
    /// Observation length (O).
    pub obs_dim: usize,
    /// Personal state length (P).
    pub personal_dim: usize,
    /// Actions per agent (A).
    pub num_actions: usize,
    /// Global state before each step, `T·E·G`.
    pub global_state: Vec<f32>,
    /// Each agent's observation before each step, `T·E·N·O`.
    pub obs: Vec<f32>,
    /// Actions available to each agent before each step (1 = available), `T·E·N·A`: the mask
    /// the actions were sampled under and PPO's log-probabilities use.
    pub avail_actions: Vec<u8>,
    /// Actions, `T·E·N`.
    pub actions: Vec<u8>,
    /// Behaviour log-probabilities of the actions, `T·E·N`.
    pub log_probs: Vec<f32>,
    /// Team reward of each step, `T·E`.
    pub rewards: Vec<f32>,
    /// The episode terminated at this step, `T·E`.
    pub terminated: Vec<bool>,
    /// The episode was truncated (step limit) at this step, `T·E`.
    pub truncated: Vec<bool>,
    /// Personal state `s_i` before each step, `T·E·N·P`.
    pub personal: Vec<f32>,
    /// Personal state `s_i'` after each step (before auto-reset), `T·E·N·P`.
    pub next_personal: Vec<f32>,
    /// Each agent's observation `o_i'` after each step (before auto-reset: where an episode
    /// ended, the observation it reached), `T·E·N·O` — the next state of joint-view
    /// discriminators.
    pub next_obs: Vec<f32>,
    /// Global state reached where an episode ended (`T·E·G`; meaningful only at those rows) —
    /// bootstraps truncated episodes.
    pub terminal_global_state: Vec<f32>,
    /// Global state after the last step, `E·G` (the critic's bootstrap input).
    pub bootstrap_global_state: Vec<f32>,
    /// Episodes that ended inside this rollout.
    pub episodes: EpisodeStats,
}

/// Outcomes of the episodes that ended inside a rollout.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeStats {
    /// Episodes ended.
    pub count: u64,
    /// Sum of their team returns.
    pub return_sum: f64,
    /// How many succeeded.
    pub successes: u64,
    /// Sum of their collision-step counts.
    pub collision_steps: u64,
    /// Sum of their lengths.
    pub length_sum: u64,
}

impl EpisodeStats {
    /// Adds the episode env `e` of `out` just ended (its return, success, collisions, length).
    pub fn add_ended(&mut self, out: &StepOutput, e: usize) {
        self.count += 1;
        self.return_sum += f64::from(out.episode_return[e]);
        self.successes += u64::from(out.success[e]);
        self.collision_steps += u64::from(out.episode_collisions[e]);
        self.length_sum += u64::from(out.episode_length[e]);
    }

    /// Adds another rollout's episodes.
    pub fn merge(&mut self, other: &EpisodeStats) {
        self.count += other.count;
        self.return_sum += other.return_sum;
        self.successes += other.successes;
        self.collision_steps += other.collision_steps;
        self.length_sum += other.length_sum;
    }

    /// Mean return, `NaN` without episodes.
    pub fn mean_return(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            self.return_sum / self.count as f64
        }
    }

    /// Success rate, `NaN` without episodes.
    pub fn success_rate(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            self.successes as f64 / self.count as f64
        }
    }

    /// Mean collision steps per episode, `NaN` without episodes.
    pub fn collisions_per_episode(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            self.collision_steps as f64 / self.count as f64
        }
    }
}

impl Rollout {
    /// Empty buffers shaped for `steps` steps of `num_envs` envs of `spec`.
    pub fn new(spec: &ScenarioSpec, num_envs: usize, steps: usize) -> Self {
        let mut r = Rollout::default();
        r.resize(spec, num_envs, steps);
        r
    }

    /// Reshapes the buffers (reusing their allocations where they are large enough).
    pub fn resize(&mut self, spec: &ScenarioSpec, num_envs: usize, steps: usize) {
        let (n, g, o, p, a) = (
            spec.num_agents,
            spec.global_state_dim,
            spec.obs_dim,
            spec.personal_dim,
            spec.num_actions,
        );
        let rows = steps * num_envs;
        self.steps = steps;
        self.num_envs = num_envs;
        self.num_agents = n;
        self.global_dim = g;
        self.obs_dim = o;
        self.personal_dim = p;
        self.num_actions = a;
        self.global_state.resize(rows * g, 0.0);
        self.obs.resize(rows * n * o, 0.0);
        self.avail_actions.resize(rows * n * a, 1);
        self.actions.resize(rows * n, 0);
        self.log_probs.resize(rows * n, 0.0);
        self.rewards.resize(rows, 0.0);
        self.terminated.resize(rows, false);
        self.truncated.resize(rows, false);
        self.personal.resize(rows * n * p, 0.0);
        self.next_personal.resize(rows * n * p, 0.0);
        self.next_obs.resize(rows * n * o, 0.0);
        self.terminal_global_state.resize(rows * g, 0.0);
        self.bootstrap_global_state.resize(num_envs * g, 0.0);
        self.episodes = EpisodeStats::default();
    }

    /// Rows (`T·E`).
    pub fn rows(&self) -> usize {
        self.steps * self.num_envs
    }

    /// Whether row `i`'s episode ended (terminated or truncated).
    pub fn done(&self, i: usize) -> bool {
        self.terminated[i] || self.truncated[i]
    }
}

/// The action-sampling stream of a worker (or an evaluation) seeded with `seed`: a different
/// stream from the envs' own seeds.
pub fn action_rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5eed_0fac_7105)
}

/// A batch of envs with its current state, stepping with whatever policy it is handed.
#[derive(Debug)]
pub struct RolloutWorker {
    env: VecEnv,
    out: StepOutput,
    rng: Xoshiro256PlusPlus,
    actions: Vec<u8>,
    log_probs: Vec<f32>,
}

impl RolloutWorker {
    /// `num_envs` envs of `scenario` with the default settings; envs and action sampling are
    /// seeded from `seed`.
    pub fn new(scenario: &str, num_envs: usize, seed: u64) -> Result<Self, EnvError> {
        Self::with_env(scenario, &EnvConfig::default(), num_envs, seed)
    }

    /// `num_envs` envs of `scenario` with the settings `env` (a run's `[env]`); envs and action
    /// sampling are seeded from `seed`.
    pub fn with_env(
        scenario: &str,
        env: &EnvConfig,
        num_envs: usize,
        seed: u64,
    ) -> Result<Self, EnvError> {
        let mut env = make_vec_env_with(scenario, env, num_envs, seed)?;
        let mut out = env.new_output();
        env.reset(&mut out)?;
        let n = env.spec().num_agents;
        Ok(RolloutWorker {
            env,
            out,
            rng: action_rng(seed),
            actions: vec![0; num_envs * n],
            log_probs: vec![0.0; num_envs * n],
        })
    }

    /// The scenario's dimensions.
    pub fn spec(&self) -> &ScenarioSpec {
        self.env.spec()
    }

    /// Envs in the batch.
    pub fn num_envs(&self) -> usize {
        self.env.num_envs()
    }

    /// Steps every env `rollout.steps` times (the rollout must be shaped for this worker) and
    /// records the transitions. Episodes continue across calls.
    pub fn collect(
        &mut self,
        policies: &mut PolicySet,
        selection: ActionSelection,
        rollout: &mut Rollout,
    ) -> Result<(), EnvError> {
        let spec = self.env.spec();
        let (e_count, n) = (self.env.num_envs(), spec.num_agents);
        let (g, o, p, a) = (
            spec.global_state_dim,
            spec.obs_dim,
            spec.personal_dim,
            spec.num_actions,
        );
        assert!(
            rollout.num_envs == e_count
                && rollout.num_agents == n
                && rollout.global_dim == g
                && rollout.num_actions == a,
            "rollout shaped for another worker"
        );
        rollout.episodes = EpisodeStats::default();
        for t in 0..rollout.steps {
            let row = t * e_count;
            let out = &self.out;
            rollout.global_state[row * g..(row + e_count) * g].copy_from_slice(&out.global_state);
            rollout.obs[row * n * o..(row + e_count) * n * o].copy_from_slice(&out.obs);
            rollout.personal[row * n * p..(row + e_count) * n * p].copy_from_slice(&out.personal);
            rollout.avail_actions[row * n * a..(row + e_count) * n * a]
                .copy_from_slice(&out.avail_actions);
            policies.act(
                out.into(),
                selection,
                &mut self.rng,
                &mut self.actions,
                &mut self.log_probs,
            );
            self.env.step(&self.actions, &mut self.out)?;
            let out = &self.out;
            rollout.actions[row * n..(row + e_count) * n].copy_from_slice(&self.actions);
            rollout.log_probs[row * n..(row + e_count) * n].copy_from_slice(&self.log_probs);
            rollout.rewards[row..row + e_count].copy_from_slice(&out.reward);
            rollout.terminated[row..row + e_count].copy_from_slice(&out.terminated);
            rollout.truncated[row..row + e_count].copy_from_slice(&out.truncated);
            rollout.next_personal[row * n * p..(row + e_count) * n * p]
                .copy_from_slice(&out.next_personal);
            rollout.next_obs[row * n * o..(row + e_count) * n * o].copy_from_slice(&out.obs);
            for e in 0..e_count {
                if out.done(e) {
                    rollout.next_obs[(row + e) * n * o..(row + e + 1) * n * o]
                        .copy_from_slice(&out.terminal_obs[e * n * o..(e + 1) * n * o]);
                    rollout.terminal_global_state[(row + e) * g..(row + e + 1) * g]
                        .copy_from_slice(&out.terminal_global_state[e * g..(e + 1) * g]);
                    rollout.episodes.add_ended(out, e);
                }
            }
        }
        rollout
            .bootstrap_global_state
            .copy_from_slice(&self.out.global_state);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_nn::{Activation, Mlp, MlpSpec};

    fn uniform_policies(spec: &ScenarioSpec) -> PolicySet {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let mlp = MlpSpec {
            input: spec.obs_dim,
            hidden: vec![8],
            output: spec.num_actions,
            activation: Activation::Tanh,
        };
        PolicySet::new(
            (0..spec.num_agents)
                .map(|_| Mlp::new(mlp.clone(), 1.0, 0.01, &mut rng))
                .collect(),
        )
    }

    #[test]
    fn rollout_rows_chain_states_and_record_episode_ends() {
        let mut worker = RolloutWorker::new("lava-2", 3, 11).unwrap();
        let spec = worker.spec().clone();
        let mut policies = uniform_policies(&spec);
        let mut rollout = Rollout::new(&spec, 3, 150);
        worker
            .collect(&mut policies, ActionSelection::Sample, &mut rollout)
            .unwrap();
        let (e_count, n, p) = (3, spec.num_agents, spec.personal_dim);
        let mut ended = 0;
        for t in 0..rollout.steps - 1 {
            for e in 0..e_count {
                let i = t * e_count + e;
                let next = (t + 1) * e_count + e;
                let s_next = &rollout.next_personal[i * n * p..(i + 1) * n * p];
                let s_then = &rollout.personal[next * n * p..(next + 1) * n * p];
                let o = spec.obs_dim;
                let o_next = &rollout.next_obs[i * n * o..(i + 1) * n * o];
                let o_then = &rollout.obs[next * n * o..(next + 1) * n * o];
                if rollout.done(i) {
                    ended += 1;
                } else {
                    assert_eq!(
                        s_next, s_then,
                        "row {i}: s' of a step is the s of the next one"
                    );
                    assert_eq!(
                        o_next, o_then,
                        "row {i}: o' of a step is the o of the next one"
                    );
                }
            }
        }
        // At every row, ended episodes included, each agent's o' holds its s' where the
        // scenario declares the personal state (the observation reached, not the reset one).
        let o = spec.obs_dim;
        for k in 0..rollout.rows() * n {
            let range = spec.personal_range(k % n);
            assert_eq!(
                &rollout.next_obs[k * o..(k + 1) * o][range],
                &rollout.next_personal[k * p..(k + 1) * p],
                "agent row {k}"
            );
        }
        // 150 steps with a 100-step limit: every env ended at least one episode.
        assert!(ended >= e_count, "ended = {ended}");
        assert_eq!(
            rollout.episodes.count as usize,
            (0..rollout.rows()).filter(|&i| rollout.done(i)).count()
        );
        assert!(
            rollout
                .actions
                .iter()
                .all(|&a| usize::from(a) < spec.num_actions)
        );
        assert!(rollout.log_probs.iter().all(|&l| l.is_finite() && l <= 0.0));
    }

    #[test]
    fn same_seed_same_rollout() {
        let run = |seed| {
            let mut worker = RolloutWorker::new("door-hard", 2, seed).unwrap();
            let spec = worker.spec().clone();
            let mut policies = uniform_policies(&spec);
            let mut rollout = Rollout::new(&spec, 2, 64);
            worker
                .collect(&mut policies, ActionSelection::Sample, &mut rollout)
                .unwrap();
            rollout
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5).actions, run(6).actions);
    }

    /// In a combat scenario, where attacks on enemies out of range and every move of a dead
    /// unit are unavailable, the rollout records the masks and every sampled action is
    /// available under its row's mask.
    #[test]
    fn sampled_actions_are_available_under_the_recorded_masks() {
        let mut worker = RolloutWorker::new("smax-3s_vs_4z", 4, 2).unwrap();
        let spec = worker.spec().clone();
        let mut policies = uniform_policies(&spec);
        let mut rollout = Rollout::new(&spec, 4, 120);
        worker
            .collect(&mut policies, ActionSelection::Sample, &mut rollout)
            .unwrap();
        let k = spec.num_actions;
        assert_eq!(rollout.avail_actions.len(), rollout.actions.len() * k);
        let masked = rollout.avail_actions.iter().filter(|&&a| a == 0).count();
        assert!(masked > 0, "the battles had unavailable actions");
        for (i, &a) in rollout.actions.iter().enumerate() {
            assert_eq!(
                rollout.avail_actions[i * k + usize::from(a)],
                1,
                "row {i}: action {a} was not available"
            );
        }
    }

    /// Every scenario (joint ones and every personalized MDP) stays inside the value bounds it declares — rewards, observations before and after a step,
    /// personal and global states, episode lengths — over 16 envs × 1,200 steps of uniform
    /// random play (several episodes each, ended ones included).
    #[test]
    fn rollouts_stay_inside_the_declared_value_bounds() {
        for name in crate::env::registry::scenario_names() {
            let mut worker = RolloutWorker::new(&name, 16, 5).unwrap();
            let spec = worker.spec().clone();
            let b = spec.value_bounds;
            let mut policies = uniform_policies(&spec);
            let mut r = Rollout::new(&spec, 16, 300);
            for _ in 0..4 {
                worker
                    .collect(&mut policies, ActionSelection::Sample, &mut r)
                    .unwrap();
                for (i, &x) in r.rewards.iter().enumerate() {
                    assert!(
                        (b.reward_min..=b.reward_max).contains(&x),
                        "{name}: reward {x} at row {i} outside {b:?}"
                    );
                }
                for (what, values, bound) in [
                    ("obs", &r.obs, b.obs_abs),
                    ("next_obs", &r.next_obs, b.obs_abs),
                    ("personal", &r.personal, b.obs_abs),
                    ("next_personal", &r.next_personal, b.obs_abs),
                    ("global_state", &r.global_state, b.state_abs),
                    (
                        "bootstrap_global_state",
                        &r.bootstrap_global_state,
                        b.state_abs,
                    ),
                ] {
                    let worst = values.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                    assert!(worst <= bound, "{name}: {what} reaches {worst} > {bound}");
                }
                let e = &r.episodes;
                assert!(
                    e.length_sum <= e.count * u64::from(b.max_episode_length),
                    "{name}: {e:?} with episodes of at most {}",
                    b.max_episode_length
                );
            }
        }
    }
}
