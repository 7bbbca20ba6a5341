//! coopnav-wall: cooperative navigation of two particle agents around a box wall, with the
//! physics of the multi-agent particle environment (MPE), DESIGN §2.
//!
//! Per step: force `5·u` from the discrete action (`0 no-op, 1 +x, 2 −x, 3 +y, 4 −y`), plus soft
//! contact forces `100 · Δ/|Δ| · k·log(1 + exp(−(|Δ| − d_min)/k))` (k = 1e-3) between the agents
//! and from the wall; then `v ← v(1 − damping) + (F/m)·dt`, `p ← p + v·dt`. The wall pushes out
//! through the face whose wedge (cut by the box's diagonals) holds the agent, or from the
//! nearest corner ([`wall_force`]). Nothing terminates an episode early.
//!
//! - **Joint** (`coopnav-wall`): team reward `Σ_agents [Σ_landmarks max(0, 0.3 − min_agent d) +
//!   Σ_agents max(0, 0.3 − min_landmark d) − collisions]`, `collisions` = number of *other*
//!   agents in contact (plus the agent itself with `env.coopnav.self_collision`); success when
//!   both landmarks are within [`COVER_DISTANCE`] of an agent; episodes of
//!   `env.coopnav.episode_steps` (50) steps from the fixed starts.
//! - **Personalized** (`coopnav-wall:agent<i>`, [`CoopNavTask`]): agent `i` alone, by default
//!   going to its own landmark with the dense reward `−|p − L_target|`; episodes of
//!   `env.coopnav.personal.episode_steps` (25) steps starting at rest within
//!   `±env.coopnav.personal.start_noise` (0.2) per axis of the fixed start, drawn from the env's
//!   seeded RNG (the joint scenario has no randomness: its seed has no effect).

use super::output::{StepOutput, env_rngs};
use super::spec::{EnvError, MAX_AGENTS, NUM_ACTIONS, ScenarioKind, ScenarioSpec, ValueBounds};
use crate::config::{CoopNavConfig, PersonalTask};
use rand::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// Radius of an agent.
pub const AGENT_SIZE: f32 = 0.15;
/// Radius of a landmark (drawn only; landmarks do not collide).
pub const LANDMARK_SIZE: f32 = 0.05;
/// Centre of the box wall.
pub const WALL_CENTER: [f32; 2] = [-0.1, 0.2];
/// Width (x extent) of the box wall.
pub const WALL_WIDTH: f32 = 0.3;
/// Height (y extent) of the box wall.
pub const WALL_HEIGHT: f32 = 0.8;
/// Start position of each agent.
pub const AGENT_STARTS: [[f32; 2]; 2] = [[-0.9, 0.45], [-0.55, 0.275]];
/// Landmark positions.
pub const LANDMARKS: [[f32; 2]; 2] = [[0.9, -0.45], [0.55, -0.275]];
/// Integration step.
pub const DT: f32 = 0.1;
/// Velocity damping per step.
pub const DAMPING: f32 = 0.25;
/// Mass of an agent.
pub const MASS: f32 = 1.0;
/// Force per unit of action.
pub const ACCEL: f32 = 5.0;
/// Stiffness of the soft contact force.
pub const CONTACT_FORCE: f32 = 100.0;
/// Softness `k` of the contact force.
pub const CONTACT_MARGIN: f32 = 1e-3;
/// Distance under which an agent or landmark counts towards the reward.
pub const REWARD_RADIUS: f32 = 0.3;
/// Reward lost by an agent per agent it is in contact with.
pub const COLLISION_PENALTY: f32 = 1.0;
/// Largest magnitude of a coopnav position, velocity or distance a learner accepts (its
/// [`ValueBounds`]).
pub const COOPNAV_VALUE_BOUND: f32 = 1000.0;
/// Observation length per agent.
pub const COOPNAV_OBS_DIM: usize = 12;
/// Personal state length: own velocity, own position, landmarks relative to self.
pub const COOPNAV_PERSONAL_DIM: usize = 8;
/// Name of the scenario.
pub const COOPNAV_SCENARIO: &str = "coopnav-wall";

/// A landmark counts as reached when an agent's centre is closer than this (agent size −
/// landmark size: the landmark's disc lies inside the agent's, the authors' rule). Only the
/// `success` flag uses it.
pub const COVER_DISTANCE: f32 = AGENT_SIZE - LANDMARK_SIZE;

/// What the simulated agents are asked to do: reward and success of a coopnav batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CoopNavTask {
    /// Both agents: the sparse team reward; success when every landmark is covered.
    Joint {
        /// Count each agent as colliding with itself (the authors' constant).
        self_collision: bool,
    },
    /// One agent going to landmark `target`: reward `−|p − L_target|` per step, success when
    /// it covers that landmark.
    OwnLandmark {
        /// Index into [`LANDMARKS`].
        target: usize,
    },
    /// One agent, either landmark: the team reward formula for the agent alone, success when it
    /// covers either landmark.
    EitherLandmark,
}

/// Which agents a coopnav batch simulates, and their task.
#[derive(Debug, Clone, PartialEq)]
pub struct CoopNavLayout {
    /// Scenario name (`coopnav-wall` or `coopnav-wall:agent<i>`).
    pub name: String,
    /// Fixed start of each simulated agent.
    pub starts: Vec<[f32; 2]>,
    /// Reward and success.
    pub task: CoopNavTask,
    /// Steps of an episode.
    pub episode_steps: usize,
    /// Half-width of the uniform start offset per axis (0: the fixed starts).
    pub start_noise: f32,
}

impl CoopNavLayout {
    /// The joint scenario with `config`'s settings.
    pub fn joint(config: &CoopNavConfig) -> Self {
        CoopNavLayout {
            name: COOPNAV_SCENARIO.to_string(),
            starts: AGENT_STARTS.to_vec(),
            task: CoopNavTask::Joint {
                self_collision: config.self_collision,
            },
            episode_steps: config.episode_steps as usize,
            start_noise: 0.0,
        }
    }

