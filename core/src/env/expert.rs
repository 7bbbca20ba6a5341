//! The exact shortest-path (BFS) expert of every gridworld personalized task, expert rollouts
//! (personalized demonstrations) and the evaluation of personalized experts run together in
//! the joint scenario without coordination.
//!
//! The expert of agent `i` knows only its personalized MDP: the map, lava as impassable (entering
//! it ends the episode), the door cell open, no other agents. Distances to the goal come from
//! one BFS per agent; in a cell the expert picks uniformly at random among the actions that
//! decrease the distance by one, so every shortest path has positive probability.

use super::grid::{GridLayout, STAY};
use super::registry::{Scenario, resolve};
use super::spec::{EnvError, NUM_ACTIONS};
use super::vec::VecEnv;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::VecDeque;

/// Distance of a cell from which the goal cannot be reached.
pub const UNREACHABLE: u16 = u16::MAX;

/// BFS experts for every agent of one gridworld layout.
#[derive(Debug, Clone)]
pub struct GridExpert {
    layout: GridLayout,
    /// `dist[agent][cell]`: shortest number of moves from `cell` to the agent's goal.
    dist: Vec<Vec<u16>>,
    /// `cell * NUM_ACTIONS + action → cell` in the personalized MDP (door open, walls applied).
    moves: Vec<u16>,
}

impl GridExpert {
    /// Builds the experts of every agent of `layout` (joint or personalized).
    pub fn new(layout: &GridLayout) -> Self {
        let cells = layout.rows * layout.cols;
        let mut moves = vec![0u16; cells * NUM_ACTIONS];
        for c in 0..cells {
            for a in 0..NUM_ACTIONS as u8 {
                let to = layout.moved(layout.cell_coords(c), a);
                moves[c * NUM_ACTIONS + a as usize] = layout.cell_index(to) as u16;
            }
        }
        let passable = |c: usize| {
            let xy = layout.cell_coords(c);
            !layout.is_wall(xy) && !layout.is_lava(xy)
        };
        let dist = layout
            .goals
            .iter()
            .map(|&goal| {
                // Moves are symmetric (a move and its reverse are both blocked or both open), so
                // a BFS from the goal gives every cell's distance to it.
                let mut d = vec![UNREACHABLE; cells];
                let g = layout.cell_index(goal);
                d[g] = 0;
                let mut queue = VecDeque::from([g]);
                while let Some(c) = queue.pop_front() {
                    for a in 0..NUM_ACTIONS {
                        let to = moves[c * NUM_ACTIONS + a] as usize;
                        if passable(to) && d[to] == UNREACHABLE {
                            d[to] = d[c] + 1;
                            queue.push_back(to);
                        }
                    }
                }
                d
            })
            .collect();
        GridExpert {
            layout: layout.clone(),
            dist,
            moves,
        }
    }

    /// The experts of a gridworld scenario by name.
    pub fn for_scenario(name: &str) -> Result<Self, EnvError> {
        match resolve(name)? {
            Scenario::Grid { layout, .. } => Ok(GridExpert::new(&layout)),
            Scenario::CoopNav { .. } | Scenario::Smax { .. } => Err(EnvError::NotGrid {
                scenario: name.to_string(),
                what: "a BFS expert",
            }),
        }
    }

    /// The map the experts plan on.
    pub fn layout(&self) -> &GridLayout {
        &self.layout
    }

    /// Number of agents.
    pub fn num_agents(&self) -> usize {
        self.dist.len()
    }

    /// Shortest number of moves from `cell` to `agent`'s goal ([`UNREACHABLE`] if none).
    pub fn distance(&self, agent: usize, cell: (usize, usize)) -> u16 {
        self.dist[agent][self.layout.cell_index(cell)]
    }

    /// An action of `agent` in `cell` on a shortest path to its goal, chosen uniformly among
    /// the optimal ones with `rng`; `STAY` on the goal or where the goal is unreachable.
    pub fn action(&self, agent: usize, cell: (usize, usize), rng: &mut impl Rng) -> u8 {
        let d = &self.dist[agent];
        let c = self.layout.cell_index(cell);
        if d[c] == 0 || d[c] == UNREACHABLE {
            return STAY;
        }
        let mut best = [0u8; NUM_ACTIONS];
        let mut count = 0;
        for a in 0..NUM_ACTIONS {
            let to = self.moves[c * NUM_ACTIONS + a] as usize;
            if d[to] != UNREACHABLE && d[to] + 1 == d[c] {
                best[count] = a as u8;
                count += 1;
            }
        }
        best[rng.random_range(0..count)]
    }

