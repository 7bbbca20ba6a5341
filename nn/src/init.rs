//! Orthogonal weight initialisation (Saxe et al. 2014), as `torch.nn.init.orthogonal_`.

use nalgebra::DMatrix;
use rand::Rng;

/// One standard normal sample (Box–Muller; rand 0.9 has no normal distribution without
/// `rand_distr`).
fn standard_normal(rng: &mut impl Rng) -> f64 {
    // 1 - u lies in (0, 1], so the logarithm is finite.
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Fills `out` (column-major, `rows x cols`) with `gain` times a random matrix with orthonormal
/// columns (`rows ≥ cols`) or orthonormal rows (`rows < cols`).
///
/// Following torch: QR of a Gaussian matrix (of the tall orientation), with the columns of Q
/// multiplied by the signs of R's diagonal so the result is uniformly (Haar) distributed.
///
/// # Panics
/// If `out.len() != rows * cols`.
pub fn orthogonal(out: &mut [f32], rows: usize, cols: usize, gain: f32, rng: &mut impl Rng) {
    assert_eq!(out.len(), rows * cols, "orthogonal: buffer length");
    if rows == 0 || cols == 0 {
        return;
    }
    let tall = rows >= cols;
    let (big, small) = if tall { (rows, cols) } else { (cols, rows) };
    let gaussian = DMatrix::<f64>::from_fn(big, small, |_, _| standard_normal(rng));
    let qr = gaussian.qr();
    let mut q = qr.q();
    let r = qr.r();
    for j in 0..small {
        if r[(j, j)] < 0.0 {
            q.column_mut(j).neg_mut();
        }
    }
    let gain = f64::from(gain);
    for c in 0..cols {
        for row in 0..rows {
            let value = if tall { q[(row, c)] } else { q[(c, row)] };
            out[c * rows + row] = (gain * value) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// Max |(AᵀA or AAᵀ) - gain²·I| over the smaller Gram matrix.
    fn gram_error(w: &[f32], rows: usize, cols: usize, gain: f32) -> f64 {
        let a = DMatrix::<f64>::from_column_slice(
            rows,
            cols,
            &w.iter().map(|&x| f64::from(x)).collect::<Vec<_>>(),
        );
        let gram = if rows >= cols {
            a.transpose() * &a
        } else {
            &a * a.transpose()
        };
        let n = gram.nrows();
        let target = DMatrix::<f64>::identity(n, n) * f64::from(gain * gain);
        (gram - target).abs().max()
    }

    #[test]
    fn tall_wide_and_square_matrices_are_orthogonal_times_gain() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        for &(rows, cols, gain) in &[
            (64, 8, 2f32.sqrt()),
            (5, 64, 0.01),
            (64, 64, 1.0),
            (1, 64, 1.0),
        ] {
            let mut w = vec![0.0; rows * cols];
            orthogonal(&mut w, rows, cols, gain, &mut rng);
            let err = gram_error(&w, rows, cols, gain);
            assert!(
                err < 1e-5 * f64::from(gain * gain).max(1.0),
                "{rows}x{cols}: gram error {err}"
            );
            assert!(w.iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn same_seed_same_matrix_different_seed_different_matrix() {
        let draw = |seed| {
            let mut w = vec![0.0; 12];
            orthogonal(
                &mut w,
                4,
                3,
                1.0,
                &mut Xoshiro256PlusPlus::seed_from_u64(seed),
            );
            w
        };
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
    }
}
