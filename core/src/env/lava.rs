//! The lava scenarios: a 10×10 grid, no walls, a 6×6 lava pond on rows 2–7 × columns 2–7;
//! agents start in corners and must reach the opposite (or another) corner at the same step.

use super::grid::{GRID_EPISODE_LIMIT, GridLayout, SuccessRule, success_reward};

/// Grid rows and columns.
pub const LAVA_SIZE: usize = 10;
/// First and last lava row/column (inclusive).
pub const LAVA_POND: (usize, usize) = (2, 7);
/// Steps of the shortest joint plan (every agent walks 18 cells around the pond).
pub const LAVA_ORACLE_STEPS: usize = 18;

/// Names of the lava scenarios.
pub const LAVA_SCENARIOS: [&str; 3] = ["lava-2", "lava-3", "lava-4"];

/// Layout of `lava-2`, `lava-3` or `lava-4`; `None` for another name.
pub fn lava_layout(name: &str) -> Option<GridLayout> {
    type Cells = Vec<(usize, usize)>;
    let (starts, goals): (Cells, Cells) = match name {
        "lava-2" => (vec![(0, 0), (9, 9)], vec![(9, 9), (0, 0)]),
        "lava-3" => (vec![(0, 0), (0, 9), (9, 9)], vec![(9, 9), (9, 0), (0, 0)]),
        "lava-4" => (
            vec![(0, 0), (0, 9), (9, 9), (9, 0)],
            vec![(9, 9), (9, 0), (0, 0), (0, 9)],
        ),
        _ => return None,
    };
    let (lo, hi) = LAVA_POND;
    let lava = (lo..=hi)
        .flat_map(|i| (lo..=hi).map(move |j| (i, j)))
        .collect();
    Some(GridLayout {
        name: name.to_string(),
        rows: LAVA_SIZE,
        cols: LAVA_SIZE,
        walls: Vec::new(),
        lava,
        starts,
        goals,
        door: None,
        success: SuccessRule::AllAgents,
        episode_limit: GRID_EPISODE_LIMIT,
        oracle_return: Some(success_reward(LAVA_ORACLE_STEPS, GRID_EPISODE_LIMIT)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pond_is_six_by_six_and_starts_are_safe() {
        for name in LAVA_SCENARIOS {
            let l = lava_layout(name).unwrap();
            assert_eq!(l.lava.len(), 36);
            assert!(l.is_lava((2, 2)) && l.is_lava((7, 7)) && l.is_lava((2, 7)));
            assert!(!l.is_lava((1, 2)) && !l.is_lava((8, 7)) && !l.is_lava((2, 8)));
            for (s, g) in l.starts.iter().zip(&l.goals) {
                assert!(!l.is_lava(*s) && !l.is_lava(*g));
            }
        }
        assert_eq!(lava_layout("lava-4").unwrap().num_agents(), 4);
        assert!(lava_layout("lava-5").is_none());
    }
}