    /// The personalized MDP of `agent` with `config.personal`'s task, length and start noise.
    /// A target that is not a landmark (an unvalidated config) is an error naming the field.
    pub fn personalized(agent: usize, config: &CoopNavConfig) -> Result<Self, EnvError> {
        let personal = &config.personal;
        let task = match personal.task {
            PersonalTask::EitherLandmark => CoopNavTask::EitherLandmark,
            PersonalTask::OwnLandmark => {
                let target = personal
                    .targets
                    .get(agent)
                    .copied()
                    .filter(|&t| t < LANDMARKS.len())
                    .ok_or_else(|| EnvError::Setting {
                        field: "env.coopnav.personal.targets",
                        reason: format!(
                            "agent {agent} needs a landmark in 0..{}, got {:?}",
                            LANDMARKS.len(),
                            personal.targets
                        ),
                    })?;
                CoopNavTask::OwnLandmark { target }
            }
        };
        Ok(CoopNavLayout {
            name: format!("{COOPNAV_SCENARIO}:agent{agent}"),
            starts: vec![AGENT_STARTS[agent]],
            task,
            episode_steps: personal.episode_steps as usize,
            start_noise: personal.start_noise,
        })
    }

    /// Spec as a learner sees it: obs 12 per agent, personal 8, global `[p, v]` per agent.
    pub fn spec(&self, personal_agent: Option<usize>) -> ScenarioSpec {
        let n = self.starts.len();
        ScenarioSpec {
            name: self.name.clone(),
            base: COOPNAV_SCENARIO.to_string(),
            personal_agent,
            num_agents: n,
            num_actions: NUM_ACTIONS,
            global_state_dim: 4 * n,
            obs_dim: COOPNAV_OBS_DIM,
            personal_dim: COOPNAV_PERSONAL_DIM,
            episode_limit: self.episode_steps,
            kind: ScenarioKind::Continuous,
            oracle_return: None,
            value_bounds: self.value_bounds(n),
        }
    }

    /// The value ranges of `n` simulated agents. Rewards: at most every landmark and agent
    /// within the reward radius, times `n`; at least every pair in contact and every agent
    /// colliding with itself, or minus the distance to a landmark (the own-landmark task).
    /// The plane has no border, so positions, velocities and distances are bounded by
    /// [`COOPNAV_VALUE_BOUND`] — about 200 times the largest magnitude random play reaches
    /// (4.7 in 160,000 steps).
    fn value_bounds(&self, n: usize) -> ValueBounds {
        let n_f = n as f32;
        let contacts = n_f * (n_f - 1.0) + n_f;
        ValueBounds {
            reward_min: -(contacts * COLLISION_PENALTY)
                .max(2.0 * std::f32::consts::SQRT_2 * COOPNAV_VALUE_BOUND),
            reward_max: n_f * (LANDMARKS.len() as f32 + n_f) * REWARD_RADIUS,
            obs_abs: COOPNAV_VALUE_BOUND,
            state_abs: COOPNAV_VALUE_BOUND,
            max_episode_length: self.episode_steps as u32,
        }
    }

    /// Why the personal states `personal` (one per simulated agent) cannot begin an episode,
    /// within `tolerance` per value: every agent must be at rest inside its start region (fixed
    /// start ± `start_noise` per axis) with the landmark values equal to the landmarks relative
    /// to its position. `None` when they can.
    pub fn start_state_mismatch(&self, personal: &[f32], tolerance: f32) -> Option<String> {
        let expected = self.starts.len() * COOPNAV_PERSONAL_DIM;
        if personal.len() != expected {
            return Some(format!("{} values, expected {expected}", personal.len()));
        }
        for (a, s) in personal.chunks_exact(COOPNAV_PERSONAL_DIM).enumerate() {
            let (vel, pos) = ([s[0], s[1]], [s[2], s[3]]);
            if vel.iter().any(|v| v.abs() > tolerance) {
                return Some(format!("agent {a} is not at rest: velocity {vel:?}"));
            }
            let start = self.starts[a];
            let reach = self.start_noise + tolerance;
            if (0..2).any(|k| (pos[k] - start[k]).abs() > reach) {
                return Some(format!(
                    "agent {a} at {pos:?} is outside its start region {:?} ± {} per axis",
                    start, self.start_noise
                ));
            }
            let expected = personal_state(pos, vel);
            for k in 0..LANDMARKS.len() {
                let (got, rel) = (&s[4 + 2 * k..6 + 2 * k], &expected[4 + 2 * k..6 + 2 * k]);
                if (0..2).any(|c| (got[c] - rel[c]).abs() > tolerance) {
                    return Some(format!(
                        "landmark {k} relative to agent {a} is {got:?}, its position gives {rel:?}"
                    ));
                }
            }
        }
        None
    }
}

/// The personal state of an agent at `pos` moving with `vel`: own velocity, own position, and
/// each landmark relative to the agent (the first 8 values of its observation).
#[inline]
pub fn personal_state(pos: [f32; 2], vel: [f32; 2]) -> [f32; COOPNAV_PERSONAL_DIM] {
    let [l0, l1] = LANDMARKS;
    [
        vel[0],
        vel[1],
        pos[0],
        pos[1],
        l0[0] - pos[0],
        l0[1] - pos[1],
        l1[0] - pos[0],
        l1[1] - pos[1],
    ]
}

/// `log(1 + exp(x))` without overflow.
#[inline]
fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else if x < -20.0 {
        x.exp()
    } else {
        x.exp().ln_1p()
    }
}

/// Magnitude of the soft contact force at centre distance `dist` for contact distance `d_min`.
#[inline]
pub fn contact_magnitude(dist: f32, d_min: f32) -> f32 {
    CONTACT_FORCE * CONTACT_MARGIN * softplus(-(dist - d_min) / CONTACT_MARGIN)
}

/// Force of the box wall on an agent centred at `p`, the authors' rule (`envs/mpe/core.py`,
/// `get_dist_min_to_wall`): the box's two diagonals, extended, cut the plane into four wedges.
/// In the top or bottom wedge and within the box's x extent, the top/bottom face pushes
/// (`d_min = size + h/2`); in the left or right wedge and within its y extent, the left/right
/// face (`d_min = size + w/2`); anywhere else (outside, off a corner) the nearest corner pushes
/// with `d_min = size`. Inside the box the wedge decides, not the shallower face: near a corner
/// the two differ.
#[inline]
pub fn wall_force(p: [f32; 2]) -> [f32; 2] {
    let hw = WALL_WIDTH / 2.0;
    let hh = WALL_HEIGHT / 2.0;
    let dx = p[0] - WALL_CENTER[0];
    let dy = p[1] - WALL_CENTER[1];
    // Which side of each diagonal: through (hw, hh) and through (−hw, hh).
    let side1 = hw * dy - hh * dx;
    let side2 = hw * dy + hh * dx;
    let vertical_wedge = (side1 > 0.0 && side2 > 0.0) || (side1 < 0.0 && side2 < 0.0);
    let horizontal_wedge = (side1 > 0.0 && side2 < 0.0) || (side1 < 0.0 && side2 > 0.0);
    let (delta, d_min) = if vertical_wedge && dx.abs() <= hw {
        ([0.0, dy], AGENT_SIZE + hh)
    } else if horizontal_wedge && dy.abs() <= hh {
        ([dx, 0.0], AGENT_SIZE + hw)
    } else {
        // On an axis (dx or dy exactly 0) the authors take the negative corner.
        let sign = |d: f32| if d > 0.0 { 1.0 } else { -1.0 };
        let corner = [
            WALL_CENTER[0] + hw * sign(dx),
            WALL_CENTER[1] + hh * sign(dy),
        ];
        ([p[0] - corner[0], p[1] - corner[1]], AGENT_SIZE)
    };
    let dist = (delta[0] * delta[0] + delta[1] * delta[1]).sqrt();
    if dist <= f32::EPSILON {
        return [0.0, 0.0];
    }
    let m = contact_magnitude(dist, d_min) / dist;
    [m * delta[0], m * delta[1]]
}

