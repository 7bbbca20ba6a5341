//! TOML configuration of a run, with every default documented and validated once at load.
//!
//! One struct per component ([`PpoConfig`], [`DiscriminatorConfig`], [`ServiceConfig`],
//! [`TransportConfig`], [`ActorConfig`], [`EnvConfig`]) gathered in [`RunConfig`]. Every struct rejects unknown
//! keys (`deny_unknown_fields`) and every field has a default, so a config file only lists what it
//! changes. [`RunConfig::load`] parses and validates; its errors name the file and the field.

mod actor;
mod combat_preset;
mod demos;
mod diff;
mod discriminator;
pub(crate) mod env;
mod error;
mod overrides;
mod ppo;
mod service;
pub mod shorten;
mod tls;
mod transport;
mod valid;

pub use actor::{ActorConfig, MAX_ACTOR_IDS};
pub use demos::{DemosConfig, SolveConfig, SuboptimalConfig};
pub use diff::{FieldDifference, ResumeMismatch};
pub use discriminator::{
    DiscriminatorConfig, EtaSchedule, MAX_ETA, StateViewSetting, TransitionInput,
};
pub use env::{
    CoopNavConfig, CoopNavPersonalConfig, EnvConfig, PersonalTask, SmaxConfig, SmaxReward,
};
pub use error::ConfigError;
pub use ppo::{AdamSettings, PpoConfig, TimeLimit};
pub use service::{MAX_MESSAGE_LIMIT, ServiceConfig, sized_message_limit};
pub use tls::TlsConfig;
pub use transport::TransportConfig;
pub use valid::ValidConfig;

use crate::mode::Mode;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What a bearer token (`service.token`, `transport.grpc_token`) must be to travel in an HTTP/2
/// header; `pegmarl_proto::auth::is_valid_token` applies the same rule.
const TOKEN_RULE: &str = "must be non-empty visible ASCII (no spaces or control characters)";

/// Whether `token` satisfies [`TOKEN_RULE`].
pub fn is_valid_token(token: &str) -> bool {
    !token.is_empty() && token.bytes().all(|b| b.is_ascii_graphic())
}

/// Everything a training run needs. Defaults follow DESIGN §3 (the paper's Appendix).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Scenario name from the environment registry. Default `"lava-2"`.
    pub scenario: String,
    /// Algorithm mode. Default `pegmarl`.
    pub mode: Mode,
    /// Master seed; actors, envs and networks derive their seeds from it. Default `1`.
    pub seed: u64,
    /// Total environment steps to train for. Default `2_000_000`.
    pub total_env_steps: u64,
    /// Directory of personalized demonstrations; `None` generates BFS-expert demonstrations for
    /// gridworld scenarios. Default `None`.
    pub demos: Option<PathBuf>,
    /// Write a checkpoint every this many iterations (and at the end). Default `10`.
    pub checkpoint_every: u64,
    /// Also keep every checkpoint the learner writes, as
    /// `checkpoints/history/learner-<iteration>.ckpt` (what `pegmarl demos collect --source
    /// joint --target-win-rate` chooses from). Default `false`.
    pub checkpoint_history: bool,
    /// Write TensorBoard event files into the run's `tb/`: every metrics row as scalars while
    /// the run trains and the learning-curve images at the end (`tensorboard --logdir runs`).
    /// `--set tensorboard=false` turns them off. Default `true`.
    pub tensorboard: bool,
    /// MAPPO hyperparameters.
    pub ppo: PpoConfig,
    /// Discriminators and reward shaping.
    pub discriminator: DiscriminatorConfig,
    /// The discriminator service's network settings.
    pub service: ServiceConfig,
    /// iceoryx2 transport between actors and learner.
    pub transport: TransportConfig,
    /// Rollout actors.
    pub actors: ActorConfig,
    /// Environment settings (coopnav-wall episode lengths, self-collision, personalized tasks).
    pub env: EnvConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            scenario: "lava-2".to_owned(),
            mode: Mode::Pegmarl,
            seed: 1,
            total_env_steps: 2_000_000,
            demos: None,
            checkpoint_every: 10,
            checkpoint_history: false,
            tensorboard: true,
            ppo: PpoConfig::default(),
            discriminator: DiscriminatorConfig::default(),
            service: ServiceConfig::default(),
            transport: TransportConfig::default(),
            actors: ActorConfig::default(),
            env: EnvConfig::default(),
        }
    }
}

