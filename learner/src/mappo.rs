//! MAPPO (DESIGN §3): every agent has its own policy on its observation and its own critic
//! centralised on the global state; each iteration runs GAE on the reward PPO optimises (the
//! environment's or the discriminator-shaped one) and a PPO update per agent.

use crate::ppo::FORWARD_CHUNK_ROWS;
use crate::ppo::gae::{CriticValues, GaeInput, GaeParams, RolloutShape, gae, next_values};
use crate::ppo::update::{AgentNets, AgentRollout, UpdateStats, UpdateWorkspace, ppo_update};
use pegmarl_core::config::{PpoConfig, TimeLimit};
use pegmarl_core::env::ScenarioSpec;
use pegmarl_core::parallel::{for_each_mut, threads_for};
use pegmarl_core::policy::write_weights;
use pegmarl_core::rollout::Rollout;
use pegmarl_nn::{MlpSpec, MlpWorkspace};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// The reward PPO trains on, for every rollout of the iteration: `N · T · E` values per rollout,
/// agent-major (agent `a`'s rows at `a · T·E ..`), rows time-major like the rollout.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainRewards {
    /// One vector per rollout.
    pub per_rollout: Vec<Vec<f32>>,
}

impl TrainRewards {
    /// The team reward of each rollout, for every agent (mode `mappo`).
    pub fn team(rollouts: &[&Rollout]) -> Self {
        TrainRewards {
            per_rollout: rollouts
                .iter()
                .map(|r| {
                    let mut v = Vec::with_capacity(r.num_agents * r.rows());
                    for _ in 0..r.num_agents {
                        v.extend_from_slice(&r.rewards);
                    }
                    v
                })
                .collect(),
        }
    }

    /// Mean over every value.
    pub fn mean(&self) -> f64 {
        let (sum, count) = self
            .per_rollout
            .iter()
            .flatten()
            .fold((0.0f64, 0usize), |(s, c), &v| (s + f64::from(v), c + 1));
        if count == 0 {
            f64::NAN
        } else {
            sum / count as f64
        }
    }
}

/// Per-agent statistics of one iteration, and their mean over agents.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MappoStats {
    /// One entry per agent.
    pub per_agent: Vec<UpdateStats>,
}

impl MappoStats {
    /// Mean of each statistic over agents.
    pub fn mean(&self) -> UpdateStats {
        let mut m = UpdateStats::default();
        for s in &self.per_agent {
            m.add(s);
        }
        m.divided(self.per_agent.len().max(1) as f32)
    }
}

/// Appends `agent`'s rows of `rollout` (its observations, actions and log-probs, the global
/// states, and the advantages and returns computed for them) to `b`.
fn append_agent_rows(
    b: &mut AgentBatch,
    rollout: &Rollout,
    agent: usize,
    advantages: &[f32],
    returns: &[f32],
) {
    let (n, o, a) = (rollout.num_agents, rollout.obs_dim, rollout.num_actions);
    for i in 0..rollout.rows() {
        let k = i * n + agent;
        b.obs.extend_from_slice(&rollout.obs[k * o..(k + 1) * o]);
        b.avail
            .extend_from_slice(&rollout.avail_actions[k * a..(k + 1) * a]);
        b.actions.push(rollout.actions[k]);
        b.log_probs.push(rollout.log_probs[k]);
    }
    b.global.extend_from_slice(&rollout.global_state);
    b.advantages.extend_from_slice(advantages);
    b.returns.extend_from_slice(returns);
}

/// One agent's rows gathered from every rollout of an iteration.
#[derive(Debug, Default)]
struct AgentBatch {
    obs: Vec<f32>,
    global: Vec<f32>,
    avail: Vec<u8>,
    actions: Vec<u8>,
    log_probs: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

impl AgentBatch {
    /// Empties every buffer, keeping its capacity.
    fn clear(&mut self) {
        self.obs.clear();
        self.global.clear();
        self.avail.clear();
        self.actions.clear();
        self.log_probs.clear();
        self.advantages.clear();
        self.returns.clear();
    }
}

/// All agents' networks and the buffers an iteration reuses.
#[derive(Debug)]
pub struct Mappo {
    agents: Vec<AgentNets>,
    config: PpoConfig,
    obs_dim: usize,
    global_dim: usize,
    /// One set of buffers per agent, so that the agents' updates can run side by side.
    work: Vec<AgentWork>,
}

/// The buffers of one agent's update: its gathered rows, the critic's values and GAE.
#[derive(Debug)]
struct AgentWork {
    ws: UpdateWorkspace,
    critic_ws: MlpWorkspace,
    batch: AgentBatch,
    values: Vec<f32>,
    next_values: Vec<f32>,
    terminal_values: Vec<f32>,
    bootstrap_values: Vec<f32>,
    done: Vec<bool>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

impl Mappo {
    /// Fresh networks for every agent of `spec`.
    pub fn new(spec: &ScenarioSpec, config: &PpoConfig, rng: &mut impl Rng) -> Self {
        let agents = (0..spec.num_agents)
            .map(|_| {
                AgentNets::new(
                    spec.obs_dim,
                    spec.global_state_dim,
                    spec.num_actions,
                    config,
                    rng,
                )
            })
            .collect();
        Mappo {
            agents,
            config: config.clone(),
            obs_dim: spec.obs_dim,
            global_dim: spec.global_state_dim,
            work: (0..spec.num_agents).map(|_| AgentWork::new()).collect(),
        }
    }

