//! Versioned, checksummed checkpoint files written atomically.
//!
//! A checkpoint holds named f32 sections (network parameters, optimiser moments, running
//! statistics) plus a free-form metadata string (JSON by convention) and a caller-chosen `kind`
//! label and `version` counter. Networks and Adam states have helpers that store their shape next
//! to the numbers and check it on restore.
//!
//! File layout, all integers little-endian:
//!
//! | field | encoding |
//! |---|---|
//! | magic | 8 bytes `PEGMCKPT` |
//! | format | `u32`, [`FORMAT_VERSION`] |
//! | length | `u64`, total file length in bytes (header and checksum included) |
//! | kind, meta | `u32` byte length + UTF-8 each, with the `u64` version between them |
//! | sections | `u32` count; per section: name, attrs (strings as above), `u32` rank, `u64` per dimension, `f32` × ∏dims |
//! | crc32 | `u32` over every preceding byte |
//!
//! The explicit length lets a reader tell a truncated file from a corrupted one; the checksum
//! catches every single-byte change. Reading never trusts a length field before the checksum has
//! passed, and nothing is allocated from an unchecked length, so corrupt input yields an error,
//! never a panic or a huge allocation. Writing goes to a temporary file in the same directory,
//! which is fsynced, renamed over the target and followed by an fsync of the directory, so a crash
//! leaves either the old or the new checkpoint, never a torn one.

use pegmarl_nn::{Adam, AdamConfig, Mlp, MlpSpec, NnError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// First bytes of every checkpoint file.
pub const MAGIC: [u8; 8] = *b"PEGMCKPT";
/// Layout version written by this build; files of other versions are refused.
pub const FORMAT_VERSION: u32 = 1;
/// Bytes before the payload: magic, format version, total length.
const HEADER_LEN: usize = 8 + 4 + 8;
/// Bytes of the trailing checksum.
const CRC_LEN: usize = 4;
/// Highest tensor rank a section may have (anything larger is a corrupt file).
const MAX_RANK: usize = 8;
/// Name used in errors about a checkpoint that was built in memory, not read from a file.
const IN_MEMORY: &str = "<in-memory checkpoint>";

/// What went wrong writing, reading or restoring a checkpoint. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The operating system refused an operation on the file or its directory.
    #[error("checkpoint {path}: {action}: {source}", path = path.display())]
    Io {
        /// The file (or its temporary sibling) involved.
        path: PathBuf,
        /// What was being done, e.g. `reading`, `renaming temporary file`.
        action: &'static str,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is shorter than its header says (or shorter than a header).
    #[error("checkpoint {path}: truncated: expected = {expected} bytes, got = {got}", path = path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Length the header records (or the minimum length of a checkpoint).
        expected: u64,
        /// Length found.
        got: u64,
    },
    /// The file is longer than its header says.
    #[error("checkpoint {path}: trailing bytes: expected = {expected} bytes, got = {got}", path = path.display())]
    TrailingBytes {
        /// The file.
        path: PathBuf,
        /// Length the header records.
        expected: u64,
        /// Length found.
        got: u64,
    },
    /// The file does not start with [`MAGIC`]: not a checkpoint.
    #[error("checkpoint {path}: bad magic bytes, not a pegmarl checkpoint", path = path.display())]
    BadMagic {
        /// The file.
        path: PathBuf,
    },
    /// The file was written in a layout this build does not read.
    #[error("checkpoint {path}: unsupported format version = {found}, supported = {supported}", path = path.display())]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// Version in the file.
        found: u32,
        /// Version this build reads and writes.
        supported: u32,
    },
    /// The stored CRC32 differs from the one computed over the contents: the file is corrupt.
    #[error("checkpoint {path}: checksum mismatch: stored = {stored:#010x}, computed = {computed:#010x}", path = path.display())]
    ChecksumMismatch {
        /// The file.
        path: PathBuf,
        /// Checksum in the file.
        stored: u32,
        /// Checksum of the contents.
        computed: u32,
    },
    /// The checksum is good but the contents are inconsistent (or a value cannot be encoded).
    #[error("checkpoint {path}: malformed {field}: {reason}", path = path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Which field, e.g. `section[2].shape`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A section the caller needs is absent.
    #[error("checkpoint {path}: missing section = {section:?}", path = path.display())]
    MissingSection {
        /// The file.
        path: PathBuf,
        /// The section's name.
        section: String,
    },
    /// Two sections share a name.
    #[error("checkpoint {path}: duplicate section = {section:?}", path = path.display())]
    DuplicateSection {
        /// The file.
        path: PathBuf,
        /// The repeated name.
        section: String,
    },
    /// A section's shape is not the one the caller's network or optimiser needs.
    #[error("checkpoint {path}: section {section:?} has shape {got:?}, expected {expected:?}", path = path.display())]
    ShapeMismatch {
        /// The file.
        path: PathBuf,
        /// The section's name.
        section: String,
        /// Shape the caller needs.
        expected: Vec<usize>,
        /// Shape stored.
        got: Vec<usize>,
    },
    /// A stored network spec differs from the one the caller expects.
    #[error("checkpoint {path}: section {section:?} holds network {got}, expected {expected}", path = path.display())]
    SpecMismatch {
        /// The file.
        path: PathBuf,
        /// The section's name.
        section: String,
        /// Expected spec, as JSON.
        expected: String,
        /// Stored spec, as JSON.
        got: String,
    },
    /// A section's numbers are not a valid network or optimiser state (e.g. NaN parameters).
    #[error("checkpoint {path}: section {section:?}: {source}", path = path.display())]
    InvalidValues {
        /// The file.
        path: PathBuf,
        /// The section's name.
        section: String,
        /// What the network code rejected.
        source: NnError,
    },
}

