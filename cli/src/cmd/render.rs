//! `pegmarl render`: an episode as an animated GIF, a PNG frame, ASCII frames, or a
//! state-visitation heatmap PNG (gridworlds and coopnav); SMAX battles as GIFs, PNG frames and
//! ASCII frames.

use anyhow::{Context, bail, ensure};
use clap::Args;
use pegmarl_core::env::registry::grid_layout;
use pegmarl_core::env::{ScenarioKind, rollout_expert, scenario_spec};
use pegmarl_viz::render::episode::ScriptedPolicy;
use pegmarl_viz::render::gif::write_gif;
use pegmarl_viz::render::heatmap::{GridVisits, PlaneVisits, coopnav_heatmap, grid_heatmap};
use pegmarl_viz::render::png::write_png;
use pegmarl_viz::render::record::record_episode;
use pegmarl_viz::render::scene::agent_slots;
use std::path::{Path, PathBuf};

/// Most episodes a heatmap may aggregate.
const MAX_HEATMAP_EPISODES: usize = 100_000;

/// Options of `pegmarl render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Scenario, e.g. `door-hard` or `lava-4:agent2`.
    #[arg(long)]
    pub scenario: String,
    /// Policy: `bfs` (each agent's personalized shortest-path expert, gridworlds), `random`
    /// (in SMAX, among each agent's available actions), `oracle` (the scripted cooperative plan,
    /// joint gridworlds), or `heuristic` (SMAX battles: the allies follow SMAX's heuristic, the
    /// enemies' policy).
    #[arg(long, default_value = "bfs")]
    pub policy: ScriptedPolicy,
    /// Seed of the env, the expert's tie-breaking and random actions.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file: `.gif` for the animated episode, `.png` for one frame (`--frame`; or, with
    /// `--heatmap`, the heatmap).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The frame a `.png` `--out` shows: 0 the start state, k the state after step k (past the
    /// last step: the final state).
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Print every frame of the episode to the terminal.
    #[arg(long)]
    pub ascii: bool,
    /// Write a state-visitation heatmap of `--episodes` episodes instead (PNG). With `bfs` the
    /// episodes are expert demonstrations in each agent's personalized MDP.
    #[arg(long)]
    pub heatmap: bool,
    /// Episodes aggregated by `--heatmap`.
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// GIF frame delay in hundredths of a second.
    #[arg(long, default_value_t = 30)]
    pub delay_cs: u16,
}

fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Runs `pegmarl render`.
pub fn run(mut args: RenderArgs) -> anyhow::Result<()> {
    args.episodes = crate::cmd::shortened_episodes(args.episodes, "--episodes")?;
    let spec = scenario_spec(&args.scenario)?;
    if let Some(out) = &args.out {
        let ext = extension(out);
        ensure!(
            ext == "gif" || ext == "png",
            "--out must end in .gif or .png, got {}",
            out.display()
        );
        ensure!(
            !args.heatmap || ext == "png",
            "--heatmap writes a png, got {}",
            out.display()
        );
    }
    if args.heatmap {
        ensure!(
            !matches!(spec.kind, ScenarioKind::Combat),
            "--heatmap draws gridworlds and coopnav; {} is an SMAX battle",
            spec.name
        );
        let Some(out) = &args.out else {
            bail!("--heatmap needs --out <file.png>");
        };
        ensure!(
            (1..=MAX_HEATMAP_EPISODES).contains(&args.episodes),
            "--episodes must be in 1..={MAX_HEATMAP_EPISODES}, got {}",
            args.episodes
        );
        return heatmap(&args, &spec, out);
    }
    ensure!(
        args.out.is_some() || args.ascii,
        "nothing to do: give --out <file.gif|file.png> and/or --ascii"
    );
    let episode = record_episode(&args.scenario, args.policy, args.seed)?;
    if args.ascii {
        for frame in episode.ascii_frames()? {
            println!("{frame}");
        }
    }
    if let Some(out) = &args.out {
        let frames = episode.canvases()?;
        if extension(out) == "gif" {
            write_gif(&frames, args.delay_cs, out)?;
        } else {
            write_png(&frames[args.frame.min(frames.len() - 1)], out)?;
        }
        eprintln!("wrote {}", out.display());
    }
    eprintln!(
        "scenario = {}, policy = {}, seed = {}, steps = {}, return = {:.2}, success = {}, collision_steps = {}",
        args.scenario,
        args.policy.name(),
        args.seed,
        episode.steps(),
        episode.episode_return(),
        episode.success,
        episode.collision_steps
    );
    Ok(())
}

