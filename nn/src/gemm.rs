//! Safe strided f32 matrix multiply over flat slices.
//!
//! nalgebra's `gemm` forwards to `matrixmultiply` only when every dimension exceeds 5 and otherwise
//! falls back to one matrix-vector product per column. Our output layers have 5 (policy logits) and
//! 1 (discriminator logit) rows, so the networks call `matrixmultiply` directly through this
//! wrapper, which checks every shape and slice length before the one `unsafe` call.

/// A read-only strided matrix over a slice (element `(r, c)` at `r * row_stride + c * col_stride`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct MatRef<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

/// A mutable strided matrix over a slice.
#[derive(Debug)]
pub(crate) struct MatMut<'a> {
    data: &'a mut [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

/// Smallest slice length that holds every element of a strided `rows x cols` matrix.
fn span(rows: usize, cols: usize, row_stride: usize, col_stride: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * row_stride + (cols - 1) * col_stride + 1
    }
}

impl<'a> MatRef<'a> {
    /// Column-major `rows x cols` view of the first `rows * cols` elements of `data`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows * cols`.
    pub(crate) fn col_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        assert!(
            data.len() >= rows * cols,
            "matrix view needs {} elements, slice has {}",
            rows * cols,
            data.len()
        );
        MatRef {
            data,
            rows,
            cols,
            row_stride: 1,
            col_stride: rows,
        }
    }

    /// The transpose, as a view of the same memory.
    pub(crate) fn t(self) -> Self {
        MatRef {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
        }
    }
}

impl<'a> MatMut<'a> {
    /// Column-major `rows x cols` mutable view of the first `rows * cols` elements of `data`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows * cols`.
    pub(crate) fn col_major(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        assert!(
            data.len() >= rows * cols,
            "matrix view needs {} elements, slice has {}",
            rows * cols,
            data.len()
        );
        MatMut {
            data,
            rows,
            cols,
            row_stride: 1,
            col_stride: rows,
        }
    }
}

/// `c ← alpha · a · b + beta · c`. With `beta == 0` the old contents of `c` are never read.
///
/// # Panics
/// If the shapes do not chain (`a: m x k`, `b: k x n`, `c: m x n`).
pub(crate) fn gemm(alpha: f32, a: MatRef<'_>, b: MatRef<'_>, beta: f32, c: MatMut<'_>) {
    assert_eq!(a.cols, b.rows, "gemm: inner dimensions differ");
    assert_eq!(
        (c.rows, c.cols),
        (a.rows, b.cols),
        "gemm: output shape differs"
    );
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        // An empty sum: c ← beta · c (and beta == 0 must not read c).
        for r in 0..m {
            for col in 0..n {
                let e = &mut c.data[r * c.row_stride + col * c.col_stride];
                *e = if beta == 0.0 { 0.0 } else { beta * *e };
            }
        }
        return;
    }
    assert!(a.data.len() >= span(a.rows, a.cols, a.row_stride, a.col_stride));
    assert!(b.data.len() >= span(b.rows, b.cols, b.row_stride, b.col_stride));
    assert!(c.data.len() >= span(c.rows, c.cols, c.row_stride, c.col_stride));
    // Column-major C with col_stride == rows (or row-major with the roles swapped) never aliases
    // itself; every view built here has one unit stride and the other equal to its extent.
    assert!(
        (c.row_stride == 1 && c.col_stride >= c.rows)
            || (c.col_stride == 1 && c.row_stride >= c.cols),
        "gemm: output strides alias"
    );
    // SAFETY: the asserts above guarantee every element addressed by the (m, k, n) shapes and the
    // strides lies inside the three slices; `c` is borrowed mutably, so it cannot alias `a` or `b`,
    // and its strides do not make two of its elements share memory.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            alpha,
            a.data.as_ptr(),
            a.row_stride as isize,
            a.col_stride as isize,
            b.data.as_ptr(),
            b.row_stride as isize,
            b.col_stride as isize,
            beta,
            c.data.as_mut_ptr(),
            c.row_stride as isize,
            c.col_stride as isize,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], m: usize, k: usize, b: &[f32], n: usize) -> Vec<f32> {
        let mut c = vec![0.0; m * n];
        for j in 0..n {
            for i in 0..m {
                c[j * m + i] = (0..k).map(|p| a[p * m + i] * b[j * k + p]).sum();
            }
        }
        c
    }

    #[test]
    fn small_and_transposed_products_match_naive_loops() {
        let (m, k, n) = (3, 4, 2);
        let a: Vec<f32> = (0..m * k).map(|i| i as f32 * 0.5 - 1.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| 1.0 - i as f32 * 0.25).collect();
        let mut c = vec![7.0; m * n];
        gemm(
            1.0,
            MatRef::col_major(&a, m, k),
            MatRef::col_major(&b, k, n),
            0.0,
            MatMut::col_major(&mut c, m, n),
        );
        assert_eq!(c, naive(&a, m, k, &b, n));

        // aᵀ · c where a is m x k: (k x m) · (m x n).
        let mut d = vec![1.0; k * n];
        gemm(
            2.0,
            MatRef::col_major(&a, m, k).t(),
            MatRef::col_major(&c, m, n),
            1.0,
            MatMut::col_major(&mut d, k, n),
        );
        let mut at = vec![0.0; k * m];
        for i in 0..m {
            for p in 0..k {
                at[i * k + p] = a[p * m + i];
            }
        }
        let expect: Vec<f32> = naive(&at, k, m, &c, n)
            .iter()
            .map(|x| 2.0 * x + 1.0)
            .collect();
        assert_eq!(d, expect);
    }
}
