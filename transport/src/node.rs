//! The per-process iceoryx2 node, built from [`TransportConfig`], and the run's service names.

use super::Ipc;
use super::chunk::run_id_hash;
use super::error::TransportError;
use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::prelude::{FileName, NodeName, SemanticString, ServiceName, SignalHandlingMode};
use pegmarl_core::config::TransportConfig;

/// Names of the four services of one run (DESIGN §4).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// `pegmarl/<run-id>/trajectories`: chunks, actors → learner.
    pub trajectories: String,
    /// `pegmarl/<run-id>/trajectories/event`: wake-ups for the learner.
    pub trajectories_event: String,
    /// `pegmarl/<run-id>/policy`: flat weights, learner → actors.
    pub policy: String,
    /// `pegmarl/<run-id>/policy/event`: wake-ups for the actors.
    pub policy_event: String,
}

impl ServiceNames {
    /// The names for a run id.
    pub fn for_run(run_id: &str) -> ServiceNames {
        ServiceNames {
            trajectories: format!("pegmarl/{run_id}/trajectories"),
            trajectories_event: format!("pegmarl/{run_id}/trajectories/event"),
            policy: format!("pegmarl/{run_id}/policy"),
            policy_event: format!("pegmarl/{run_id}/policy/event"),
        }
    }
}

/// One process's handle on the transport: the iceoryx2 node plus what every endpoint needs
/// to size and name its services.
///
/// Every endpoint of the process is created from it and borrows nothing from it afterwards,
/// but the node must outlive them (iceoryx2 ties resource cleanup to the node).
#[derive(Debug)]
pub struct TransportNode {
    node: Node<Ipc>,
    config: TransportConfig,
    names: ServiceNames,
    run_id_hash: u64,
    max_actors: usize,
    actor_count: u32,
    dead_nodes_cleaned: u64,
}

impl TransportNode {
    /// Creates the node under the config's `prefix`, then removes what dead nodes of the same
    /// prefix left behind (a killed actor's ports and shared memory).
    ///
    /// `actor_count` is the run's number of actor ids (`actors.max`); services are sized for it plus
    /// `publisher_headroom` so restarted actors can join while their predecessor is cleaned up.
    /// `node_name` shows up in iceoryx2's tooling, e.g. `learner` or `actor-3`.
    pub fn create(
        config: &TransportConfig,
        actor_count: u32,
        node_name: &str,
    ) -> Result<TransportNode, TransportError> {
        config.check()?;
        let names = ServiceNames::for_run(&config.run_id);
        for name in [&names.trajectories, &names.policy] {
            service_name(name)?;
        }
        let iox_config = iceoryx_config(config)?;
        let name = NodeName::new(node_name).map_err(|e| TransportError::InvalidName {
            field: "node_name",
            value: node_name.to_owned(),
            reason: format!("{e:?}"),
        })?;
        // Signals belong to the process (`process::shutdown_signal`); iceoryx2 must not
        // install handlers of its own that would swallow SIGINT/SIGTERM.
        let node = NodeBuilder::new()
            .name(&name)
            .config(&iox_config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| TransportError::Node {
                name: node_name.to_owned(),
                reason: e.to_string(),
            })?;
        let cleanup = node.try_cleanup_dead_nodes();
        if cleanup.cleanups > 0 || cleanup.failed_cleanups > 0 {
            tracing::info!(
                node = node_name,
                prefix = %config.prefix,
                cleaned = cleanup.cleanups,
                failed = cleanup.failed_cleanups,
                "removed resources of dead iceoryx2 nodes"
            );
        }
        Ok(TransportNode {
            node,
            run_id_hash: run_id_hash(&config.run_id),
            config: config.clone(),
            names,
            max_actors: actor_count as usize + config.publisher_headroom,
            actor_count,
            dead_nodes_cleaned: cleanup.cleanups,
        })
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// The transport config the node was created with.
    pub fn config(&self) -> &TransportConfig {
        &self.config
    }

    /// The run's service names.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// [`run_id_hash`] of the run id.
    pub fn run_id_hash(&self) -> u64 {
        self.run_id_hash
    }

    /// The run's number of actor ids (`actors.max`): ids are `0..actor_count`.
    pub fn actor_count(&self) -> u32 {
        self.actor_count
    }

    /// Actor slots every service is sized for: `actors.max + publisher_headroom`.
    pub fn max_actors(&self) -> usize {
        self.max_actors
    }

    /// How many dead nodes this process cleaned up at start.
    pub fn dead_nodes_cleaned(&self) -> u64 {
        self.dead_nodes_cleaned
    }
}

/// Parses a service name, naming it in the error.
pub(crate) fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|e| TransportError::InvalidName {
        field: "service_name",
        value: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// The iceoryx2 config of the domain `config.prefix` names (every file of a run's services and
/// nodes starts with the prefix).
pub(crate) fn iceoryx_config(config: &TransportConfig) -> Result<Config, TransportError> {
    // Every use of iceoryx2 in the project starts here: its log goes into `tracing` first.
    super::iceoryx_log::route_iceoryx2_log();
    let mut iox_config = Config::default();
    iox_config.global.prefix =
        FileName::new(config.prefix.as_bytes()).map_err(|e| TransportError::InvalidName {
            field: "transport.prefix",
            value: config.prefix.clone(),
            reason: format!("{e:?}"),
        })?;
    Ok(iox_config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_are_namespaced_by_run() {
        let n = ServiceNames::for_run("exp-7");
        assert_eq!(n.trajectories, "pegmarl/exp-7/trajectories");
        assert_eq!(n.trajectories_event, "pegmarl/exp-7/trajectories/event");
        assert_eq!(n.policy, "pegmarl/exp-7/policy");
        assert_eq!(n.policy_event, "pegmarl/exp-7/policy/event");
    }

    #[test]
    fn invalid_config_is_rejected_naming_the_field() {
        let config = TransportConfig {
            prefix: "bad/prefix".to_owned(),
            ..TransportConfig::default()
        };
        let err = TransportNode::create(&config, 1, "learner").unwrap_err();
        assert!(err.to_string().contains("transport.prefix"), "{err}");
    }
}
