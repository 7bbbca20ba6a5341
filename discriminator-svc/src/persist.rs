//! Checkpoints of the service: every agent's two networks with their Adam state, the model
//! version and the iteration, so that a restarted service answers bit-identically and resumes
//! training where it stopped.
//!
//! The file is a `pegmarl_core::checkpoint` file (versioned, checksummed, written atomically) of
//! kind `discriminator` whose version is the model version. Sections `agent<i>.behavior` and
//! `agent<i>.transition` hold the networks, `agent<i>.behavior.adam.{m,v}` and
//! `agent<i>.transition.adam.{m,v}` their optimisers; the metadata JSON holds the scenario, mode,
//! iteration and each agent's layout, checked against the running service on restore.

use crate::error::ServiceError;
use crate::model::{AgentLayout, AgentTrainer, DiscriminatorPair, NetTrainer};
use crate::settings::ServiceSettings;
use crate::state::Training;
use pegmarl_core::checkpoint::{Checkpoint, CheckpointError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// File name of the checkpoint inside the checkpoint directory.
pub const FILE_NAME: &str = "discriminator.ckpt";
/// Where `pegmarl train` keeps the service's checkpoint directory inside a run directory.
pub fn run_checkpoint_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join("discriminator")
}

/// The checkpoint's `kind`.
const KIND: &str = "discriminator";

#[derive(Debug, Serialize, Deserialize)]
struct Meta {
    scenario: String,
    mode: String,
    iteration: u64,
    agents: Vec<LayoutMeta>,
}

#[derive(Debug, Serialize, Deserialize)]
struct LayoutMeta {
    personal_dim: usize,
    num_actions: usize,
}

/// State read back from a checkpoint.
#[derive(Debug)]
pub struct Restored {
    /// Per agent, its trainer.
    pub agents: Vec<AgentTrainer>,
    /// Model version.
    pub version: u64,
    /// Updates applied.
    pub iteration: u64,
}

