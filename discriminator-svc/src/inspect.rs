//! What the discriminators of a gridworld run reward, cell by cell: for every cell `s` an agent
//! can stand on and every action `a`, `D_φ(s, a)`, `D_φ̄(s, a, s')` for the move that succeeds
//! (`s'` where the move leads in the agent's personalized MDP: walls and edges respected, the
//! door open) and for the blocked move (`s' = s`), and the bonus the shaped reward adds to the
//! environment reward (`η·D_φ̄·T(D_φ)` in pegmarl, `η·T(D_φ)` in dm2, `T(D_φ)` in magail).
//!
//! The weights come from the run's service checkpoint, loaded in-process; states are encoded with
//! the gridworld's own personal view ([`GridLayout::to_personal`], what the environment writes
//! into the rollouts the learner sends), and the numbers come from the service's own scorer
//! and reward math ([`Scorer`], [`shape_batch`]), so they are exactly what `ShapedReward`
//! answers for those rows.

use crate::error::ServiceError;
use crate::model::{AgentLayout, DiscriminatorPair, InputEncoding, Rows, Scorer};
use crate::persist::{self, Restored};
use crate::reward::{RewardParams, ShapedRows, eta_at, shape_batch};
use crate::settings::ServiceSettings;
use pegmarl_core::config::{ConfigError, RunConfig};
use pegmarl_core::env::grid::GridLayout;
use pegmarl_core::env::registry::grid_layout;
use pegmarl_core::env::{EnvError, scenario_spec};
use pegmarl_core::mode::Mode;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Why a run's discriminators could not be inspected.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// The run's `config.toml` could not be read or is invalid.
    #[error("run config: {0}")]
    Config(#[from] ConfigError),
    /// The run is not of a gridworld (or its scenario is unknown).
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The run's mode trains no discriminator.
    #[error("the run {run_dir} is mode `{mode}`, which has no discriminator")]
    NoDiscriminator {
        /// The run directory.
        run_dir: PathBuf,
        /// Its mode.
        mode: Mode,
    },
    /// The run directory holds no service checkpoint.
    #[error(
        "no discriminator checkpoint {} (the service writes it with the learner's checkpoints and when it stops)",
        path.display()
    )]
    NoCheckpoint {
        /// The file looked for.
        path: PathBuf,
    },
    /// The checkpoint asked for is not the one the run keeps.
    #[error(
        "{}: model version {requested} is not kept; a run keeps only its latest discriminator checkpoint, model version {available}",
        path.display()
    )]
    VersionNotKept {
        /// The checkpoint file.
        path: PathBuf,
        /// The version asked for (`--checkpoint`).
        requested: u64,
        /// The version the file holds.
        available: u64,
    },
    /// The checkpoint could not be read or does not fit the run's config.
    #[error(transparent)]
    Checkpoint(#[from] ServiceError),
}

/// A gridworld run's discriminators as its service last checkpointed them.
#[derive(Debug)]
pub struct RunDiscriminators {
    /// The run's resolved config (`config.toml`).
    pub config: RunConfig,
    /// The joint scenario's map.
    pub layout: GridLayout,
    /// The checkpoint file read.
    pub checkpoint: PathBuf,
    /// Weights, model version and iteration.
    pub restored: Restored,
}

impl RunDiscriminators {
    /// Reads `run_dir/config.toml` and the service checkpoint under `run_dir`
    /// ([`persist::run_checkpoint_dir`]). `version` asks for a model version: a run keeps only
    /// its latest checkpoint, so any other version is [`InspectError::VersionNotKept`].
    pub fn load(run_dir: &Path, version: Option<u64>) -> Result<Self, InspectError> {
        let config = RunConfig::load(&run_dir.join("config.toml"))?;
        if !config.mode.uses_discriminator() {
            return Err(InspectError::NoDiscriminator {
                run_dir: run_dir.to_path_buf(),
                mode: config.mode,
            });
        }
        let layout = grid_layout(&config.scenario)?;
        let spec = scenario_spec(&config.scenario)?;
        let layouts = vec![
            AgentLayout {
                personal_dim: spec.personal_dim,
                num_actions: spec.num_actions,
                encoding: InputEncoding::of(&config.discriminator),
            };
            spec.num_agents
        ];
        let dir = persist::run_checkpoint_dir(run_dir);
        let checkpoint = dir.join(persist::FILE_NAME);
        let settings = ServiceSettings::from_run_config(&config);
        let restored = persist::read_if_present(&dir, &settings, &layouts)?.ok_or_else(|| {
            InspectError::NoCheckpoint {
                path: checkpoint.clone(),
            }
        })?;
        if let Some(requested) = version.filter(|&v| v != restored.version) {
            return Err(InspectError::VersionNotKept {
                path: checkpoint,
                requested,
                available: restored.version,
            });
        }
        Ok(RunDiscriminators {
            config,
            layout,
            checkpoint,
            restored,
        })
    }

