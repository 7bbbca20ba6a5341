//! What a learner needs to know about a scenario, and the errors of the environment API.

/// Number of discrete actions of the gridworlds and coopnav (grid: left, right, up, down, stay;
/// coopnav: no-op, +x, −x, +y, −y). The SMAX scenarios have more (5 moves + one attack per
/// enemy): code that serves every scenario reads [`ScenarioSpec::num_actions`].
pub const NUM_ACTIONS: usize = 5;

/// Gridworld action id: move left, `j − 1`.
pub const LEFT: u8 = 0;
/// Gridworld action id: move right, `j + 1`.
pub const RIGHT: u8 = 1;
/// Gridworld action id: move up, `i + 1`.
pub const UP: u8 = 2;
/// Gridworld action id: move down, `i − 1`.
pub const DOWN: u8 = 3;
/// Gridworld action id: stay. The action ids live here, not in `grid` (which re-exports
/// them), so that [`ScenarioSpec::stay_action`] needs nothing from the mechanics.
pub const STAY: u8 = 4;

/// SMAX action id: stop (movement actions 0–3 are up, right, down, left; attacks follow). Here
/// for the same reason as [`STAY`]; `smax::units::STOP` is this value.
pub const SMAX_STOP: u8 = 4;

/// Most agents a gridworld or coopnav scenario has (lava-4); their fixed-size per-env arrays use
/// it. The SMAX scenarios size theirs with `smax::units::MAX_UNITS` (5m_vs_6m has 5 agents).
pub const MAX_AGENTS: usize = 4;

/// Most agents of any scenario (`smax-5m_vs_6m`'s 5 marines): the per-agent metrics columns.
pub const MAX_SCENARIO_AGENTS: usize = 5;

/// Family of a scenario, with what a renderer or expert needs to know about its geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ScenarioKind {
    /// A gridworld of `rows × cols` cells (lava, door).
    Grid {
        /// Number of rows (the `i` coordinate runs over `0..rows`).
        rows: usize,
        /// Number of columns (the `j` coordinate runs over `0..cols`).
        cols: usize,
    },
    /// The continuous particle world (coopnav-wall).
    Continuous,
    /// An SMAX combat map (a 32 × 32 continuous battlefield, units as discs).
    Combat,
}

/// Dimensions and limits of one scenario (joint or personalized), as a learner sees them.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ScenarioSpec {
    /// Full name, e.g. `lava-4` or `lava-4:agent2`.
    pub name: String,
    /// The joint scenario this one belongs to (`lava-4` for `lava-4:agent2`).
    pub base: String,
    /// For a personalized MDP, which agent of `base` it is; `None` for the joint scenario.
    pub personal_agent: Option<usize>,
    /// Agents acting in this scenario (1 for a personalized MDP).
    pub num_agents: usize,
    /// Discrete actions per agent.
    pub num_actions: usize,
    /// Length of the global state (what the centralised critics see).
    pub global_state_dim: usize,
    /// Length of one agent's observation (what its policy sees).
    pub obs_dim: usize,
    /// Length of one agent's personal state `s_i` (what the discriminators see).
    pub personal_dim: usize,
    /// Steps after which an episode is truncated.
    pub episode_limit: usize,
    /// Gridworld geometry or continuous.
    pub kind: ScenarioKind,
    /// Best achievable team return of the joint scenario, where the paper states one.
    pub oracle_return: Option<f32>,
    /// The ranges every value of a valid rollout lies in: what a learner accepts from outside.
    pub value_bounds: ValueBounds,
}

/// The ranges a scenario declares for the values of its rollouts, so that a learner can reject
/// a trajectory no environment of the scenario could have produced (a finite but absurd reward
/// poisons a run as surely as a NaN). Each environment derives them from its rules; a test
/// steps every scenario and checks that its values stay inside.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ValueBounds {
    /// Smallest team reward of one step.
    pub reward_min: f32,
    /// Largest team reward of one step.
    pub reward_max: f32,
    /// Largest magnitude of an observation or personal-state value (before and after a step).
    pub obs_abs: f32,
    /// Largest magnitude of a global-state value.
    pub state_abs: f32,
    /// Longest episode, in steps.
    pub max_episode_length: u32,
}

impl ValueBounds {
    /// No bound beyond finiteness: for tools and tests that check a chunk's shape only, never
    /// for a learner's intake.
    pub const ANY: ValueBounds = ValueBounds {
        reward_min: f32::MIN,
        reward_max: f32::MAX,
        obs_abs: f32::MAX,
        state_abs: f32::MAX,
        max_episode_length: u32::MAX,
    };

    /// Largest magnitude of a step's reward.
    pub fn reward_abs(&self) -> f32 {
        self.reward_min.abs().max(self.reward_max.abs())
    }
}

impl ScenarioSpec {
    /// Whether this is a personalized (single-agent) MDP.
    pub fn is_personalized(&self) -> bool {
        self.personal_agent.is_some()
    }

    /// The action that leaves an agent where it is, where the scenario has one (the gridworlds'
    /// `stay`, SMAX's `stop`); the continuous world's no-op keeps the velocity, so it has none.
    pub fn stay_action(&self) -> Option<u32> {
        match self.kind {
            ScenarioKind::Grid { .. } => Some(u32::from(STAY)),
            ScenarioKind::Continuous => None,
            ScenarioKind::Combat => Some(u32::from(SMAX_STOP)),
        }
    }