/// The force direction of a discrete action.
#[inline]
fn action_direction(action: u8) -> [f32; 2] {
    match action {
        1 => [1.0, 0.0],
        2 => [-1.0, 0.0],
        3 => [0.0, 1.0],
        4 => [0.0, -1.0],
        _ => [0.0, 0.0],
    }
}

#[inline]
fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Dynamic state of one coopnav env.
#[derive(Debug, Clone)]
struct CoopNavState {
    pos: [[f32; 2]; MAX_AGENTS],
    vel: [[f32; 2]; MAX_AGENTS],
    t: u16,
    ret: f32,
    collisions: u32,
    /// The env's own RNG (start offsets).
    rng: Xoshiro256PlusPlus,
}

/// Snapshot of one coopnav env, for rendering and tests.
#[derive(Debug, Clone, PartialEq)]
pub struct CoopNavSnapshot {
    /// Position of each agent.
    pub positions: Vec<[f32; 2]>,
    /// Velocity of each agent.
    pub velocities: Vec<[f32; 2]>,
    /// Steps taken in the current episode.
    pub t: usize,
}

/// Team reward of the joint formula and contact count of a configuration of `n` agents (no
/// self-collision term).
pub fn coopnav_reward(pos: &[[f32; 2]]) -> (f32, u32) {
    let n = pos.len();
    let mut shared = 0.0;
    for l in &LANDMARKS {
        let d = pos
            .iter()
            .map(|p| dist(*p, *l))
            .fold(f32::INFINITY, f32::min);
        shared += (REWARD_RADIUS - d).max(0.0);
    }
    for p in pos {
        let d = LANDMARKS
            .iter()
            .map(|l| dist(*p, *l))
            .fold(f32::INFINITY, f32::min);
        shared += (REWARD_RADIUS - d).max(0.0);
    }
    // Each agent's reward is `shared − (others in contact)`; the team reward is their sum, so
    // every contacting pair costs 2.
    let mut contacts = 0u32;
    for a in 0..n {
        for b in a + 1..n {
            if dist(pos[a], pos[b]) < 2.0 * AGENT_SIZE {
                contacts += 1;
            }
        }
    }
    (
        n as f32 * shared - 2.0 * COLLISION_PENALTY * contacts as f32,
        contacts,
    )
}

impl CoopNavTask {
    /// Reward of a step that reached `pos`, and the number of contacting pairs.
    fn reward(self, pos: &[[f32; 2]]) -> (f32, u32) {
        match self {
            CoopNavTask::Joint { self_collision } => {
                let (r, contacts) = coopnav_reward(pos);
                // Every agent also "collides" with itself in the authors' loop.
                let own = if self_collision {
                    COLLISION_PENALTY * pos.len() as f32
                } else {
                    0.0
                };
                (r - own, contacts)
            }
            CoopNavTask::OwnLandmark { target } => (-dist(pos[0], LANDMARKS[target]), 0),
            CoopNavTask::EitherLandmark => coopnav_reward(pos),
        }
    }

    /// Whether the agents at `pos` meet the success condition.
    fn success(self, pos: &[[f32; 2]]) -> bool {
        let covered = |l: &[f32; 2]| pos.iter().any(|p| dist(*p, *l) < COVER_DISTANCE);
        match self {
            CoopNavTask::Joint { .. } => LANDMARKS.iter().all(covered),
            CoopNavTask::OwnLandmark { target } => covered(&LANDMARKS[target]),
            CoopNavTask::EitherLandmark => LANDMARKS.iter().any(covered),
        }
    }
}

/// A batch of coopnav envs. Built and stepped through [`VecEnv`](super::VecEnv), which
/// validates actions and buffers first.
#[derive(Debug, Clone)]
pub struct CoopNavBatch {
    layout: CoopNavLayout,
    n: usize,
    envs: Vec<CoopNavState>,
}

impl CoopNavBatch {
    /// Builds `num_envs` envs of `layout`; env `k` draws its start offsets from the `k`-th
    /// jump of a Xoshiro256++ stream seeded with `seed`.
    pub(crate) fn new(layout: CoopNavLayout, num_envs: usize, seed: u64) -> Self {
        let n = layout.starts.len();
        assert!((1..=MAX_AGENTS).contains(&n));
        let envs = env_rngs(seed, num_envs)
            .into_iter()
            .map(|rng| CoopNavState {
                pos: [[0.0; 2]; MAX_AGENTS],
                vel: [[0.0; 2]; MAX_AGENTS],
                t: 0,
                ret: 0.0,
                collisions: 0,
                rng,
            })
            .collect();
        let mut b = CoopNavBatch { layout, n, envs };
        for e in 0..num_envs {
            b.reset_env(e);
        }
        b
    }