    /// η of the checkpoint's iteration (the η its next `ShapedReward` would use).
    pub fn eta(&self) -> f64 {
        eta_at(&self.config.discriminator, self.restored.iteration, None)
    }

    /// The reward parameters the service would score with.
    pub fn reward_params(&self) -> RewardParams {
        RewardParams::new(self.config.mode, &self.config.discriminator, self.eta())
    }

    /// Agent `agent`'s maps.
    pub fn agent_maps(&self, agent: usize) -> AgentMaps {
        let trainer = &self.restored.agents[agent];
        agent_maps(
            &trainer.pair(),
            &trainer.layout,
            &self.layout,
            agent,
            &self.reward_params(),
        )
    }
}

/// The values at one cell, one entry per action.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellMaps {
    /// `(i, j)`.
    pub cell: (usize, usize),
    /// Whether the cell is lava (an agent never acts from it: entering ends the episode).
    pub lava: bool,
    /// Per action, the cell the move leads to in the personalized MDP.
    pub next_cell: Vec<(usize, usize)>,
    /// Per action, `D_φ(s, a)`.
    pub d_behavior: Vec<f32>,
    /// Per action, the bonus of the move that succeeds: shaped reward minus environment reward.
    pub bonus: Vec<f32>,
    /// pegmarl only: the transition discriminator's values.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub transition: Option<TransitionMaps>,
}

/// `D_φ̄` at one cell, one entry per action (pegmarl).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransitionMaps {
    /// `D_φ̄(s, a, s')` with `s'` where the move leads.
    pub d_moved: Vec<f32>,
    /// `D_φ̄(s, a, s)`: the move blocked (by another agent or the closed door).
    pub d_blocked: Vec<f32>,
    /// The bonus of the blocked move, `η·D_φ̄(s, a, s)·T(D_φ)`.
    pub bonus_blocked: Vec<f32>,
}

/// One agent's maps: every cell that is not a wall, row by row from `(0, 0)`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AgentMaps {
    /// The agent.
    pub agent: usize,
    /// The cells.
    pub cells: Vec<CellMaps>,
}

