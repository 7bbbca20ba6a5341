//! MAPPO hyperparameters (paper Appendix; DESIGN §3).

use super::error::Validator;
pub use pegmarl_nn::AdamSettings;
use pegmarl_nn::{Activation, MlpSpec};
use serde::{Deserialize, Serialize};

/// Checks Adam settings of the config section `section` (`ppo`, `discriminator`).
pub(crate) fn validate_adam(adam: &AdamSettings, v: &mut Validator, section: &str) {
    v.in_open(adam.beta1, 0.0, 1.0, &format!("{section}.adam.beta1"));
    v.in_open(adam.beta2, 0.0, 1.0, &format!("{section}.adam.beta2"));
    v.positive(adam.eps, &format!("{section}.adam.eps"));
}

/// Per-agent actor and centralised critic, trained with PPO.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Hidden layer sizes of policy and critic. Default `[64]`.
    pub hidden: Vec<usize>,
    /// Hidden activation. Default `tanh`.
    pub activation: Activation,
    /// Orthogonal-init gain of the policy head (small, so the initial policy is near uniform).
    /// Default `0.01`.
    pub policy_head_gain: f64,
    /// PPO ratio clip ε. Default `0.2`.
    pub clip: f64,
    /// Passes over the buffer per iteration. Default `4`.
    pub epochs: u32,
    /// Minibatches per epoch. Default `4`.
    pub minibatches: u32,
    /// Environment steps per iteration, summed over all actors and envs. Default `4096`.
    pub buffer_steps: u64,
    /// Adam learning rate. Default `1e-4` (the paper's); the gridworld presets use `1e-3`
    /// ([`PpoConfig::preset_lr`]).
    pub lr: f64,
    /// Adam β₁, β₂, ε.
    pub adam: AdamSettings,
    /// Discount γ. Default `0.99`.
    pub gamma: f64,
    /// GAE λ. Default `0.95`.
    pub gae_lambda: f64,
    /// Entropy bonus coefficient. Default `0.01`; the gridworld presets use `0.03`
    /// ([`PpoConfig::preset_entropy_coef`]).
    pub entropy_coef: f64,
    /// Value-loss coefficient. Default `0.5`.
    pub value_coef: f64,
    /// Global gradient-norm clip. Default `0.5`.
    pub max_grad_norm: f64,
    /// Normalise advantages per agent (per minibatch). Default `true`.
    pub normalize_advantages: bool,
    /// How an episode cut by the time limit enters the returns. Default `bootstrap`.
    pub time_limit: TimeLimit,
    /// A minibatch step whose loss is not finite, or whose gradient norm (before clipping) is
    /// not finite or above this, is skipped: parameters and optimiser state stay as they were,
    /// and the skip is counted (`ppo_skipped_steps`) and logged. Healthy runs are far below it
    /// (the mean policy gradient norm of the lava-2 runs in docs/RESULTS.md peaks at 0.31).
    /// Default `1e6`.
    pub skip_grad_norm: f64,
    /// Consecutive iterations in which every step of every agent was skipped before the
    /// learner stops with the reason (the run is being fed data it cannot learn from).
    /// Default `5`.
    pub max_skipped_iterations: u32,
    /// Threads the learner runs the agents' PPO updates (GAE, critic and policy steps) on; the
    /// agents are independent, so the result is the same for any value. `0` = one per core
    /// the process may use, capped at the number of agents. Default `0`.
    pub threads: u32,
}

/// How PPO's returns treat an episode that ended at the time limit (truncated, not terminated).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TimeLimit {
    /// The value of the state reached is bootstrapped (`V(s_T)`): the time limit is not part of
    /// the task, the critic does not see time.
    #[default]
    Bootstrap,
    /// The time limit ends the episode like a terminal state (`V = 0` after it), as the paper
    /// authors' gridworld code does. With a positive per-step bonus this bounds what staying in
    /// the episode is worth by the steps left.
    Terminal,
}