    /// The simulated agents.
    pub fn layout(&self) -> &CoopNavLayout {
        &self.layout
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Snapshot of env `env`.
    pub fn snapshot(&self, env: usize) -> CoopNavSnapshot {
        let s = &self.envs[env];
        CoopNavSnapshot {
            positions: s.pos[..self.n].to_vec(),
            velocities: s.vel[..self.n].to_vec(),
            t: s.t as usize,
        }
    }

    /// Starts a new episode in env `e` at the fixed starts plus this episode's offsets.
    fn reset_env(&mut self, e: usize) {
        let noise = self.layout.start_noise;
        let s = &mut self.envs[e];
        for (a, start) in self.layout.starts.iter().enumerate() {
            s.pos[a] = *start;
            if noise > 0.0 {
                for k in 0..2 {
                    s.pos[a][k] += s.rng.random_range(-noise..=noise);
                }
            }
            s.vel[a] = [0.0, 0.0];
        }
        s.t = 0;
        s.ret = 0.0;
        s.collisions = 0;
    }

    /// Starts a new episode in env `e` from the personal states `personal` (one per agent),
    /// which must be a start state within `tolerance`
    /// ([`CoopNavLayout::start_state_mismatch`]); the episode then runs from exactly these
    /// values. Refreshes env `e`'s current-state buffers in `out`.
    pub(crate) fn start_at(
        &mut self,
        e: usize,
        personal: &[f32],
        tolerance: f32,
        out: &mut StepOutput,
    ) -> Result<(), String> {
        if let Some(reason) = self.layout.start_state_mismatch(personal, tolerance) {
            return Err(reason);
        }
        let s = &mut self.envs[e];
        for (a, p) in personal.chunks_exact(COOPNAV_PERSONAL_DIM).enumerate() {
            s.vel[a] = [p[0], p[1]];
            s.pos[a] = [p[2], p[3]];
        }
        s.t = 0;
        s.ret = 0.0;
        s.collisions = 0;
        self.write_current(e, out);
        out.clear_step(e);
        Ok(())
    }

    /// Writes observation `a` of state `s` (12 numbers) into `o`.
    #[inline]
    fn write_obs(&self, s: &CoopNavState, a: usize, o: &mut [f32]) {
        let p = s.pos[a];
        o[..COOPNAV_PERSONAL_DIM].copy_from_slice(&personal_state(p, s.vel[a]));
        // The other agent relative to self; zeros when alone (personalized MDP).
        o[8] = 0.0;
        o[9] = 0.0;
        if let Some(b) = (0..self.n).find(|&b| b != a) {
            o[8] = s.pos[b][0] - p[0];
            o[9] = s.pos[b][1] - p[1];
        }
        // Communication channel: always silent in this scenario.
        o[10] = 0.0;
        o[11] = 0.0;
    }

    #[inline]
    fn write_global(&self, s: &CoopNavState, g: &mut [f32]) {
        for a in 0..self.n {
            g[4 * a..4 * a + 2].copy_from_slice(&s.pos[a]);
            g[4 * a + 2..4 * a + 4].copy_from_slice(&s.vel[a]);
        }
    }

    fn write_current(&self, e: usize, out: &mut StepOutput) {
        let n = self.n;
        let s = &self.envs[e];
        let gd = 4 * n;
        self.write_global(s, &mut out.global_state[e * gd..(e + 1) * gd]);
        for a in 0..n {
            let k = (e * n + a) * COOPNAV_OBS_DIM;
            let (obs, personal) = (&mut out.obs, &mut out.personal);
            self.write_obs(s, a, &mut obs[k..k + COOPNAV_OBS_DIM]);
            let kp = (e * n + a) * COOPNAV_PERSONAL_DIM;
            personal[kp..kp + COOPNAV_PERSONAL_DIM]
                .copy_from_slice(&obs[k..k + COOPNAV_PERSONAL_DIM]);
        }
    }

    /// Writes the current personal state of every agent of every env.
    pub(crate) fn current_personal(&self, out: &mut [f32]) {
        let mut o = [0.0f32; COOPNAV_OBS_DIM];
        for (e, s) in self.envs.iter().enumerate() {
            for a in 0..self.n {
                self.write_obs(s, a, &mut o);
                let k = (e * self.n + a) * COOPNAV_PERSONAL_DIM;
                out[k..k + COOPNAV_PERSONAL_DIM].copy_from_slice(&o[..COOPNAV_PERSONAL_DIM]);
            }
        }
    }

    /// Resets every env and writes the first states.
    pub(crate) fn reset(&mut self, out: &mut StepOutput) {
        for e in 0..self.envs.len() {
            self.reset_env(e);
            self.write_current(e, out);
            out.clear_step(e);
        }
        out.next_personal.copy_from_slice(&out.personal);
    }

    /// Integrates one step of env `e` with `acts` (one action per agent): every force is taken
    /// at the positions before the move (the wall force depends only on the agent's own
    /// position), then all agents integrate at once.
    fn integrate(&mut self, e: usize, acts: &[u8]) {
        let n = self.n;
        let s = &mut self.envs[e];
        let mut force = [[0.0f32; 2]; MAX_AGENTS];
        for (f, &action) in force.iter_mut().zip(acts) {
            let u = action_direction(action);
            *f = [ACCEL * u[0], ACCEL * u[1]];
        }
        for a in 0..n {
            for b in a + 1..n {
                let delta = [s.pos[a][0] - s.pos[b][0], s.pos[a][1] - s.pos[b][1]];
                let d = (delta[0] * delta[0] + delta[1] * delta[1]).sqrt();
                if d > f32::EPSILON {
                    let m = contact_magnitude(d, 2.0 * AGENT_SIZE) / d;
                    force[a][0] += m * delta[0];
                    force[a][1] += m * delta[1];
                    force[b][0] -= m * delta[0];
                    force[b][1] -= m * delta[1];
                }
            }
        }
        for ((p, v), f) in s.pos[..n].iter_mut().zip(&mut s.vel[..n]).zip(&force) {
            let w = wall_force(*p);
            for k in 0..2 {
                v[k] = v[k] * (1.0 - DAMPING) + (f[k] + w[k]) / MASS * DT;
                p[k] += v[k] * DT;
            }
        }
        s.t += 1;
    }

    /// Writes env `e`'s transition (reward, flags, `s'`) and, where the episode ended, its last
    /// states and statistics, then resets it.
    fn record_step(&mut self, e: usize, out: &mut StepOutput) {
        let n = self.n;
        let task = self.layout.task;
        let s = &mut self.envs[e];
        let (reward, contacts) = task.reward(&s.pos[..n]);
        let collision = contacts > 0;
        let truncated = s.t as usize >= self.layout.episode_steps;
        s.ret += reward;
        s.collisions += u32::from(collision);
        out.reward[e] = reward;
        out.terminated[e] = false;
        out.truncated[e] = truncated;
        out.success[e] = task.success(&s.pos[..n]);
        out.collision[e] = collision;
        let mut o = [0.0f32; COOPNAV_OBS_DIM];
        let s = &self.envs[e];
        for a in 0..n {
            self.write_obs(s, a, &mut o);
            let k = (e * n + a) * COOPNAV_PERSONAL_DIM;
            out.next_personal[k..k + COOPNAV_PERSONAL_DIM]
                .copy_from_slice(&o[..COOPNAV_PERSONAL_DIM]);
            if truncated {
                let k = (e * n + a) * COOPNAV_OBS_DIM;
                out.terminal_obs[k..k + COOPNAV_OBS_DIM].copy_from_slice(&o);
            }
        }
        if truncated {
            self.write_global(
                s,
                &mut out.terminal_global_state[e * 4 * n..(e + 1) * 4 * n],
            );
            out.episode_return[e] = s.ret;
            out.episode_length[e] = u32::from(s.t);
            out.episode_collisions[e] = s.collisions;
            self.reset_env(e);
        }
    }

    /// Steps every env with `actions` (env-major, already validated), auto-resetting
    /// finished episodes.
    pub(crate) fn step(&mut self, actions: &[u8], out: &mut StepOutput) {
        let n = self.n;
        for e in 0..self.envs.len() {
            self.integrate(e, &actions[e * n..e * n + n]);
            self.record_step(e, out);
            self.write_current(e, out);
        }
    }

    /// Sets the positions and velocities of env `env` (for tests).
    #[cfg(test)]
    pub(crate) fn set_state(&mut self, env: usize, pos: &[[f32; 2]], vel: &[[f32; 2]]) {
        let s = &mut self.envs[env];
        s.pos[..pos.len()].copy_from_slice(pos);
        s.vel[..vel.len()].copy_from_slice(vel);
    }

    /// Rewrites env `env`'s current-state buffers (for tests, after [`Self::set_state`]).
    #[cfg(test)]
    pub(crate) fn refresh_for_test(&self, env: usize, out: &mut StepOutput) {
        self.write_current(env, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn batch_of(layout: CoopNavLayout, envs: usize) -> (CoopNavBatch, StepOutput) {
        let spec = layout.spec(None);
        let mut b = CoopNavBatch::new(layout, envs, 7);
        let mut out = StepOutput::new(&spec, envs);
        b.reset(&mut out);
        (b, out)
    }

    fn batch(envs: usize) -> (CoopNavBatch, StepOutput) {
        batch_of(CoopNavLayout::joint(&CoopNavConfig::default()), envs)
    }

    fn personal_batch(agent: usize, config: &CoopNavConfig) -> (CoopNavBatch, StepOutput) {
        batch_of(CoopNavLayout::personalized(agent, config).unwrap(), 1)
    }

    /// Velocity after one no-op step from rest at `p`, alone (only the wall pushes).
    fn velocity_after_one_step_at(p: [f32; 2]) -> [f32; 2] {
        let mut config = CoopNavConfig::default();
        config.personal.start_noise = 0.0;
        let (mut b, mut out) = personal_batch(0, &config);
        b.set_state(0, &[p], &[[0.0; 2]]);
        b.step(&[0], &mut out);
        b.snapshot(0).velocities[0]
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn velocity_and_position_follow_damped_euler_integration() {
        let (mut b, mut out) = batch(1);
        // Agent 0 pushes +x, agent 1 pushes −y; both far from the wall and each other.
        b.step(&[1, 4], &mut out);
        let s = b.snapshot(0);
        assert!(close(s.velocities[0][0], 0.5) && close(s.velocities[0][1], 0.0));
        assert!(close(s.positions[0][0], -0.85) && close(s.positions[0][1], 0.45));
        assert!(close(s.velocities[1][1], -0.5));
        assert!(close(s.positions[1][1], 0.225));
        b.step(&[1, 0], &mut out);
        let s = b.snapshot(0);
        // v = 0.5·0.75 + 0.5 = 0.875; p = −0.85 + 0.0875.
        assert!(close(s.velocities[0][0], 0.875));
        assert!(close(s.positions[0][0], -0.7625));
        // Agent 1 coasts: v = −0.5·0.75.
        assert!(close(s.velocities[1][1], -0.375));
        assert!(close(s.positions[1][1], 0.1875));
    }

    #[test]
    fn contact_force_matches_hand_computed_values() {
        // At exactly the contact distance: 100 · 1e-3 · ln 2.
        assert!(close(
            contact_magnitude(0.3, 0.3),
            0.1 * std::f32::consts::LN_2
        ));
        // 0.05 inside: softplus(50) = 50 (to f32 precision) → 5.
        assert!(close(contact_magnitude(0.25, 0.3), 5.0));
        // Far apart: nothing.
        assert!(contact_magnitude(0.5, 0.3) < 1e-30);
        // Two overlapping agents at rest push each other apart along the line of centres.
        let (mut b, mut out) = batch(1);
        b.set_state(0, &[[0.5, -0.8], [0.5, -0.55]], &[[0.0; 2]; 2]);
        b.step(&[0, 0], &mut out);
        let s = b.snapshot(0);
        assert!(close(s.velocities[0][1], -0.5) && close(s.velocities[1][1], 0.5));
        assert!(close(s.velocities[0][0], 0.0) && close(s.velocities[1][0], 0.0));
        // They separated within the step: no contact at the new positions.
        assert!(!out.collision[0]);
        // Pushing into each other against the contact force keeps them in contact.
        b.set_state(0, &[[0.5, -0.8], [0.5, -0.51]], &[[0.0; 2]; 2]);
        b.step(&[0, 4], &mut out);
        assert!(out.collision[0]);
        assert!(close(
            out.reward[0],
            coopnav_reward(&b.snapshot(0).positions).0
        ));
    }

    fn assert_velocity(p: [f32; 2], expected: [f32; 2]) {
        let v = velocity_after_one_step_at(p);
        assert!(
            (v[0] - expected[0]).abs() < 1e-4 && (v[1] - expected[1]).abs() < 1e-4,
            "at {p:?}: velocity {v:?}, expected {expected:?}"
        );
    }

    /// One no-op step from rest: `v = F·dt/m = 0.1·F`, with `F = 100 · 1e-3 · softplus(pen/1e-3)
    /// = 0.1 · pen/1e-3` once the penetration `pen = d_min − dist` is well above 1e-3 (every
    /// case here), pointing along the pushing face's normal or away from the corner.
    /// Box: centre (−0.1, 0.2), half-width hw = 0.15, half-height hh = 0.4; agent size 0.15.
    #[test]
    fn wall_pushes_through_the_face_of_the_diagonal_wedge() {
        let (cx, cy) = (WALL_CENTER[0], WALL_CENTER[1]);
        // Top wedge inside: (dx, dy) = (0.05, 0.3), dy/hh = 0.75 > dx/hw = 0.33; the top face,
        // d_min = 0.15 + 0.4, pen = 0.25: F = (0, 25), v = (0, 2.5).
        assert_velocity([cx + 0.05, cy + 0.3], [0.0, 2.5]);
        // Bottom wedge inside: (−0.05, −0.35): pen = 0.55 − 0.35 = 0.2: v = (0, −2).
        assert_velocity([cx - 0.05, cy - 0.35], [0.0, -2.0]);
        // Right wedge inside: (0.12, 0.1), dx/hw = 0.8 > dy/hh = 0.25; d_min = 0.15 + 0.15,
        // pen = 0.18: v = (1.8, 0).
        assert_velocity([cx + 0.12, cy + 0.1], [1.8, 0.0]);
        // Left wedge inside: (−0.1, −0.05): pen = 0.3 − 0.1 = 0.2: v = (−2, 0).
        assert_velocity([cx - 0.1, cy - 0.05], [-2.0, 0.0]);
        // Outside, above the top face within its x extent: (0.1, hh + 0.1): pen = 0.05,
        // v = (0, 0.5).
        assert_velocity([cx + 0.1, cy + 0.5], [0.0, 0.5]);
        // Outside, right of the right face within its y extent: (hw + 0.1, −0.3): pen = 0.05.
        assert_velocity([cx + 0.25, cy - 0.3], [0.5, 0.0]);
        // Off the top-right corner: 0.1 from it along (0.6, 0.8), d_min = 0.15, pen = 0.05:
        // |F| = 5, v = (0.3, 0.4).
        assert_velocity([cx + 0.15 + 0.06, cy + 0.4 + 0.08], [0.3, 0.4]);
        // Off the bottom-left corner along (−0.8, −0.6).
        assert_velocity([cx - 0.15 - 0.08, cy - 0.4 - 0.06], [-0.4, -0.3]);
        // Far away: nothing.
        let f = wall_force(AGENT_STARTS[0]);
        assert!(f[0].abs() < 1e-20 && f[1].abs() < 1e-20);
    }

    /// Issue 12: near a corner inside the box the shallower face and the diagonal wedge
    /// disagree. At (dx, dy) = (0.1, 0.3) the right face is 0.05 away and the top face 0.1, so
    /// the shallower-face rule pushed right: pen = 0.3 − 0.1 = 0.2, v = (2, 0). The wedge is the
    /// top one (dy/hh = 0.75 > dx/hw = 0.67), as the authors' code has it: the top face pushes,
    /// pen = 0.55 − 0.3 = 0.25, v = (0, 2.5).
    #[test]
    fn regression_issue_12_corner_wedge_pushes_through_the_diagonal_face() {
        let (cx, cy) = (WALL_CENTER[0], WALL_CENTER[1]);
        assert_velocity([cx + 0.1, cy + 0.3], [0.0, 2.5]);
        // Bottom-left: (−0.12, −0.33), the left face 0.03 away, the bottom 0.07; wedge bottom
        // (0.825 > 0.8): pen = 0.55 − 0.33 = 0.22, v = (0, −2.2) (the old rule gave (−1.8, 0)).
        assert_velocity([cx - 0.12, cy - 0.33], [0.0, -2.2]);
        // And the step moves the agent by v·dt from there.
        let mut config = CoopNavConfig::default();
        config.personal.start_noise = 0.0;
        let (mut b, mut out) = personal_batch(0, &config);
        b.set_state(0, &[[cx + 0.1, cy + 0.3]], &[[0.0; 2]]);
        b.step(&[0], &mut out);
        let p = b.snapshot(0).positions[0];
        assert!(
            close(p[0], cx + 0.1) && close(p[1], cy + 0.3 + 0.25),
            "{p:?}"
        );
    }

    /// The contact is soft (as in MPE): at top speed an agent's centre can dip a few
    /// hundredths into the box before it is pushed back. Tunnelling means getting through, so
    /// the test watches the box shrunk by this margin on every side (its core).
    const CORE_MARGIN: f32 = WALL_WIDTH / 4.0;

    /// Whether the segment `a → b` passes through the open interior of the wall box shrunk
    /// by `margin` on every side (slab test).
    fn segment_hits_box(a: [f32; 2], b: [f32; 2], margin: f32) -> bool {
        let lo = [
            WALL_CENTER[0] - WALL_WIDTH / 2.0 + margin,
            WALL_CENTER[1] - WALL_HEIGHT / 2.0 + margin,
        ];
        let hi = [
            WALL_CENTER[0] + WALL_WIDTH / 2.0 - margin,
            WALL_CENTER[1] + WALL_HEIGHT / 2.0 - margin,
        ];
        let (mut t0, mut t1) = (0.0f32, 1.0f32);
        for k in 0..2 {
            let d = b[k] - a[k];
            if d.abs() < 1e-12 {
                if a[k] <= lo[k] || a[k] >= hi[k] {
                    return false;
                }
            } else {
                let (mut ta, mut tb) = ((lo[k] - a[k]) / d, (hi[k] - a[k]) / d);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
            }
        }
        t0 < t1
    }

    #[test]
    fn no_agent_tunnels_through_the_wall_in_1000_random_episodes() {
        let (mut b, mut out) = batch(100);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2024);
        let mut actions = vec![0u8; 200];
        // Random actions biased towards +x so agents hit the wall often and hard.
        let mut prev: Vec<CoopNavSnapshot> = (0..100).map(|e| b.snapshot(e)).collect();
        let mut max_pen = 0.0f32;
        let mut max_depth = f32::NEG_INFINITY;
        for _ in 0..500 {
            for a in &mut actions {
                *a = if rng.random::<f32>() < 0.5 {
                    1
                } else {
                    rng.random_range(0..5)
                };
            }
            b.step(&actions, &mut out);
            for (e, p) in prev.iter_mut().enumerate() {
                let s = b.snapshot(e);
                if s.t > 0 {
                    for a in 0..2 {
                        assert!(
                            !segment_hits_box(p.positions[a], s.positions[a], CORE_MARGIN),
                            "agent {a} went through the wall: {:?} -> {:?}",
                            p.positions[a],
                            s.positions[a]
                        );
                        let inside_x =
                            WALL_WIDTH / 2.0 - (s.positions[a][0] - WALL_CENTER[0]).abs();
                        let inside_y =
                            WALL_HEIGHT / 2.0 - (s.positions[a][1] - WALL_CENTER[1]).abs();
                        max_depth = max_depth.max(inside_x.min(inside_y));
                        let dx = (s.positions[a][0] - WALL_CENTER[0]).abs() - WALL_WIDTH / 2.0;
                        let dy = (s.positions[a][1] - WALL_CENTER[1]).abs() - WALL_HEIGHT / 2.0;
                        if dy < 0.0 && dx < AGENT_SIZE {
                            max_pen = max_pen.max(AGENT_SIZE - dx);
                        }
                    }
                }
                *p = s;
            }
        }
        // The agents do reach the wall (the test is not vacuous).
        assert!(max_pen > 0.02, "max penetration {max_pen}");
        // The centre never gets near the core either (measured: about 0.045 of 0.15).
        assert!(max_depth < CORE_MARGIN, "centre {max_depth} inside the box");
        // Whole-segment check on the full box for the unpushed case: an agent drifting at
        // full speed into the wall never jumps over it.
        assert!(segment_hits_box([-0.3, 0.2], [0.1, 0.2], 0.0));
        assert!(!segment_hits_box([-0.3, 0.7], [0.1, 0.7], 0.0));
    }

    #[test]
    fn reward_matches_hand_computed_values() {
        // Agent 0 on landmark 0, agent 1 far away: landmark 0 term 0.3, landmark 1 is 0.391
        // from agent 0 (> 0.3), agent 0 term 0.3, agent 1 term 0: shared 0.6, team 2·0.6.
        let (r, c) = coopnav_reward(&[LANDMARKS[0], [-0.9, 0.9]]);
        assert!(close(r, 1.2) && c == 0, "{r}");
        // Agents 0.1 from landmark 0 and 0.2 from landmark 1, not touching (0.4 apart).
        let p0 = [LANDMARKS[0][0] - 0.1, LANDMARKS[0][1]];
        let p1 = [LANDMARKS[1][0], LANDMARKS[1][1] + 0.2];
        let (r, c) = coopnav_reward(&[p0, p1]);
        let d01 = ((p0[0] - p1[0]).powi(2) + (p0[1] - p1[1]).powi(2)).sqrt();
        assert!(d01 > 0.3 && c == 0);
        let d_l1 = |p: [f32; 2]| {
            ((p[0] - LANDMARKS[1][0]).powi(2) + (p[1] - LANDMARKS[1][1]).powi(2)).sqrt()
        };
        let d_l0 = |p: [f32; 2]| {
            ((p[0] - LANDMARKS[0][0]).powi(2) + (p[1] - LANDMARKS[0][1]).powi(2)).sqrt()
        };
        let landmark_terms = (0.3 - 0.1) + (0.3 - d_l1(p0).min(0.2)).max(0.0);
        let agent_terms = (0.3 - 0.1f32.min(d_l1(p0))) + (0.3 - 0.2f32.min(d_l0(p1))).max(0.0);
        assert!(close(r, 2.0 * (landmark_terms + agent_terms)), "{r}");
        // Two agents in contact far from the landmarks: each counts the other, −2 in total.
        let (r, c) = coopnav_reward(&[[-0.9, -0.9], [-0.7, -0.9]]);
        assert!(close(r, -2.0) && c == 1, "{r}");
        // Alone: no contact term at all.
        let (r, c) = coopnav_reward(&[LANDMARKS[1]]);
        assert!(close(r, 0.6) && c == 0, "{r}");
    }

    #[test]
    fn step_reward_is_the_reward_of_the_new_positions() {
        let (mut b, mut out) = batch(1);
        b.set_state(0, &[[0.95, -0.45], [0.55, -0.2]], &[[0.0; 2]; 2]);
        b.step(&[2, 4], &mut out);
        let s = b.snapshot(0);
        let (r, _) = coopnav_reward(&s.positions);
        assert!(r > 0.0);
        assert!(close(out.reward[0], r));
        assert!(out.success[0], "both landmarks covered: {:?}", s.positions);
    }

    #[test]
    fn observation_has_the_documented_12_dim_layout() {
        let (mut b, mut out) = batch(1);
        b.set_state(0, &[[0.1, 0.2], [0.4, -0.3]], &[[0.5, -0.25], [0.0, 1.0]]);
        b.refresh_for_test(0, &mut out);
        let [l0, l1] = LANDMARKS;
        let o0 = out.obs_of(0, 0);
        let expected0 = [
            0.5,
            -0.25,
            0.1,
            0.2,
            l0[0] - 0.1,
            l0[1] - 0.2,
            l1[0] - 0.1,
            l1[1] - 0.2,
            0.3,
            -0.5,
            0.0,
            0.0,
        ];
        for (k, (a, e)) in o0.iter().zip(expected0).enumerate() {
            assert!(close(*a, e), "dim {k}: {a} vs {e}");
        }
        let o1 = out.obs_of(0, 1);
        assert!(close(o1[8], -0.3) && close(o1[9], 0.5));
        assert_eq!(out.personal_of(0, 0), &o0[..8]);
        assert_eq!(
            &out.global_state,
            &[0.1, 0.2, 0.5, -0.25, 0.4, -0.3, 0.0, 1.0]
        );
    }

    #[test]
    fn joint_episodes_last_50_steps_without_early_termination() {
        let (mut b, mut out) = batch(2);
        b.set_state(0, &[LANDMARKS[0], LANDMARKS[1]], &[[0.0; 2]; 2]);
        for t in 1..=50 {
            b.step(&[0; 4], &mut out);
            assert!(!out.terminated[0] && !out.terminated[1]);
            assert_eq!(out.truncated[0], t == 50);
            if t == 1 {
                assert!(out.success[0] && !out.success[1]);
            }
        }
        assert_eq!(out.episode_length[0], 50);
        assert!(out.episode_return[0] > out.episode_return[1]);
        // Auto-reset to the fixed starts.
        assert_eq!(b.snapshot(0).positions, AGENT_STARTS.to_vec());
    }

    #[test]
    fn personalized_task_is_one_agent_going_to_its_own_landmark() {
        let layout = CoopNavLayout::personalized(1, &CoopNavConfig::default()).unwrap();
        assert_eq!(layout.task, CoopNavTask::OwnLandmark { target: 0 });
        let spec = layout.spec(Some(1));
        assert_eq!(
            (
                spec.num_agents,
                spec.obs_dim,
                spec.personal_dim,
                spec.global_state_dim,
                spec.episode_limit
            ),
            (1, 12, 8, 4, 25)
        );
        let (mut b, mut out) = personal_batch(1, &CoopNavConfig::default());
        assert_eq!(&out.obs[8..], &[0.0; 4]);
        // Dense reward: minus the distance to landmark 0 after the step; agent 1 at rest 0.3
        // left of it moves nothing with a no-op.
        let [l0, l1] = LANDMARKS;
        b.set_state(0, &[[l0[0] - 0.3, l0[1]]], &[[0.0; 2]]);
        b.step(&[0], &mut out);
        assert!(close(out.reward[0], -0.3) && !out.success[0]);
        // On its own landmark: reward 0, success.
        b.set_state(0, &[[l0[0] - 0.05, l0[1]]], &[[0.0; 2]]);
        b.step(&[0], &mut out);
        assert!(close(out.reward[0], -0.05) && out.success[0]);
        // On the other landmark: no success, reward −|L1 − L0|.
        b.set_state(0, &[l1], &[[0.0; 2]]);
        b.step(&[0], &mut out);
        assert!(!out.success[0]);
        assert!(close(out.reward[0], -dist(l0, l1)), "{}", out.reward[0]);
        // Agent 0's landmark is landmark 1.
        let (mut b, mut out) = personal_batch(0, &CoopNavConfig::default());
        b.set_state(0, &[l1], &[[0.0; 2]]);
        b.step(&[0], &mut out);
        assert!(close(out.reward[0], 0.0) && out.success[0]);
    }

    #[test]
    fn either_landmark_task_keeps_the_sparse_reward_and_accepts_both() {
        let mut config = CoopNavConfig::default();
        config.personal.task = PersonalTask::EitherLandmark;
        for l in LANDMARKS {
            let (mut b, mut out) = personal_batch(1, &config);
            b.set_state(0, &[l], &[[0.0; 2]]);
            b.step(&[0], &mut out);
            // Alone on a landmark: 0.3 (landmark term) + 0.3 (agent term).
            assert!(out.success[0] && close(out.reward[0], 0.6), "{l:?}");
        }
    }

    #[test]
    fn success_needs_a_landmark_within_agent_minus_landmark_size() {
        assert!(close(COVER_DISTANCE, 0.1));
        let [l0, l1] = LANDMARKS;
        let joint = CoopNavTask::Joint {
            self_collision: false,
        };
        assert!(joint.success(&[[l0[0] + 0.099, l0[1]], [l1[0], l1[1] - 0.099]]));
        // 0.12 from a landmark counted under the old 0.15 rule; not any more.
        assert!(!joint.success(&[[l0[0] + 0.12, l0[1]], l1]));
        assert!(!joint.success(&[l0, [l0[0], l0[1] + 0.05]]));
    }

    #[test]
    fn self_collision_costs_one_per_agent_and_step() {
        let mut config = CoopNavConfig::default();
        let far = [[-0.9, -0.9], [-0.4, -0.9]];
        let mut returns = Vec::new();
        for self_collision in [false, true] {
            config.self_collision = self_collision;
            let (mut b, mut out) = batch_of(CoopNavLayout::joint(&config), 1);
            b.set_state(0, &far, &[[0.0; 2]; 2]);
            b.step(&[0, 0], &mut out);
            returns.push(out.reward[0]);
            // The constant is not a contact: the collision flag stays off.
            assert!(!out.collision[0]);
        }
        assert!(
            close(returns[0], 0.0) && close(returns[1], -2.0),
            "{returns:?}"
        );
    }

    #[test]
    fn personalized_starts_are_uniform_in_the_start_box_and_seeded() {
        let config = CoopNavConfig::default();
        let layout = CoopNavLayout::personalized(0, &config).unwrap();
        let (mut b, mut out) = batch_of(layout.clone(), 64);
        let start = AGENT_STARTS[0];
        let mut offsets = Vec::new();
        for _ in 0..4 {
            for e in 0..64 {
                let s = b.snapshot(e);
                assert_eq!(s.velocities[0], [0.0, 0.0]);
                let d = [s.positions[0][0] - start[0], s.positions[0][1] - start[1]];
                assert!(
                    d[0].abs() <= 0.2 + 1e-6 && d[1].abs() <= 0.2 + 1e-6,
                    "{d:?}"
                );
                offsets.push(d);
                assert_eq!(
                    layout.start_state_mismatch(out.personal_of(e, 0), 1e-6),
                    None
                );
            }
            for _ in 0..25 {
                b.step(&[0; 64], &mut out);
            }
        }
        // Spread over the box: both signs on each axis, a mean offset near 0 (std of a
        // uniform ±0.2 is 0.115; of the mean of 256 draws 0.007).
        for k in 0..2 {
            let mean = offsets.iter().map(|d| d[k]).sum::<f32>() / offsets.len() as f32;
            assert!(mean.abs() < 0.03, "axis {k}: mean offset {mean}");
            assert!(offsets.iter().any(|d| d[k] > 0.15) && offsets.iter().any(|d| d[k] < -0.15));
        }
        // The same seed gives the same starts.
        let (again, _) = batch_of(layout, 64);
        let (first, _) = batch_of(CoopNavLayout::personalized(0, &config).unwrap(), 64);
        assert_eq!(again.snapshot(63), first.snapshot(63));
    }

    #[test]
    fn start_states_must_be_at_rest_in_the_region_and_consistent() {
        let layout = CoopNavLayout::personalized(0, &CoopNavConfig::default()).unwrap();
        let at = |p: [f32; 2], v: [f32; 2]| personal_state(p, v).to_vec();
        let corner = [AGENT_STARTS[0][0] + 0.2, AGENT_STARTS[0][1] - 0.2];
        assert_eq!(
            layout.start_state_mismatch(&at(corner, [0.0; 2]), 1e-4),
            None
        );
        let e = layout
            .start_state_mismatch(&at([corner[0] + 0.01, corner[1]], [0.0; 2]), 1e-4)
            .unwrap();
        assert!(e.contains("outside its start region"), "{e}");
        let e = layout
            .start_state_mismatch(&at(corner, [0.0, 0.5]), 1e-4)
            .unwrap();
        assert!(e.contains("not at rest"), "{e}");
        let mut bad = at(corner, [0.0; 2]);
        bad[6] += 0.01;
        let e = layout.start_state_mismatch(&bad, 1e-4).unwrap();
        assert!(e.contains("landmark 1"), "{e}");
    }

    #[test]
    fn config_shape_agrees_with_the_map() {
        assert_eq!(crate::config::env::COOPNAV_AGENTS, AGENT_STARTS.len());
        assert_eq!(crate::config::env::COOPNAV_LANDMARKS, LANDMARKS.len());
    }
}
