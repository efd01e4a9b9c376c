//! A lexicographically feasible basis: columns `B` of `M` (`p × k`) such
//! that `M_B⁻¹ R` (`R` square and invertible) has lexicographically
//! positive rows — that is, `M y = R·(1, ε, ε², …)'` has a solution `y ≥ 0`
//! on `B` for every small enough `ε > 0`.
//!
//! Found by phase 1 of the simplex method with Bland's entering rule and
//! the lexicographic ratio test (Dantzig, Orden & Wolfe 1955): the rows of
//! `M_B⁻¹ R` stay lexicographically positive, so no basis repeats and the
//! method cannot cycle however degenerate `M` is. The multi-parametric LP
//! ([`crate::explicit::mplp`]) uses it to pick, among the many rows tight
//! at a degenerate optimum, the basis whose multipliers are those of the
//! lexicographic objective — the rule that makes its critical regions a
//! partition.

use nalgebra::DMatrix;

/// A pivot element must exceed this, relative to its column's largest
/// entry: the data are the rows of a few dozen normalized constraints.
pub const PIVOT_TOL: f64 = 1e-11;
/// A reduced cost below `−COST_TOL` (relative to the tableau's largest
/// entry in that column) lets a column enter.
pub const COST_TOL: f64 = 1e-11;
/// Two entries of a lexicographic comparison are equal within this,
/// relative to their size.
pub const LEX_TOL: f64 = 1e-12;

/// The sign of the first entry of `row` that is not zero (to `tol`
/// relative to the row's largest): `1`, `-1`, or `0` for a zero row.
pub fn lex_sign(row: &[f64], tol: f64) -> i8 {
    let size = row.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    match row.iter().find(|v| v.abs() > tol * size) {
        Some(v) if *v > 0.0 => 1,
        Some(_) => -1,
        None => 0,
    }
}

/// Whether `a` is lexicographically smaller than `b`, entries equal
/// within `LEX_TOL` of the larger vector's size: two ratios that are zero
/// in exact arithmetic (±1e-17) must not be ordered by their round-off.
fn lex_less(a: &[f64], b: &[f64]) -> bool {
    let size = a.iter().chain(b).fold(0.0f64, |s, v| s.max(v.abs()));
    for (x, y) in a.iter().zip(b) {
        if (x - y).abs() > LEX_TOL * size {
            return x < y;
        }
    }
    false
}

