//! Replaying SMAX episodes recorded from JaxMARL (the cross-check, `pegmarl env replay`):
//! each episode starts from SMAX's reset state and steps with the recorded ally actions, the
//! recorded cooldown deviations and heuristic target choices (the only random draws of a
//! step), so both implementations see the same numbers; every step's state, reward, flags,
//! observations and masks are written out for comparison.
//!
//! Inputs are validated here: unit counts, action ranges, finite values inside the map; an
//! error names the episode, step and field.

use super::SmaxLayout;
use super::battle::SmaxBattle;
use super::draws::SmaxDraws;
use super::masks::write_ally_mask;
use super::obs::{obs_dim, state_dim, write_ally_obs, write_world_state};
use super::reward::{outcome, step_reward};
use super::units::{MAP_HEIGHT, MAP_WIDTH, WORLD_STEPS_PER_ENV_STEP};
use super::world::SmaxState;
use crate::config::SmaxReward;
use serde::{Deserialize, Serialize};

/// Start of one recorded episode (SMAX's reset state after its push).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedStart {
    /// Every unit's position, allies first.
    pub positions: Vec<[f32; 2]>,
    /// The step counter (0 after a reset; larger to test the time limit).
    #[serde(default)]
    pub step: u32,
    /// Every unit's health, if not full (a unit with 0 starts dead; e.g. to let the allies
    /// win some recorded battles).
    #[serde(default)]
    pub health: Option<Vec<f32>>,
}

/// The draws and ally actions of one recorded step.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedStep {
    /// One action per ally.
    pub ally_actions: Vec<u8>,
    /// Per enemy, the index into its reversed ally list that SMAX's heuristic drew as its walk
    /// target (used only where the enemy walks towards a visible ally).
    pub heuristic_targets: Vec<usize>,
    /// Per world step, every unit's cooldown deviation (used only where the unit attacks).
    pub cooldown_deviations: Vec<Vec<f32>>,
}

/// The steps of one recorded episode.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedEpisode {
    /// The steps, in order.
    pub steps: Vec<RecordedStep>,
}

/// What this port computed for one replayed step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayedStep {
    /// Every unit's action: the recorded allies' and the heuristic enemies' (this port's).
    pub actions: Vec<u8>,
    /// Every unit's position after the step.
    pub positions: Vec<[f32; 2]>,
    /// Every unit's health after the step.
    pub health: Vec<f32>,
    /// Every unit's weapon cooldown after the step.
    pub cooldowns: Vec<f32>,
    /// Every unit alive after the step.
    pub alive: Vec<bool>,
    /// SMAC's team reward of the step.
    pub reward_smac: f32,
    /// SMAX's team reward of the step.
    pub reward_smax: f32,
    /// The episode ended (a side wiped out, or the time limit).
    pub done: bool,
    /// The battle was won.
    pub won: bool,
    /// Every ally's observation after the step.
    pub obs: Vec<Vec<f32>>,
    /// The world state after the step.
    pub world_state: Vec<f32>,
    /// Every ally's available actions after the step.
    pub avail_actions: Vec<Vec<u8>>,
}

/// Why a recording cannot be replayed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ReplayError {
    /// The state and action files list different numbers of episodes.
    #[error("the state file has {states} episodes, the action file {actions}")]
    EpisodeCount {
        /// Episodes in the state file.
        states: usize,
        /// Episodes in the action file.
        actions: usize,
    },
    /// A value does not fit the scenario.
    #[error("episode {episode}, step {step}: `{field}` {reason}")]
    Invalid {
        /// Episode index.
        episode: usize,
        /// Step index (0 for the start state).
        step: usize,
        /// The offending field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The episode ended before its last recorded step.
    #[error("episode {episode} ended at step {ended}, but {recorded} steps are recorded")]
    EndedEarly {
        /// Episode index.
        episode: usize,
        /// Step after which it ended.
        ended: usize,
        /// Steps recorded.
        recorded: usize,
    },
}

/// The recorded draws of one step.
struct Recorded<'a> {
    step: &'a RecordedStep,
    num_units: usize,
    /// An enemy whose recorded target was not a visible ally.
    invisible_target: Option<usize>,
}

impl SmaxDraws for Recorded<'_> {
    fn cooldown_deviation(&mut self, world_step: usize, unit: usize) -> f32 {
        debug_assert!(unit < self.num_units);
        self.step.cooldown_deviations[world_step][unit]
    }

    fn heuristic_target(&mut self, enemy: usize, visible: &[bool]) -> usize {
        let m = self.step.heuristic_targets[enemy];
        if !visible.get(m).copied().unwrap_or(false) {
            self.invisible_target.get_or_insert(enemy);
        }
        m.min(visible.len().saturating_sub(1))
    }
}

