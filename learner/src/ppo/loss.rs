//! The PPO losses and their gradients with respect to the network outputs.
//!
//! Policy: `L = −mean_i min(ρ_i A_i, clip(ρ_i, 1−ε, 1+ε) A_i) − c_H · mean_i H(π(·|s_i))`, with
//! `ρ_i = exp(log π(a_i|s_i) − log π_old(a_i|s_i))`. The gradient with respect to the logits is
//! `−A_i ρ_i (onehot(a_i) − softmax(z_i)) / B` where the unclipped term is the minimum (inside
//! the clip range both terms are equal and the gradient flows) and zero where the clipped term is
//! strictly smaller, minus the entropy term's gradient.
//!
//! Value: `L_V = c_V · mean_i ½ (V_i − R_i)²`.

use pegmarl_nn::categorical;

/// Coefficients of the PPO policy loss.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyLossParams {
    /// Ratio clip ε.
    pub clip: f32,
    /// Entropy bonus coefficient c_H.
    pub entropy_coef: f32,
}

/// The policy loss and the health numbers PPO implementations log.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PolicyLossStats {
    /// Total policy loss (surrogate − c_H · entropy).
    pub loss: f32,
    /// The clipped surrogate term alone, `−mean min(ρA, clip(ρ)A)`.
    pub surrogate: f32,
    /// Mean entropy of the current policy on the batch.
    pub entropy: f32,
    /// `mean((ρ − 1) − log ρ)`, an unbiased low-variance estimate of KL(old ‖ new).
    pub approx_kl: f32,
    /// Fraction of rows with `|ρ − 1| > ε`.
    pub clip_fraction: f32,
}

/// A minibatch for the policy loss; rows are samples.
#[derive(Debug, Clone, Copy)]
pub struct PolicyBatch<'a> {
    /// Current logits, `rows * num_actions`, sample-contiguous.
    pub logits: &'a [f32],
    /// Number of actions K.
    pub num_actions: usize,
    /// Actions taken by the behaviour policy.
    pub actions: &'a [u8],
    /// Log-probabilities of those actions under the behaviour policy.
    pub old_log_probs: &'a [f32],
    /// Advantages (normalised by the caller if configured).
    pub advantages: &'a [f32],
}

/// Computes the policy loss and writes `d loss / d logits` into `grad_logits`
/// (`rows * num_actions`, overwritten). `scratch` must hold `num_actions` values.
pub fn policy_loss(
    batch: PolicyBatch<'_>,
    params: PolicyLossParams,
    grad_logits: &mut [f32],
    scratch: &mut [f32],
) -> PolicyLossStats {
    let k = batch.num_actions;
    let rows = batch.actions.len();
    assert_eq!(batch.logits.len(), rows * k, "policy_loss: logits length");
    assert_eq!(
        batch.old_log_probs.len(),
        rows,
        "policy_loss: old_log_probs length"
    );
    assert_eq!(
        batch.advantages.len(),
        rows,
        "policy_loss: advantages length"
    );
    assert_eq!(
        grad_logits.len(),
        rows * k,
        "policy_loss: grad_logits length"
    );
    assert!(scratch.len() >= k, "policy_loss: scratch too small");
    if rows == 0 {
        return PolicyLossStats::default();
    }
    let inv_rows = 1.0 / rows as f32;
    let (lo, hi) = (1.0 - params.clip, 1.0 + params.clip);
    let mut stats = PolicyLossStats::default();
    let (mut surrogate_sum, mut entropy_sum, mut kl_sum, mut clipped) =
        (0.0f64, 0.0f64, 0.0f64, 0u32);
    for i in 0..rows {
        let z = &batch.logits[i * k..(i + 1) * k];
        let grad = &mut grad_logits[i * k..(i + 1) * k];
        let action = usize::from(batch.actions[i]);
        let advantage = batch.advantages[i];
        let grad_h = &mut scratch[..k];
        let (log_prob, entropy) = categorical::policy_row(z, action, grad, grad_h);
        let log_ratio = log_prob - batch.old_log_probs[i];
        let ratio = log_ratio.exp();
        let unclipped = ratio * advantage;
        let clipped_term = ratio.clamp(lo, hi) * advantage;
        surrogate_sum += f64::from(unclipped.min(clipped_term));
        kl_sum += f64::from((ratio - 1.0) - log_ratio);
        if (ratio - 1.0).abs() > params.clip {
            clipped += 1;
        }
        // Surrogate gradient: flows through ρ unless the clipped term is strictly smaller.
        if unclipped <= clipped_term {
            let scale = -advantage * ratio * inv_rows;
            grad.iter_mut().for_each(|g| *g *= scale);
        } else {
            grad.fill(0.0);
        }
        // Entropy bonus gradient.
        entropy_sum += f64::from(entropy);
        let scale = -params.entropy_coef * inv_rows;
        for (g, h) in grad.iter_mut().zip(grad_h.iter()) {
            *g += scale * h;
        }
    }
    let n = rows as f64;
    stats.surrogate = (-surrogate_sum / n) as f32;
    stats.entropy = (entropy_sum / n) as f32;
    stats.loss = stats.surrogate - params.entropy_coef * stats.entropy;
    stats.approx_kl = (kl_sum / n) as f32;
    stats.clip_fraction = clipped as f32 * inv_rows;
    stats
}

