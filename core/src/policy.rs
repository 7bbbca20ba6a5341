//! The agents' policies as actors run them, and the flat weight vector the learner broadcasts.
//!
//! Weight layout: the policies of agents `0..N` concatenated, each in its network's own flat
//! layout ([`Mlp::params`]). Every agent's policy has the same shape, so one [`MlpSpec`] and the
//! agent count describe the whole vector.

use crate::env::StepOutput;
use pegmarl_nn::{Mlp, MlpSpec, MlpWorkspace, NnError, categorical};
use rand::Rng;

/// Why a weight vector was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PolicyWeightsError {
    /// The vector does not have `num_agents × params_per_agent` values.
    #[error(
        "policy weights have {got} values, expected {expected} ({agents} agents × {per_agent})"
    )]
    Length {
        /// Values expected.
        expected: usize,
        /// Values received.
        got: usize,
        /// Agents.
        agents: usize,
        /// Parameters per agent.
        per_agent: usize,
    },
    /// A network rejected its slice (e.g. a non-finite value).
    #[error("policy weights of agent {agent}: {source}")]
    Network {
        /// Agent whose slice was rejected.
        agent: usize,
        /// The network's error.
        source: NnError,
    },
}

/// Whether actions are sampled or the most probable one is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionSelection {
    /// Sample from the categorical distribution (training rollouts).
    Sample,
    /// Take the arg-max action (evaluation).
    Greedy,
}

/// What the agents' policies see in every env of a batch, env-major like [`StepOutput`].
#[derive(Debug, Clone, Copy)]
pub struct PolicyInput<'a> {
    /// Observations, `num_envs × num_agents × obs_dim`.
    pub obs: &'a [f32],
    /// Available actions, `num_envs × num_agents × num_actions` (1 = available).
    pub avail: &'a [u8],
    /// Envs in the batch.
    pub num_envs: usize,
}

impl<'a> From<&'a StepOutput> for PolicyInput<'a> {
    /// The current observations and available actions of a batch.
    fn from(out: &'a StepOutput) -> Self {
        PolicyInput {
            obs: &out.obs,
            avail: &out.avail_actions,
            num_envs: out.num_envs,
        }
    }
}

/// All agents' policies with the buffers for batched inference.
#[derive(Debug)]
pub struct PolicySet {
    policies: Vec<Mlp>,
    ws: MlpWorkspace,
    gathered: Vec<f32>,
    logits: Vec<f32>,
}

impl PolicySet {
    /// Builds from existing networks (all of the same spec).
    pub fn new(policies: Vec<Mlp>) -> Self {
        assert!(
            !policies.is_empty(),
            "a policy set needs at least one agent"
        );
        assert!(
            policies.windows(2).all(|w| w[0].spec() == w[1].spec()),
            "every agent's policy has the same spec"
        );
        PolicySet {
            policies,
            ws: MlpWorkspace::new(),
            gathered: Vec::new(),
            logits: Vec::new(),
        }
    }