    /// The personal projection, declared per scenario: the range of `agent`'s observation that
    /// is its personal state `s_i` (gridworld: its own `(i, j)` inside the global state;
    /// coopnav: the first 8 dims; SMAX: the last 10, the unit's own features — health, position,
    /// cooldown, type). `StepOutput::personal` holds exactly these values. Joint demonstration
    /// sets use the full observation (`0..obs_dim`) instead.
    pub fn personal_range(&self, agent: usize) -> std::ops::Range<usize> {
        match self.kind {
            ScenarioKind::Grid { .. } => 2 * agent..2 * agent + 2,
            ScenarioKind::Continuous => 0..self.personal_dim,
            ScenarioKind::Combat => self.obs_dim - self.personal_dim..self.obs_dim,
        }
    }
}

/// The valid agent ids of a scenario with `n` agents, for messages: `agents 0 to 1 (2 agents)`,
/// `agent 0 (1 agent)` — never `0..2`, which reads as if 2 were valid.
pub fn agent_ids_text(n: usize) -> String {
    match n {
        0 => "no agents".to_owned(),
        1 => "agent 0 (1 agent)".to_owned(),
        n => format!("agents 0 to {} ({n} agents)", n - 1),
    }
}

/// Why an environment could not be built or stepped.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnvError {
    /// The scenario name is not known.
    #[error("unknown scenario `{name}`; valid scenarios: {valid}")]
    UnknownScenario {
        /// The name given.
        name: String,
        /// Comma-separated valid names.
        valid: String,
    },
    /// The scenario has no personalized single-agent MDPs (`<scenario>:agent<i>`).
    #[error("scenario `{scenario}` has no personalized MDP `{name}`: {reason}")]
    NoPersonalizedMdp {
        /// The joint scenario.
        scenario: String,
        /// The name asked for.
        name: String,
        /// Why not.
        reason: &'static str,
    },
    /// The `:agent<i>` suffix does not name an agent of the scenario.
    #[error("unknown agent `{suffix}` for scenario `{scenario}`; valid: {valid}")]
    UnknownAgent {
        /// The joint scenario.
        scenario: String,
        /// The suffix given after `:`.
        suffix: String,
        /// Comma-separated valid full names.
        valid: String,
    },
    /// A batch needs at least one env.
    #[error("num_envs must be at least 1, got {got}")]
    NoEnvs {
        /// The number given.
        got: usize,
    },
    /// The action slice does not have `num_envs * num_agents` entries.
    #[error("actions has {got} entries, expected num_envs * num_agents = {expected}")]
    ActionCount {
        /// Entries expected.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// An action id is not below `num_actions`.
    #[error(
        "action out of range: env = {env}, agent = {agent}, action = {action}, num_actions = {num_actions}"
    )]
    ActionOutOfRange {
        /// Env index in the batch.
        env: usize,
        /// Agent index.
        agent: usize,
        /// The action given.
        action: u8,
        /// Number of valid actions.
        num_actions: usize,
    },
    /// A [`StepOutput`](super::StepOutput) was sized for another scenario or batch size.
    #[error("step output buffer `{buffer}` has {got} entries, expected {expected}")]
    OutputSize {
        /// Which buffer.
        buffer: &'static str,
        /// Entries expected.
        expected: usize,
        /// Entries found.
        got: usize,
    },
    /// The operation needs a gridworld (e.g. a BFS expert) but the scenario is continuous.
    #[error("scenario `{scenario}` is not a gridworld: {what} needs one")]
    NotGrid {
        /// The scenario.
        scenario: String,
        /// What was asked for.
        what: &'static str,
    },
    /// The operation needs a personalized MDP (`<scenario>:agent<i>`).
    #[error("scenario `{scenario}` is not a personalized MDP: {what} needs `<scenario>:agent<i>`")]
    NotPersonalized {
        /// The scenario.
        scenario: String,
        /// What was asked for.
        what: &'static str,
    },
    /// The operation needs a joint scenario with several agents.
    #[error("scenario `{scenario}` is a personalized MDP: {what} needs a joint scenario")]
    NotJoint {
        /// The scenario.
        scenario: String,
        /// What was asked for.
        what: &'static str,
    },
    /// Agents cannot be placed as asked (off the grid, on a wall, two on one cell, wrong count,
    /// env out of range, not a gridworld).
    #[error("cannot place agents in env {env}: {reason}")]
    InvalidPlacement {
        /// Env index in the batch.
        env: usize,
        /// What is wrong.
        reason: String,
    },
    /// An environment setting cannot be used (e.g. a coopnav target that is not a landmark).
    #[error("invalid environment setting `{field}`: {reason}")]
    Setting {
        /// Dotted path of the config field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// An episode cannot start from these personal states (not at rest, outside the start
    /// region, inconsistent values, or not the gridworld's fixed start).
    #[error("{values:?} is not a start state of {scenario}: {reason}")]
    NotAStartState {
        /// The scenario.
        scenario: String,
        /// The personal states given.
        values: Vec<f32>,
        /// Why not.
        reason: String,
    },
    /// A personal-view vector does not lie on a cell of the grid.
    #[error("personal state {values:?} is not a cell of the {rows}x{cols} grid")]
    NotACell {
        /// The values given.
        values: Vec<f32>,
        /// Grid rows.
        rows: usize,
        /// Grid columns.
        cols: usize,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agent_ids_read_as_a_closed_range() {
        assert_eq!(agent_ids_text(2), "agents 0 to 1 (2 agents)");
        assert_eq!(agent_ids_text(1), "agent 0 (1 agent)");
    }
}