/// Value loss `c_V · mean ½ (V − R)²`; writes `d loss / d V` into `grad_values` (overwritten).
pub fn value_loss(
    values: &[f32],
    returns: &[f32],
    value_coef: f32,
    grad_values: &mut [f32],
) -> f32 {
    assert_eq!(values.len(), returns.len(), "value_loss: returns length");
    assert_eq!(values.len(), grad_values.len(), "value_loss: grad length");
    if values.is_empty() {
        return 0.0;
    }
    let inv_rows = 1.0 / values.len() as f32;
    let mut sum = 0.0f64;
    for ((g, &v), &r) in grad_values.iter_mut().zip(values).zip(returns) {
        let err = v - r;
        sum += f64::from(0.5 * err * err);
        *g = value_coef * err * inv_rows;
    }
    value_coef * (sum * f64::from(inv_rows)) as f32
}

/// Normalises advantages in place to zero mean and unit standard deviation (`eps` keeps a
/// constant batch finite).
pub fn normalize_advantages(advantages: &mut [f32], eps: f32) {
    if advantages.is_empty() {
        return;
    }
    let n = advantages.len() as f64;
    let mean = advantages.iter().map(|&a| f64::from(a)).sum::<f64>() / n;
    let var = advantages
        .iter()
        .map(|&a| (f64::from(a) - mean).powi(2))
        .sum::<f64>()
        / n;
    let inv_std = 1.0 / (var.sqrt() + f64::from(eps));
    for a in advantages.iter_mut() {
        *a = ((f64::from(*a) - mean) * inv_std) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two rows, K = 2, ε = 0.2, c_H = 0.01, computed by hand:
    ///
    /// row 0: z = [0, 0] → p = [.5, .5]; a = 0; π_old = 0.4 → ρ = 1.25; A = 2:
    ///        ρA = 2.5 > clip(ρ)A = 2.4 → clipped term is the min, no surrogate gradient;
    ///        H = ln 2, dH/dz = −p (log p + H) = 0.
    /// row 1: z = [ln 3, 0] → p = [.75, .25]; a = 1; π_old = 0.5 → ρ = 0.5; A = 1:
    ///        ρA = 0.5 < clip(ρ)A = 0.8 → unclipped is the min; d/dz = Aρ(e₁ − p) = [−.375, .375];
    ///        H = −(.75 ln .75 + .25 ln .25) = 0.562335; dH/dz = [−0.205988, 0.205988].
    /// grad row 1 = −½[−.375, .375] − 0.005·[−0.205988, 0.205988] = [0.188530, −0.188530].
    /// surrogate = −(2.4 + 0.5)/2 = −1.45; entropy = (0.693147 + 0.562335)/2 = 0.627741;
    /// loss = −1.45 − 0.01·0.627741 = −1.456277.
    /// approx_kl = ((0.25 − ln 1.25) + (−0.5 − ln 0.5))/2 = 0.110002; clip fraction = 1.
    #[test]
    fn hand_computed_clipped_objective_and_gradient() {
        let logits = [0.0, 0.0, 3.0f32.ln(), 0.0];
        let mut grad = [0.0f32; 4];
        let mut scratch = [0.0f32; 2];
        let stats = policy_loss(
            PolicyBatch {
                logits: &logits,
                num_actions: 2,
                actions: &[0, 1],
                old_log_probs: &[0.4f32.ln(), 0.5f32.ln()],
                advantages: &[2.0, 1.0],
            },
            PolicyLossParams {
                clip: 0.2,
                entropy_coef: 0.01,
            },
            &mut grad,
            &mut scratch,
        );
        let close = |a: f32, b: f32| (a - b).abs() < 1e-5;
        assert!(close(grad[0], 0.0) && close(grad[1], 0.0), "{grad:?}");
        assert!(
            close(grad[2], 0.188530) && close(grad[3], -0.188530),
            "{grad:?}"
        );
        assert!(close(stats.surrogate, -1.45), "{stats:?}");
        assert!(close(stats.entropy, 0.627741), "{stats:?}");
        assert!(close(stats.loss, -1.456277), "{stats:?}");
        assert!(close(stats.approx_kl, 0.110002), "{stats:?}");
        assert_eq!(stats.clip_fraction, 1.0);
    }

    /// Away from the clip kinks the analytic gradient equals central differences of the loss.
    #[test]
    fn gradient_matches_finite_differences() {
        let k = 5;
        let rows = 6;
        let logits: Vec<f32> = (0..rows * k)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.3)
            .collect();
        let actions: Vec<u8> = (0..rows).map(|i| (i * 3 % k) as u8).collect();
        let advantages: Vec<f32> = (0..rows).map(|i| (i as f32 - 2.5) * 0.7).collect();
        // Old log-probs: current ones shifted a little, some beyond the clip range.
        let shifts = [0.05f32, -0.4, 0.1, 0.35, -0.02, 0.6];
        let old: Vec<f32> = (0..rows)
            .map(|i| {
                categorical::log_prob(&logits[i * k..(i + 1) * k], usize::from(actions[i]))
                    + shifts[i]
            })
            .collect();
        let params = PolicyLossParams {
            clip: 0.2,
            entropy_coef: 0.05,
        };
        let loss_at = |z: &[f32]| {
            let mut g = vec![0.0; rows * k];
            let mut s = vec![0.0; k];
            let b = PolicyBatch {
                logits: z,
                num_actions: k,
                actions: &actions,
                old_log_probs: &old,
                advantages: &advantages,
            };
            policy_loss(b, params, &mut g, &mut s).loss
        };
        let mut grad = vec![0.0; rows * k];
        let mut scratch = vec![0.0; k];
        let b = PolicyBatch {
            logits: &logits,
            num_actions: k,
            actions: &actions,
            old_log_probs: &old,
            advantages: &advantages,
        };
        policy_loss(b, params, &mut grad, &mut scratch);
        let h = 1e-3f32;
        for j in 0..rows * k {
            let mut plus = logits.clone();
            plus[j] += h;
            let mut minus = logits.clone();
            minus[j] -= h;
            let numeric = (loss_at(&plus) - loss_at(&minus)) / (2.0 * h);
            assert!(
                (numeric - grad[j]).abs() < 2e-3,
                "logit {j}: numeric {numeric} analytic {}",
                grad[j]
            );
        }
    }

    #[test]
    fn value_loss_and_gradient_by_hand() {
        // c_V = 0.5, V = [1, 3], R = [0, 1]: loss = 0.5 · (½·1 + ½·4)/2 = 0.625,
        // grad = 0.5 · [1, 2] / 2 = [0.25, 0.5].
        let mut grad = [0.0; 2];
        let loss = value_loss(&[1.0, 3.0], &[0.0, 1.0], 0.5, &mut grad);
        assert!((loss - 0.625).abs() < 1e-7);
        assert_eq!(grad, [0.25, 0.5]);
    }

    #[test]
    fn advantages_are_normalised() {
        let mut a = [1.0, 2.0, 3.0, 4.0];
        normalize_advantages(&mut a, 1e-8);
        let mean: f32 = a.iter().sum::<f32>() / 4.0;
        let var: f32 = a.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5, "{a:?}");
        let mut constant = [2.0; 3];
        normalize_advantages(&mut constant, 1e-8);
        assert!(constant.iter().all(|x| x.is_finite() && x.abs() < 1e-6));
    }
}
