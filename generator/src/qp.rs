//! A dense primal active-set method for small convex QPs
//!
//! ```text
//!     minimize ½ z'Hz + q'z   subject to   G z ≤ h,     H ⪰ 0,
//! ```
//!
//! exact on problems whose feasible set has no interior (a single point,
//! a face of lower dimension), where an interior-point method fails. The
//! start is a vertex from our simplex; each step solves the equality-
//! constrained problem on the working set by SVD least squares, so a
//! singular `H` and dependent active rows are handled. `H` may be singular
//! only along directions in which `q` has no component (true of every QP
//! in ibt: the scaling factor `α`, the LP objective of a second stage); a
//! problem unbounded along such a direction is reported as failed.

use crate::lp::{Lp, LpStatus};
use nalgebra::{DMatrix, DVector};

/// Feasibility and step tolerance, relative to `1 + ‖h‖∞`.
pub const QP_FEAS_TOL: f64 = 1e-12;
/// A step shorter than this (relative to `1 + ‖z‖∞`) is zero.
pub const QP_STEP_TOL: f64 = 1e-10;
/// A working-set multiplier above `−QP_DUAL_TOL` counts as non-negative.
pub const QP_DUAL_TOL: f64 = 1e-10;
/// Working-set changes allowed, per row and variable.
const QP_ITER_FACTOR: usize = 10;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    Optimal,
    Infeasible,
    Failed,
}

/// Solves the QP from scratch: a feasible vertex from our simplex, then
/// [`solve_from`]. Returns the status and the optimizer.
pub fn solve(
    hess: &DMatrix<f64>,
    q: &DVector<f64>,
    g: &DMatrix<f64>,
    h: &DVector<f64>,
) -> (QpStatus, DVector<f64>) {
    let n = q.len();
    let fail = |s| (s, DVector::from_element(n, f64::NAN));
    // A feasible vertex: any feasible point of min 0.
    match Lp::inequalities(DVector::zeros(n), g.clone(), h.clone()).solve() {
        Ok(s) if s.status == LpStatus::Optimal => solve_from(hess, q, g, h, s.x),
        Ok(_) => fail(QpStatus::Infeasible),
        Err(_) => fail(QpStatus::Failed),
    }
}

/// Solves the QP from a feasible `start` (feasible to `QP_FEAS_TOL`).
pub fn solve_from(
    hess: &DMatrix<f64>,
    q: &DVector<f64>,
    g: &DMatrix<f64>,
    h: &DVector<f64>,
    start: DVector<f64>,
) -> (QpStatus, DVector<f64>) {
    let n = q.len();
    let fail = |s| (s, DVector::from_element(n, f64::NAN));
    let scale = 1.0 + h.amax();
    let tol = QP_FEAS_TOL * scale;
    let mut z = start;
    let mut work: Vec<usize> = Vec::new();
    for i in 0..g.nrows() {
        if (h[i] - g.row(i).dot(&z.transpose())).abs() <= tol && independent(g, &work, i) {
            work.push(i);
        }
    }
    let mut degenerate = false;
    for _ in 0..QP_ITER_FACTOR * (g.nrows() + n) + 10 {
        let grad = hess * &z + q;
        let k = work.len();
        let rows = DMatrix::from_fn(k, n, |r, j| g[(work[r], j)]);
        // A failed solve means the QP is unbounded along a flat direction.
        let Some(sol) = kkt_solve(hess, &grad, &rows, &DVector::zeros(k)) else {
            return fail(QpStatus::Failed);
        };
        let p = sol.rows(0, n).into_owned();
        // With n independent rows in the working set the step is zero by
        // construction; otherwise a step below QP_STEP_TOL is round-off of
        // the least-squares solve.
        if k == n || p.amax() <= QP_STEP_TOL * (1.0 + z.amax()) {
            // Stationary on the working set: drop a negative multiplier —
            // the most negative, or after a zero step the first (Bland's
            // rule: at a degenerate vertex the method could cycle).
            let negative = (0..k).filter(|&r| sol[n + r] < -QP_DUAL_TOL);
            let drop = if degenerate {
                negative.min_by_key(|&r| work[r])
            } else {
                negative.min_by(|&a, &b| sol[n + a].total_cmp(&sol[n + b]))
            };
            match drop {
                None => return (QpStatus::Optimal, z),
                Some(r) => {
                    work.remove(r);
                    continue;
                }
            }
        }
        // Longest feasible step along p, at most 1; ties (a degenerate
        // vertex, step zero) go to the smallest row index.
        let (mut step, mut block) = (1.0, None);
        for i in 0..g.nrows() {
            if work.contains(&i) {
                continue;
            }
            let gp = g.row(i).dot(&p.transpose());
            if gp > 1e-14 * (1.0 + g.row(i).amax()) {
                let t = ((h[i] - g.row(i).dot(&z.transpose())).max(0.0)) / gp;
                if t < step - 1e-15 {
                    step = t;
                    block = Some(i);
                }
            }
        }
        degenerate = step <= 1e-14;
        z += &p * step;
        if let Some(i) = block {
            if !independent(g, &work, i) {
                return fail(QpStatus::Failed);
            }
            work.push(i);
        }
    }
    fail(QpStatus::Failed)
}

