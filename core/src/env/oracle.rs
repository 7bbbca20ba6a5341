//! Scripted cooperative joint plans of the gridworlds: open-loop action sequences that reach
//! the paper's oracle returns whatever move order the env draws (no agent ever moves into a
//! cell that is occupied at the start of the step).
//!
//! - lava: every agent walks clockwise around the pond (corner → next corner → its goal, 18
//!   moves); the agents stay 9 cells apart on the 36-cell ring, so they never meet.
//! - door-easy: green walks to its goal through the gap (8 moves), red waits at the door and
//!   crosses once it is open (12 steps).
//! - door-hard: green holds the door for one step, then steps out of the gap to (0,9); red
//!   crosses the door, then the gap (15 steps).

use super::grid::{DOWN, LEFT, RIGHT, STAY, UP};
use super::lava::{LAVA_SCENARIOS, LAVA_SIZE};

/// Actions `repeat`ed, concatenated.
fn seq(parts: &[(u8, usize)]) -> Vec<u8> {
    parts
        .iter()
        .flat_map(|&(a, k)| std::iter::repeat_n(a, k))
        .collect()
}

/// The clockwise ring walk from a lava corner to the opposite corner.
fn lava_walk(start: (usize, usize)) -> Vec<u8> {
    let side = LAVA_SIZE - 1;
    let dirs = match start {
        (0, 0) => [RIGHT, UP],
        (0, _) => [UP, LEFT],
        (_, 0) => [DOWN, RIGHT],
        _ => [LEFT, DOWN],
    };
    seq(&[(dirs[0], side), (dirs[1], side)])
}

/// The scripted joint plan of a joint gridworld scenario: `plan[t][agent]` is the action of
/// `agent` at step `t + 1`. `None` for scenarios without one (coopnav, personalized MDPs).
pub fn oracle_plan(name: &str) -> Option<Vec<Vec<u8>>> {
    let per_agent: Vec<Vec<u8>> = match name {
        n if LAVA_SCENARIOS.contains(&n) => {
            let layout = super::lava::lava_layout(n)?;
            layout.starts.iter().map(|&s| lava_walk(s)).collect()
        }
        "door-easy" => vec![
            seq(&[(RIGHT, 2), (STAY, 6), (RIGHT, 4)]),
            seq(&[
                (RIGHT, 1),
                (DOWN, 2),
                (RIGHT, 2),
                (UP, 2),
                (RIGHT, 1),
                (STAY, 4),
            ]),
        ],
        "door-hard" => vec![
            seq(&[
                (RIGHT, 2),
                (STAY, 2),
                (RIGHT, 4),
                (DOWN, 2),
                (RIGHT, 2),
                (UP, 2),
                (RIGHT, 1),
            ]),
            seq(&[(RIGHT, 1), (DOWN, 2), (RIGHT, 1), (RIGHT, 2), (STAY, 9)]),
        ],
        _ => return None,
    };
    let steps = per_agent.iter().map(Vec::len).max().unwrap_or(0);
    Some(
        (0..steps)
            .map(|t| {
                per_agent
                    .iter()
                    .map(|p| p.get(t).copied().unwrap_or(STAY))
                    .collect()
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::make_vec_env;

    /// Plays the plan in `envs` envs seeded with `seed`; returns per env (return, steps,
    /// success, collisions).
    fn play(name: &str, envs: usize, seed: u64) -> Vec<(f32, u32, bool, u32)> {
        let plan = oracle_plan(name).unwrap();
        let mut env = make_vec_env(name, envs, seed).unwrap();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        let mut result = vec![None; envs];
        for joint in &plan {
            let actions: Vec<u8> = (0..envs).flat_map(|_| joint.iter().copied()).collect();
            env.step(&actions, &mut out).unwrap();
            for (e, r) in result.iter_mut().enumerate() {
                if out.done(e) && r.is_none() {
                    *r = Some((
                        out.episode_return[e],
                        out.episode_length[e],
                        out.success[e],
                        out.episode_collisions[e],
                    ));
                }
            }
        }
        result
            .into_iter()
            .map(|r| r.expect("plan ended the episode"))
            .collect()
    }

    #[test]
    fn scripted_plans_reach_the_oracle_returns_under_every_move_order() {
        for (name, ret, steps) in [
            ("lava-2", 8.38, 18),
            ("lava-3", 8.38, 18),
            ("lava-4", 8.38, 18),
            ("door-easy", 8.92, 12),
            ("door-hard", 8.65, 15),
        ] {
            // 64 envs draw 64 independent move-order streams.
            for (r, len, success, collisions) in play(name, 64, 11) {
                assert!((r - ret).abs() < 1e-5, "{name}: return {r}");
                assert_eq!(len, steps, "{name}");
                assert!(success, "{name}");
                assert_eq!(collisions, 0, "{name}");
            }
        }
    }

    #[test]
    fn no_plan_for_continuous_or_personalized_scenarios() {
        assert!(oracle_plan("coopnav-wall").is_none());
        assert!(oracle_plan("lava-4:agent0").is_none());
    }
}