    /// The agents' networks and optimiser states.
    pub fn agents(&self) -> &[AgentNets] {
        &self.agents
    }

    /// Mutable access (restoring a checkpoint).
    pub fn agents_mut(&mut self) -> &mut [AgentNets] {
        &mut self.agents
    }

    /// Shape of every agent's policy network (what actors build from broadcast weights).
    pub fn policy_spec(&self) -> MlpSpec {
        self.agents[0].policy.spec().clone()
    }

    /// Writes the broadcast vector of every agent's policy weights into `out`.
    pub fn write_policy_weights(&self, out: &mut Vec<f32>) {
        write_weights(self.agents.iter().map(|a| &a.policy), out);
    }

    /// One MAPPO iteration over `rollouts` with the rewards in `rewards`: GAE and a PPO update
    /// per agent, the agents side by side on up to `ppo.threads` threads. Each agent shuffles
    /// its minibatches with a generator seeded from `rng` (one draw per agent, in agent order),
    /// so the result does not depend on the number of threads.
    pub fn update(
        &mut self,
        rollouts: &[&Rollout],
        rewards: &TrainRewards,
        rng: &mut impl Rng,
    ) -> MappoStats {
        assert_eq!(
            rollouts.len(),
            rewards.per_rollout.len(),
            "one reward vector per rollout"
        );
        let shapes = Shapes {
            obs_dim: self.obs_dim,
            global_dim: self.global_dim,
            params: GaeParams {
                gamma: self.config.gamma as f32,
                lambda: self.config.gae_lambda as f32,
            },
            time_limit: self.config.time_limit,
        };
        let config = &self.config;
        let mut jobs: Vec<AgentJob<'_>> = self
            .agents
            .iter_mut()
            .zip(&mut self.work)
            .map(|(nets, work)| AgentJob {
                nets,
                work,
                seed: rng.random(),
                stats: UpdateStats::default(),
            })
            .collect();
        let threads = threads_for(config.threads, jobs.len());
        for_each_mut(&mut jobs, threads, |agent, job| {
            job.work.gather(job.nets, agent, rollouts, rewards, shapes);
            let b = &job.work.batch;
            let rollout = AgentRollout {
                obs: &b.obs,
                global_states: &b.global,
                avail_actions: &b.avail,
                actions: &b.actions,
                old_log_probs: &b.log_probs,
                advantages: &b.advantages,
                returns: &b.returns,
            };
            let mut agent_rng = Xoshiro256PlusPlus::seed_from_u64(job.seed);
            job.stats = ppo_update(job.nets, rollout, config, &mut agent_rng, &mut job.work.ws);
        });
        MappoStats {
            per_agent: jobs.into_iter().map(|j| j.stats).collect(),
        }
    }
}

/// One agent's update in flight: its networks, its buffers and its generator's seed.
struct AgentJob<'a> {
    nets: &'a mut AgentNets,
    work: &'a mut AgentWork,
    seed: u64,
    stats: UpdateStats,
}

/// What gathering an agent's rows needs to know of the run.
#[derive(Debug, Clone, Copy)]
struct Shapes {
    obs_dim: usize,
    global_dim: usize,
    params: GaeParams,
    time_limit: TimeLimit,
}

impl AgentWork {
    fn new() -> Self {
        AgentWork {
            ws: UpdateWorkspace::default(),
            critic_ws: MlpWorkspace::new(),
            batch: AgentBatch::default(),
            values: Vec::new(),
            next_values: Vec::new(),
            terminal_values: Vec::new(),
            bootstrap_values: Vec::new(),
            done: Vec::new(),
            advantages: Vec::new(),
            returns: Vec::new(),
        }
    }

