//! Generalised advantage estimation (Schulman et al. 2016), one agent at a time.
//!
//! Arrays are time-major: index `t * num_envs + e`. Episode ends come in two kinds, and GAE
//! treats them differently:
//!
//! - **terminated** (success, lava): the episode really ended, `V(s_{t+1}) = 0`;
//! - **truncated** (time limit): the episode was cut, so the value of the state reached is still
//!   bootstrapped through `next_values`, but the advantage recursion stops there because the next
//!   row belongs to a new episode.
//!
//! `next_values[t*E+e]` is `V(s_{t+1})` of the transition at row `(t, e)`: the next row's value
//! inside an episode, the bootstrap value after the last step, or the value of the final state
//! at a truncation (rows that terminated ignore it). [`next_values`] builds it; training and the
//! tests go through that one function.

/// Discount and GAE λ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaeParams {
    /// Discount γ.
    pub gamma: f32,
    /// GAE λ.
    pub lambda: f32,
}

/// Shapes of the arrays handed to [`gae`]: `steps * num_envs` rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RolloutShape {
    /// Steps per environment (T).
    pub steps: usize,
    /// Environments (E).
    pub num_envs: usize,
}

impl RolloutShape {
    /// Number of rows, `T * E`.
    pub fn rows(self) -> usize {
        self.steps * self.num_envs
    }
}

/// One agent's rollout as GAE reads it.
#[derive(Debug, Clone, Copy)]
pub struct GaeInput<'a> {
    /// Reward of each transition (already shaped, if the mode shapes it).
    pub rewards: &'a [f32],
    /// `V(s_t)` of each row.
    pub values: &'a [f32],
    /// `V(s_{t+1})` of each row, see the module docs.
    pub next_values: &'a [f32],
    /// The episode terminated at this row (no bootstrap).
    pub terminated: &'a [bool],
    /// The episode ended at this row, terminated or truncated (the recursion stops).
    pub done: &'a [bool],
}

/// Computes advantages and value targets (`returns = advantages + values`).
///
/// Panics if a slice length differs from `shape.rows()`: callers size these buffers once from
/// the same rollout, so a mismatch is a programming error, not an input error.
pub fn gae(
    shape: RolloutShape,
    params: GaeParams,
    input: GaeInput<'_>,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let rows = shape.rows();
    for (name, len) in [
        ("rewards", input.rewards.len()),
        ("values", input.values.len()),
        ("next_values", input.next_values.len()),
        ("terminated", input.terminated.len()),
        ("done", input.done.len()),
        ("advantages", advantages.len()),
        ("returns", returns.len()),
    ] {
        assert_eq!(len, rows, "gae: `{name}` has {len} rows, expected {rows}");
    }
    let e_count = shape.num_envs;
    for e in 0..e_count {
        let mut next_advantage = 0.0f32;
        for t in (0..shape.steps).rev() {
            let i = t * e_count + e;
            let bootstrap = if input.terminated[i] {
                0.0
            } else {
                input.next_values[i]
            };
            let delta = input.rewards[i] + params.gamma * bootstrap - input.values[i];
            let carry = if input.done[i] { 0.0 } else { next_advantage };
            let advantage = delta + params.gamma * params.lambda * carry;
            advantages[i] = advantage;
            returns[i] = advantage + input.values[i];
            next_advantage = advantage;
        }
    }
}

/// The values a rollout's critic gave, from which [`next_values`] picks `V(s_{t+1})` per row.
#[derive(Debug, Clone, Copy)]
pub struct CriticValues<'a> {
    /// `V(s_t)` of every row.
    pub values: &'a [f32],
    /// `V` of the state reached where an episode ended in the row (before the reset); read only
    /// where `done`.
    pub terminal_values: &'a [f32],
    /// `V(s_T)` after the last step, one per env.
    pub bootstrap: &'a [f32],
}

