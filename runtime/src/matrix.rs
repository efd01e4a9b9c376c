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

/// `$call` with `$n` bound to the const `$N` when it is 1 to 8 — the
/// sizes of the shipped systems' states, inputs and governors, for which
/// the loops inside `$call` are then unrolled by the compiler — and `$any`
/// otherwise. The step's loops are short and many; with their length a
/// run-time value each paid for its remainder handling and bounds.
macro_rules! unrolled {
    ($n:expr, $N:ident => $call:expr, _ => $any:expr) => {
        match $n {
            1 => {
                const $N: usize = 1;
                $call
            }
            2 => {
                const $N: usize = 2;
                $call
            }
            3 => {
                const $N: usize = 3;
                $call
            }
            4 => {
                const $N: usize = 4;
                $call
            }
            5 => {
                const $N: usize = 5;
                $call
            }
            6 => {
                const $N: usize = 6;
                $call
            }
            7 => {
                const $N: usize = 7;
                $call
            }
            8 => {
                const $N: usize = 8;
                $call
            }
            _ => $any,
        }
    };
}
pub(crate) use unrolled;

/// `dst.copy_from_slice(src)` for the step's short vectors: with the
/// length a compile-time constant up to 8 the copy is a few moves, where
/// `copy_from_slice` of a run-time length called `memmove` (3 % of the
/// standard step). Panics, as `copy_from_slice` does, on different lengths.
#[inline]
pub fn copy_short(dst: &mut [f64], src: &[f64]) {
    assert_eq!(dst.len(), src.len(), "copy_short: lengths differ");
    unrolled!(src.len(), N => {
        let (Some(d), Some(s)) = (dst.first_chunk_mut::<N>(), src.first_chunk::<N>()) else {
            return dst.copy_from_slice(src);
        };
        *d = *s;
    }, _ => dst.copy_from_slice(src))
}

/// `a · b` over the shorter of the two, summed in order from `−0.0`. The
/// step's dot products are short (the state's or the input's length) and
/// many: up to 8 entries the length is a const parameter and the sum
/// unrolled — the same sum, bit for bit, without the generic loop's
/// remainder handling on every call (a tree descent is a chain of them).
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    match a.len().min(b.len()) {
        0 => -0.0,
        len => unrolled!(len, N => dot_fixed::<N>(a, b), _ => dot_any(a, b)),
    }
}