/// First line of every config pegmarl writes (`pegmarl config preset`, a run's config.toml).
pub const FORMAT_START: &str = "# pegmarl run config, format 1";

/// Last line of every config pegmarl writes: its absence marks a file cut short.
pub const FORMAT_END: &str = "# end of pegmarl run config";

/// A file whose first line is a pegmarl format marker must be of a known format and end with
/// [`FORMAT_END`]; a file without the marker (written by hand) may leave sections out.
fn check_format_markers(text: &str, path: Option<&Path>) -> Result<(), ConfigError> {
    let Some(first) = text.lines().next() else {
        return Ok(());
    };
    let Some(format) = first.trim().strip_prefix("# pegmarl run config, format ") else {
        return Ok(());
    };
    let parse = |message: String| ConfigError::Parse {
        file: source_name(path),
        message,
    };
    if first.trim() != FORMAT_START {
        return Err(parse(format!(
            "written in config format {format}, which this version of pegmarl does not know \
             (it reads format 1)"
        )));
    }
    if text.lines().last().map(str::trim) != Some(FORMAT_END) {
        let lines = text.lines().count();
        return Err(parse(format!(
            "the file was written by pegmarl but its last line `{FORMAT_END}` is missing: it \
             is cut short after {lines} lines (missing sections would silently take their \
             defaults); restore it or write it again"
        )));
    }
    Ok(())
}

/// Where a config came from, for error messages.
pub(crate) fn source_name(path: Option<&Path>) -> String {
    path.map_or_else(|| "<inline config>".to_owned(), |p| p.display().to_string())
}