/// Replays every episode; returns the steps of each.
pub fn replay(
    layout: &SmaxLayout,
    starts: &[RecordedStart],
    episodes: &[RecordedEpisode],
) -> Result<Vec<Vec<ReplayedStep>>, ReplayError> {
    if starts.len() != episodes.len() {
        return Err(ReplayError::EpisodeCount {
            states: starts.len(),
            actions: episodes.len(),
        });
    }
    starts
        .iter()
        .zip(episodes)
        .enumerate()
        .map(|(e, (start, episode))| replay_episode(layout, e, start, episode))
        .collect()
}

fn invalid(episode: usize, step: usize, field: &'static str, reason: String) -> ReplayError {
    ReplayError::Invalid {
        episode,
        step,
        field,
        reason,
    }
}

/// The start state of episode `e`, validated.
fn start_state(
    layout: &SmaxLayout,
    e: usize,
    start: &RecordedStart,
) -> Result<SmaxState, ReplayError> {
    let rules = &layout.rules;
    if start.positions.len() != rules.num_units {
        let reason = format!(
            "has {} units, the map {}",
            start.positions.len(),
            rules.num_units
        );
        return Err(invalid(e, 0, "positions", reason));
    }
    let inside =
        |p: &[f32; 2]| (0.0..=MAP_WIDTH).contains(&p[0]) && (0.0..=MAP_HEIGHT).contains(&p[1]);
    if let Some(u) = start.positions.iter().position(|p| !inside(p)) {
        let reason = format!(
            "unit {u} at {:?} is not on the 32 x 32 map",
            start.positions[u]
        );
        return Err(invalid(e, 0, "positions", reason));
    }
    let mut s = SmaxState::at_positions(rules, &start.positions);
    s.step = start.step;
    if let Some(health) = &start.health {
        let fits = health.len() == rules.num_units
            && (0..rules.num_units).all(|u| (0.0..=rules.stats[u].health).contains(&health[u]));
        if !fits {
            let reason = format!(
                "must hold {} values in [0, max health], got {health:?}",
                rules.num_units
            );
            return Err(invalid(e, 0, "health", reason));
        }
        for u in 0..rules.num_units {
            s.health[u] = health[u];
            s.alive[u] = health[u] > 0.0;
        }
    }
    Ok(s)
}

/// Checks one recorded step against the scenario.
fn check_step(
    layout: &SmaxLayout,
    e: usize,
    t: usize,
    step: &RecordedStep,
) -> Result<(), ReplayError> {
    let rules = &layout.rules;
    let (na, ne) = (rules.num_allies, rules.num_enemies());
    let num_actions = rules.map.num_ally_actions();
    if step.ally_actions.len() != na || step.ally_actions.iter().any(|&a| a as usize >= num_actions)
    {
        let reason = format!(
            "must hold {na} actions below {num_actions}, got {:?}",
            step.ally_actions
        );
        return Err(invalid(e, t, "ally_actions", reason));
    }
    if step.heuristic_targets.len() != ne || step.heuristic_targets.iter().any(|&m| m >= na) {
        let reason = format!(
            "must hold {ne} indices below {na}, got {:?}",
            step.heuristic_targets
        );
        return Err(invalid(e, t, "heuristic_targets", reason));
    }
    let shaped = step.cooldown_deviations.len() == WORLD_STEPS_PER_ENV_STEP
        && step
            .cooldown_deviations
            .iter()
            .all(|w| w.len() == rules.num_units && w.iter().all(|d| d.is_finite()));
    if !shaped {
        let reason = format!(
            "must be {WORLD_STEPS_PER_ENV_STEP} rows of {} finite numbers",
            rules.num_units
        );
        return Err(invalid(e, t, "cooldown_deviations", reason));
    }
    Ok(())
}

