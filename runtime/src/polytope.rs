//! Polytopes in normalized H-form `{x : F x ≤ 1}` (origin interior), the
//! form in which the runtime stores the outer set `Ωv` and the inner set
//! `Ωo` (DESIGN.md §1.4). Scaling is then a gauge: `x ∈ αΩ ⟺ γ_Ω(x) ≤ α`.

use crate::matrix::{dot, Matrix};

#[derive(Debug, Clone, PartialEq)]
pub struct NormalizedPolytope {
    f: Matrix,
}

impl NormalizedPolytope {
    pub fn new(f: Matrix) -> NormalizedPolytope {
        NormalizedPolytope { f }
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
        // A plain comparison, not `f64::max`: the same value for numbers
        // (a NaN row is skipped either way), without `max`'s NaN handling
        // on the step's hottest loop.
        let mut g = 0.0;
        for row in self.f.data().chunks_exact(self.f.cols().max(1)) {
            let v = dot(row, x);
            if v > g {
                g = v;
            }
        }
        g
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
}