impl RunConfig {
    /// Reads, parses and validates a TOML config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, Some(path))
    }

    /// Reads and parses a TOML config file without checking its values: the first half of
    /// [`ValidConfig::resolve`], which checks once after the command-line flags.
    pub fn parse_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Self::parse_toml_str(&text, Some(path))
    }

    /// Parses and validates TOML text; `path` (if any) is only used in error messages.
    /// A file with no settings at all (empty, or only comments) is an error rather than "all
    /// defaults": it is almost always a file caught while being written or a wrong path, and
    /// the defaults would quietly run another scenario (`scenario = "lava-2"`) under another
    /// run id.
    pub fn from_toml_str(text: &str, path: Option<&Path>) -> Result<Self, ConfigError> {
        let config = Self::parse_toml_str(text, path)?;
        config.validate().map_err(|e| e.in_file(path))?;
        Ok(config)
    }

    /// Parses TOML text without checking its values (an empty file is still an error, and so
    /// is a file written by pegmarl that was cut short: [`check_format_markers`]).
    fn parse_toml_str(text: &str, path: Option<&Path>) -> Result<Self, ConfigError> {
        check_format_markers(text, path)?;
        let has_setting = text.lines().any(|l| {
            let l = l.trim_start();
            !l.is_empty() && !l.starts_with('#')
        });
        if !has_setting {
            return Err(ConfigError::Parse {
                file: source_name(path),
                message: "the file has no settings (empty or only comments); write at least \
                          `scenario` and `mode`, e.g. with `pegmarl config preset`"
                    .to_owned(),
            });
        }
        toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: source_name(path),
            message: e.to_string(),
        })
    }

    /// The config as TOML text (the resolved config written into a run directory), between
    /// the format marker lines [`FORMAT_START`] and [`FORMAT_END`]: a file that begins with the
    /// first but lacks the second was cut short, and is refused rather than read with
    /// defaults for its missing sections.
    pub fn to_toml_string(&self) -> String {
        let body = toml::to_string_pretty(self).expect("a RunConfig always serialises to TOML");
        format!("{FORMAT_START}\n{body}{FORMAT_END}\n")
    }

    /// Writes the config as TOML to `path` atomically ([`crate::atomic_file::write_atomic`]):
    /// the run's other processes may be reading the file at that moment. A config with a token
    /// ([`RunConfig::has_secrets`]) is written readable by its owner only.
    pub fn write_toml(&self, path: &Path) -> std::io::Result<()> {
        let text = self.to_toml_string();
        let written = if self.has_secrets() {
            crate::atomic_file::write_atomic_private(path, text.as_bytes())
        } else {
            crate::atomic_file::write_atomic(path, text.as_bytes())
        };
        written.map_err(Into::into)
    }

    /// Whether the config holds a bearer token (`service.token`, `transport.grpc_token`); then
    /// [`RunConfig::write_toml`] writes a file only its owner can read.
    pub fn has_secrets(&self) -> bool {
        self.service.token.is_some() || self.transport.grpc_token.is_some()
    }

    /// The preset for a paper scenario and mode: the defaults with the scenario family's η
    /// ([`DiscriminatorConfig::default_eta`]), goal holds
    /// ([`DiscriminatorConfig::preset_goal_hold_steps`]), PPO learning rate
    /// ([`PpoConfig::preset_lr`]) and entropy coefficient ([`PpoConfig::preset_entropy_coef`]);
    /// the SMAX combat maps take the DM2 values of the paper's Tables instead
    /// (`combat_preset.rs`). Validation of the scenario name happens where the registry is
    /// consulted.
    pub fn preset(scenario: &str, mode: Mode) -> Self {
        let mut config = RunConfig {
            scenario: scenario.to_owned(),
            mode,
            ..RunConfig::default()
        };
        config.discriminator.eta = DiscriminatorConfig::default_eta(scenario, mode);
        config.discriminator.goal_hold_steps =
            DiscriminatorConfig::preset_goal_hold_steps(scenario);
        config.ppo.lr = PpoConfig::preset_lr(scenario);
        config.ppo.entropy_coef = PpoConfig::preset_entropy_coef(scenario);
        combat_preset::apply(&mut config);
        config
    }

    /// Steps per env of one chunk of an iteration's buffer: `ppo.buffer_steps` split over
    /// `actors.chunks_per_iteration × actors.envs_per_actor` envs (at least 1; the chunk count
    /// defaults to `actors.count`). Actors collect it and the learner sizes its chunks by it,
    /// so both must take it from here.
    pub fn chunk_steps_per_env(&self) -> usize {
        let envs = u64::from(self.actors.chunks()) * u64::from(self.actors.envs_per_actor);
        (self.ppo.buffer_steps / envs.max(1)).max(1) as usize
    }

    /// Checks every field's range. The error names the field (`ppo.clip`), not the file; use
    /// [`ConfigError::in_file`] to add the file.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let v = &mut error::Validator::default();
        v.check(!self.scenario.is_empty(), "scenario", "must not be empty");
        v.check(self.total_env_steps > 0, "total_env_steps", "must be > 0");
        v.check(self.checkpoint_every > 0, "checkpoint_every", "must be > 0");
        self.ppo.validate(v);
        self.discriminator.validate(v);
        if self.discriminator.goal_hold_steps > 0
            && let Ok(spec) = crate::env::scenario_spec(&self.scenario)
        {
            v.check(
                spec.stay_action().is_some(),
                "discriminator.goal_hold_steps",
                format!("must be 0 for `{}`: it has no stay action", self.scenario),
            );
        }
        self.service.validate(v);
        self.transport.validate(v);
        self.actors.validate(v);
        self.env.validate(v);
        v.finish()
    }
}

