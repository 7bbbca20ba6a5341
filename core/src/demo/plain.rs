//! Import of the plain demonstration format (DESIGN §6; the authors' release): per agent a
//! states file (space-separated numbers, one row a step) and an actions file (one integer a
//! row).
//!
//! - **States.** Gridworld: two integers, the cell `(i, j)` (row, column), converted to the
//!   personal view `(i/(rows−1), j/(cols−1))`; the cell must be on the grid and not a wall.
//!   coopnav-wall: the 8 numbers of the personal view (own velocity, own position, both
//!   landmarks relative to self) as they are.
//! - **Actions.** Integers in `[0, 5)` (DESIGN §2 ids).
//! - **Episodes.** The first row must be the agent's start state. The actions are replayed in
//!   the agent's personalized MDP (deterministic with one agent, [`super::replay`]); a row
//!   equal to the start state begins a new episode when the replayed episode has ended (goal,
//!   lava, time limit) or when the row is not the state the replay reached (the demonstrator
//!   cut the episode short). A row equal to the start state that *is* the replayed successor
//!   (the agent walked back to its start) continues the episode. Every other row must be the
//!   replayed successor of the previous one (within `tolerance` per value), and after an ended
//!   episode the next row must be the start state.
//! - **What is derived.** `s'` of a row is the next row's state within an episode. At the last
//!   row of an episode — the row before a new episode begins, or the file's last row — `s'` is
//!   the state the replay reached with that row's action (exact: the MDP is deterministic).
//!   `reward` and `done` of every row are the replayed step's (`done` only where the episode
//!   terminated; an episode cut by the demonstrator or the time limit has `done = 0`), so the
//!   stored returns are returns in the personalized MDP.
//!
//! Errors name the file and the 1-based line: a non-number, NaN or infinite value, a row with
//! the wrong number of values (a truncated line), a non-integer or off-grid cell, an action out
//! of range, a row that does not follow from the previous one, and row counts that differ
//! between the two files (at the first line without a counterpart). Blank lines are not
//! allowed, except one trailing newline at the end of a file.

use super::replay::Replayer;
use super::{AgentDemos, DemoError};
use crate::env::grid::GridLayout;
use crate::env::registry::{Scenario, resolve};
use crate::env::scenario_spec;
use std::io::{BufRead, BufReader};
use std::path::Path;

/// Default largest difference per value between a row and the replayed state (coopnav files
/// written by other simulators differ in the last float digits; gridworld states are exact).
pub const DEFAULT_TOLERANCE: f32 = 1e-4;

/// How imported states are read.
enum StateFormat {
    /// `(i, j)` integer cells of this map.
    Cells(GridLayout),
    /// `dim` raw personal-view values.
    Raw(usize),
}

impl StateFormat {
    fn dims(&self) -> usize {
        match self {
            StateFormat::Cells(_) => 2,
            StateFormat::Raw(d) => *d,
        }
    }

    fn describe(&self) -> String {
        match self {
            StateFormat::Cells(_) => "2 values (the cell's row and column)".to_owned(),
            StateFormat::Raw(d) => format!("{d} values (the personal view)"),
        }
    }
}

fn read_lines(path: &Path) -> Result<Vec<String>, DemoError> {
    let file = std::fs::File::open(path).map_err(|source| DemoError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    BufReader::new(file)
        .lines()
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| DemoError::Io {
            file: path.to_path_buf(),
            source,
        })
}

