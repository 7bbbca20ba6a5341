//! Global gradient-norm clipping, as `torch.nn.utils.clip_grad_norm_`.

/// Scales all gradient slices together so their global L2 norm is <= max_norm. Returns the norm
/// before clipping.
///
/// Like torch, the scale is `max_norm / (norm + 1e-6)` and only applied when below 1. A non-finite
/// norm leaves the gradients untouched; the caller sees it in the return value and should skip
/// the step.
pub fn clip_grad_norm(grads: &mut [&mut [f32]], max_norm: f32) -> f32 {
    let squared: f64 = grads
        .iter()
        .flat_map(|g| g.iter())
        .map(|&x| f64::from(x) * f64::from(x))
        .sum();
    let norm = squared.sqrt() as f32;
    if !norm.is_finite() {
        return norm;
    }
    let scale = max_norm / (norm + 1e-6);
    if scale < 1.0 {
        for g in grads.iter_mut() {
            g.iter_mut().for_each(|x| *x *= scale);
        }
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clips_jointly_and_reports_the_prior_norm() {
        // Global norm of (3, 4 | 12) is 13.
        let mut a = [3.0_f32, 4.0];
        let mut b = [12.0_f32];
        let norm = clip_grad_norm(&mut [&mut a, &mut b], 6.5);
        assert!((norm - 13.0).abs() < 1e-6);
        let scale = 6.5 / (13.0 + 1e-6);
        assert_eq!(a, [3.0 * scale, 4.0 * scale]);
        assert_eq!(b, [12.0 * scale]);
        let after = (a[0] * a[0] + a[1] * a[1] + b[0] * b[0]).sqrt();
        assert!(after <= 6.5);
    }

    #[test]
    fn leaves_small_and_non_finite_gradients_alone() {
        let mut a = [0.3_f32, 0.4];
        assert!((clip_grad_norm(&mut [&mut a], 1.0) - 0.5).abs() < 1e-7);
        assert_eq!(a, [0.3, 0.4]);
        let mut b = [f32::INFINITY, 1.0];
        assert!(clip_grad_norm(&mut [&mut b], 1.0).is_infinite());
        assert_eq!(b, [f32::INFINITY, 1.0]);
    }
}
