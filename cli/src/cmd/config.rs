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
    /// Print the preset for a paper scenario and mode as TOML.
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
            let text = RunConfig::preset(&scenario, mode).to_toml_string();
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
