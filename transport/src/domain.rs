//! Leaving nothing behind in shared memory: once every process of a run (or a test) has ended,
//! [`remove_unused_domain`] removes the resources dead nodes of its prefix left and, when no
//! node of the prefix is alive, the 16-byte global management segment iceoryx2 keeps per
//! prefix (`<prefix>…node.<version>.global_mgmt` in /dev/shm), which no node removes on exit.

use super::Ipc;
use super::error::TransportError;
use super::node::iceoryx_config;
use iceoryx2::node::{Node, NodeState};
use iceoryx2::prelude::CallbackProgression;
use pegmarl_core::config::TransportConfig;
use std::time::Duration;

/// What [`remove_unused_domain`] found and removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DomainCleanup {
    /// Nodes of the prefix still alive (then the global segment is kept).
    pub alive_nodes: u64,
    /// Dead nodes whose resources were removed.
    pub dead_nodes_removed: u64,
    /// Whether the global management segment was removed.
    pub global_segment_removed: bool,
}

/// Removes the dead nodes' resources under `config.prefix` and, if no node of the prefix is
/// alive, its global management segment. Call it only when the run's processes have ended: a
/// node created concurrently with the removal may lose its node-id counter (iceoryx2's rule for
/// removing the segment: no process of the domain running).
pub fn remove_unused_domain(config: &TransportConfig) -> Result<DomainCleanup, TransportError> {
    let iox_config = iceoryx_config(config)?;
    let mut dead = Vec::new();
    let mut cleanup = DomainCleanup::default();
    Node::<Ipc>::list(&iox_config, |state| {
        match state {
            NodeState::Alive(_) | NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                cleanup.alive_nodes += 1;
            }
            NodeState::Dead(view) => dead.push(view),
        }
        CallbackProgression::Continue
    })
    .map_err(|e| domain_error(config, format!("listing its nodes: {e:?}")))?;
    for view in dead {
        if view
            .blocking_remove_stale_resources(Duration::from_millis(100))
            .is_ok()
        {
            cleanup.dead_nodes_removed += 1;
        }
    }
    if cleanup.alive_nodes == 0 {
        // SAFETY: no node of the domain is alive (listed above); the caller guarantees that no
        // process of the run starts one meanwhile.
        cleanup.global_segment_removed =
            unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Ipc>(&iox_config) }
                .map_err(|e| domain_error(config, format!("removing its segment: {e:?}")))?;
    }
    Ok(cleanup)
}

/// What a process of a run started by hand calls when its node is gone: releases the run's
/// shared memory if no node of its prefix is alive any more (the last process out cleans up),
/// and otherwise only the resources of dead nodes. Failures are logged, not returned: the
/// process has finished its work.
pub fn release_if_last(config: &TransportConfig) {
    match remove_unused_domain(config) {
        Ok(c) => tracing::debug!(
            prefix = %config.prefix,
            alive_nodes = c.alive_nodes,
            dead_nodes = c.dead_nodes_removed,
            segment_removed = c.global_segment_removed,
            "released what the run left in shared memory"
        ),
        Err(e) => tracing::warn!(error = %e, "could not release the run's shared memory"),
    }
}

/// Calls [`remove_unused_domain`] when dropped: declared before a test's or a benchmark's
/// nodes, it runs after they are gone (locals drop in reverse order), also when the test fails.
#[derive(Debug)]
pub struct DomainRelease(TransportConfig);

impl DomainRelease {
    /// Releases `config.prefix`'s domain when dropped.
    pub fn new(config: &TransportConfig) -> Self {
        DomainRelease(config.clone())
    }
}

impl Drop for DomainRelease {
    fn drop(&mut self) {
        if let Err(e) = remove_unused_domain(&self.0) {
            tracing::warn!(error = %e, "could not release shared memory");
        }
    }
}

fn domain_error(config: &TransportConfig, reason: String) -> TransportError {
    TransportError::Node {
        name: format!("domain `{}`", config.prefix),
        reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TransportNode;

    /// /dev/shm files whose name starts with `prefix`.
    fn shm_files(prefix: &str) -> Vec<String> {
        std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(prefix))
                    .collect()
            })
            .unwrap_or_default()
    }

    #[test]
    fn an_unused_domain_leaves_nothing_in_shared_memory() {
        let config = TransportConfig {
            prefix: format!("pd{}_cleanup_", std::process::id()),
            run_id: "cleanup".into(),
            ..TransportConfig::default()
        };
        let node = TransportNode::create(&config, 1, "only").unwrap();
        // While a node lives, its domain is kept.
        let kept = remove_unused_domain(&config).unwrap();
        assert_eq!((kept.alive_nodes, kept.global_segment_removed), (1, false));
        assert!(!shm_files(&config.prefix).is_empty());
        drop(node);
        let done = remove_unused_domain(&config).unwrap();
        assert_eq!((done.alive_nodes, done.global_segment_removed), (0, true));
        assert_eq!(shm_files(&config.prefix), Vec::<String>::new());
        // Nothing left to remove the second time.
        let again = remove_unused_domain(&config).unwrap();
        assert!(!again.global_segment_removed);
    }
}