/// `next_values` of every row, the rule training uses: where the episode ended in the row, the
/// value of the state it reached (terminated rows ignore it; truncated rows bootstrap from it);
/// else after the last step the bootstrap value; else the next row's value.
pub fn next_values(
    shape: RolloutShape,
    critic: CriticValues<'_>,
    done: &[bool],
    next_values: &mut Vec<f32>,
) {
    let e_count = shape.num_envs;
    assert_eq!(
        critic.bootstrap.len(),
        e_count,
        "one bootstrap value per env"
    );
    next_values.clear();
    next_values.extend((0..shape.rows()).map(|i| {
        if done[i] {
            critic.terminal_values[i]
        } else if i / e_count + 1 == shape.steps {
            critic.bootstrap[i % e_count]
        } else {
            critic.values[i + e_count]
        }
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed: T = 3, one env, γ = λ = 0.5, terminated at t = 1, bootstrap V = 2.
    ///   δ2 = 3 + 0.5·2 − 1.5 = 2.5            A2 = 2.5
    ///   δ1 = 2 + 0 − 1 = 1 (terminated)        A1 = 1 (recursion stops)
    ///   δ0 = 1 + 0.5·1 − 0.5 = 1               A0 = 1 + 0.25·1 = 1.25
    ///   returns = A + V = [1.75, 2, 4]
    #[test]
    fn hand_computed_with_termination() {
        let shape = RolloutShape {
            steps: 3,
            num_envs: 1,
        };
        let params = GaeParams {
            gamma: 0.5,
            lambda: 0.5,
        };
        let values = [0.5, 1.0, 1.5];
        let done = [false, true, false];
        let mut next_values = Vec::new();
        let critic = CriticValues {
            values: &values,
            terminal_values: &[0.0; 3],
            bootstrap: &[2.0],
        };
        super::next_values(shape, critic, &done, &mut next_values);
        let (mut adv, mut ret) = ([0.0; 3], [0.0; 3]);
        gae(
            shape,
            params,
            GaeInput {
                rewards: &[1.0, 2.0, 3.0],
                values: &values,
                next_values: &next_values,
                terminated: &done,
                done: &done,
            },
            &mut adv,
            &mut ret,
        );
        assert_eq!(adv, [1.25, 1.0, 2.5]);
        assert_eq!(ret, [1.75, 2.0, 4.0]);
    }

    /// Two envs interleaved (time-major), env 1 truncated at t = 0 with a known final-state value.
    /// γ = 0.9, λ = 0.8.
    /// env 1: r = [1, 0], V = [0, 2], truncated at t = 0 with V(final) = 5, bootstrap after t = 1 = 1
    ///   δ1 = 0 + 0.9·1 − 2 = −1.1                 A1 = −1.1
    ///   δ0 = 1 + 0.9·5 − 0 = 5.5 (bootstraps)      A0 = 5.5 (recursion stops at the truncation)
    /// env 0: r = [0, 1], V = [1, 1], no ends, bootstrap = 0
    ///   δ1 = 1 + 0 − 1 = 0                         A1 = 0
    ///   δ0 = 0 + 0.9·1 − 1 = −0.1                  A0 = −0.1 + 0.72·0 = −0.1
    #[test]
    fn truncation_bootstraps_but_stops_the_recursion() {
        let shape = RolloutShape {
            steps: 2,
            num_envs: 2,
        };
        let params = GaeParams {
            gamma: 0.9,
            lambda: 0.8,
        };
        // rows: (t0,e0), (t0,e1), (t1,e0), (t1,e1)
        let rewards = [0.0, 1.0, 1.0, 0.0];
        let values = [1.0, 0.0, 1.0, 2.0];
        let next_values = [1.0, 5.0, 0.0, 1.0];
        let terminated = [false; 4];
        let done = [false, true, false, false];
        let (mut adv, mut ret) = ([0.0; 4], [0.0; 4]);
        gae(
            shape,
            params,
            GaeInput {
                rewards: &rewards,
                values: &values,
                next_values: &next_values,
                terminated: &terminated,
                done: &done,
            },
            &mut adv,
            &mut ret,
        );
        let expected = [-0.1f32, 5.5, 0.0, -1.1];
        for (a, b) in adv.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{adv:?} vs {expected:?}");
        }
        for i in 0..4 {
            assert!((ret[i] - (adv[i] + values[i])).abs() < 1e-6);
        }
    }

    /// The recursion agrees with the definition A_t = Σ_l (γλ)^l δ_{t+l} within an episode.
    #[test]
    fn recursion_matches_the_explicit_sum() {
        let steps = 7;
        let shape = RolloutShape { steps, num_envs: 1 };
        let params = GaeParams {
            gamma: 0.97,
            lambda: 0.9,
        };
        let rewards: Vec<f32> = (0..steps).map(|t| (t as f32 * 0.7).sin()).collect();
        let values: Vec<f32> = (0..steps).map(|t| (t as f32 * 0.3).cos()).collect();
        let mut done = vec![false; steps];
        done[3] = true;
        let terminated = done.clone();
        let mut next_values = Vec::new();
        let critic = CriticValues {
            values: &values,
            terminal_values: &values,
            bootstrap: &[0.4],
        };
        super::next_values(shape, critic, &done, &mut next_values);
        let (mut adv, mut ret) = (vec![0.0; steps], vec![0.0; steps]);
        gae(
            shape,
            params,
            GaeInput {
                rewards: &rewards,
                values: &values,
                next_values: &next_values,
                terminated: &terminated,
                done: &done,
            },
            &mut adv,
            &mut ret,
        );
        let delta: Vec<f64> = (0..steps)
            .map(|t| {
                let boot = if terminated[t] {
                    0.0
                } else {
                    f64::from(next_values[t])
                };
                f64::from(rewards[t]) + f64::from(params.gamma) * boot - f64::from(values[t])
            })
            .collect();
        for t in 0..steps {
            let mut sum = 0.0f64;
            let mut factor = 1.0f64;
            for (l, d) in delta.iter().enumerate().skip(t) {
                sum += factor * d;
                if done[l] {
                    break;
                }
                factor *= f64::from(params.gamma * params.lambda);
            }
            assert!(
                (f64::from(adv[t]) - sum).abs() < 1e-5,
                "t = {t}: {} vs {sum}",
                adv[t]
            );
        }
    }
}
