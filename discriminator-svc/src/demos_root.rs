//! Where `LoadDemonstrations` may read sets by path: only inside `service.demos_root`, and its
//! answers name paths as the client gave them, never the host's absolute paths or OS details
//! beyond what the client needs.

use crate::error::ServiceError;
use pegmarl_core::demo::{AgentDemos, DemoError, read_agent};
use std::path::{Component, Path, PathBuf};

/// A request's `path` resolved inside the demonstrations root.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ResolvedPath {
    /// The path as the client sent it (what answers name).
    pub requested: String,
    /// The root, canonical.
    pub root: PathBuf,
    /// The set's directory, canonical, inside `root`.
    pub dir: PathBuf,
}

/// Resolves a request's `path` against `root`: relative, no `..`, and (after following links)
/// still inside the root; `Err` says which rule failed, in the client's terms.
pub fn resolve(root: Option<&Path>, requested: &str) -> Result<ResolvedPath, ServiceError> {
    let root = root.ok_or(ServiceError::PathLoadsOff)?;
    let refuse = |reason: &str| ServiceError::PathRefused {
        path: requested.to_owned(),
        reason: reason.to_owned(),
    };
    let rel = Path::new(requested);
    if requested.is_empty() {
        return Err(refuse("empty"));
    }
    if rel.is_absolute() || rel.components().any(|c| !matches!(c, Component::Normal(_))) {
        return Err(refuse(
            "must be relative to the demonstrations root, without `..` or `.`",
        ));
    }
    let canonical_root = root
        .canonicalize()
        .map_err(|_| refuse("the demonstrations root is not readable"))?;
    let target =
        canonical_root
            .join(rel)
            .canonicalize()
            .map_err(|_| ServiceError::PathUnreadable {
                path: requested.to_owned(),
                reason: "no such set under the demonstrations root".to_owned(),
                missing: true,
            })?;
    if !target.starts_with(&canonical_root) {
        return Err(refuse("leaves the demonstrations root (through a link)"));
    }
    Ok(ResolvedPath {
        requested: requested.to_owned(),
        root: canonical_root,
        dir: target,
    })
}

/// Reads agent `agent` of a resolved set; a failure names files relative to the root.
pub fn read(path: &ResolvedPath, agent: u32) -> Result<AgentDemos, ServiceError> {
    read_agent(&path.dir, agent).map_err(|e| ServiceError::PathUnreadable {
        path: path.requested.clone(),
        reason: e
            .to_string()
            .replace(&format!("{}/", path.root.display()), ""),
        missing: matches!(e, DemoError::Io { .. }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_stay_inside_the_root() {
        let root = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(root.path().join("sets/a")).unwrap();
        let outside = tempfile::tempdir().unwrap();
        assert!(matches!(
            resolve(None, "sets/a"),
            Err(ServiceError::PathLoadsOff)
        ));
        let ok = resolve(Some(root.path()), "sets/a").unwrap();
        assert!(ok.dir.ends_with("sets/a") && ok.dir.starts_with(&ok.root));
        for bad in ["", "/etc", "../x", "sets/../sets/a", "./sets/a"] {
            let e = resolve(Some(root.path()), bad).unwrap_err();
            assert!(matches!(e, ServiceError::PathRefused { .. }), "{bad}: {e}");
            assert!(
                !e.to_string().contains(&*root.path().to_string_lossy()),
                "{e}"
            );
        }
        std::os::unix::fs::symlink(outside.path(), root.path().join("escape")).unwrap();
        let e = resolve(Some(root.path()), "escape").unwrap_err();
        assert!(
            e.to_string().contains("leaves the demonstrations root"),
            "{e}"
        );
        let e = resolve(Some(root.path()), "sets/none").unwrap_err();
        assert!(
            matches!(e, ServiceError::PathUnreadable { missing: true, .. }),
            "{e}"
        );
    }

    #[test]
    fn read_errors_name_files_relative_to_the_root() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("empty");
        std::fs::create_dir_all(&dir).unwrap();
        let resolved = resolve(Some(root.path()), "empty").unwrap();
        assert_eq!(resolved.dir, dir.canonicalize().unwrap());
        let e = read(&resolved, 0).unwrap_err();
        let text = e.to_string();
        assert!(text.starts_with("path `empty`: "), "{text}");
        assert!(!text.contains(&*root.path().to_string_lossy()), "{text}");
    }
}
