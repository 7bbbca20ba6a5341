//! Checkpoint files of the service: every agent's two networks with their Adam state, the model
//! version and the iteration, so that a restarted service answers bit-identically and resumes
//! training where it stopped.
//!
//! File `discriminator.ckpt` in the checkpoint directory:
//!
//! ```text
//! magic "PGMDISC\0" | format version u32 | header length u32 | header JSON | f32 payload | crc32
//! ```
//!
//! all little-endian. The payload holds, per agent, behavior params, m, v, then transition
//! params, m, v; lengths follow from the network specs in the header. The CRC covers everything
//! before it. Written to a temporary file, fsynced, then renamed over the old checkpoint.

use crate::error::ServiceError;
use crate::model::{AgentLayout, AgentTrainer, DiscriminatorPair, NetTrainer};
use crate::service::ServiceSettings;
use crate::state::Training;
use pegmarl_core::nn::{Adam, AdamConfig, Mlp, MlpSpec};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"PGMDISC\0";
const FORMAT_VERSION: u32 = 1;
/// File name of the checkpoint inside the checkpoint directory.
pub const FILE_NAME: &str = "discriminator.ckpt";

#[derive(Debug, Serialize, Deserialize)]
struct Header {
    scenario: String,
    mode: String,
    model_version: u64,
    iteration: u64,
    agents: Vec<AgentHeader>,
}