    /// The critic's values of every state `rollout` visited, of the states where episodes
    /// ended and of the states after the last step, into `self.values`, `self.terminal_values`
    /// and `self.bootstrap_values`.
    fn critic_values(&mut self, nets: &AgentNets, rollout: &Rollout) {
        let critic = &nets.critic;
        let rows = rollout.rows();
        for (states, count, out) in [
            (&rollout.global_state, rows, &mut self.values),
            (
                &rollout.terminal_global_state,
                rows,
                &mut self.terminal_values,
            ),
            (
                &rollout.bootstrap_global_state,
                rollout.num_envs,
                &mut self.bootstrap_values,
            ),
        ] {
            out.clear();
            critic.forward_chunked(states, count, FORWARD_CHUNK_ROWS, &mut self.critic_ws, out);
        }
    }

    /// Fills `self.batch` with `agent`'s rows of every rollout, with GAE advantages.
    fn gather(
        &mut self,
        nets: &AgentNets,
        agent: usize,
        rollouts: &[&Rollout],
        rewards: &TrainRewards,
        shapes: Shapes,
    ) {
        let (o, g) = (shapes.obs_dim, shapes.global_dim);
        self.batch.clear();
        for (r, rollout) in rollouts.iter().enumerate() {
            let (rows, e_count) = (rollout.rows(), rollout.num_envs);
            assert!(
                rollout.obs_dim == o && rollout.global_dim == g,
                "rollout of another scenario"
            );
            let agent_rewards = &rewards.per_rollout[r][agent * rows..(agent + 1) * rows];
            let shape = RolloutShape {
                steps: rollout.steps,
                num_envs: e_count,
            };

            self.critic_values(nets, rollout);
            self.done.clear();
            self.done.extend((0..rows).map(|i| rollout.done(i)));
            next_values(
                shape,
                CriticValues {
                    values: &self.values,
                    terminal_values: &self.terminal_values,
                    bootstrap: &self.bootstrap_values,
                },
                &self.done,
                &mut self.next_values,
            );
            self.advantages.resize(rows, 0.0);
            self.returns.resize(rows, 0.0);
            // With `time_limit = terminal` every episode end stops the bootstrap.
            let terminated = match shapes.time_limit {
                TimeLimit::Bootstrap => &rollout.terminated[..],
                TimeLimit::Terminal => &self.done[..],
            };
            gae(
                shape,
                shapes.params,
                GaeInput {
                    rewards: agent_rewards,
                    values: &self.values,
                    next_values: &self.next_values,
                    terminated,
                    done: &self.done,
                },
                &mut self.advantages,
                &mut self.returns,
            );
            append_agent_rows(
                &mut self.batch,
                rollout,
                agent,
                &self.advantages,
                &self.returns,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_core::env::scenario_spec;
    use pegmarl_core::policy::{ActionSelection, PolicySet};
    use pegmarl_core::rollout::RolloutWorker;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// Trains `scenario` with the team reward for `iterations` and returns the mean return of
    /// the last iteration's episodes.
    fn train(scenario: &str, config: &PpoConfig, iterations: usize, seed: u64) -> f64 {
        let spec = scenario_spec(scenario).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut mappo = Mappo::new(&spec, config, &mut rng);
        let num_envs = 16;
        let steps = config.buffer_steps as usize / num_envs;
        let mut worker = RolloutWorker::new(scenario, num_envs, seed).unwrap();
        let mut rollout = Rollout::new(&spec, num_envs, steps);
        let mut weights = Vec::new();
        mappo.write_policy_weights(&mut weights);
        let mut policies =
            PolicySet::from_weights(&mappo.policy_spec(), spec.num_agents, &weights).unwrap();
        let mut last = f64::NAN;
        for _ in 0..iterations {
            worker
                .collect(&mut policies, ActionSelection::Sample, &mut rollout)
                .unwrap();
            last = rollout.episodes.mean_return();
            let rewards = TrainRewards::team(&[&rollout]);
            let stats = mappo.update(&[&rollout], &rewards, &mut rng).mean();
            assert!(
                stats.policy_loss.is_finite() && stats.value_loss.is_finite(),
                "{stats:?}"
            );
            mappo.write_policy_weights(&mut weights);
            policies.set_weights(&weights).unwrap();
        }
        last
    }

    /// The red agent alone in door-easy walks 6 cells right through the open door: MAPPO with the
    /// team reward must learn it (oracle 10 − 9·6/100 = 9.46) from a near-uniform start.
    #[test]
    fn learns_a_personalized_door_task() {
        let config = PpoConfig {
            lr: 1e-3,
            ..PpoConfig::default()
        };
        let before = train("door-easy:agent0", &config, 1, 3);
        let after = train("door-easy:agent0", &config, 25, 3);
        assert!(
            after > 8.5 && after > before + 1.0,
            "mean return before {before}, after {after}"
        );
    }

    /// One env, two steps, the first cut by the time limit: `bootstrap` adds `γ·V(s_T)` of the
    /// state where it was cut, `terminal` makes the target the reward alone (`V = 0` after it).
    #[test]
    fn time_limit_terminal_stops_the_bootstrap_at_a_truncation() {
        let spec = scenario_spec("lava-2").unwrap();
        let mut rollout = Rollout::new(&spec, 1, 2);
        rollout.rewards.copy_from_slice(&[0.5, 0.25]);
        rollout.truncated[0] = true;
        rollout.terminal_global_state[..4].copy_from_slice(&[0.3, 0.6, 0.9, 0.1]);
        let rewards = TrainRewards::team(&[&rollout]);
        let params = GaeParams {
            gamma: 0.9,
            lambda: 0.95,
        };
        let target_of_first_row = |time_limit| {
            let config = PpoConfig {
                time_limit,
                ..PpoConfig::default()
            };
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
            let mappo = Mappo::new(&spec, &config, &mut rng);
            let shapes = Shapes {
                obs_dim: spec.obs_dim,
                global_dim: spec.global_state_dim,
                params,
                time_limit,
            };
            let mut work = AgentWork::new();
            work.gather(&mappo.agents[0], 0, &[&rollout], &rewards, shapes);
            let cut_value = work.terminal_values[0];
            (work.batch.returns[0], cut_value)
        };
        let (bootstrapped, cut_value) = target_of_first_row(TimeLimit::Bootstrap);
        assert!(cut_value.abs() > 1e-4, "V(s_T) = {cut_value}");
        assert!((bootstrapped - (0.5 + 0.9 * cut_value)).abs() < 1e-6);
        let (terminal, _) = target_of_first_row(TimeLimit::Terminal);
        assert_eq!(terminal, 0.5);
    }

    /// The agents' updates side by side give the networks of the agents one after the other,
    /// bit for bit (each agent's generator is seeded from the trainer's, in agent order).
    #[test]
    fn parallel_updates_equal_serial_ones_bit_for_bit() {
        let spec = scenario_spec("lava-4").unwrap();
        let mut worker = RolloutWorker::new("lava-4", 8, 5).unwrap();
        let mut rollouts = Vec::new();
        let mut policy_rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let config = PpoConfig {
            lr: 1e-3,
            buffer_steps: 512,
            ..PpoConfig::default()
        };
        let seed_mappo = Mappo::new(&spec, &config, &mut policy_rng);
        let mut weights = Vec::new();
        seed_mappo.write_policy_weights(&mut weights);
        let mut policies =
            PolicySet::from_weights(&seed_mappo.policy_spec(), spec.num_agents, &weights).unwrap();
        for _ in 0..2 {
            let mut rollout = Rollout::new(&spec, 8, 32);
            worker
                .collect(&mut policies, ActionSelection::Sample, &mut rollout)
                .unwrap();
            rollouts.push(rollout);
        }
        let refs: Vec<&Rollout> = rollouts.iter().collect();
        let rewards = TrainRewards::team(&refs);
        let run = |threads: u32| {
            let config = PpoConfig {
                threads,
                ..config.clone()
            };
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
            let mut mappo = Mappo::new(&spec, &config, &mut rng);
            let mut stats = Vec::new();
            for _ in 0..2 {
                stats.push(mappo.update(&refs, &rewards, &mut rng));
            }
            let params: Vec<u32> = mappo
                .agents()
                .iter()
                .flat_map(|a| a.policy.params().iter().chain(a.critic.params()))
                .map(|v| v.to_bits())
                .collect();
            (params, stats, rng.random::<u64>())
        };
        let serial = run(1);
        for threads in [2, 3, 4] {
            let parallel = run(threads);
            assert!(
                parallel.0 == serial.0,
                "weights differ with {threads} threads"
            );
            assert_eq!(parallel.1, serial.1, "statistics with {threads} threads");
            assert_eq!(parallel.2, serial.2, "the trainer's generator moved alike");
        }
    }

    #[test]
    fn team_rewards_repeat_the_rollout_reward_per_agent() {
        let spec = scenario_spec("lava-2").unwrap();
        let mut r = Rollout::new(&spec, 2, 3);
        r.rewards.copy_from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let t = TrainRewards::team(&[&r]);
        assert_eq!(
            t.per_rollout[0],
            [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        );
        assert!((t.mean() - 3.5).abs() < 1e-12);
    }
}
