//! Categorical distribution over `k` actions parameterised by logits (the policies' heads).
//!
//! Batched functions take `batch x k` logits, sample-contiguous (row `i` is
//! `logits[i*k..(i+1)*k]`). Every function subtracts the row maximum before exponentiating, so
//! large logits never overflow.

use rand::Rng;

/// The logit an unavailable action is given by [`mask_logits`]: far enough below any real logit
/// that `e^{z - max}` underflows to exactly 0, yet finite, so log-probabilities, entropies and
/// gradients stay finite (`0 · z = 0`) and an unavailable action has probability 0, gradient 0.
pub const MASKED_LOGIT: f32 = -1e10;

/// Gives every unavailable action (`avail[j] == 0`) the logit [`MASKED_LOGIT`], in place: the
/// distribution becomes the softmax over the available actions only (MAPPO's masking). `logits`
/// and `avail` have the same length (any number of rows); a row with no available action is
/// the caller's error (every scenario has one always-available action).
///
/// # Panics
/// If the lengths differ.
pub fn mask_logits(logits: &mut [f32], avail: &[u8]) {
    assert_eq!(logits.len(), avail.len(), "mask_logits: avail length");
    for (z, &a) in logits.iter_mut().zip(avail) {
        if a == 0 {
            *z = MASKED_LOGIT;
        }
    }
}

/// Row maximum and `ln Σ e^{z - max}`: `logsumexp(z) = max + ln_sum`.
fn max_and_log_sum(row: &[f32]) -> (f32, f32) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let sum: f32 = row.iter().map(|&z| (z - max).exp()).sum();
    (max, sum.ln())
}

/// Log-probabilities of every row: `out[i] = z[i] - logsumexp(row)`.
///
/// # Panics
/// If `k == 0`, `logits.len()` is not a multiple of `k`, or `out` has a different length.
pub fn log_softmax(logits: &[f32], k: usize, out: &mut [f32]) {
    assert!(
        k > 0 && logits.len().is_multiple_of(k),
        "log_softmax: logits length not a multiple of k"
    );
    assert_eq!(out.len(), logits.len(), "log_softmax: out length");
    for (row, out_row) in logits.chunks_exact(k).zip(out.chunks_exact_mut(k)) {
        let (max, ln_sum) = max_and_log_sum(row);
        let shift = max + ln_sum;
        out_row
            .iter_mut()
            .zip(row)
            .for_each(|(o, &z)| *o = z - shift);
    }
}

/// Draws one action from `softmax(logits_row)` by inverting the CDF with one uniform number.
///
/// # Panics
/// If the row is empty.
pub fn sample(logits_row: &[f32], rng: &mut impl Rng) -> usize {
    assert!(!logits_row.is_empty(), "sample: empty logits row");
    let max = logits_row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let total: f32 = logits_row.iter().map(|&z| (z - max).exp()).sum();
    let target = rng.random::<f32>() * total;
    let mut cumulative = 0.0;
    for (a, &z) in logits_row.iter().enumerate() {
        cumulative += (z - max).exp();
        if target < cumulative {
            return a;
        }
    }
    // Rounding can leave `target` a hair above the last partial sum: take the last action with
    // non-zero probability.
    logits_row
        .iter()
        .rposition(|&z| (z - max).exp() > 0.0)
        .unwrap_or(logits_row.len() - 1)
}

/// Samples one action per row of a `batch x k` logits buffer into `actions` (len `batch`).
///
/// # Panics
/// If `k == 0` or the lengths do not match.
pub fn sample_batch(logits: &[f32], k: usize, rng: &mut impl Rng, actions: &mut [usize]) {
    assert!(
        k > 0 && logits.len().is_multiple_of(k),
        "sample_batch: logits length not a multiple of k"
    );
    assert_eq!(
        actions.len(),
        logits.len() / k,
        "sample_batch: actions length"
    );
    for (row, a) in logits.chunks_exact(k).zip(actions.iter_mut()) {
        *a = sample(row, rng);
    }
}

