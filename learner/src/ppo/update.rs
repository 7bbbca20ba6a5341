//! One agent's PPO update: epochs × shuffled minibatches over the iteration's rows, the clipped
//! policy loss on the agent's actor, the value loss on its centralised critic, global-norm
//! gradient clipping and Adam — in that order, readable top to bottom.

use super::FORWARD_CHUNK_ROWS;
use super::loss::{PolicyBatch, PolicyLossParams, normalize_advantages, policy_loss, value_loss};
use pegmarl_core::config::PpoConfig;
use pegmarl_nn::{Adam, AdamConfig, Mlp, MlpWorkspace, categorical, clip_grad_norm};
use rand::Rng;
use rand::seq::SliceRandom;

/// An agent's actor (policy over its observation) and centralised critic (value of the global
/// state), each with its own Adam state.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentNets {
    /// Policy network: observation → action logits.
    pub policy: Mlp,
    /// Critic network: global state → value.
    pub critic: Mlp,
    /// Adam state of the policy.
    pub policy_opt: Adam,
    /// Adam state of the critic.
    pub critic_opt: Adam,
}

impl AgentNets {
    /// Fresh networks with the paper's initialisation: orthogonal, gain √2 on hidden layers,
    /// `policy_head_gain` on the policy head and 1 on the value head.
    pub fn new(
        obs_dim: usize,
        global_dim: usize,
        num_actions: usize,
        config: &PpoConfig,
        rng: &mut impl Rng,
    ) -> Self {
        let hidden_gain = std::f32::consts::SQRT_2;
        let policy = Mlp::new(
            config.policy_spec(obs_dim, num_actions),
            hidden_gain,
            config.policy_head_gain as f32,
            rng,
        );
        let critic = Mlp::new(config.critic_spec(global_dim), hidden_gain, 1.0, rng);
        let adam = AdamConfig::from_settings(config.lr, &config.adam);
        AgentNets {
            policy_opt: Adam::new(policy.num_params(), adam),
            critic_opt: Adam::new(critic.num_params(), adam),
            policy,
            critic,
        }
    }
}

/// One agent's rows for an iteration, sample-contiguous.
#[derive(Debug, Clone, Copy)]
pub struct AgentRollout<'a> {
    /// Policy inputs, `rows * obs_dim`.
    pub obs: &'a [f32],
    /// Critic inputs, `rows * global_dim`.
    pub global_states: &'a [f32],
    /// Actions available before each row's step, `rows * num_actions` (1 = available): the
    /// policy's distribution is the softmax over these (all ones where every action is always
    /// available).
    pub avail_actions: &'a [u8],
    /// Actions taken.
    pub actions: &'a [u8],
    /// Behaviour log-probabilities of those actions.
    pub old_log_probs: &'a [f32],
    /// GAE advantages (not normalised).
    pub advantages: &'a [f32],
    /// Value targets.
    pub returns: &'a [f32],
}

impl AgentRollout<'_> {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.actions.len()
    }
}

/// Averages over the minibatch steps of one update, plus explained variance of the critic on the
/// whole batch before the update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// Policy loss (surrogate − entropy bonus).
    pub policy_loss: f32,
    /// Value loss (including its coefficient).
    pub value_loss: f32,
    /// Mean policy entropy.
    pub entropy: f32,
    /// Approximate KL(old ‖ new).
    pub approx_kl: f32,
    /// Fraction of clipped ratios.
    pub clip_fraction: f32,
    /// Policy gradient norm before clipping.
    pub policy_grad_norm: f32,
    /// Critic gradient norm before clipping.
    pub critic_grad_norm: f32,
    /// `1 − Var(R − V) / Var(R)` of the critic before the update.
    pub explained_variance: f32,
    /// Minibatch steps skipped (non-finite loss, or gradient norm not finite or above
    /// `ppo.skip_grad_norm`): summed, never averaged; the other fields are means over the
    /// steps taken.
    pub skipped_steps: u32,
    /// Minibatch steps attempted (taken or skipped), summed like `skipped_steps`.
    pub attempted_steps: u32,
}

impl UpdateStats {
    /// Every statistic, in field order: the one list that sums and means go through.
    fn fields_mut(&mut self) -> [&mut f32; 8] {
        [
            &mut self.policy_loss,
            &mut self.value_loss,
            &mut self.entropy,
            &mut self.approx_kl,
            &mut self.clip_fraction,
            &mut self.policy_grad_norm,
            &mut self.critic_grad_norm,
            &mut self.explained_variance,
        ]
    }

