//! One live actor per id on a host: actor `i` of a run holds an OS lock on
//! `<temp dir>/pegmarl-actors/<prefix>-<run id>-actor<i>.lock`, so a second actor started with a
//! taken id is refused at once (the first keeps it) instead of joining the run as a "restart"
//! and racing the first for its shares. The lock goes when its actor exits, however it exits,
//! so a restarted actor takes the id again.

use pegmarl_core::config::TransportConfig;
use pegmarl_core::lock_file::{self, LockAttempt};
use std::fs::File;
use std::path::PathBuf;

/// The held id of a live actor.
#[derive(Debug)]
pub struct ActorIdLock {
    _file: File,
    path: PathBuf,
}

/// Why an actor id could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum ActorIdError {
    /// Another live actor of this run on this host has the id.
    #[error(
        "actor id {id} of run `{run_id}` is taken by a live actor ({holder}); start this one with a free --actor-id, or stop the other"
    )]
    Taken {
        /// The id.
        id: u32,
        /// The run id.
        run_id: String,
        /// Who holds it (pid).
        holder: String,
    },
    /// The lock file could not be opened or written.
    #[error("actor id lock {path}: {source}")]
    Io {
        /// The lock file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

impl ActorIdLock {
    /// Takes actor id `id` of the run of `transport` on this host.
    pub fn acquire(transport: &TransportConfig, id: u32) -> Result<ActorIdLock, ActorIdError> {
        let clean = |s: &str| -> String {
            s.chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect()
        };
        let path = std::env::temp_dir().join("pegmarl-actors").join(format!(
            "{}-{}-actor{id}.lock",
            clean(&transport.prefix),
            clean(&transport.run_id)
        ));
        let io = |source| ActorIdError::Io {
            path: path.clone(),
            source,
        };
        let mut file = match lock_file::try_lock(&path).map_err(io)? {
            LockAttempt::Held { file, .. } => file,
            LockAttempt::Busy(holder) => {
                let holder = holder.trim();
                return Err(ActorIdError::Taken {
                    id,
                    run_id: transport.run_id.clone(),
                    holder: if holder.is_empty() {
                        "starting".to_owned()
                    } else {
                        holder.to_owned()
                    },
                });
            }
        };
        lock_file::write_holder(&mut file, &format!("pid {}", std::process::id())).map_err(io)?;
        Ok(ActorIdLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_taken_id_is_refused_naming_the_holder_and_freed_when_its_actor_goes() {
        let transport = TransportConfig {
            prefix: format!("idlock{}_", std::process::id()),
            run_id: "r1".to_owned(),
            ..TransportConfig::default()
        };
        let first = ActorIdLock::acquire(&transport, 0).unwrap();
        let err = ActorIdLock::acquire(&transport, 0).unwrap_err().to_string();
        assert!(
            err.contains("actor id 0 of run `r1` is taken")
                && err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        // Another id, or another run, is free.
        let other = ActorIdLock::acquire(&transport, 1).unwrap();
        let other_run = TransportConfig {
            run_id: "r2".to_owned(),
            ..transport.clone()
        };
        let other_run_lock = ActorIdLock::acquire(&other_run, 0).unwrap();
        drop(first);
        let again = ActorIdLock::acquire(&transport, 0).unwrap();
        for lock in [&other, &other_run_lock, &again] {
            assert!(lock.path().exists());
        }
    }
}
