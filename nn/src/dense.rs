//! Batched matrix-vector products for narrow layers, with bias and activation fused in.
//!
//! For the networks here (8 → 64 → 5, 9 → 64 → 64 → 1) a general GEMM spends most of its time
//! packing operands and on tiles that are mostly padding (5 or 1 output rows in a 16 x 16 tile,
//! 8 inputs of depth). Instead every sample column is handled on its own while it sits in L1:
//! `z_j = act(A x_j + b)`, vectorised along the output when the layer is wide (sum of scaled
//! columns of `A`) and along the input when it is narrow (one 8-lane dot product per output row,
//! all rows sharing each load of `x_j`). Layers that are large in both directions (64 x 64) and
//! the weight-gradient product `δ Xᵀ`, which sums over the batch, stay real GEMMs.
//!
//! The loops are compiled for baseline SSE2, AVX2 + FMA and (with Rust 1.89 or newer, see
//! `build.rs`) AVX-512, picked at run time. The SIMD variants use fused multiply-adds in the wide
//! layers and in tanh, so they round slightly differently from the baseline one; the narrow
//! kernels perform the same operations in the same order everywhere (lane-wise products and sums,
//! and a fixed reduction tree that the AVX2 horizontal adds reproduce).

use super::Activation;
use super::fastmath::{self, madd};
use super::gemm::{MatMut, MatRef, gemm};

/// Layers with at least this many outputs are vectorised along the output; narrower ones (at
/// most `WIDE_OUTPUTS - 1` rows) along the input.
const WIDE_OUTPUTS: usize = 8;
/// Layers with at least this many inputs and outputs (the discriminator's 64 x 64) go through
/// GEMM: there matrixmultiply's register-blocked FMA kernels beat the per-sample loops.
const GEMM_MIN: usize = 16;
/// Lanes of each dot-product accumulator (one AVX2 register).
const LANES: usize = 8;

/// Shape and operands of one batched product `z_j = act(A x_j + b)`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Product<'a> {
    /// `A` column-major, `rows x cols` (column `c` = weights from input `c`).
    pub a: &'a [f32],
    /// `Aᵀ` column-major (`cols x rows`), i.e. row `r` of `A` contiguous. Read only for narrow
    /// layers (see [`needs_transpose`]); may be empty otherwise.
    pub a_t: &'a [f32],
    /// Outputs per sample.
    pub rows: usize,
    /// Inputs per sample.
    pub cols: usize,
    /// Bias added to every output column, or `None`.
    pub bias: Option<&'a [f32]>,
    /// Activation applied after the bias, or `None` (linear).
    pub activation: Option<Activation>,
}

/// Whether [`apply`] reads `a_t` for a layer with this many outputs.
pub(crate) fn needs_transpose(rows: usize) -> bool {
    rows < WIDE_OUTPUTS
}

/// Writes `Aᵀ` (column-major `cols x rows`) of the column-major `rows x cols` matrix `a`.
pub(crate) fn transpose_into(a: &[f32], rows: usize, cols: usize, out: &mut [f32]) {
    for c in 0..cols {
        for r in 0..rows {
            out[r * cols + c] = a[c * rows + r];
        }
    }
}

/// `z[:, j] = act(A · x[:, j] + b)` for every sample column `j` (`x` is `cols x batch`, `z` is
/// `rows x batch`, both column-major).
///
/// # Panics
/// If a slice is too short for the shapes.
pub(crate) fn apply(p: &Product<'_>, x: &[f32], z: &mut [f32]) {
    assert_eq!(p.a.len(), p.rows * p.cols, "dense: A length");
    if needs_transpose(p.rows) {
        assert_eq!(p.a_t.len(), p.rows * p.cols, "dense: Aᵀ length");
    }
    if let Some(b) = p.bias {
        assert_eq!(b.len(), p.rows, "dense: bias length");
    }
    assert!(p.rows > 0 && p.cols > 0, "dense: empty layer");
    assert_eq!(
        x.len() / p.cols,
        z.len() / p.rows,
        "dense: batch sizes differ"
    );
    if p.rows >= GEMM_MIN && p.cols >= GEMM_MIN {
        return apply_gemm(p, x, z);
    }
    #[cfg(all(target_arch = "x86_64", pegmarl_avx512))]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX-512F and FMA, checked just above.
            return unsafe { simd::apply_avx512(p, x, z) };
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            return unsafe { simd::apply_avx2(p, x, z) };
        }
    }
    apply_portable(p, x, z);
}

