//! Exclusive, advisory OS locks on small text files that name their holder: what the run
//! directory (`run.lock`) and actor ids use so that one live process owns each. The operating
//! system releases a lock when its process exits, however it exits; the text stays behind and
//! tells the next owner whom it replaced.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::Path;

/// The outcome of [`try_lock`].
#[derive(Debug)]
pub enum LockAttempt {
    /// The lock is ours; `previous` is the text an earlier holder left (empty after a clean
    /// release).
    Held {
        /// The open, locked file (the lock lasts as long as it).
        file: File,
        /// What the file said before.
        previous: String,
    },
    /// A live process holds it; its text.
    Busy(String),
}

/// Opens (creating) `path` and tries to lock it exclusively, without waiting.
pub fn try_lock(path: &Path) -> std::io::Result<LockAttempt> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)?;
    let mut text = String::new();
    match file.try_lock() {
        Ok(()) => {
            file.read_to_string(&mut text)?;
            Ok(LockAttempt::Held {
                file,
                previous: text,
            })
        }
        Err(TryLockError::WouldBlock) => {
            // The holder writes its text right after locking; it may not be there yet.
            let _ = file.read_to_string(&mut text);
            Ok(LockAttempt::Busy(text))
        }
        Err(TryLockError::Error(e)) => Err(e),
    }
}

/// Replaces a held lock file's text with `text` (who holds it now).
pub fn write_holder(file: &mut File, text: &str) -> std::io::Result<()> {
    file.set_len(0)?;
    file.rewind()?;
    file.write_all(text.as_bytes())?;
    file.sync_data()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_is_busy_for_a_second_opener_until_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/x.lock");
        let LockAttempt::Held { mut file, previous } = try_lock(&path).unwrap() else {
            panic!("free lock");
        };
        assert_eq!(previous, "");
        write_holder(&mut file, "pid 1").unwrap();
        match try_lock(&path).unwrap() {
            LockAttempt::Busy(text) => assert_eq!(text, "pid 1"),
            other => panic!("{other:?}"),
        }
        drop(file);
        match try_lock(&path).unwrap() {
            LockAttempt::Held { previous, .. } => assert_eq!(previous, "pid 1"),
            other => panic!("{other:?}"),
        }
    }
}