/// One named f32 tensor with a free-form attribute string (JSON by convention).
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// Unique name within the checkpoint, e.g. `policy.0`.
    pub name: String,
    /// Dimensions; their product is `data.len()`.
    pub shape: Vec<usize>,
    /// Attributes, e.g. the JSON network spec of a parameter vector.
    pub attrs: String,
    /// The values, row-major over `shape` (flat vectors have rank 1).
    pub data: Vec<f32>,
}

/// The contents of one checkpoint file.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// What wrote it, e.g. `learner` or `discriminator`.
    pub kind: String,
    /// The writer's progress counter (iteration, weight version) at the time of the checkpoint.
    pub version: u64,
    /// Free-form metadata, JSON by convention (config, metrics, RNG seeds).
    pub meta: String,
    sections: Vec<Section>,
    /// The file it was read from, for error messages.
    origin: PathBuf,
}

/// Adam step count and hyperparameters, stored in the attrs of the `.m` section.
#[derive(Debug, Serialize, Deserialize)]
struct AdamAttrs {
    t: u64,
    config: AdamConfig,
}

impl Checkpoint {
    /// An empty checkpoint.
    pub fn new(kind: impl Into<String>, version: u64, meta: impl Into<String>) -> Self {
        Checkpoint {
            kind: kind.into(),
            version,
            meta: meta.into(),
            sections: Vec::new(),
            origin: PathBuf::from(IN_MEMORY),
        }
    }

    /// The file this checkpoint was read from (a placeholder if it was built in memory).
    pub fn origin(&self) -> &Path {
        &self.origin
    }

    /// Every section, in insertion order.
    pub fn sections(&self) -> &[Section] {
        &self.sections
    }

