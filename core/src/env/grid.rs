//! Gridworld mechanics shared by the lava and door scenarios (DESIGN §2).
//!
//! Rules, in the order a step applies them:
//! 1. a permutation of the agents is drawn from the env's own seeded RNG;
//! 2. agents move one at a time in that order; a move off the grid, into a wall or into the
//!    closed door is a no-op; a move into a cell occupied (at that moment) by another agent is
//!    blocked and flags a collision for the step — so agents never share a cell and cannot swap;
//! 3. the step counter `t` is incremented and the door (if any) is updated: open iff its holder
//!    agent stands on its own goal;
//! 4. lava entered by any agent ends the episode with reward 0 (even in a collision step);
//!    otherwise success (every agent of the success set on its goal) ends it with
//!    `10 − 9·t/T`, which overrides the collision penalty; otherwise a collision costs −1;
//! 5. an episode not terminated by step `T` is truncated.
//!
//! Cells are numbered `i * cols + j` and at most 128 of them exist, so the occupancy, wall,
//! lava and door sets of a step are single `u128` bitmasks; moves come from a precomputed
//! `cell × action → cell` table. Nothing is allocated per step.

use super::output::{StepOutput, env_rngs};
use super::spec::{EnvError, MAX_AGENTS, NUM_ACTIONS, ScenarioKind, ScenarioSpec, ValueBounds};
use rand::RngCore;
use rand_xoshiro::Xoshiro256PlusPlus;

pub use super::spec::{DOWN, LEFT, RIGHT, STAY, UP};
/// Name of each action id, for figures and reports.
pub const ACTION_NAMES: [&str; NUM_ACTIONS] = ["left", "right", "up", "down", "stay"];

/// Episode limit `T` of every gridworld.
pub const GRID_EPISODE_LIMIT: usize = 100;
/// Success reward at `t = 0`: the reward is `SUCCESS_BASE − SUCCESS_SLOPE · t / T`.
pub const SUCCESS_BASE: f32 = 10.0;
/// Slope of the success reward (the authors' code uses 9; the paper's text writes 1).
pub const SUCCESS_SLOPE: f32 = 9.0;
/// Team reward of a step with a collision (and no success or lava).
pub const COLLISION_PENALTY: f32 = -1.0;

/// Largest number of cells a grid may have (one `u128` bitmask).
pub const MAX_CELLS: usize = 128;

/// Team reward of reaching success at step `t` of an episode limited to `limit` steps.
pub fn success_reward(t: usize, limit: usize) -> f32 {
    SUCCESS_BASE - SUCCESS_SLOPE * t as f32 / limit as f32
}

/// Where a gridworld cell lies after `action` from `(i, j)` on an empty `rows × cols` grid
/// (walls are not considered).
pub fn step_coords(rows: usize, cols: usize, (i, j): (usize, usize), action: u8) -> (usize, usize) {
    match action {
        LEFT if j > 0 => (i, j - 1),
        RIGHT if j + 1 < cols => (i, j + 1),
        UP if i + 1 < rows => (i + 1, j),
        DOWN if i > 0 => (i - 1, j),
        _ => (i, j),
    }
}

/// A door in a wall: passable iff agent `holder` stands on its own goal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Door {
    /// The door cell.
    pub cell: (usize, usize),
    /// The agent that holds the door open by standing on its goal.
    pub holder: usize,
}

/// Which agents must stand on their goals (at the same step) for success.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SuccessRule {
    /// Every agent (lava, and every personalized MDP).
    AllAgents,
    /// Only this agent (door: agent 0 reaching its goal ends the episode).
    Agent(usize),
}

/// The static map of a gridworld scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct GridLayout {
    /// Scenario name (`lava-4`, `door-hard:agent1`, ...).
    pub name: String,
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Wall cells (never passable).
    pub walls: Vec<(usize, usize)>,
    /// Lava cells (entering one ends the episode with reward 0).
    pub lava: Vec<(usize, usize)>,
    /// Start cell of each agent.
    pub starts: Vec<(usize, usize)>,
    /// Goal cell of each agent.
    pub goals: Vec<(usize, usize)>,
    /// The door, if the scenario has one.
    pub door: Option<Door>,
    /// Who must be on their goal for success.
    pub success: SuccessRule,
    /// Steps before truncation (`T`).
    pub episode_limit: usize,
    /// Oracle team return, where the paper states one.
    pub oracle_return: Option<f32>,
}

impl GridLayout {
    /// Number of agents.
    pub fn num_agents(&self) -> usize {
        self.starts.len()
    }

    /// The personalized MDP of `agent`: the same map with only that agent, no door logic (the
    /// door cell is open) and success when it reaches its own goal.
    pub fn personalized(&self, agent: usize) -> GridLayout {
        GridLayout {
            name: format!("{}:agent{agent}", self.name),
            rows: self.rows,
            cols: self.cols,
            walls: self.walls.clone(),
            lava: self.lava.clone(),
            starts: vec![self.starts[agent]],
            goals: vec![self.goals[agent]],
            door: None,
            success: SuccessRule::AllAgents,
            episode_limit: self.episode_limit,
            oracle_return: None,
        }
    }

