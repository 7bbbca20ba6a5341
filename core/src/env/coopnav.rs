//! coopnav-wall: cooperative navigation of two particle agents around a box wall, with the
//! physics of the multi-agent particle environment (MPE), DESIGN §2.
//!
//! Per step: force `5·u` from the discrete action (`0 no-op, 1 +x, 2 −x, 3 +y, 4 −y`), plus soft
//! contact forces `100 · Δ/|Δ| · k·log(1 + exp(−(|Δ| − d_min)/k))` (k = 1e-3) between the agents
//! and from the wall; then `v ← v(1 − damping) + (F/m)·dt`, `p ← p + v·dt`. The team reward is
//! `Σ_agents [Σ_landmarks max(0, 0.3 − min_agent d) + Σ_agents max(0, 0.3 − min_landmark d) −
//! collisions]` with `collisions` = number of *other* agents in contact. Episodes last 50
//! steps; nothing terminates them early. The dynamics are deterministic: the seed has no
//! effect on this scenario.

use super::spec::{MAX_AGENTS, NUM_ACTIONS, ScenarioKind, ScenarioSpec};
use super::vec::StepOutput;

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
/// Episode length.
pub const COOPNAV_EPISODE_LIMIT: usize = 50;
/// Observation length per agent.
pub const COOPNAV_OBS_DIM: usize = 12;
/// Personal state length: own velocity, own position, landmarks relative to self.
pub const COOPNAV_PERSONAL_DIM: usize = 8;
/// Name of the scenario.
pub const COOPNAV_SCENARIO: &str = "coopnav-wall";

/// A landmark counts as reached when an agent's centre is within this distance (the agent's
/// disc covers the landmark's centre). Only the `success` flag uses it.
pub const COVER_DISTANCE: f32 = AGENT_SIZE;

/// Which agents a coopnav batch simulates.
#[derive(Debug, Clone, PartialEq)]
pub struct CoopNavLayout {
    /// Scenario name (`coopnav-wall` or `coopnav-wall:agent<i>`).
    pub name: String,
    /// Start of each simulated agent.
    pub starts: Vec<[f32; 2]>,
    /// Joint task: success when every landmark is covered; personalized task: when the agent
    /// covers either landmark.
    pub personalized: bool,
}

impl CoopNavLayout {
    /// The joint scenario.
    pub fn joint() -> Self {
        CoopNavLayout {
            name: COOPNAV_SCENARIO.to_string(),
            starts: AGENT_STARTS.to_vec(),
            personalized: false,
        }
    }

    /// The personalized MDP of `agent`: that agent alone, reaching either landmark.
    pub fn personalized(agent: usize) -> Self {
        CoopNavLayout {
            name: format!("{COOPNAV_SCENARIO}:agent{agent}"),
            starts: vec![AGENT_STARTS[agent]],
            personalized: true,
        }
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
            episode_limit: COOPNAV_EPISODE_LIMIT,
            kind: ScenarioKind::Continuous,
            oracle_return: None,
        }
    }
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