    /// Adds a section; its name must be new and its shape must match the data length.
    pub fn insert(
        &mut self,
        name: impl Into<String>,
        shape: Vec<usize>,
        attrs: impl Into<String>,
        data: Vec<f32>,
    ) -> Result<(), CheckpointError> {
        let name = name.into();
        if self.sections.iter().any(|s| s.name == name) {
            return Err(CheckpointError::DuplicateSection {
                path: self.origin.clone(),
                section: name,
            });
        }
        let elements = shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
        if elements != Some(data.len()) {
            return Err(CheckpointError::ShapeMismatch {
                path: self.origin.clone(),
                section: name,
                expected: vec![data.len()],
                got: shape,
            });
        }
        self.sections.push(Section {
            name,
            shape,
            attrs: attrs.into(),
            data,
        });
        Ok(())
    }

    /// The section called `name`.
    pub fn section(&self, name: &str) -> Result<&Section, CheckpointError> {
        self.sections
            .iter()
            .find(|s| s.name == name)
            .ok_or_else(|| CheckpointError::MissingSection {
                path: self.origin.clone(),
                section: name.to_string(),
            })
    }

    /// The section called `name`, checked to have exactly `shape`.
    pub fn section_with_shape(
        &self,
        name: &str,
        shape: &[usize],
    ) -> Result<&Section, CheckpointError> {
        let section = self.section(name)?;
        if section.shape != shape {
            return Err(CheckpointError::ShapeMismatch {
                path: self.origin.clone(),
                section: name.to_string(),
                expected: shape.to_vec(),
                got: section.shape.clone(),
            });
        }
        Ok(section)
    }

    /// Stores a network's flat parameters as section `name`, its spec as the section's attrs.
    pub fn insert_mlp(
        &mut self,
        name: impl Into<String>,
        mlp: &Mlp,
    ) -> Result<(), CheckpointError> {
        let attrs = spec_json(mlp.spec());
        self.insert(name, vec![mlp.num_params()], attrs, mlp.params().to_vec())
    }

    /// Restores the network stored as `name`, which must have exactly the `expected` spec.
    pub fn mlp(&self, name: &str, expected: &MlpSpec) -> Result<Mlp, CheckpointError> {
        let stored = self.stored_spec(name)?;
        if &stored != expected {
            return Err(CheckpointError::SpecMismatch {
                path: self.origin.clone(),
                section: name.to_string(),
                expected: spec_json(expected),
                got: spec_json(&stored),
            });
        }
        self.mlp_as_stored(name)
    }

    /// Restores the network stored as `name` with whatever spec it was saved with.
    pub fn mlp_as_stored(&self, name: &str) -> Result<Mlp, CheckpointError> {
        let spec = self.stored_spec(name)?;
        let section = self.section_with_shape(name, &[spec.num_params()])?;
        Mlp::from_params(spec, section.data.clone()).map_err(|source| {
            CheckpointError::InvalidValues {
                path: self.origin.clone(),
                section: name.to_string(),
                source,
            }
        })
    }

    fn stored_spec(&self, name: &str) -> Result<MlpSpec, CheckpointError> {
        let section = self.section(name)?;
        serde_json::from_str(&section.attrs).map_err(|e| CheckpointError::Malformed {
            path: self.origin.clone(),
            field: format!("section {name:?} attrs (network spec)"),
            reason: e.to_string(),
        })
    }

    /// Stores an Adam state as sections `{name}.m` and `{name}.v`; the step count and
    /// hyperparameters go in the attrs of `{name}.m`.
    pub fn insert_adam(&mut self, name: &str, adam: &Adam) -> Result<(), CheckpointError> {
        let (m, v, t) = adam.state();
        let attrs = AdamAttrs {
            t,
            config: *adam.config(),
        };
        let attrs = serde_json::to_string(&attrs).expect("adam attrs serialise to JSON");
        self.insert(format!("{name}.m"), vec![m.len()], attrs, m.to_vec())?;
        self.insert(format!("{name}.v"), vec![v.len()], "", v.to_vec())
    }

