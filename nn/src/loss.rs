//! Binary cross-entropy on logits (the discriminators' loss) and the logistic function.

/// Logistic function `1 / (1 + e^{-x})`, without overflow for large `|x|`.
pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// Mean binary cross-entropy between `sigmoid(logits)` and `labels` (in `[0, 1]`); writes
/// `d loss / d logit = (sigmoid(z) - y) / n` into `grad`.
///
/// Per element `max(z, 0) - z·y + ln(1 + e^{-|z|})`, which equals
/// `-y ln σ(z) - (1-y) ln(1-σ(z))` and never overflows or takes the log of 0. An empty batch has
/// loss 0.
///
/// # Panics
/// If the three slices differ in length.
pub fn bce_with_logits(logits: &[f32], labels: &[f32], grad: &mut [f32]) -> f32 {
    assert_eq!(logits.len(), labels.len(), "bce_with_logits: labels length");
    assert_eq!(logits.len(), grad.len(), "bce_with_logits: grad length");
    if logits.is_empty() {
        return 0.0;
    }
    let inv_n = 1.0 / logits.len() as f32;
    let mut total = 0.0_f64;
    for ((&z, &y), g) in logits.iter().zip(labels).zip(grad.iter_mut()) {
        total += f64::from(z.max(0.0) - z * y + (-z.abs()).exp().ln_1p());
        *g = (sigmoid(z) - y) * inv_n;
    }
    (total / logits.len() as f64) as f32
}

#[cfg(test)]
// Finite-difference checks perturb coordinate j of several arrays at once: indexing reads best.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    fn reference_loss(z: f64, y: f64) -> f64 {
        let s = 1.0 / (1.0 + (-z).exp());
        -(y * s.ln() + (1.0 - y) * (1.0 - s).ln())
    }

    #[test]
    fn sigmoid_hand_values_and_extremes() {
        assert_eq!(sigmoid(0.0), 0.5);
        // 1 / (1 + e^-2) = 0.8807970779778823
        assert!((sigmoid(2.0) - 0.880_797_1).abs() < 1e-7);
        assert!((sigmoid(-2.0) - 0.119_202_92).abs() < 1e-7);
        assert_eq!(sigmoid(200.0), 1.0);
        assert_eq!(sigmoid(-200.0), 0.0);
    }

    #[test]
    fn bce_matches_hand_values_and_finite_differences() {
        // By hand: z = 0, y = 1 -> ln 2 = 0.693147; z = 2, y = 0 -> 2 + ln(1 + e^-2) = 2.126928;
        // z = -1, y = 0.25 -> 0.25·1.313262 + 0.75·0.313262 = 0.563262. Mean = 1.127779.
        let logits = [0.0_f32, 2.0, -1.0];
        let labels = [1.0_f32, 0.0, 0.25];
        let mut grad = [0.0; 3];
        let loss = bce_with_logits(&logits, &labels, &mut grad);
        let mean = (std::f32::consts::LN_2 + 2.126_928 + 0.563_261_7) / 3.0;
        assert!((loss - mean).abs() < 1e-6, "{loss} vs {mean}");
        // (σ(z) - y) / 3
        let expect = [
            (0.5 - 1.0) / 3.0,
            0.880_797_1 / 3.0,
            (0.268_941_4 - 0.25) / 3.0,
        ];
        for (g, e) in grad.iter().zip(expect) {
            assert!((g - e).abs() < 1e-7, "{g} vs {e}");
        }
        // Central differences of the f64 reference loss.
        let h = 1e-6;
        for i in 0..3 {
            let f = |dz: f64| -> f64 {
                (0..3)
                    .map(|j| {
                        let z = f64::from(logits[j]) + if i == j { dz } else { 0.0 };
                        reference_loss(z, f64::from(labels[j]))
                    })
                    .sum::<f64>()
                    / 3.0
            };
            let fd = (f(h) - f(-h)) / (2.0 * h);
            assert!(
                (f64::from(grad[i]) - fd).abs() < 1e-6,
                "grad[{i}] {} vs fd {fd}",
                grad[i]
            );
        }
    }

    #[test]
    fn bce_is_finite_for_huge_logits() {
        let mut grad = [0.0; 4];
        let loss = bce_with_logits(&[1e4, -1e4, 1e4, -1e4], &[1.0, 0.0, 0.0, 1.0], &mut grad);
        // Two confident-correct (loss 0), two confident-wrong (loss 1e4 each): mean 5e3.
        assert!((loss - 5e3).abs() < 1e-2, "{loss}");
        assert_eq!(grad, [0.0, 0.0, 0.25, -0.25]);
        assert_eq!(bce_with_logits(&[], &[], &mut []), 0.0);
    }
}
