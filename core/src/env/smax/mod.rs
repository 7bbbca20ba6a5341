//! StarCraft-style combat: a port of JaxMARL's SMAX (FLAIROx/JaxMARL,
//! `jaxmarl/environments/smax/`, jaxmarl 0.2.0) with its heuristic enemy, as the scenarios
//! `smax-5m_vs_6m` (5 marines vs 6) and `smax-3s_vs_4z` (3 stalkers vs 4 zealots).
//!
//! The agents are SMAX's allies (team 0); the enemies (team 1) follow SMAX's
//! `HeuristicEnemySMAX` (attack the closest ally in range). Every rule and constant is SMAX's;
//! `scripts/crosscheck/smax.py` steps this port and the `jaxmarl` package side by side, and
//! docs/ENVIRONMENTS.md lists the rules and the measured deviations.
//!
//! - actions per agent: `0 up, 1 right, 2 down, 3 left, 4 stop`, then `5 + k` attacks enemy `k`
//!   (`num_actions = 5 + enemies`); [`StepOutput::avail_actions`](crate::env::StepOutput) holds
//!   SMAX's masks, and an unavailable attack is a no-op as in SMAX;
//! - observation: SMAX's `unit_list` ([`obs`]); global state: SMAX's world state;
//! - personal state `s_i`: the agent's own features (the last 10 numbers of its observation:
//!   health, position, cooldown, type); joint demonstration sets use the full observation;
//! - reward: SMAC's (default) or SMAX's ([`SmaxReward`]); `success` = the battle was won;
//! - an episode ends when a side is wiped out (terminated) or after `max_steps + 1` steps
//!   (truncated, SMAX's off-by-one kept).
//!
//! Personalized single-agent MDPs (`smax-5m_vs_6m:agent0`) are refused: a lone unit against the
//! enemy team is not the agent's task done alone, and the paper uses SMAX only with joint
//! demonstrations.
//!
//! Modules, one concept each: [`units`] (types, stats, maps, constants), [`world`] (state,
//! spawn, the physics of a step), [`heuristic`] (the enemy policy, which the renderer also runs
//! for the allies), [`obs`] (observations and world state), [`reward`], [`masks`], [`draws`]
//! (the step's random numbers, replaceable for replays), [`battle`] (one battle as the agents
//! play it), [`batch`] (the `VecEnv` batch), [`replay`] (stepping recorded SMAX episodes for the
//! cross-check).

pub mod batch;
pub mod battle;
pub mod draws;
pub mod heuristic;
pub mod masks;
pub mod obs;
pub mod replay;
pub mod reward;
pub mod units;
pub mod world;

pub use batch::{SmaxBatch, SmaxSnapshot};
pub use battle::{BattleStep, SmaxBattle};
pub use units::{SMAX_MAPS, SmaxMap, UnitType};
pub use world::{SmaxRules, SmaxState};

use super::spec::{EnvError, ScenarioKind, ScenarioSpec, ValueBounds};
use crate::config::{SmaxConfig, SmaxReward};

/// A resolved SMAX scenario: its rules and reward.
#[derive(Debug, Clone, PartialEq)]
pub struct SmaxLayout {
    /// Map, unit stats and settings.
    pub rules: SmaxRules,
    /// The team reward paid.
    pub reward: SmaxReward,
}

impl SmaxLayout {
    /// The scenario `name` (`smax-5m_vs_6m`, `smax-3s_vs_4z`) with the settings `config`;
    /// `None` for another name.
    pub fn new(name: &str, config: &SmaxConfig) -> Option<Self> {
        let map = SmaxMap::by_name(name)?;
        Some(SmaxLayout {
            rules: SmaxRules::new(map, config.walls_cause_death, config.max_steps),
            reward: config.reward,
        })
    }

    /// The refusal of a personalized MDP `name` of this scenario.
    pub fn no_personalized_mdp(&self, name: &str) -> EnvError {
        EnvError::NoPersonalizedMdp {
            scenario: self.rules.map.name.to_string(),
            name: name.to_string(),
            reason: "a lone unit facing the enemy team is not its task done alone; SMAX scenarios are used with joint demonstrations",
        }
    }

    /// The spec a learner sees.
    pub fn spec(&self) -> ScenarioSpec {
        let rules = &self.rules;
        ScenarioSpec {
            name: rules.map.name.to_string(),
            base: rules.map.name.to_string(),
            personal_agent: None,
            num_agents: rules.num_allies,
            num_actions: rules.map.num_ally_actions(),
            global_state_dim: obs::state_dim(rules),
            obs_dim: obs::obs_dim(rules),
            personal_dim: obs::OWN_FEATURES,
            episode_limit: rules.max_steps as usize + 1,
            kind: ScenarioKind::Combat,
            oracle_return: None,
            value_bounds: self.value_bounds(),
        }
    }

    /// The value ranges of this map. Rewards are never negative (damage taken does not count);
    /// SMAC's scaled episode return is at most [`reward::SMAC_REWARD_SCALE_RATE`], SMAX's step
    /// reward at most 1 (all enemy health) plus the win bonus. Observations are fractions,
    /// relative positions over the sight range, moves and one-hot types: magnitude at most 1.
    /// The world state holds raw positions (up to the map size), type ids and raw cooldowns,
    /// which fall by the world steps' time while a unit is idle: at most an episode's worth
    /// below zero, plus 10 s of margin for the weapon cooldown above it.
    fn value_bounds(&self) -> ValueBounds {
        let rules = &self.rules;
        let steps = rules.max_steps as f32 + 1.0;
        let idle = steps * units::WORLD_STEPS_PER_ENV_STEP as f32 * units::TIME_PER_STEP;
        ValueBounds {
            reward_min: 0.0,
            reward_max: match self.reward {
                SmaxReward::Smac => reward::SMAC_REWARD_SCALE_RATE,
                SmaxReward::Smax => 1.0 + reward::SMAX_WON_BATTLE_BONUS,
            },
            obs_abs: 1.0,
            state_abs: units::MAP_WIDTH
                .max(units::MAP_HEIGHT)
                .max(units::NUM_UNIT_TYPES as f32)
                .max(idle + 10.0),
            max_episode_length: rules.max_steps + 1,
        }
    }
}