fn parse_states(path: &Path, format: &StateFormat) -> Result<Vec<f32>, DemoError> {
    let dims = format.dims();
    let mut values = Vec::new();
    for (k, line) in read_lines(path)?.iter().enumerate() {
        let line_no = k as u64 + 1;
        let bad = |reason: String| DemoError::invalid(path, Some(line_no), reason);
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != dims {
            return Err(bad(format!(
                "{} values, expected {}; truncated or malformed row",
                fields.len(),
                format.describe()
            )));
        }
        let mut raw = Vec::with_capacity(dims);
        for (c, f) in fields.iter().enumerate() {
            let v: f32 = f
                .parse()
                .map_err(|_| bad(format!("value {}: `{f}` is not a number", c + 1)))?;
            if !v.is_finite() {
                return Err(bad(format!("value {}: {v} is not finite", c + 1)));
            }
            raw.push(v);
        }
        match format {
            StateFormat::Cells(layout) => {
                let cell: Vec<usize> = raw
                    .iter()
                    .map(|&v| {
                        if v >= 0.0 && v.fract() == 0.0 {
                            Ok(v as usize)
                        } else {
                            Err(bad(format!(
                                "`{v}` is not a cell coordinate (a non-negative integer)"
                            )))
                        }
                    })
                    .collect::<Result<_, _>>()?;
                let (i, j) = (cell[0], cell[1]);
                if i >= layout.rows || j >= layout.cols {
                    return Err(bad(format!(
                        "cell ({i}, {j}) is off the {}x{} grid",
                        layout.rows, layout.cols
                    )));
                }
                if layout.is_wall((i, j)) {
                    return Err(bad(format!("cell ({i}, {j}) is a wall")));
                }
                values.extend_from_slice(&layout.to_personal((i, j)));
            }
            StateFormat::Raw(_) => values.extend_from_slice(&raw),
        }
    }
    Ok(values)
}

fn parse_actions(path: &Path, num_actions: usize) -> Result<Vec<u8>, DemoError> {
    let mut actions = Vec::new();
    for (k, line) in read_lines(path)?.iter().enumerate() {
        let line_no = k as u64 + 1;
        let text = line.trim();
        let a: u64 = text.parse().map_err(|_| {
            DemoError::invalid(
                path,
                Some(line_no),
                format!("`{text}` is not an action (a non-negative integer)"),
            )
        })?;
        if a >= num_actions as u64 {
            return Err(DemoError::invalid(
                path,
                Some(line_no),
                format!("action {a} out of range, num_actions = {num_actions}"),
            ));
        }
        actions.push(a as u8);
    }
    Ok(actions)
}

fn close(a: &[f32], b: &[f32], tolerance: f32) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tolerance)
}

