//! Import of the plain demonstration format (DESIGN §6; the authors' release): per agent a
//! states file (space-separated numbers, one row a step) and an actions file (one integer a
//! row).
//!
//! - **States.** Gridworld: two integers, the cell `(i, j)` (row, column), converted to the
//!   personal view `(i/(rows−1), j/(cols−1))`; the cell must be on the grid and not a wall.
//!   coopnav-wall: the 8 numbers of the personal view (own velocity, own position, both
//!   landmarks relative to self) as they are.
//! - **Actions.** Integers in `[0, 5)` (DESIGN §2 ids).
//! - **Episodes.** The actions are replayed in the agent's personalized MDP (deterministic with
//!   one agent, [`super::replay`]). The first row, and the row after every replayed episode
//!   that ended (goal, lava, time limit), must be a *start state* and begins an episode; the
//!   replay starts from exactly that row ([`Replayer::start_at`]). Every other row must be the
//!   replayed successor of the previous one (within `tolerance` per value).
//!   - Gridworld: the start state is the agent's fixed start. A row equal to it that is not the
//!     replayed successor also begins an episode (the demonstrator cut the previous one short);
//!     one that *is* the successor (the agent walked back to its start) continues it.
//!   - coopnav-wall: a start state is any state at rest inside the start region (the fixed
//!     start ± `env.coopnav.personal.start_noise` per axis, plus `tolerance`) whose landmark
//!     values match its position. Episodes have a fixed length — [`PlainImport::episode_steps`],
//!     by default the personalized MDP's own (25) — and split by length only: a start-region
//!     row in mid-episode is an error like any row that does not follow, and so is a file that
//!     ends inside an episode.
//! - **What is derived.** `s'` of a row is the next row's state within an episode. At the last
//!   row of an episode — the row before a new episode begins, or the file's last row — `s'` is
//!   the state the replay reached with that row's action (exact: the MDP is deterministic).
//!   `reward` and `done` of every row are the replayed step's (`done` only where the episode
//!   terminated; an episode cut by the demonstrator or the time limit has `done = 0`), so the
//!   stored returns are returns in the personalized MDP.
//!
//! Errors name the file and the 1-based line: a non-number, NaN or infinite value, a row with
//! the wrong number of values (a truncated line), a non-integer or off-grid cell, an action out
//! of range, a row that does not follow from the previous one, a row that must be a start
//! state and is not (saying why: moving, outside the start region, landmark values off), a file
//! that ends inside a fixed-length episode, and row counts that differ between the two files
//! (at the first line without a counterpart). Blank lines are not allowed, except one trailing
//! newline at the end of a file.
//!
//! [`write_plain`] writes a set in this format (the fixture of the import tests is made so).

use super::replay::Replayer;
use super::{AgentDemos, DemoError};
use crate::config::EnvConfig;
use crate::env::grid::GridLayout;
use crate::env::registry::{Scenario, resolve_with};
use crate::env::{EnvError, ScenarioKind, ScenarioSpec, scenario_spec_with};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;

pub use super::replay::DEFAULT_TOLERANCE;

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
    deviation(a, b) <= tolerance
}

