//! A run config that passed validation, built once from its file and the command-line flags —
//! low-level input (file text, flags) in, one checked value out — so that the processes that
//! take one neither re-check it nor run with an unchecked one.

use super::{ConfigError, RunConfig, shorten};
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
    /// `flags` applied and the budget capped by `PEGMARL_MAX_STEPS` ([`shorten`]), checked
    /// once. An invalid value names the file when the file holds it,
    /// and says `(from the command line)` when a flag set it.
    pub fn resolve(
        file: Option<&Path>,
        base: impl FnOnce() -> RunConfig,
        flags: impl FnOnce(&mut RunConfig) -> Result<(), ConfigError>,
    ) -> Result<ValidConfig, ConfigError> {
        let mut config = match file {
            Some(path) => RunConfig::parse_file(path)?,
            None => base(),
        };
        let before = config.clone();
        flags(&mut config)?;
        config.total_env_steps = shorten::capped(
            shorten::MAX_STEPS_VAR,
            "total_env_steps",
            config.total_env_steps,
        )?;
        config.validate().map_err(|e| {
            // The value is the file's (or the base's) when the config without the flags fails
            // the same way; otherwise a flag set it.
            let unchanged = before
                .validate()
                .err()
                .is_some_and(|b| b.violation() == e.violation());
            match (unchanged, file) {
                (true, Some(path)) => e.in_file(Some(path)),
                (true, None) => e,
                (false, file) => e.from_flags(file),
            }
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

    #[test]
    fn an_invalid_value_is_blamed_on_the_file_or_the_flag_that_holds_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.toml");
        let mut c = RunConfig::default();
        c.ppo.clip = -1.0;
        std::fs::write(&path, c.to_toml_string()).unwrap();
        let resolve = |file: Option<&Path>, set: &'static str| {
            ValidConfig::resolve(file, RunConfig::default, |c| c.set(set))
                .unwrap_err()
                .to_string()
        };
        // No file: the value can only come from the flag.
        let e = resolve(None, "discriminator.eta=-1");
        assert!(
            e.starts_with("invalid config (from the command line): field `discriminator.eta`")
                && e.ends_with("got -1"),
            "{e}"
        );
        // The file's own bad value, untouched by the flag: the file.
        let e = resolve(Some(&path), "seed=7");
        assert!(
            e.starts_with(&format!(
                "invalid config {}: field `ppo.clip`",
                path.display()
            )),
            "{e}"
        );
        // The flag breaks the file's value differently: the command line, over the file.
        let e = resolve(Some(&path), "ppo.clip=2");
        assert!(
            e.starts_with(&format!(
                "invalid config (from the command line, over {}): field `ppo.clip`",
                path.display()
            )) && e.contains("got 2"),
            "{e}"
        );
    }
}
