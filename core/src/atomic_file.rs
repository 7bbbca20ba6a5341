//! Whole-file writes that readers never see half-done: a temporary file in the same directory,
//! written and fsynced, then renamed over the target (and the directory fsynced).
//!
//! Several processes of a run read files another one writes (the launcher and the learner write
//! `config.toml` while actors start up and read it); a plain `std::fs::write` truncates first,
//! and a reader in that window reads an empty or partial file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A failed atomic write: which step failed, on which file.
#[derive(Debug, thiserror::Error)]
#[error("{step} {}: {source}", path.display())]
pub struct WriteError {
    /// The step: `choosing temporary file`, `creating temporary file`, `writing temporary
    /// file`, `syncing temporary file`, `renaming temporary file` or `syncing directory`.
    pub step: &'static str,
    /// The file (or directory) the step worked on.
    pub path: PathBuf,
    /// The I/O error.
    pub source: std::io::Error,
}

impl From<WriteError> for std::io::Error {
    fn from(e: WriteError) -> Self {
        std::io::Error::new(e.source.kind(), e.to_string())
    }
}

/// Replaces `path` with `contents` atomically: a concurrent reader sees the old file or the new
/// one, never a mix; after a crash the file is one or the other.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), WriteError> {
    replace(path, false, |file| file.write_all(contents))
}

/// [`write_atomic`] for contents produced piece by piece (a large CSV): `write` writes them
/// through a buffered writer on the temporary file; an error it returns fails the write at
/// the `writing temporary file` step and leaves `path` as it was.
pub fn write_atomic_streamed(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<&mut File>) -> std::io::Result<()>,
) -> Result<(), WriteError> {
    replace(path, false, |file| {
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        w.flush()
    })
}

/// Writes a listener's bound address as one line, `ip:port`, atomically (a script polling for
/// the file never reads half a line): the discriminator's `--addr-file` and the learner's
/// `--grpc-addr-file`.
pub fn write_addr_file(path: &Path, addr: std::net::SocketAddr) -> Result<(), WriteError> {
    write_atomic(path, format!("{addr}\n").as_bytes())
}

/// [`write_atomic`] for a file that holds a secret: on Unix it is created readable and
/// writable by its owner only (mode 0600), whatever the umask, and keeps that mode after the
/// rename.
pub fn write_atomic_private(path: &Path, contents: &[u8]) -> Result<(), WriteError> {
    replace(path, true, |file| file.write_all(contents))
}

fn create_temp(temp: &Path, private: bool) -> std::io::Result<File> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    if private {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    #[cfg(not(unix))]
    let _ = private;
    let file = options.open(temp)?;
    // The mode above applies only to a file the call creates; a leftover temporary of the same
    // name keeps its own, so set it on the open file as well.
    #[cfg(unix)]
    if private {
        use std::os::unix::fs::PermissionsExt;
        file.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    }
    Ok(file)
}

/// The one implementation: temporary file, `write`, fsync, rename, directory fsync.
fn replace(
    path: &Path,
    private: bool,
    write: impl FnOnce(&mut File) -> std::io::Result<()>,
) -> Result<(), WriteError> {
    let fail = |step: &'static str, p: &Path| {
        let path = p.to_path_buf();
        move |source| WriteError { step, path, source }
    };
    let name = path.file_name().ok_or_else(|| WriteError {
        step: "choosing temporary file",
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "path has no file name"),
    })?;
    let temp = path.with_file_name(format!(
        ".{}.tmp-{}-{}",
        name.to_string_lossy(),
        std::process::id(),
        TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let written = (|| {
        let mut file =
            create_temp(&temp, private).map_err(fail("creating temporary file", &temp))?;
        write(&mut file).map_err(fail("writing temporary file", &temp))?;
        file.sync_all()
            .map_err(fail("syncing temporary file", &temp))?;
        drop(file);
        std::fs::rename(&temp, path).map_err(fail("renaming temporary file", path))
    })();
    if written.is_err() {
        // Best effort: the temporary file is garbage either way, and the first error matters.
        let _ = std::fs::remove_file(&temp);
        return written;
    }
    // The rename is durable only once the directory entry is on disk.
    #[cfg(unix)]
    {
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(fail("syncing directory", dir))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary_behind() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.toml");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("config.toml")]);
    }

    #[cfg(unix)]
    #[test]
    fn a_private_file_is_readable_by_its_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.toml");
        // Over a world-readable file of the same name, too.
        write_atomic(&path, b"public").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        write_atomic_private(&path, b"secret").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"secret");
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "{mode:o}");
    }

    #[test]
    fn a_reader_never_sees_a_partial_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.toml");
        let a = vec![b'a'; 64 << 10];
        let b = vec![b'b'; 64 << 10];
        write_atomic(&path, &a).unwrap();
        let stop = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            s.spawn(|| {
                for i in 0..200 {
                    write_atomic(&path, if i % 2 == 0 { &b } else { &a }).unwrap();
                }
                stop.store(true, Ordering::Relaxed);
            });
            while !stop.load(Ordering::Relaxed) {
                let read = std::fs::read(&path).unwrap();
                assert!(read == a || read == b, "read {} bytes of a mix", read.len());
            }
        });
    }

    #[test]
    fn a_streamed_write_lands_whole_and_a_failed_one_leaves_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("agent0.csv");
        write_atomic_streamed(&path, |w| {
            for i in 0..10_000 {
                writeln!(w, "{i}")?;
            }
            Ok(())
        })
        .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 10_000);
        assert_eq!(text.lines().last(), Some("9999"));
        let err = write_atomic_streamed(&path, |w| {
            writeln!(w, "partial")?;
            Err(std::io::Error::other("row 3 out of range"))
        })
        .unwrap_err();
        assert_eq!(err.step, "writing temporary file");
        assert!(err.to_string().contains("row 3 out of range"), "{err}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), text);
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("agent0.csv")]);
    }

    #[test]
    fn an_unwritable_directory_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing").join("config.toml");
        let err = write_atomic(&path, b"x").unwrap_err();
        assert_eq!(err.step, "creating temporary file");
        assert!(err.to_string().contains("missing"), "{err}");
    }
}