/// Largest difference per value.
fn deviation(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// How [`import_plain`] reads and checks the files.
#[derive(Debug, Clone, PartialEq)]
pub struct PlainImport {
    /// Largest difference per value between a row and the replayed state (and, for a row that
    /// begins an episode, between it and a start state). Default [`DEFAULT_TOLERANCE`].
    pub tolerance: f32,
    /// Continuous scenarios: steps of every episode, which sets where episodes split; `None`
    /// takes the personalized MDP's own length (`env.coopnav.personal.episode_steps`, 25).
    /// Gridworld episodes end where the replay ends them, so there it must be `None`.
    /// Default `None`.
    pub episode_steps: Option<u32>,
    /// Settings of the personalized MDP the rows are replayed in (coopnav: task, start region).
    /// Default [`EnvConfig::default`].
    pub env: EnvConfig,
}

impl Default for PlainImport {
    fn default() -> Self {
        PlainImport {
            tolerance: DEFAULT_TOLERANCE,
            episode_steps: None,
            env: EnvConfig::default(),
        }
    }
}

impl PlainImport {
    /// The settings the personalized MDP is built with: `env`, with `episode_steps` applied.
    fn replay_env(&self, spec: &ScenarioSpec) -> Result<EnvConfig, EnvError> {
        let mut env = self.env.clone();
        match (self.episode_steps, spec.kind) {
            (None, _) => {}
            (Some(_), ScenarioKind::Grid { .. }) => {
                return Err(EnvError::Setting {
                    field: "episode_steps",
                    reason: format!(
                        "{} is a gridworld: its episodes end where the replay ends them (goal, lava, the {}-step limit)",
                        spec.name, spec.episode_limit
                    ),
                });
            }
            (Some(0), ScenarioKind::Continuous) => {
                return Err(EnvError::Setting {
                    field: "episode_steps",
                    reason: "must be at least 1".to_owned(),
                });
            }
            (Some(n), ScenarioKind::Continuous) => env.coopnav.personal.episode_steps = n,
            (Some(_), ScenarioKind::Combat) => {
                return Err(EnvError::Setting {
                    field: "episode_steps",
                    reason: format!("{} has no personalized MDPs to import into", spec.name),
                });
            }
        }
        Ok(env)
    }
}

/// The replayed step of a row: the state reached, its reward, and how the episode stands.
struct Replayed {
    reached: Vec<f32>,
    reward: f32,
    terminated: bool,
    ended: bool,
}

/// One agent's imported demonstrations and how closely the files follow the replay.
#[derive(Debug, Clone, PartialEq)]
pub struct Imported {
    /// The rows, episodes, derived `s'`, rewards and `done`.
    pub demos: AgentDemos,
    /// Largest difference of any value between a row that continues an episode and the state
    /// the replay reached there (at most the tolerance; 0 for a file of this project's own
    /// float32 states).
    pub max_deviation: f32,
}

/// Imports agent `agent` of the joint scenario `scenario` from a plain states file and actions
/// file (module docs), checking every row against a replay in the agent's personalized MDP.
pub fn import_plain(
    scenario: &str,
    agent: usize,
    states_path: &Path,
    actions_path: &Path,
    settings: &PlainImport,
) -> Result<Imported, DemoError> {
    let joint = scenario_spec_with(scenario, &settings.env)?;
    let permdp = format!("{}:agent{agent}", joint.name);
    let env = settings.replay_env(&scenario_spec_with(&permdp, &settings.env)?)?;
    let spec = scenario_spec_with(&permdp, &env)?;
    let format = match resolve_with(&permdp, &env)? {
        Scenario::Grid { layout, .. } => StateFormat::Cells(layout),
        Scenario::CoopNav { .. } => StateFormat::Raw(spec.personal_dim),
        Scenario::Smax { layout, .. } => return Err(layout.no_personalized_mdp(&permdp).into()),
    };
    let states = parse_states(states_path, &format)?;
    let actions = parse_actions(actions_path, spec.num_actions)?;
    check_row_counts(
        states_path,
        actions_path,
        states.len() / spec.personal_dim,
        &actions,
    )?;
    let source = format!(
        "import states={} actions={}",
        states_path.display(),
        actions_path.display()
    );
    let mut demos = AgentDemos::new(
        &joint.name,
        agent as u32,
        spec.personal_dim,
        spec.num_actions as u32,
        &source,
    );
    let mut replayer = Replayer::with_env(&permdp, &env)?;
    let rows = Rows {
        path: states_path,
        states: &states,
        actions: &actions,
        dim: spec.personal_dim,
        tolerance: settings.tolerance,
    };
    let max_deviation = replay_rows(&rows, &mut replayer, &mut demos)?;
    Ok(Imported {
        demos,
        max_deviation,
    })
}

/// Both files must have the same number of rows, and at least one.
fn check_row_counts(
    states_path: &Path,
    actions_path: &Path,
    rows: usize,
    actions: &[u8],
) -> Result<(), DemoError> {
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
    Ok(())
}

/// The parsed rows of one agent.
struct Rows<'a> {
    path: &'a Path,
    states: &'a [f32],
    actions: &'a [u8],
    dim: usize,
    tolerance: f32,
}

impl Rows<'_> {
    fn len(&self) -> usize {
        self.actions.len()
    }

    fn state(&self, r: usize) -> &[f32] {
        &self.states[r * self.dim..(r + 1) * self.dim]
    }

    /// An error at row `r` (0-based) of the states file.
    fn invalid(&self, r: usize, reason: String) -> DemoError {
        DemoError::invalid(self.path, Some(r as u64 + 1), reason)
    }
}

