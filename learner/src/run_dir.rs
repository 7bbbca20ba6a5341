//! The learner's run directory: `config.toml`, `metrics.csv`/`metrics.jsonl` and
//! `checkpoints/learner.ckpt`, prepared once at start and, on `--resume`, brought back to the
//! checkpoint the run continues from.

use crate::error::LearnerError;
use crate::metrics::MetricsWriter;
use crate::trainer::Trainer;
use std::path::{Path, PathBuf};

/// File name of the learner's checkpoint inside `<run-dir>/checkpoints/`.
pub const CHECKPOINT_FILE: &str = "learner.ckpt";

/// Path of the learner checkpoint in a run directory.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join(CHECKPOINT_FILE)
}

/// A prepared run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    path: PathBuf,
    checkpoint: PathBuf,
}

impl RunDir {
    /// Creates `path/checkpoints/` and writes the run's `config.toml` (atomically: actors
    /// started with this file may be reading it right now). A directory that already holds a
    /// run is refused unless `resume`.
    pub fn prepare(path: &Path, trainer: &Trainer, resume: bool) -> Result<RunDir, LearnerError> {
        if !resume && path.join("metrics.csv").exists() {
            return Err(LearnerError::RunDirInUse {
                path: path.to_path_buf(),
            });
        }
        let io = |source| LearnerError::RunDir {
            path: path.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(path.join("checkpoints")).map_err(io)?;
        trainer
            .config()
            .write_toml(&path.join("config.toml"))
            .map_err(io)?;
        Ok(RunDir {
            path: path.to_path_buf(),
            checkpoint: checkpoint_path(path),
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
        handle.block_on(trainer.checkpoint_discriminator());
        Ok(())
    }
}