    /// Adds `other` field by field.
    pub fn add(&mut self, other: &UpdateStats) {
        let mut other = *other;
        for (a, b) in self.fields_mut().into_iter().zip(other.fields_mut()) {
            *a += *b;
        }
        self.skipped_steps += other.skipped_steps;
        self.attempted_steps += other.attempted_steps;
    }

    /// Whether every attempted step was skipped (and at least one was attempted).
    pub fn all_skipped(&self) -> bool {
        self.attempted_steps > 0 && self.skipped_steps == self.attempted_steps
    }

    /// Every field divided by `n` (a mean from a sum).
    pub fn divided(mut self, n: f32) -> UpdateStats {
        for v in self.fields_mut() {
            *v /= n;
        }
        self
    }
}

/// Reusable buffers of an update, so repeated iterations do not reallocate.
#[derive(Debug, Default)]
pub struct UpdateWorkspace {
    order: Vec<usize>,
    mb_obs: Vec<f32>,
    mb_global: Vec<f32>,
    mb_avail: Vec<u8>,
    mb_actions: Vec<u8>,
    mb_old_log_probs: Vec<f32>,
    mb_advantages: Vec<f32>,
    mb_returns: Vec<f32>,
    logits: Vec<f32>,
    grad_logits: Vec<f32>,
    values: Vec<f32>,
    grad_values: Vec<f32>,
    policy_grads: Vec<f32>,
    critic_grads: Vec<f32>,
    scratch: Vec<f32>,
    policy_ws: MlpWorkspace,
    critic_ws: MlpWorkspace,
}

/// Explained variance `1 − Var(R − V) / Var(R)`; 0 when the returns are constant.
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f32 {
    let n = values.len().max(1) as f64;
    let mean = |it: &mut dyn Iterator<Item = f64>| it.sum::<f64>() / n;
    let r_mean = mean(&mut returns.iter().map(|&r| f64::from(r)));
    let r_var = mean(&mut returns.iter().map(|&r| (f64::from(r) - r_mean).powi(2)));
    let d_mean = mean(&mut values.iter().zip(returns).map(|(&v, &r)| f64::from(r - v)));
    let d_var = mean(
        &mut values
            .iter()
            .zip(returns)
            .map(|(&v, &r)| (f64::from(r - v) - d_mean).powi(2)),
    );
    if r_var <= f64::EPSILON {
        0.0
    } else {
        (1.0 - d_var / r_var) as f32
    }
}

/// The critic's explained variance of the rollout's returns before the update, from forward
/// passes of at most [`FORWARD_CHUNK_ROWS`] rows.
fn critic_explained_variance(
    critic: &Mlp,
    rollout: &AgentRollout<'_>,
    ws: &mut UpdateWorkspace,
) -> f32 {
    ws.values.clear();
    critic.forward_chunked(
        rollout.global_states,
        rollout.rows(),
        FORWARD_CHUNK_ROWS,
        &mut ws.critic_ws,
        &mut ws.values,
    );
    explained_variance(&ws.values, rollout.returns)
}

/// Logs a skipped PPO step with the figures that made it skip.
fn warn_skipped(step: &UpdateStats, config: &PpoConfig) {
    tracing::warn!(
        policy_loss = step.policy_loss,
        value_loss = step.value_loss,
        policy_grad_norm = step.policy_grad_norm,
        critic_grad_norm = step.critic_grad_norm,
        skip_grad_norm = config.skip_grad_norm,
        "PPO step skipped: non-finite loss or exploding gradient (parameters unchanged)"
    );
}

/// Runs `config.epochs × config.minibatches` PPO steps on one agent.
pub fn ppo_update(
    nets: &mut AgentNets,
    rollout: AgentRollout<'_>,
    config: &PpoConfig,
    rng: &mut impl Rng,
    ws: &mut UpdateWorkspace,
) -> UpdateStats {
    let rows = rollout.rows();
    let obs_dim = nets.policy.input_dim();
    let global_dim = nets.critic.input_dim();
    let k = nets.policy.output_dim();
    let mut stats = UpdateStats::default();
    if rows == 0 {
        return stats;
    }
    stats.explained_variance = critic_explained_variance(&nets.critic, &rollout, ws);

    let minibatches = (config.minibatches as usize).clamp(1, rows);
    let mb_rows = rows / minibatches;
    let params = PolicyLossParams {
        clip: config.clip as f32,
        entropy_coef: config.entropy_coef as f32,
    };
    ws.order.clear();
    ws.order.extend(0..rows);
    ws.scratch.resize(k, 0.0);
    ws.policy_grads.resize(nets.policy.num_params(), 0.0);
    ws.critic_grads.resize(nets.critic.num_params(), 0.0);
    let mut sum = UpdateStats::default();
    let mut steps = 0u32;
    let mut skipped = 0u32;
    for _epoch in 0..config.epochs {
        ws.order.shuffle(rng);
        for mb in 0..minibatches {
            gather_minibatch(
                &rollout,
                mb * mb_rows..(mb + 1) * mb_rows,
                MinibatchDims {
                    obs_dim,
                    global_dim,
                    num_actions: k,
                },
                ws,
            );
            if config.normalize_advantages {
                normalize_advantages(&mut ws.mb_advantages, 1e-8);
            }
            match minibatch_step(nets, ws, mb_rows, params, config) {
                Ok(step) => {
                    sum.add(&step);
                    steps += 1;
                }
                Err(step) => {
                    warn_skipped(&step, config);
                    skipped += 1;
                }
            }
        }
    }
    let explained_variance = stats.explained_variance;
    stats = sum.divided(steps.max(1) as f32);
    stats.explained_variance = explained_variance;
    stats.skipped_steps = skipped;
    stats.attempted_steps = steps + skipped;
    stats
}