    /// Expert actions for a whole batch from its current personal states (`num_envs ×
    /// num_agents × 2`, as in `StepOutput::personal`), env-major into `actions`.
    pub fn actions_from_personal(
        &self,
        personal: &[f32],
        rng: &mut impl Rng,
        actions: &mut [u8],
    ) -> Result<(), EnvError> {
        if personal.len() != actions.len() * 2 {
            return Err(EnvError::OutputSize {
                buffer: "actions",
                expected: personal.len() / 2,
                got: actions.len(),
            });
        }
        let n = self.num_agents();
        for (k, (p, a)) in personal.chunks_exact(2).zip(actions.iter_mut()).enumerate() {
            let cell = self.layout.from_personal(p)?;
            *a = self.action(k % n, cell, rng);
        }
        Ok(())
    }
}

/// Expert demonstrations of one personalized MDP: per step `(s_i, a_i, s_i')` rows with
/// episode boundaries and returns.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpertRollout {
    /// The personalized scenario, e.g. `lava-4:agent2`.
    pub scenario: String,
    /// The agent of the joint scenario.
    pub agent: usize,
    /// Length of a personal state.
    pub personal_dim: usize,
    /// `s_i` of every row, `rows × personal_dim`.
    pub states: Vec<f32>,
    /// `a_i` of every row.
    pub actions: Vec<u8>,
    /// `s_i'` of every row, `rows × personal_dim`.
    pub next_states: Vec<f32>,
    /// Row offsets of the episodes: episode `k` is rows `episode_starts[k]..episode_starts[k+1]`
    /// (`episodes + 1` entries).
    pub episode_starts: Vec<usize>,
    /// Return of each episode.
    pub returns: Vec<f32>,
    /// Whether each episode reached the goal.
    pub successes: Vec<bool>,
}

impl ExpertRollout {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Number of episodes.
    pub fn episodes(&self) -> usize {
        self.returns.len()
    }
}

/// Rolls out `episodes` episodes of the BFS expert in the personalized gridworld MDP `name`
/// (`<scenario>:agent<i>`), seeded with `seed` (env and tie-breaking RNGs are derived from it).
pub fn rollout_expert(name: &str, episodes: usize, seed: u64) -> Result<ExpertRollout, EnvError> {
    let spec = super::registry::scenario_spec(name)?;
    let Some(agent) = spec.personal_agent else {
        return Err(EnvError::NotPersonalized {
            scenario: name.to_string(),
            what: "an expert rollout",
        });
    };
    let expert = GridExpert::for_scenario(name)?;
    let mut env = super::registry::make_vec_env(name, 1, seed)?;
    // A different stream from the env's: the expert's tie-breaking must not be correlated with
    // anything the env draws.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15);
    let mut out = env.new_output();
    env.reset(&mut out)?;
    let pd = spec.personal_dim;
    let mut r = ExpertRollout {
        scenario: name.to_string(),
        agent,
        personal_dim: pd,
        states: Vec::new(),
        actions: Vec::new(),
        next_states: Vec::new(),
        episode_starts: vec![0],
        returns: Vec::with_capacity(episodes),
        successes: Vec::with_capacity(episodes),
    };
    let mut action = [0u8; 1];
    while r.returns.len() < episodes {
        expert.actions_from_personal(&out.personal, &mut rng, &mut action)?;
        r.states.extend_from_slice(&out.personal[..pd]);
        env.step(&action, &mut out)?;
        r.actions.push(action[0]);
        r.next_states.extend_from_slice(&out.next_personal[..pd]);
        if out.done(0) {
            r.returns.push(out.episode_return[0]);
            r.successes.push(out.success[0]);
            r.episode_starts.push(r.actions.len());
        }
    }
    Ok(r)
}