/// `grad_w += Σ_j δ_j x_jᵀ` (the weight gradient of a layer): `delta` is `rows x batch`, `x` is
/// `cols x batch`, `grad_w` is `rows x cols`, all column-major. `scratch` (at least `rows * cols`)
/// holds the transposed sum for narrow layers.
///
/// Large layers use GEMM. Otherwise each sample adds its outer product while the whole gradient
/// sits in L1, vectorised along the longer of the two vectors: along `δ_j` into the columns of
/// `grad_w` for wide layers, along `x_j` into the columns of `grad_wᵀ` for narrow ones.
///
/// # Panics
/// If a slice is too short for the shapes.
pub(crate) fn accumulate_outer(
    delta: &[f32],
    x: &[f32],
    rows: usize,
    cols: usize,
    grad_w: &mut [f32],
    scratch: &mut [f32],
) {
    assert!(rows > 0 && cols > 0, "dense: empty layer");
    let batch = delta.len() / rows;
    assert_eq!(x.len() / cols, batch, "dense: batch sizes differ");
    assert_eq!(grad_w.len(), rows * cols, "dense: gradient length");
    if rows >= GEMM_MIN && cols >= GEMM_MIN {
        gemm(
            1.0,
            MatRef::col_major(delta, rows, batch),
            MatRef::col_major(x, cols, batch).t(),
            1.0,
            MatMut::col_major(grad_w, rows, cols),
        );
        return;
    }
    let scratch = &mut scratch[..rows * cols];
    #[cfg(all(target_arch = "x86_64", pegmarl_avx512))]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX-512F and FMA, checked just above.
            return unsafe { simd::outer_avx512(delta, x, rows, cols, grad_w, scratch) };
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            return unsafe { simd::outer_avx2(delta, x, rows, cols, grad_w, scratch) };
        }
    }
    outer_with::<false>(delta, x, rows, cols, grad_w, scratch);
}

/// The sample loop of [`accumulate_outer`] for layers below the GEMM size.
#[inline(always)]
fn outer_with<const FMA: bool>(
    delta: &[f32],
    x: &[f32],
    rows: usize,
    cols: usize,
    grad_w: &mut [f32],
    scratch: &mut [f32],
) {
    if needs_transpose(rows) {
        // Sum into grad_wᵀ (cols x rows): column r gathers x_j scaled by δ_j[r].
        scratch.fill(0.0);
        for (dj, xj) in delta.chunks_exact(rows).zip(x.chunks_exact(cols)) {
            for (r, &d) in dj.iter().enumerate() {
                let column = &mut scratch[r * cols..(r + 1) * cols];
                for (g, &v) in column.iter_mut().zip(xj) {
                    *g = madd::<FMA>(v, d, *g);
                }
            }
        }
        for c in 0..cols {
            for r in 0..rows {
                grad_w[c * rows + r] += scratch[r * cols + c];
            }
        }
    } else {
        for (dj, xj) in delta.chunks_exact(rows).zip(x.chunks_exact(cols)) {
            for (c, &v) in xj.iter().enumerate() {
                let column = &mut grad_w[c * rows..(c + 1) * rows];
                for (g, &d) in column.iter_mut().zip(dj) {
                    *g = madd::<FMA>(d, v, *g);
                }
            }
        }
    }
}

/// Large layers: `Z = A X + b 1ᵀ` as one GEMM over the batch, then the activation in place.
fn apply_gemm(p: &Product<'_>, x: &[f32], z: &mut [f32]) {
    let batch = x.len() / p.cols;
    let z = &mut z[..p.rows * batch];
    let beta = match p.bias {
        Some(b) => {
            for column in z.chunks_exact_mut(p.rows) {
                column.copy_from_slice(b);
            }
            1.0
        }
        None => 0.0,
    };
    gemm(
        1.0,
        MatRef::col_major(p.a, p.rows, p.cols),
        MatRef::col_major(&x[..p.cols * batch], p.cols, batch),
        beta,
        MatMut::col_major(z, p.rows, batch),
    );
    match p.activation {
        None => {}
        Some(Activation::Tanh) => fastmath::tanh_in_place(z),
        Some(Activation::Relu) => z
            .iter_mut()
            .for_each(|v| *v = if *v > 0.0 { *v } else { 0.0 }),
    }
}