    /// Spec of this layout as a learner sees it: global state = every agent's normalised
    /// `(i, j)`; each agent observes the global state; personal state = own `(i, j)`.
    pub fn spec(&self, base: &str, personal_agent: Option<usize>) -> ScenarioSpec {
        let n = self.num_agents();
        ScenarioSpec {
            name: self.name.clone(),
            base: base.to_string(),
            personal_agent,
            num_agents: n,
            num_actions: NUM_ACTIONS,
            global_state_dim: 2 * n,
            obs_dim: 2 * n,
            personal_dim: 2,
            episode_limit: self.episode_limit,
            kind: ScenarioKind::Grid {
                rows: self.rows,
                cols: self.cols,
            },
            oracle_return: self.oracle_return,
            // A step's reward is 0, the collision penalty or a success reward below
            // `SUCCESS_BASE`; every state value is a coordinate normalised to [0, 1].
            value_bounds: ValueBounds {
                reward_min: COLLISION_PENALTY,
                reward_max: SUCCESS_BASE,
                obs_abs: 1.0,
                state_abs: 1.0,
                max_episode_length: self.episode_limit as u32,
            },
        }
    }

    /// Cell number of `(i, j)`.
    pub fn cell_index(&self, (i, j): (usize, usize)) -> usize {
        i * self.cols + j
    }

    /// `(i, j)` of a cell number.
    pub fn cell_coords(&self, cell: usize) -> (usize, usize) {
        (cell / self.cols, cell % self.cols)
    }

    /// Whether `(i, j)` is a wall.
    pub fn is_wall(&self, cell: (usize, usize)) -> bool {
        self.walls.contains(&cell)
    }

    /// Whether `(i, j)` is lava.
    pub fn is_lava(&self, cell: (usize, usize)) -> bool {
        self.lava.contains(&cell)
    }

    /// The personal view of a cell: `(i / (rows − 1), j / (cols − 1))`, in `[0, 1]`.
    pub fn to_personal(&self, (i, j): (usize, usize)) -> [f32; 2] {
        [
            i as f32 / (self.rows - 1) as f32,
            j as f32 / (self.cols - 1) as f32,
        ]
    }

    /// The cell a personal view denotes (inverse of [`Self::to_personal`]); rejects values that
    /// are not within 1e-3 of a cell.
    pub fn from_personal(&self, values: &[f32]) -> Result<(usize, usize), EnvError> {
        let not_a_cell = || EnvError::NotACell {
            values: values.to_vec(),
            rows: self.rows,
            cols: self.cols,
        };
        let [vi, vj] = values else {
            return Err(not_a_cell());
        };
        let decode = |v: f32, n: usize| -> Option<usize> {
            let x = v * (n - 1) as f32;
            let r = x.round();
            ((x - r).abs() < 1e-3 && r >= 0.0 && r <= (n - 1) as f32).then_some(r as usize)
        };
        match (decode(*vi, self.rows), decode(*vj, self.cols)) {
            (Some(i), Some(j)) => Ok((i, j)),
            _ => Err(not_a_cell()),
        }
    }

    /// Where an agent ends up after `action` from `cell` on this map, walls considered (the
    /// door counts as open; other agents are not considered).
    pub fn moved(&self, cell: (usize, usize), action: u8) -> (usize, usize) {
        let to = step_coords(self.rows, self.cols, cell, action);
        if self.is_wall(to) { cell } else { to }
    }

    /// Checks the invariants the bitmask mechanics rely on.
    pub(crate) fn validate(&self) {
        assert!(
            self.rows >= 2 && self.cols >= 2,
            "grid must be at least 2x2"
        );
        assert!(
            self.rows * self.cols <= MAX_CELLS,
            "grid has more than 128 cells"
        );
        assert!((1..=MAX_AGENTS).contains(&self.num_agents()));
        assert_eq!(self.starts.len(), self.goals.len());
    }
}

/// All permutations of `0..n` (n ≤ 4), padded to 4 entries.
fn permutations(n: usize) -> Vec<[u8; MAX_AGENTS]> {
    fn rec(prefix: &mut Vec<u8>, n: usize, out: &mut Vec<[u8; MAX_AGENTS]>) {
        if prefix.len() == n {
            let mut p = [0u8; MAX_AGENTS];
            p[..n].copy_from_slice(prefix);
            out.push(p);
            return;
        }
        for a in 0..n as u8 {
            if !prefix.contains(&a) {
                prefix.push(a);
                rec(prefix, n, out);
                prefix.pop();
            }
        }
    }
    let mut out = Vec::new();
    rec(&mut Vec::new(), n, &mut out);
    out
}

/// Dynamic state of one gridworld env.
#[derive(Debug, Clone)]
struct GridState {
    /// Cell of each agent (first `n` entries used).
    pos: [u8; MAX_AGENTS],
    /// Steps taken in this episode.
    t: u16,
    /// Whether the door is open (only meaningful with a door).
    door_open: bool,
    /// Team return accumulated in this episode.
    ret: f32,
    /// Collisions in this episode.
    collisions: u32,
    /// The env's own RNG (move order).
    rng: Xoshiro256PlusPlus,
}

/// Snapshot of one gridworld env, for rendering and tests.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GridSnapshot {
    /// `(i, j)` of each agent.
    pub positions: Vec<(usize, usize)>,
    /// Whether the door is open.
    pub door_open: bool,
    /// Steps taken in the current episode.
    pub t: usize,
}

