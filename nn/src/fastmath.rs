//! Branch-free `exp` and `tanh` for f32 that the compiler vectorises.
//!
//! `f32::tanh` calls libm once per element and dominated the forward pass of the 64-unit hidden
//! layers (4096 x 64 values per batch). These versions use only multiplies, adds, one division
//! and integer bit manipulation, so a loop over a slice compiles to SIMD code.
//!
//! Derivation. `e^x = 2^n · e^r` with `n = round(x · log2 e)` and
//! `r = x - n ln 2 ∈ [-½ ln 2, ½ ln 2]`; `n ln 2` is subtracted in two parts (Cody–Waite: a
//! `LN2_HI` with few mantissa bits so `n · LN2_HI` is exact, then the remainder `LN2_LO`), so `r`
//! carries no rounding error from the reduction. `e^r` is its Taylor series to degree 6; the
//! remainder is at most `(½ ln 2)^7 / 7! ≈ 1.2e-7` relative, about one f32 ulp. `2^n` is built
//! directly in the exponent bits. The rounding uses the `1.5 · 2^23` trick: adding it to
//! `|y| < 2^22` leaves `round(y)` in the low mantissa bits, from where it is read as an integer
//! without a float-to-int conversion.
//!
//! `tanh(x) = (e^{2x} - 1) / (e^{2x} + 1)`. For `|x| ≥ 9`, `1 - tanh(|x|) < 3e-8`, so inputs are
//! clamped to `[-9, 9]` first (which also keeps `e^{2x}` far from overflow). A relative error `δ`
//! of `e^{2x}` becomes an absolute tanh error below `δ / 2` (`d tanh / d ln e^{2x} ≤ ½`); near 0
//! the subtraction `e^{2x} - 1` costs about one ulp of 1, i.e. at most ~1.2e-7 absolute.

/// Rounding constant `1.5 · 2^23`: `y + ROUND_MAGIC` has `round(y)` in its low mantissa bits.
const ROUND_MAGIC: f32 = 12_582_912.0;
/// Bit pattern of `ROUND_MAGIC`.
const ROUND_MAGIC_BITS: u32 = 0x4B40_0000;
/// `|x|` beyond which f32 `tanh(x)` is `±1` to within 3e-8.
const TANH_CLAMP: f32 = 9.0;
/// Input range of [`exp`] whose `n = round(x log2 e)` keeps `2^n` a normal f32 (`n ∈ [-126, 127]`).
const EXP_MIN: f32 = -87.0;
const EXP_MAX: f32 = 88.0;
/// `ln 2 = LN2_HI + LN2_LO`; `LN2_HI = 355 / 512` has 9 significant bits, so `n · LN2_HI` is exact.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;

/// `1 / k!` for k = 2..=6 (Taylor coefficients of `e^r`).
const C2: f32 = 1.0 / 2.0;
const C3: f32 = 1.0 / 6.0;
const C4: f32 = 1.0 / 24.0;
const C5: f32 = 1.0 / 120.0;
const C6: f32 = 1.0 / 720.0;

/// `e^x` for `x ∈ [-87, 88]` (inputs outside are clamped to that range), relative error ~2e-7.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    // Comparisons instead of f32::min/max: they lower to plain SIMD min/max (a NaN input passes
    // through and yields NaN).
    let x = if x < EXP_MIN { EXP_MIN } else { x };
    let x = if x > EXP_MAX { EXP_MAX } else { x };
    exp_in_range::<false>(x)
}

/// `a · b + c`, as one fused multiply-add (one rounding) when `FMA`, else a multiply and an add.
/// Only code compiled with the `fma` target feature may pass `FMA = true`: elsewhere
/// `f32::mul_add` is a slow library call.
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// [`exp`] without the clamp, for callers whose `x` is already inside `[-87, 88]`.
#[inline(always)]
fn exp_in_range<const FMA: bool>(x: f32) -> f32 {
    let t = madd::<FMA>(x, std::f32::consts::LOG2_E, ROUND_MAGIC);
    let n_f = t - ROUND_MAGIC;
    let r = madd::<FMA>(-n_f, LN2_LO, madd::<FMA>(-n_f, LN2_HI, x));
    let n = t.to_bits().wrapping_sub(ROUND_MAGIC_BITS) as i32;
    let p = madd::<FMA>(C6, r, C5);
    let p = madd::<FMA>(p, r, C4);
    let p = madd::<FMA>(p, r, C3);
    let p = madd::<FMA>(p, r, C2);
    let p = madd::<FMA>(p, r, 1.0);
    let p = madd::<FMA>(p, r, 1.0);
    // Biased exponent n + 127 ∈ [1, 254] for the clamped range: a normal power of two.
    let scale = f32::from_bits((n.wrapping_add(127) as u32) << 23);
    p * scale
}

/// Hyperbolic tangent, absolute error below 2e-7 over all of f32 (NaN maps to NaN).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    tanh_with::<false>(x)
}

