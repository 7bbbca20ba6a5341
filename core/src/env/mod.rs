//! The paper's environments, stepped in batches.
//!
//! Scenarios (DESIGN §2): the gridworlds `lava-2`, `lava-3`, `lava-4`, `door-easy`, `door-hard`
//! and the continuous `coopnav-wall`, plus the personalized single-agent MDP of every agent of
//! every scenario, named `<scenario>:agent<i>` with `i` counted from 0 (`lava-4:agent2`,
//! `door-hard:agent1`). [`registry`] resolves names; [`make_vec_env`] builds a batch.
//!
//! Modules, one concept each:
//! - [`spec`]: the [`ScenarioSpec`] (dimensions a learner needs) and the [`EnvError`] type;
//! - [`grid`]: gridworld mechanics shared by lava and door (moves, collisions, rewards);
//! - [`lava`], [`door`]: the gridworld maps;
//! - [`coopnav`]: the continuous particle world with a wall;
//! - [`vec`](mod@vec): [`VecEnv`], the batched reset/step API writing into a caller-owned [`StepOutput`];
//! - [`registry`]: scenario names, `<scenario>:agent<i>` parsing, construction;
//! - [`expert`]: the exact BFS shortest-path expert of every gridworld personalized task,
//!   expert rollouts (demonstrations) and the independent-experts evaluation;
//! - [`oracle`]: scripted cooperative joint plans that reach the oracle returns.

pub mod coopnav;
pub mod door;
pub mod expert;
pub mod grid;
pub mod lava;
pub mod oracle;
pub mod registry;
pub mod spec;
pub mod vec;

pub use expert::{
    ExpertRollout, GridExpert, IndependentExpertReport, evaluate_independent_experts,
    rollout_expert,
};
pub use registry::{make_vec_env, scenario_names, scenario_spec};
pub use spec::{EnvError, ScenarioKind, ScenarioSpec};
pub use vec::{Snapshot, StepOutput, VecEnv};
