//! Configuration errors: every one names where the config came from (the file, or the
//! command line for a value a flag set) and, where it applies, the field.

use std::path::{Path, PathBuf};

/// Why a config could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {}: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML did not parse or did not fit the schema (unknown key, wrong type). The message
    /// from the TOML parser names the key and the line.
    #[error("invalid config {file}: {message}")]
    Parse {
        /// The file (or `<inline config>`).
        file: String,
        /// The parser's message.
        message: String,
    },
    /// A value is out of range.
    #[error("invalid config{}: field `{field}` {reason}", origin(file))]
    Invalid {
        /// Where the value came from: the file (or `<inline config>`), `(from the command
        /// line)` ([`ConfigError::from_flags`]), or empty where validation alone cannot tell.
        file: String,
        /// Dotted path of the field, e.g. `ppo.clip`.
        field: String,
        /// What is wrong, e.g. `must be in (0, 1), got 1.5`.
        reason: String,
    },
    /// An environment variable that changes configs (`PEGMARL_MAX_STEPS`, …) has a bad value.
    #[error("environment variable {var}={value:?}: {reason}")]
    Environment {
        /// The variable.
        var: String,
        /// Its value.
        value: String,
        /// What is wrong.
        reason: String,
    },
}

impl ConfigError {
    /// Attaches the file name to an error produced by validation.
    pub fn in_file(self, path: Option<&Path>) -> Self {
        match self {
            ConfigError::Invalid { field, reason, .. } => ConfigError::Invalid {
                file: super::source_name(path),
                field,
                reason,
            },
            other => other,
        }
    }

    /// Marks an error produced by validation as caused by command-line flags (`--set`,
    /// `--steps`, …) applied over `file` (if any), so that the message does not send the
    /// reader to a file that holds another value, or to no file at all.
    pub fn from_flags(self, file: Option<&Path>) -> Self {
        match self {
            ConfigError::Invalid { field, reason, .. } => ConfigError::Invalid {
                file: match file {
                    None => "(from the command line)".to_owned(),
                    Some(path) => format!("(from the command line, over {})", path.display()),
                },
                field,
                reason,
            },
            other => other,
        }
    }

    /// The field and reason of a range violation.
    pub(crate) fn violation(&self) -> Option<(&str, &str)> {
        match self {
            ConfigError::Invalid { field, reason, .. } => Some((field, reason)),
            _ => None,
        }
    }
}

/// ` FILE` for the message of an invalid value, nothing where the origin is not known.
fn origin(file: &str) -> String {
    if file.is_empty() {
        String::new()
    } else {
        format!(" {file}")
    }
}

/// Collects the first range violation while each section checks its fields.
#[derive(Debug, Default)]
pub struct Validator {
    first: Option<(String, String)>,
}

impl Validator {
    /// Records `field` as invalid with `reason` unless `ok`.
    pub fn check(&mut self, ok: bool, field: &str, reason: impl Into<String>) {
        if !ok && self.first.is_none() {
            self.first = Some((field.to_owned(), reason.into()));
        }
    }

    /// `value` must be finite and strictly positive.
    pub fn positive(&mut self, value: f64, field: &str) {
        self.check(
            value.is_finite() && value > 0.0,
            field,
            format!("must be finite and > 0, got {value}"),
        );
    }

    /// `value` must be finite and `>= 0`.
    pub fn non_negative(&mut self, value: f64, field: &str) {
        self.check(
            value.is_finite() && value >= 0.0,
            field,
            format!("must be finite and >= 0, got {value}"),
        );
    }

    /// `value` must lie in `[lo, hi]`.
    pub fn in_closed(&mut self, value: f64, lo: f64, hi: f64, field: &str) {
        self.check(
            value.is_finite() && (lo..=hi).contains(&value),
            field,
            format!("must be in [{lo}, {hi}], got {value}"),
        );
    }

    /// `value` must lie in `(lo, hi)`.
    pub fn in_open(&mut self, value: f64, lo: f64, hi: f64, field: &str) {
        self.check(
            value.is_finite() && value > lo && value < hi,
            field,
            format!("must be in ({lo}, {hi}), got {value}"),
        );
    }

    /// Every hidden layer size must be in `[1, 4096]` (an empty list is a linear model).
    pub fn layer_sizes(&mut self, sizes: &[usize], field: &str) {
        self.check(
            sizes.iter().all(|&s| s > 0 && s <= 4096),
            field,
            format!("every hidden size must be in [1, 4096], got {sizes:?}"),
        );
    }

    /// The first violation, as a [`ConfigError::Invalid`] without a file.
    pub fn finish(&mut self) -> Result<(), ConfigError> {
        match self.first.take() {
            None => Ok(()),
            Some((field, reason)) => Err(ConfigError::Invalid {
                file: String::new(),
                field,
                reason,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn invalid(file: &str) -> ConfigError {
        ConfigError::Invalid {
            file: file.to_owned(),
            field: "ppo.clip".to_owned(),
            reason: "must be in (0, 1), got 1.5".to_owned(),
        }
    }

    #[test]
    fn the_message_names_the_origin_or_leaves_no_gap() {
        assert_eq!(
            invalid("run.toml").to_string(),
            "invalid config run.toml: field `ppo.clip` must be in (0, 1), got 1.5"
        );
        assert_eq!(
            invalid("").to_string(),
            "invalid config: field `ppo.clip` must be in (0, 1), got 1.5"
        );
        assert_eq!(
            invalid("").from_flags(None).to_string(),
            "invalid config (from the command line): field `ppo.clip` must be in (0, 1), got 1.5"
        );
        assert_eq!(
            invalid("run.toml")
                .from_flags(Some(Path::new("run.toml")))
                .to_string(),
            "invalid config (from the command line, over run.toml): field `ppo.clip` must be in \
             (0, 1), got 1.5"
        );
    }
}
