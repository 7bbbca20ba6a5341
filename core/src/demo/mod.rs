//! Personalized demonstrations: per-agent `(s, a, s')` rows with episode boundaries, per-step
//! rewards and metadata (DESIGN §6).
//!
//! A demonstration set is a directory (format documented in `docs/DEMONSTRATIONS.md`):
//!
//! ```text
//! demos/
//!   manifest.json        format version, scenario, number of agents, source
//!   agent0.meta.json     agent 0: personal_dim, num_actions, rows, episodes, return statistics
//!   agent0.csv           header + one row per step: episode,step,s_*,action,next_s_*,reward,done
//!   agent1.meta.json
//!   agent1.csv
//! ```
//!
//! [`AgentDemos`] holds one agent's rows in packed, row-major buffers (the layout the
//! discriminator service trains on); [`DemoSet`] holds every agent of one scenario.
//! [`write_demo_set`] and [`read_demo_set`] are in [`format`](mod@format); the reader streams each CSV and
//! rejects corrupt input with an error naming the file and line.

pub mod band;
pub mod collect;
mod error;
pub mod expert;
pub mod format;
pub mod hold;
pub mod inspect;
pub mod joint;
pub mod plain;
pub mod quality;
pub mod replay;

pub use band::{BandRecording, Recording, ReturnBand, record_in_band};
pub use collect::{
    BfsPolicy, CollectPlan, DemoPolicy, EvalStats, NetworkPolicy, collect_permdp, evaluate_permdp,
};
pub use error::{CollectError, DemoError};
pub use expert::bfs_demo_set;
pub use format::{
    AgentRowReader, DemoRow, FORMAT_VERSION, PROVENANCE, read_agent, read_demo_set, read_manifest,
    write_agent, write_demo_set, write_provenance,
};
pub use hold::with_goal_holds;
pub use inspect::{InspectError, SetReport, inspect_set};
pub use joint::{JointCollection, collect_joint};
pub use plain::import_plain;
pub use quality::{
    AgentCollection, EpsilonSearch, Quality, Recipe, SuboptimalMethod, collect_agent, collect_set,
};
pub use replay::{ReplayMismatch, Replayer, replay_returns};

use serde::{Deserialize, Serialize};

/// Return statistics over the episodes of one agent's demonstrations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct ReturnStats {
    /// Mean undiscounted episode return.
    pub mean: f64,
    /// Population standard deviation of the episode returns.
    pub std: f64,
    /// Smallest episode return.
    pub min: f64,
    /// Largest episode return.
    pub max: f64,
}

impl ReturnStats {
    /// Statistics of a list of returns; all zero for an empty list.
    pub fn of(returns: &[f64]) -> Self {
        if returns.is_empty() {
            return ReturnStats::default();
        }
        let n = returns.len() as f64;
        let mean = returns.iter().sum::<f64>() / n;
        let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
        ReturnStats {
            mean,
            std: var.sqrt(),
            min: returns.iter().copied().fold(f64::INFINITY, f64::min),
            max: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// What a demonstration state is: which view of the environment the discriminators see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DemoView {
    /// The agent's personal state `s_i` (DESIGN §2 projection): personalized demonstrations.
    #[default]
    Personal,
    /// The agent's full observation in the joint scenario: joint demonstrations.
    Observation,
}

impl DemoView {
    /// `personal` or `observation`.
    pub fn as_str(self) -> &'static str {
        match self {
            DemoView::Personal => "personal",
            DemoView::Observation => "observation",
        }
    }

    /// What a set of this view is: `personalized` or `joint`.
    pub fn set_kind(self) -> &'static str {
        match self {
            DemoView::Personal => "personalized",
            DemoView::Observation => "joint",
        }
    }

    /// The view `discriminator.view` insists on; `None` for `auto` (the set's own).
    pub fn required_by(setting: crate::config::StateViewSetting) -> Option<DemoView> {
        use crate::config::StateViewSetting;
        match setting {
            StateViewSetting::Auto => None,
            StateViewSetting::Personal => Some(DemoView::Personal),
            StateViewSetting::Observation => Some(DemoView::Observation),
        }
    }