/// `ln softmax(logits_row)[action]`.
///
/// # Panics
/// If `action` is out of range.
pub fn log_prob(logits_row: &[f32], action: usize) -> f32 {
    assert!(
        action < logits_row.len(),
        "log_prob: action = {action} out of range"
    );
    let (max, ln_sum) = max_and_log_sum(logits_row);
    logits_row[action] - max - ln_sum
}

/// Entropy `-Σ p ln p` of `softmax(logits_row)`, computed as `logsumexp(z) - Σ p z`.
pub fn entropy(logits_row: &[f32]) -> f32 {
    let max = logits_row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    let mut weighted = 0.0;
    for &z in logits_row {
        let e = (z - max).exp();
        sum += e;
        weighted += e * (z - max);
    }
    sum.ln() - weighted / sum
}

/// Writes `softmax(logits_row)` into `out`.
fn softmax_into(logits_row: &[f32], out: &mut [f32]) {
    assert_eq!(out.len(), logits_row.len(), "categorical: out length");
    let max = logits_row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for (o, &z) in out.iter_mut().zip(logits_row) {
        *o = (z - max).exp();
        sum += *o;
    }
    let inv = 1.0 / sum;
    out.iter_mut().for_each(|o| *o *= inv);
}

/// `d ln p(action) / d logits = onehot(action) - softmax(logits)`, into `out`.
///
/// # Panics
/// If `action` is out of range or `out` has a different length.
pub fn grad_log_prob(logits_row: &[f32], action: usize, out: &mut [f32]) {
    assert!(
        action < logits_row.len(),
        "grad_log_prob: action = {action} out of range"
    );
    softmax_into(logits_row, out);
    out.iter_mut().for_each(|o| *o = -*o);
    out[action] += 1.0;
}

/// What PPO's policy loss needs of one row, from one pass over its exponentials: returns
/// `(ln p(action), H)` as [`log_prob`] and [`entropy`] compute them (the same operations, so the
/// same values), and writes [`grad_log_prob`] into `grad_log_p` and [`grad_entropy`] into
/// `grad_h` (within a few ulps of those functions: `p` is `e^{z-max} / Σ` instead of
/// `e^{ln p}`). Five exponentials and one logarithm for five actions, where the four separate
/// calls take twenty and three.
///
/// # Panics
/// If `action` is out of range or an output has another length than the row.
pub fn policy_row(
    logits_row: &[f32],
    action: usize,
    grad_log_p: &mut [f32],
    grad_h: &mut [f32],
) -> (f32, f32) {
    let k = logits_row.len();
    assert!(action < k, "policy_row: action = {action} out of range");
    assert!(
        grad_log_p.len() == k && grad_h.len() == k,
        "policy_row: output lengths"
    );
    let max = logits_row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    let mut weighted = 0.0;
    for (e, &z) in grad_log_p.iter_mut().zip(logits_row) {
        *e = (z - max).exp();
        sum += *e;
        weighted += *e * (z - max);
    }
    let ln_sum = sum.ln();
    let h = ln_sum - weighted / sum;
    let inv = 1.0 / sum;
    for ((g, gh), &z) in grad_log_p.iter_mut().zip(grad_h.iter_mut()).zip(logits_row) {
        let p = *g * inv;
        let log_p = z - max - ln_sum;
        *gh = -p * (log_p + h);
        *g = -p;
    }
    grad_log_p[action] += 1.0;
    (logits_row[action] - max - ln_sum, h)
}

/// `d H / d logits_j = -p_j (ln p_j + H)`, into `out`.
///
/// From `H = -Σ p_i ln p_i` and `d p_i / d z_j = p_i (δ_ij - p_j)`.
///
/// # Panics
/// If `out` has a different length.
pub fn grad_entropy(logits_row: &[f32], out: &mut [f32]) {
    let (max, ln_sum) = max_and_log_sum(logits_row);
    let h = entropy(logits_row);
    assert_eq!(out.len(), logits_row.len(), "grad_entropy: out length");
    for (o, &z) in out.iter_mut().zip(logits_row) {
        let log_p = z - max - ln_sum;
        *o = -log_p.exp() * (log_p + h);
    }
}

