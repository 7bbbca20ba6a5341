//! `pegmarl demos inspect`: size and returns of every agent of a set, and a visitation heatmap.

use clap::Args;
use pegmarl_core::config::DemosConfig;
use pegmarl_core::demo::{inspect_set, read_demo_set};
use pegmarl_viz::demo_heatmap::visitation_heatmap;
use pegmarl_viz::render::png::write_png;
use std::path::PathBuf;

/// Arguments of `pegmarl demos inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Demonstration directory.
    dir: PathBuf,
    /// Print one JSON object (`{"agents": [{"agent", "samples", "episodes", "mean_return",
    /// "min_return", "max_return", ...}]}`) instead of a table.
    #[arg(long)]
    json: bool,
    /// Heatmap PNG to write; default DIR/heatmap.png.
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
    let heatmap = a.heatmap.unwrap_or_else(|| a.dir.join("heatmap.png"));
    write_png(&visitation_heatmap(&set)?, &heatmap)?;
    if a.json {
        let mut value = serde_json::to_value(&report)?;
        value["heatmap"] = serde_json::json!(heatmap.display().to_string());
        println!("{value}");
    } else {
        println!("{} ({})", report.scenario, report.source);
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
        eprintln!("wrote {}", heatmap.display());
    }
    Ok(())
}
