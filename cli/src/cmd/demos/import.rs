//! `pegmarl demos import`: one agent's plain states/actions files into a demonstration
//! directory.

use anyhow::{Context, ensure};
use clap::Args;
use pegmarl_core::demo::plain::{DEFAULT_TOLERANCE, PlainImport};
use pegmarl_core::demo::{
    DemoSet, FORMAT_VERSION, Manifest, import_plain, read_agent, write_agent, write_demo_set,
};
use pegmarl_core::env::scenario_spec;
use std::path::PathBuf;

/// Arguments of `pegmarl demos import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// Joint scenario the demonstrations belong to, e.g. lava-4.
    #[arg(long)]
    scenario: String,
    /// Agent index (0-based) of the demonstrations.
    #[arg(long)]
    agent: usize,
    /// States file: one row per step, space-separated numbers (gridworld: the cell's row and
    /// column; coopnav-wall: the 8 personal-view values).
    #[arg(long)]
    states: PathBuf,
    /// Actions file: one integer per row.
    #[arg(long)]
    actions: PathBuf,
    /// Largest difference per value between a row and the state the replay reached.
    #[arg(long, default_value_t = DEFAULT_TOLERANCE)]
    tolerance: f32,
    /// Continuous scenarios (coopnav-wall): steps of every episode, where episodes split.
    /// Default: the personalized MDP's own length (25).
    #[arg(long)]
    episode_steps: Option<u32>,
    /// Demonstration directory (created). The manifest is written once every agent of the
    /// scenario has been imported into it.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `pegmarl demos import`.
pub fn run(a: ImportArgs) -> anyhow::Result<()> {
    ensure!(
        a.tolerance.is_finite() && a.tolerance >= 0.0,
        "--tolerance must be finite and >= 0, got {}",
        a.tolerance
    );
    let joint = scenario_spec(&a.scenario)?;
    ensure!(
        !joint.is_personalized(),
        "--scenario must be a joint scenario (e.g. lava-4), got `{}`",
        a.scenario
    );
    ensure!(
        a.agent < joint.num_agents,
        "--agent {} out of range: `{}` has {}",
        a.agent,
        joint.name,
        pegmarl_core::env::spec::agent_ids_text(joint.num_agents)
    );
    let settings = PlainImport {
        tolerance: a.tolerance,
        episode_steps: a.episode_steps,
        ..PlainImport::default()
    };
    let imported = import_plain(&joint.name, a.agent, &a.states, &a.actions, &settings)?;
    let demos = imported.demos;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    // Every other agent already in the directory must belong to the same scenario.
    let mut present = Vec::new();
    for k in 0..joint.num_agents {
        if k == a.agent || !a.out.join(format!("agent{k}.meta.json")).exists() {
            continue;
        }
        let other = read_agent(&a.out, k as u32)?;
        ensure!(
            other.scenario == joint.name,
            "{} holds agent {k} of scenario `{}`, not `{}`",
            a.out.display(),
            other.scenario,
            joint.name
        );
        present.push(other);
    }
    let meta = demos.meta();
    let missing: Vec<usize> = (0..joint.num_agents)
        .filter(|&k| k != a.agent && !present.iter().any(|d| d.agent as usize == k))
        .collect();
    if missing.is_empty() {
        let mut agents = present;
        agents.push(demos);
        agents.sort_by_key(|d| d.agent);
        let set = DemoSet {
            scenario: joint.name.clone(),
            source: "import".to_owned(),
            agents,
        };
        write_demo_set(&a.out, &set)?;
    } else {
        write_agent(&a.out, &demos)?;
    }
    let manifest = missing.is_empty().then(|| Manifest {
        format_version: FORMAT_VERSION,
        scenario: joint.name.clone(),
        num_agents: joint.num_agents as u32,
        source: "import".to_owned(),
    });
    println!(
        "{}",
        serde_json::json!({
            "agent": meta.agent,
            "rows": meta.rows,
            "episodes": meta.episodes,
            "max_deviation": imported.max_deviation,
            "returns": meta.returns,
            "missing_agents": missing,
            "manifest": manifest,
        })
    );
    Ok(())
}
