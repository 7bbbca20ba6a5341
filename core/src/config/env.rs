//! Environment settings (DESIGN §2): what a scenario's rules leave to choose. The maps, physics
//! and gridworld rules are fixed; coopnav-wall's episode lengths, the authors' self-collision
//! constant and the personalized task of each agent are settings, so runs can follow the
//! authors' demonstration files (the defaults) or the alternatives named here.

use super::error::Validator;
use serde::{Deserialize, Serialize};

/// Settings of every environment family (`[env]` in a run or collection config).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// coopnav-wall and its personalized MDPs `coopnav-wall:agent<i>`.
    pub coopnav: CoopNavConfig,
    /// The SMAX combat scenarios `smax-5m_vs_6m` and `smax-3s_vs_4z`.
    pub smax: SmaxConfig,
}

/// Which team reward an SMAX scenario pays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SmaxReward {
    /// SMAC's (the paper's): damage dealt + 10 per enemy killed + 200 for a win, scaled so an
    /// episode's return is at most 20 (SMAC's `reward_scale`, `reward_only_positive`).
    Smac,
    /// SMAX's own: the enemies' normalised health decrease averaged over the enemies, + 1 for
    /// a win (JaxMARL's `compute_reward`).
    Smax,
}

/// SMAX combat scenarios (`[env.smax]`); the rules and unit stats are SMAX's and fixed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SmaxConfig {
    /// The team reward. Default `"smac"` (the paper's SMAC reward).
    pub reward: SmaxReward,
    /// SMAX's `max_steps`. SMAX checks the limit against the step counter before the step, so
    /// an undecided battle ends after `max_steps + 1` env steps; this port does the same.
    /// Default `100` (SMAX's).
    pub max_steps: u32,
    /// A unit touching the map's edge dies (SMAX's `walls_cause_death`). Default `true`.
    pub walls_cause_death: bool,
}

impl Default for SmaxConfig {
    fn default() -> Self {
        SmaxConfig {
            reward: SmaxReward::Smac,
            max_steps: 100,
            walls_cause_death: true,
        }
    }
}

/// coopnav-wall (`[env.coopnav]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoopNavConfig {
    /// Steps of a joint episode (no early termination). Default `50` (DESIGN §2).
    pub episode_steps: u32,
    /// Count each agent as colliding with itself, as the authors' reward loop does: a constant
    /// −1 per agent and step (−2 per step for the team) that carries no signal. Default `false`
    /// (DESIGN §2 drops it); `true` makes returns comparable with the paper's plots.
    pub self_collision: bool,
    /// The personalized MDPs `coopnav-wall:agent<i>` (demonstration collection and import).
    pub personal: CoopNavPersonalConfig,
}

impl Default for CoopNavConfig {
    fn default() -> Self {
        CoopNavConfig {
            episode_steps: 50,
            self_collision: false,
            personal: CoopNavPersonalConfig::default(),
        }
    }
}

/// Which task an agent has alone in its coopnav personalized MDP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PersonalTask {
    /// Go to the landmark `targets[i]` (the authors' demonstration files,
    /// `mpe_2a2g_1221_wall_noise`): dense reward `−|p − L_target|` per step (no collision
    /// term), success when the agent is within agent size − landmark size (0.1) of it.
    OwnLandmark,
    /// Reach either landmark (the paper appendix's wording, and this project's task before
    /// issue 12): the joint scenario's sparse reward computed for the agent alone, success when
    /// either landmark is within 0.1 of it.
    EitherLandmark,
}

/// Personalized MDPs of coopnav-wall (`[env.coopnav.personal]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoopNavPersonalConfig {
    /// The task. Default `"own-landmark"`.
    pub task: PersonalTask,
    /// Landmark of agent `i` (index into the landmarks (0.9, −0.45), (0.55, −0.275)) for
    /// `task = "own-landmark"`, one entry per agent. Default `[1, 0]`: agent 0 → (0.55, −0.275),
    /// agent 1 → (0.9, −0.45), as in all 300 episodes per agent of the authors' files.
    pub targets: Vec<usize>,
    /// Steps of an episode (no early termination). Default `25` (the authors' files).
    pub episode_steps: u32,
    /// Each episode starts at rest at the agent's fixed start plus a uniform offset in
    /// `[−start_noise, start_noise]` on each axis, drawn from the env's seeded RNG.
    /// Default `0.2` (the authors' files); `0` starts every episode at the fixed start.
    pub start_noise: f32,
}

impl Default for CoopNavPersonalConfig {
    fn default() -> Self {
        CoopNavPersonalConfig {
            task: PersonalTask::OwnLandmark,
            targets: vec![1, 0],
            episode_steps: 25,
            start_noise: 0.2,
        }
    }
}

