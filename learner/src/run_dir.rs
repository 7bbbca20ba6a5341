//! The learner's run directory: `config.toml`, `metrics.csv`/`metrics.jsonl` and
//! `checkpoints/learner.ckpt`, prepared once at start and, on `--resume`, brought back to the
//! checkpoint the run continues from.

use crate::error::LearnerError;
use crate::metrics::MetricsWriter;
use crate::run_lock::RunDirLock;
use crate::trainer::Trainer;
use pegmarl_core::config::{ResumeMismatch, RunConfig};
use std::path::{Path, PathBuf};

/// File name of the learner's checkpoint inside `<run-dir>/checkpoints/`.
pub const CHECKPOINT_FILE: &str = "learner.ckpt";

/// Path of the learner checkpoint in a run directory.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join(CHECKPOINT_FILE)
}

/// Directory of the kept checkpoints (`checkpoint_history = true`) in a run directory.
pub fn history_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join("history")
}

/// Path of the kept checkpoint of `iteration` in a run directory.
pub fn history_checkpoint_path(run_dir: &Path, iteration: u64) -> PathBuf {
    history_dir(run_dir).join(format!("learner-{iteration:08}.ckpt"))
}

/// The kept checkpoints of a run directory as `(iteration, path)`, oldest first (empty without
/// a history).
pub fn history_checkpoints(run_dir: &Path) -> std::io::Result<Vec<(u64, PathBuf)>> {
    let dir = history_dir(run_dir);
    let entries = match std::fs::read_dir(&dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e),
    };
    let mut kept = Vec::new();
    for entry in entries {
        let path = entry?.path();
        let iteration = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("learner-")?.strip_suffix(".ckpt"))
            .and_then(|k| k.parse::<u64>().ok());
        if let Some(k) = iteration {
            kept.push((k, path));
        }
    }
    kept.sort();
    Ok(kept)
}

/// A resumed run is the same run: its own `config.toml` (if written) and `config` may differ
/// only in `total_env_steps`, and only upwards.
fn check_same_run(path: &Path, config: &RunConfig) -> Result<(), LearnerError> {
    let stored = path.join("config.toml");
    if !stored.exists() {
        return Ok(());
    }
    let own = RunConfig::load(&stored).map_err(|e| LearnerError::ResumeConfig {
        path: path.to_path_buf(),
        reason: format!("its config.toml cannot be read: {e}"),
    })?;
    let reason = match own.resume_mismatch(config, &[]) {
        None => return Ok(()),
        Some(ResumeMismatch::Field(d)) => format!(
            "`{}` would change from {} to {}; resume with the run's own config.toml (only total_env_steps may grow, and actors.count and actors.max change; the batch's chunks stay)",
            d.field, d.left, d.right
        ),
        Some(ResumeMismatch::Shorter { own, requested }) => {
            format!("total_env_steps {requested} would shorten the run (it has {own})")
        }
    };
    Err(LearnerError::ResumeConfig {
        path: path.to_path_buf(),
        reason,
    })
}

/// A prepared run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    path: PathBuf,
    checkpoint: PathBuf,
    /// `checkpoint_history`: keep a copy of every checkpoint.
    keep_history: bool,
    /// The directory's lock, unless the process that started this one holds it.
    _lock: Option<std::sync::Arc<RunDirLock>>,
}

impl RunDir {
    /// Takes the directory's lock (unless `locked`: the launcher that started this learner
    /// holds it), creates `path/checkpoints/` and writes the run's `config.toml` (atomically:
    /// actors started with this file may be reading it right now). A directory that already
    /// holds a run is refused unless `resume`; one another live process owns, always.
    pub fn prepare(
        path: &Path,
        trainer: &Trainer,
        resume: bool,
        locked: bool,
    ) -> Result<RunDir, LearnerError> {
        let lock = if locked {
            None
        } else {
            Some(std::sync::Arc::new(RunDirLock::acquire(path, "learner")?))
        };
        if !resume && path.join("metrics.csv").exists() {
            return Err(LearnerError::RunDirInUse {
                path: path.to_path_buf(),
            });
        }
        if resume {
            check_same_run(path, trainer.config())?;
        }
        let io = |source| LearnerError::RunDir {
            path: path.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(path.join("checkpoints")).map_err(io)?;
        let keep_history = trainer.config().checkpoint_history;
        if keep_history {
            std::fs::create_dir_all(history_dir(path)).map_err(io)?;
        }
        trainer
            .config()
            .write_toml(&path.join("config.toml"))
            .map_err(io)?;
        Ok(RunDir {
            path: path.to_path_buf(),
            checkpoint: checkpoint_path(path),
            keep_history,
            _lock: lock,
        })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The learner checkpoint's path.
    pub fn checkpoint(&self) -> &Path {
        &self.checkpoint
    }

    /// Continues a run: restores the trainer from the checkpoint (if one was written) and drops
    /// the metrics rows written after it, so those iterations run again.
    pub fn resume(&self, trainer: &mut Trainer) -> Result<(), LearnerError> {
        if self.checkpoint.exists() {
            trainer.restore_checkpoint(&self.checkpoint)?;
            tracing::info!(
                iteration = trainer.iteration(),
                env_steps = trainer.env_steps(),
                "resumed from checkpoint"
            );
        }
        let dropped = MetricsWriter::truncate_after(&self.path, trainer.iteration())?;
        if dropped > 0 {
            tracing::warn!(
                dropped,
                iteration = trainer.iteration(),
                "metrics rows after the checkpoint dropped; those iterations run again"
            );
        }
        Ok(())
    }

    /// Writes the learner checkpoint and asks the discriminator service to write its own.
    pub fn checkpoint_all(
        &self,
        trainer: &mut Trainer,
        handle: &tokio::runtime::Handle,
    ) -> Result<(), LearnerError> {
        trainer.save_checkpoint(&self.checkpoint)?;
        if self.keep_history {
            let kept = history_checkpoint_path(&self.path, trainer.iteration());
            std::fs::copy(&self.checkpoint, &kept).map_err(|source| LearnerError::RunDir {
                path: kept.clone(),
                source,
            })?;
        }
        handle.block_on(trainer.checkpoint_discriminator());
        Ok(())
    }
}