    /// Restores the Adam state stored as `name`, which must be for `num_params` parameters.
    pub fn adam(&self, name: &str, num_params: usize) -> Result<Adam, CheckpointError> {
        let m_name = format!("{name}.m");
        let v_name = format!("{name}.v");
        let m = self.section_with_shape(&m_name, &[num_params])?;
        let v = self.section_with_shape(&v_name, &[num_params])?;
        let attrs: AdamAttrs =
            serde_json::from_str(&m.attrs).map_err(|e| CheckpointError::Malformed {
                path: self.origin.clone(),
                field: format!("section {m_name:?} attrs (adam step and config)"),
                reason: e.to_string(),
            })?;
        Adam::from_state(attrs.config, m.data.clone(), v.data.clone(), attrs.t).map_err(|source| {
            CheckpointError::InvalidValues {
                path: self.origin.clone(),
                section: name.to_string(),
                source,
            }
        })
    }

    /// Encodes the checkpoint in the file layout (checksum included).
    pub fn to_bytes(&self) -> Result<Vec<u8>, CheckpointError> {
        let payload: usize = self
            .sections
            .iter()
            .map(|s| 8 + s.name.len() + s.attrs.len() + 4 + 8 * s.shape.len() + 4 * s.data.len())
            .sum();
        let mut out = Vec::with_capacity(
            HEADER_LEN + 24 + self.kind.len() + self.meta.len() + payload + CRC_LEN,
        );
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&0u64.to_le_bytes()); // total length, patched below
        self.put_str(&mut out, &self.kind, "kind")?;
        out.extend_from_slice(&self.version.to_le_bytes());
        self.put_str(&mut out, &self.meta, "meta")?;
        self.put_u32(&mut out, self.sections.len(), "section count")?;
        for (i, s) in self.sections.iter().enumerate() {
            self.put_str(&mut out, &s.name, &format!("section[{i}].name"))?;
            self.put_str(&mut out, &s.attrs, &format!("section[{i}].attrs"))?;
            if s.shape.len() > MAX_RANK {
                return Err(self.malformed(
                    format!("section {:?} shape", s.name),
                    format!("rank {} exceeds {MAX_RANK}", s.shape.len()),
                ));
            }
            out.extend_from_slice(&(s.shape.len() as u32).to_le_bytes());
            for &d in &s.shape {
                out.extend_from_slice(&(d as u64).to_le_bytes());
            }
            // `insert` checked the shape; sections are private, so it still holds.
            for &x in &s.data {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        let total = (out.len() + CRC_LEN) as u64;
        out[12..20].copy_from_slice(&total.to_le_bytes());
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        Ok(out)
    }

    fn malformed(&self, field: String, reason: String) -> CheckpointError {
        CheckpointError::Malformed {
            path: self.origin.clone(),
            field,
            reason,
        }
    }

    fn put_u32(&self, out: &mut Vec<u8>, value: usize, field: &str) -> Result<(), CheckpointError> {
        let value = u32::try_from(value).map_err(|_| {
            self.malformed(field.to_string(), format!("{value} does not fit in u32"))
        })?;
        out.extend_from_slice(&value.to_le_bytes());
        Ok(())
    }

    fn put_str(&self, out: &mut Vec<u8>, s: &str, field: &str) -> Result<(), CheckpointError> {
        self.put_u32(out, s.len(), field)?;
        out.extend_from_slice(s.as_bytes());
        Ok(())
    }

    /// Decodes a checkpoint; `path` names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, CheckpointError> {
        let path_buf = || path.to_path_buf();
        let got = bytes.len() as u64;
        let minimum = (HEADER_LEN + CRC_LEN) as u64;
        if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
            // A prefix of the magic is a truncated checkpoint; anything else is not a checkpoint.
            if bytes.len() < MAGIC.len() && MAGIC.starts_with(bytes) {
                return Err(CheckpointError::Truncated {
                    path: path_buf(),
                    expected: minimum,
                    got,
                });
            }
            return Err(CheckpointError::BadMagic { path: path_buf() });
        }
        if bytes.len() < HEADER_LEN + CRC_LEN {
            return Err(CheckpointError::Truncated {
                path: path_buf(),
                expected: minimum,
                got,
            });
        }
        let format = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if format != FORMAT_VERSION {
            return Err(CheckpointError::UnsupportedVersion {
                path: path_buf(),
                found: format,
                supported: FORMAT_VERSION,
            });
        }
        let expected = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
        if got < expected {
            return Err(CheckpointError::Truncated {
                path: path_buf(),
                expected,
                got,
            });
        }
        if got > expected {
            return Err(CheckpointError::TrailingBytes {
                path: path_buf(),
                expected,
                got,
            });
        }
        let (body, crc_bytes) = bytes.split_at(bytes.len() - CRC_LEN);
        let stored = u32::from_le_bytes(crc_bytes.try_into().expect("4 bytes"));
        let computed = crc32fast::hash(body);
        if stored != computed {
            return Err(CheckpointError::ChecksumMismatch {
                path: path_buf(),
                stored,
                computed,
            });
        }

