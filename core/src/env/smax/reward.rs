//! The team reward of an SMAX step, in the two forms [`SmaxReward`] selects, and the battle's
//! outcome.
//!
//! - SMAC's (the paper's, the default): damage dealt to the enemies plus
//!   [`SMAC_REWARD_DEATH`] per enemy killed plus [`SMAC_REWARD_WIN`] for a win, divided by
//!   `max_reward / SMAC_REWARD_SCALE_RATE` with `max_reward = Σ enemy max health + E · 10 +
//!   200` (SMAC's `reward_scale`), so an episode's return is at most 20. As SMAC's default
//!   `reward_only_positive`, damage taken by the allies does not count.
//! - SMAX's own: the enemies' health decrease as fractions of their max health, summed and
//!   divided by the number of enemies, plus 1 for a win.
//!
//! A win is every enemy dead with an ally alive (both teams wiped out in one world step is a
//! draw, as in SMAX).

use super::world::{SmaxRules, SmaxState};
use crate::config::SmaxReward;

/// SMAC's reward per enemy killed (`reward_death_value`).
pub const SMAC_REWARD_DEATH: f32 = 10.0;
/// SMAC's reward for a win (`reward_win`).
pub const SMAC_REWARD_WIN: f32 = 200.0;
/// SMAC's `reward_scale_rate`: the largest episode return after scaling.
pub const SMAC_REWARD_SCALE_RATE: f32 = 20.0;
/// SMAX's `won_battle_bonus`.
pub const SMAX_WON_BATTLE_BONUS: f32 = 1.0;

/// How a battle stands after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// Every enemy is dead and an ally is alive.
    pub won: bool,
    /// The battle is over: one side is wiped out.
    pub decided: bool,
}

/// The outcome of state `s`.
pub fn outcome(rules: &SmaxRules, s: &SmaxState) -> Outcome {
    let (allies_dead, enemies_dead) = (s.allies_dead(rules), s.enemies_dead(rules));
    Outcome {
        won: enemies_dead && !allies_dead,
        decided: enemies_dead || allies_dead,
    }
}

/// SMAC's `max_reward` of the map: the return of killing every enemy from full health and
/// winning, before scaling.
pub fn smac_max_reward(rules: &SmaxRules) -> f32 {
    let health: f32 = (rules.num_allies..rules.num_units)
        .map(|u| rules.stats[u].health)
        .sum();
    health + rules.num_enemies() as f32 * SMAC_REWARD_DEATH + SMAC_REWARD_WIN
}

/// The team reward of a step from `health_before` (at the step's start) to state `after`.
pub fn step_reward(
    rules: &SmaxRules,
    kind: SmaxReward,
    health_before: &[f32],
    after: &SmaxState,
    won: bool,
) -> f32 {
    let enemies = rules.num_allies..rules.num_units;
    match kind {
        SmaxReward::Smac => {
            let mut damage = 0.0f32;
            let mut kills = 0u32;
            for u in enemies {
                damage += health_before[u] - after.health[u];
                kills += u32::from(health_before[u] > 0.0 && after.health[u] <= 0.0);
            }
            let win = if won { SMAC_REWARD_WIN } else { 0.0 };
            let raw = damage + kills as f32 * SMAC_REWARD_DEATH + win;
            raw / (smac_max_reward(rules) / SMAC_REWARD_SCALE_RATE)
        }
        SmaxReward::Smax => {
            let mut decrease = 0.0f32;
            for u in enemies {
                decrease += (after.health[u] - health_before[u]) / rules.stats[u].health;
            }
            let bonus = if won { SMAX_WON_BATTLE_BONUS } else { 0.0 };
            decrease.abs() / rules.num_enemies() as f32 + bonus
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::units::MAP_3S_VS_4Z;
    use super::super::world::tests::lined_up;
    use super::*;

    #[test]
    fn smac_max_reward_makes_a_full_win_return_20() {
        let (rules, s) = lined_up();
        assert_eq!(smac_max_reward(&rules), 6.0 * 45.0 + 60.0 + 200.0);
        let r = SmaxRules::new(MAP_3S_VS_4Z, true, 100);
        assert_eq!(smac_max_reward(&r), 4.0 * 150.0 + 40.0 + 200.0);
        // Killing everyone from full health in one step and winning: exactly 20.
        let before = s.health;
        let mut after = s.clone();
        for u in 5..11 {
            after.health[u] = 0.0;
            after.alive[u] = false;
        }
        let won = outcome(&rules, &after).won;
        assert!(won);
        assert_eq!(
            step_reward(&rules, SmaxReward::Smac, &before, &after, won),
            20.0
        );
        assert_eq!(
            step_reward(&rules, SmaxReward::Smax, &before, &after, won),
            2.0
        );
    }

    #[test]
    fn damage_and_kills_are_rewarded_and_own_losses_are_not() {
        let (rules, s) = lined_up();
        let mut after = s.clone();
        after.health[5] = 36.0; // 9 damage
        after.health[6] = 0.0; // killed from 45
        after.alive[6] = false;
        after.health[0] = 0.0; // an ally lost: no penalty
        after.alive[0] = false;
        let r = step_reward(&rules, SmaxReward::Smac, &s.health, &after, false);
        assert!((r - (9.0 + 45.0 + 10.0) / 26.5).abs() < 1e-6, "{r}");
        let r = step_reward(&rules, SmaxReward::Smax, &s.health, &after, false);
        assert!((r - (9.0 / 45.0 + 1.0) / 6.0).abs() < 1e-6, "{r}");
    }

    #[test]
    fn a_double_wipe_out_is_decided_but_not_won() {
        let (rules, mut s) = lined_up();
        s.alive[..11].fill(false);
        assert_eq!(
            outcome(&rules, &s),
            Outcome {
                won: false,
                decided: true
            }
        );
    }
}