/// Replays episode `e`.
fn replay_episode(
    layout: &SmaxLayout,
    e: usize,
    start: &RecordedStart,
    episode: &RecordedEpisode,
) -> Result<Vec<ReplayedStep>, ReplayError> {
    let rules = &layout.rules;
    let mut battle = SmaxBattle::new(start_state(layout, e, start)?);
    let mut out = Vec::with_capacity(episode.steps.len());
    for (t, step) in episode.steps.iter().enumerate() {
        check_step(layout, e, t, step)?;
        if out.last().is_some_and(|r: &ReplayedStep| r.done) {
            return Err(ReplayError::EndedEarly {
                episode: e,
                ended: t,
                recorded: episode.steps.len(),
            });
        }
        let health_before = battle.state.health;
        let mut draws = Recorded {
            step,
            num_units: rules.num_units,
            invisible_target: None,
        };
        let result = battle.step(rules, SmaxReward::Smac, &step.ally_actions, &mut draws);
        if let Some(enemy) = draws.invisible_target {
            let reason = format!("enemy {enemy}'s target is not a visible ally in this port");
            return Err(invalid(e, t, "heuristic_targets", reason));
        }
        let won = outcome(rules, &battle.state).won;
        let smax = step_reward(rules, SmaxReward::Smax, &health_before, &battle.state, won);
        out.push(record(
            layout,
            &battle,
            result.reward,
            smax,
            result.terminated || result.truncated,
            won,
        ));
    }
    Ok(out)
}

/// The record of the battle after a step.
fn record(
    layout: &SmaxLayout,
    battle: &SmaxBattle,
    smac: f32,
    smax: f32,
    done: bool,
    won: bool,
) -> ReplayedStep {
    let rules = &layout.rules;
    let s = &battle.state;
    let n = rules.num_units;
    let obs = (0..rules.num_allies)
        .map(|a| {
            let mut o = vec![0.0; obs_dim(rules)];
            write_ally_obs(rules, s, a, &mut o);
            o
        })
        .collect();
    let avail_actions = (0..rules.num_allies)
        .map(|a| {
            let mut m = vec![0; rules.map.num_ally_actions()];
            write_ally_mask(rules, s, a, &mut m);
            m
        })
        .collect();
    let mut world_state = vec![0.0; state_dim(rules)];
    write_world_state(rules, s, &mut world_state);
    ReplayedStep {
        actions: battle.last_actions[..n].to_vec(),
        positions: s.pos[..n].to_vec(),
        health: s.health[..n].to_vec(),
        cooldowns: s.cooldown[..n].to_vec(),
        alive: s.alive[..n].to_vec(),
        reward_smac: smac,
        reward_smax: smax,
        done,
        won,
        obs,
        world_state,
        avail_actions,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SmaxConfig;

    fn layout() -> SmaxLayout {
        SmaxLayout::new("smax-3s_vs_4z", &SmaxConfig::default()).unwrap()
    }

    fn start() -> RecordedStart {
        let positions = (0..7)
            .map(|u| {
                if u < 3 {
                    [8.0, 14.0 + 2.0 * u as f32]
                } else {
                    [24.0, 13.0 + 2.0 * u as f32 - 6.0]
                }
            })
            .collect();
        RecordedStart {
            positions,
            step: 0,
            health: None,
        }
    }

    fn stop_step() -> RecordedStep {
        RecordedStep {
            ally_actions: vec![4; 3],
            heuristic_targets: vec![0; 4],
            cooldown_deviations: vec![vec![0.0; 7]; 8],
        }
    }

    #[test]
    fn a_replay_follows_the_recorded_draws_and_rejects_bad_input() {
        let layout = layout();
        let episode = RecordedEpisode {
            steps: vec![stop_step(); 3],
        };
        let steps = replay(&layout, &[start()], std::slice::from_ref(&episode))
            .unwrap()
            .remove(0);
        assert_eq!(steps.len(), 3);
        assert_eq!(steps[0].obs[0].len(), 88);
        assert!(steps.iter().all(|s| !s.done && s.reward_smac == 0.0));
        let mut bad = episode.clone();
        bad.steps[1].ally_actions[2] = 9;
        let e = replay(&layout, &[start()], &[bad]).unwrap_err();
        assert!(e.to_string().contains("step 1: `ally_actions`"), "{e}");
        let mut bad = episode.clone();
        bad.steps[0].cooldown_deviations.pop();
        let e = replay(&layout, &[start()], &[bad]).unwrap_err();
        assert!(e.to_string().contains("cooldown_deviations"), "{e}");
        let mut off_map = start();
        off_map.positions[4] = [33.0, 1.0];
        let e = replay(&layout, &[off_map], std::slice::from_ref(&episode)).unwrap_err();
        assert!(e.to_string().contains("unit 4"), "{e}");
        let mut hurt = start();
        hurt.health = Some(vec![160.0, 160.0, 160.0, 150.0, 151.0, 0.0, 0.0]);
        let e = replay(&layout, &[hurt], std::slice::from_ref(&episode)).unwrap_err();
        assert!(e.to_string().contains("`health`"), "{e}");
        let e = replay(&layout, &[start(), start()], &[episode]).unwrap_err();
        assert_eq!(
            e,
            ReplayError::EpisodeCount {
                states: 2,
                actions: 1
            }
        );
    }
}