/// Agents and landmarks of coopnav-wall, for validating `targets` (the map is fixed, DESIGN §2;
/// `env::coopnav` checks that these agree with its constants).
pub(crate) const COOPNAV_AGENTS: usize = 2;
pub(crate) const COOPNAV_LANDMARKS: usize = 2;

/// Longest episode any setting may ask for (step counters are 16-bit).
const MAX_EPISODE_STEPS: u32 = 10_000;

/// Largest start offset: beyond it a start can lie inside the wall or off the map.
const MAX_START_NOISE: f64 = 0.5;

impl EnvConfig {
    /// Checks every field's range; the error names the field (`env.coopnav.personal.targets`).
    pub(crate) fn validate(&self, v: &mut Validator) {
        let c = &self.coopnav;
        let steps = |v: &mut Validator, value: u32, field: &str| {
            v.check(
                (1..=MAX_EPISODE_STEPS).contains(&value),
                field,
                format!("must be in [1, {MAX_EPISODE_STEPS}], got {value}"),
            );
        };
        steps(v, c.episode_steps, "env.coopnav.episode_steps");
        steps(v, self.smax.max_steps, "env.smax.max_steps");
        let p = &c.personal;
        steps(v, p.episode_steps, "env.coopnav.personal.episode_steps");
        v.check(
            p.targets.len() == COOPNAV_AGENTS
                && p.targets.iter().all(|&t| t < COOPNAV_LANDMARKS),
            "env.coopnav.personal.targets",
            format!(
                "must list one landmark in 0..{COOPNAV_LANDMARKS} per agent ({COOPNAV_AGENTS} entries), got {:?}",
                p.targets
            ),
        );
        v.in_closed(
            f64::from(p.start_noise),
            0.0,
            MAX_START_NOISE,
            "env.coopnav.personal.start_noise",
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(config: &EnvConfig) -> Option<String> {
        let v = &mut Validator::default();
        config.validate(v);
        match v.finish() {
            Ok(()) => None,
            Err(super::super::ConfigError::Invalid { field, .. }) => Some(field),
            Err(other) => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn defaults_follow_the_authors_files_and_validate() {
        let c = EnvConfig::default();
        assert_eq!(field_of(&c), None);
        let p = &c.coopnav.personal;
        assert_eq!(p.task, PersonalTask::OwnLandmark);
        assert_eq!(p.targets, vec![1, 0]);
        assert_eq!((p.episode_steps, p.start_noise), (25, 0.2));
        assert_eq!(c.coopnav.episode_steps, 50);
        assert!(!c.coopnav.self_collision);
        assert_eq!(
            c.smax,
            SmaxConfig {
                reward: SmaxReward::Smac,
                max_steps: 100,
                walls_cause_death: true
            }
        );
        let text = toml::to_string(&c).unwrap();
        assert!(text.contains("task = \"own-landmark\""), "{text}");
        assert_eq!(toml::from_str::<EnvConfig>(&text).unwrap(), c);
    }

    #[test]
    fn bad_values_name_the_field() {
        let mut c = EnvConfig::default();
        c.coopnav.personal.targets = vec![1, 2];
        assert_eq!(
            field_of(&c).as_deref(),
            Some("env.coopnav.personal.targets")
        );
        c.coopnav.personal.targets = vec![0];
        assert_eq!(
            field_of(&c).as_deref(),
            Some("env.coopnav.personal.targets")
        );
        let mut c = EnvConfig::default();
        c.coopnav.personal.start_noise = f32::NAN;
        assert_eq!(
            field_of(&c).as_deref(),
            Some("env.coopnav.personal.start_noise")
        );
        c.coopnav.personal.start_noise = 0.6;
        assert_eq!(
            field_of(&c).as_deref(),
            Some("env.coopnav.personal.start_noise")
        );
        let mut c = EnvConfig::default();
        c.coopnav.personal.episode_steps = 0;
        assert_eq!(
            field_of(&c).as_deref(),
            Some("env.coopnav.personal.episode_steps")
        );
        let mut c = EnvConfig::default();
        c.smax.max_steps = 0;
        assert_eq!(field_of(&c).as_deref(), Some("env.smax.max_steps"));
        let mut c = EnvConfig::default();
        c.coopnav.episode_steps = 20_000;
        assert_eq!(field_of(&c).as_deref(), Some("env.coopnav.episode_steps"));
        let e = toml::from_str::<EnvConfig>("[coopnav.personal]\ntask = \"nearest\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("own-landmark") && e.contains("either-landmark"),
            "{e}"
        );
    }
}