/// The maps of `agent` of the joint map `layout` from its discriminators `pair` (inputs of
/// `agent_layout`), scored with `params` (mode, reward form, η, clamp).
pub fn agent_maps(
    pair: &DiscriminatorPair,
    agent_layout: &AgentLayout,
    layout: &GridLayout,
    agent: usize,
    params: &RewardParams,
) -> AgentMaps {
    // 1. Rows: every (non-wall cell, action) with s' moved and s' = s.
    let permdp = layout.personalized(agent);
    let num_actions = agent_layout.num_actions;
    let cells: Vec<(usize, usize)> = (0..layout.rows)
        .flat_map(|i| (0..layout.cols).map(move |j| (i, j)))
        .filter(|&c| !layout.is_wall(c))
        .collect();
    let (mut states, mut moved, mut actions) = (Vec::new(), Vec::new(), Vec::new());
    for &c in &cells {
        for a in 0..num_actions {
            states.extend_from_slice(&layout.to_personal(c));
            moved.extend_from_slice(&layout.to_personal(permdp.moved(c, a as u8)));
            actions.push(a as u32);
        }
    }
    // 2. Score both variants the way ShapedReward does (environment reward 0: the bonus).
    let with_transition = params.mode.uses_transition_discriminator();
    let score = |next_states: &[f32]| {
        let mut scorer = Scorer::default();
        let rows = Rows {
            states: &states,
            actions: &actions,
            next_states: if with_transition { next_states } else { &[] },
        };
        scorer.score(pair, agent_layout, &rows);
        let mut out = ShapedRows::default();
        shape_batch(
            params,
            &[],
            &scorer.behavior_logits,
            &scorer.transition_logits,
            &mut out,
        );
        out
    };
    let moved_rows = score(&moved);
    let blocked_rows = score(&states);
    // 3. Per cell, its actions' values.
    let per_cell = |v: &[f32], k: usize| v[k * num_actions..(k + 1) * num_actions].to_vec();
    let cells = cells
        .iter()
        .enumerate()
        .map(|(k, &c)| CellMaps {
            cell: c,
            lava: layout.is_lava(c),
            next_cell: (0..num_actions).map(|a| permdp.moved(c, a as u8)).collect(),
            d_behavior: per_cell(&moved_rows.d_behavior, k),
            bonus: per_cell(&moved_rows.shaped, k),
            transition: with_transition.then(|| TransitionMaps {
                d_moved: per_cell(&moved_rows.d_transition, k),
                d_blocked: per_cell(&blocked_rows.d_transition, k),
                bonus_blocked: per_cell(&blocked_rows.shaped, k),
            }),
        })
        .collect();
    AgentMaps { agent, cells }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reward::{discriminator_term, sigmoid};
    use pegmarl_core::mode::RewardForm;
    use rand::SeedableRng;

    const GRID: AgentLayout = AgentLayout {
        personal_dim: 2,
        num_actions: 5,
        encoding: crate::model::InputEncoding::PLAIN,
    };

    fn pair() -> DiscriminatorPair {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        let mut cfg = RunConfig::default().discriminator;
        // Larger output weights than the default init, so the logits are not all ~0.
        cfg.init_output_gain = 1.0;
        DiscriminatorPair::new(&GRID, &cfg, &mut rng)
    }

    fn params(mode: Mode) -> RewardParams {
        RewardParams::new(mode, &RunConfig::default().discriminator, 0.05)
    }

    #[test]
    fn maps_match_the_networks_and_the_reward_math_cell_by_cell() {
        let layout = grid_layout("door-hard").unwrap();
        let pair = pair();
        let p = params(Mode::Pegmarl);
        let maps = agent_maps(&pair, &GRID, &layout, 0, &p);
        // 5 × 10 cells minus the 4 + 4 wall cells.
        assert_eq!(maps.cells.len(), 50 - 8);
        assert!(maps.cells.iter().all(|c| !layout.is_wall(c.cell)));
        let at = |cell| maps.cells.iter().find(|c| c.cell == cell).unwrap();
        // Next to the door: right goes through it (open in the personalized MDP); into a wall
        // (from (1, 2) right is (1, 3), a wall) the move stays put, as does `stay`.
        assert_eq!(at((2, 2)).next_cell[1], (2, 3));
        assert_eq!(at((1, 2)).next_cell[1], (1, 2));
        assert_eq!(
            at((0, 0)).next_cell[3],
            (0, 0),
            "down from row 0 is off the grid"
        );
        assert_eq!(at((2, 2)).next_cell[4], (2, 2));
        // One value recomputed by hand from the networks.
        let c = at((2, 2));
        let mut ws = pegmarl_nn::MlpWorkspace::new();
        let s = layout.to_personal((2, 2));
        let s_next = layout.to_personal((2, 3));
        let lb = pair
            .behavior
            .forward(&[s[0], s[1], 0.0, 1.0, 0.0, 0.0, 0.0], 1, &mut ws)[0];
        let input = [s[0], s[1], 0.0, 1.0, 0.0, 0.0, 0.0, s_next[0], s_next[1]];
        let lt = pair.transition.forward(&input, 1, &mut ws)[0];
        let lt_blocked = pair.transition.forward(
            &[s[0], s[1], 0.0, 1.0, 0.0, 0.0, 0.0, s[0], s[1]],
            1,
            &mut ws,
        )[0];
        let t = c.transition.as_ref().unwrap();
        let close = |a: f32, b: f32| assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        close(c.d_behavior[1], sigmoid(lb));
        close(t.d_moved[1], sigmoid(lt));
        close(t.d_blocked[1], sigmoid(lt_blocked));
        let term = discriminator_term(RewardForm::NegLogOneMinusD, lb, p.logit_bound);
        close(c.bonus[1], 0.05 * sigmoid(lt) * term);
        close(t.bonus_blocked[1], 0.05 * sigmoid(lt_blocked) * term);
        // For `stay` the move and the blocked move are the same transition.
        assert_eq!(t.d_moved[4], t.d_blocked[4]);
        // Every value lies in (0, 1); the bonus is ≥ 0 with −log(1 − D).
        for c in &maps.cells {
            let t = c.transition.as_ref().unwrap();
            for v in c.d_behavior.iter().chain(&t.d_moved).chain(&t.d_blocked) {
                assert!(*v > 0.0 && *v < 1.0, "{v}");
            }
            assert!(c.bonus.iter().chain(&t.bonus_blocked).all(|&b| b >= 0.0));
        }
    }

    #[test]
    fn dm2_maps_have_no_transition_values_and_the_bonus_is_eta_times_t() {
        let layout = grid_layout("lava-2").unwrap();
        let pair = pair();
        let maps = agent_maps(&pair, &GRID, &layout, 1, &params(Mode::Dm2));
        assert_eq!(maps.cells.len(), 100);
        assert!(maps.cells.iter().all(|c| c.transition.is_none()));
        assert!(maps.cells.iter().any(|c| c.lava) && maps.cells.iter().any(|c| !c.lava));
        for c in &maps.cells {
            for (d, b) in c.d_behavior.iter().zip(&c.bonus) {
                let want = 0.05 * -(1.0 - f64::from(*d)).ln();
                assert!((f64::from(*b) - want).abs() < 1e-5, "{b} vs {want}");
            }
        }
        let json = serde_json::to_value(&maps).unwrap();
        assert!(json["cells"][0].get("transition").is_none());
    }
}
