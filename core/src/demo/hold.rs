//! Goal holds: personalized demonstrations that also show staying on the goal.
//!
//! A personalized MDP ends when its agent reaches the goal, so its demonstrations never contain
//! a step taken *on* the goal. In the joint task an agent often has to stay there — door-hard's
//! green agent holds the door from its goal, lava counts success only while every agent stands on
//! its goal — and the discriminators then label every step on the goal as the policy's, which
//! turns the shaping bonus there to about zero (docs/RESULTS.md, door-hard discriminator maps).
//! [`with_goal_holds`] appends `steps` rows "stay on the goal" after every episode that reached
//! its goal: the personalized MDP with an absorbing instead of a terminal goal.

use super::{AgentDemos, DemoView};

/// `demos` with `steps` rows `(g, stay, g)` (reward 0) appended to every episode that ended at
/// its goal — terminated with a positive final reward, the only way a gridworld personalized
/// episode terminates with reward — where `g` is that episode's last next state. The appended
/// rows take over the episode's terminal flag. Other episodes (truncated, or ended in lava with
/// reward 0) are copied unchanged, as are joint sets (their episodes end with the team's
/// success, where no agent has to stay) and `steps = 0`.
pub fn with_goal_holds(demos: &AgentDemos, steps: u32, stay_action: u32) -> AgentDemos {
    if steps == 0 || demos.view != DemoView::Personal {
        return demos.clone();
    }
    let p = demos.personal_dim;
    let mut out = AgentDemos::new(
        &demos.scenario,
        demos.agent,
        p,
        demos.num_actions,
        &format!("{} goal_hold_steps={steps}", demos.source),
    );
    out.view = demos.view;
    for e in 0..demos.episodes() {
        let rows = demos.episode_rows(e);
        let last = rows.end - 1;
        let reached = demos.dones[last] && demos.rewards[last] > 0.0;
        out.begin_episode();
        for r in rows {
            let done = demos.dones[r] && !(reached && r == last);
            out.push_step(
                &demos.states[r * p..(r + 1) * p],
                demos.actions[r],
                &demos.next_states[r * p..(r + 1) * p],
                demos.rewards[r],
                done,
            );
        }
        if reached {
            let goal = &demos.next_states[last * p..(last + 1) * p];
            for k in 0..steps {
                out.push_step(goal, stay_action, goal, 0.0, k + 1 == steps);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two episodes of a 1-D personal state: one reaches its goal (reward 5 at the end), one is
    /// truncated.
    fn sample() -> AgentDemos {
        let mut d = AgentDemos::new("door-hard", 1, 2, 5, "test");
        d.begin_episode();
        d.push_step(&[0.0, 0.1], 1, &[0.0, 0.2], 0.0, false);
        d.push_step(&[0.0, 0.2], 1, &[0.0, 0.3], 5.0, true);
        d.begin_episode();
        d.push_step(&[0.5, 0.1], 3, &[0.25, 0.1], 0.0, false);
        d
    }

    #[test]
    fn an_episode_that_reached_its_goal_gains_stay_rows_on_the_goal() {
        let held = with_goal_holds(&sample(), 3, 4);
        assert_eq!(held.episodes(), 2);
        assert_eq!(held.rows(), 3 + 3);
        assert_eq!(held.episode_rows(0), 0..5);
        assert_eq!(held.actions, vec![1, 1, 4, 4, 4, 3]);
        assert_eq!(held.dones, vec![false, false, false, false, true, false]);
        // The stay rows start and end on the goal, with no reward.
        for r in 2..5 {
            assert_eq!(&held.states[2 * r..2 * r + 2], &[0.0, 0.3]);
            assert_eq!(&held.next_states[2 * r..2 * r + 2], &[0.0, 0.3]);
            assert_eq!(held.rewards[r], 0.0);
        }
        // Returns are unchanged: the hold adds no reward.
        assert_eq!(held.episode_returns(), sample().episode_returns());
        assert!(held.source.ends_with("goal_hold_steps=3"));
    }

    #[test]
    fn truncated_lava_and_joint_episodes_and_zero_steps_are_left_alone() {
        let mut lava = AgentDemos::new("lava-2", 0, 2, 5, "test");
        lava.push_step(&[0.0, 0.0], 2, &[0.22, 0.0], 0.0, true);
        let lava_held = with_goal_holds(&lava, 3, 4);
        assert_eq!(
            (lava_held.rows(), &lava_held.dones, &lava_held.next_states),
            (lava.rows(), &lava.dones, &lava.next_states)
        );
        assert_eq!(with_goal_holds(&sample(), 0, 4), sample());
        let mut joint = sample();
        joint.view = DemoView::Observation;
        assert_eq!(with_goal_holds(&joint, 3, 4), joint);
    }
}
