//! A minimal dense row-major matrix: the storage the runtime loads into.

use alloc::vec::Vec;

#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl Matrix {
    /// `None` when `data.len() != rows * cols`.
    pub fn from_row_major(rows: usize, cols: usize, data: Vec<f64>) -> Option<Matrix> {
        (data.len() == rows * cols).then_some(Matrix { rows, cols, data })
    }
    pub fn zeros(rows: usize, cols: usize) -> Matrix {
        Matrix {
            rows,
            cols,
            data: alloc::vec![0.0; rows * cols],
        }
    }
    pub fn rows(&self) -> usize {
        self.rows
    }
    pub fn cols(&self) -> usize {
        self.cols
    }
    pub fn data(&self) -> &[f64] {
        &self.data
    }
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }
    /// `out = self · x`; the caller provides `out` (no allocation).
    pub fn mul_vec(&self, x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate().take(self.rows) {
            *o = dot(self.row(i), x);
        }
    }
    pub fn is_finite(&self) -> bool {
        self.data.iter().all(|v| v.is_finite())
    }
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `each(i, f_i · x)` for every row `f_i` of the row-major `f` (rows of
/// `n` entries), each product summed as [`dot`] sums it (from −0.0, in
/// order: the same value bit for bit). Gauges of `Ωv`, the rows'
/// right-hand sides and the QP's scan over its rows are most of a step:
/// for `n ≤ 8` the row length is known at compile time and the inner loop
/// unrolled.
#[inline]
pub fn row_dots(f: &[f64], n: usize, x: &[f64], mut each: impl FnMut(usize, f64)) {
    match n {
        1 => row_dots_fixed::<1>(f, x, &mut each),
        2 => row_dots_fixed::<2>(f, x, &mut each),
        3 => row_dots_fixed::<3>(f, x, &mut each),
        4 => row_dots_fixed::<4>(f, x, &mut each),
        5 => row_dots_fixed::<5>(f, x, &mut each),
        6 => row_dots_fixed::<6>(f, x, &mut each),
        7 => row_dots_fixed::<7>(f, x, &mut each),
        8 => row_dots_fixed::<8>(f, x, &mut each),
        _ => row_dots_any(f, n, x, &mut each),
    }
}

/// [`row_dots`] for rows of `N` entries (`x` shorter than that: as
/// [`row_dots_any`] takes it, [`dot`] stopping at the shorter).
#[inline]
fn row_dots_fixed<const N: usize>(f: &[f64], x: &[f64], each: &mut impl FnMut(usize, f64)) {
    let Some(x) = x.get(..N).and_then(|x| <&[f64; N]>::try_from(x).ok()) else {
        return row_dots_any(f, N, x, each);
    };
    for (i, row) in f.chunks_exact(N).enumerate() {
        let mut v = -0.0;
        for j in 0..N {
            v += row[j] * x[j];
        }
        each(i, v);
    }
}

/// [`row_dots`] for rows of any length.
fn row_dots_any(f: &[f64], n: usize, x: &[f64], each: &mut impl FnMut(usize, f64)) {
    for (i, row) in f.chunks_exact(n.max(1)).enumerate() {
        each(i, dot(row, x));
    }
}

/// `√x` for `x ≥ 0` without `std` (0 for `x ≤ 0`, and for NaN). On
/// x86-64 the SSE2 instruction (part of the architecture's baseline, so
/// always there), correctly rounded; elsewhere Newton's iteration from an
/// exponent-halving first guess, within a factor of √2 of the root, so
/// that six steps reach full precision (each doubles the correct digits)
/// and a seventh pins the rounding. The Cholesky and QR factors of the
/// governor QP take several roots per solve: Newton's seven divisions had
/// made a 4×4 factorization cost 200 ns.
pub fn sqrt(x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 {
        return 0.0;
    }
    if x == f64::INFINITY {
        return x;
    }
    #[cfg(target_arch = "x86_64")]
    {
        use core::arch::x86_64::{_mm_cvtsd_f64, _mm_set_sd, _mm_sqrt_pd};
        // SAFETY: SSE2 is part of every x86-64 target's baseline.
        unsafe { _mm_cvtsd_f64(_mm_sqrt_pd(_mm_set_sd(x))) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let mut y = f64::from_bits((x.to_bits() >> 1) + (1023u64 << 51));
        for _ in 0..7 {
            y = 0.5 * (y + x / y);
        }
        y
    }
}

/// A root of the symmetric positive semi-definite `a` (n × n, row-major):
/// the rows of `out` (rank × n, row-major) satisfy `R'R = a` up to the
/// pivots dropped, those below `tol` times the largest diagonal entry.
/// Cholesky with diagonal pivoting, in outer-product form; `work` holds
/// n² values. Returns the rank.
pub fn psd_root(a: &[f64], n: usize, tol: f64, out: &mut [f64], work: &mut [f64]) -> usize {
    let work = &mut work[..n * n];
    work.copy_from_slice(&a[..n * n]);
    let top = (0..n).map(|i| work[i * n + i]).fold(0.0, f64::max);
    let mut rank = 0;
    while rank < n {
        let (p, pivot) = (0..n)
            .map(|i| (i, work[i * n + i]))
            .fold((0, f64::MIN), |b, c| if c.1 > b.1 { c } else { b });
        if !(pivot > tol * top && pivot > 0.0) {
            break;
        }
        let s = sqrt(pivot);
        for j in 0..n {
            out[rank * n + j] = work[p * n + j] / s;
        }
        for i in 0..n {
            for j in 0..n {
                work[i * n + j] -= out[rank * n + i] * out[rank * n + j];
            }
        }
        work[p * n + p] = 0.0;
        rank += 1;
    }
    rank
}