/// A singular value below this, relative to the largest, is zero: the
/// rank decision of the null-space method. Working sets on a degenerate
/// vertex of ibt's sets reach a condition number ~1e8 (an inner and an
/// outer facet nearly parallel), which must still count as full rank.
pub const RANK_TOL: f64 = 1e-12;

/// Solves the KKT system of `min ½ z'Hz + q'z s.t. R z = r` by the
/// null-space method: `R = UΣV'` splits `z` into a particular solution of
/// `R z = r` in the row space and a free part `Z w` in the null space,
/// `w` minimizing the reduced problem `½ w'(Z'HZ)w + …`. Conditioning is
/// that of `R`, not the square of it as for the assembled KKT matrix
/// `[H R'; R 0]` (which failed on working sets with cond(R) ~ 5e7).
/// Returns `[z; λ]` with `Hz + q + R'λ = 0`, `λ` of least norm when the
/// rows of `R` are dependent; `None` when `R z = r` has no solution or the
/// problem is unbounded along a direction of zero curvature.
pub fn kkt_solve(
    hess: &DMatrix<f64>,
    q: &DVector<f64>,
    rows: &DMatrix<f64>,
    r: &DVector<f64>,
) -> Option<DVector<f64>> {
    let (n, k) = (q.len(), rows.nrows());
    // Padding R with zero rows to at least n rows gives the full V.
    let mut padded = DMatrix::zeros(k.max(n), n);
    padded.rows_mut(0, k).copy_from(rows);
    let svd = padded.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let sigma = svd.singular_values;
    let cut = RANK_TOL * sigma.max().max(f64::MIN_POSITIVE);
    let rank = sigma.iter().filter(|&&s| s > cut).count();
    let order = sort_descending(&sigma);
    let range: Vec<usize> = order[..rank].to_vec();
    let null: Vec<usize> = order[rank..].to_vec();
    let v_col = |j: usize| v_t.row(j).transpose();
    // Particular solution z0 = V Σ⁻¹ U' r (padded rows of U see r = 0).
    let mut r_padded = DVector::zeros(k.max(n));
    r_padded.rows_mut(0, k).copy_from(r);
    let mut z = DVector::zeros(n);
    for &j in &range {
        z += v_col(j) * (u.column(j).dot(&r_padded) / sigma[j]);
    }
    let scale = 1.0 + r.amax() + q.amax();
    if k > 0 && (rows * &z - r).amax() > KKT_RESIDUAL * scale {
        return None; // inconsistent equalities
    }
    // The free part: (Z'HZ) w = −Z'(H z0 + q), by a symmetric eigen solve.
    if !null.is_empty() {
        let zb = DMatrix::from_fn(n, null.len(), |i, c| v_t[(null[c], i)]);
        let reduced = zb.transpose() * hess * &zb;
        let rhs = -(zb.transpose() * (hess * &z + q));
        let eig = reduced.symmetric_eigen();
        let top = eig.eigenvalues.amax().max(f64::MIN_POSITIVE);
        let mut w = DVector::zeros(null.len());
        for (i, &lam) in eig.eigenvalues.iter().enumerate() {
            let e = eig.eigenvectors.column(i);
            let proj = e.dot(&rhs);
            if lam > RANK_TOL * top && lam > 0.0 {
                w += e * (proj / lam);
            } else if proj.abs() > KKT_RESIDUAL * scale {
                return None; // descent along a flat direction: unbounded
            }
        }
        z += zb * w;
    }
    // Multipliers: R'λ = −(Hz + q), least norm: λ = U Σ⁻¹ V'(−(Hz + q)).
    let grad = hess * &z + q;
    let mut lambda = DVector::zeros(k);
    for &j in &range {
        let coef = -v_col(j).dot(&grad) / sigma[j];
        lambda += u.column(j).rows(0, k) * coef;
    }
    if (&grad + rows.transpose() * &lambda).amax() > KKT_RESIDUAL * scale {
        return None;
    }
    let mut sol = DVector::zeros(n + k);
    sol.rows_mut(0, n).copy_from(&z);
    sol.rows_mut(n, k).copy_from(&lambda);
    Some(sol)
}