/// A lexicographically feasible basis of `M y = R·(1, ε, …)'`, `y ≥ 0`
/// (module documentation), as column indices of `M` in row order; `None`
/// when there is none (or the pivots ran past their bound, which the
/// lexicographic rule rules out in exact arithmetic).
pub fn feasible_basis(m: &DMatrix<f64>, r: &DMatrix<f64>) -> Option<Vec<usize>> {
    let (p, k, q) = (m.nrows(), m.ncols(), r.ncols());
    if r.nrows() != p || k < p {
        return None;
    }
    // The tableau [M | I | R], every row signed so that its R part is
    // lexicographically positive: the artificial basis I is then feasible.
    let mut t = DMatrix::zeros(p, k + p + q);
    for i in 0..p {
        let row: Vec<f64> = r.row(i).iter().copied().collect();
        let sign = match lex_sign(&row, LEX_TOL) {
            0 => return None,
            s => f64::from(s),
        };
        for j in 0..k {
            t[(i, j)] = sign * m[(i, j)];
        }
        t[(i, k + i)] = 1.0;
        for j in 0..q {
            t[(i, k + p + j)] = sign * r[(i, j)];
        }
    }
    let mut basis: Vec<usize> = (k..k + p).collect();
    // Each basis is visited at most once; this bound is far beyond the
    // handful of pivots seen and only guards against round-off.
    let cap = 50 * (k + p);
    for _ in 0..cap {
        // Phase 1: minimize the sum of the artificials (cost 1 each), so
        // a column's reduced cost is minus the sum of its entries in the
        // rows that an artificial holds. Bland: the first that improves.
        let entering = (0..k).filter(|j| !basis.contains(j)).find(|&j| {
            let (cost, size) = (0..p)
                .filter(|&i| basis[i] >= k)
                .fold((0.0, 0.0f64), |(c, s), i| {
                    (c - t[(i, j)], s.max(t[(i, j)].abs()))
                });
            cost < -COST_TOL * size.max(1.0)
        });
        let Some(j) = entering else {
            return basis.iter().all(|&b| b < k).then_some(basis);
        };
        let largest = (0..p).fold(0.0f64, |s, i| s.max(t[(i, j)].abs()));
        // The lexicographic ratio test: the row whose R part over the pivot
        // is least; rows of M_B⁻¹R are independent, so it is unique.
        let mut leave: Option<(usize, Vec<f64>)> = None;
        for i in (0..p).filter(|&i| t[(i, j)] > PIVOT_TOL * largest) {
            let ratio: Vec<f64> = (0..q).map(|c| t[(i, k + p + c)] / t[(i, j)]).collect();
            if leave
                .as_ref()
                .is_none_or(|(_, best)| lex_less(&ratio, best))
            {
                leave = Some((i, ratio));
            }
        }
        // Phase 1 is bounded below by 0: a column with no positive entry
        // cannot improve it, which only round-off can make it look like.
        let (i, _) = leave?;
        let pivot = t[(i, j)];
        let row_i = t.row(i) / pivot;
        t.set_row(i, &row_i);
        for r in (0..p).filter(|&r| r != i) {
            let factor = t[(r, j)];
            if factor != 0.0 {
                let row_r = t.row(r) - &row_i * factor;
                t.set_row(r, &row_r);
            }
        }
        basis[i] = j;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `M_B⁻¹ R` of the returned basis, recomputed from scratch.
    fn rows_of(m: &DMatrix<f64>, r: &DMatrix<f64>, basis: &[usize]) -> DMatrix<f64> {
        let mb = DMatrix::from_fn(m.nrows(), basis.len(), |i, c| m[(i, basis[c])]);
        mb.lu().solve(r).unwrap()
    }

    /// A degenerate cone: `b = (1, 0)` is spanned by columns 0 and 3 with
    /// a zero weight on one of them, and by 0 and 1 with positive weights
    /// only for some ε-perturbations. The perturbation `R[:,1] = (0, 1)`
    /// asks for a positive second component: only bases with column 1 or 2
    /// on the side of +e2 qualify, and the returned one must.
    #[test]
    fn degenerate_right_hand_side_is_resolved_lexicographically() {
        // Columns: e1, e1 + e2, e1 − e2, 2·e1.
        let m = DMatrix::from_row_slice(2, 4, &[1.0, 1.0, 1.0, 2.0, 0.0, 1.0, -1.0, 0.0]);
        let r = DMatrix::identity(2, 2);
        let basis = feasible_basis(&m, &r).unwrap();
        let y = rows_of(&m, &r, &basis);
        for i in 0..2 {
            let row: Vec<f64> = y.row(i).iter().copied().collect();
            assert_eq!(lex_sign(&row, 1e-12), 1, "basis {basis:?}: {y}");
        }
        // (1, ε) = a·(e1 + e2) + b·(something): column 1 must be in.
        assert!(basis.contains(&1), "{basis:?}");
    }

    /// Infeasible: no non-negative combination of e1 and e2 gives
    /// (−1, 0) + ε(0, 1).
    #[test]
    fn infeasible_cone_has_no_basis() {
        let m = DMatrix::identity(2, 2);
        let r = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 0.0, 1.0]);
        assert!(feasible_basis(&m, &r).is_none());
    }

    /// Random cones around a known lexicographically feasible basis: the
    /// columns include that basis, so a basis exists, and the one returned
    /// is verified from scratch.
    #[test]
    fn random_degenerate_cones_get_a_verified_basis() {
        let mut uniform = crate::test_uniform(7);
        let mut next = || uniform() * 2.0 - 1.0;
        for _ in 0..200 {
            let p = 3;
            // A basis with R = B·Y, Y upper triangular with positive diagonal
            // (lexicographically positive rows), plus extra columns that are
            // sums of basis columns (degenerate).
            let b = DMatrix::from_fn(p, p, |_, _| next());
            let y = DMatrix::from_fn(p, p, |i, j| match i.cmp(&j) {
                std::cmp::Ordering::Equal => 0.5 + next().abs(),
                std::cmp::Ordering::Less => next(),
                std::cmp::Ordering::Greater => 0.0,
            });
            let r = &b * &y;
            let mut cols: Vec<nalgebra::DVector<f64>> = Vec::new();
            for c in 0..4 {
                let w = (c as f64 + 1.0) * 0.3;
                cols.push(b.column(c % p) * w + b.column((c + 1) % p) * (1.0 - w).abs());
            }
            for c in 0..p {
                cols.push(b.column(c).into_owned());
            }
            let m = DMatrix::from_columns(&cols);
            let basis = feasible_basis(&m, &r).expect("a basis exists");
            let rows = rows_of(&m, &r, &basis);
            for i in 0..p {
                let row: Vec<f64> = rows.row(i).iter().copied().collect();
                assert_eq!(lex_sign(&row, 1e-9), 1, "{rows}");
            }
        }
    }
}