/// Whether a preset's scenario belongs to the continuous family (coopnav) rather than the
/// gridworlds: the presets differ per family ([`RunConfig::preset`]).
fn is_continuous_family(scenario: &str) -> bool {
    scenario.starts_with("coopnav")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_follow_the_design() {
        let c = RunConfig::default();
        assert_eq!(c.ppo.clip, 0.2);
        assert_eq!(c.ppo.epochs, 4);
        assert_eq!(c.ppo.buffer_steps, 4096);
        assert_eq!(c.ppo.lr, 1e-4);
        assert_eq!(c.ppo.gamma, 0.99);
        assert_eq!(c.ppo.gae_lambda, 0.95);
        assert_eq!(c.ppo.entropy_coef, 0.01);
        assert_eq!(c.ppo.value_coef, 0.5);
        assert_eq!(c.ppo.max_grad_norm, 0.5);
        assert_eq!(c.ppo.minibatches, 4);
        assert_eq!(c.ppo.hidden, vec![64]);
        assert_eq!(c.discriminator.hidden, vec![64, 64]);
        assert_eq!(c.discriminator.lr, 1e-4);
        // 4096 steps over 2 actors × 16 envs.
        assert_eq!(c.chunk_steps_per_env(), 128);
        c.validate().unwrap();
    }

    #[test]
    fn one_key_gives_defaults_for_the_rest_and_round_trips() {
        let c = RunConfig::from_toml_str("seed = 1 # the default\n", None).unwrap();
        assert_eq!(c, RunConfig::default());
        let text = c.to_toml_string();
        assert_eq!(RunConfig::from_toml_str(&text, None).unwrap(), c);
    }

    /// `transport.chunk_steps` never did anything and is no longer written; run directories
    /// written before carry it, and still load.
    #[test]
    fn a_config_with_the_removed_chunk_steps_key_loads_and_is_written_without_it() {
        let mut old = RunConfig::default().to_toml_string();
        old = old.replacen("[transport]\n", "[transport]\nchunk_steps = 1024\n", 1);
        assert!(old.contains("chunk_steps = 1024"));
        let c = RunConfig::from_toml_str(&old, None).unwrap();
        assert_eq!(c.transport.legacy_chunk_steps, Some(1024));
        assert!(!c.to_toml_string().contains("chunk_steps"));
    }

    /// A written config cut at any line boundary is refused (naming the file), where it used to
    /// load with defaults for its missing sections (a 4-actor run read back with 2); a file
    /// written by hand, without the marker, may still leave sections out.
    #[test]
    fn a_written_config_cut_short_is_refused_and_a_hand_written_one_may_be_partial() {
        let mut c = RunConfig::preset("lava-4", Mode::Pegmarl);
        c.actors.count = 4;
        let text = c.to_toml_string();
        assert!(text.starts_with(FORMAT_START) && text.ends_with(&format!("{FORMAT_END}\n")));
        assert_eq!(RunConfig::from_toml_str(&text, None).unwrap(), c);
        let lines: Vec<&str> = text.lines().collect();
        for cut in 2..lines.len() {
            let short = lines[..cut].join("\n") + "\n";
            let err = RunConfig::from_toml_str(&short, Some(Path::new("run/config.toml")))
                .expect_err("a cut config loaded");
            let msg = err.to_string();
            assert!(
                msg.contains("run/config.toml") && msg.contains("cut short"),
                "{msg}"
            );
        }
        let newer = text.replacen("format 1", "format 2", 1);
        let msg = RunConfig::from_toml_str(&newer, None)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("config format 2"), "{msg}");
        // Hand-written (no marker): defaults for the rest, as before.
        let partial = RunConfig::from_toml_str("scenario = \"lava-4\"\n", None).unwrap();
        assert_eq!(partial.actors.count, RunConfig::default().actors.count);
    }

    #[test]
    fn a_file_without_settings_is_an_error_naming_it() {
        // What an actor read when it opened config.toml while it was being rewritten.
        for text in ["", "\n  \n", "# only a comment\n"] {
            let err = RunConfig::from_toml_str(text, Some(Path::new("run/config.toml")))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("run/config.toml") && err.contains("no settings"),
                "{err}"
            );
        }
    }

    #[test]
    fn presets_set_the_measured_gridworld_eta_and_lr_and_the_paper_coopnav_ones() {
        let eta = |scenario, mode| RunConfig::preset(scenario, mode).discriminator.eta;
        let lr = |scenario, mode| RunConfig::preset(scenario, mode).ppo.lr;
        assert_eq!(eta("lava-2", Mode::Pegmarl), 0.02);
        assert_eq!(eta("door-hard", Mode::Dm2), 0.01);
        let hold = |scenario| {
            RunConfig::preset(scenario, Mode::Pegmarl)
                .discriminator
                .goal_hold_steps
        };
        assert_eq!(hold("door-hard"), 3);
        assert_eq!(hold("coopnav-wall"), 0);
        assert_eq!(eta("coopnav-wall", Mode::Pegmarl), 0.2);
        assert_eq!(eta("coopnav-wall", Mode::Dm2), 0.1);
        assert_eq!(eta("lava-4", Mode::Magail), 1.0);
        assert_eq!(lr("door-hard", Mode::Pegmarl), 1e-3);
        assert_eq!(lr("lava-3", Mode::Mappo), 1e-3);
        assert_eq!(lr("coopnav-wall", Mode::Pegmarl), 1e-4);
        let entropy = |scenario| RunConfig::preset(scenario, Mode::Dm2).ppo.entropy_coef;
        assert_eq!(entropy("door-hard"), 0.03);
        assert_eq!(entropy("door-easy"), 0.03);
        assert_eq!(entropy("lava-4"), 0.03);
        assert_eq!(entropy("coopnav-wall"), 0.01);
        assert_eq!(
            DiscriminatorConfig::paper_eta("door-hard", Mode::Pegmarl),
            0.05
        );
        assert_eq!(DiscriminatorConfig::paper_eta("lava-2", Mode::Dm2), 0.02);
        // The struct default stays the paper's learning rate.
        assert_eq!(PpoConfig::default().lr, 1e-4);
    }

    #[test]
    fn goal_holds_are_refused_where_the_scenario_has_no_stay_action() {
        let mut c = RunConfig::preset("coopnav-wall", Mode::Pegmarl);
        c.discriminator.goal_hold_steps = 3;
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("discriminator.goal_hold_steps"), "{err}");
        c.scenario = "door-hard".into();
        c.validate().unwrap();
    }

    #[test]
    fn unknown_key_names_file_and_key() {
        let err = RunConfig::from_toml_str("[ppo]\nclipp = 0.3\n", Some(Path::new("run.toml")))
            .unwrap_err()
            .to_string();
        assert!(err.contains("run.toml"), "{err}");
        assert!(err.contains("clipp"), "{err}");
    }

    #[test]
    fn unknown_top_level_key_is_rejected() {
        let err = RunConfig::from_toml_str("sead = 3\n", Some(Path::new("a.toml")))
            .unwrap_err()
            .to_string();
        assert!(err.contains("a.toml") && err.contains("sead"), "{err}");
    }

    #[test]
    fn out_of_range_value_names_file_and_field() {
        let err = RunConfig::from_toml_str("[ppo]\nclip = -0.1\n", Some(Path::new("bad.toml")))
            .unwrap_err();
        match &err {
            ConfigError::Invalid { file, field, .. } => {
                assert_eq!(file, "bad.toml");
                assert_eq!(field, "ppo.clip");
            }
            other => panic!("expected Invalid, got {other:?}"),
        }
        let text = err.to_string();
        assert!(
            text.contains("bad.toml") && text.contains("ppo.clip"),
            "{text}"
        );
    }

    #[cfg(unix)]
    #[test]
    fn a_config_with_a_token_is_written_for_its_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.toml");
        let mut c = RunConfig::default();
        assert!(!c.has_secrets());
        c.transport.grpc_token = Some("s3cret".into());
        assert!(c.has_secrets());
        c.write_toml(&path).unwrap();
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "{mode:o}");
        assert_eq!(RunConfig::load(&path).unwrap(), c);
    }

    #[test]
    fn tokens_must_be_able_to_travel_in_a_header() {
        for (section, field) in [("service", "token"), ("transport", "grpc_token")] {
            for bad in ["", "two words", "tab\there", "caf\u{e9}"] {
                let text = format!("[{section}]\n{field} = {bad:?}\n");
                let err = RunConfig::from_toml_str(&text, Some(Path::new("t.toml"))).unwrap_err();
                match &err {
                    ConfigError::Invalid { field: f, .. } => {
                        assert_eq!(f, &format!("{section}.{field}"), "{text}");
                    }
                    other => panic!("{text}: expected Invalid, got {other:?}"),
                }
            }
            let ok = format!("[{section}]\n{field} = \"A-z_0.9~+/=\"\n");
            RunConfig::from_toml_str(&ok, None).unwrap();
        }
    }

    #[test]
    fn wrong_type_is_a_parse_error_naming_the_key() {
        let err = RunConfig::from_toml_str("seed = \"one\"\n", Some(Path::new("t.toml")))
            .unwrap_err()
            .to_string();
        assert!(err.contains("t.toml") && err.contains("seed"), "{err}");
    }

    #[test]
    fn missing_file_names_the_file() {
        let err = RunConfig::load(Path::new("/nonexistent/run.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/run.toml"), "{err}");
    }

    #[test]
    fn nan_values_are_rejected() {
        let err = RunConfig::from_toml_str("[ppo]\nlr = nan\n", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("ppo.lr"), "{err}");
    }
}
