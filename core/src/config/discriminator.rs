//! Discriminators and reward shaping (DESIGN §3).

use super::error::Validator;
use crate::mode::{Mode, RewardForm};
use pegmarl_nn::Activation;
use serde::{Deserialize, Serialize};

/// Largest η accepted anywhere (a run's config, a `ShapedReward` request's override): with the
/// environment rewards bounded too (the service's `MAX_ABS_ENV_REWARD`, 1e12) and `D` clamped,
/// every shaped reward stays a finite `f32` (|r̂| ≤ 1e12 + 1e6 · 710).
pub const MAX_ETA: f64 = 1e6;

/// How η changes with the iteration k (`{η_k}` in the paper).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum EtaSchedule {
    /// `η_k = η`.
    #[default]
    Constant,
    /// `η_k = η · max(final_fraction, 1 − k / iterations · (1 − final_fraction))`: linear decay to
    /// `final_fraction · η` over `iterations` updates.
    Linear {
        /// Fraction of η reached at the end of the decay, in `[0, 1]`.
        final_fraction: f64,
        /// Number of updates over which η decays.
        iterations: u64,
    },
    /// `η_k = η · rate^k`.
    Exponential {
        /// Per-update factor, in `(0, 1]`.
        rate: f64,
    },
}

impl EtaSchedule {
    /// η at iteration `k` for base value `eta`.
    pub fn eta_at(self, eta: f64, k: u64) -> f64 {
        match self {
            EtaSchedule::Constant => eta,
            EtaSchedule::Linear {
                final_fraction,
                iterations,
            } => {
                let progress = (k as f64 / iterations.max(1) as f64).min(1.0);
                eta * (1.0 - progress * (1.0 - final_fraction))
            }
            EtaSchedule::Exponential { rate } => eta * rate.powf(k as f64),
        }
    }
}

/// Behavior and transition discriminators of every agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiscriminatorConfig {
    /// Hidden layer sizes. Default `[64, 64]`.
    pub hidden: Vec<usize>,
    /// Hidden activation. Default `tanh`.
    pub activation: Activation,
    /// Adam learning rate. Default `1e-4`.
    pub lr: f64,
    /// Adam β₁, β₂, ε.
    pub adam: super::AdamSettings,
    /// Passes over the policy rows per `Update`. Default `1`.
    pub epochs: u32,
    /// Policy rows per gradient step (with as many demonstration rows). Default `512`.
    pub batch_size: u32,
    /// Weight of the gradient penalty on the expert/policy interpolates; `0` disables it.
    /// Default `0.0`.
    pub gradient_penalty: f64,
    /// Reward form of the discriminator term. Default `neg_log_one_minus_d`.
    pub reward_form: RewardForm,
    /// Base η. Default per scenario family and mode: gridworld 0.05 (pegmarl) / 0.02 (dm2),
    /// coopnav 0.2 / 0.1; 1.0 for magail and mappo (unused). The plain default is the gridworld
    /// pegmarl value `0.05`.
    /// At most [`MAX_ETA`].
    pub eta: f64,
    /// Schedule of η over iterations. Default `constant`.
    pub eta_schedule: EtaSchedule,
    /// D is clamped to `[d_clamp, 1 − d_clamp]` before taking logs so rewards stay finite.
    /// Default `1e-6`.
    pub d_clamp: f64,
    /// Orthogonal-init gain of the hidden layers. Default `√2`.
    pub init_hidden_gain: f64,
    /// Orthogonal-init gain of the logit layer. Default `1.0`.
    pub init_output_gain: f64,
    /// How the next personal state enters the transition discriminator. Default `next_state`.
    pub transition_input: TransitionInput,
    /// Personal states (and `s'`) are multiplied by this before they enter either network.
    /// `1` feeds the environments' normalised views as they are (gridworld coordinates in
    /// `[0, 1]`); a larger scale makes the first layer's features sharper across cells (the
    /// grid size, e.g. `9`, is about the paper authors' raw integer coordinates). Default `1.0`.
    pub state_scale: f64,
    /// Rows "stay on the goal" appended to every personalized demonstration episode that reached
    /// its goal ([`crate::demo::with_goal_holds`]), so the discriminators see staying on the goal
    /// as demonstrated. 0 = the sets as they are. Needs a scenario with a stay action
    /// (gridworlds). Default `0`; the gridworld presets use 3.
    pub goal_hold_steps: u32,
    /// Which view of the environment the discriminators take: `auto` (the view the
    /// demonstration set declares in its manifest — personal states for personalized sets, the
    /// agent's full observation for joint sets), or `personal` / `observation` to insist on one
    /// (a set of the other view is then refused at start, naming both). Default `auto`.
    pub view: StateViewSetting,
    /// Iterations between the discriminators that shape a batch and the batch. `0` is
    /// Algorithm 1: iteration k's rows update D, then the updated D shapes them (one
    /// `UpdateAndShape` round trip) before PPO. `1` shapes iteration k's rows with D as it was
    /// after iteration k − 1 and runs iteration k's `Update` while PPO trains, so the two
    /// overlap (faster on two cores; docs/RESULTS.md measures what it does to learning).
    /// `0` or `1`. Default `0`.
    pub shaping_lag: u32,
}

