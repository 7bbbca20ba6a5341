//! `pegmarl demos inspect`: size and returns of every agent of a set, and a visitation heatmap.

use anyhow::Context;
use clap::Args;
use pegmarl_core::config::DemosConfig;
use pegmarl_core::demo::format::PROVENANCE;
use pegmarl_core::demo::{inspect_set, read_demo_set};
use pegmarl_core::env::{ScenarioKind, scenario_spec};
use pegmarl_viz::demo_heatmap::visitation_heatmap;
use pegmarl_viz::render::png::write_png;
use std::path::{Path, PathBuf};

/// Arguments of `pegmarl demos inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Demonstration directory.
    dir: PathBuf,
    /// Print one JSON object (`{"agents": [{"agent", "samples", "episodes", "mean_return",
    /// "min_return", "max_return", ...}]}`) instead of a table.
    #[arg(long)]
    json: bool,
    /// Heatmap PNG to write; default DIR/heatmap.png (none for the combat maps).
    #[arg(long)]
    heatmap: Option<PathBuf>,
    /// The collection settings the set was made with (`demos collect --config`): its `[env]`
    /// is the personalized MDP the returns are replayed in. Default: the default settings.
    #[arg(long)]
    config: Option<PathBuf>,
}

/// Runs `pegmarl demos inspect`.
pub fn run(a: InspectArgs) -> anyhow::Result<()> {
    let config = match &a.config {
        Some(path) => DemosConfig::load(path)?,
        None => DemosConfig::default(),
    };
    let set = read_demo_set(&a.dir)?;
    let report = inspect_set(&set, &config.env)?;
    // Combat maps have no heatmap (their units move on a continuous battlefield the heatmaps do
    // not draw); every other scenario gets one.
    let combat = matches!(scenario_spec(&set.scenario)?.kind, ScenarioKind::Combat);
    let heatmap = if combat {
        None
    } else {
        let path = a.heatmap.unwrap_or_else(|| a.dir.join("heatmap.png"));
        write_png(&visitation_heatmap(&set)?, &path)?;
        Some(path)
    };
    let success_rate = recorded_success_rate(&a.dir)?;
    if a.json {
        let mut value = serde_json::to_value(&report)?;
        value["heatmap"] = serde_json::json!(heatmap.as_ref().map(|h| h.display().to_string()));
        value["success_rate"] = serde_json::json!(success_rate);
        println!("{value}");
    } else {
        println!("{} ({})", report.scenario, report.source);
        if let Some(rate) = success_rate {
            let what = if combat { "win rate" } else { "success rate" };
            println!("{what} of the recorded episodes: {:.1} %", 100.0 * rate);
        }
        println!("agent  view         dims  actions  samples  episodes  mean return  min     max");
        for r in &report.agents {
            println!(
                "{:<6} {:<12} {:<5} {:<8} {:<8} {:<9} {:<12.3} {:<7.3} {:.3}",
                r.agent,
                r.view.as_str(),
                r.state_dims,
                r.num_actions,
                r.samples,
                r.episodes,
                r.mean_return,
                r.min_return,
                r.max_return
            );
        }
        match &heatmap {
            Some(path) => eprintln!("wrote {}", path.display()),
            None => eprintln!("no heatmap for a combat map"),
        }
    }
    Ok(())
}

/// The success (a combat map's win) rate of the set's episodes, where its collection recorded
/// one (`collection.json`'s `success_rate`: joint sets); `None` otherwise.
fn recorded_success_rate(dir: &Path) -> anyhow::Result<Option<f64>> {
    let path = dir.join(PROVENANCE);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let record: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not valid JSON", path.display()))?;
    Ok(record["success_rate"]
        .as_f64()
        .filter(|r| (0.0..=1.0).contains(r)))
}