        let mut reader = Reader {
            bytes: body,
            pos: HEADER_LEN,
            path,
        };
        let kind = reader.string("kind")?;
        let version = reader.u64("version")?;
        let meta = reader.string("meta")?;
        let count = reader.u32("section count")? as usize;
        let mut checkpoint = Checkpoint {
            kind,
            version,
            meta,
            sections: Vec::new(),
            origin: path_buf(),
        };
        for i in 0..count {
            let name = reader.string(&format!("section[{i}].name"))?;
            let attrs = reader.string(&format!("section[{i}].attrs"))?;
            let rank = reader.u32(&format!("section[{i}].rank"))? as usize;
            if rank > MAX_RANK {
                return Err(reader.malformed(
                    format!("section {name:?} shape"),
                    format!("rank {rank} exceeds {MAX_RANK}"),
                ));
            }
            let mut shape = Vec::with_capacity(rank);
            let mut elements = 1usize;
            for d in 0..rank {
                let dim = reader.u64(&format!("section {name:?} shape[{d}]"))?;
                let dim = usize::try_from(dim).ok();
                elements = match dim.and_then(|dim| elements.checked_mul(dim)) {
                    Some(e) => e,
                    None => {
                        return Err(reader.malformed(
                            format!("section {name:?} shape"),
                            "element count overflows".into(),
                        ));
                    }
                };
                shape.push(dim.expect("checked above"));
            }
            let raw = reader.take(
                elements.saturating_mul(4),
                &format!("section {name:?} data"),
            )?;
            let data = raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect();
            if checkpoint.sections.iter().any(|s| s.name == name) {
                return Err(CheckpointError::DuplicateSection {
                    path: path_buf(),
                    section: name,
                });
            }
            checkpoint.sections.push(Section {
                name,
                shape,
                attrs,
                data,
            });
        }
        if reader.pos != body.len() {
            return Err(reader.malformed(
                "sections".into(),
                format!(
                    "{} unread bytes after the last section",
                    body.len() - reader.pos
                ),
            ));
        }
        Ok(checkpoint)
    }

    /// Writes the checkpoint to `path` atomically: temporary file in the same directory, write,
    /// fsync, rename over `path`, fsync the directory.
    pub fn write_atomic(&self, path: &Path) -> Result<(), CheckpointError> {
        let bytes = self.to_bytes()?;
        crate::atomic_file::write_atomic(path, &bytes).map_err(|e| CheckpointError::Io {
            path: e.path,
            action: e.step,
            source: e.source,
        })
    }

    /// Reads and verifies the checkpoint at `path`.
    pub fn read(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            action: "reading",
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }
}

/// Writes `bytes` to `temp`, fsyncs it and renames it to `path`.
fn spec_json(spec: &MlpSpec) -> String {
    serde_json::to_string(spec).expect("mlp spec serialises to JSON")
}

