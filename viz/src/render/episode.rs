//! Recording a gridworld or coopnav episode with a scripted policy, and turning any recorded
//! episode's states into frames. [`record_episode`](super::record::record_episode) picks this
//! recorder or the SMAX one ([`record_battle`](super::battle_episode::record_battle)).

use super::RenderError;
use super::ascii::{coopnav_ascii, grid_ascii};
use super::battle::draw_battle;
use super::battle_ascii::battle_ascii;
use super::canvas::Canvas;
use super::scene::{agent_slots, draw_coopnav, draw_grid};
use pegmarl_core::env::coopnav::CoopNavSnapshot;
use pegmarl_core::env::grid::{GridLayout, GridSnapshot};
use pegmarl_core::env::oracle::oracle_plan;
use pegmarl_core::env::smax::SmaxRules;
use pegmarl_core::env::vec::Snapshot;
use pegmarl_core::env::{GridExpert, ScenarioSpec, make_vec_env};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::str::FromStr;

/// A policy that needs no training.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScriptedPolicy {
    /// Each agent follows its personalized BFS expert, ignoring the others (gridworlds).
    Bfs,
    /// Uniformly random actions (in SMAX, among each agent's available actions).
    Random,
    /// The scripted cooperative joint plan (joint gridworlds).
    Oracle,
    /// SMAX's heuristic, the enemies' policy, for the allies too (SMAX battles).
    Heuristic,
}

impl ScriptedPolicy {
    /// The policy's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ScriptedPolicy::Bfs => "bfs",
            ScriptedPolicy::Random => "random",
            ScriptedPolicy::Oracle => "oracle",
            ScriptedPolicy::Heuristic => "heuristic",
        }
    }
}

impl FromStr for ScriptedPolicy {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "bfs" => Ok(ScriptedPolicy::Bfs),
            "random" => Ok(ScriptedPolicy::Random),
            "oracle" => Ok(ScriptedPolicy::Oracle),
            "heuristic" => Ok(ScriptedPolicy::Heuristic),
            other => Err(format!(
                "unknown policy `{other}`; valid policies: bfs, random, oracle, heuristic"
            )),
        }
    }
}

/// One recorded episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The scenario's spec.
    pub spec: ScenarioSpec,
    /// The map, for gridworlds.
    pub layout: Option<GridLayout>,
    /// The rules (unit types and stats), for SMAX battles.
    pub smax: Option<SmaxRules>,
    /// The state before every step and the final state (`steps + 1` frames).
    pub frames: Vec<Snapshot>,
    /// Joint action of every step.
    pub actions: Vec<Vec<u8>>,
    /// Team reward of every step.
    pub rewards: Vec<f32>,
    /// Whether the episode succeeded.
    pub success: bool,
    /// Whether it ended by a terminal event (rather than the step limit).
    pub terminated: bool,
    /// Steps with a collision.
    pub collision_steps: u32,
}

impl Episode {
    /// Team return.
    pub fn episode_return(&self) -> f32 {
        self.rewards.iter().sum()
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.actions.len()
    }

    /// Every frame as an image.
    pub fn canvases(&self) -> Result<Vec<Canvas>, RenderError> {
        self.frames
            .iter()
            .map(|f| frame_canvas(&self.spec, self.board(), f))
            .collect()
    }

    /// Every frame as text.
    pub fn ascii_frames(&self) -> Result<Vec<String>, RenderError> {
        self.frames
            .iter()
            .map(|f| frame_ascii(&self.spec, self.board(), f))
            .collect()
    }

    /// What the frames are drawn on.
    fn board(&self) -> Board<'_> {
        Board {
            layout: self.layout.as_ref(),
            smax: self.smax.as_ref(),
        }
    }
}

/// What a frame is drawn on besides its state: a gridworld's map, an SMAX battle's rules
/// (coopnav needs neither).
#[derive(Debug, Clone, Copy, Default)]
pub struct Board<'a> {
    /// The map of a gridworld.
    pub layout: Option<&'a GridLayout>,
    /// The rules of an SMAX battle.
    pub smax: Option<&'a SmaxRules>,
}

/// A frame of `spec` that lacks `what` to be drawn.
fn missing(spec: &ScenarioSpec, what: &str) -> RenderError {
    RenderError::Frames {
        reason: format!("a frame of `{}` needs its {what}", spec.name),
    }
}