/// Residual, relative to `1 + ‖r‖∞ + ‖q‖∞`, above which a KKT solve has
/// no exact solution.
const KKT_RESIDUAL: f64 = 1e-8;

fn sort_descending(v: &DVector<f64>) -> Vec<usize> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[b].total_cmp(&v[a]));
    order
}

/// Whether row `i` of `g` is linearly independent of the rows in `work`.
fn independent(g: &DMatrix<f64>, work: &[usize], i: usize) -> bool {
    if work.len() >= g.ncols() {
        return false;
    }
    let mut m = DMatrix::zeros(work.len() + 1, g.ncols());
    for (r, &w) in work.iter().enumerate() {
        m.row_mut(r).copy_from(&g.row(w));
    }
    m.row_mut(work.len()).copy_from(&g.row(i));
    let sv = m.singular_values();
    sv.min() > 1e-10 * sv.max().max(1e-300)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_onto_a_box_corner() {
        // min ½‖z − (2, 2)‖² s.t. z ≤ 1: the corner (1, 1), closed form.
        let (s, z) = solve(
            &DMatrix::identity(2, 2),
            &DVector::from_vec(vec![-2.0, -2.0]),
            &DMatrix::identity(2, 2),
            &DVector::from_vec(vec![1.0, 1.0]),
        );
        assert_eq!(s, QpStatus::Optimal);
        assert!((z[0] - 1.0).abs() < 1e-14 && (z[1] - 1.0).abs() < 1e-14);
    }

    #[test]
    fn single_point_feasible_set() {
        // z1 ≤ 0, −z1 ≤ 0, z2 ≤ 0, −z2 ≤ 0: only the origin; an
        // interior-point method has no interior to start from.
        let g = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0]);
        let (s, z) = solve(
            &DMatrix::identity(2, 2),
            &DVector::from_vec(vec![3.0, -1.0]),
            &g,
            &DVector::zeros(4),
        );
        assert_eq!(s, QpStatus::Optimal);
        assert!(z.amax() < 1e-14);
    }

    #[test]
    fn kkt_on_an_ill_conditioned_working_set() {
        // Two nearly parallel rows (cond ≈ 4e8, as at a vertex of Ωv where
        // an inner and an outer facet almost coincide): the vertex is
        // z = R⁻¹r in closed form, the multipliers solve R'λ = −(Hz + q).
        let eps = 1e-8;
        let rows = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 1.0, eps]);
        let r = DVector::from_vec(vec![0.5, 0.5 + 2.0 * eps]);
        let q = DVector::from_vec(vec![1.0, -1.0]);
        let sol = kkt_solve(&DMatrix::identity(2, 2), &q, &rows, &r).unwrap();
        let z = sol.rows(0, 2).into_owned();
        assert!((z[0] - 0.5).abs() < 1e-12 && (z[1] - 2.0).abs() < 1e-6);
        let stationarity = &z + &q + rows.transpose() * sol.rows(2, 2);
        assert!(stationarity.amax() < 1e-9, "{stationarity}");
    }

    #[test]
    fn kkt_with_dependent_rows_and_a_flat_direction() {
        // The same row twice: consistent, least-norm multipliers split.
        let rows = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        let r = DVector::from_vec(vec![1.0, 1.0]);
        let sol = kkt_solve(&DMatrix::identity(2, 2), &DVector::zeros(2), &rows, &r).unwrap();
        assert!((sol[0] - 0.5).abs() < 1e-14 && (sol[1] - 0.5).abs() < 1e-14);
        assert!((sol[2] - sol[3]).abs() < 1e-14);
        // Inconsistent equalities: no solution.
        let bad = DVector::from_vec(vec![1.0, 2.0]);
        assert!(kkt_solve(&DMatrix::identity(2, 2), &DVector::zeros(2), &rows, &bad).is_none());
        // H = 0 with a gradient along the null space of R: unbounded.
        let row = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
        let q = DVector::from_vec(vec![0.0, 1.0]);
        let zero = DMatrix::zeros(2, 2);
        assert!(kkt_solve(&zero, &q, &row, &DVector::zeros(1)).is_none());
    }

    #[test]
    fn flat_direction_without_gradient() {
        // H singular in z2, q2 = 0: min ½ z1² − z1 s.t. 0 ≤ z2 ≤ 1 → z1 = 1.
        let mut hess = DMatrix::zeros(2, 2);
        hess[(0, 0)] = 1.0;
        let g = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, -1.0]);
        let (s, z) = solve(
            &hess,
            &DVector::from_vec(vec![-1.0, 0.0]),
            &g,
            &DVector::from_vec(vec![1.0, 0.0]),
        );
        assert_eq!(s, QpStatus::Optimal);
        assert!((z[0] - 1.0).abs() < 1e-12 && (0.0..=1.0).contains(&z[1]));
    }
}