    /// Length of an agent's states in this view of `spec`: its personal dim, or its observation
    /// length.
    pub fn state_dim(self, spec: &crate::env::ScenarioSpec) -> usize {
        match self {
            DemoView::Personal => spec.personal_dim,
            DemoView::Observation => spec.obs_dim,
        }
    }
}

/// Metadata of one agent's demonstrations (`agent<i>.meta.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentMeta {
    /// Format version; must equal [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Scenario the demonstrations were collected in (e.g. `lava-2`).
    pub scenario: String,
    /// Agent index in the scenario.
    pub agent: u32,
    /// Dimension of the agent's states (of its personal view, or of its observation for
    /// `view = observation`).
    pub personal_dim: usize,
    /// Which view the states are. Optional in the file; default `personal`.
    #[serde(default)]
    pub view: DemoView,
    /// Number of discrete actions; action ids are in `[0, num_actions)`.
    pub num_actions: u32,
    /// Where the rows come from (e.g. `bfs-expert`, `ppo-permdp`, `import:<path>`).
    pub source: String,
    /// Number of rows in the CSV file.
    pub rows: u64,
    /// Number of episodes in the CSV file.
    pub episodes: u64,
    /// Statistics of the per-episode sums of the `reward` column.
    pub returns: ReturnStats,
}

/// `manifest.json` of a demonstration directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Format version; must equal [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Scenario of every agent's demonstrations.
    pub scenario: String,
    /// Number of agents; files `agent0.*` … `agent{n-1}.*` exist.
    pub num_agents: u32,
    /// Where the set comes from (free text, e.g. `bfs-expert seed=1`).
    pub source: String,
}

/// One agent's demonstrations, in packed row-major buffers.
///
/// Row `r` is `states[r*P..(r+1)*P]`, `actions[r]`, `next_states[r*P..(r+1)*P]`, `rewards[r]`,
/// `dones[r]`, where `P = personal_dim`. Episode `e` spans rows
/// `episode_starts[e]..episode_starts[e+1]` (the last one ends at the last row).
#[derive(Debug, Clone, PartialEq)]
pub struct AgentDemos {
    /// Scenario name.
    pub scenario: String,
    /// Agent index.
    pub agent: u32,
    /// Personal state dimension `P`.
    pub personal_dim: usize,
    /// Which view the states are (personal unless set otherwise after [`AgentDemos::new`]).
    pub view: DemoView,
    /// Number of discrete actions.
    pub num_actions: u32,
    /// Source description (see [`AgentMeta::source`]).
    pub source: String,
    /// `rows × P` personal states.
    pub states: Vec<f32>,
    /// One action id per row.
    pub actions: Vec<u32>,
    /// `rows × P` next personal states.
    pub next_states: Vec<f32>,
    /// Environment reward of each step.
    pub rewards: Vec<f32>,
    /// Whether the episode terminated after this step (false at a time-limit truncation).
    pub dones: Vec<bool>,
    /// First row of every episode, increasing, starting at 0 when there is any row.
    pub episode_starts: Vec<usize>,
}

impl AgentDemos {
    /// An empty set for one agent.
    pub fn new(
        scenario: &str,
        agent: u32,
        personal_dim: usize,
        num_actions: u32,
        source: &str,
    ) -> Self {
        AgentDemos {
            scenario: scenario.to_owned(),
            agent,
            personal_dim,
            view: DemoView::Personal,
            num_actions,
            source: source.to_owned(),
            states: Vec::new(),
            actions: Vec::new(),
            next_states: Vec::new(),
            rewards: Vec::new(),
            dones: Vec::new(),
            episode_starts: Vec::new(),
        }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.actions.len()
    }

    /// Number of episodes.
    pub fn episodes(&self) -> usize {
        self.episode_starts.len()
    }