/// A batch of envs of one gridworld layout. Built and stepped through [`VecEnv`](super::VecEnv),
/// which validates actions and buffers first.
#[derive(Debug, Clone)]
pub struct GridBatch {
    layout: GridLayout,
    n: usize,
    /// `cell * NUM_ACTIONS + action → cell`, walls and borders applied.
    move_table: Vec<u8>,
    lava: u128,
    /// `(door cell, holder agent)`.
    door: Option<(u8, usize)>,
    start: [u8; MAX_AGENTS],
    goal: [u8; MAX_AGENTS],
    /// Bit `a` set: agent `a` must be on its goal for success.
    success_mask: u8,
    /// Personal view of each cell.
    norm: Vec<[f32; 2]>,
    perms: Vec<[u8; MAX_AGENTS]>,
    envs: Vec<GridState>,
}

impl GridBatch {
    /// Builds `num_envs` envs of `layout`; env `k` gets the `k`-th jump of a Xoshiro256++
    /// stream seeded with `seed`, so streams never overlap and the batch is reproducible.
    pub(crate) fn new(layout: GridLayout, num_envs: usize, seed: u64) -> Self {
        layout.validate();
        let n = layout.num_agents();
        let cells = layout.rows * layout.cols;
        let mut move_table = vec![0u8; cells * NUM_ACTIONS];
        for c in 0..cells {
            for a in 0..NUM_ACTIONS as u8 {
                let to = layout.moved(layout.cell_coords(c), a);
                move_table[c * NUM_ACTIONS + a as usize] = layout.cell_index(to) as u8;
            }
        }
        let mask = |cells_list: &[(usize, usize)]| {
            cells_list
                .iter()
                .fold(0u128, |m, &c| m | 1u128 << layout.cell_index(c))
        };
        let lava = mask(&layout.lava);
        let mut start = [0u8; MAX_AGENTS];
        let mut goal = [0u8; MAX_AGENTS];
        for a in 0..n {
            start[a] = layout.cell_index(layout.starts[a]) as u8;
            goal[a] = layout.cell_index(layout.goals[a]) as u8;
        }
        let success_mask = match layout.success {
            SuccessRule::AllAgents => ((1u16 << n) - 1) as u8,
            SuccessRule::Agent(a) => 1u8 << a,
        };
        let door = layout
            .door
            .as_ref()
            .map(|d| (layout.cell_index(d.cell) as u8, d.holder));
        let norm = (0..cells)
            .map(|c| layout.to_personal(layout.cell_coords(c)))
            .collect();
        let envs = env_rngs(seed, num_envs)
            .into_iter()
            .map(|rng| GridState {
                pos: start,
                t: 0,
                door_open: door.is_some_and(|(_, h)| start[h] == goal[h]),
                ret: 0.0,
                collisions: 0,
                rng,
            })
            .collect();
        GridBatch {
            perms: permutations(n),
            layout,
            n,
            move_table,
            lava,
            door,
            start,
            goal,
            success_mask,
            norm,
            envs,
        }
    }