fn err(path: &Path, reason: impl Into<String>) -> ServiceError {
    ServiceError::Checkpoint {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

fn from_core(e: CheckpointError) -> ServiceError {
    ServiceError::from(e)
}

const NETS: [(&str, bool); 2] = [("behavior", false), ("transition", true)];

/// The training state as a checkpoint.
pub fn encode(settings: &ServiceSettings, training: &Training) -> Result<Checkpoint, ServiceError> {
    let meta = Meta {
        scenario: settings.scenario.clone(),
        mode: settings.mode.to_string(),
        iteration: training.iteration,
        agents: training
            .agents
            .iter()
            .map(|a| LayoutMeta {
                personal_dim: a.layout.personal_dim,
                num_actions: a.layout.num_actions,
            })
            .collect(),
    };
    let meta = serde_json::to_string(&meta).expect("checkpoint metadata always serialises");
    let mut ckpt = Checkpoint::new(KIND, training.version, meta);
    for (i, a) in training.agents.iter().enumerate() {
        for ((name, _), net) in NETS.iter().zip([&a.behavior, &a.transition]) {
            ckpt.insert_mlp(format!("agent{i}.{name}"), &net.net)
                .map_err(from_core)?;
            ckpt.insert_adam(&format!("agent{i}.{name}.adam"), &net.adam)
                .map_err(from_core)?;
        }
    }
    Ok(ckpt)
}

/// Restores the training state from a checkpoint, checking it against the service's agents and
/// network config.
pub fn decode(
    ckpt: &Checkpoint,
    settings: &ServiceSettings,
    layouts: &[AgentLayout],
) -> Result<Restored, ServiceError> {
    let path = ckpt.origin();
    if ckpt.kind != KIND {
        return Err(err(
            path,
            format!("kind `{}`, expected `{KIND}`", ckpt.kind),
        ));
    }
    let meta: Meta =
        serde_json::from_str(&ckpt.meta).map_err(|e| err(path, format!("metadata: {e}")))?;
    if meta.scenario != settings.scenario {
        return Err(err(
            path,
            format!(
                "written for scenario `{}`, the service runs `{}`",
                meta.scenario, settings.scenario
            ),
        ));
    }
    if meta.agents.len() != layouts.len() {
        return Err(err(
            path,
            format!(
                "holds {} agents, the demonstrations {}",
                meta.agents.len(),
                layouts.len()
            ),
        ));
    }
    let cfg = &settings.discriminator;
    let mut agents = Vec::with_capacity(layouts.len());
    for (i, (m, layout)) in meta.agents.iter().zip(layouts).enumerate() {
        if m.personal_dim != layout.personal_dim || m.num_actions != layout.num_actions {
            return Err(err(
                path,
                format!(
                    "agent {i} has personal_dim = {}, num_actions = {}; the demonstrations have {}, {}",
                    m.personal_dim, m.num_actions, layout.personal_dim, layout.num_actions
                ),
            ));
        }
        let (spec_b, spec_t) = DiscriminatorPair::specs(layout, cfg);
        let mut nets = Vec::with_capacity(2);
        for ((name, with_next), spec) in NETS.iter().zip([spec_b, spec_t]) {
            let net = ckpt.mlp(&format!("agent{i}.{name}"), &spec).map_err(|e| {
                err(path, format!("agent {i} {name}: {e} (network shapes differ from discriminator.hidden / activation?)"))
            })?;
            let mut adam = ckpt
                .adam(&format!("agent{i}.{name}.adam"), net.num_params())
                .map_err(from_core)?;
            // The configured learning rate applies to the resumed run.
            adam.set_lr(cfg.lr as f32);
            nets.push(NetTrainer::new(net, adam, *with_next));
        }
        let transition = nets.pop().expect("two nets");
        let behavior = nets.pop().expect("two nets");
        agents.push(AgentTrainer::from_parts(*layout, behavior, transition));
    }
    Ok(Restored {
        agents,
        version: ckpt.version,
        iteration: meta.iteration,
    })
}

/// Writes the checkpoint into `dir` (created if missing) atomically; returns its path.
pub fn write(
    dir: &Path,
    settings: &ServiceSettings,
    training: &Training,
) -> Result<PathBuf, ServiceError> {
    std::fs::create_dir_all(dir).map_err(|e| err(dir, format!("create directory: {e}")))?;
    let path = dir.join(FILE_NAME);
    encode(settings, training)?
        .write_atomic(&path)
        .map_err(from_core)?;
    Ok(path)
}

/// Reads the checkpoint in `dir` if there is one.
pub fn read_if_present(
    dir: &Path,
    settings: &ServiceSettings,
    layouts: &[AgentLayout],
) -> Result<Option<Restored>, ServiceError> {
    let path = dir.join(FILE_NAME);
    if !path.exists() {
        return Ok(None);
    }
    let ckpt = Checkpoint::read(&path).map_err(from_core)?;
    decode(&ckpt, settings, layouts).map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::InputEncoding;
    use pegmarl_core::config::RunConfig;
    use rand::SeedableRng;
    use std::sync::Arc;

    fn training(settings: &ServiceSettings, layouts: &[AgentLayout]) -> Training {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1);
        let agents = layouts
            .iter()
            .map(|l| {
                let pair = DiscriminatorPair::new(l, &settings.discriminator, &mut rng);
                let mut t = AgentTrainer::new(*l, pair, &settings.discriminator);
                // Non-trivial optimiser state.
                let g = vec![0.5; t.behavior.net.num_params()];
                t.behavior.adam.step(t.behavior.net.params_mut(), &g);
                t
            })
            .collect();
        Training {
            agents,
            demos: layouts
                .iter()
                .map(|l| {
                    Arc::new(pegmarl_core::demo::AgentDemos::new(
                        "lava-2",
                        0,
                        l.personal_dim,
                        l.num_actions as u32,
                        "t",
                    ))
                })
                .collect(),
            version: 7,
            iteration: 5,
        }
    }

    const LAYOUTS: [AgentLayout; 2] = [
        AgentLayout {
            personal_dim: 2,
            num_actions: 5,
            encoding: InputEncoding::PLAIN,
        },
        AgentLayout {
            personal_dim: 3,
            num_actions: 4,
            encoding: InputEncoding::PLAIN,
        },
    ];

    #[test]
    fn round_trip_restores_weights_optimiser_and_version() {
        let settings = ServiceSettings::from_run_config(&RunConfig::default());
        let t = training(&settings, &LAYOUTS);
        let dir = tempfile::tempdir().unwrap();
        let path = write(dir.path(), &settings, &t).unwrap();
        assert_eq!(path, dir.path().join(FILE_NAME));
        let r = read_if_present(dir.path(), &settings, &LAYOUTS)
            .unwrap()
            .unwrap();
        assert_eq!((r.version, r.iteration), (7, 5));
        for (a, b) in r.agents.iter().zip(&t.agents) {
            assert_eq!(a.pair(), b.pair());
            assert_eq!(a.behavior.adam.state(), b.behavior.adam.state());
            assert_eq!(a.transition.adam.state(), b.transition.adam.state());
        }
        let empty = tempfile::tempdir().unwrap();
        assert_eq!(
            r.agents[0].behavior.adam.config().lr,
            settings.discriminator.lr as f32
        );
        assert!(
            read_if_present(empty.path(), &settings, &LAYOUTS)
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn corrupt_or_mismatched_checkpoints_are_rejected() {
        let settings = ServiceSettings::from_run_config(&RunConfig::default());
        let dir = tempfile::tempdir().unwrap();
        let path = write(dir.path(), &settings, &training(&settings, &LAYOUTS)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let mut flipped = bytes.clone();
        let mid = flipped.len() / 2;
        flipped[mid] ^= 1;
        std::fs::write(&path, &flipped).unwrap();
        let e = read_if_present(dir.path(), &settings, &LAYOUTS)
            .unwrap_err()
            .to_string();
        assert!(e.contains(FILE_NAME), "{e}");
        std::fs::write(&path, &bytes).unwrap();
        let e = read_if_present(dir.path(), &settings, &LAYOUTS[..1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 agents"), "{e}");
        let mut other = settings.clone();
        other.discriminator.hidden = vec![32];
        let e = read_if_present(dir.path(), &other, &LAYOUTS)
            .unwrap_err()
            .to_string();
        assert!(e.contains("network shapes"), "{e}");
        other = settings.clone();
        other.scenario = "door-easy".into();
        let e = read_if_present(dir.path(), &other, &LAYOUTS)
            .unwrap_err()
            .to_string();
        assert!(e.contains("door-easy"), "{e}");
    }
}