/// Bounds-checked little-endian cursor over a checksummed body.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn malformed(&self, field: String, reason: String) -> CheckpointError {
        CheckpointError::Malformed {
            path: self.path.to_path_buf(),
            field,
            reason,
        }
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], CheckpointError> {
        let left = self.bytes.len() - self.pos;
        if n > left {
            return Err(self.malformed(field.to_string(), format!("needs {n} bytes, {left} left")));
        }
        let out = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn u32(&mut self, field: &str) -> Result<u32, CheckpointError> {
        Ok(u32::from_le_bytes(
            self.take(4, field)?.try_into().expect("4 bytes"),
        ))
    }

    fn u64(&mut self, field: &str) -> Result<u64, CheckpointError> {
        Ok(u64::from_le_bytes(
            self.take(8, field)?.try_into().expect("8 bytes"),
        ))
    }

    fn string(&mut self, field: &str) -> Result<String, CheckpointError> {
        let len = self.u32(field)? as usize;
        let raw = self.take(len, field)?;
        String::from_utf8(raw.to_vec())
            .map_err(|e| self.malformed(field.to_string(), e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_nn::{Activation, AdamConfig};
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn policy_spec() -> MlpSpec {
        MlpSpec {
            input: 4,
            hidden: vec![3],
            output: 2,
            activation: Activation::Tanh,
        }
    }

    /// A small checkpoint with a network, an Adam state that has taken a step, and a raw section.
    fn sample() -> (Checkpoint, Mlp, Adam) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
        let mlp = Mlp::new(policy_spec(), 1.0, 0.5, &mut rng);
        let mut adam = Adam::new(mlp.num_params(), AdamConfig::default());
        let mut params = mlp.params().to_vec();
        let grads: Vec<f32> = (0..params.len()).map(|i| i as f32 * 0.01 - 0.1).collect();
        adam.step(&mut params, &grads);
        let mut ckpt = Checkpoint::new("learner", 17, r#"{"scenario":"lava-2"}"#);
        ckpt.insert_mlp("policy.0", &mlp).unwrap();
        ckpt.insert_adam("policy.0.adam", &adam).unwrap();
        ckpt.insert("obs_norm", vec![2, 2], "", vec![1.0, -2.0, 3.5, 0.0])
            .unwrap();
        (ckpt, mlp, adam)
    }

    #[test]
    fn round_trip_through_a_file_restores_everything() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("iter-17.ckpt");
        let (ckpt, mlp, adam) = sample();
        ckpt.write_atomic(&path).unwrap();
        // Overwriting is atomic too and leaves no temporary files behind.
        ckpt.write_atomic(&path).unwrap();
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("iter-17.ckpt")]);

        let back = Checkpoint::read(&path).unwrap();
        assert_eq!(back.origin(), path);
        assert_eq!(
            (back.kind.as_str(), back.version, back.meta.as_str()),
            ("learner", 17, ckpt.meta.as_str())
        );
        assert_eq!(back.sections(), ckpt.sections());
        assert_eq!(back.mlp("policy.0", &policy_spec()).unwrap(), mlp);
        assert_eq!(back.mlp_as_stored("policy.0").unwrap(), mlp);
        assert_eq!(back.adam("policy.0.adam", mlp.num_params()).unwrap(), adam);
        assert_eq!(
            back.section_with_shape("obs_norm", &[2, 2]).unwrap().data,
            vec![1.0, -2.0, 3.5, 0.0]
        );
    }

    #[test]
    fn every_truncation_is_an_error_naming_the_file() {
        let (ckpt, _, _) = sample();
        let bytes = ckpt.to_bytes().unwrap();
        let path = Path::new("/runs/a/iter-17.ckpt");
        for len in 0..bytes.len() {
            let err = Checkpoint::from_bytes(&bytes[..len], path).unwrap_err();
            assert!(
                matches!(err, CheckpointError::Truncated { .. }),
                "len {len}: {err}"
            );
            assert!(err.to_string().contains("/runs/a/iter-17.ckpt"), "{err}");
        }
        let err = Checkpoint::from_bytes(&bytes[..bytes.len() - 1], path).unwrap_err();
        assert_eq!(
            err.to_string(),
            format!(
                "checkpoint /runs/a/iter-17.ckpt: truncated: expected = {} bytes, got = {}",
                bytes.len(),
                bytes.len() - 1
            )
        );
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(
            Checkpoint::from_bytes(&longer, path),
            Err(CheckpointError::TrailingBytes { .. })
        ));
    }

    #[test]
    fn every_flipped_byte_is_detected() {
        let (ckpt, _, _) = sample();
        let bytes = ckpt.to_bytes().unwrap();
        let path = Path::new("flip.ckpt");
        for i in 0..bytes.len() {
            for mask in [0x01u8, 0x80, 0xFF] {
                let mut corrupt = bytes.clone();
                corrupt[i] ^= mask;
                let err = Checkpoint::from_bytes(&corrupt, path).unwrap_err();
                assert!(
                    err.to_string().starts_with("checkpoint flip.ckpt: "),
                    "{err}"
                );
                if i >= HEADER_LEN {
                    assert!(
                        matches!(err, CheckpointError::ChecksumMismatch { .. }),
                        "byte {i}: {err}"
                    );
                }
            }
        }
    }

    #[test]
    fn wrong_checksum_magic_and_version_are_named() {
        let (ckpt, _, _) = sample();
        let bytes = ckpt.to_bytes().unwrap();
        let path = Path::new("c.ckpt");
        let mut bad_crc = bytes.clone();
        let n = bad_crc.len();
        bad_crc[n - 4..].copy_from_slice(&0xDEAD_BEEFu32.to_le_bytes());
        let err = Checkpoint::from_bytes(&bad_crc, path).unwrap_err();
        assert!(
            err.to_string()
                .contains("checkpoint c.ckpt: checksum mismatch: stored = 0xdeadbeef"),
            "{err}"
        );
        let mut bad_magic = bytes.clone();
        bad_magic[0] = b'X';
        assert!(matches!(
            Checkpoint::from_bytes(&bad_magic, path),
            Err(CheckpointError::BadMagic { .. })
        ));
        assert!(matches!(
            Checkpoint::from_bytes(b"not a checkpoint", path),
            Err(CheckpointError::BadMagic { .. })
        ));
        let mut future = bytes.clone();
        future[8..12].copy_from_slice(&2u32.to_le_bytes());
        let err = Checkpoint::from_bytes(&future, path).unwrap_err();
        assert_eq!(
            err.to_string(),
            "checkpoint c.ckpt: unsupported format version = 2, supported = 1"
        );
    }

    #[test]
    fn wrong_shapes_specs_and_missing_sections_name_the_section() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("shapes.ckpt");
        let (ckpt, mlp, _) = sample();
        ckpt.write_atomic(&path).unwrap();
        let back = Checkpoint::read(&path).unwrap();
        let shown = path.display().to_string();

        let wider = MlpSpec {
            hidden: vec![8],
            ..policy_spec()
        };
        let err = back.mlp("policy.0", &wider).unwrap_err();
        assert!(matches!(err, CheckpointError::SpecMismatch { .. }));
        let text = err.to_string();
        assert!(
            text.contains(&shown) && text.contains("\"policy.0\"") && text.contains("[8]"),
            "{text}"
        );

        let err = back
            .adam("policy.0.adam", mlp.num_params() + 1)
            .unwrap_err();
        match &err {
            CheckpointError::ShapeMismatch {
                section,
                expected,
                got,
                ..
            } => {
                assert_eq!(section, "policy.0.adam.m");
                assert_eq!(
                    (expected.clone(), got.clone()),
                    (vec![mlp.num_params() + 1], vec![mlp.num_params()])
                );
            }
            other => panic!("expected a shape mismatch, got {other}"),
        }
        assert!(err.to_string().contains(&shown));

        let err = back.section_with_shape("obs_norm", &[4]).unwrap_err();
        assert!(
            err.to_string()
                .ends_with("section \"obs_norm\" has shape [2, 2], expected [4]"),
            "{err}"
        );
        let err = back.mlp("critic", &policy_spec()).unwrap_err();
        assert_eq!(
            err.to_string(),
            format!("checkpoint {shown}: missing section = \"critic\"")
        );

        // A parameter vector whose length disagrees with its stored spec.
        let mut forged = Checkpoint::new("learner", 0, "");
        forged
            .insert("policy.0", vec![3], spec_json(&policy_spec()), vec![0.0; 3])
            .unwrap();
        assert!(matches!(
            forged.mlp_as_stored("policy.0"),
            Err(CheckpointError::ShapeMismatch { .. })
        ));
        // NaN parameters survive the file format but not the restore.
        let mut nan = Checkpoint::new("learner", 0, "");
        let mut params = mlp.params().to_vec();
        params[2] = f32::NAN;
        nan.insert(
            "policy.0",
            vec![params.len()],
            spec_json(&policy_spec()),
            params,
        )
        .unwrap();
        let err = nan.mlp("policy.0", &policy_spec()).unwrap_err();
        assert!(
            err.to_string().contains("non-finite value at index = 2"),
            "{err}"
        );
        // Garbage attrs are reported as malformed, not a panic.
        let mut junk = Checkpoint::new("learner", 0, "");
        junk.insert("policy.0", vec![1], "{", vec![0.0]).unwrap();
        assert!(matches!(
            junk.mlp_as_stored("policy.0"),
            Err(CheckpointError::Malformed { .. })
        ));
    }

    #[test]
    fn insert_rejects_duplicates_and_inconsistent_shapes() {
        let mut c = Checkpoint::new("k", 0, "");
        c.insert("a", vec![2, 3], "", vec![0.0; 6]).unwrap();
        assert!(matches!(
            c.insert("a", vec![1], "", vec![0.0]),
            Err(CheckpointError::DuplicateSection { .. })
        ));
        assert!(matches!(
            c.insert("b", vec![2, 2], "", vec![0.0; 5]),
            Err(CheckpointError::ShapeMismatch { .. })
        ));
        assert!(matches!(
            c.insert("c", vec![usize::MAX, 2], "", vec![]),
            Err(CheckpointError::ShapeMismatch { .. })
        ));
    }

    #[test]
    fn io_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope.ckpt");
        let err = Checkpoint::read(&missing).unwrap_err();
        assert!(
            err.to_string()
                .starts_with(&format!("checkpoint {}: reading: ", missing.display())),
            "{err}"
        );
        let (ckpt, _, _) = sample();
        let no_dir = dir.path().join("absent-dir").join("x.ckpt");
        let err = ckpt.write_atomic(&no_dir).unwrap_err();
        assert!(
            matches!(
                err,
                CheckpointError::Io {
                    action: "creating temporary file",
                    ..
                }
            ),
            "{err}"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let _ = Checkpoint::from_bytes(&bytes, Path::new("fuzz.ckpt"));
        }

        #[test]
        fn valid_header_with_arbitrary_body_never_panics(body in proptest::collection::vec(any::<u8>(), 0..200)) {
            // Build a file whose header and checksum are right, so the parser sees the garbage.
            let mut bytes = MAGIC.to_vec();
            bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
            bytes.extend_from_slice(&((HEADER_LEN + body.len() + CRC_LEN) as u64).to_le_bytes());
            bytes.extend_from_slice(&body);
            let crc = crc32fast::hash(&bytes);
            bytes.extend_from_slice(&crc.to_le_bytes());
            let _ = Checkpoint::from_bytes(&bytes, Path::new("fuzz.ckpt"));
        }
    }
}