    /// The map.
    pub fn layout(&self) -> &GridLayout {
        &self.layout
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Snapshot of env `env`.
    pub fn snapshot(&self, env: usize) -> GridSnapshot {
        let s = &self.envs[env];
        GridSnapshot {
            positions: (0..self.n)
                .map(|a| self.layout.cell_coords(s.pos[a] as usize))
                .collect(),
            door_open: s.door_open,
            t: s.t as usize,
        }
    }

    /// Puts the agents of env `env` on `positions` (same episode and step counter), then
    /// updates the door. For tests and scripted set-ups; the output buffers are refreshed by
    /// the caller.
    pub(crate) fn place_agents(
        &mut self,
        env: usize,
        positions: &[(usize, usize)],
    ) -> Result<(), String> {
        if positions.len() != self.n {
            return Err(format!(
                "expected {} positions, got {}",
                self.n,
                positions.len()
            ));
        }
        let mut occ = 0u128;
        for (a, &p) in positions.iter().enumerate() {
            if p.0 >= self.layout.rows || p.1 >= self.layout.cols {
                return Err(format!("agent = {a}: {p:?} is off the grid"));
            }
            if self.layout.is_wall(p) {
                return Err(format!("agent = {a}: {p:?} is a wall"));
            }
            let bit = 1u128 << self.layout.cell_index(p);
            if occ & bit != 0 {
                return Err(format!("agent = {a}: {p:?} is taken by another agent"));
            }
            occ |= bit;
        }
        let s = &mut self.envs[env];
        for (a, &p) in positions.iter().enumerate() {
            s.pos[a] = self.layout.cell_index(p) as u8;
        }
        if let Some((_, h)) = self.door {
            s.door_open = s.pos[h] == self.goal[h];
        }
        Ok(())
    }

    /// Writes the current state of env `e` into the global/obs/personal buffers.
    #[inline]
    fn write_current(&self, e: usize, out: &mut StepOutput) {
        let n = self.n;
        let gd = 2 * n;
        let pos = &self.envs[e].pos;
        let global = &mut out.global_state[e * gd..(e + 1) * gd];
        for a in 0..n {
            global[2 * a..2 * a + 2].copy_from_slice(&self.norm[pos[a] as usize]);
        }
        let global: &[f32] = &out.global_state[e * gd..(e + 1) * gd];
        let obs = &mut out.obs[e * n * gd..(e + 1) * n * gd];
        for chunk in obs.chunks_exact_mut(gd) {
            chunk.copy_from_slice(global);
        }
        let personal = &mut out.personal[e * n * 2..(e + 1) * n * 2];
        personal.copy_from_slice(global);
    }

    /// Starts a new episode in env `e`.
    #[inline]
    /// Starts a new episode in env `e` (its RNG continues).
    pub(crate) fn reset_env(&mut self, e: usize) {
        let s = &mut self.envs[e];
        s.pos = self.start;
        s.t = 0;
        s.ret = 0.0;
        s.collisions = 0;
        s.door_open = self
            .door
            .is_some_and(|(_, h)| self.start[h] == self.goal[h]);
    }

    /// Writes the current personal state of every agent of every env (`num_envs × n × 2`).
    pub(crate) fn current_personal(&self, out: &mut [f32]) {
        let n = self.n;
        for (e, s) in self.envs.iter().enumerate() {
            for a in 0..n {
                let k = (e * n + a) * 2;
                out[k..k + 2].copy_from_slice(&self.norm[s.pos[a] as usize]);
            }
        }
    }

    /// Rewrites env `e`'s current-state buffers (after [`Self::place_agents`]).
    pub(crate) fn refresh(&self, e: usize, out: &mut StepOutput) {
        self.write_current(e, out);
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
        // One monomorphised loop per agent count: the per-agent loops unroll and every copy
        // has a fixed size.
        match self.n {
            1 => self.step_n::<1>(actions, out),
            2 => self.step_n::<2>(actions, out),
            3 => self.step_n::<3>(actions, out),
            _ => self.step_n::<4>(actions, out),
        }
    }

    fn step_n<const N: usize>(&mut self, actions: &[u8], out: &mut StepOutput) {
        debug_assert_eq!(N, self.n);
        let limit = self.layout.episode_limit as u16;
        let num_perms = self.perms.len() as u64;
        let reset_door_open = self
            .door
            .is_some_and(|(_, h)| self.start[h] == self.goal[h]);
        let GridBatch {
            envs,
            norm,
            move_table,
            perms,
            lava: lava_mask,
            door,
            goal,
            start,
            success_mask,
            ..
        } = self;
        let gd = 2 * N;
        for (e, (s, acts)) in envs.iter_mut().zip(actions.chunks_exact(N)).enumerate() {
            // Lemire's multiply-shift maps 32 random bits onto the permutations; the bias
            // (< 24 / 2^32) is far below anything a test or a learner can see.
            let r = s.rng.next_u64() >> 32;
            let perm = perms[((r * num_perms) >> 32) as usize];
            let mut occ = 0u128;
            for &p in &s.pos[..N] {
                occ |= 1u128 << p;
            }
            let closed = match *door {
                Some((cell, _)) if !s.door_open => 1u128 << cell,
                _ => 0,
            };
            let mut collision = false;
            let mut lava = false;
            for &agent in &perm[..N] {
                let agent = agent as usize;
                let from = s.pos[agent];
                let to = move_table[from as usize * NUM_ACTIONS + acts[agent] as usize];
                let to_bit = 1u128 << to;
                // Branch-free: with random actions these outcomes are unpredictable, and a
                // mispredicted branch costs more than evaluating every case.
                let walled = (to == from) | (closed & to_bit != 0);
                let occupied = occ & to_bit != 0;
                let moves = !walled & !occupied;
                collision |= !walled & occupied;
                let mask = u128::from(moves).wrapping_neg();
                occ ^= ((1u128 << from) | to_bit) & mask;
                s.pos[agent] = if moves { to } else { from };
                lava |= moves & (*lava_mask & to_bit != 0);
            }
            s.t += 1;
            if let Some((_, h)) = *door {
                s.door_open = s.pos[h] == goal[h];
            }
            let mut on_goal = 0u8;
            for (a, (&p, &g)) in s.pos[..N].iter().zip(&goal[..N]).enumerate() {
                on_goal |= u8::from(p == g) << a;
            }
            let success = !lava && on_goal & *success_mask == *success_mask;
            let reward = if lava {
                0.0
            } else if success {
                success_reward(s.t as usize, limit as usize)
            } else if collision {
                COLLISION_PENALTY
            } else {
                0.0
            };
            let terminated = lava || success;
            let truncated = !terminated && s.t >= limit;
            s.ret += reward;
            s.collisions += u32::from(collision);
            out.reward[e] = reward;
            out.terminated[e] = terminated;
            out.truncated[e] = truncated;
            out.success[e] = success;
            out.collision[e] = collision;
            let mut reached = [[0.0f32; 2]; N];
            for (r, &p) in reached.iter_mut().zip(&s.pos[..N]) {
                *r = norm[p as usize];
            }
            out.next_personal[e * gd..(e + 1) * gd].copy_from_slice(reached.as_flattened());
            let mut current = reached;
            if terminated || truncated {
                out.terminal_global_state[e * gd..(e + 1) * gd]
                    .copy_from_slice(reached.as_flattened());
                for chunk in out.terminal_obs[e * N * gd..(e + 1) * N * gd].chunks_exact_mut(gd) {
                    chunk.copy_from_slice(reached.as_flattened());
                }
                out.episode_return[e] = s.ret;
                out.episode_length[e] = u32::from(s.t);
                out.episode_collisions[e] = s.collisions;
                s.pos = *start;
                s.t = 0;
                s.ret = 0.0;
                s.collisions = 0;
                s.door_open = reset_door_open;
                for (c, &p) in current.iter_mut().zip(&s.pos[..N]) {
                    *c = norm[p as usize];
                }
            }
            // Gridworld: the global state, every agent's observation and the personal states
            // are all the same 2N numbers.
            let flat = current.as_flattened();
            out.global_state[e * gd..(e + 1) * gd].copy_from_slice(flat);
            out.personal[e * gd..(e + 1) * gd].copy_from_slice(flat);
            for chunk in out.obs[e * N * gd..(e + 1) * N * gd].chunks_exact_mut(gd) {
                chunk.copy_from_slice(flat);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permutations_are_complete_and_distinct() {
        for (n, count) in [(1, 1), (2, 2), (3, 6), (4, 24)] {
            let p = permutations(n);
            assert_eq!(p.len(), count);
            let mut sorted = p.clone();
            sorted.sort();
            sorted.dedup();
            assert_eq!(sorted.len(), count);
            for perm in &p {
                let mut s = perm[..n].to_vec();
                s.sort();
                assert_eq!(s, (0..n as u8).collect::<Vec<_>>());
            }
        }
    }

    #[test]
    fn step_coords_moves_and_clamps() {
        assert_eq!(step_coords(5, 10, (2, 0), LEFT), (2, 0));
        assert_eq!(step_coords(5, 10, (2, 0), RIGHT), (2, 1));
        assert_eq!(step_coords(5, 10, (2, 0), UP), (3, 0));
        assert_eq!(step_coords(5, 10, (2, 0), DOWN), (1, 0));
        assert_eq!(step_coords(5, 10, (4, 9), UP), (4, 9));
        assert_eq!(step_coords(5, 10, (4, 9), RIGHT), (4, 9));
        assert_eq!(step_coords(5, 10, (0, 0), DOWN), (0, 0));
        assert_eq!(step_coords(5, 10, (3, 3), STAY), (3, 3));
    }

    use crate::env::{StepOutput, VecEnv, make_vec_env};

    /// `envs` envs of `name` with the agents of every env placed on `positions`.
    fn placed(
        name: &str,
        envs: usize,
        seed: u64,
        positions: &[(usize, usize)],
    ) -> (VecEnv, StepOutput) {
        let mut env = make_vec_env(name, envs, seed).unwrap();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        for e in 0..envs {
            env.place_grid_agents(e, positions, &mut out).unwrap();
        }
        (env, out)
    }

    fn positions(env: &VecEnv, e: usize) -> Vec<(usize, usize)> {
        match env.snapshot(e) {
            crate::env::vec::Snapshot::Grid(g) => g.positions,
            _ => unreachable!("not a gridworld"),
        }
    }

    fn door_open(env: &VecEnv, e: usize) -> bool {
        match env.snapshot(e) {
            crate::env::vec::Snapshot::Grid(g) => g.door_open,
            _ => unreachable!("not a gridworld"),
        }
    }

    #[test]
    fn moves_off_the_grid_or_into_walls_are_no_ops_without_collision() {
        // Red on the left border pushes left; green pushes into the wall at (1,7).
        let (mut env, mut out) = placed("door-easy", 1, 0, &[(2, 0), (1, 6)]);
        env.step(&[LEFT, RIGHT], &mut out).unwrap();
        assert_eq!(positions(&env, 0), vec![(2, 0), (1, 6)]);
        assert!(!out.collision[0]);
        assert_eq!(out.reward[0], 0.0);
        // Corners of lava-2 push outwards.
        let (mut env, mut out) = placed("lava-2", 1, 0, &[(0, 0), (9, 9)]);
        env.step(&[DOWN, UP], &mut out).unwrap();
        env.step(&[LEFT, RIGHT], &mut out).unwrap();
        assert_eq!(positions(&env, 0), vec![(0, 0), (9, 9)]);
        assert!(!out.collision[0]);
        // A plain move.
        env.step(&[RIGHT, DOWN], &mut out).unwrap();
        assert_eq!(positions(&env, 0), vec![(0, 1), (8, 9)]);
    }

    #[test]
    fn moving_into_an_occupied_cell_is_blocked_and_costs_minus_one() {
        // Agent 0 pushes into agent 1, which stays: blocked in every move order.
        let (mut env, mut out) = placed("lava-2", 16, 0, &[(0, 0), (0, 1)]);
        env.step(&[RIGHT, STAY].repeat(16), &mut out).unwrap();
        for e in 0..16 {
            assert_eq!(positions(&env, e), vec![(0, 0), (0, 1)]);
            assert!(out.collision[e]);
            assert_eq!(out.reward[e], COLLISION_PENALTY);
            assert!(!out.done(e));
        }
        // A collision step followed by a quiet one: the penalty is per step.
        env.step(&[STAY, STAY].repeat(16), &mut out).unwrap();
        assert!(!out.collision[0]);
        assert_eq!(out.reward[0], 0.0);
    }

    #[test]
    fn agents_cannot_swap_cells() {
        let (mut env, mut out) = placed("lava-2", 32, 5, &[(0, 0), (0, 1)]);
        env.step(&[RIGHT, LEFT].repeat(32), &mut out).unwrap();
        for e in 0..32 {
            assert_eq!(positions(&env, e), vec![(0, 0), (0, 1)], "env {e}");
            assert!(out.collision[e]);
        }
    }

    /// Agent 0 follows agent 1 along row 0: it is blocked iff it moves first.
    fn follow_outcomes(seed: u64) -> Vec<bool> {
        let (mut env, mut out) = placed("lava-2", 256, seed, &[(0, 0), (0, 1)]);
        env.step(&[RIGHT, RIGHT].repeat(256), &mut out).unwrap();
        (0..256)
            .map(|e| {
                let p = positions(&env, e);
                if out.collision[e] {
                    assert_eq!(p, vec![(0, 0), (0, 2)]);
                } else {
                    assert_eq!(p, vec![(0, 1), (0, 2)]);
                }
                out.collision[e]
            })
            .collect()
    }

    #[test]
    fn move_order_is_random_per_step_and_drawn_from_the_seeded_rng() {
        let a = follow_outcomes(1);
        let blocked = a.iter().filter(|&&c| c).count();
        // Each order has probability 1/2: 256 draws land in [90, 166] with overwhelming odds.
        assert!(
            (90..=166).contains(&blocked),
            "blocked in {blocked} of 256 envs"
        );
        assert_eq!(a, follow_outcomes(1), "same seed, same move orders");
        assert_ne!(a, follow_outcomes(2), "another seed, other move orders");
        // Within one env the order is redrawn every step.
        let (mut env, mut out) = placed("lava-2", 1, 3, &[(0, 0), (0, 1)]);
        let mut seen = [false; 2];
        for _ in 0..40 {
            env.place_grid_agents(0, &[(0, 0), (0, 1)], &mut out)
                .unwrap();
            env.step(&[RIGHT, RIGHT], &mut out).unwrap();
            seen[usize::from(out.collision[0])] = true;
        }
        assert_eq!(seen, [true, true]);
    }

    #[test]
    fn entering_lava_ends_the_episode_with_zero_reward() {
        let (mut env, mut out) = placed("lava-2", 1, 0, &[(1, 2), (9, 9)]);
        env.step(&[UP, STAY], &mut out).unwrap();
        assert!(out.terminated[0] && !out.truncated[0] && !out.success[0]);
        assert_eq!(out.reward[0], 0.0);
        assert_eq!(out.episode_length[0], 1);
        // s' is the lava cell; the current state is the new episode's start.
        let layout = env.grid_layout().unwrap().clone();
        assert_eq!(out.next_personal_of(0, 0), &layout.to_personal((2, 2)));
        assert_eq!(out.personal_of(0, 0), &layout.to_personal((0, 0)));
        assert_eq!(positions(&env, 0), vec![(0, 0), (9, 9)]);
    }

    #[test]
    fn lava_entered_in_a_collision_step_still_ends_with_zero_reward() {
        // Agent 0 walks into lava while agent 1 bumps into agent 2.
        let (mut env, mut out) = placed("lava-3", 8, 0, &[(1, 2), (9, 8), (9, 9)]);
        env.step(&[UP, RIGHT, STAY].repeat(8), &mut out).unwrap();
        for e in 0..8 {
            assert!(out.collision[e]);
            assert!(out.terminated[e]);
            assert_eq!(out.reward[e], 0.0);
            assert_eq!(out.episode_return[e], 0.0);
        }
    }

    #[test]
    fn success_overrides_the_collision_penalty() {
        // door-hard: red steps onto its goal (2,9) while green pushes into the same cell.
        // Red first: success with a collision (green blocked). Green first: red is blocked,
        // a plain collision.
        let (mut env, mut out) = placed("door-hard", 128, 9, &[(2, 8), (1, 9)]);
        env.step(&[RIGHT, UP].repeat(128), &mut out).unwrap();
        let mut kinds = [0usize; 2];
        for e in 0..128 {
            assert!(out.collision[e]);
            if out.success[e] {
                assert!(out.terminated[e]);
                assert!((out.reward[e] - success_reward(1, 100)).abs() < 1e-6);
                assert!((out.reward[e] - 9.91).abs() < 1e-6);
            } else {
                assert_eq!(out.reward[e], COLLISION_PENALTY);
                assert_eq!(positions(&env, e), vec![(2, 8), (2, 9)]);
            }
            kinds[usize::from(out.success[e])] += 1;
        }
        assert!(kinds[0] > 20 && kinds[1] > 20, "{kinds:?}");
    }

    #[test]
    fn success_reward_uses_the_step_count_after_the_move() {
        let (mut env, mut out) = placed("lava-2", 1, 0, &[(9, 9), (0, 3)]);
        for t in 1..=3 {
            env.step(&[STAY, LEFT], &mut out).unwrap();
            assert_eq!(out.success[0], t == 3);
        }
        assert!((out.reward[0] - (10.0 - 9.0 * 3.0 / 100.0)).abs() < 1e-6);
        assert!((out.episode_return[0] - out.reward[0]).abs() < 1e-6);
    }

    #[test]
    fn lava_success_needs_every_agent_on_its_goal_at_the_same_step() {
        // Agent 0 already on its goal, agent 1 one step away.
        let (mut env, mut out) = placed("lava-2", 1, 0, &[(9, 9), (0, 1)]);
        env.step(&[STAY, STAY], &mut out).unwrap();
        assert!(!out.success[0] && !out.done(0));
        // Agent 0 leaves while agent 1 arrives: no success.
        env.step(&[LEFT, LEFT], &mut out).unwrap();
        assert!(!out.success[0] && !out.done(0));
        assert_eq!(positions(&env, 0), vec![(9, 8), (0, 0)]);
        // Agent 1 on its goal stays active: it can walk off it and back.
        env.step(&[STAY, RIGHT], &mut out).unwrap();
        env.step(&[STAY, LEFT], &mut out).unwrap();
        assert!(!out.success[0]);
        env.step(&[RIGHT, STAY], &mut out).unwrap();
        assert!(out.success[0] && out.terminated[0]);
        assert!((out.reward[0] - success_reward(5, 100)).abs() < 1e-6);
    }

    #[test]
    fn an_agent_on_its_goal_blocks_others() {
        // lava-4: agent 1's goal (9,0); agent 0 walking down column 0 is blocked by it.
        let (mut env, mut out) = placed("lava-4", 4, 0, &[(8, 0), (9, 0), (0, 9), (5, 9)]);
        env.step(&[UP, STAY, STAY, STAY].repeat(4), &mut out)
            .unwrap();
        for e in 0..4 {
            assert!(out.collision[e]);
            assert_eq!(positions(&env, e)[0], (8, 0));
        }
    }

    #[test]
    fn door_opens_only_while_agent_one_is_on_its_goal_after_the_moves() {
        // door-easy: red at (2,2) facing the door; green one step from its goal (2,9).
        let (mut env, mut out) = placed("door-easy", 8, 0, &[(2, 2), (2, 8)]);
        assert!(!door_open(&env, 0));
        // Green arrives in the same step as red pushes: the door opens only after the moves.
        env.step(&[RIGHT, RIGHT].repeat(8), &mut out).unwrap();
        for e in 0..8 {
            assert_eq!(positions(&env, e), vec![(2, 2), (2, 9)]);
            assert!(
                !out.collision[e],
                "a closed door is a wall, not a collision"
            );
            assert!(door_open(&env, e));
        }
        // Now red enters the door while green leaves its goal; the door closes behind.
        env.step(&[RIGHT, LEFT].repeat(8), &mut out).unwrap();
        for e in 0..8 {
            assert_eq!(positions(&env, e), vec![(2, 3), (2, 8)]);
            assert!(!door_open(&env, e));
        }
        // Red can leave the closed door cell (either way), but not re-enter it.
        env.step(&[RIGHT, STAY].repeat(8), &mut out).unwrap();
        assert_eq!(positions(&env, 0)[0], (2, 4));
        env.step(&[LEFT, STAY].repeat(8), &mut out).unwrap();
        assert_eq!(positions(&env, 0)[0], (2, 4));
        assert!(!out.collision[0]);
    }

    #[test]
    fn door_hard_gap_is_the_only_way_through_the_second_wall() {
        let l = crate::env::door::door_layout("door-hard").unwrap();
        for i in 1..5 {
            assert_eq!(l.moved((i, 6), RIGHT), (i, 6), "row {i} is walled");
        }
        assert_eq!(l.moved((0, 6), RIGHT), (0, 7));
        assert_eq!(l.moved((0, 7), RIGHT), (0, 8));
        assert_eq!(l.moved((0, 7), UP), (0, 7), "(1,7) is wall");
        // Green holding the door on the gap blocks red: it has to step aside.
        let (mut env, mut out) = placed("door-hard", 4, 0, &[(0, 6), (0, 7)]);
        assert!(door_open(&env, 0));
        env.step(&[RIGHT, STAY].repeat(4), &mut out).unwrap();
        assert!(out.collision[0]);
        assert_eq!(positions(&env, 0), vec![(0, 6), (0, 7)]);
        env.step(&[STAY, RIGHT].repeat(4), &mut out).unwrap();
        assert!(!door_open(&env, 0));
        env.step(&[RIGHT, STAY].repeat(4), &mut out).unwrap();
        assert_eq!(positions(&env, 0), vec![(0, 7), (0, 8)]);
    }

    #[test]
    fn door_success_needs_only_agent_zero() {
        let (mut env, mut out) = placed("door-easy", 1, 0, &[(2, 5), (0, 0)]);
        env.step(&[RIGHT, STAY], &mut out).unwrap();
        assert!(out.success[0] && out.terminated[0]);
        // In the personalized MDP of red the door is always open.
        let (mut env, mut out) = placed("door-easy:agent0", 1, 0, &[(2, 2)]);
        env.step(&[RIGHT], &mut out).unwrap();
        assert_eq!(positions(&env, 0), vec![(2, 3)]);
        // Green's personalized MDP ends on green's goal.
        let (mut env, mut out) = placed("door-easy:agent1", 1, 0, &[(2, 8)]);
        env.step(&[RIGHT], &mut out).unwrap();
        assert!(out.success[0] && out.terminated[0]);
        assert!((out.reward[0] - 9.91).abs() < 1e-6);
    }

    #[test]
    fn episodes_are_truncated_at_step_100() {
        let mut env = make_vec_env("lava-4", 3, 0).unwrap();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        for t in 1..=100 {
            env.step(&[STAY; 12], &mut out).unwrap();
            for e in 0..3 {
                assert_eq!(out.truncated[e], t == 100, "t = {t}");
                assert!(!out.terminated[e]);
            }
        }
        assert_eq!(out.episode_length[0], 100);
        assert_eq!(out.episode_return[0], 0.0);
        // Auto-reset: the next step is step 1 of a new episode.
        env.step(&[STAY; 12], &mut out).unwrap();
        assert!(!out.done(0));
        match env.snapshot(0) {
            crate::env::vec::Snapshot::Grid(g) => assert_eq!(g.t, 1),
            _ => unreachable!("not a gridworld"),
        }
    }

    #[test]
    fn observations_are_normalised_positions() {
        let mut env = make_vec_env("door-hard", 2, 0).unwrap();
        let mut out = env.new_output();
        env.reset(&mut out).unwrap();
        // Red (2,0), green (2,5) on a 5×10 grid.
        let expected = [0.5, 0.0, 0.5, 5.0 / 9.0];
        for e in 0..2 {
            assert_eq!(&out.global_state[4 * e..4 * e + 4], &expected);
            assert_eq!(out.obs_of(e, 0), &expected);
            assert_eq!(out.obs_of(e, 1), &expected);
            assert_eq!(out.personal_of(e, 0), &expected[..2]);
            assert_eq!(out.personal_of(e, 1), &expected[2..]);
        }
        let mut current = vec![0.0; 8];
        env.current_personal(&mut current).unwrap();
        assert_eq!(current, out.personal);
        let layout = env.grid_layout().unwrap();
        for c in 0..50 {
            let xy = layout.cell_coords(c);
            assert_eq!(layout.from_personal(&layout.to_personal(xy)).unwrap(), xy);
        }
        assert!(layout.from_personal(&[0.3, 0.0]).is_err());
        assert!(layout.from_personal(&[1.25, 0.0]).is_err());
        assert!(layout.from_personal(&[0.5]).is_err());
    }

    #[test]
    fn random_play_keeps_every_invariant() {
        use rand::{Rng, SeedableRng};
        // 20 000 env steps per scenario with random actions: agents stay on distinct free cells,
        // move at most one cell, enter the door only while it is open, and only the step that
        // enters lava ends in it.
        for name in [
            "lava-2",
            "lava-3",
            "lava-4",
            "door-easy",
            "door-hard",
            "door-hard:agent0",
        ] {
            let mut env = make_vec_env(name, 20, 17).unwrap();
            let layout = env.grid_layout().unwrap().clone();
            let n = layout.num_agents();
            let mut out = env.new_output();
            env.reset(&mut out).unwrap();
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
            let mut actions = vec![0u8; 20 * n];
            for _ in 0..1000 {
                let before: Vec<GridSnapshot> = (0..20)
                    .map(|e| match env.snapshot(e) {
                        crate::env::vec::Snapshot::Grid(g) => g,
                        _ => unreachable!("not a gridworld"),
                    })
                    .collect();
                for a in &mut actions {
                    *a = rng.random_range(0..5);
                }
                env.step(&actions, &mut out).unwrap();
                for (e, b) in before.iter().enumerate() {
                    let after: Vec<(usize, usize)> = (0..n)
                        .map(|a| layout.from_personal(out.next_personal_of(e, a)).unwrap())
                        .collect();
                    let mut seen = after.clone();
                    seen.sort();
                    seen.dedup();
                    assert_eq!(seen.len(), n, "{name}: agents share a cell: {after:?}");
                    let mut entered_lava = false;
                    for (a, (&p, &q)) in b.positions.iter().zip(&after).enumerate() {
                        assert!(!layout.is_wall(q), "{name}: agent {a} on a wall");
                        assert!(p.0.abs_diff(q.0) + p.1.abs_diff(q.1) <= 1);
                        let expected = layout.moved(p, actions[e * n + a]);
                        assert!(
                            q == p || q == expected,
                            "{name}: agent {a} moved off its action"
                        );
                        if let Some(d) = &layout.door
                            && q == d.cell
                            && p != d.cell
                        {
                            assert!(b.door_open, "{name}: entered the closed door");
                        }
                        entered_lava |= layout.is_lava(q);
                    }
                    assert_eq!(entered_lava, out.terminated[e] && !out.success[e], "{name}");
                    if entered_lava {
                        assert_eq!(out.reward[e], 0.0);
                    }
                }
            }
        }
    }

    #[test]
    fn success_reward_matches_oracle_values() {
        assert!((success_reward(18, 100) - 8.38).abs() < 1e-6);
        assert!((success_reward(12, 100) - 8.92).abs() < 1e-6);
        assert!((success_reward(15, 100) - 8.65).abs() < 1e-6);
    }
}
