//! Scenario names and construction.
//!
//! Syntax: `<scenario>` for a joint scenario (`lava-2`, `lava-3`, `lava-4`, `door-easy`,
//! `door-hard`, `coopnav-wall`) and `<scenario>:agent<i>` for the personalized MDP of agent `i`
//! (counted from 0) of that scenario, e.g. `lava-4:agent2` or `door-hard:agent1`. The SMAX
//! combat scenarios `smax-5m_vs_6m` and `smax-3s_vs_4z` are joint only: their `:agent<i>`
//! names are refused ([`EnvError::NoPersonalizedMdp`]).
//!
//! The `*_with` functions take the environment settings ([`EnvConfig`]: coopnav-wall's episode
//! lengths, self-collision and personalized tasks; SMAX's reward, time limit and walls); the
//! others use the defaults.

use super::coopnav::{AGENT_STARTS, COOPNAV_SCENARIO, CoopNavBatch, CoopNavLayout};
use super::door::{DOOR_SCENARIOS, door_layout};
use super::grid::{GridBatch, GridLayout};
use super::lava::{LAVA_SCENARIOS, lava_layout};
use super::smax::{SMAX_MAPS, SmaxBatch, SmaxLayout};
use super::spec::{EnvError, ScenarioSpec};
use super::vec::VecEnv;
use crate::config::EnvConfig;

/// The joint scenarios, in the order the paper introduces them.
pub const JOINT_SCENARIOS: [&str; 6] = [
    "lava-2",
    "lava-3",
    "lava-4",
    "door-easy",
    "door-hard",
    COOPNAV_SCENARIO,
];

/// The SMAX combat scenarios (joint only).
pub const SMAX_SCENARIOS: [&str; 2] = [SMAX_MAPS[0].name, SMAX_MAPS[1].name];

/// What a name resolves to.
// Resolved once per batch or run; boxing the larger layouts would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Scenario {
    /// A gridworld (joint or personalized).
    Grid {
        /// The map (already reduced to one agent for a personalized MDP).
        layout: GridLayout,
        /// The spec.
        spec: ScenarioSpec,
    },
    /// coopnav-wall (joint or personalized).
    CoopNav {
        /// The simulated agents.
        layout: CoopNavLayout,
        /// The spec.
        spec: ScenarioSpec,
    },
    /// An SMAX combat scenario (joint only).
    Smax {
        /// The rules and reward.
        layout: SmaxLayout,
        /// The spec.
        spec: ScenarioSpec,
    },
}

impl Scenario {
    /// The spec.
    pub fn spec(&self) -> &ScenarioSpec {
        match self {
            Scenario::Grid { spec, .. }
            | Scenario::CoopNav { spec, .. }
            | Scenario::Smax { spec, .. } => spec,
        }
    }
}

/// Every valid name: each joint scenario followed by its personalized MDPs, then the SMAX
/// scenarios (which have none).
pub fn scenario_names() -> Vec<String> {
    let mut names = Vec::new();
    for base in JOINT_SCENARIOS {
        names.push(base.to_string());
        for a in 0..joint_num_agents(base) {
            names.push(format!("{base}:agent{a}"));
        }
    }
    names.extend(SMAX_SCENARIOS.iter().map(|s| s.to_string()));
    names
}

fn joint_num_agents(base: &str) -> usize {
    if base == COOPNAV_SCENARIO {
        AGENT_STARTS.len()
    } else {
        joint_grid_layout(base).map_or(0, |l| l.num_agents())
    }
}

fn joint_grid_layout(base: &str) -> Option<GridLayout> {
    lava_layout(base).or_else(|| door_layout(base))
}

/// Resolves a scenario name (see the module docs for the syntax) with the default settings.
pub fn resolve(name: &str) -> Result<Scenario, EnvError> {
    resolve_with(name, &EnvConfig::default())
}

