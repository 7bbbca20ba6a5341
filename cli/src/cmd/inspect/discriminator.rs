//! `pegmarl inspect discriminator`: the discriminator maps of a gridworld run
//! (`pegmarl_discriminator::inspect`) drawn as one figure per agent and map, plus `maps.json`.

use anyhow::Context;
use clap::Args;
use pegmarl_core::env::grid::{ACTION_NAMES, GridLayout};
use pegmarl_core::mode::Mode;
use pegmarl_discriminator::inspect::{AgentMaps, CellMaps, RunDiscriminators};
use pegmarl_viz::render::figure::{ColourBar, Figure, Panel};
use pegmarl_viz::render::heatmap::grid_panel;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Arguments of `pegmarl inspect discriminator`.
#[derive(Debug, Args)]
pub struct DiscriminatorArgs {
    /// Run directory of `pegmarl train` on a gridworld (lava-*, door-*) in mode pegmarl, dm2 or
    /// magail: its `config.toml` and `checkpoints/discriminator/discriminator.ckpt` are read.
    #[arg(long)]
    run_dir: PathBuf,
    /// Model version (updates applied) of the discriminator checkpoint to read. A run keeps only
    /// its latest discriminator checkpoint (rewritten with the learner's every
    /// `checkpoint_every` iterations and when the service stops), so any other version is an
    /// error that names the one kept. Default: the latest.
    #[arg(long, value_name = "K")]
    checkpoint: Option<u64>,
    /// Output directory (created): `maps.json` and, per agent i, `agent<i>-behavior.png`,
    /// `agent<i>-bonus.png` and in pegmarl `agent<i>-transition-moved.png`,
    /// `agent<i>-transition-blocked.png`, `agent<i>-bonus-blocked.png`.
    #[arg(long)]
    out: PathBuf,
}

/// `maps.json`.
#[derive(Debug, Serialize)]
struct MapsReport<'a> {
    run_dir: &'a Path,
    checkpoint: &'a Path,
    scenario: &'a str,
    mode: Mode,
    reward_form: pegmarl_core::mode::RewardForm,
    eta: f64,
    d_clamp: f64,
    model_version: u64,
    iteration: u64,
    rows: usize,
    cols: usize,
    actions: &'a [&'a str],
    agents: &'a [AgentMaps],
}

/// One map of an agent: which per-action values of a cell it shows. (Titles write φ̄ as `φ¯`:
/// the embedded font's renderer misplaces a combining macron.)
struct MapKind {
    /// File name after `agent<i>-`.
    file: &'static str,
    /// What the values are.
    title: &'static str,
    /// The values of a cell (`None` outside pegmarl for the transition maps).
    values: fn(&CellMaps) -> Option<&[f32]>,
    /// `D` maps share the scale [0, 1]; bonus maps the range of the agent's bonuses.
    probability: bool,
}

const MAPS: [MapKind; 5] = [
    MapKind {
        file: "behavior",
        title: "behavior discriminator D_φ(s, a)",
        values: |c| Some(&c.d_behavior),
        probability: true,
    },
    MapKind {
        file: "transition-moved",
        title: "transition discriminator D_φ¯(s, a, s'), the move succeeds",
        values: |c| c.transition.as_ref().map(|t| &t.d_moved[..]),
        probability: true,
    },
    MapKind {
        file: "transition-blocked",
        title: "transition discriminator D_φ¯(s, a, s' = s), the move is blocked",
        values: |c| c.transition.as_ref().map(|t| &t.d_blocked[..]),
        probability: true,
    },
    MapKind {
        file: "bonus",
        title: "shaping bonus (shaped − environment reward), s' where the move leads",
        values: |c| Some(&c.bonus),
        probability: false,
    },
    MapKind {
        file: "bonus-blocked",
        title: "shaping bonus η·D_φ¯(s, a, s)·T(D_φ), the move is blocked",
        values: |c| c.transition.as_ref().map(|t| &t.bonus_blocked[..]),
        probability: false,
    },
];