/// Splits `rows` into episodes while replaying them (module docs) and appends them to `demos`;
/// returns the largest deviation of a continuing row from the replayed state.
fn replay_rows(
    rows: &Rows<'_>,
    replayer: &mut Replayer,
    demos: &mut AgentDemos,
) -> Result<f32, DemoError> {
    let permdp = replayer.spec().name.clone();
    let limit = replayer.spec().episode_limit;
    // Gridworld: a demonstrator may cut an episode short and return to the (one) start state;
    // a continuous start region is a box, so there episodes split by length only.
    let fixed_start = match replayer.spec().kind {
        ScenarioKind::Grid { .. } => Some(replayer.state().to_vec()),
        ScenarioKind::Continuous | ScenarioKind::Combat => None,
    };
    let mut previous: Option<Replayed> = None;
    let mut max_deviation = 0.0f32;
    for r in 0..rows.len() {
        let state = rows.state(r);
        let begins = match &previous {
            None => true,
            Some(p) if p.ended => true,
            Some(p) if close(state, &p.reached, rows.tolerance) => false,
            Some(_)
                if fixed_start
                    .as_ref()
                    .is_some_and(|s| close(state, s, rows.tolerance)) =>
            {
                true
            }
            Some(p) => {
                return Err(rows.invalid(
                    r,
                    format!(
                        "state {state:?} does not follow from line {}'s state with action {} in {permdp}: expected {:?}",
                        r,
                        rows.actions[r - 1],
                        p.reached
                    ),
                ));
            }
        };
        if let Some(p) = previous.take() {
            if !begins {
                max_deviation = max_deviation.max(deviation(state, &p.reached));
            }
            let next = if begins { p.reached.as_slice() } else { state };
            let a = u32::from(rows.actions[r - 1]);
            demos.push_step(rows.state(r - 1), a, next, p.reward, p.terminated);
        }
        if begins {
            replayer.start_at(state, rows.tolerance).map_err(|e| {
                let why = if r == 0 {
                    "the first row must be a start state".to_owned()
                } else {
                    format!(
                        "the episode ended at line {r} in {permdp} (goal, lava or the {limit}-step limit), so this row must be a start state"
                    )
                };
                rows.invalid(r, format!("{why}: {e}"))
            })?;
            demos.begin_episode();
        }
        let step = replayer.step(rows.actions[r])?;
        previous = Some(Replayed {
            reached: replayer.next_state().to_vec(),
            reward: step.reward,
            terminated: step.terminated,
            ended: step.terminated || step.truncated,
        });
    }
    let last = rows.len() - 1;
    let p = previous.expect("at least one row");
    if fixed_start.is_none() && !p.ended {
        let done = last + 1 - demos.episode_rows(demos.episodes() - 1).start;
        return Err(rows.invalid(
            last,
            format!("the file ends {done} rows into an episode; episodes in {permdp} have {limit} steps (episode_steps)"),
        ));
    }
    let a = u32::from(rows.actions[last]);
    demos.push_step(rows.state(last), a, &p.reached, p.reward, p.terminated);
    Ok(max_deviation)
}

/// Writes `demos` (personal-view rows of `scenario`'s agent) in the plain format: per row the
/// state (gridworld: the cell's row and column; coopnav: the personal view, each `f32` in its
/// shortest exact form) and the action. The format has no place for an episode's last `s'`
/// nor for rewards and `done`: [`import_plain`] derives them by replay, so writing then
/// importing a set collected in the personalized MDP gives it back.
pub fn write_plain(
    demos: &AgentDemos,
    states_path: &Path,
    actions_path: &Path,
) -> Result<(), DemoError> {
    let permdp = format!("{}:agent{}", demos.scenario, demos.agent);
    let layout = match resolve_with(&permdp, &EnvConfig::default())? {
        Scenario::Grid { layout, .. } => Some(layout),
        Scenario::CoopNav { .. } => None,
        Scenario::Smax { layout, .. } => return Err(layout.no_personalized_mdp(&permdp).into()),
    };
    let p = demos.personal_dim;
    let mut lines = Vec::with_capacity(demos.rows());
    for state in demos.states.chunks_exact(p) {
        let line = match &layout {
            Some(layout) => {
                let (i, j) = layout.from_personal(state)?;
                format!("{i} {j}")
            }
            None => state
                .iter()
                .map(f32::to_string)
                .collect::<Vec<_>>()
                .join(" "),
        };
        lines.push(line);
    }
    super::format::write_atomically(states_path, |w| {
        lines.iter().try_for_each(|l| writeln!(w, "{l}"))
    })?;
    super::format::write_atomically(actions_path, |w| {
        demos.actions.iter().try_for_each(|a| writeln!(w, "{a}"))
    })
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
        import_plain("lava-2", 0, &s, &a, &PlainImport::default()).map(|i| i.demos)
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
        let d = import_plain("door-easy", 1, &s, &a, &PlainImport::default())
            .unwrap()
            .demos;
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
            e.contains("states.txt:5") && e.contains("must be a start state"),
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
        let e = import_plain("door-easy", 0, &s, &a, &PlainImport::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("states.txt:2") && e.contains("wall"), "{e}");
        // An empty file.
        let e = err("", "");
        assert!(e.contains("no rows"), "{e}");
    }
}