/// One PPO step on the gathered minibatch: actor (logits → masked to the available actions →
/// clipped surrogate + entropy → backward), critic (value loss → backward), each gradient
/// clipped to the global norm, then Adam. Returns the step's statistics (explained variance
/// left at 0), or — for a non-finite loss or a gradient norm that is not finite or above
/// `ppo.skip_grad_norm` — the same statistics as an error, with no parameter or optimiser
/// state changed.
fn minibatch_step(
    nets: &mut AgentNets,
    ws: &mut UpdateWorkspace,
    mb_rows: usize,
    params: PolicyLossParams,
    config: &PpoConfig,
) -> Result<UpdateStats, UpdateStats> {
    let k = nets.policy.output_dim();
    ws.logits.clear();
    ws.logits
        .extend_from_slice(nets.policy.forward(&ws.mb_obs, mb_rows, &mut ws.policy_ws));
    // Masked logits are constants: their gradient is exactly 0 (probability 0).
    categorical::mask_logits(&mut ws.logits, &ws.mb_avail);
    ws.grad_logits.resize(mb_rows * k, 0.0);
    let p = policy_loss(
        PolicyBatch {
            logits: &ws.logits,
            num_actions: k,
            actions: &ws.mb_actions,
            old_log_probs: &ws.mb_old_log_probs,
            advantages: &ws.mb_advantages,
        },
        params,
        &mut ws.grad_logits,
        &mut ws.scratch,
    );
    ws.policy_grads.fill(0.0);
    nets.policy.backward(
        &mut ws.policy_ws,
        &ws.grad_logits,
        &mut ws.policy_grads,
        None,
    );

    ws.values.clear();
    ws.values.extend_from_slice(
        nets.critic
            .forward(&ws.mb_global, mb_rows, &mut ws.critic_ws),
    );
    ws.grad_values.resize(mb_rows, 0.0);
    let v = value_loss(
        &ws.values,
        &ws.mb_returns,
        config.value_coef as f32,
        &mut ws.grad_values,
    );
    ws.critic_grads.fill(0.0);
    nets.critic.backward(
        &mut ws.critic_ws,
        &ws.grad_values,
        &mut ws.critic_grads,
        None,
    );

    let max_norm = config.max_grad_norm as f32;
    let pn = clip_grad_norm(&mut [ws.policy_grads.as_mut_slice()], max_norm);
    let cn = clip_grad_norm(&mut [ws.critic_grads.as_mut_slice()], max_norm);
    let stats = UpdateStats {
        policy_loss: p.loss,
        value_loss: v,
        entropy: p.entropy,
        approx_kl: p.approx_kl,
        clip_fraction: p.clip_fraction,
        policy_grad_norm: pn,
        critic_grad_norm: cn,
        explained_variance: 0.0,
        skipped_steps: 0,
        attempted_steps: 0,
    };
    let limit = config.skip_grad_norm as f32;
    let sane = |x: f32| x.is_finite();
    if !(sane(p.loss) && sane(v) && sane(pn) && sane(cn) && pn <= limit && cn <= limit) {
        return Err(stats);
    }
    nets.policy_opt
        .step(nets.policy.params_mut(), &ws.policy_grads);
    nets.critic_opt
        .step(nets.critic.params_mut(), &ws.critic_grads);
    Ok(stats)
}

/// Row lengths of an agent's rollout.
#[derive(Debug, Clone, Copy)]
struct MinibatchDims {
    obs_dim: usize,
    global_dim: usize,
    num_actions: usize,
}