/// Calls `$kernel::<R>(args…)` with the const `R` equal to the runtime row count (1 to 7), so each
/// narrow kernel is compiled with its accumulators unrolled for that many rows.
macro_rules! by_rows {
    ($rows:expr, $kernel:ident, $($arg:expr),*) => {
        match $rows {
            1 => $kernel::<1>($($arg),*),
            2 => $kernel::<2>($($arg),*),
            3 => $kernel::<3>($($arg),*),
            4 => $kernel::<4>($($arg),*),
            5 => $kernel::<5>($($arg),*),
            6 => $kernel::<6>($($arg),*),
            7 => $kernel::<7>($($arg),*),
            _ => unreachable!("narrow layers have 1 to 7 rows"),
        }
    };
}

#[inline(always)]
fn apply_portable(p: &Product<'_>, x: &[f32], z: &mut [f32]) {
    apply_with::<false>(p, x, z, |rows, a_t, cols, xj, out| {
        by_rows!(rows, narrow_portable, a_t, cols, xj, out)
    });
}

/// The sample loop shared by every instruction set; `narrow(rows, a_t, cols, x_j, z_j)` computes
/// a narrow layer's products for one sample.
#[inline(always)]
fn apply_with<const FMA: bool>(
    p: &Product<'_>,
    x: &[f32],
    z: &mut [f32],
    narrow: impl Fn(usize, &[f32], usize, &[f32], &mut [f32]),
) {
    let (rows, cols) = (p.rows, p.cols);
    for (xj, zj) in x.chunks_exact(cols).zip(z.chunks_exact_mut(rows)) {
        if needs_transpose(rows) {
            narrow(rows, p.a_t, cols, xj, zj);
            if let Some(b) = p.bias {
                for (o, b) in zj.iter_mut().zip(b) {
                    *o += b;
                }
            }
        } else {
            wide_column::<FMA>(p.a, rows, cols, p.bias, xj, zj);
        }
        match p.activation {
            None => {}
            Some(Activation::Tanh) => zj
                .iter_mut()
                .for_each(|v| *v = fastmath::tanh_with::<FMA>(*v)),
            Some(Activation::Relu) => zj
                .iter_mut()
                .for_each(|v| *v = if *v > 0.0 { *v } else { 0.0 }),
        }
    }
}

/// `z_j = b + Σ_c A[:, c] x_j[c]` for a wide layer, four columns of `A` per pass over `z_j`; the
/// first pass also adds the bias, so `z_j` is written without being cleared first.
#[inline(always)]
fn wide_column<const FMA: bool>(
    a: &[f32],
    rows: usize,
    cols: usize,
    bias: Option<&[f32]>,
    xj: &[f32],
    zj: &mut [f32],
) {
    match bias {
        Some(b) => {
            let b = &b[..rows];
            wide_column_from::<FMA>(a, rows, cols, |i| b[i], xj, zj);
        }
        None => wide_column_from::<FMA>(a, rows, cols, |_| 0.0, xj, zj),
    }
}