/// Force of the box wall on an agent centred at `p`: pushes out of the nearest face (top/bottom
/// with `d_min = size + h/2`, left/right with `d_min = size + w/2`) or, in a corner region, away
/// from the nearest corner with `d_min = size`.
#[inline]
pub fn wall_force(p: [f32; 2]) -> [f32; 2] {
    let hw = WALL_WIDTH / 2.0;
    let hh = WALL_HEIGHT / 2.0;
    let dx = p[0] - WALL_CENTER[0];
    let dy = p[1] - WALL_CENTER[1];
    let within_x = dx.abs() <= hw;
    let within_y = dy.abs() <= hh;
    // Inside the box both faces apply: push out through the shallower one.
    let face_y = within_x && (!within_y || hh - dy.abs() <= hw - dx.abs());
    let face_x = within_y && !face_y;
    let (delta, d_min) = if face_y {
        ([0.0, dy], AGENT_SIZE + hh)
    } else if face_x {
        ([dx, 0.0], AGENT_SIZE + hw)
    } else {
        let corner = [
            WALL_CENTER[0] + hw.copysign(dx),
            WALL_CENTER[1] + hh.copysign(dy),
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

/// Team reward and contact count of a configuration of `n` agents.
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
    (n as f32 * shared - 2.0 * contacts as f32, contacts)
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
    /// Builds `num_envs` envs of `layout`.
    pub(crate) fn new(layout: CoopNavLayout, num_envs: usize) -> Self {
        let n = layout.starts.len();
        assert!((1..=MAX_AGENTS).contains(&n));
        let mut b = CoopNavBatch {
            layout,
            n,
            envs: vec![
                CoopNavState {
                    pos: [[0.0; 2]; MAX_AGENTS],
                    vel: [[0.0; 2]; MAX_AGENTS],
                    t: 0,
                    ret: 0.0,
                    collisions: 0,
                };
                num_envs
            ],
        };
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

    fn reset_env(&mut self, e: usize) {
        let s = &mut self.envs[e];
        for (a, start) in self.layout.starts.iter().enumerate() {
            s.pos[a] = *start;
            s.vel[a] = [0.0, 0.0];
        }
        s.t = 0;
        s.ret = 0.0;
        s.collisions = 0;
    }

    /// Writes observation `a` of state `s` (12 numbers) into `o`.
    #[inline]
    fn write_obs(&self, s: &CoopNavState, a: usize, o: &mut [f32]) {
        let p = s.pos[a];
        o[0] = s.vel[a][0];
        o[1] = s.vel[a][1];
        o[2] = p[0];
        o[3] = p[1];
        for (k, l) in LANDMARKS.iter().enumerate() {
            o[4 + 2 * k] = l[0] - p[0];
            o[5 + 2 * k] = l[1] - p[1];
        }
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

    /// Steps every env with `actions` (env-major, already validated), auto-resetting
    /// finished episodes.
    pub(crate) fn step(&mut self, actions: &[u8], out: &mut StepOutput) {
        let n = self.n;
        for e in 0..self.envs.len() {
            let acts = &actions[e * n..e * n + n];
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
            // Every force was taken at the positions before the move (the wall force depends
            // only on the agent's own position), then all agents integrate at once.
            for ((p, v), f) in s.pos[..n].iter_mut().zip(&mut s.vel[..n]).zip(&force) {
                let w = wall_force(*p);
                for k in 0..2 {
                    v[k] = v[k] * (1.0 - DAMPING) + (f[k] + w[k]) / MASS * DT;
                    p[k] += v[k] * DT;
                }
            }
            s.t += 1;
            let (reward, contacts) = coopnav_reward(&s.pos[..n]);
            let collision = contacts > 0;
            let covered = |l: &[f32; 2]| s.pos[..n].iter().any(|p| dist(*p, *l) < COVER_DISTANCE);
            let success = if self.layout.personalized {
                LANDMARKS.iter().any(covered)
            } else {
                LANDMARKS.iter().all(covered)
            };
            let truncated = s.t as usize >= COOPNAV_EPISODE_LIMIT;
            s.ret += reward;
            s.collisions += u32::from(collision);
            out.reward[e] = reward;
            out.terminated[e] = false;
            out.truncated[e] = truncated;
            out.success[e] = success;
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
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn batch(envs: usize) -> (CoopNavBatch, StepOutput) {
        let layout = CoopNavLayout::joint();
        let spec = layout.spec(None);
        let mut b = CoopNavBatch::new(layout, envs);
        let mut out = StepOutput::new(&spec, envs);
        b.reset(&mut out);
        (b, out)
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

    #[test]
    fn wall_pushes_out_of_faces_and_corners() {
        let hw = WALL_WIDTH / 2.0;
        let hh = WALL_HEIGHT / 2.0;
        let (cx, cy) = (WALL_CENTER[0], WALL_CENTER[1]);
        // Top face, 0.05 inside the contact distance size + h/2.
        let f = wall_force([cx, cy + hh + AGENT_SIZE - 0.05]);
        assert!(close(f[0], 0.0) && close(f[1], 5.0), "{f:?}");
        // Bottom face.
        let f = wall_force([cx + 0.1, cy - hh - AGENT_SIZE + 0.05]);
        assert!(close(f[0], 0.0) && close(f[1], -5.0), "{f:?}");
        // Left face: d_min = size + w/2.
        let f = wall_force([cx - hw - AGENT_SIZE + 0.05, cy]);
        assert!(close(f[0], -5.0) && close(f[1], 0.0), "{f:?}");
        // Right face.
        let f = wall_force([cx + hw + AGENT_SIZE - 0.05, cy + 0.3]);
        assert!(close(f[0], 5.0) && close(f[1], 0.0), "{f:?}");
        // Top-right corner region: 0.1 from the corner along (0.6, 0.8), d_min = size.
        let f = wall_force([cx + hw + 0.06, cy + hh + 0.08]);
        assert!(close(f[0], 3.0) && close(f[1], 4.0), "{f:?}");
        // Far away: nothing.
        let f = wall_force(AGENT_STARTS[0]);
        assert!(f[0].abs() < 1e-20 && f[1].abs() < 1e-20);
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
        for _ in 0..10 * COOPNAV_EPISODE_LIMIT {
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
    fn episodes_last_50_steps_without_early_termination() {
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
    fn personalized_task_is_one_agent_reaching_either_landmark() {
        let layout = CoopNavLayout::personalized(1);
        let spec = layout.spec(Some(1));
        assert_eq!(
            (
                spec.num_agents,
                spec.obs_dim,
                spec.personal_dim,
                spec.global_state_dim
            ),
            (1, 12, 8, 4)
        );
        let mut b = CoopNavBatch::new(layout, 1);
        let mut out = StepOutput::new(&spec, 1);
        b.reset(&mut out);
        assert_eq!(b.snapshot(0).positions, vec![AGENT_STARTS[1]]);
        assert_eq!(&out.obs[8..], &[0.0; 4]);
        b.set_state(0, &[LANDMARKS[1]], &[[0.0; 2]]);
        b.step(&[0], &mut out);
        assert!(out.success[0]);
        assert!(close(out.reward[0], 0.6));
    }
}