fn gather_minibatch(
    rollout: &AgentRollout<'_>,
    range: std::ops::Range<usize>,
    dims: MinibatchDims,
    ws: &mut UpdateWorkspace,
) {
    let MinibatchDims {
        obs_dim,
        global_dim,
        num_actions: k,
    } = dims;
    let idx = &ws.order[range];
    ws.mb_obs.clear();
    ws.mb_global.clear();
    ws.mb_avail.clear();
    ws.mb_actions.clear();
    ws.mb_old_log_probs.clear();
    ws.mb_advantages.clear();
    ws.mb_returns.clear();
    for &i in idx {
        ws.mb_obs
            .extend_from_slice(&rollout.obs[i * obs_dim..(i + 1) * obs_dim]);
        ws.mb_global
            .extend_from_slice(&rollout.global_states[i * global_dim..(i + 1) * global_dim]);
        ws.mb_avail
            .extend_from_slice(&rollout.avail_actions[i * k..(i + 1) * k]);
        ws.mb_actions.push(rollout.actions[i]);
        ws.mb_old_log_probs.push(rollout.old_log_probs[i]);
        ws.mb_advantages.push(rollout.advantages[i]);
        ws.mb_returns.push(rollout.returns[i]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn explained_variance_cases() {
        assert!((explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]) - 1.0).abs() < 1e-6);
        assert!(explained_variance(&[0.0, 0.0, 0.0], &[1.0, 2.0, 3.0]).abs() < 1e-6);
        assert_eq!(explained_variance(&[1.0, 2.0], &[5.0, 5.0]), 0.0);
    }

    /// A two-context bandit: action 1 pays in context A, action 3 in context B. A few PPO
    /// iterations must make the rewarded action the most probable one in each context and fit
    /// the critic.
    #[test]
    fn ppo_learns_a_contextual_bandit() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let config = PpoConfig {
            lr: 3e-3,
            ..PpoConfig::default()
        };
        let mut nets = AgentNets::new(2, 2, 5, &config, &mut rng);
        let contexts = [[1.0f32, 0.0], [0.0, 1.0]];
        let good = [1usize, 3];
        let rows = 512;
        let mut ws = UpdateWorkspace::default();
        let mut pws = MlpWorkspace::new();
        for _ in 0..40 {
            let mut obs = Vec::new();
            let mut actions = Vec::new();
            let mut logp = Vec::new();
            let mut rewards = Vec::new();
            for r in 0..rows {
                obs.extend_from_slice(&contexts[r % 2]);
            }
            let logits = nets.policy.forward(&obs, rows, &mut pws).to_vec();
            for r in 0..rows {
                let z = &logits[r * 5..(r + 1) * 5];
                let a = categorical::sample(z, &mut rng);
                actions.push(a as u8);
                logp.push(categorical::log_prob(z, a));
                rewards.push(if a == good[r % 2] { 1.0 } else { 0.0 });
            }
            let values = nets.critic.forward(&obs, rows, &mut pws).to_vec();
            let advantages: Vec<f32> = rewards.iter().zip(&values).map(|(r, v)| r - v).collect();
            let avail = vec![1u8; rows * 5];
            let rollout = AgentRollout {
                obs: &obs,
                global_states: &obs,
                avail_actions: &avail,
                actions: &actions,
                old_log_probs: &logp,
                advantages: &advantages,
                returns: &rewards,
            };
            let stats = ppo_update(&mut nets, rollout, &config, &mut rng, &mut ws);
            assert!(stats.policy_loss.is_finite() && stats.value_loss.is_finite());
        }
        let logits = nets
            .policy
            .forward(&[1.0, 0.0, 0.0, 1.0], 2, &mut pws)
            .to_vec();
        for (c, &g) in good.iter().enumerate() {
            let z = &logits[c * 5..(c + 1) * 5];
            let p_good = categorical::log_prob(z, g).exp();
            assert!(
                p_good > 0.6,
                "context {c}: p(good) = {p_good}, logits {z:?}"
            );
        }
    }

    /// PPO's log-probabilities and entropy are those of the masked policy: with a single
    /// available action per row the policy has nothing to learn (entropy 0, ratio 1, zero
    /// gradient, unchanged weights), and with two available the entropy is at most ln 2 — while
    /// the same rows without a mask do change the policy.
    #[test]
    fn ppo_uses_the_available_actions_mask() {
        let config = PpoConfig {
            lr: 3e-3,
            ..PpoConfig::default()
        };
        let rows = 256;
        let obs: Vec<f32> = (0..rows * 2).map(|i| (i as f32 * 0.3).sin()).collect();
        let advantages: Vec<f32> = (0..rows).map(|i| (i as f32 * 0.7).cos()).collect();
        let run = |avail: &[u8], actions: &[u8]| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
            let mut nets = AgentNets::new(2, 2, 5, &config, &mut rng);
            let mut pws = MlpWorkspace::new();
            let mut logits = nets.policy.forward(&obs, rows, &mut pws).to_vec();
            categorical::mask_logits(&mut logits, avail);
            let logp: Vec<f32> = (0..rows)
                .map(|r| {
                    categorical::log_prob(&logits[r * 5..(r + 1) * 5], usize::from(actions[r]))
                })
                .collect();
            let before = nets.policy.params().to_vec();
            let rollout = AgentRollout {
                obs: &obs,
                global_states: &obs,
                avail_actions: avail,
                actions,
                old_log_probs: &logp,
                advantages: &advantages,
                returns: &advantages,
            };
            let mut ws = UpdateWorkspace::default();
            let stats = ppo_update(&mut nets, rollout, &config, &mut rng, &mut ws);
            let moved = nets
                .policy
                .params()
                .iter()
                .zip(&before)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            (stats, moved)
        };
        // Only action 2 available.
        let mut only_two = vec![0u8; rows * 5];
        only_two.chunks_exact_mut(5).for_each(|r| r[2] = 1);
        let (stats, moved) = run(&only_two, &vec![2; rows]);
        assert_eq!(stats.entropy, 0.0);
        assert!(stats.approx_kl.abs() < 1e-7 && stats.clip_fraction == 0.0);
        assert_eq!(stats.policy_grad_norm, 0.0);
        assert_eq!(moved, 0.0);
        // Actions 1 and 3 available, taken alternately.
        let mut pair = vec![0u8; rows * 5];
        pair.chunks_exact_mut(5).for_each(|r| {
            r[1] = 1;
            r[3] = 1;
        });
        let actions: Vec<u8> = (0..rows).map(|r| if r % 2 == 0 { 1 } else { 3 }).collect();
        let (stats, moved) = run(&pair, &actions);
        assert!(
            stats.entropy > 0.0 && stats.entropy <= 2f32.ln() + 1e-6,
            "{stats:?}"
        );
        assert!(moved > 0.0);
        // No mask: all five actions, a larger entropy, and the weights move.
        let (stats, moved) = run(&vec![1; rows * 5], &actions);
        assert!(stats.entropy > 2f32.ln() + 0.1, "{stats:?}");
        assert!(moved > 0.0);
    }

    /// A finite but huge target (returns of 1e15: a value loss of ~1e30, a critic gradient
    /// far above `ppo.skip_grad_norm`) — every step is skipped and counted, and neither network
    /// nor optimiser changes; the next update on sane targets trains as usual.
    #[test]
    fn a_step_with_an_exploding_gradient_is_skipped_and_training_continues() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let config = PpoConfig::default();
        let mut nets = AgentNets::new(2, 2, 5, &config, &mut rng);
        let rows = 64;
        let obs: Vec<f32> = (0..rows * 2).map(|i| (i % 7) as f32 * 0.1).collect();
        let avail = vec![1u8; rows * 5];
        let actions: Vec<u8> = (0..rows).map(|r| (r % 5) as u8).collect();
        let logp = vec![-(5.0f32).ln(); rows];
        let advantages: Vec<f32> = (0..rows).map(|r| (r % 3) as f32 - 1.0).collect();
        let mut ws = UpdateWorkspace::default();
        let update = |nets: &mut AgentNets, returns: &[f32], ws: &mut UpdateWorkspace| {
            let rollout = AgentRollout {
                obs: &obs,
                global_states: &obs,
                avail_actions: &avail,
                actions: &actions,
                old_log_probs: &logp,
                advantages: &advantages,
                returns,
            };
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
            ppo_update(nets, rollout, &config, &mut rng, ws)
        };
        let before = nets.clone();
        let huge = vec![1e15f32; rows];
        let stats = update(&mut nets, &huge, &mut ws);
        let steps = config.epochs * config.minibatches;
        assert_eq!((stats.skipped_steps, stats.attempted_steps), (steps, steps));
        assert!(stats.all_skipped());
        assert_eq!(
            nets, before,
            "a skipped step changes no parameter or optimiser state"
        );

        let sane: Vec<f32> = (0..rows).map(|r| (r % 2) as f32).collect();
        let stats = update(&mut nets, &sane, &mut ws);
        assert_eq!((stats.skipped_steps, stats.attempted_steps), (0, steps));
        assert!(stats.value_loss.is_finite() && stats.policy_loss.is_finite());
        assert_ne!(
            nets.critic.params(),
            before.critic.params(),
            "training continued"
        );
    }
}
