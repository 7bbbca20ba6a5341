//! `pegmarl config`: check a config file, print a preset or the defaults.

use anyhow::Context;
use clap::Subcommand;
use pegmarl_core::config::RunConfig;
use pegmarl_core::mode::Mode;
use std::path::PathBuf;

/// Subcommands of `pegmarl config`.
#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Parse and validate a config file; print the resolved config (every default filled in).
    Check {
        /// The TOML file.
        file: PathBuf,
    },
    /// Print the preset for a paper scenario and mode as TOML, with a run id of its own
    /// (`<scenario>-<mode>-<8 hex digits>`), so that two runs started by hand from two presets
    /// never share actors or shared-memory services.
    Preset {
        /// Scenario name, e.g. `lava-2`, `door-hard`, `coopnav-wall`.
        #[arg(long)]
        scenario: String,
        /// Algorithm mode: mappo, magail, dm2 or pegmarl.
        #[arg(long)]
        mode: Mode,
        /// Write to this file instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Runs a `pegmarl config` subcommand.
pub fn run(command: ConfigCommand) -> anyhow::Result<()> {
    match command {
        ConfigCommand::Check { file } => {
            let config = RunConfig::load(&file)?;
            print!("{}", config.to_toml_string());
            Ok(())
        }
        ConfigCommand::Preset {
            scenario,
            mode,
            out,
        } => {
            let mut config = RunConfig::preset(&scenario, mode);
            config.transport.run_id = fresh_run_id(&scenario, mode);
            let text = config.to_toml_string();
            match out {
                Some(path) => std::fs::write(&path, text)
                    .with_context(|| format!("writing preset to {}", path.display())),
                None => {
                    print!("{text}");
                    Ok(())
                }
            }
        }
    }
}

/// A run id no other preset printed on this host: scenario, mode and 32 bits of the time and
/// process id.
fn fresh_run_id(scenario: &str, mode: Mode) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mixed = (nanos ^ (u64::from(std::process::id()) << 32)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    format!("{scenario}-{mode}-{:08x}", mixed >> 32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_gets_a_valid_run_id_of_its_own() {
        let a = fresh_run_id("coopnav-wall", Mode::Pegmarl);
        let b = fresh_run_id("coopnav-wall", Mode::Pegmarl);
        assert_ne!(a, b);
        assert!(a.starts_with("coopnav-wall-pegmarl-"), "{a}");
        let mut config = RunConfig::preset("coopnav-wall", Mode::Pegmarl);
        config.transport.run_id = a;
        config.validate().unwrap();
    }
}