/// `discriminator.view`: the state view a run's discriminators take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StateViewSetting {
    /// The view the demonstration set declares.
    #[default]
    Auto,
    /// Personal states `s_i` only (personalized demonstrations).
    Personal,
    /// Full observations `o_i` only (joint demonstrations).
    Observation,
}

impl StateViewSetting {
    /// `auto`, `personal` or `observation`, as in config files.
    pub fn as_str(self) -> &'static str {
        match self {
            StateViewSetting::Auto => "auto",
            StateViewSetting::Personal => "personal",
            StateViewSetting::Observation => "observation",
        }
    }
}

/// How `s'` enters the transition discriminator `D_φ̄(s, a, ·)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TransitionInput {
    /// `[s, one_hot(a), s']`, the paper's `D_φ̄(s, a, s')`.
    #[default]
    NextState,
    /// `[s, one_hot(a), s' − s]`: the same information, with the change made explicit (a blocked
    /// move is an all-zero change wherever it happens).
    Delta,
}

impl Default for DiscriminatorConfig {
    fn default() -> Self {
        DiscriminatorConfig {
            hidden: vec![64, 64],
            activation: Activation::Tanh,
            lr: 1e-4,
            adam: super::AdamSettings::default(),
            epochs: 1,
            batch_size: 512,
            gradient_penalty: 0.0,
            reward_form: RewardForm::NegLogOneMinusD,
            eta: 0.05,
            eta_schedule: EtaSchedule::Constant,
            d_clamp: 1e-6,
            init_hidden_gain: std::f64::consts::SQRT_2,
            init_output_gain: 1.0,
            transition_input: TransitionInput::NextState,
            state_scale: 1.0,
            goal_hold_steps: 0,
            view: StateViewSetting::Auto,
            shaping_lag: 0,
        }
    }
}

impl DiscriminatorConfig {
    /// The preset η for a scenario family and mode.
    ///
    /// Coopnav keeps the paper's values (pegmarl 0.2, dm2 0.1). The gridworlds use 0.02 for
    /// pegmarl and 0.01 for dm2, the paper's 0.05 / 0.02 scaled down with their ratio kept: with
    /// suboptimal personalized sets on door-hard, the paper's values let the bonus outweigh the
    /// sparse team reward and neither mode solves the task, while at these values pegmarl reaches
    /// the bar on 4 of 5 seeds and dm2 on 3 (with
    /// [`super::PpoConfig::preset_lr`] and [`DiscriminatorConfig::preset_goal_hold_steps`]). The
    /// ablation over η, seeds and demonstration sets is in docs/RESULTS.md.
    pub fn default_eta(scenario: &str, mode: Mode) -> f64 {
        let gridworld = !super::is_continuous_family(scenario);
        match mode {
            Mode::Pegmarl if gridworld => 0.02,
            Mode::Dm2 if gridworld => 0.01,
            _ => Self::paper_eta(scenario, mode),
        }
    }

    /// The preset `goal_hold_steps` of a scenario family: 3 for the gridworlds, whose joint tasks
    /// need agents to stay on their goals (door-hard's door, lava's simultaneous success), 0 for
    /// coopnav (no stay action; its personalized episodes run to the time limit).
    pub fn preset_goal_hold_steps(scenario: &str) -> u32 {
        if super::is_continuous_family(scenario) {
            0
        } else {
            3
        }
    }