/// Runs `pegmarl inspect discriminator`.
pub fn run(args: DiscriminatorArgs) -> anyhow::Result<()> {
    let run = RunDiscriminators::load(&args.run_dir, args.checkpoint)
        .with_context(|| format!("inspecting {}", args.run_dir.display()))?;
    let maps: Vec<AgentMaps> = (0..run.restored.agents.len())
        .map(|a| run.agent_maps(a))
        .collect();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let json_path = args.out.join("maps.json");
    let report = MapsReport {
        run_dir: &args.run_dir,
        checkpoint: &run.checkpoint,
        scenario: &run.config.scenario,
        mode: run.config.mode,
        reward_form: run.config.discriminator.reward_form,
        eta: run.eta(),
        d_clamp: run.config.discriminator.d_clamp,
        model_version: run.restored.version,
        iteration: run.restored.iteration,
        rows: run.layout.rows,
        cols: run.layout.cols,
        actions: &ACTION_NAMES,
        agents: &maps,
    };
    pegmarl_core::atomic_file::write_atomic(&json_path, &serde_json::to_vec_pretty(&report)?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    let mut pngs = Vec::new();
    for agent_maps in &maps {
        for (file, figure) in agent_figures(&run, agent_maps) {
            let path = args.out.join(file);
            figure.write_png(&path)?;
            pngs.push(path.display().to_string());
        }
    }
    println!(
        "{}",
        serde_json::json!({
            "json": json_path.display().to_string(),
            "pngs": pngs,
            "model_version": run.restored.version,
            "eta": run.eta(),
        })
    );
    Ok(())
}

/// The figures of one agent, with their file names: every map of [`MAPS`] its mode has.
fn agent_figures(run: &RunDiscriminators, maps: &AgentMaps) -> Vec<(String, Figure)> {
    let agent = maps.agent;
    let bonus_range = value_range(
        maps.cells
            .iter()
            .filter(|c| !c.lava)
            .flat_map(|c| {
                MAPS.iter()
                    .filter(|k| !k.probability)
                    .map(|k| (k.values)(c))
            })
            .flatten()
            .flatten()
            .copied(),
    );
    let c = &run.config;
    let subtitle = format!(
        "mode {}, reward_form {}, η = {:.4}, model version {}; one panel per action a, a cell is \
         the state s; walls dark grey, lava orange (never acted from), disc = start, outline = goal",
        c.mode,
        c.discriminator.reward_form.as_str(),
        run.eta(),
        run.restored.version,
    );
    MAPS.iter()
        .filter(|kind| {
            maps.cells
                .first()
                .is_some_and(|c| (kind.values)(c).is_some())
        })
        .map(|kind| {
            let (low, high) = if kind.probability {
                (0.0, 1.0)
            } else {
                bonus_range
            };
            let figure = Figure {
                title: format!("{} agent {agent}: {}", c.scenario, kind.title),
                subtitle: Some(subtitle.clone()),
                panels: action_panels(&run.layout, maps, kind, (low, high)),
                columns: ACTION_NAMES.len(),
                colour_bar: Some(ColourBar {
                    low,
                    high,
                    label: if kind.probability { "D" } else { "bonus" }.into(),
                }),
            };
            (format!("agent{agent}-{}.png", kind.file), figure)
        })
        .collect()
}

/// One panel per action: each non-wall, non-lava cell coloured by its value on `(low, high)`.
fn action_panels(
    layout: &GridLayout,
    maps: &AgentMaps,
    kind: &MapKind,
    (low, high): (f64, f64),
) -> Vec<Panel> {
    let span = (high - low).max(f64::MIN_POSITIVE);
    (0..ACTION_NAMES.len())
        .map(|a| {
            let mut heat = vec![None; layout.rows * layout.cols];
            for c in maps.cells.iter().filter(|c| !c.lava) {
                if let Some(v) = (kind.values)(c) {
                    heat[layout.cell_index(c.cell)] = Some(((f64::from(v[a]) - low) / span) as f32);
                }
            }
            Panel {
                title: ACTION_TITLES[a].into(),
                canvas: grid_panel(layout, &heat, maps.agent, maps.agent),
            }
        })
        .collect()
}

/// Panel titles: the action and its move on screen (row 0 is drawn at the bottom).
const ACTION_TITLES: [&str; 5] = [
    "left ← (j − 1)",
    "right → (j + 1)",
    "up ↑ (i + 1)",
    "down ↓ (i − 1)",
    "stay",
];

/// `(min, max)` of the values, widened to include 0 (a bonus scale starts at no bonus) and to
/// a non-empty span.
fn value_range(values: impl Iterator<Item = f32>) -> (f64, f64) {
    let (mut low, mut high) = (0.0f64, 0.0f64);
    for v in values.map(f64::from).filter(|v| v.is_finite()) {
        low = low.min(v);
        high = high.max(v);
    }
    if high <= low {
        high = low + 1e-6;
    }
    (low, high)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bonus_scale_starts_at_zero_and_is_never_empty() {
        assert_eq!(value_range([0.2f32, 0.5, 0.1].into_iter()), (0.0, 0.5));
        assert_eq!(value_range([-0.5f32, 0.25].into_iter()), (-0.5, 0.25));
        let (low, high) = value_range(std::iter::empty());
        assert!(high > low);
    }
}
