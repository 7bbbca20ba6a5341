//! The run-directory lock: one process at a time owns a run directory (the `pegmarl train`
//! launcher, or a learner started by hand), so a second learner or launcher cannot truncate
//! its metrics or overwrite its checkpoints.
//!
//! `<run-dir>/run.lock` holds the owner's pid, host, role and start time, under an exclusive
//! advisory lock (`flock`) that the operating system releases when the owner exits, however it
//! exits. A lock file whose lock is free but whose text names an owner is a run that was killed:
//! the next owner takes it over and says so.

use crate::error::LearnerError;
use pegmarl_core::lock_file::{self, LockAttempt};
use pegmarl_core::process;
use std::fs::File;
use std::path::{Path, PathBuf};

/// File name of the lock inside a run directory.
pub const LOCK_FILE: &str = "run.lock";

/// The held lock of a run directory; released (and its text cleared) on drop.
#[derive(Debug)]
pub struct RunDirLock {
    file: File,
    path: PathBuf,
}

impl RunDirLock {
    /// Creates `run_dir` if needed and takes its lock for `role` (e.g. `pegmarl train`,
    /// `learner`). Refused, naming the holder, while another live process holds it.
    pub fn acquire(run_dir: &Path, role: &str) -> Result<RunDirLock, LearnerError> {
        let path = run_dir.join(LOCK_FILE);
        let io = |source| LearnerError::RunDir {
            path: run_dir.to_path_buf(),
            source,
        };
        let (mut file, previous) = match lock_file::try_lock(&path).map_err(io)? {
            LockAttempt::Held { file, previous } => (file, previous),
            LockAttempt::Busy(holder) => {
                return Err(LearnerError::RunDirLocked {
                    path: run_dir.to_path_buf(),
                    holder: describe(&holder),
                });
            }
        };
        if !previous.trim().is_empty() {
            tracing::warn!(
                run_dir = %run_dir.display(),
                previous = %describe(&previous),
                "taking over the run directory from a process that is gone (it was killed or crashed)"
            );
        }
        let text = format!(
            "pid = {}\nhost = {}\nrole = {role}\nstarted_unix_s = {}\n",
            std::process::id(),
            process::host_name(),
            process::unix_seconds() as u64
        );
        lock_file::write_holder(&mut file, &text).map_err(io)?;
        Ok(RunDirLock { file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for RunDirLock {
    fn drop(&mut self) {
        // A cleared file means "ended cleanly"; the OS releases the lock itself.
        let _ = self.file.set_len(0);
    }
}

/// The holder's text on one line: `pid 123 on host h (learner, since 1766361600)`.
fn describe(text: &str) -> String {
    let field = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key)?.trim().strip_prefix('='))
            .map(|v| v.trim().to_owned())
            .unwrap_or_else(|| "?".to_owned())
    };
    if text.trim().is_empty() {
        return "another process (it has not written its name yet)".to_owned();
    }
    format!(
        "pid {} on host {} ({}, since unix time {})",
        field("pid"),
        field("host"),
        field("role"),
        field("started_unix_s")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_naming_the_first_and_a_released_lock_is_taken_again() {
        let dir = tempfile::tempdir().unwrap();
        let first = RunDirLock::acquire(dir.path(), "pegmarl train").unwrap();
        let err = RunDirLock::acquire(dir.path(), "learner")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&format!("pid {}", std::process::id()))
                && err.contains("pegmarl train")
                && err.contains("in use"),
            "{err}"
        );
        drop(first);
        let again = RunDirLock::acquire(dir.path(), "learner").unwrap();
        let text = std::fs::read_to_string(again.path()).unwrap();
        assert!(text.contains("role = learner"), "{text}");
    }

    /// A lock file left by a killed owner (text, no lock) is taken over.
    #[test]
    fn a_dead_owners_lock_file_is_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join(LOCK_FILE),
            "pid = 999999\nhost = gone\nrole = learner\nstarted_unix_s = 1\n",
        )
        .unwrap();
        let lock = RunDirLock::acquire(dir.path(), "pegmarl train").unwrap();
        let text = std::fs::read_to_string(lock.path()).unwrap();
        assert!(
            text.contains(&format!("pid = {}", std::process::id())),
            "{text}"
        );
    }
}