    /// The paper's η for a scenario family and mode (pegmarl 0.05 / 0.2, dm2 0.02 / 0.1 for
    /// gridworld / coopnav), for reproducing its settings: `--set discriminator.eta=…`.
    pub fn paper_eta(scenario: &str, mode: Mode) -> f64 {
        match (mode, super::is_continuous_family(scenario)) {
            (Mode::Pegmarl, false) => 0.05,
            (Mode::Pegmarl, true) => 0.2,
            (Mode::Dm2, false) => 0.02,
            (Mode::Dm2, true) => 0.1,
            (Mode::Magail | Mode::Mappo, _) => 1.0,
        }
    }

    pub(crate) fn validate(&self, v: &mut Validator) {
        v.layer_sizes(&self.hidden, "discriminator.hidden");
        v.positive(self.lr, "discriminator.lr");
        super::ppo::validate_adam(&self.adam, v, "discriminator");
        v.check(self.epochs >= 1, "discriminator.epochs", "must be >= 1");
        v.check(
            self.batch_size >= 1,
            "discriminator.batch_size",
            "must be >= 1",
        );
        v.non_negative(self.gradient_penalty, "discriminator.gradient_penalty");
        v.in_closed(self.eta, 0.0, MAX_ETA, "discriminator.eta");
        v.in_open(self.d_clamp, 0.0, 0.5, "discriminator.d_clamp");
        v.positive(self.init_hidden_gain, "discriminator.init_hidden_gain");
        v.positive(self.init_output_gain, "discriminator.init_output_gain");
        v.positive(self.state_scale, "discriminator.state_scale");
        v.check(
            self.shaping_lag <= 1,
            "discriminator.shaping_lag",
            "must be 0 or 1",
        );
        v.check(
            self.goal_hold_steps <= 1000,
            "discriminator.goal_hold_steps",
            "must be <= 1000",
        );
        match self.eta_schedule {
            EtaSchedule::Constant => {}
            EtaSchedule::Linear {
                final_fraction,
                iterations,
            } => {
                v.in_closed(
                    final_fraction,
                    0.0,
                    1.0,
                    "discriminator.eta_schedule.final_fraction",
                );
                v.check(
                    iterations >= 1,
                    "discriminator.eta_schedule.iterations",
                    "must be >= 1",
                );
            }
            EtaSchedule::Exponential { rate } => {
                v.check(
                    rate.is_finite() && rate > 0.0 && rate <= 1.0,
                    "discriminator.eta_schedule.rate",
                    format!("must be in (0, 1], got {rate}"),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eta_schedules() {
        assert_eq!(EtaSchedule::Constant.eta_at(0.05, 1000), 0.05);
        let lin = EtaSchedule::Linear {
            final_fraction: 0.0,
            iterations: 10,
        };
        assert!((lin.eta_at(1.0, 5) - 0.5).abs() < 1e-12);
        assert_eq!(lin.eta_at(1.0, 50), 0.0);
        let exp = EtaSchedule::Exponential { rate: 0.5 };
        assert!((exp.eta_at(1.0, 3) - 0.125).abs() < 1e-12);
    }

    #[test]
    fn schedule_parses_from_toml() {
        let c: DiscriminatorConfig = toml::from_str(
            "eta_schedule = { kind = \"linear\", final_fraction = 0.1, iterations = 100 }",
        )
        .unwrap();
        assert_eq!(
            c.eta_schedule,
            EtaSchedule::Linear {
                final_fraction: 0.1,
                iterations: 100
            }
        );
    }

    /// η is bounded so every shaped reward stays finite: `MAX_ETA` passes, above it is refused.
    #[test]
    fn eta_above_the_bound_is_refused() {
        let check = |eta| {
            let mut v = Validator::default();
            DiscriminatorConfig {
                eta,
                ..DiscriminatorConfig::default()
            }
            .validate(&mut v);
            v.finish()
        };
        check(MAX_ETA).unwrap();
        let e = check(1e39).unwrap_err().to_string();
        assert!(e.contains("discriminator.eta"), "{e}");
    }
}