/// Resolves a scenario name with the settings `env`.
pub fn resolve_with(name: &str, env: &EnvConfig) -> Result<Scenario, EnvError> {
    let (base, suffix) = match name.split_once(':') {
        Some((b, s)) => (b, Some(s)),
        None => (name, None),
    };
    if let Some(layout) = SmaxLayout::new(base, &env.smax) {
        if suffix.is_some() {
            return Err(layout.no_personalized_mdp(name));
        }
        let spec = layout.spec();
        return Ok(Scenario::Smax { layout, spec });
    }
    let known = LAVA_SCENARIOS.contains(&base)
        || DOOR_SCENARIOS.contains(&base)
        || base == COOPNAV_SCENARIO;
    if !known {
        return Err(EnvError::UnknownScenario {
            name: name.to_string(),
            valid: JOINT_SCENARIOS.join(", ")
                + " (and `<scenario>:agent<i>`), "
                + &SMAX_SCENARIOS.join(", "),
        });
    }
    let num_agents = joint_num_agents(base);
    let agent = match suffix {
        None => None,
        Some(s) => {
            let parsed = s
                .strip_prefix("agent")
                .filter(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
                .and_then(|d| d.parse::<usize>().ok())
                .filter(|&a| a < num_agents);
            match parsed {
                Some(a) => Some(a),
                None => {
                    return Err(EnvError::UnknownAgent {
                        scenario: base.to_string(),
                        suffix: s.to_string(),
                        valid: (0..num_agents)
                            .map(|a| format!("{base}:agent{a}"))
                            .collect::<Vec<_>>()
                            .join(", "),
                    });
                }
            }
        }
    };
    if base == COOPNAV_SCENARIO {
        let layout = match agent {
            Some(a) => CoopNavLayout::personalized(a, &env.coopnav)?,
            None => CoopNavLayout::joint(&env.coopnav),
        };
        let spec = layout.spec(agent);
        return Ok(Scenario::CoopNav { layout, spec });
    }
    let joint = joint_grid_layout(base).ok_or_else(|| EnvError::UnknownScenario {
        name: name.to_string(),
        valid: JOINT_SCENARIOS.join(", "),
    })?;
    let layout = match agent {
        Some(a) => joint.personalized(a),
        None => joint,
    };
    let spec = layout.spec(base, agent);
    Ok(Scenario::Grid { layout, spec })
}

/// The spec of a scenario name with the default settings.
pub fn scenario_spec(name: &str) -> Result<ScenarioSpec, EnvError> {
    scenario_spec_with(name, &EnvConfig::default())
}

/// The spec of a scenario name with the settings `env` (they change only `episode_limit`).
pub fn scenario_spec_with(name: &str, env: &EnvConfig) -> Result<ScenarioSpec, EnvError> {
    resolve_with(name, env).map(|s| s.spec().clone())
}

/// The gridworld map of a scenario name (`NotGrid` for coopnav and SMAX).
pub fn grid_layout(name: &str) -> Result<GridLayout, EnvError> {
    match resolve(name)? {
        Scenario::Grid { layout, .. } => Ok(layout),
        Scenario::CoopNav { .. } | Scenario::Smax { .. } => Err(EnvError::NotGrid {
            scenario: name.to_string(),
            what: "a grid layout",
        }),
    }
}

/// Builds a batch of `num_envs` envs of scenario `name` with the default settings, seeded
/// with `seed`.
pub fn make_vec_env(name: &str, num_envs: usize, seed: u64) -> Result<VecEnv, EnvError> {
    make_vec_env_with(name, &EnvConfig::default(), num_envs, seed)
}

/// Builds a batch of `num_envs` envs of scenario `name` with the settings `env`, seeded with
/// `seed`.
pub fn make_vec_env_with(
    name: &str,
    env: &EnvConfig,
    num_envs: usize,
    seed: u64,
) -> Result<VecEnv, EnvError> {
    if num_envs == 0 {
        return Err(EnvError::NoEnvs { got: num_envs });
    }
    Ok(match resolve_with(name, env)? {
        Scenario::Grid { layout, spec } => {
            VecEnv::from_grid(spec, GridBatch::new(layout, num_envs, seed))
        }
        Scenario::CoopNav { layout, spec } => {
            VecEnv::from_coopnav(spec, CoopNavBatch::new(layout, num_envs, seed))
        }
        Scenario::Smax { layout, spec } => {
            VecEnv::from_smax(spec, SmaxBatch::new(layout, num_envs, seed))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_scenario_agents_is_the_largest_agent_count() {
        let most = scenario_names()
            .iter()
            .map(|n| scenario_spec(n).unwrap().num_agents)
            .max();
        assert_eq!(most, Some(crate::env::spec::MAX_SCENARIO_AGENTS));
    }

    #[test]
    fn every_listed_name_resolves_with_consistent_dims() {
        let names = scenario_names();
        assert_eq!(names.len(), 6 + 2 + 3 + 4 + 2 + 2 + 2 + 2);
        for name in names.iter().filter(|n| !n.starts_with("smax-")) {
            let spec = scenario_spec(name).unwrap();
            assert_eq!(&spec.name, name);
            assert_eq!(spec.num_actions, 5);
            if spec.is_personalized() {
                assert_eq!(spec.num_agents, 1);
            }
        }
        let s = scenario_spec("lava-4").unwrap();
        assert_eq!(
            (s.num_agents, s.global_state_dim, s.obs_dim, s.personal_dim),
            (4, 8, 8, 2)
        );
        assert_eq!(s.episode_limit, 100);
        let s = scenario_spec("lava-4:agent2").unwrap();
        assert_eq!(
            (s.num_agents, s.global_state_dim, s.personal_dim),
            (1, 2, 2)
        );
        assert_eq!(s.base, "lava-4");
        assert_eq!(s.personal_agent, Some(2));
        let s = scenario_spec("coopnav-wall").unwrap();
        assert_eq!(
            (s.num_agents, s.obs_dim, s.personal_dim, s.episode_limit),
            (2, 12, 8, 50)
        );
        let s = scenario_spec("coopnav-wall:agent1").unwrap();
        assert_eq!((s.num_agents, s.episode_limit), (1, 25));
        // The settings reach the spec, and a bad one is an error naming its field.
        let mut env = EnvConfig::default();
        env.coopnav.personal.episode_steps = 40;
        env.coopnav.episode_steps = 60;
        assert_eq!(
            scenario_spec_with("coopnav-wall:agent0", &env)
                .unwrap()
                .episode_limit,
            40
        );
        assert_eq!(
            scenario_spec_with("coopnav-wall", &env)
                .unwrap()
                .episode_limit,
            60
        );
        env.coopnav.personal.targets = vec![1];
        let e = scenario_spec_with("coopnav-wall:agent1", &env).unwrap_err();
        assert!(
            e.to_string().contains("env.coopnav.personal.targets"),
            "{e}"
        );
    }

    #[test]
    fn smax_scenarios_resolve_with_smax_dims_and_refuse_personalized_mdps() {
        let s = scenario_spec("smax-5m_vs_6m").unwrap();
        assert_eq!(
            (
                s.num_agents,
                s.num_actions,
                s.obs_dim,
                s.global_state_dim,
                s.personal_dim
            ),
            (5, 11, 140, 132, 10)
        );
        assert_eq!(s.episode_limit, 101);
        assert_eq!(s.personal_range(2), 130..140);
        let s = scenario_spec("smax-3s_vs_4z").unwrap();
        assert_eq!((s.num_agents, s.num_actions, s.obs_dim), (3, 9, 88));
        let e = scenario_spec("smax-3s_vs_4z:agent0").unwrap_err();
        assert!(matches!(e, EnvError::NoPersonalizedMdp { .. }), "{e}");
        assert!(e.to_string().contains("joint demonstrations"), "{e}");
        let mut env = EnvConfig::default();
        env.smax.max_steps = 30;
        assert_eq!(
            scenario_spec_with("smax-5m_vs_6m", &env)
                .unwrap()
                .episode_limit,
            31
        );
        assert!(
            scenario_spec("lava-9")
                .unwrap_err()
                .to_string()
                .contains("smax-3s_vs_4z")
        );
    }

    #[test]
    fn unknown_names_list_the_valid_ones() {
        let e = scenario_spec("lava-9").unwrap_err();
        assert!(matches!(e, EnvError::UnknownScenario { .. }));
        assert!(e.to_string().contains("door-hard"), "{e}");
        for bad in [
            "lava-4:agent4",
            "lava-4:agent",
            "lava-4:bob",
            "lava-4:agent-1",
            "door-easy:agent01x",
        ] {
            let e = scenario_spec(bad).unwrap_err();
            assert!(matches!(e, EnvError::UnknownAgent { .. }), "{bad}: {e}");
            assert!(e.to_string().contains(":agent0"), "{e}");
        }
        assert!(matches!(
            make_vec_env("lava-2", 0, 0),
            Err(EnvError::NoEnvs { got: 0 })
        ));
    }
}