/// [`tanh`], with fused multiply-adds when `FMA` (see [`madd`]).
#[inline(always)]
pub(crate) fn tanh_with<const FMA: bool>(x: f32) -> f32 {
    let x = if x < -TANH_CLAMP { -TANH_CLAMP } else { x };
    let x = if x > TANH_CLAMP { TANH_CLAMP } else { x };
    // |2x| <= 18, well inside exp's range.
    let e = exp_in_range::<FMA>(2.0 * x);
    (e - 1.0) / (e + 1.0)
}

/// Applies [`tanh`] to every element in place, with the widest SIMD the CPU offers.
///
/// The build targets baseline x86-64 (SSE2, 4 lanes); on CPUs with AVX2 + FMA or AVX-512 the same
/// loop compiled for 8 or 16 lanes with fused multiply-adds is chosen at run time (AVX-512 only
/// when the compiler is Rust 1.89 or newer, see `build.rs`). The fused variants round differently
/// from [`tanh`] in the last bit or so; every variant stays within 2e-7 of the exact value.
pub fn tanh_in_place(values: &mut [f32]) {
    #[cfg(all(target_arch = "x86_64", pegmarl_avx512))]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX-512F and FMA, checked just above.
            return unsafe { simd::tanh_in_place_avx512(values) };
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            return unsafe { simd::tanh_in_place_avx2(values) };
        }
    }
    tanh_in_place_portable::<false>(values);
}

/// The loop every variant of [`tanh_in_place`] compiles.
#[inline(always)]
fn tanh_in_place_portable<const FMA: bool>(values: &mut [f32]) {
    for v in values {
        *v = tanh_with::<FMA>(*v);
    }
}

/// The tanh loop compiled for wider vector instruction sets, with fused multiply-adds.
#[cfg(target_arch = "x86_64")]
mod simd {
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn tanh_in_place_avx2(values: &mut [f32]) {
        super::tanh_in_place_portable::<true>(values);
    }

    /// # Safety
    /// The CPU must support AVX-512F and FMA.
    #[cfg(pegmarl_avx512)]
    #[target_feature(enable = "avx512f,fma")]
    pub(super) unsafe fn tanh_in_place_avx512(values: &mut [f32]) {
        super::tanh_in_place_portable::<true>(values);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every 1e-4 over [-12, 12] plus the extremes of f32.
    fn grid() -> impl Iterator<Item = f32> {
        (-120_000..=120_000).map(|i| i as f32 * 1e-4).chain([
            f32::MAX,
            -f32::MAX,
            1e30,
            -1e30,
            88.0,
            -88.0,
            1e-30,
            -1e-30,
            0.0,
            -0.0,
        ])
    }

    #[test]
    fn tanh_matches_std_within_2e_7_on_a_dense_grid() {
        let mut worst = (0.0_f64, 0.0_f32);
        for x in grid() {
            let err = (f64::from(tanh(x)) - f64::from(x).tanh()).abs();
            if err > worst.0 {
                worst = (err, x);
            }
        }
        assert!(
            worst.0 < 2e-7,
            "max abs error {} at x = {}",
            worst.0,
            worst.1
        );
    }

    #[test]
    fn tanh_in_place_is_accurate_and_saturates() {
        let mut xs: Vec<f32> = grid().collect();
        let expect: Vec<f32> = xs.iter().map(|&x| tanh(x)).collect();
        tanh_in_place(&mut xs);
        // The portable loop is the scalar function; the dispatched (fused multiply-add) loop
        // rounds differently but is as accurate.
        let mut ys: Vec<f32> = grid().collect();
        tanh_in_place_portable::<false>(&mut ys);
        assert_eq!(ys, expect);
        for (x, got) in grid().zip(&xs) {
            let err = (f64::from(*got) - f64::from(x).tanh()).abs();
            assert!(err < 2e-7, "dispatched tanh({x}) off by {err}");
        }
        assert_eq!(tanh(1e30), 1.0);
        assert_eq!(tanh(-1e30), -1.0);
        assert!(tanh(0.5) > 0.0 && tanh(-0.5) < 0.0);
        assert!(tanh(f32::NAN).is_nan());
    }

    #[test]
    fn exp_relative_error_is_below_3e_7() {
        let mut worst = 0.0_f64;
        let mut worst_x = 0.0_f32;
        // Strictly inside the clamp range [-87, 88] (i · 1e-3 rounds outward at the ends).
        for i in -86_999..=87_999 {
            let x = i as f32 * 1e-3;
            let reference = f64::from(x).exp();
            let err = ((f64::from(exp(x)) - reference) / reference).abs();
            if err > worst {
                worst = err;
                worst_x = x;
            }
        }
        assert!(worst < 3e-7, "max relative error {worst} at {worst_x}");
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-1e30), exp(-87.0));
        assert!(exp(f32::NAN).is_nan());
    }
}