/// Aggregates visits of `args.episodes` episodes and writes the heatmap.
fn heatmap(
    args: &RenderArgs,
    spec: &pegmarl_core::env::ScenarioSpec,
    out: &Path,
) -> anyhow::Result<()> {
    let image = match grid_layout(&spec.name) {
        Ok(layout) => {
            // One panel per agent of the scenario (one for a personalized MDP), coloured as in
            // the joint scenario.
            let slots = agent_slots(spec);
            let mut visits = GridVisits::new(&layout, slots.len());
            if args.policy == ScriptedPolicy::Bfs {
                for (k, &agent) in slots.iter().enumerate() {
                    let name = format!("{}:agent{agent}", spec.base);
                    let rollout = rollout_expert(&name, args.episodes, args.seed + agent as u64)
                        .with_context(|| format!("rolling out the expert of {name}"))?;
                    visits.add_rollout(&layout, k, &rollout)?;
                }
            } else {
                for k in 0..args.episodes {
                    let ep = record_episode(&spec.name, args.policy, args.seed + k as u64)?;
                    visits.add_frames(&ep.frames);
                }
            }
            grid_heatmap(&layout, &visits, &slots)
        }
        Err(_) => {
            let mut visits = PlaneVisits::new(spec.num_agents);
            for k in 0..args.episodes {
                let ep = record_episode(&spec.name, args.policy, args.seed + k as u64)?;
                visits.add_frames(&ep.frames);
            }
            coopnav_heatmap(&visits)
        }
    };
    write_png(&image, out)?;
    eprintln!(
        "wrote {} (scenario = {}, policy = {}, episodes = {})",
        out.display(),
        spec.name,
        args.policy.name(),
        args.episodes
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_viz::render::battle::BATTLE_PX;

    fn args(scenario: &str, policy: ScriptedPolicy, out: Option<PathBuf>) -> RenderArgs {
        RenderArgs {
            scenario: scenario.into(),
            policy,
            seed: 0,
            out,
            frame: 0,
            ascii: false,
            heatmap: false,
            episodes: 5,
            delay_cs: 30,
        }
    }

    #[test]
    fn writes_gif_png_and_heatmap_files() {
        let dir = tempfile::tempdir().unwrap();
        let gif = dir.path().join("episode.gif");
        run(args("door-hard", ScriptedPolicy::Oracle, Some(gif.clone()))).unwrap();
        assert_eq!(&std::fs::read(&gif).unwrap()[..6], b"GIF89a");
        let png = dir.path().join("frame.png");
        run(args(
            "coopnav-wall",
            ScriptedPolicy::Random,
            Some(png.clone()),
        ))
        .unwrap();
        assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
        let heat = dir.path().join("heat.png");
        let mut a = args("lava-4:agent1", ScriptedPolicy::Bfs, Some(heat.clone()));
        a.heatmap = true;
        run(a).unwrap();
        assert_eq!(&std::fs::read(&heat).unwrap()[1..4], b"PNG");
    }

    #[test]
    fn rejects_bad_requests_before_doing_work() {
        let dir = tempfile::tempdir().unwrap();
        let txt = dir.path().join("x.txt");
        assert!(run(args("lava-4", ScriptedPolicy::Bfs, Some(txt))).is_err());
        assert!(run(args("lava-9", ScriptedPolicy::Bfs, None)).is_err());
        assert!(
            run(args("lava-4", ScriptedPolicy::Bfs, None)).is_err(),
            "nothing to do"
        );
        let gif = dir.path().join("x.gif");
        let mut a = args("lava-4", ScriptedPolicy::Bfs, Some(gif.clone()));
        a.heatmap = true;
        assert!(run(a).is_err(), "heatmap into a gif");
        let mut a = args(
            "lava-4",
            ScriptedPolicy::Bfs,
            Some(dir.path().join("h.png")),
        );
        a.heatmap = true;
        a.episodes = 0;
        assert!(run(a).is_err());
        let e = run(args("coopnav-wall", ScriptedPolicy::Bfs, Some(gif.clone()))).unwrap_err();
        assert!(e.to_string().contains("gridworlds"), "{e}");
        assert!(!gif.exists());
    }

    #[test]
    fn renders_smax_battles_with_random_and_heuristic_allies() {
        let dir = tempfile::tempdir().unwrap();
        for scenario in ["smax-5m_vs_6m", "smax-3s_vs_4z"] {
            for policy in [ScriptedPolicy::Random, ScriptedPolicy::Heuristic] {
                let gif = dir.path().join(format!("{scenario}-{}.gif", policy.name()));
                run(args(scenario, policy, Some(gif.clone()))).unwrap();
                let bytes = std::fs::read(&gif).unwrap();
                assert_eq!(&bytes[..6], b"GIF89a", "{}", gif.display());
                // Logical screen: the battle image; the file ends with the GIF trailer.
                let side = usize::from(u16::from_le_bytes([bytes[6], bytes[7]]));
                assert_eq!(side, BATTLE_PX);
                assert_eq!(bytes.last(), Some(&0x3B));
            }
            let png = dir.path().join(format!("{scenario}.png"));
            let mut a = args(scenario, ScriptedPolicy::Heuristic, Some(png.clone()));
            a.frame = 10_000; // past the end: the final state
            run(a).unwrap();
            assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
        }
    }

    #[test]
    fn refuses_smax_policies_and_heatmaps_it_cannot_draw() {
        let dir = tempfile::tempdir().unwrap();
        let gif = dir.path().join("x.gif");
        for policy in [ScriptedPolicy::Bfs, ScriptedPolicy::Oracle] {
            let e = run(args("smax-5m_vs_6m", policy, Some(gif.clone()))).unwrap_err();
            let text = e.to_string();
            assert!(
                text.contains(&format!("policy `{}`", policy.name())),
                "{text}"
            );
            assert!(text.contains("smax-5m_vs_6m"), "{text}");
        }
        let e = run(args("lava-4", ScriptedPolicy::Heuristic, Some(gif.clone()))).unwrap_err();
        assert!(e.to_string().contains("heuristic"), "{e}");
        let mut a = args(
            "smax-3s_vs_4z",
            ScriptedPolicy::Random,
            Some(dir.path().join("h.png")),
        );
        a.heatmap = true;
        let e = run(a).unwrap_err();
        assert!(e.to_string().contains("SMAX"), "{e}");
        assert!(!gif.exists());
    }
}