#[cfg(test)]
// Finite-difference checks perturb coordinate j of several arrays at once: indexing reads best.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    // Hand values for z = (1, 2, 0.5), from python3 (float64):
    //   s = sum(exp(v) for v in z); p = [exp(v) / s for v in z]
    //   lse = log(s); H = -sum(q * log(q) for q in p)
    const Z: [f32; 3] = [1.0, 2.0, 0.5];
    const P: [f64; 3] = [0.23122389762214907, 0.6285317192117625, 0.1402443831660885];
    const LSE: f64 = 2.4643687841079447;
    const H: f64 = 0.9059592564792265;

    fn reference_log_softmax(z: &[f64]) -> Vec<f64> {
        let m = z.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let lse = m + z.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
        z.iter().map(|v| v - lse).collect()
    }

    fn reference_entropy(z: &[f64]) -> f64 {
        reference_log_softmax(z)
            .iter()
            .map(|lp| -lp.exp() * lp)
            .sum()
    }

    /// Central difference of `f` at `z` along coordinate `j` (f64 reference, h = 1e-6).
    fn central(f: impl Fn(&[f64]) -> f64, z: &[f32], j: usize) -> f64 {
        let h = 1e-6;
        let mut plus: Vec<f64> = z.iter().map(|&v| f64::from(v)).collect();
        let mut minus = plus.clone();
        plus[j] += h;
        minus[j] -= h;
        (f(&plus) - f(&minus)) / (2.0 * h)
    }

    #[test]
    fn log_prob_log_softmax_and_entropy_match_hand_values() {
        for a in 0..3 {
            let expect = f64::from(Z[a]) - LSE;
            assert!((f64::from(log_prob(&Z, a)) - expect).abs() < 1e-6);
            assert!((expect.exp() - P[a]).abs() < 1e-12);
        }
        let mut out = [0.0; 6];
        log_softmax(&[1.0, 2.0, 0.5, 0.0, 0.0, 0.0], 3, &mut out);
        let uniform = -(3.0_f32).ln();
        let expect = [
            1.0 - LSE as f32,
            2.0 - LSE as f32,
            0.5 - LSE as f32,
            uniform,
            uniform,
            uniform,
        ];
        for (o, e) in out.iter().zip(expect) {
            assert!((o - e).abs() < 1e-6, "{o} vs {e}");
        }
        assert!((f64::from(entropy(&Z)) - H).abs() < 1e-6);
        assert!((entropy(&[0.0; 5]) - 5.0_f32.ln()).abs() < 1e-6);
        // Huge logits neither overflow nor lose the distribution.
        assert!((log_prob(&[1000.0, 1000.0], 0) + 2.0_f32.ln()).abs() < 1e-6);
        assert!(entropy(&[1e4, 0.0, -1e4]).abs() < 1e-6);
    }

    #[test]
    fn gradients_match_hand_values_and_finite_differences() {
        let mut g = [0.0; 3];
        grad_log_prob(&Z, 1, &mut g);
        let expect = [-P[0], 1.0 - P[1], -P[2]];
        for (a, e) in g.iter().zip(expect) {
            assert!((f64::from(*a) - e).abs() < 1e-6);
        }
        let z = [0.3_f32, -1.2, 2.0, 0.7];
        for action in 0..4 {
            let mut g = [0.0; 4];
            grad_log_prob(&z, action, &mut g);
            for j in 0..4 {
                let fd = central(|v| reference_log_softmax(v)[action], &z, j);
                assert!(
                    (f64::from(g[j]) - fd).abs() < 1e-5,
                    "logp grad a={action} j={j}"
                );
            }
        }
        let mut g = [0.0; 4];
        grad_entropy(&z, &mut g);
        for j in 0..4 {
            let fd = central(reference_entropy, &z, j);
            assert!(
                (f64::from(g[j]) - fd).abs() < 1e-5,
                "entropy grad j={j}: {} vs {fd}",
                g[j]
            );
        }
        // Hand value: dH/dz_j = -p_j (ln p_j + H) at Z.
        let mut g = [0.0; 3];
        grad_entropy(&Z, &mut g);
        for j in 0..3 {
            let e = -P[j] * (P[j].ln() + H);
            assert!((f64::from(g[j]) - e).abs() < 1e-6);
        }
    }

    /// With actions 1 and 3 of five masked, log-probs, entropy and sampling are those of the
    /// softmax over actions {0, 2, 4} (hand values from python3, float64), and the gradients
    /// are 0 at the masked actions.
    #[test]
    fn one_pass_row_terms_agree_with_the_separate_functions() {
        let rows: [&[f32]; 4] = [
            &[0.3, -1.2, 2.0, 0.0, 0.7],
            &[5.0, 5.0, 5.0, 5.0, 5.0],
            &[40.0, -3.0, MASKED_LOGIT, 1.0, MASKED_LOGIT],
            &[-0.01, 0.02],
        ];
        for z in rows {
            for action in 0..z.len() {
                if z[action] == MASKED_LOGIT {
                    continue;
                }
                let (mut g, mut gh) = (vec![0.0; z.len()], vec![0.0; z.len()]);
                let (lp, h) = policy_row(z, action, &mut g, &mut gh);
                assert_eq!(lp.to_bits(), log_prob(z, action).to_bits(), "{z:?}");
                assert_eq!(h.to_bits(), entropy(z).to_bits(), "{z:?}");
                let (mut g_ref, mut gh_ref) = (vec![0.0; z.len()], vec![0.0; z.len()]);
                grad_log_prob(z, action, &mut g_ref);
                grad_entropy(z, &mut gh_ref);
                for j in 0..z.len() {
                    assert!((g[j] - g_ref[j]).abs() <= 1e-6, "{z:?} {j}");
                    assert!((gh[j] - gh_ref[j]).abs() <= 1e-6, "{z:?} {j}");
                }
            }
        }
    }

    #[test]
    fn masked_logits_give_the_distribution_over_available_actions() {
        let mut z = [1.0f32, 7.0, 2.0, -3.0, 0.5];
        mask_logits(&mut z, &[1, 0, 1, 0, 1]);
        assert_eq!(z[1], MASKED_LOGIT);
        assert_eq!(z[3], MASKED_LOGIT);
        // Available logits (1, 2, 0.5) are `Z`: the hand values above.
        for (j, p) in [(0usize, P[0]), (2, P[1]), (4, P[2])] {
            assert!(
                (f64::from(log_prob(&z, j)) - p.ln()).abs() < 1e-6,
                "action {j}"
            );
        }
        assert!(log_prob(&z, 1) < -1e9 && log_prob(&z, 1).is_finite());
        assert!((f64::from(entropy(&z)) - H).abs() < 1e-6);
        let mut g = [0.0f32; 5];
        grad_log_prob(&z, 2, &mut g);
        assert_eq!((g[1], g[3]), (0.0, 0.0));
        grad_entropy(&z, &mut g);
        assert!(g.iter().all(|v| v.is_finite()));
        assert_eq!((g[1], g[3]), (0.0, 0.0));
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let mut counts = [0u32; 5];
        for _ in 0..20_000 {
            counts[sample(&z, &mut rng)] += 1;
        }
        assert_eq!((counts[1], counts[3]), (0, 0));
        let f = f64::from(counts[2]) / 20_000.0;
        assert!((f - P[1]).abs() < 0.02, "p(2) = {f}");
    }

    #[test]
    fn sampling_frequencies_follow_the_softmax() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let n = 60_000;
        let logits: Vec<f32> = Z.iter().copied().cycle().take(3 * n).collect();
        let mut actions = vec![0; n];
        sample_batch(&logits, 3, &mut rng, &mut actions);
        for a in 0..3 {
            let freq = actions.iter().filter(|&&x| x == a).count() as f64 / n as f64;
            // Standard error is below 0.002; 0.01 is five of them.
            assert!((freq - P[a]).abs() < 0.01, "action {a}: {freq} vs {}", P[a]);
        }
        // A masked-out action (−inf logit) is never drawn.
        for _ in 0..1000 {
            assert_ne!(sample(&[0.0, f32::NEG_INFINITY, 0.0], &mut rng), 1);
        }
    }
}