/// [`wide_column`] with the initial value of output `i` given by `init(i)`. Index loops over
/// slices cut to exactly `rows` let the compiler drop bounds checks and vectorise.
#[inline(always)]
fn wide_column_from<const FMA: bool>(
    a: &[f32],
    rows: usize,
    cols: usize,
    init: impl Fn(usize) -> f32,
    xj: &[f32],
    zj: &mut [f32],
) {
    let zj = &mut zj[..rows];
    let column = |c: usize| &a[c * rows..(c + 1) * rows];
    let blocks = cols / 4;
    if blocks == 0 {
        for (i, o) in zj.iter_mut().enumerate() {
            *o = init(i);
        }
    }
    for block in 0..blocks {
        let c = 4 * block;
        let (a0, a1, a2, a3) = (column(c), column(c + 1), column(c + 2), column(c + 3));
        let (x0, x1, x2, x3) = (xj[c], xj[c + 1], xj[c + 2], xj[c + 3]);
        if block == 0 {
            for i in 0..rows {
                zj[i] = if FMA {
                    madd::<true>(
                        a3[i],
                        x3,
                        madd::<true>(
                            a2[i],
                            x2,
                            madd::<true>(a1[i], x1, madd::<true>(a0[i], x0, init(i))),
                        ),
                    )
                } else {
                    init(i) + ((a0[i] * x0 + a1[i] * x1) + (a2[i] * x2 + a3[i] * x3))
                };
            }
        } else {
            for i in 0..rows {
                zj[i] = if FMA {
                    madd::<true>(
                        a3[i],
                        x3,
                        madd::<true>(
                            a2[i],
                            x2,
                            madd::<true>(a1[i], x1, madd::<true>(a0[i], x0, zj[i])),
                        ),
                    )
                } else {
                    zj[i] + ((a0[i] * x0 + a1[i] * x1) + (a2[i] * x2 + a3[i] * x3))
                };
            }
        }
    }
    for (c, &xc) in xj.iter().enumerate().take(cols).skip(blocks * 4) {
        let ac = column(c);
        for i in 0..rows {
            zj[i] = madd::<FMA>(ac[i], xc, zj[i]);
        }
    }
}

/// The reduction tree of an 8-lane accumulator; `_mm256_hadd_ps` twice, then adding the two
/// 128-bit halves, produces exactly this.
#[inline(always)]
fn reduce8(a: &[f32; LANES]) -> f32 {
    ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
}

/// Products of the last `cols % 8` inputs, summed in order.
#[inline(always)]
fn tail_dot(a_row: &[f32], xj: &[f32], from: usize) -> f32 {
    let mut t = 0.0;
    for (a, x) in a_row[from..].iter().zip(&xj[from..]) {
        t += a * x;
    }
    t
}

/// Portable narrow kernel: per row an 8-lane accumulator over chunks of 8 inputs, then
/// [`reduce8`], then the tail.
#[inline(always)]
fn narrow_portable<const R: usize>(a_t: &[f32], cols: usize, xj: &[f32], out: &mut [f32]) {
    assert_eq!(out.len(), R, "narrow kernel: output rows");
    let n = cols / LANES * LANES;
    let mut acc = [[0.0_f32; LANES]; R];
    for k in (0..n).step_by(LANES) {
        let xk = &xj[k..k + LANES];
        for (r, acc_r) in acc.iter_mut().enumerate() {
            let ak = &a_t[r * cols + k..r * cols + k + LANES];
            for i in 0..LANES {
                acc_r[i] += ak[i] * xk[i];
            }
        }
    }
    for (r, o) in out.iter_mut().enumerate() {
        *o = reduce8(&acc[r]) + tail_dot(&a_t[r * cols..(r + 1) * cols], xj, n);
    }
}

/// The loops compiled for AVX2 and AVX-512. The compiler turns small accumulator arrays into pairs of floats
/// rather than vectors, so the narrow kernel uses intrinsics; it keeps the portable kernel's lanes
/// and reduction tree exactly.
#[cfg(target_arch = "x86_64")]
mod simd {
    use super::{LANES, Product, apply_with, tail_dot};
    use std::arch::x86_64::{
        __m256, _mm_add_ps, _mm_storeu_ps, _mm256_add_ps, _mm256_castps256_ps128,
        _mm256_extractf128_ps, _mm256_hadd_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_setzero_ps,
    };

    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn outer_avx2(
        delta: &[f32],
        x: &[f32],
        rows: usize,
        cols: usize,
        grad_w: &mut [f32],
        scratch: &mut [f32],
    ) {
        super::outer_with::<true>(delta, x, rows, cols, grad_w, scratch);
    }

