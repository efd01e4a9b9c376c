//! Polytopes in normalized H-form `{x : F x ≤ 1}` (origin interior), the
//! form in which the runtime stores the outer set `Ωv` and the inner set
//! `Ωo` (DESIGN.md §1.4). Scaling is then a gauge: `x ∈ αΩ ⟺ γ_Ω(x) ≤ α`.

use crate::matrix::{dot, Lanes, Matrix};

#[derive(Debug, Clone, PartialEq)]
pub struct NormalizedPolytope {
    f: Matrix,
    /// `F` stored for the gauge ([`Lanes`]).
    lanes: Lanes,
}

impl NormalizedPolytope {
    pub fn new(f: Matrix) -> NormalizedPolytope {
        let lanes = Lanes::new(f.data(), f.cols());
        NormalizedPolytope { f, lanes }
    }
    pub fn f(&self) -> &Matrix {
        &self.f
    }
    pub fn dim(&self) -> usize {
        self.f.cols()
    }
    pub fn facets(&self) -> usize {
        self.f.rows()
    }
    /// `maxᵢ |Fᵢ (a − b)|`, the larger of `γ(a − b)` and `γ(b − a)`: how far
    /// apart two points are in units of the set, a distance no change of
    /// coordinates alters (the set's rows change with them). The size of a
    /// difference in the state, where `‖a − b‖∞` would be in the user's
    /// units.
    pub fn distance(&self, a: &[f64], b: &[f64]) -> f64 {
        let mut d = 0.0f64;
        for row in self.f.data().chunks_exact(self.f.cols().max(1)) {
            let v = (dot(row, a) - dot(row, b)).abs();
            if v > d {
                d = v;
            }
        }
        d
    }
    /// The gauge `γ(x) = max(0, maxᵢ Fᵢ x)`: the smallest `α ≥ 0` with
    /// `x ∈ αΩ`.
    pub fn gauge(&self, x: &[f64]) -> f64 {
        self.lanes.max_dot(x)
    }
    pub fn contains(&self, x: &[f64], tol: f64) -> bool {
        self.gauge(x) <= 1.0 + tol
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    #[test]
    fn gauge_of_a_square() {
        // |x1| ≤ 2, |x2| ≤ 1 normalized.
        let f =
            Matrix::from_row_major(4, 2, vec![0.5, 0.0, -0.5, 0.0, 0.0, 1.0, 0.0, -1.0]).unwrap();
        let p = NormalizedPolytope::new(f);
        assert_eq!(p.gauge(&[1.0, 0.25]), 0.5);
        assert_eq!(p.gauge(&[0.0, -2.0]), 2.0);
        assert_eq!(p.gauge(&[0.0, 0.0]), 0.0);
        assert!(p.contains(&[2.0, 1.0], 0.0) && !p.contains(&[2.1, 0.0], 0.0));
    }

    /// The unrolled gauges ([`Lanes`]: four rows at a time) are the plain
    /// one bit for bit, in every dimension they cover and beyond (a
    /// pseudo-random `F` and `x`).
    #[test]
    fn unrolled_gauges_are_the_plain_one() {
        let mut next = crate::test_sequence(0x9e37_79b9_7f4a_7c15);
        // Beyond 8: the generic path. Every row count up to 17 leaves each
        // remainder of the lanes; some rows are NaN, some points give
        // every row a negative product (the gauge is then 0).
        for n in 1..=10 {
            for trial in 0..400 {
                let rows = 1 + trial % 17;
                let mut data: alloc::vec::Vec<f64> = (0..rows * n).map(|_| next()).collect();
                if trial % 7 == 3 {
                    data[(trial * 5) % (rows * n)] = f64::NAN;
                }
                let x: alloc::vec::Vec<f64> = (0..n).map(|_| 3.0 * next()).collect();
                let p = NormalizedPolytope::new(Matrix::from_row_major(rows, n, data).unwrap());
                let plain = p
                    .f()
                    .data()
                    .chunks_exact(n)
                    .map(|row| dot(row, &x))
                    .fold(0.0, |g, v| if v > g { v } else { g });
                assert_eq!(
                    p.gauge(&x).to_bits(),
                    plain.to_bits(),
                    "n = {n}, trial {trial}"
                );
            }
        }
    }
}
