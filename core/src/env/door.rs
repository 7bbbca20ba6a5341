//! The door scenarios: 5 rows × 10 columns. Column 3 is wall except the door at (2,3); column 7
//! is wall on rows 1–4 (gap at (0,7)). Agent 0 (red) must cross the door, which is passable only
//! while agent 1 (green, the assistant) stands on its own goal.

use super::grid::{Door, GRID_EPISODE_LIMIT, GridLayout, SuccessRule, success_reward};

/// Grid rows.
pub const DOOR_ROWS: usize = 5;
/// Grid columns.
pub const DOOR_COLS: usize = 10;
/// The door cell.
pub const DOOR_CELL: (usize, usize) = (2, 3);
/// The gap in the second wall.
pub const GAP_CELL: (usize, usize) = (0, 7);
/// Steps of the shortest joint plan of door-easy.
pub const DOOR_EASY_ORACLE_STEPS: usize = 12;
/// Steps of the shortest joint plan of door-hard.
pub const DOOR_HARD_ORACLE_STEPS: usize = 15;

/// Names of the door scenarios.
pub const DOOR_SCENARIOS: [&str; 2] = ["door-easy", "door-hard"];

/// Layout of `door-easy` or `door-hard`; `None` for another name.
pub fn door_layout(name: &str) -> Option<GridLayout> {
    let (goals, oracle_steps) = match name {
        "door-easy" => (vec![(2, 6), (2, 9)], DOOR_EASY_ORACLE_STEPS),
        "door-hard" => (vec![(2, 9), GAP_CELL], DOOR_HARD_ORACLE_STEPS),
        _ => return None,
    };
    let mut walls: Vec<(usize, usize)> = [0, 1, 3, 4].iter().map(|&i| (i, 3)).collect();
    walls.extend((1..=4).map(|i| (i, 7)));
    Some(GridLayout {
        name: name.to_string(),
        rows: DOOR_ROWS,
        cols: DOOR_COLS,
        walls,
        lava: Vec::new(),
        starts: vec![(2, 0), (2, 5)],
        goals,
        door: Some(Door {
            cell: DOOR_CELL,
            holder: 1,
        }),
        success: SuccessRule::Agent(0),
        episode_limit: GRID_EPISODE_LIMIT,
        oracle_return: Some(success_reward(oracle_steps, GRID_EPISODE_LIMIT)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walls_door_and_gap_are_where_the_design_says() {
        let l = door_layout("door-hard").unwrap();
        for i in [0, 1, 3, 4] {
            assert!(l.is_wall((i, 3)));
        }
        assert!(!l.is_wall(DOOR_CELL));
        for i in 1..=4 {
            assert!(l.is_wall((i, 7)));
        }
        assert!(!l.is_wall(GAP_CELL));
        assert_eq!(l.walls.len(), 8);
        assert_eq!(l.goals[1], GAP_CELL);
        assert_eq!(
            door_layout("door-easy").unwrap().goals,
            vec![(2, 6), (2, 9)]
        );
    }
}