    /// Builds `num_agents` policies of `spec` from a broadcast weight vector.
    pub fn from_weights(
        spec: &MlpSpec,
        num_agents: usize,
        weights: &[f32],
    ) -> Result<Self, PolicyWeightsError> {
        let per_agent = spec.num_params();
        check_length(weights.len(), num_agents, per_agent)?;
        let policies = weights
            .chunks_exact(per_agent)
            .enumerate()
            .map(|(agent, w)| {
                Mlp::from_params(spec.clone(), w.to_vec())
                    .map_err(|source| PolicyWeightsError::Network { agent, source })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(PolicySet::new(policies))
    }

    /// Number of agents.
    pub fn num_agents(&self) -> usize {
        self.policies.len()
    }

    /// The agents' networks.
    pub fn policies(&self) -> &[Mlp] {
        &self.policies
    }

    /// Length of the broadcast weight vector.
    pub fn weights_len(&self) -> usize {
        self.policies.iter().map(Mlp::num_params).sum()
    }

    /// Writes the broadcast weight vector into `out` (cleared first).
    pub fn write_weights(&self, out: &mut Vec<f32>) {
        write_weights(self.policies.iter(), out);
    }

    /// Replaces every policy's parameters from a broadcast weight vector. On error nothing is
    /// changed.
    pub fn set_weights(&mut self, weights: &[f32]) -> Result<(), PolicyWeightsError> {
        let per_agent = self.policies[0].num_params();
        check_length(weights.len(), self.policies.len(), per_agent)?;
        if let Some(index) = weights.iter().position(|v| !v.is_finite()) {
            return Err(PolicyWeightsError::Network {
                agent: index / per_agent,
                source: NnError::NonFinite {
                    index: index % per_agent,
                },
            });
        }
        for (agent, (policy, w)) in self
            .policies
            .iter_mut()
            .zip(weights.chunks_exact(per_agent))
            .enumerate()
        {
            policy
                .set_params(w)
                .map_err(|source| PolicyWeightsError::Network { agent, source })?;
        }
        Ok(())
    }

    /// Chooses every agent's action in every env among its available ones: `actions` and
    /// `log_probs` are `num_envs × num_agents`, env-major. Unavailable actions get probability 0
    /// ([`categorical::mask_logits`]), so the log-probabilities are those of the masked policy
    /// PPO trains. One batched forward per agent.
    pub fn act(
        &mut self,
        input: PolicyInput<'_>,
        selection: ActionSelection,
        rng: &mut impl Rng,
        actions: &mut [u8],
        log_probs: &mut [f32],
    ) {
        let PolicyInput {
            obs,
            avail,
            num_envs,
        } = input;
        let n = self.policies.len();
        let obs_dim = self.policies[0].input_dim();
        let k = self.policies[0].output_dim();
        assert_eq!(obs.len(), num_envs * n * obs_dim, "act: obs length");
        assert_eq!(avail.len(), num_envs * n * k, "act: avail length");
        assert_eq!(actions.len(), num_envs * n, "act: actions length");
        assert_eq!(log_probs.len(), num_envs * n, "act: log_probs length");
        for (agent, policy) in self.policies.iter().enumerate() {
            self.gathered.clear();
            for e in 0..num_envs {
                let row = (e * n + agent) * obs_dim;
                self.gathered.extend_from_slice(&obs[row..row + obs_dim]);
            }
            self.logits.clear();
            self.logits
                .extend_from_slice(policy.forward(&self.gathered, num_envs, &mut self.ws));
            for (e, z) in self.logits.chunks_exact_mut(k).enumerate() {
                let m = (e * n + agent) * k;
                categorical::mask_logits(z, &avail[m..m + k]);
                let a = match selection {
                    ActionSelection::Sample => categorical::sample(z, rng),
                    ActionSelection::Greedy => argmax(z),
                };
                actions[e * n + agent] = a as u8;
                log_probs[e * n + agent] = categorical::log_prob(z, a);
            }
        }
    }
}

fn argmax(row: &[f32]) -> usize {
    row.iter()
        .enumerate()
        .fold((0, f32::NEG_INFINITY), |best, (i, &v)| {
            if v > best.1 { (i, v) } else { best }
        })
        .0
}

fn check_length(got: usize, agents: usize, per_agent: usize) -> Result<(), PolicyWeightsError> {
    let expected = agents * per_agent;
    if got == expected {
        Ok(())
    } else {
        Err(PolicyWeightsError::Length {
            expected,
            got,
            agents,
            per_agent,
        })
    }
}

/// Concatenates the networks' parameters into `out` (cleared first): the broadcast layout.
pub fn write_weights<'a>(policies: impl Iterator<Item = &'a Mlp>, out: &mut Vec<f32>) {
    out.clear();
    for p in policies {
        out.extend_from_slice(p.params());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pegmarl_nn::Activation;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn spec() -> MlpSpec {
        MlpSpec {
            input: 3,
            hidden: vec![8],
            output: 5,
            activation: Activation::Tanh,
        }
    }

    fn set(seed: u64) -> PolicySet {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        PolicySet::new(
            (0..2)
                .map(|_| Mlp::new(spec(), 1.0, 1.0, &mut rng))
                .collect(),
        )
    }

    #[test]
    fn weights_round_trip_through_the_broadcast_vector() {
        let a = set(1);
        let mut w = Vec::new();
        a.write_weights(&mut w);
        assert_eq!(w.len(), a.weights_len());
        let b = PolicySet::from_weights(&spec(), 2, &w).unwrap();
        assert_eq!(a.policies(), b.policies());
        let mut c = set(2);
        assert_ne!(a.policies(), c.policies());
        c.set_weights(&w).unwrap();
        assert_eq!(a.policies(), c.policies());
    }

    #[test]
    fn bad_weight_vectors_are_refused_without_change() {
        let mut a = set(1);
        let before = a.policies().to_vec();
        let err = a.set_weights(&[0.0; 3]).unwrap_err();
        assert!(
            matches!(
                err,
                PolicyWeightsError::Length {
                    got: 3,
                    agents: 2,
                    ..
                }
            ),
            "{err}"
        );
        let mut w = Vec::new();
        set(3).write_weights(&mut w);
        let per_agent = spec().num_params();
        w[per_agent + 4] = f32::NAN;
        let err = a.set_weights(&w).unwrap_err();
        assert_eq!(
            err,
            PolicyWeightsError::Network {
                agent: 1,
                source: NnError::NonFinite { index: 4 }
            }
        );
        assert_eq!(
            a.policies(),
            &before[..],
            "a refused vector changes nothing"
        );
    }

    #[test]
    fn act_matches_per_env_forward_passes() {
        let mut a = set(4);
        let num_envs = 3;
        let obs: Vec<f32> = (0..num_envs * 2 * 3)
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let mut actions = vec![0u8; num_envs * 2];
        let mut log_probs = vec![0.0; num_envs * 2];
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let avail = vec![1u8; num_envs * 2 * 5];
        a.act(
            PolicyInput {
                obs: &obs,
                avail: &avail,
                num_envs,
            },
            ActionSelection::Greedy,
            &mut rng,
            &mut actions,
            &mut log_probs,
        );
        let mut ws = MlpWorkspace::new();
        for e in 0..num_envs {
            for agent in 0..2 {
                let row = (e * 2 + agent) * 3;
                let z = a.policies()[agent]
                    .forward(&obs[row..row + 3], 1, &mut ws)
                    .to_vec();
                let best = argmax(&z);
                assert_eq!(usize::from(actions[e * 2 + agent]), best);
                assert!((log_probs[e * 2 + agent] - categorical::log_prob(&z, best)).abs() < 1e-6);
            }
        }
    }

    /// Masks are honoured by sampling and by greedy selection: with every action but one of a
    /// row unavailable that one is taken (log-prob 0); with two available, only those two.
    #[test]
    fn act_takes_only_available_actions() {
        let mut a = set(9);
        let num_envs = 64;
        let obs: Vec<f32> = (0..num_envs * 2 * 3)
            .map(|i| (i as f32 * 0.91).cos())
            .collect();
        // Env-major: env e, agent 0 may take only action e % 5; agent 1 only actions 1 and 3.
        let mut avail = vec![0u8; num_envs * 2 * 5];
        for e in 0..num_envs {
            avail[(e * 2) * 5 + e % 5] = 1;
            avail[(e * 2 + 1) * 5 + 1] = 1;
            avail[(e * 2 + 1) * 5 + 3] = 1;
        }
        let input = PolicyInput {
            obs: &obs,
            avail: &avail,
            num_envs,
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        for selection in [ActionSelection::Sample, ActionSelection::Greedy] {
            let mut actions = vec![0u8; num_envs * 2];
            let mut log_probs = vec![0.0; num_envs * 2];
            a.act(input, selection, &mut rng, &mut actions, &mut log_probs);
            for e in 0..num_envs {
                assert_eq!(usize::from(actions[e * 2]), e % 5, "{selection:?} env {e}");
                assert!(log_probs[e * 2].abs() < 1e-6);
                assert!(
                    [1, 3].contains(&actions[e * 2 + 1]),
                    "{selection:?} env {e}"
                );
                assert!(log_probs[e * 2 + 1] < 0.0 && log_probs[e * 2 + 1] > -10.0);
            }
        }
    }
}