/// A frame as an image.
pub fn frame_canvas(
    spec: &ScenarioSpec,
    board: Board<'_>,
    frame: &Snapshot,
) -> Result<Canvas, RenderError> {
    let slots = agent_slots(spec);
    match (frame, board.layout, board.smax) {
        (Snapshot::Grid(g), Some(l), _) => Ok(draw_grid(l, g, &slots)),
        (Snapshot::CoopNav(c), _, _) => Ok(draw_coopnav(c, &slots)),
        (Snapshot::Smax(s), _, Some(rules)) => Ok(draw_battle(rules, s)),
        (Snapshot::Grid(_), None, _) => Err(missing(spec, "layout")),
        (Snapshot::Smax(_), _, None) => Err(missing(spec, "SMAX rules")),
    }
}

/// A frame as text.
pub fn frame_ascii(
    spec: &ScenarioSpec,
    board: Board<'_>,
    frame: &Snapshot,
) -> Result<String, RenderError> {
    let slots = agent_slots(spec);
    match (frame, board.layout, board.smax) {
        (Snapshot::Grid(g), Some(l), _) => Ok(grid_ascii(l, g, &slots)),
        (Snapshot::CoopNav(c), _, _) => Ok(coopnav_ascii(c, &slots)),
        (Snapshot::Smax(s), _, Some(rules)) => Ok(battle_ascii(rules, s)),
        (Snapshot::Grid(_), None, _) => Err(missing(spec, "layout")),
        (Snapshot::Smax(_), _, None) => Err(missing(spec, "SMAX rules")),
    }
}

/// The state an episode ended in, rebuilt from the `s_i'` of its last step (the env has
/// already been reset when the step returns).
fn final_frame(
    spec: &ScenarioSpec,
    layout: Option<&GridLayout>,
    next_personal: &[f32],
    t: usize,
) -> Result<Snapshot, RenderError> {
    let pd = spec.personal_dim;
    match layout {
        Some(l) => {
            let positions = next_personal
                .chunks_exact(pd)
                .map(|p| l.from_personal(p))
                .collect::<Result<Vec<_>, _>>()?;
            let door_open = l
                .door
                .as_ref()
                .is_some_and(|d| positions.get(d.holder) == l.goals.get(d.holder));
            Ok(Snapshot::Grid(GridSnapshot {
                positions,
                door_open,
                t,
            }))
        }
        // coopnav personal state: velocity (0..2), position (2..4), landmarks.
        None => Ok(Snapshot::CoopNav(CoopNavSnapshot {
            positions: next_personal
                .chunks_exact(pd)
                .map(|p| [p[2], p[3]])
                .collect(),
            velocities: next_personal
                .chunks_exact(pd)
                .map(|p| [p[0], p[1]])
                .collect(),
            t,
        })),
    }
}

/// Plays one episode of the gridworld or coopnav scenario `name` with `policy`, seeded with
/// `seed` (env move order, expert tie-breaking and random actions all derive from it).
pub fn record_grid_or_coopnav(
    name: &str,
    policy: ScriptedPolicy,
    seed: u64,
) -> Result<Episode, RenderError> {
    let mut env = make_vec_env(name, 1, seed)?;
    let spec = env.spec().clone();
    let layout = env.grid_layout().cloned();
    let refuse = |reason: &str| RenderError::Policy {
        policy: policy.name().into(),
        scenario: name.into(),
        reason: reason.into(),
    };
    let expert = match policy {
        ScriptedPolicy::Bfs => Some(
            GridExpert::for_scenario(name)
                .map_err(|_| refuse("BFS experts exist for gridworlds only"))?,
        ),
        _ => None,
    };
    let plan = match policy {
        ScriptedPolicy::Oracle => Some(
            oracle_plan(name)
                .ok_or_else(|| refuse("oracle plans exist for joint gridworlds only"))?,
        ),
        ScriptedPolicy::Heuristic => {
            return Err(refuse("the SMAX heuristic plays SMAX battles only"));
        }
        _ => None,
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15);
    let mut out = env.new_output();
    env.reset(&mut out)?;
    let n = spec.num_agents;
    let mut ep = Episode {
        spec: spec.clone(),
        layout: layout.clone(),
        smax: None,
        frames: vec![env.snapshot(0)],
        actions: Vec::new(),
        rewards: Vec::new(),
        success: false,
        terminated: false,
        collision_steps: 0,
    };
    let mut actions = vec![0u8; n];
    loop {
        let t = ep.actions.len();
        match (policy, &expert, &plan) {
            (ScriptedPolicy::Bfs, Some(x), _) => {
                x.actions_from_personal(&out.personal, &mut rng, &mut actions)?
            }
            (ScriptedPolicy::Oracle, _, Some(p)) => {
                actions.copy_from_slice(p.get(t).map_or(&[4u8; 4][..n], |v| &v[..]))
            }
            _ => {
                for a in &mut actions {
                    *a = rng.random_range(0..spec.num_actions as u8);
                }
            }
        }
        env.step(&actions, &mut out)?;
        ep.actions.push(actions.clone());
        ep.rewards.push(out.reward[0]);
        ep.collision_steps += u32::from(out.collision[0]);
        if out.done(0) {
            ep.success = out.success[0];
            ep.terminated = out.terminated[0];
            ep.frames.push(final_frame(
                &spec,
                layout.as_ref(),
                &out.next_personal,
                t + 1,
            )?);
            return Ok(ep);
        }
        ep.frames.push(env.snapshot(0));
    }
}