/// How personalized experts fare when run together in a joint scenario without coordination.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IndependentExpertReport {
    /// The joint scenario.
    pub scenario: String,
    /// Episodes run.
    pub episodes: usize,
    /// Seed of the run.
    pub seed: u64,
    /// Fraction of episodes with at least one collision.
    pub collision_rate: f64,
    /// Fraction of episodes that did not succeed (lava or time limit).
    pub failure_rate: f64,
    /// Fraction of episodes that ended in lava.
    pub lava_rate: f64,
    /// Fraction of episodes that hit the time limit.
    pub timeout_rate: f64,
    /// Fraction of episodes that succeeded.
    pub success_rate: f64,
    /// Mean team return.
    pub mean_return: f64,
    /// Mean number of steps with a collision per episode.
    pub mean_collision_steps: f64,
}

/// Runs every agent's personalized BFS expert together in the joint gridworld `name` for
/// `episodes` episodes (64 envs in a batch), each agent acting on its own position only.
pub fn evaluate_independent_experts(
    name: &str,
    episodes: usize,
    seed: u64,
) -> Result<IndependentExpertReport, EnvError> {
    let spec = super::registry::scenario_spec(name)?;
    if spec.is_personalized() {
        return Err(EnvError::NotJoint {
            scenario: name.to_string(),
            what: "the independent-experts evaluation",
        });
    }
    let expert = GridExpert::for_scenario(name)?;
    let num_envs = episodes.clamp(1, 64);
    let mut env: VecEnv = super::registry::make_vec_env(name, num_envs, seed)?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15);
    let mut out = env.new_output();
    env.reset(&mut out)?;
    let mut actions = vec![0u8; num_envs * spec.num_agents];
    let mut quota = super::vec::episode_quotas(episodes, num_envs);
    let (mut done, mut collided, mut lava, mut timeout, mut success) = (0usize, 0, 0, 0, 0);
    let (mut ret_sum, mut coll_sum) = (0.0f64, 0.0f64);
    while done < episodes {
        expert.actions_from_personal(&out.personal, &mut rng, &mut actions)?;
        env.step(&actions, &mut out)?;
        for (e, left) in quota.iter_mut().enumerate() {
            if !out.done(e) || *left == 0 {
                continue;
            }
            *left -= 1;
            done += 1;
            collided += usize::from(out.episode_collisions[e] > 0);
            success += usize::from(out.success[e]);
            timeout += usize::from(out.truncated[e]);
            lava += usize::from(out.terminated[e] && !out.success[e]);
            ret_sum += f64::from(out.episode_return[e]);
            coll_sum += f64::from(out.episode_collisions[e]);
        }
    }
    let frac = |k: usize| k as f64 / episodes as f64;
    Ok(IndependentExpertReport {
        scenario: name.to_string(),
        episodes,
        seed,
        collision_rate: frac(collided),
        failure_rate: frac(episodes - success),
        lava_rate: frac(lava),
        timeout_rate: frac(timeout),
        success_rate: frac(success),
        mean_return: ret_sum / episodes as f64,
        mean_collision_steps: coll_sum / episodes as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::registry::{grid_layout, scenario_names};

    /// Shortest path length by brute force (BFS over (cell) with a plain queue on the layout's
    /// own `moved`), independent of the expert's tables.
    fn reference_distance(layout: &GridLayout, from: (usize, usize), to: (usize, usize)) -> usize {
        let mut seen = vec![false; layout.rows * layout.cols];
        let mut frontier = vec![from];
        seen[layout.cell_index(from)] = true;
        let mut steps = 0;
        while !frontier.is_empty() {
            if frontier.contains(&to) {
                return steps;
            }
            let mut next = Vec::new();
            for c in frontier {
                for a in 0..4 {
                    let n = layout.moved(c, a);
                    if !layout.is_lava(n) && !seen[layout.cell_index(n)] {
                        seen[layout.cell_index(n)] = true;
                        next.push(n);
                    }
                }
            }
            frontier = next;
            steps += 1;
        }
        usize::MAX
    }

    #[test]
    fn bfs_expert_solves_every_personalized_gridworld_task_optimally() {
        let personalized: Vec<String> = scenario_names()
            .into_iter()
            .filter(|n| n.contains(':') && !n.starts_with("coopnav"))
            .collect();
        assert_eq!(personalized.len(), 2 + 3 + 4 + 2 + 2);
        for name in personalized {
            let layout = grid_layout(&name).unwrap();
            let optimal = reference_distance(&layout, layout.starts[0], layout.goals[0]);
            let r = rollout_expert(&name, 20, 7).unwrap();
            assert_eq!(r.episodes(), 20);
            for k in 0..20 {
                let len = r.episode_starts[k + 1] - r.episode_starts[k];
                assert_eq!(len, optimal, "{name} episode {k}");
                assert!(r.successes[k]);
                let expected = super::super::grid::success_reward(optimal, 100);
                assert!((r.returns[k] - expected).abs() < 1e-5, "{name}");
            }
            assert_eq!(r.states.len(), r.len() * 2);
            assert_eq!(r.next_states.len(), r.len() * 2);
        }
    }

    #[test]
    fn rollout_rows_chain_and_start_at_the_start() {
        let r = rollout_expert("door-hard:agent0", 3, 1).unwrap();
        let layout = grid_layout("door-hard:agent0").unwrap();
        let start = layout.to_personal(layout.starts[0]);
        for k in 0..3 {
            let (a, b) = (r.episode_starts[k], r.episode_starts[k + 1]);
            assert_eq!(&r.states[2 * a..2 * a + 2], &start);
            for row in a + 1..b {
                assert_eq!(
                    &r.states[2 * row..2 * row + 2],
                    &r.next_states[2 * row - 2..2 * row]
                );
            }
            let last = layout
                .from_personal(&r.next_states[2 * b - 2..2 * b])
                .unwrap();
            assert_eq!(last, layout.goals[0]);
        }
    }

    #[test]
    fn ties_are_broken_at_random_and_reproducibly() {
        // lava-4:agent0 goes from (0,0) to (9,9) around the pond: many equally short paths.
        let a = rollout_expert("lava-4:agent0", 30, 3).unwrap();
        let b = rollout_expert("lava-4:agent0", 30, 3).unwrap();
        assert_eq!(a, b);
        let paths: std::collections::HashSet<&[u8]> = (0..30)
            .map(|k| &a.actions[a.episode_starts[k]..a.episode_starts[k + 1]])
            .collect();
        assert!(paths.len() > 5, "only {} distinct paths", paths.len());
        let c = rollout_expert("lava-4:agent0", 30, 4).unwrap();
        assert_ne!(a.actions, c.actions);
    }

    #[test]
    fn expert_uses_every_optimal_first_move_with_similar_frequency() {
        let expert = GridExpert::for_scenario("door-hard:agent1").unwrap();
        // From (2,5) to the gap (0,7): right and down both start a shortest path.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let mut counts = [0usize; 5];
        for _ in 0..2000 {
            counts[expert.action(0, (2, 5), &mut rng) as usize] += 1;
        }
        assert_eq!(counts[0] + counts[2] + counts[4], 0);
        assert!(counts[1] > 850 && counts[3] > 850, "{counts:?}");
    }

    #[test]
    fn expert_rollout_needs_a_personalized_gridworld() {
        assert!(matches!(
            rollout_expert("lava-4", 1, 0),
            Err(EnvError::NotPersonalized { .. })
        ));
        assert!(matches!(
            rollout_expert("coopnav-wall:agent0", 1, 0),
            Err(EnvError::NotGrid { .. })
        ));
        assert!(matches!(
            evaluate_independent_experts("lava-4:agent1", 1, 0),
            Err(EnvError::NotJoint { .. })
        ));
    }

    #[test]
    fn independent_experts_collide_or_fail_in_lava_4() {
        let r = evaluate_independent_experts("lava-4", 200, 0).unwrap();
        assert_eq!(r.episodes, 200);
        assert!(r.collision_rate > 0.0, "{r:?}");
        assert!(r.failure_rate > 0.0 || r.collision_rate > 0.0, "{r:?}");
        let sum = r.success_rate + r.lava_rate + r.timeout_rate;
        assert!((sum - 1.0).abs() < 1e-9, "{r:?}");
        // A collision-free lava-4 episode of independent experts reaches the oracle return, so
        // the mean must lie below it.
        assert!(r.mean_return < 8.38, "{r:?}");
    }
}
