//! One SMAX battle as the agents play it: the allies' actions plus the heuristic enemies',
//! one env step of the world, then the reward and whether the episode ended.

use super::draws::SmaxDraws;
use super::heuristic::{HeuristicMemory, enemy_actions};
use super::reward::{outcome, step_reward};
use super::units::{MAX_UNITS, STOP};
use super::world::{SmaxRules, SmaxState, env_step};
use crate::config::SmaxReward;

/// A battle: the world state and the heuristic enemies' memories.
#[derive(Debug, Clone, PartialEq)]
pub struct SmaxBattle {
    /// The world.
    pub state: SmaxState,
    /// Heuristic memory of enemy `k` (counted among the enemies).
    pub memory: [HeuristicMemory; MAX_UNITS],
    /// Every unit's action in the last step (allies', then the heuristic's), for rendering.
    pub last_actions: [u8; MAX_UNITS],
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BattleStep {
    /// Team reward of the step.
    pub reward: f32,
    /// Every enemy is dead and an ally is alive.
    pub won: bool,
    /// One side is wiped out.
    pub terminated: bool,
    /// The time limit ended an undecided battle.
    pub truncated: bool,
}

impl SmaxBattle {
    /// A battle from `state` with fresh heuristic memories.
    pub fn new(state: SmaxState) -> Self {
        SmaxBattle {
            state,
            memory: [HeuristicMemory::INITIAL; MAX_UNITS],
            last_actions: [STOP; MAX_UNITS],
        }
    }

    /// Steps the battle with the allies' actions (`num_allies` ids below `num_ally_actions`):
    /// the enemies choose theirs from the state before the step, the world moves 8 world steps,
    /// and the episode ends when a side is wiped out or, undecided, once the step counter
    /// before the step had reached `max_steps` (SMAX's `is_terminal`).
    pub fn step(
        &mut self,
        rules: &SmaxRules,
        reward: SmaxReward,
        ally_actions: &[u8],
        draws: &mut impl SmaxDraws,
    ) -> BattleStep {
        let n = rules.num_allies;
        self.last_actions[..n].copy_from_slice(&ally_actions[..n]);
        enemy_actions(
            rules,
            &self.state,
            &mut self.memory,
            draws,
            &mut self.last_actions,
        );
        let health_before = self.state.health;
        let steps_before = self.state.step;
        env_step(rules, &mut self.state, &self.last_actions, draws);
        let o = outcome(rules, &self.state);
        BattleStep {
            reward: step_reward(rules, reward, &health_before, &self.state, o.won),
            won: o.won,
            terminated: o.decided,
            truncated: !o.decided && steps_before >= rules.max_steps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::world::tests::{FixedDraws, lined_up};
    use super::*;

    #[test]
    fn an_undecided_battle_ends_after_max_steps_plus_one_steps() {
        // The teams start 12 apart, beyond sight (9): two steps of walking stay out of fights.
        let (rules, s) = lined_up();
        let mut battle = SmaxBattle::new(s);
        battle.state.step = rules.max_steps - 1;
        let stop = [STOP; 5];
        let first = battle.step(&rules, SmaxReward::Smac, &stop, &mut FixedDraws(0.0));
        assert!(!first.truncated && !first.terminated);
        assert_eq!(first.reward, 0.0);
        let second = battle.step(&rules, SmaxReward::Smac, &stop, &mut FixedDraws(0.0));
        assert!(second.truncated && !second.terminated && !second.won);
        assert_eq!(battle.state.step, rules.max_steps + 1);
    }

    /// One enemy left, at 9 health and 3 from ally 0; the other enemies dead.
    fn last_enemy_standing() -> (SmaxRules, SmaxBattle) {
        let (rules, mut s) = lined_up();
        for u in 6..11 {
            s.health[u] = 0.0;
            s.alive[u] = false;
        }
        s.pos[5] = [13.0, 4.0];
        s.health[5] = 9.0;
        (rules, SmaxBattle::new(s))
    }

    #[test]
    fn a_win_ends_the_episode_with_the_bonus() {
        let actions = [5, STOP, STOP, STOP, STOP];
        let (rules, mut battle) = last_enemy_standing();
        let step = battle.step(&rules, SmaxReward::Smac, &actions, &mut FixedDraws(0.0));
        assert!(step.won && step.terminated && !step.truncated);
        // SMAC: 9 damage + 10 for the kill + 200 for the win, scaled by 20 / 530.
        assert!(
            (step.reward - (9.0 + 10.0 + 200.0) / 26.5).abs() < 1e-5,
            "{}",
            step.reward
        );
        // SMAX: 9/45 of one enemy's health over 6 enemies, plus the bonus 1.
        let (rules, mut battle) = last_enemy_standing();
        let step = battle.step(&rules, SmaxReward::Smax, &actions, &mut FixedDraws(0.0));
        assert!(
            (step.reward - (0.2 / 6.0 + 1.0)).abs() < 1e-6,
            "{}",
            step.reward
        );
    }
}