    /// Starts a new episode; the following [`AgentDemos::push_step`] calls belong to it.
    pub fn begin_episode(&mut self) {
        self.episode_starts.push(self.rows());
    }

    /// Appends one step to the current episode (starting one if none was begun).
    ///
    /// # Panics
    /// If `state` or `next_state` do not have `personal_dim` values or `action` is out of range:
    /// these are programming errors of the collector, not input errors (the reader validates
    /// files separately and reports them as [`DemoError`]).
    pub fn push_step(
        &mut self,
        state: &[f32],
        action: u32,
        next_state: &[f32],
        reward: f32,
        done: bool,
    ) {
        assert_eq!(
            state.len(),
            self.personal_dim,
            "state has the wrong dimension"
        );
        assert_eq!(
            next_state.len(),
            self.personal_dim,
            "next state has the wrong dimension"
        );
        assert!(action < self.num_actions, "action {action} out of range");
        if self.episode_starts.is_empty() {
            self.begin_episode();
        }
        self.states.extend_from_slice(state);
        self.actions.push(action);
        self.next_states.extend_from_slice(next_state);
        self.rewards.push(reward);
        self.dones.push(done);
    }

    /// Row range of episode `e`.
    pub fn episode_rows(&self, e: usize) -> std::ops::Range<usize> {
        let start = self.episode_starts[e];
        let end = self
            .episode_starts
            .get(e + 1)
            .copied()
            .unwrap_or(self.rows());
        start..end
    }

    /// Undiscounted return of every episode.
    pub fn episode_returns(&self) -> Vec<f64> {
        (0..self.episodes())
            .map(|e| {
                self.rewards[self.episode_rows(e)]
                    .iter()
                    .map(|&r| f64::from(r))
                    .sum()
            })
            .collect()
    }

    /// The metadata describing these rows.
    pub fn meta(&self) -> AgentMeta {
        AgentMeta {
            format_version: FORMAT_VERSION,
            scenario: self.scenario.clone(),
            agent: self.agent,
            personal_dim: self.personal_dim,
            view: self.view,
            num_actions: self.num_actions,
            source: self.source.clone(),
            rows: self.rows() as u64,
            episodes: self.episodes() as u64,
            returns: ReturnStats::of(&self.episode_returns()),
        }
    }
}

/// Every agent's demonstrations for one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoSet {
    /// Scenario name.
    pub scenario: String,
    /// Source description of the whole set.
    pub source: String,
    /// One entry per agent, indexed by agent id.
    pub agents: Vec<AgentDemos>,
}

impl DemoSet {
    /// The manifest describing this set.
    pub fn manifest(&self) -> Manifest {
        Manifest {
            format_version: FORMAT_VERSION,
            scenario: self.scenario.clone(),
            num_agents: self.agents.len() as u32,
            source: self.source.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn return_stats_by_hand() {
        let s = ReturnStats::of(&[1.0, 3.0]);
        assert_eq!((s.mean, s.std, s.min, s.max), (2.0, 1.0, 1.0, 3.0));
        assert_eq!(ReturnStats::of(&[]), ReturnStats::default());
    }

    #[test]
    fn episodes_and_returns() {
        let mut d = AgentDemos::new("lava-2", 0, 2, 5, "test");
        d.push_step(&[0.0, 0.0], 1, &[0.0, 0.1], 0.0, false);
        d.push_step(&[0.0, 0.1], 1, &[0.0, 0.2], 5.0, true);
        d.begin_episode();
        d.push_step(&[0.0, 0.0], 2, &[0.1, 0.0], 2.0, true);
        assert_eq!(d.rows(), 3);
        assert_eq!(d.episodes(), 2);
        assert_eq!(d.episode_rows(0), 0..2);
        assert_eq!(d.episode_rows(1), 2..3);
        assert_eq!(d.episode_returns(), vec![5.0, 2.0]);
        let m = d.meta();
        assert_eq!((m.rows, m.episodes), (3, 2));
        assert_eq!(m.returns.mean, 3.5);
    }
}