#[derive(Debug, Serialize, Deserialize)]
struct AgentHeader {
    personal_dim: usize,
    num_actions: usize,
    behavior: MlpSpec,
    transition: MlpSpec,
    behavior_adam_steps: u64,
    transition_adam_steps: u64,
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

fn push_f32s(out: &mut Vec<u8>, values: &[f32]) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Encodes the training state into the checkpoint bytes.
pub fn encode(settings: &ServiceSettings, training: &Training) -> Vec<u8> {
    let header = Header {
        scenario: settings.scenario.clone(),
        mode: settings.mode.to_string(),
        model_version: training.version,
        iteration: training.iteration,
        agents: training
            .agents
            .iter()
            .map(|a| AgentHeader {
                personal_dim: a.layout.personal_dim,
                num_actions: a.layout.num_actions,
                behavior: a.behavior.net.spec().clone(),
                transition: a.transition.net.spec().clone(),
                behavior_adam_steps: a.behavior.adam.state().2,
                transition_adam_steps: a.transition.adam.state().2,
            })
            .collect(),
    };
    let json = serde_json::to_vec(&header).expect("checkpoint header always serialises");
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    for a in &training.agents {
        for net in [&a.behavior, &a.transition] {
            let (m, v, _) = net.adam.state();
            push_f32s(&mut out, net.net.params());
            push_f32s(&mut out, m);
            push_f32s(&mut out, v);
        }
    }
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Decodes checkpoint bytes, checking them against the service's agents and network config.
pub fn decode(
    path: &Path,
    bytes: &[u8],
    settings: &ServiceSettings,
    layouts: &[AgentLayout],
) -> Result<Restored, ServiceError> {
    if bytes.len() < MAGIC.len() + 12 || &bytes[..8] != MAGIC {
        return Err(err(
            path,
            "not a discriminator checkpoint (bad magic or too short)",
        ));
    }
    let (body, crc) = bytes.split_at(bytes.len() - 4);
    let crc = u32::from_le_bytes(crc.try_into().expect("4 bytes"));
    if crc32fast::hash(body) != crc {
        return Err(err(
            path,
            "checksum mismatch: the file is corrupt or truncated",
        ));
    }
    let word = |at: usize| u32::from_le_bytes(body[at..at + 4].try_into().expect("4 bytes"));
    let version = word(8);
    if version != FORMAT_VERSION {
        return Err(err(
            path,
            format!("format version {version}, this service reads {FORMAT_VERSION}"),
        ));
    }
    let header_len = word(12) as usize;
    let header_end = 16 + header_len;
    if header_end > body.len() {
        return Err(err(path, "header length beyond the end of the file"));
    }
    let header: Header = serde_json::from_slice(&body[16..header_end])
        .map_err(|e| err(path, format!("header: {e}")))?;
    if header.scenario != settings.scenario {
        return Err(err(
            path,
            format!(
                "written for scenario `{}`, the service runs `{}`",
                header.scenario, settings.scenario
            ),
        ));
    }
    if header.agents.len() != layouts.len() {
        return Err(err(
            path,
            format!(
                "holds {} agents, the demonstrations {}",
                header.agents.len(),
                layouts.len()
            ),
        ));
    }
    let mut floats = body[header_end..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")));
    if (body.len() - header_end) % 4 != 0 {
        return Err(err(path, "payload is not a whole number of f32 values"));
    }
    let mut take = |n: usize, what: &str| -> Result<Vec<f32>, ServiceError> {
        let v: Vec<f32> = floats.by_ref().take(n).collect();
        if v.len() != n {
            return Err(err(path, format!("payload ends inside {what}")));
        }
        Ok(v)
    };
    let cfg = &settings.discriminator;
    let adam_config = AdamConfig::from_settings(cfg.lr, &cfg.adam);
    let mut agents = Vec::with_capacity(layouts.len());
    for (i, (h, layout)) in header.agents.iter().zip(layouts).enumerate() {
        if h.personal_dim != layout.personal_dim || h.num_actions != layout.num_actions {
            return Err(err(
                path,
                format!(
                    "agent {i} has personal_dim = {}, num_actions = {}; the demonstrations have {}, {}",
                    h.personal_dim, h.num_actions, layout.personal_dim, layout.num_actions
                ),
            ));
        }
        let (want_b, want_t) = DiscriminatorPair::specs(layout, cfg);
        if h.behavior != want_b || h.transition != want_t {
            return Err(err(
                path,
                format!(
                    "agent {i}: network shapes differ from discriminator.hidden / activation of the config"
                ),
            ));
        }
        let mut nets = Vec::with_capacity(2);
        for (spec, steps, with_next, name) in [
            (&h.behavior, h.behavior_adam_steps, false, "behavior"),
            (&h.transition, h.transition_adam_steps, true, "transition"),
        ] {
            let n = spec.num_params();
            let params = take(n, &format!("agent {i} {name} parameters"))?;
            let m = take(n, &format!("agent {i} {name} adam m"))?;
            let v = take(n, &format!("agent {i} {name} adam v"))?;
            let net = Mlp::from_params(spec.clone(), params)
                .map_err(|e| err(path, format!("agent {i} {name}: {e}")))?;
            let adam = Adam::from_state(adam_config, m, v, steps)
                .map_err(|e| err(path, format!("agent {i} {name} adam: {e}")))?;
            nets.push(NetTrainer::new(net, adam, with_next));
        }
        let transition = nets.pop().expect("two nets");
        let behavior = nets.pop().expect("two nets");
        agents.push(AgentTrainer::from_parts(*layout, behavior, transition));
    }
    if floats.next().is_some() {
        return Err(err(path, "payload longer than the networks in the header"));
    }
    Ok(Restored {
        agents,
        version: header.model_version,
        iteration: header.iteration,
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
    let tmp = dir.join(format!("{FILE_NAME}.tmp"));
    let bytes = encode(settings, training);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, &path)?;
        // The rename is durable only once the directory entry is.
        std::fs::File::open(dir)?.sync_all()
    };
    write().map_err(|e| err(&path, e.to_string()))?;
    Ok(path)
}

/// Reads the checkpoint in `dir` if there is one.
pub fn read_if_present(
    dir: &Path,
    settings: &ServiceSettings,
    layouts: &[AgentLayout],
) -> Result<Option<Restored>, ServiceError> {
    let path = dir.join(FILE_NAME);
    match std::fs::read(&path) {
        Ok(bytes) => decode(&path, &bytes, settings, layouts).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(err(&path, e.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
        },
        AgentLayout {
            personal_dim: 3,
            num_actions: 4,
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
        assert!(
            read_if_present(empty.path(), &settings, &LAYOUTS)
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn corrupt_or_mismatched_checkpoints_are_rejected() {
        let settings = ServiceSettings::from_run_config(&RunConfig::default());
        let bytes = encode(&settings, &training(&settings, &LAYOUTS));
        let path = Path::new("x.ckpt");
        let mut flipped = bytes.clone();
        let mid = flipped.len() / 2;
        flipped[mid] ^= 1;
        let e = decode(path, &flipped, &settings, &LAYOUTS)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.ckpt") && e.contains("checksum"), "{e}");
        let e = decode(path, &bytes[..bytes.len() - 9], &settings, &LAYOUTS)
            .unwrap_err()
            .to_string();
        assert!(e.contains("checksum"), "{e}");
        let e = decode(path, &bytes, &settings, &LAYOUTS[..1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 agents"), "{e}");
        let mut other = settings.clone();
        other.discriminator.hidden = vec![32];
        let e = decode(path, &bytes, &other, &LAYOUTS)
            .unwrap_err()
            .to_string();
        assert!(e.contains("network shapes"), "{e}");
        other = settings.clone();
        other.scenario = "door-easy".into();
        let e = decode(path, &bytes, &other, &LAYOUTS)
            .unwrap_err()
            .to_string();
        assert!(e.contains("door-easy"), "{e}");
    }
}