    /// # Safety
    /// The CPU must support AVX-512F and FMA.
    #[cfg(pegmarl_avx512)]
    #[target_feature(enable = "avx512f,fma")]
    pub(super) unsafe fn outer_avx512(
        delta: &[f32],
        x: &[f32],
        rows: usize,
        cols: usize,
        grad_w: &mut [f32],
        scratch: &mut [f32],
    ) {
        super::outer_with::<true>(delta, x, rows, cols, grad_w, scratch);
    }

    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn apply_avx2(p: &Product<'_>, x: &[f32], z: &mut [f32]) {
        apply_with::<true>(p, x, z, |rows, a_t, cols, xj, out| {
            // SAFETY: this runs inside `apply_avx2`, whose precondition is AVX2.
            unsafe { by_rows!(rows, narrow_avx2, a_t, cols, xj, out) }
        });
    }

    /// The same loops with 16-lane AVX-512 for the wide layers and tanh; the narrow kernel stays
    /// the AVX2 one (AVX-512F implies AVX2), so the per-sample paths give bit-identical results
    /// on AVX2 and AVX-512 machines (the GEMM path follows matrixmultiply's own kernels).
    ///
    /// # Safety
    /// The CPU must support AVX-512F and FMA.
    #[cfg(pegmarl_avx512)]
    #[target_feature(enable = "avx512f,fma")]
    pub(super) unsafe fn apply_avx512(p: &Product<'_>, x: &[f32], z: &mut [f32]) {
        apply_with::<true>(p, x, z, |rows, a_t, cols, xj, out| {
            // SAFETY: AVX-512F (this function's precondition) includes AVX2.
            unsafe { by_rows!(rows, narrow_avx2, a_t, cols, xj, out) }
        });
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn narrow_avx2<const R: usize>(a_t: &[f32], cols: usize, xj: &[f32], out: &mut [f32]) {
        let n = cols / LANES * LANES;
        assert!(a_t.len() >= R * cols && xj.len() >= cols && out.len() == R);
        let mut sums = [0.0_f32; 8];
        // SAFETY: every load reads 8 floats at k < n <= cols from `xj` or from row r < R of
        // `a_t` (r * cols + k + 8 <= R * cols), inside the slices (asserted above); the stores
        // write 4 floats each into the 8 of `sums`; the CPU has AVX2 (precondition).
        unsafe {
            let mut acc = [_mm256_setzero_ps(); 8];
            let mut k = 0;
            while k < n {
                let xk = _mm256_loadu_ps(xj.as_ptr().add(k));
                for (r, acc_r) in acc.iter_mut().enumerate().take(R) {
                    let ak = _mm256_loadu_ps(a_t.as_ptr().add(r * cols + k));
                    *acc_r = _mm256_add_ps(*acc_r, _mm256_mul_ps(ak, xk));
                }
                k += LANES;
            }
            // Lanes [r0: (0+1), (2+3); r1: ...] per 128-bit half, then across rows.
            let h01: __m256 = _mm256_hadd_ps(acc[0], acc[1]);
            let h23 = _mm256_hadd_ps(acc[2], acc[3]);
            let h45 = _mm256_hadd_ps(acc[4], acc[5]);
            let h67 = _mm256_hadd_ps(acc[6], acc[7]);
            let q0123 = _mm256_hadd_ps(h01, h23);
            let q4567 = _mm256_hadd_ps(h45, h67);
            let s0123 = _mm_add_ps(
                _mm256_castps256_ps128(q0123),
                _mm256_extractf128_ps(q0123, 1),
            );
            let s4567 = _mm_add_ps(
                _mm256_castps256_ps128(q4567),
                _mm256_extractf128_ps(q4567, 1),
            );
            _mm_storeu_ps(sums.as_mut_ptr(), s0123);
            _mm_storeu_ps(sums.as_mut_ptr().add(4), s4567);
        }
        for (r, o) in out.iter_mut().enumerate() {
            *o = sums[r] + tail_dot(&a_t[r * cols..(r + 1) * cols], xj, n);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn reference(
        a: &[f32],
        rows: usize,
        cols: usize,
        b: &[f32],
        act: Option<Activation>,
        x: &[f32],
    ) -> Vec<f64> {
        x.chunks(cols)
            .flat_map(|xj| {
                (0..rows).map(move |r| {
                    let z = f64::from(b[r])
                        + (0..cols)
                            .map(|c| f64::from(a[c * rows + r]) * f64::from(xj[c]))
                            .sum::<f64>();
                    match act {
                        None => z,
                        Some(Activation::Tanh) => z.tanh(),
                        Some(Activation::Relu) => z.max(0.0),
                    }
                })
            })
            .collect()
    }

    #[test]
    fn wide_and_narrow_layers_match_an_f64_reference_and_the_portable_loop() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(21);
        // Narrow (dot form) and wide (column form), with and without column remainders.
        for &(rows, cols) in &[
            (1, 64),
            (16, 16),
            (64, 64),
            (20, 33),
            (7, 20),
            (4, 8),
            (6, 16),
            (5, 64),
            (3, 7),
            (64, 8),
            (64, 9),
            (17, 3),
            (8, 1),
            (2, 37),
        ] {
            for act in [None, Some(Activation::Tanh), Some(Activation::Relu)] {
                let batch = 11;
                let a: Vec<f32> = (0..rows * cols)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect();
                let b: Vec<f32> = (0..rows).map(|_| rng.random_range(-1.0..1.0)).collect();
                let x: Vec<f32> = (0..cols * batch)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect();
                let mut a_t = vec![0.0; rows * cols];
                transpose_into(&a, rows, cols, &mut a_t);
                let p = Product {
                    a: &a,
                    a_t: &a_t,
                    rows,
                    cols,
                    bias: Some(&b),
                    activation: act,
                };
                let mut z = vec![f32::NAN; rows * batch];
                apply(&p, &x, &mut z);
                for (got, want) in z.iter().zip(reference(&a, rows, cols, &b, act, &x)) {
                    assert!(
                        (f64::from(*got) - want).abs() < 1e-5,
                        "{rows}x{cols} {act:?}: {got} vs {want}"
                    );
                }
                // Narrow kernels without tanh do the same operations in every variant; wide
                // layers and tanh use fused multiply-adds in the SIMD variants, and large layers
                // go through GEMM, so those only agree to rounding.
                let mut portable = vec![0.0; rows * batch];
                apply_portable(&p, &x, &mut portable);
                if needs_transpose(rows) && act != Some(Activation::Tanh) {
                    assert_eq!(
                        z, portable,
                        "{rows}x{cols}: narrow kernel differs from portable"
                    );
                } else {
                    for (a, b) in z.iter().zip(&portable) {
                        assert!((a - b).abs() < 1e-5, "{rows}x{cols} {act:?}: {a} vs {b}");
                    }
                }
            }
        }
    }

    #[test]
    fn outer_products_accumulate_onto_the_gradient() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(22);
        // Narrow (transposed scratch), wide (direct) and GEMM-sized layers.
        for &(rows, cols) in &[(5, 64), (1, 9), (64, 8), (9, 3), (16, 16), (64, 64)] {
            let batch = 13;
            let delta: Vec<f32> = (0..rows * batch)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let x: Vec<f32> = (0..cols * batch)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let start: Vec<f32> = (0..rows * cols)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let mut grad = start.clone();
            let mut scratch = vec![f32::NAN; rows * cols];
            accumulate_outer(&delta, &x, rows, cols, &mut grad, &mut scratch);
            for c in 0..cols {
                for r in 0..rows {
                    let want = f64::from(start[c * rows + r])
                        + (0..batch)
                            .map(|j| f64::from(delta[j * rows + r]) * f64::from(x[j * cols + c]))
                            .sum::<f64>();
                    let got = f64::from(grad[c * rows + r]);
                    assert!(
                        (got - want).abs() < 1e-5,
                        "{rows}x{cols} [{r},{c}]: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn without_bias_the_product_is_plain() {
        let a = [1.0, 2.0, 3.0, 4.0]; // 2 x 2 column-major: [[1, 3], [2, 4]]
        let mut a_t = [0.0; 4];
        transpose_into(&a, 2, 2, &mut a_t);
        assert_eq!(a_t, [1.0, 3.0, 2.0, 4.0]);
        let p = Product {
            a: &a,
            a_t: &a_t,
            rows: 2,
            cols: 2,
            bias: None,
            activation: None,
        };
        let mut z = [9.0; 4];
        apply(&p, &[1.0, 0.0, 0.5, -1.0], &mut z);
        assert_eq!(z, [1.0, 2.0, -2.5, -3.0]);
    }
}