/// Imports agent `agent` of the joint scenario `scenario` from a plain states file and actions
/// file (module docs), checking every row against a replay in the agent's personalized MDP.
pub fn import_plain(
    scenario: &str,
    agent: usize,
    states_path: &Path,
    actions_path: &Path,
    tolerance: f32,
) -> Result<AgentDemos, DemoError> {
    let joint = scenario_spec(scenario)?;
    let permdp = format!("{}:agent{agent}", joint.name);
    let spec = scenario_spec(&permdp)?;
    let format = match resolve(&permdp)? {
        Scenario::Grid { layout, .. } => StateFormat::Cells(layout),
        Scenario::CoopNav { .. } => StateFormat::Raw(spec.personal_dim),
    };
    let p = spec.personal_dim;
    let states = parse_states(states_path, &format)?;
    let actions = parse_actions(actions_path, spec.num_actions)?;
    let rows = states.len() / p;
    if rows != actions.len() {
        let (file, line, other, count) = if rows > actions.len() {
            (states_path, actions.len() + 1, actions_path, actions.len())
        } else {
            (actions_path, rows + 1, states_path, rows)
        };
        return Err(DemoError::invalid(
            file,
            Some(line as u64),
            format!(
                "no counterpart in {} ({count} rows): the files must have the same number of rows",
                other.display()
            ),
        ));
    }
    if rows == 0 {
        return Err(DemoError::invalid(states_path, None, "no rows"));
    }
    let source = format!(
        "import states={} actions={}",
        states_path.display(),
        actions_path.display()
    );
    let mut demos = AgentDemos::new(
        &joint.name,
        agent as u32,
        p,
        spec.num_actions as u32,
        &source,
    );
    let mut replayer = Replayer::new(&permdp)?;
    let start = replayer.state().to_vec();
    let row = |r: usize| &states[r * p..(r + 1) * p];
    let line = |r: usize| Some(r as u64 + 1);
    if !close(row(0), &start, tolerance) {
        return Err(DemoError::invalid(
            states_path,
            line(0),
            format!(
                "the first row {:?} is not agent {agent}'s start state {start:?} in {permdp}",
                row(0)
            ),
        ));
    }
    // The replayed step of the previous row: (s' reached, reward, terminated, episode ended).
    let mut previous: Option<(Vec<f32>, f32, bool, bool)> = None;
    for r in 0..rows {
        let state = row(r);
        let new_episode = match &previous {
            None => true,
            Some((reached, _, _, ended)) => {
                let at_start = close(state, &start, tolerance);
                if *ended {
                    if !at_start {
                        return Err(DemoError::invalid(
                            states_path,
                            line(r),
                            format!(
                                "the episode ended at line {} in {permdp} (goal, lava or the {}-step limit), so this row must be the start state {start:?}, got {state:?}",
                                r, spec.episode_limit
                            ),
                        ));
                    }
                    true
                } else if close(state, reached, tolerance) {
                    false
                } else if at_start {
                    true
                } else {
                    return Err(DemoError::invalid(
                        states_path,
                        line(r),
                        format!(
                            "state {state:?} does not follow from line {}'s state with action {} in {permdp}: expected {reached:?}",
                            r,
                            actions[r - 1]
                        ),
                    ));
                }
            }
        };
        if let Some((reached, reward, terminated, _)) = previous.take() {
            let next = if new_episode {
                reached.as_slice()
            } else {
                state
            };
            demos.push_step(
                row(r - 1),
                u32::from(actions[r - 1]),
                next,
                reward,
                terminated,
            );
        }
        if new_episode {
            demos.begin_episode();
            replayer.reset()?;
        }
        let step = replayer.step(actions[r])?;
        previous = Some((
            replayer.next_state().to_vec(),
            step.reward,
            step.terminated,
            step.terminated || step.truncated,
        ));
    }
    if let Some((reached, reward, terminated, _)) = previous {
        demos.push_step(
            row(rows - 1),
            u32::from(actions[rows - 1]),
            &reached,
            reward,
            terminated,
        );
    }
    Ok(demos)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, states: &str, actions: &str) -> (std::path::PathBuf, std::path::PathBuf) {
        let s = dir.join("states.txt");
        let a = dir.join("actions.txt");
        std::fs::write(&s, states).unwrap();
        std::fs::write(&a, actions).unwrap();
        (s, a)
    }

    fn import(states: &str, actions: &str) -> Result<AgentDemos, DemoError> {
        let dir = tempfile::tempdir().unwrap();
        let (s, a) = write(dir.path(), states, actions);
        import_plain("lava-2", 0, &s, &a, DEFAULT_TOLERANCE)
    }

    fn err(states: &str, actions: &str) -> String {
        import(states, actions).unwrap_err().to_string()
    }

    /// Two episodes of agent 0 of lava-2 (start (0,0), lava on rows and columns 2–7), by hand:
    /// the first goes right, right, up to (1,2) and up into the lava at (2,2); the second is
    /// cut by the demonstrator after one step (stay).
    const STATES: &str = "0 0\n0 1\n0 2\n1 2\n0 0\n";
    const ACTIONS: &str = "1\n1\n2\n2\n4\n";

    #[test]
    fn fixture_imports_with_derived_next_states_rewards_and_ends() {
        let d = import(STATES, ACTIONS).unwrap();
        assert_eq!((d.rows(), d.episodes()), (5, 2));
        assert_eq!(d.episode_rows(0), 0..4);
        let n = 1.0f32 / 9.0;
        assert_eq!(
            &d.states[..8],
            &[0.0, 0.0, 0.0, n, 0.0, 2.0 * n, n, 2.0 * n]
        );
        // s' within the episode is the next row; at its last row, the replay's: lava (2,2).
        assert_eq!(&d.next_states[6..8], &[2.0 * n, 2.0 * n]);
        assert_eq!(&d.next_states[..6], &d.states[2..8]);
        assert_eq!(&d.dones[..4], &[false, false, false, true]);
        assert_eq!(d.episode_returns(), vec![0.0, 0.0]);
        // The second episode: one "stay" at the start, cut short: not done, s' = start.
        assert_eq!(&d.next_states[8..], &[0.0, 0.0]);
        assert!(!d.dones[4]);
        assert_eq!(d.actions, vec![1, 1, 2, 2, 4]);
    }

    #[test]
    fn a_successful_episode_has_the_success_reward() {
        // door-easy green: (2,5) → (2,9) through the gap (0,7) in 8 moves: 10 − 9·8/100.
        let dir = tempfile::tempdir().unwrap();
        let (s, a) = write(
            dir.path(),
            "2 5\n2 6\n1 6\n0 6\n0 7\n0 8\n1 8\n2 8\n",
            "1\n3\n3\n1\n1\n2\n2\n1\n",
        );
        let d = import_plain("door-easy", 1, &s, &a, DEFAULT_TOLERANCE).unwrap();
        assert_eq!(d.episodes(), 1);
        assert!(d.dones[7] && !d.dones[6]);
        assert!((d.episode_returns()[0] - 9.28).abs() < 1e-5);
        assert_eq!(&d.next_states[14..], &[0.5, 1.0]);
    }

    #[test]
    fn returning_to_the_start_within_an_episode_continues_it() {
        let d = import("0 0\n0 1\n0 0\n0 1\n", "1\n0\n1\n1\n").unwrap();
        assert_eq!(d.episodes(), 1);
    }

    #[test]
    fn corrupt_files_are_rejected_naming_file_and_line() {
        // Truncated row.
        let e = err("0 0\n0\n", "1\n1\n");
        assert!(e.contains("states.txt:2") && e.contains("1 values"), "{e}");
        // NaN and a non-number.
        let e = err("0 0\nNaN 1\n", "1\n1\n");
        assert!(
            e.contains("states.txt:2") && e.contains("not finite"),
            "{e}"
        );
        let e = err("0 0\n0 x\n", "1\n1\n");
        assert!(
            e.contains("states.txt:2") && e.contains("not a number"),
            "{e}"
        );
        // Wrong dims.
        let e = err("0 0 0\n", "1\n");
        assert!(e.contains("states.txt:1") && e.contains("3 values"), "{e}");
        // Off-grid and fractional cells.
        let e = err("0 0\n0 10\n", "1\n1\n");
        assert!(
            e.contains("states.txt:2") && e.contains("off the 10x10"),
            "{e}"
        );
        let e = err("0 0\n0 0.5\n", "1\n1\n");
        assert!(
            e.contains("states.txt:2") && e.contains("cell coordinate"),
            "{e}"
        );
        // Action out of range, and not an integer.
        let e = err(STATES, "1\n1\n5\n2\n4\n");
        assert!(
            e.contains("actions.txt:3") && e.contains("out of range"),
            "{e}"
        );
        let e = err(STATES, "1\n1\n-1\n2\n4\n");
        assert!(
            e.contains("actions.txt:3") && e.contains("not an action"),
            "{e}"
        );
        // Mismatched row counts, either way.
        let e = err(STATES, "1\n1\n2\n2\n");
        assert!(
            e.contains("states.txt:5") && e.contains("same number of rows"),
            "{e}"
        );
        let e = err(STATES, "1\n1\n2\n2\n4\n4\n");
        assert!(
            e.contains("actions.txt:6") && e.contains("same number of rows"),
            "{e}"
        );
        // A row that does not follow from the previous one.
        let e = err("0 0\n0 2\n", "1\n1\n");
        assert!(
            e.contains("states.txt:2") && e.contains("does not follow"),
            "{e}"
        );
        // After lava (line 3's move), the next row must be the start.
        let e = err("0 0\n0 1\n0 2\n1 2\n2 2\n", "1\n1\n2\n2\n1\n");
        assert!(
            e.contains("states.txt:5") && e.contains("must be the start"),
            "{e}"
        );
        // Not starting at the start state.
        let e = err("0 1\n", "1\n");
        assert!(
            e.contains("states.txt:1") && e.contains("start state"),
            "{e}"
        );
        // A wall cell (door-easy column 3, row 0).
        let dir = tempfile::tempdir().unwrap();
        let (s, a) = write(dir.path(), "2 0\n0 3\n", "1\n1\n");
        let e = import_plain("door-easy", 0, &s, &a, DEFAULT_TOLERANCE)
            .unwrap_err()
            .to_string();
        assert!(e.contains("states.txt:2") && e.contains("wall"), "{e}");
        // An empty file.
        let e = err("", "");
        assert!(e.contains("no rows"), "{e}");
    }
}
