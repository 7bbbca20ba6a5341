//! Algorithm modes and discriminator reward forms (DESIGN §3).
//!
//! All four modes share the learner and the discriminator service; they differ only in the reward
//! that PPO optimises.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Which reward PPO optimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Environment reward only; no discriminator.
    Mappo,
    /// `−log(1 − D_φ)` only (no environment reward).
    Magail,
    /// `r − η·log(1 − D_φ)`: behavior discriminator only.
    Dm2,
    /// `r − η·D_φ̄·log(1 − D_φ)`: behavior and transition discriminators.
    Pegmarl,
}

impl Mode {
    /// Every mode, in the order of the paper's comparison tables.
    pub const ALL: [Mode; 4] = [Mode::Mappo, Mode::Magail, Mode::Dm2, Mode::Pegmarl];

    /// The lowercase name used in configs, CLIs and file names.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Mappo => "mappo",
            Mode::Magail => "magail",
            Mode::Dm2 => "dm2",
            Mode::Pegmarl => "pegmarl",
        }
    }

    /// Whether this mode queries the discriminator service at all.
    pub fn uses_discriminator(self) -> bool {
        self != Mode::Mappo
    }

    /// Whether this mode needs the transition discriminator `D_φ̄`.
    pub fn uses_transition_discriminator(self) -> bool {
        self == Mode::Pegmarl
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Error for an unknown mode or reward form name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {kind} `{name}`, expected one of: {expected}")]
pub struct UnknownName {
    /// What was being parsed (`mode`, `reward form`).
    pub kind: &'static str,
    /// The name given.
    pub name: String,
    /// The accepted names.
    pub expected: &'static str,
}

impl FromStr for Mode {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Mode::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| UnknownName {
                kind: "mode",
                name: s.to_owned(),
                expected: "mappo, magail, dm2, pegmarl",
            })
    }
}

/// How a discriminator probability `D` becomes a reward term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RewardForm {
    /// `−log(1 − D)` (the paper's form).
    #[default]
    NegLogOneMinusD,
    /// `log D − log(1 − D)`, i.e. the logit (the form of the authors' SMAC code).
    Logit,
}

impl RewardForm {
    /// The snake_case name used in configs.
    pub fn as_str(self) -> &'static str {
        match self {
            RewardForm::NegLogOneMinusD => "neg_log_one_minus_d",
            RewardForm::Logit => "logit",
        }
    }
}

impl fmt::Display for RewardForm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for RewardForm {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "neg_log_one_minus_d" => Ok(RewardForm::NegLogOneMinusD),
            "logit" => Ok(RewardForm::Logit),
            _ => Err(UnknownName {
                kind: "reward form",
                name: s.to_owned(),
                expected: "neg_log_one_minus_d, logit",
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_names_round_trip() {
        for m in Mode::ALL {
            assert_eq!(m.as_str().parse::<Mode>().unwrap(), m);
        }
        let err = "ppo".parse::<Mode>().unwrap_err();
        assert!(err.to_string().contains("unknown mode `ppo`"), "{err}");
    }

    #[test]
    fn only_non_mappo_modes_use_the_service() {
        assert!(!Mode::Mappo.uses_discriminator());
        assert!(Mode::Dm2.uses_discriminator() && !Mode::Dm2.uses_transition_discriminator());
        assert!(Mode::Pegmarl.uses_transition_discriminator());
    }
}