fn dot_any(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[inline]
fn dot_fixed<const N: usize>(a: &[f64], b: &[f64]) -> f64 {
    let (Some(a), Some(b)) = (a.first_chunk::<N>(), b.first_chunk::<N>()) else {
        return dot_any(a, b);
    };
    let mut s = -0.0;
    for j in 0..N {
        s += a[j] * b[j];
    }
    s
}

/// `each(i, f_i · x)` for every row `f_i` of the row-major `f` (rows of
/// `n` entries), each product summed as [`dot`] sums it (from −0.0, in
/// order: the same value bit for bit). Gauges of `Ωv`, the rows'
/// right-hand sides and the QP's scan over its rows are most of a step:
/// for `n ≤ 8` the row length is known at compile time and the inner loop
/// unrolled.
#[inline]
pub fn row_dots(f: &[f64], n: usize, x: &[f64], mut each: impl FnMut(usize, f64)) {
    unrolled!(n, N => row_dots_fixed::<N>(f, x, &mut each), _ => row_dots_any(f, n, x, &mut each))
}

/// How many rows a [`Lanes`] block holds.
pub const LANES: usize = 4;

/// A matrix stored for passes over all of its rows (the gauge of `Ωv`,
/// the QP's scan): blocks of [`LANES`] rows, each block by columns
/// (`block[j·LANES + l]` = row `l`'s entry `j`), the last block padded
/// with rows of zeros. The lanes' products and sums are then the same
/// operation on neighbouring numbers, which the compiler vectorizes, and
/// [`Lanes::max_dot`]'s comparisons form [`LANES`] short chains instead
/// of one through every row (that chain had been the gauge's whole cost:
/// 18 rows of `Ωv`, four cycles each; a step takes five to seven gauges).
#[derive(Debug, Clone, PartialEq)]
pub struct Lanes {
    rows: usize,
    cols: usize,
    blocks: Vec<f64>,
}

impl Lanes {
    /// The rows of the row-major `data` (rows of `cols` entries).
    pub fn new(data: &[f64], cols: usize) -> Lanes {
        let rows = data.len().checked_div(cols).unwrap_or(0);
        let mut lanes = Lanes {
            rows,
            cols,
            blocks: alloc::vec![0.0; rows.div_ceil(LANES) * LANES * cols],
        };
        for (i, row) in data.chunks_exact(cols.max(1)).enumerate() {
            lanes.set_row(i, row);
        }
        lanes
    }

    /// The rows of `data` as [`Lanes::new`] stores them, the last block
    /// padded with copies of the last row instead of zeros: for maxima
    /// from below any floor ([`Lanes::max_dot_from`] at `−∞`), where a
    /// padding row of zeros could win and a copy changes nothing.
    pub fn repeating(data: &[f64], cols: usize) -> Lanes {
        let rows = data.len().checked_div(cols).unwrap_or(0);
        let mut padded = data[..rows * cols].to_vec();
        if rows > 0 {
            let last = padded[(rows - 1) * cols..].to_vec();
            while padded.len() < rows.div_ceil(LANES) * LANES * cols {
                padded.extend_from_slice(&last);
            }
        }
        Lanes {
            rows,
            ..Lanes::new(&padded, cols)
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Row `i` replaced by `row` (its first `cols` entries); a row out of
    /// range is ignored. No allocation.
    pub fn set_row(&mut self, i: usize, row: &[f64]) {
        if i >= self.rows {
            return;
        }
        let (block, l) = (i / LANES * LANES * self.cols, i % LANES);
        for (j, &x) in row.iter().enumerate().take(self.cols) {
            self.blocks[block + j * LANES + l] = x;
        }
    }

    /// The blocks, [`LANES`] rows each, each block by columns.
    pub fn blocks(&self) -> &[f64] {
        &self.blocks
    }

    /// `max(0, maxᵢ f_i · x)`, each product summed as [`dot`] sums it:
    /// the gauge of a normalized polytope. The same value as comparing
    /// the rows one after the other with `>` from `0.0` (a NaN row never
    /// wins), bit for bit — the maximum of a set does not depend on the
    /// order it is taken in, no `−0.0` can displace the starting `0.0`,
    /// and a padding row's product is a zero (or a NaN), which never wins
    /// either.
    #[inline]
    pub fn max_dot(&self, x: &[f64]) -> f64 {
        self.max_dot_from(x, 0.0)
    }

    /// `max(floor, maxᵢ f_i · x)`, as [`Lanes::max_dot`] takes it from
    /// `0.0`. Below `0.0` the padding rows must not be zeros
    /// ([`Lanes::repeating`]).
    #[inline]
    pub fn max_dot_from(&self, x: &[f64], floor: f64) -> f64 {
        let n = self.cols;
        unrolled!(n, N => self.max_dot_fixed::<N>(x, floor), _ => self.max_dot_any(n, x, floor))
    }

    fn max_dot_any(&self, n: usize, x: &[f64], floor: f64) -> f64 {
        let mut g = floor;
        for block in self.blocks.chunks_exact((LANES * n).max(1)) {
            for l in 0..LANES {
                let mut v = -0.0;
                for (j, xj) in x.iter().enumerate().take(n) {
                    v += block[j * LANES + l] * xj;
                }
                if v > g {
                    g = v;
                }
            }
        }
        g
    }

    fn max_dot_fixed<const N: usize>(&self, x: &[f64], floor: f64) -> f64 {
        let Some(x) = x.first_chunk::<N>() else {
            return self.max_dot_any(N, x, floor);
        };
        let mut lanes = [floor; LANES];
        for block in self.blocks.chunks_exact(LANES * N) {
            let mut v = [-0.0f64; LANES];
            for j in 0..N {
                for l in 0..LANES {
                    v[l] += block[j * LANES + l] * x[j];
                }
            }
            for l in 0..LANES {
                if v[l] > lanes[l] {
                    lanes[l] = v[l];
                }
            }
        }
        let mut g = lanes[0];
        for &lane in &lanes[1..] {
            if lane > g {
                g = lane;
            }
        }
        g
    }
}

/// [`row_dots`] for rows of `N` entries (`x` shorter than that: as
/// [`row_dots_any`] takes it, [`dot`] stopping at the shorter).
#[inline]
fn row_dots_fixed<const N: usize>(f: &[f64], x: &[f64], each: &mut impl FnMut(usize, f64)) {
    let Some(x) = x.first_chunk::<N>() else {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The fixed-length copies are the plain copy, at every length they
    /// cover and beyond.
    #[test]
    fn short_copies_are_the_plain_copy() {
        for len in 0..=12 {
            let src: Vec<f64> = (0..len).map(|i| i as f64 * 1.5 - 4.0).collect();
            let mut dst = alloc::vec![f64::NAN; len];
            copy_short(&mut dst, &src);
            assert_eq!(dst, src, "length {len}");
        }
    }

    /// The unrolled dot products are the plain in-order sum bit for bit,
    /// at every length they cover and beyond, for unequal lengths, and
    /// with signed zeros (an empty sum and a sum of `−0.0` products are
    /// `−0.0`).
    #[test]
    fn unrolled_dots_are_the_plain_sum() {
        let mut uniform = crate::test_sequence(0x51_7cc1_b727_220a);
        let mut next = || {
            let u = uniform();
            // Some exact zeros of either sign.
            if u.abs() < 0.1 {
                0.0f64.copysign(u)
            } else {
                u
            }
        };
        for len in 0..=11 {
            for trial in 0..300 {
                let a: Vec<f64> = (0..len + trial % 3).map(|_| next()).collect();
                let b: Vec<f64> = (0..len).map(|_| next()).collect();
                let mut plain = -0.0;
                for (x, y) in a.iter().zip(&b) {
                    plain += x * y;
                }
                assert_eq!(
                    dot(&a, &b).to_bits(),
                    plain.to_bits(),
                    "len {len}, trial {trial}"
                );
                assert_eq!(
                    dot(&b, &a).to_bits(),
                    plain.to_bits(),
                    "len {len}, trial {trial}"
                );
            }
        }
    }
}
