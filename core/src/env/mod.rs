//! The paper's environments, stepped in batches.
//!
//! Scenarios (DESIGN §2): the gridworlds `lava-2`, `lava-3`, `lava-4`, `door-easy`, `door-hard`
//! and the continuous `coopnav-wall`, plus the personalized single-agent MDP of every agent of
//! every scenario, named `<scenario>:agent<i>` with `i` counted from 0 (`lava-4:agent2`,
//! `door-hard:agent1`), and the SMAX combat scenarios `smax-5m_vs_6m` and `smax-3s_vs_4z`
//! (joint only, [`smax`]). [`registry`] resolves names; [`make_vec_env`] builds a batch.
//!
//! ```
//! use pegmarl_core::env::{StepOutput, make_vec_env};
//!
//! let mut env = make_vec_env("lava-4", 8, 42)?;
//! let spec = env.spec().clone();
//! let mut out = StepOutput::new(&spec, env.num_envs());
//! env.reset(&mut out)?;
//! let actions = vec![4u8; env.num_envs() * spec.num_agents]; // everyone stays
//! env.step(&actions, &mut out)?;
//! assert_eq!(out.global_state.len(), 8 * spec.global_state_dim);
//! assert!(out.reward.iter().all(|&r| r == 0.0));
//! // s_i' of agent 3 in env 0: its start (9, 0), normalised.
//! assert_eq!(out.next_personal_of(0, 3), &[1.0, 0.0]);
//! # Ok::<(), pegmarl_core::env::EnvError>(())
//! ```
//!
//! Modules, one concept each:
//! - [`spec`]: the [`ScenarioSpec`] (dimensions a learner needs) and the [`EnvError`] type;
//! - [`grid`]: gridworld mechanics shared by lava and door (moves, collisions, rewards);
//! - [`lava`], [`door`]: the gridworld maps;
//! - [`coopnav`]: the continuous particle world with a wall;
//! - [`smax`]: the port of JaxMARL's SMAX (StarCraft-style combat, heuristic enemy);
//! - [`output`]: [`StepOutput`], the caller-owned buffers a step writes into, and the per-env RNGs;
//! - [`vec`](mod@vec): [`VecEnv`], the batched reset/step API writing into a [`StepOutput`];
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
pub mod output;
pub mod registry;
pub mod smax;
pub mod spec;
pub mod vec;

pub use expert::{
    ExpertRollout, GridExpert, IndependentExpertReport, evaluate_independent_experts,
    rollout_expert,
};
pub use output::StepOutput;
pub use registry::{
    make_vec_env, make_vec_env_with, scenario_names, scenario_spec, scenario_spec_with,
};
pub use spec::{EnvError, ScenarioKind, ScenarioSpec, ValueBounds};
pub use vec::{Snapshot, VecEnv, episode_quotas};
