//! `pegmarl env replay`: steps recorded SMAX episodes through this port with the recorded
//! random draws and prints every step's state, rewards, flags, observations and masks as JSON
//! (what `scripts/crosscheck/smax.py` compares with JaxMARL's SMAX).
//!
//! Files (JSON):
//! - `--state`: `{"scenario": "smax-5m_vs_6m", "episodes": [{"positions": [[x, y], ...],
//!   "step": 0}, ...]}`, one reset state per episode (every unit's position, allies first);
//! - `--actions`: `{"episodes": [{"steps": [{"ally_actions": [...], "heuristic_targets": [...],
//!   "cooldown_deviations": [[...], ... 8 rows]}, ...]}, ...]}`.
//!
//! Output: `{"scenario": ..., "episodes": [[step, ...], ...]}` with the fields of
//! [`ReplayedStep`](pegmarl_core::env::smax::replay::ReplayedStep).

use anyhow::{Context, ensure};
use clap::Args;
use pegmarl_core::config::EnvConfig;
use pegmarl_core::env::smax::SmaxLayout;
use pegmarl_core::env::smax::replay::{RecordedEpisode, RecordedStart, replay};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Options of `pegmarl env replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// SMAX scenario (`smax-5m_vs_6m`, `smax-3s_vs_4z`); must match the state file's.
    #[arg(long)]
    pub scenario: String,
    /// JSON file of reset states, one per episode.
    #[arg(long)]
    pub state: PathBuf,
    /// JSON file of ally actions and random draws, one list of steps per episode.
    #[arg(long)]
    pub actions: PathBuf,
    /// Print the replay as JSON on stdout (the only output format; kept for symmetry with the
    /// other commands' `--json`).
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StateFile {
    scenario: String,
    episodes: Vec<RecordedStart>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ActionFile {
    episodes: Vec<RecordedEpisode>,
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a valid file", path.display()))
}

/// Runs `pegmarl env replay`.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let env = EnvConfig::default();
    let layout = SmaxLayout::new(&args.scenario, &env.smax).with_context(|| {
        format!(
            "--scenario `{}` is not an SMAX scenario (smax-5m_vs_6m, smax-3s_vs_4z)",
            args.scenario
        )
    })?;
    let states: StateFile = read_json(&args.state)?;
    ensure!(
        states.scenario == args.scenario,
        "{}: `scenario` is `{}`, but --scenario is `{}`",
        args.state.display(),
        states.scenario,
        args.scenario
    );
    let actions: ActionFile = read_json(&args.actions)?;
    let episodes = replay(&layout, &states.episodes, &actions.episodes).with_context(|| {
        format!(
            "replaying {} with {}",
            args.state.display(),
            args.actions.display()
        )
    })?;
    let report = serde_json::json!({ "scenario": args.scenario, "episodes": episodes });
    println!("{report}");
    Ok(())
}