#[cfg(test)]
mod tests {
    use super::super::record::record_episode;
    use super::*;

    #[test]
    fn oracle_episode_of_door_hard_reaches_the_goal_in_15_steps() {
        let ep = record_episode("door-hard", ScriptedPolicy::Oracle, 0).unwrap();
        assert_eq!(ep.steps(), 15);
        assert_eq!(ep.frames.len(), 16);
        assert!(ep.success && ep.terminated);
        assert!((ep.episode_return() - 8.65).abs() < 1e-5);
        let Snapshot::Grid(last) = ep.frames.last().unwrap() else {
            panic!("grid frame")
        };
        assert_eq!(last.positions[0], (2, 9));
        assert_eq!(last.t, 15);
        assert_eq!(ep.canvases().unwrap().len(), 16);
        assert!(ep.ascii_frames().unwrap()[15].contains('0'));
        let mut broken = ep.clone();
        broken.layout = None;
        assert!(matches!(broken.canvases(), Err(RenderError::Frames { .. })));
        assert!(broken.ascii_frames().is_err());
    }

    #[test]
    fn bfs_experts_in_door_hard_block_each_other_until_the_time_limit() {
        // Green sits on the gap (its goal), so red can never pass: the paper's motivation.
        let ep = record_episode("door-hard", ScriptedPolicy::Bfs, 3).unwrap();
        assert!(!ep.success && !ep.terminated);
        assert_eq!(ep.steps(), 100);
        assert!(ep.collision_steps > 0);
    }

    #[test]
    fn random_coopnav_episode_lasts_50_steps_and_policies_are_checked() {
        let ep = record_episode("coopnav-wall", ScriptedPolicy::Random, 1).unwrap();
        assert_eq!(ep.steps(), 50);
        assert_eq!(ep.frames.len(), 51);
        assert!(matches!(
            record_episode("coopnav-wall", ScriptedPolicy::Bfs, 1),
            Err(RenderError::Policy { .. })
        ));
        assert!(matches!(
            record_episode("lava-2:agent0", ScriptedPolicy::Oracle, 1),
            Err(RenderError::Policy { .. })
        ));
        assert!(matches!(
            record_episode("door-hard", ScriptedPolicy::Heuristic, 1),
            Err(RenderError::Policy { .. })
        ));
        assert_eq!("heuristic".parse(), Ok(ScriptedPolicy::Heuristic));
        assert!("greedy".parse::<ScriptedPolicy>().is_err());
        assert_eq!("bfs".parse::<ScriptedPolicy>(), Ok(ScriptedPolicy::Bfs));
    }

    #[test]
    fn smax_battles_are_recorded_and_drawn_as_images_and_text() {
        for name in ["smax-5m_vs_6m", "smax-3s_vs_4z"] {
            let ep = record_episode(name, ScriptedPolicy::Random, 4).unwrap();
            assert_eq!(ep.frames.len(), ep.steps() + 1);
            assert!(ep.steps() <= ep.spec.episode_limit);
            let canvases = ep.canvases().unwrap();
            assert_eq!(canvases.len(), ep.frames.len());
            assert!(canvases[0].count(super::super::canvas::color::ALLY) > 0);
            let n = ep.spec.num_agents;
            let text = &ep.ascii_frames().unwrap()[0];
            assert!(text.contains(&format!("allies {n}/{n} alive")), "{text}");
            let mut broken = ep.clone();
            broken.smax = None;
            assert!(matches!(broken.canvases(), Err(RenderError::Frames { .. })));
            assert!(broken.ascii_frames().is_err());
        }
        assert!(matches!(
            record_episode("smax-5m_vs_6m:agent0", ScriptedPolicy::Random, 0),
            Err(RenderError::Env(_))
        ));
    }

    #[test]
    fn same_seed_records_the_same_episode() {
        let a = record_episode("lava-4", ScriptedPolicy::Bfs, 5).unwrap();
        assert_eq!(a, record_episode("lava-4", ScriptedPolicy::Bfs, 5).unwrap());
    }
}
