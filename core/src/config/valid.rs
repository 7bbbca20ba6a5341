//! A run config that passed validation, built once from its file and the command-line flags —
//! low-level input (file text, flags) in, one checked value out — so that the processes that
//! take one neither re-check it nor run with an unchecked one.

use super::{ConfigError, RunConfig};
use std::ops::Deref;
use std::path::Path;

/// A [`RunConfig`] that passed [`RunConfig::validate`]. Only [`ValidConfig::new`] and
/// [`ValidConfig::resolve`] make one; it reads as a `RunConfig` through `Deref`.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidConfig(RunConfig);

impl ValidConfig {
    /// Checks `config`.
    pub fn new(config: RunConfig) -> Result<ValidConfig, ConfigError> {
        config.validate()?;
        Ok(ValidConfig(config))
    }

    /// The config of `file` (parsed, not yet checked) or else `base()`, with the command-line
    /// `flags` applied, checked once. An error names the file and, when flags were given, says
    /// that the value may come from them.
    pub fn resolve(
        file: Option<&Path>,
        base: impl FnOnce() -> RunConfig,
        flags: impl FnOnce(&mut RunConfig) -> Result<(), ConfigError>,
    ) -> Result<ValidConfig, ConfigError> {
        let mut config = match file {
            Some(path) => RunConfig::parse_file(path)?,
            None => base(),
        };
        flags(&mut config)?;
        config.validate().map_err(|e| match file {
            Some(path) => e.in_file(Some(path)),
            None => e,
        })?;
        Ok(ValidConfig(config))
    }

    /// The config, to change it (it must then be checked again with [`ValidConfig::new`]).
    pub fn into_inner(self) -> RunConfig {
        self.0
    }
}

impl Deref for ValidConfig {
    type Target = RunConfig;

    fn deref(&self) -> &RunConfig {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_and_flags_are_checked_once_together() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.toml");
        let mut c = RunConfig::default();
        c.ppo.clip = -1.0; // invalid in the file ...
        std::fs::write(&path, c.to_toml_string()).unwrap();
        // ... and fixed by a flag: accepted, because only the result is checked.
        let v = ValidConfig::resolve(Some(&path), RunConfig::default, |c| {
            c.ppo.clip = 0.2;
            Ok(())
        })
        .unwrap();
        assert_eq!(v.ppo.clip, 0.2);
        // A flag that breaks it is refused naming the field and the file.
        let e = ValidConfig::resolve(Some(&path), RunConfig::default, |c| {
            c.total_env_steps = 0;
            c.ppo.clip = 0.2;
            Ok(())
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("total_env_steps") && e.contains("run.toml"),
            "{e}"
        );
        assert!(ValidConfig::new(c).is_err());
    }
}
