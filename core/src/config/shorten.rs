//! Shortened runs for checks of documented command lines: `PEGMARL_MAX_STEPS` caps the training
//! budget (`total_env_steps`) of every config a process resolves, and `PEGMARL_MAX_EPISODES` the
//! episode count of every command that plays episodes (`--episodes` and its default). Unset or
//! empty: nothing is capped. `scripts/check_docs.sh` sets both, so that the README's and docs'
//! commands run as written in seconds; a shortened run says so in its log and its config.toml
//! holds the capped budget.

use super::ConfigError;

/// Caps `total_env_steps` (and so `--steps`) of every resolved config.
pub const MAX_STEPS_VAR: &str = "PEGMARL_MAX_STEPS";

/// Caps every `--episodes` (and its default).
pub const MAX_EPISODES_VAR: &str = "PEGMARL_MAX_EPISODES";

/// The cap `var` sets: `None` when it is unset or empty, an error naming the variable when it
/// is not a positive integer.
pub fn cap_from_env(var: &str) -> Result<Option<u64>, ConfigError> {
    parse_cap(var, std::env::var(var).ok().as_deref())
}

/// [`cap_from_env`] of a given value.
fn parse_cap(var: &str, value: Option<&str>) -> Result<Option<u64>, ConfigError> {
    match value.map(str::trim) {
        None | Some("") => Ok(None),
        Some(v) => match v.parse::<u64>() {
            Ok(n) if n > 0 => Ok(Some(n)),
            _ => Err(ConfigError::Environment {
                var: var.to_owned(),
                value: v.to_owned(),
                reason: "must be a positive integer (or unset)".to_owned(),
            }),
        },
    }
}

/// `n` capped by `var`'s value (logged when the cap shortens it); `what` names the count.
pub fn capped(var: &str, what: &str, n: u64) -> Result<u64, ConfigError> {
    Ok(match cap_from_env(var)? {
        Some(cap) if cap < n => {
            tracing::warn!(
                env = var,
                what,
                requested = n,
                cap,
                "shortened by the environment"
            );
            cap
        }
        _ => n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unset_or_empty_caps_nothing_and_a_bad_value_names_the_variable() {
        assert_eq!(parse_cap(MAX_STEPS_VAR, None).unwrap(), None);
        assert_eq!(parse_cap(MAX_STEPS_VAR, Some(" ")).unwrap(), None);
        assert_eq!(
            parse_cap(MAX_STEPS_VAR, Some("20000")).unwrap(),
            Some(20_000)
        );
        for bad in ["0", "-3", "1e4", "many"] {
            let err = parse_cap(MAX_EPISODES_VAR, Some(bad))
                .unwrap_err()
                .to_string();
            assert!(err.contains(MAX_EPISODES_VAR) && err.contains(bad), "{err}");
        }
    }
}
