//! Per-iteration metrics of a run: the row type and the `metrics.csv` / `metrics.jsonl` writers.
//!
//! Columns (DESIGN §7): progress (iteration, env steps, wall time, steps/s), episode outcomes
//! (return, success, collisions), PPO health (losses, entropy, approx-KL, clip fraction, explained
//! variance, gradient norms — averaged over agents), discriminator health (losses, accuracies on
//! policy and expert rows, mean D on policy rows, per agent the fraction of policy rows with
//! `D_φ̄ < 0.5`, mean shaped reward) and the iteration's
//! wall-time breakdown and transport counters.

use crate::tensorboard::{EventFileError, EventWriter};
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The one column table of a metrics row: each entry is a field of [`IterationMetrics`] (with its
/// doc and serde attributes), a CSV column of that name in this order, and its kind — `U` a
/// count, `F` a float (`NaN` when not produced), `O` an optional count, `Ids` actor ids. The
/// struct, [`IterationMetrics::COLUMNS`], [`IterationMetrics::empty`] and the CSV cells are all
/// generated from it, so a column is added in one place.
macro_rules! metrics_columns {
    ($( $(#[$meta:meta])* $name:ident : $ty:ty = $kind:ident ),* $(,)?) => {
        /// One row of `metrics.csv`. Quantities that a mode does not produce (discriminator numbers in
        /// mappo) are `NaN`, written as an empty CSV cell and `null` in JSON lines, and read back from
        /// `null` as `NaN` (the launcher parses the learner's progress lines into this type).
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        pub struct IterationMetrics {
            $( $(#[$meta])* pub $name: $ty, )*
        }

        impl IterationMetrics {
            /// The CSV header, in field order.
            pub const COLUMNS: &'static [&'static str] = &[$(stringify!($name)),*];

            /// A row with every float `NaN` and every count 0, to be filled in.
            pub fn empty(iteration: u64) -> Self {
                IterationMetrics {
                    $( $name: empty_cell!($kind), )*
                }
                .with_iteration(iteration)
            }

            /// Cells in [`Self::COLUMNS`] order.
            fn cells(&self) -> Vec<Cell<'_>> {
                vec![$( cell!($kind, self.$name) ),*]
            }
        }
    };
}

macro_rules! empty_cell {
    (U) => {
        0
    };
    (F) => {
        f64::NAN
    };
    (O) => {
        None
    };
    (Ids) => {
        Vec::new()
    };
}

macro_rules! cell {
    (U, $v:expr) => {
        Cell::U($v)
    };
    (F, $v:expr) => {
        Cell::F($v)
    };
    (O, $v:expr) => {
        Cell::O($v)
    };
    (Ids, $v:expr) => {
        Cell::Ids(&$v)
    };
}

metrics_columns! {
    /// Iteration number, from 1.
    iteration: u64 = U,
    /// Environment steps consumed so far (all actors, all envs).
    env_steps: u64 = U,
    /// Seconds since the run started (resumed runs continue the count).
    #[serde(deserialize_with = "nan_if_null")]
    wall_s: f64 = F,
    /// Mean undiscounted team return of the episodes that ended in this iteration.
    #[serde(deserialize_with = "nan_if_null")]
    mean_return: f64 = F,
    /// Fraction of those episodes that succeeded.
    #[serde(deserialize_with = "nan_if_null")]
    success_rate: f64 = F,
    /// Mean number of collision steps per ended episode.
    #[serde(deserialize_with = "nan_if_null")]
    collisions_per_episode: f64 = F,
    /// Episodes that ended in this iteration.
    episodes: u64 = U,
    /// Environment steps per second over this iteration.
    #[serde(deserialize_with = "nan_if_null")]
    env_steps_per_s: f64 = F,
    /// PPO policy loss.
    #[serde(deserialize_with = "nan_if_null")]
    policy_loss: f64 = F,
    /// PPO value loss.
    #[serde(deserialize_with = "nan_if_null")]
    value_loss: f64 = F,
    /// Policy entropy.
    #[serde(deserialize_with = "nan_if_null")]
    entropy: f64 = F,
    /// Approximate KL between behaviour and updated policy.
    #[serde(deserialize_with = "nan_if_null")]
    approx_kl: f64 = F,
    /// Fraction of clipped ratios.
    #[serde(deserialize_with = "nan_if_null")]
    clip_fraction: f64 = F,
    /// Critic explained variance before the update.
    #[serde(deserialize_with = "nan_if_null")]
    explained_variance: f64 = F,
    /// Policy gradient norm before clipping.
    #[serde(deserialize_with = "nan_if_null")]
    policy_grad_norm: f64 = F,
    /// PPO minibatch steps skipped this iteration, over all agents (non-finite loss or a
    /// gradient norm above `ppo.skip_grad_norm`; parameters unchanged).
    ppo_skipped_steps: u64 = U,
    /// Mean reward PPO optimised (shaped or environment reward).
    #[serde(deserialize_with = "nan_if_null")]
    train_reward_mean: f64 = F,
    /// Behavior-discriminator BCE loss.
    #[serde(deserialize_with = "nan_if_null")]
    disc_behavior_loss: f64 = F,
    /// Transition-discriminator BCE loss.
    #[serde(deserialize_with = "nan_if_null")]
    disc_transition_loss: f64 = F,
    /// Behavior discriminator: accuracy on policy rows.
    #[serde(deserialize_with = "nan_if_null")]
    disc_behavior_acc_policy: f64 = F,
    /// Behavior discriminator: accuracy on demonstration rows.
    #[serde(deserialize_with = "nan_if_null")]
    disc_behavior_acc_expert: f64 = F,
    /// Transition discriminator: accuracy on policy rows.
    #[serde(deserialize_with = "nan_if_null")]
    disc_transition_acc_policy: f64 = F,
    /// Transition discriminator: accuracy on demonstration rows.
    #[serde(deserialize_with = "nan_if_null")]
    disc_transition_acc_expert: f64 = F,
    /// Mean `D_φ` on the iteration's policy rows.
    #[serde(deserialize_with = "nan_if_null")]
    d_behavior_mean: f64 = F,
    /// Mean `D_φ̄` on the iteration's policy rows.
    #[serde(deserialize_with = "nan_if_null")]
    d_transition_mean: f64 = F,
    /// Agent 0: fraction of the iteration's policy rows with `D_φ̄ < 0.5` (pegmarl; the rows
    /// whose behavior reward the transition discriminator cuts by more than half).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    d_transition_below_half_agent0: f64 = F,
    /// Agent 1: as for agent 0 (`NaN` where the scenario has no such agent).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    d_transition_below_half_agent1: f64 = F,
    /// Agent 2: as for agent 0.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    d_transition_below_half_agent2: f64 = F,
    /// Agent 3: as for agent 0.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    d_transition_below_half_agent3: f64 = F,
    /// Agent 4: as for agent 0 (`smax-5m_vs_6m` has 5 agents).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    d_transition_below_half_agent4: f64 = F,
    /// Seconds spent waiting for / collecting rollouts.
    #[serde(deserialize_with = "nan_if_null")]
    rollout_s: f64 = F,
    /// Seconds spent receiving and validating chunks.
    #[serde(deserialize_with = "nan_if_null")]
    transport_s: f64 = F,
    /// Seconds spent in discriminator Update + ShapedReward calls.
    #[serde(deserialize_with = "nan_if_null")]
    discriminator_s: f64 = F,
    /// Seconds spent in GAE + PPO.
    #[serde(deserialize_with = "nan_if_null")]
    ppo_s: f64 = F,
    /// Chunks accepted in this iteration.
    chunks_accepted: u64 = U,
    /// Chunks rejected in this iteration (any reason).
    chunks_rejected: u64 = U,
    /// Of the `actors.count` launched actors, how many fewer delivered chunks to this
    /// iteration (killed, hung, not started, or silent past `transport.actor_timeout_ms`);
    /// their chunks were collected by the others.
    #[serde(default)]
    actors_missing: u64 = U,
    /// Ids of the actors whose chunks this iteration trained on, ascending, an id once per
    /// chunk; one CSV cell with the ids separated by spaces (`0 0 1`).
    #[serde(default)]
    actor_ids: Vec<u32> = Ids,
    /// Environment steps in this iteration's batch (`ppo.buffer_steps` rounded to whole chunks,
    /// however many actors collected them).
    #[serde(default)]
    batch_steps: u64 = U,
    /// Discriminator model version the shaped rewards came from (after this iteration's
    /// Update); empty in mappo. Continues across a restart of the service from its checkpoint.
    #[serde(default)]
    disc_model_version: Option<u64> = O,
}

impl IterationMetrics {
    fn with_iteration(mut self, iteration: u64) -> Self {
        self.iteration = iteration;
        self
    }

    /// Sets the per-agent fractions of policy rows with `D_φ̄ < 0.5` (`NaN` beyond the given
    /// agents).
    pub fn set_transition_below_half(&mut self, per_agent: &[f64]) {
        let at = |a: usize| per_agent.get(a).copied().unwrap_or(f64::NAN);
        self.d_transition_below_half_agent0 = at(0);
        self.d_transition_below_half_agent1 = at(1);
        self.d_transition_below_half_agent2 = at(2);
        self.d_transition_below_half_agent3 = at(3);
        self.d_transition_below_half_agent4 = at(4);
    }

    /// Sets the PPO health columns from an update's statistics (means over agents).
    pub fn set_ppo(&mut self, stats: &crate::ppo::update::UpdateStats) {
        self.policy_loss = f64::from(stats.policy_loss);
        self.value_loss = f64::from(stats.value_loss);
        self.entropy = f64::from(stats.entropy);
        self.approx_kl = f64::from(stats.approx_kl);
        self.clip_fraction = f64::from(stats.clip_fraction);
        self.explained_variance = f64::from(stats.explained_variance);
        self.policy_grad_norm = f64::from(stats.policy_grad_norm);
        self.ppo_skipped_steps = u64::from(stats.skipped_steps);
    }

    /// Sets the discriminator health columns from an iteration's service statistics.
    pub fn set_discriminator(&mut self, d: &crate::discriminator_client::DiscriminatorStats) {
        self.disc_behavior_loss = d.behavior_loss;
        self.disc_transition_loss = d.transition_loss;
        self.disc_behavior_acc_policy = d.behavior_acc_policy;
        self.disc_behavior_acc_expert = d.behavior_acc_expert;
        self.disc_transition_acc_policy = d.transition_acc_policy;
        self.disc_transition_acc_expert = d.transition_acc_expert;
        self.d_behavior_mean = d.d_behavior_mean;
        self.d_transition_mean = d.d_transition_mean;
        self.set_transition_below_half(&d.d_transition_below_half);
        self.disc_model_version = Some(d.model_version);
    }

    /// One CSV line (no newline).
    pub fn to_csv_line(&self) -> String {
        csv_line(&self.cells())
    }
}

// One `d_transition_below_half_agent<i>` column per agent of the largest scenario.
const _: () = assert!(pegmarl_core::env::spec::MAX_SCENARIO_AGENTS == 5);

/// A float that JSON lines hold as `null` when it is `NaN` (serde_json writes non-finite floats
/// as `null` and would not read them back into an `f64`).
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Default of the float columns a row written by an earlier version lacks.
fn nan() -> f64 {
    f64::NAN
}

enum Cell<'a> {
    U(u64),
    F(f64),
    O(Option<u64>),
    Ids(&'a [u32]),
}

/// A row's cells as one CSV line (no newline).
fn csv_line(cells: &[Cell<'_>]) -> String {
    let cells: Vec<String> = cells.iter().map(Cell::to_csv).collect();
    cells.join(",")
}

impl Cell<'_> {
    /// The cell as a TensorBoard scalar: counts and floats (non-finite ones are left out by
    /// the writer); actor ids are not a curve.
    fn as_scalar(&self) -> Option<f64> {
        match *self {
            Cell::U(v) | Cell::O(Some(v)) => Some(v as f64),
            Cell::F(v) => Some(v),
            Cell::O(None) | Cell::Ids(_) => None,
        }
    }

    fn to_csv(&self) -> String {
        match *self {
            Cell::U(v) | Cell::O(Some(v)) => v.to_string(),
            Cell::F(v) if v.is_finite() => format!("{v}"),
            Cell::F(_) | Cell::O(None) => String::new(),
            Cell::Ids(ids) => ids.iter().map(u32::to_string).collect::<Vec<_>>().join(" "),
        }
    }
}

/// Why metrics could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write metrics file {}: {source}", path.display())]
pub struct MetricsError {
    /// The file.
    pub path: PathBuf,
    /// The I/O error.
    pub source: std::io::Error,
}

impl From<EventFileError> for MetricsError {
    fn from(e: EventFileError) -> Self {
        match e {
            EventFileError::Io { path, source } => MetricsError { path, source },
            EventFileError::Corrupt { path, reason, .. } => MetricsError {
                path,
                source: std::io::Error::other(reason),
            },
        }
    }
}

/// Appends rows to `metrics.csv` and `metrics.jsonl` in a run directory, flushing after each row
/// so a killed run keeps every finished iteration. An existing file (a resumed run) is appended
/// to; one written by an earlier version with fewer columns is first rewritten to the current
/// header (its rows keep their values by column name, new columns empty), so every row of the
/// file lines up with its header.
#[derive(Debug)]
pub struct MetricsWriter {
    csv_path: PathBuf,
    csv: BufWriter<File>,
    jsonl_path: PathBuf,
    jsonl: BufWriter<File>,
    /// `tb/`: the same rows as TensorBoard scalars (a new event file per process); `None` with
    /// `tensorboard = false`.
    tensorboard: Option<EventWriter>,
}

/// Directory of a run's TensorBoard event files (`tensorboard --logdir runs` finds it).
pub const TENSORBOARD_DIR: &str = "tb";

impl MetricsWriter {
    /// Opens (or creates) the two files under `run_dir`, and a new event file in its `tb/` when
    /// `tensorboard`.
    pub fn open(run_dir: &Path, tensorboard: bool) -> Result<Self, MetricsError> {
        let csv_path = run_dir.join("metrics.csv");
        let jsonl_path = run_dir.join("metrics.jsonl");
        let open = |path: &Path| {
            OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(|source| MetricsError {
                    path: path.to_path_buf(),
                    source,
                })
        };
        // Before the append handle exists: the upgrade replaces the file.
        upgrade_columns(&csv_path)?;
        let csv_file = open(&csv_path)?;
        let needs_header = csv_file
            .metadata()
            .map_err(|source| MetricsError {
                path: csv_path.clone(),
                source,
            })?
            .len()
            == 0;
        let tensorboard = tensorboard
            .then(|| EventWriter::create(&run_dir.join(TENSORBOARD_DIR)))
            .transpose()?;
        let mut writer = MetricsWriter {
            csv: BufWriter::new(csv_file),
            jsonl: BufWriter::new(open(&jsonl_path)?),
            csv_path,
            jsonl_path,
            tensorboard,
        };
        if needs_header {
            let header = IterationMetrics::COLUMNS.join(",");
            writer.write_csv(&header)?;
        }
        Ok(writer)
    }

    /// Drops the rows after `iteration` from both files of a run directory (missing files are
    /// fine); returns how many CSV rows were dropped. A learner resumed from a checkpoint calls
    /// it first: rows written after that checkpoint (a learner killed between checkpoints)
    /// would otherwise appear twice, once from the lost run and once from the resumed one.
    /// Each file is rewritten to a temporary name and renamed, so a crash leaves either the old
    /// or the new file.
    pub fn truncate_after(run_dir: &Path, iteration: u64) -> Result<usize, MetricsError> {
        let csv_path = run_dir.join("metrics.csv");
        let dropped = rewrite_keeping(&csv_path, |line, index| {
            // Line 0 is the header; a row's first cell is its iteration.
            index == 0
                || line
                    .split(',')
                    .next()
                    .and_then(|cell| cell.parse::<u64>().ok())
                    .is_some_and(|i| i <= iteration)
        })?;
        rewrite_keeping(&run_dir.join("metrics.jsonl"), |line, _| {
            serde_json::from_str::<serde_json::Value>(line)
                .ok()
                .and_then(|row| row["iteration"].as_u64())
                .is_some_and(|i| i <= iteration)
        })?;
        Ok(dropped)
    }

    fn write_csv(&mut self, line: &str) -> Result<(), MetricsError> {
        writeln!(self.csv, "{line}")
            .and_then(|()| self.csv.flush())
            .map_err(|source| MetricsError {
                path: self.csv_path.clone(),
                source,
            })
    }

    /// Appends one row to both files, and to the TensorBoard event file.
    pub fn append(&mut self, row: &IterationMetrics) -> Result<(), MetricsError> {
        let cells = row.cells();
        self.write_csv(&csv_line(&cells))?;
        // serde_json writes non-finite floats as `null`.
        let json = serde_json::to_string(row).expect("metrics rows always serialise");
        writeln!(self.jsonl, "{json}")
            .and_then(|()| self.jsonl.flush())
            .map_err(|source| MetricsError {
                path: self.jsonl_path.clone(),
                source,
            })?;
        // Every numeric column but the step counters, in column order, at the row's env steps.
        let scalars: Vec<(&str, f64)> = IterationMetrics::COLUMNS
            .iter()
            .zip(&cells)
            .filter(|(name, _)| !matches!(**name, "iteration" | "env_steps"))
            .filter_map(|(name, cell)| Some((*name, cell.as_scalar()?)))
            .collect();
        let step = i64::try_from(row.env_steps).unwrap_or(i64::MAX);
        match &mut self.tensorboard {
            Some(tb) => Ok(tb.scalars(step, &scalars)?),
            None => Ok(()),
        }
    }
}

/// Rewrites a `metrics.csv` whose header is not the current one into the current columns,
/// mapping cells by column name (columns it lacks stay empty). A header with a column this
/// version does not know (a file from a newer version) is an error: rewriting would drop it.
/// Whether the file was rewritten.
fn upgrade_columns(path: &Path) -> Result<bool, MetricsError> {
    let error = |source| MetricsError {
        path: path.to_path_buf(),
        source,
    };
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(error(e)),
    };
    let mut lines = text.lines();
    let Some(header) = lines.next() else {
        return Ok(false);
    };
    let current = IterationMetrics::COLUMNS.join(",");
    if header == current {
        return Ok(false);
    }
    let invalid = |msg: String| error(std::io::Error::new(std::io::ErrorKind::InvalidData, msg));
    let old: Vec<&str> = header.split(',').collect();
    let positions: Vec<usize> = old
        .iter()
        .map(|name| {
            IterationMetrics::COLUMNS
                .iter()
                .position(|c| c == name)
                .ok_or_else(|| {
                    invalid(format!(
                        "column `{name}` is not one this version writes; resume it with the version that wrote it"
                    ))
                })
        })
        .collect::<Result<_, _>>()?;
    let mut out = String::with_capacity(text.len() + text.len() / 8);
    out.push_str(&current);
    out.push('\n');
    let mut cells = vec![""; IterationMetrics::COLUMNS.len()];
    for (index, line) in lines.enumerate() {
        let row: Vec<&str> = line.split(',').collect();
        if row.len() != old.len() {
            return Err(invalid(format!(
                "line {}: {} cells, header has {}",
                index + 2,
                row.len(),
                old.len()
            )));
        }
        cells.iter_mut().for_each(|c| *c = "");
        for (cell, &to) in row.iter().zip(&positions) {
            cells[to] = cell;
        }
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    pegmarl_core::atomic_file::write_atomic(path, out.as_bytes()).map_err(|e| error(e.into()))?;
    Ok(true)
}

/// Rewrites `path` with the lines `keep(line, index)` accepts; returns how many it dropped.
fn rewrite_keeping(path: &Path, keep: impl Fn(&str, usize) -> bool) -> Result<usize, MetricsError> {
    let error = |source| MetricsError {
        path: path.to_path_buf(),
        source,
    };
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(error(e)),
    };
    let mut kept = String::with_capacity(text.len());
    let mut dropped = 0;
    for (index, line) in text.lines().enumerate() {
        if keep(line, index) {
            kept.push_str(line);
            kept.push('\n');
        } else {
            dropped += 1;
        }
    }
    if dropped == 0 {
        return Ok(0);
    }
    pegmarl_core::atomic_file::write_atomic(path, kept.as_bytes()).map_err(|e| error(e.into()))?;
    Ok(dropped)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every row also lands in `tb/` as TensorBoard scalars at its env steps, and a resumed
    /// writer starts a second event file next to the first.
    #[test]
    fn rows_are_tensorboard_scalars_at_their_env_steps() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = MetricsWriter::open(dir.path(), true).unwrap();
        for i in 1..=2u64 {
            let mut row = IterationMetrics::empty(i);
            row.env_steps = 4096 * i;
            row.mean_return = 0.5 * i as f64;
            row.chunks_rejected = 0;
            row.set_transition_below_half(&[0.25]);
            w.append(&row).unwrap();
        }
        let events =
            crate::tensorboard::read_events(w.tensorboard.as_ref().unwrap().path()).unwrap();
        assert_eq!(events.len(), 3, "file version, then one event per row");
        for (k, e) in events[1..].iter().enumerate() {
            let i = k as u64 + 1;
            assert_eq!(e.step, (4096 * i) as i64);
            let Some(crate::tensorboard::EventPayload::Summary(s)) = &e.payload else {
                panic!("{e:?}");
            };
            let value = |tag: &str| {
                s.value
                    .iter()
                    .find(|v| v.tag == tag)
                    .and_then(|v| v.simple_value)
            };
            assert_eq!(value("mean_return"), Some(0.5 * i as f32));
            assert_eq!(value("d_transition_below_half_agent0"), Some(0.25));
            assert_eq!(value("chunks_rejected"), Some(0.0), "a zero is a point too");
            // Not produced (NaN) and the step counters are not curves.
            assert_eq!(value("d_transition_below_half_agent1"), None);
            assert_eq!(value("env_steps"), None);
        }
        drop(w);
        drop(MetricsWriter::open(dir.path(), true).unwrap());
        let files = std::fs::read_dir(dir.path().join(TENSORBOARD_DIR))
            .unwrap()
            .count();
        assert_eq!(files, 2, "the reopened writer added a file");
        // tensorboard = false: no event file at all.
        let off = tempfile::tempdir().unwrap();
        let mut w = MetricsWriter::open(off.path(), false).unwrap();
        w.append(&IterationMetrics::empty(1)).unwrap();
        assert!(!off.path().join(TENSORBOARD_DIR).exists());
    }

    #[test]
    fn header_and_cells_line_up() {
        let mut row = IterationMetrics::empty(3);
        row.env_steps = 4096;
        row.mean_return = 8.5;
        row.actor_ids = vec![0, 2];
        row.disc_model_version = Some(7);
        let line = row.to_csv_line();
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), IterationMetrics::COLUMNS.len());
        let col = |name: &str| {
            IterationMetrics::COLUMNS
                .iter()
                .position(|c| *c == name)
                .unwrap()
        };
        assert_eq!(cells[col("iteration")], "3");
        assert_eq!(cells[col("env_steps")], "4096");
        assert_eq!(cells[col("mean_return")], "8.5");
        assert_eq!(cells[col("disc_behavior_loss")], "", "NaN is an empty cell");
        assert_eq!(cells[col("actor_ids")], "0 2");
        assert_eq!(cells[col("disc_model_version")], "7");
        assert_eq!(cells[col("actors_missing")], "0");
    }

    /// The launcher reads the learner's progress lines back into rows: a row with `NaN`s (a
    /// 2-agent pegmarl run has no agent 2, mappo no discriminator) must survive JSON.
    #[test]
    fn rows_with_nan_round_trip_through_json_lines() {
        let mut row = IterationMetrics::empty(4);
        row.env_steps = 8192;
        row.mean_return = 1.5;
        row.set_transition_below_half(&[0.25, 0.75]);
        let json = serde_json::to_string(&row).unwrap();
        assert!(
            json.contains("\"d_transition_below_half_agent2\":null"),
            "{json}"
        );
        let back: IterationMetrics = serde_json::from_str(&json).unwrap();
        assert_eq!((back.env_steps, back.mean_return), (8192, 1.5));
        assert_eq!(back.d_transition_below_half_agent1, 0.75);
        assert!(back.d_transition_below_half_agent2.is_nan() && back.policy_loss.is_nan());
        // A row of an earlier version, without the per-agent columns.
        let old = json.replace(",\"d_transition_below_half_agent4\":null", "");
        let back: IterationMetrics = serde_json::from_str(&old).unwrap();
        assert!(back.d_transition_below_half_agent4.is_nan());
    }

    #[test]
    fn a_file_with_fewer_columns_is_rewritten_to_the_current_header_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        // An earlier layout: a subset of the columns, in another order.
        std::fs::write(
            &path,
            "env_steps,iteration,mean_return\n4096,1,0.5\n8192,2,1.5\n",
        )
        .unwrap();
        let mut w = MetricsWriter::open(dir.path(), true).unwrap();
        w.append(&IterationMetrics::empty(3)).unwrap();
        drop(w);
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], IterationMetrics::COLUMNS.join(","));
        let col = |name: &str| {
            IterationMetrics::COLUMNS
                .iter()
                .position(|c| *c == name)
                .unwrap()
        };
        for (line, (it, steps, ret)) in lines[1..3]
            .iter()
            .zip([("1", "4096", "0.5"), ("2", "8192", "1.5")])
        {
            let cells: Vec<&str> = line.split(',').collect();
            assert_eq!(cells.len(), IterationMetrics::COLUMNS.len());
            assert_eq!(cells[col("iteration")], it);
            assert_eq!(cells[col("env_steps")], steps);
            assert_eq!(cells[col("mean_return")], ret);
            assert_eq!(cells[col("success_rate")], "");
        }
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[3].split(',').count(), IterationMetrics::COLUMNS.len());
        // Opening again changes nothing.
        drop(MetricsWriter::open(dir.path(), true).unwrap());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
    }

    #[test]
    fn a_file_with_an_unknown_column_or_a_ragged_row_is_refused_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        let newer = "iteration,from_the_future\n1,2\n";
        std::fs::write(&path, newer).unwrap();
        let err = MetricsWriter::open(dir.path(), true)
            .unwrap_err()
            .to_string();
        assert!(err.contains("from_the_future"), "{err}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), newer);
        let ragged = "iteration,env_steps\n1,2\n3\n";
        std::fs::write(&path, ragged).unwrap();
        let err = MetricsWriter::open(dir.path(), true)
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 3"), "{err}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), ragged);
    }

    #[test]
    fn writer_appends_with_one_header() {
        let dir = tempfile::tempdir().unwrap();
        for i in 1..=2 {
            let mut w = MetricsWriter::open(dir.path(), true).unwrap();
            w.append(&IterationMetrics::empty(i)).unwrap();
        }
        let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3, "{csv}");
        assert!(lines[0].starts_with("iteration,env_steps,wall_s,mean_return,success_rate"));
        assert!(lines[2].starts_with("2,"));
        let jsonl = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
        let first: serde_json::Value = serde_json::from_str(jsonl.lines().next().unwrap()).unwrap();
        assert_eq!(first["iteration"], 1);
        assert!(first["mean_return"].is_null());
    }

    #[test]
    fn truncate_after_drops_rows_past_the_checkpoint_from_both_files() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = MetricsWriter::open(dir.path(), true).unwrap();
        for i in 1..=5 {
            w.append(&IterationMetrics::empty(i)).unwrap();
        }
        drop(w);
        assert_eq!(MetricsWriter::truncate_after(dir.path(), 3).unwrap(), 2);
        let mut w = MetricsWriter::open(dir.path(), true).unwrap();
        w.append(&IterationMetrics::empty(4)).unwrap();
        let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
        let iterations: Vec<&str> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap())
            .collect();
        assert_eq!(iterations, ["1", "2", "3", "4"], "{csv}");
        assert!(csv.starts_with("iteration,"));
        let jsonl = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
        let json_iterations: Vec<u64> = jsonl
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).unwrap()["iteration"]
                    .as_u64()
                    .unwrap()
            })
            .collect();
        assert_eq!(json_iterations, [1, 2, 3, 4]);
        // Nothing to drop, and no files at all, are both fine.
        assert_eq!(MetricsWriter::truncate_after(dir.path(), 9).unwrap(), 0);
        let empty = tempfile::tempdir().unwrap();
        assert_eq!(MetricsWriter::truncate_after(empty.path(), 0).unwrap(), 0);
    }
}
