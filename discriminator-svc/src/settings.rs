//! What the service is configured with: the service's part of a run config.

use pegmarl_core::config::{DiscriminatorConfig, RunConfig, ServiceConfig};
use pegmarl_core::mode::Mode;

/// Everything the service is configured with.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceSettings {
    /// Scenario the demonstrations belong to.
    pub scenario: String,
    /// Algorithm mode: which shaped reward `ShapedReward` returns.
    pub mode: Mode,
    /// Master seed: network init and demonstration sampling derive from it.
    pub seed: u64,
    /// Networks, training and reward shaping.
    pub discriminator: DiscriminatorConfig,
    /// Network settings and limits.
    pub service: ServiceConfig,
}

impl ServiceSettings {
    /// The service's part of a run config.
    pub fn from_run_config(c: &RunConfig) -> Self {
        ServiceSettings {
            scenario: c.scenario.clone(),
            mode: c.mode,
            seed: c.seed,
            discriminator: c.discriminator.clone(),
            service: c.service.clone(),
        }
    }
}