impl PpoConfig {
    /// The preset entropy coefficient of a scenario family: `0.03` for the gridworlds, `0.01`
    /// (the paper's) for coopnav. From suboptimal sets at 0.01 about one seed in five of every
    /// gridworld cell settles without ever meeting the team reward (door-hard: pegmarl 3/5 seeds
    /// at the bar, lava-2/3/4 4/5); at 0.03 pegmarl reaches it on 4/5 (door-hard) and 5/5 (each
    /// lava) seeds of the same sets (docs/RESULTS.md).
    pub fn preset_entropy_coef(scenario: &str) -> f64 {
        if super::is_continuous_family(scenario) {
            0.01
        } else {
            0.03
        }
    }

    /// The preset learning rate of a scenario family: `1e-3` for the gridworlds, the paper's `1e-4`
    /// for coopnav. On door-hard and lava-4 with suboptimal personalized sets `1e-3` reaches the
    /// bar sooner than `3e-4` and `1e-4` for pegmarl and dm2 (docs/RESULTS.md, learning-rate
    /// ablation).
    pub fn preset_lr(scenario: &str) -> f64 {
        if super::is_continuous_family(scenario) {
            1e-4
        } else {
            1e-3
        }
    }
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            hidden: vec![64],
            activation: Activation::Tanh,
            policy_head_gain: 0.01,
            clip: 0.2,
            epochs: 4,
            minibatches: 4,
            buffer_steps: 4096,
            lr: 1e-4,
            adam: AdamSettings::default(),
            gamma: 0.99,
            gae_lambda: 0.95,
            entropy_coef: 0.01,
            value_coef: 0.5,
            max_grad_norm: 0.5,
            normalize_advantages: true,
            time_limit: TimeLimit::Bootstrap,
            skip_grad_norm: 1e6,
            max_skipped_iterations: 5,
            threads: 0,
        }
    }
}

impl PpoConfig {
    /// Shape of one agent's policy network: the learner trains it, actors and `eval` rebuild
    /// it from broadcast weights, so all of them take it from here.
    pub fn policy_spec(&self, obs_dim: usize, num_actions: usize) -> MlpSpec {
        MlpSpec {
            input: obs_dim,
            hidden: self.hidden.clone(),
            output: num_actions,
            activation: self.activation,
        }
    }

    /// Shape of one agent's centralised critic (global state in, one value out).
    pub fn critic_spec(&self, global_dim: usize) -> MlpSpec {
        MlpSpec {
            input: global_dim,
            hidden: self.hidden.clone(),
            output: 1,
            activation: self.activation,
        }
    }

    pub(crate) fn validate(&self, v: &mut Validator) {
        v.layer_sizes(&self.hidden, "ppo.hidden");
        v.positive(self.policy_head_gain, "ppo.policy_head_gain");
        v.in_open(self.clip, 0.0, 1.0, "ppo.clip");
        v.check(self.epochs >= 1, "ppo.epochs", "must be >= 1");
        v.check(self.minibatches >= 1, "ppo.minibatches", "must be >= 1");
        v.check(
            self.buffer_steps >= u64::from(self.minibatches),
            "ppo.buffer_steps",
            format!(
                "must be >= ppo.minibatches ({}), got {}",
                self.minibatches, self.buffer_steps
            ),
        );
        v.positive(self.lr, "ppo.lr");
        validate_adam(&self.adam, v, "ppo");
        v.in_closed(self.gamma, 0.0, 1.0, "ppo.gamma");
        v.in_closed(self.gae_lambda, 0.0, 1.0, "ppo.gae_lambda");
        v.non_negative(self.entropy_coef, "ppo.entropy_coef");
        v.non_negative(self.value_coef, "ppo.value_coef");
        v.positive(self.max_grad_norm, "ppo.max_grad_norm");
        v.positive(self.skip_grad_norm, "ppo.skip_grad_norm");
        v.check(
            self.max_skipped_iterations >= 1,
            "ppo.max_skipped_iterations",
            "must be >= 1",
        );
    }
}
