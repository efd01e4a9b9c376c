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
//! singular `H` and dependent active rows are handled; along a direction
//! of zero curvature in which the objective falls (the scaling factor `α`
//! of the governor) it steps to the first row met, and a problem unbounded
//! along one is reported as failed. Every answer is verified feasible.
//! [`solve_on_active_set`] is the second exact path, for the degenerate
//! vertices where this method gives up.

use crate::lp::{Lp, LpStatus};
use nalgebra::{DMatrix, DVector};

/// Feasibility and step tolerance, relative to `1 + ‖h‖∞`.
pub const QP_FEAS_TOL: f64 = 1e-12;
/// A step shorter than this, relative to `1 + ‖z‖∞` in the scaled
/// variables, is zero: a few thousand times the round-off of the solve.
pub const QP_STEP_TOL: f64 = 1e-12;
/// A working-set multiplier above `−QP_DUAL_TOL` times the size of the
/// objective's terms counts as non-negative: round-off of the
/// least-squares multipliers, no more.
pub const QP_DUAL_TOL: f64 = 1e-14;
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

/// Solves the QP from a feasible `start` (feasible to `QP_FEAS_TOL`). On
/// failure the point returned is the last iterate (feasible, not optimal):
/// a guess for [`solve_on_active_set`].
///
/// The method runs in variables `z = S ẑ` scaled so that the Hessian has a
/// unit diagonal (`S = diag(H_jj^(−1/2))`; for a variable without
/// curvature, such as the governor's `α`, the inverse of its largest
/// coefficient in `G`), by powers of two. Its decisions — which curvature
/// is zero, which step is zero — then do not depend on the units of the
/// variables: with the states in thousandths, the curvature of `x̃` fell
/// below `CURVATURE_TOL` times that of `ũ` and the method stopped 1e-6
/// short of the optimum.
pub fn solve_from(
    hess: &DMatrix<f64>,
    q: &DVector<f64>,
    g: &DMatrix<f64>,
    h: &DVector<f64>,
    start: DVector<f64>,
) -> (QpStatus, DVector<f64>) {
    let n = q.len();
    let s = DVector::from_fn(n, |j, _| {
        let d = hess[(j, j)];
        if d > 0.0 {
            crate::lp::pow2(1.0 / d.sqrt())
        } else {
            crate::lp::pow2(1.0 / g.column(j).amax())
        }
    });
    let sm = DMatrix::from_diagonal(&s);
    let (status, zhat) = solve_from_scaled(
        &(&sm * hess * &sm),
        &q.component_mul(&s),
        &(g * &sm),
        h,
        start.component_div(&s),
    );
    (status, zhat.component_mul(&s))
}

fn solve_from_scaled(
    hess: &DMatrix<f64>,
    q: &DVector<f64>,
    g: &DMatrix<f64>,
    h: &DVector<f64>,
    start: DVector<f64>,
) -> (QpStatus, DVector<f64>) {
    let n = q.len();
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
    // Rows that blocked a step but depend on the working set: in exact
    // arithmetic they are parallel to the step (g_i'p = 0), so the block
    // was round-off; they sit out the ratio test until the working set
    // shrinks.
    let mut parallel: Vec<usize> = Vec::new();
    for _ in 0..QP_ITER_FACTOR * (g.nrows() + n) + 10 {
        let grad = hess * &z + q;
        let k = work.len();
        let rows = DMatrix::from_fn(k, n, |r, j| g[(work[r], j)]);
        // A failed solve means the working set leaves a direction of zero
        // curvature along which the objective falls (a semi-definite
        // Hessian: the extended governor's α, for one). Follow it to the
        // first row it meets; if none, the QP is unbounded.
        let Some(sol) = kkt_solve(hess, &grad, &rows, &DVector::zeros(k)) else {
            let Some(d) = flat_descent(hess, &grad, &rows) else {
                return (QpStatus::Failed, z);
            };
            let Some((t, i)) = first_block(g, h, &z, &d, &work, (&parallel, tol), f64::INFINITY)
            else {
                return (QpStatus::Failed, z);
            };
            z += &d * t;
            if !independent(g, &work, i) {
                return (QpStatus::Failed, z);
            }
            work.push(i);
            degenerate = t <= 1e-14;
            continue;
        };
        let p = sol.rows(0, n).into_owned();
        // With n independent rows in the working set the step is zero by
        // construction.
        // The step is zero when it is round-off of the solve, relative to
        // the point, in the scaled variables (unit Hessian diagonal, see
        // `solve_from`), so that no variable's units decide. A test on the
        // objective's decrease instead stopped 1e-6 short of the optimum:
        // the decrease is quadratic in the distance.
        let size = 1.0 + (0.5 * z.dot(&(hess * &z))).abs() + q.dot(&z).abs();
        if k == n || p.amax() <= QP_STEP_TOL * (1.0 + z.amax()) {
            // Stationary on the working set: drop a negative multiplier —
            // the most negative, or after a zero step the first (Bland's
            // rule: at a degenerate vertex the method could cycle).
            // Relative to the size of the objective: the rows of ibt's QPs
            // are dimensionless (gauges, `Fu u ≤ gu` over `gu`), so the
            // multipliers carry the objective's units and not the
            // variables'. An absolute bar of 1e-10 kept points whose true
            // multiplier was negative, 1e-6 from the optimum where the
            // curvature is that of a small `B`.
            let dual_tol = QP_DUAL_TOL * size;
            let negative = (0..k).filter(|&r| sol[n + r] < -dual_tol);
            let drop = if degenerate {
                negative.min_by_key(|&r| work[r])
            } else {
                negative.min_by(|&a, &b| sol[n + a].total_cmp(&sol[n + b]))
            };
            match drop {
                // Verified, not trusted: a skipped parallel row must not
                // have been crossed.
                None if (g * &z - h).max() <= FINAL_FEAS_TOL * scale => {
                    return (QpStatus::Optimal, z)
                }
                None => return (QpStatus::Failed, z),
                Some(r) => {
                    work.remove(r);
                    parallel.clear();
                    continue;
                }
            }
        }
        // Longest feasible step along p, at most 1.
        let (step, block) = match first_block(g, h, &z, &p, &work, (&parallel, tol), 1.0) {
            Some((t, i)) => (t, Some(i)),
            None => (1.0, None),
        };
        if let Some(i) = block {
            if !independent(g, &work, i) {
                if parallel.contains(&i) || cosine(g, i, &p) > PARALLEL_TOL {
                    return (QpStatus::Failed, z);
                }
                parallel.push(i);
                continue;
            }
        }
        degenerate = step <= 1e-14;
        z += &p * step;
        if let Some(i) = block {
            work.push(i);
        }
    }
    (QpStatus::Failed, z)
}

/// Every answer is verified feasible to this, relative to `1 + ‖h‖∞`:
/// the iterates' own round-off reaches a few 1e-12 (a bar of 2e-12 refused
/// good answers on the double integrator), a row taken as parallel may be
/// crossed by `QP_FEAS_TOL` more; the closed loop's bar is 1e-9.
pub const FINAL_FEAS_TOL: f64 = 1e-10;

/// An eigenvalue of the reduced Hessian below this, relative to the
/// largest, is zero curvature: dividing by a smaller one turns round-off of
/// the gradient into steps 1e9 times its size.
pub const CURVATURE_TOL: f64 = 1e-9;

/// The cosine between row `i` of `g` and the direction `p`.
fn cosine(g: &DMatrix<f64>, i: usize, p: &DVector<f64>) -> f64 {
    g.row(i).dot(&p.transpose()) / (g.row(i).norm() * p.norm()).max(f64::MIN_POSITIVE)
}

/// A blocking row that depends on the working set (to `INDEPENDENT_TOL`)
/// and meets the step at a cosine below this is parallel to it up to the
/// conditioning of that set; a larger cosine is a genuine block the method
/// cannot take. A row taken as parallel may be crossed by `QP_FEAS_TOL`
/// (relative), no more, and the result is verified before it is returned.
pub const PARALLEL_TOL: f64 = 1e-9;

/// Active-set guesses of [`solve_on_active_set`]: rows with a slack below
/// each of these (relative to `1 + ‖h‖∞`) at the guess count as active.
/// From the tightest: an interior-point point is accurate to ~1e-8, and a
/// wrong guess only makes the LP infeasible.
pub const ACTIVE_GUESS_TOLS: [f64; 4] = [1e-10, 1e-8, 1e-6, 1e-4];

/// The QP solved on an active set guessed from `guess` (an interior-point
/// point, or the last iterate of [`solve_from`]): the KKT conditions of a
/// convex QP restricted to the guess are linear — `H z + q + G_S'λ = 0`,
/// `λ ≥ 0`, the guessed rows within `ACTIVE_SLAB` of tight, `G z ≤ h` —
/// and any solution of them is optimal up to a duality gap
/// `Σ λ_i·slack_i ≤ ACTIVE_SLAB·Σλ`, which is verified. They go to the
/// verified simplex, which takes degenerate and dependent rows in its
/// stride where the active-set method gives up (200 of 600 rows tight at a
/// point-like feasible set of the triple integrator's governor). A slab,
/// not equalities: 200 equalities in 5 unknowns agree only to round-off.
pub fn solve_on_active_set(
    hess: &DMatrix<f64>,
    q: &DVector<f64>,
    g: &DMatrix<f64>,
    h: &DVector<f64>,
    guess: &DVector<f64>,
) -> Option<DVector<f64>> {
    let n = q.len();
    let rows = g.nrows();
    let scale = 1.0 + h.amax();
    let slack = h - g * guess;
    if !slack.iter().all(|s| s.is_finite()) {
        return None;
    }
    let slab = ACTIVE_SLAB * scale;
    for tol in ACTIVE_GUESS_TOLS {
        let active: Vec<usize> = (0..rows).filter(|&i| slack[i] <= tol * scale).collect();
        let s = active.len();
        // Variables (z, λ_S); equalities H z + G_S'λ = −q; inequalities
        // G z ≤ h, −G_S z ≤ −(h_S − slab), −λ ≤ 0.
        let mut e = DMatrix::zeros(n, n + s);
        e.view_mut((0, 0), (n, n)).copy_from(hess);
        for (c, &i) in active.iter().enumerate() {
            for j in 0..n {
                e[(j, n + c)] = g[(i, j)];
            }
        }
        let mut a = DMatrix::zeros(rows + 2 * s, n + s);
        let mut b = DVector::zeros(rows + 2 * s);
        a.view_mut((0, 0), (rows, n)).copy_from(g);
        b.rows_mut(0, rows).copy_from(h);
        for (c, &i) in active.iter().enumerate() {
            for j in 0..n {
                a[(rows + c, j)] = -g[(i, j)];
            }
            b[rows + c] = -(h[i] - slab);
            a[(rows + s + c, n + c)] = -1.0;
        }
        let lp = Lp {
            c: DVector::zeros(n + s),
            a,
            b,
            e,
            f: -q,
        };
        let Ok(sol) = lp.solve() else { continue };
        if sol.status != LpStatus::Optimal {
            continue;
        }
        let z = sol.x.rows(0, n).into_owned();
        let lambda = sol.x.rows(n, s);
        let slack_z = h - g * &z;
        let gap: f64 = active
            .iter()
            .enumerate()
            .map(|(c, &i)| lambda[c].max(0.0) * slack_z[i].max(0.0))
            .sum();
        let objective = q.dot(&z) + 0.5 * z.dot(&(hess * &z));
        if slack_z.min() >= -FINAL_FEAS_TOL * scale
            && gap <= ACTIVE_GAP_TOL * (1.0 + objective.abs())
        {
            // The LP's point is exact for rows moved by up to the slab;
            // polish it on the rows that carry a multiplier (equalities,
            // solved by the null-space method), and keep the polished
            // point when it is still feasible with multipliers ≥ 0.
            let top = lambda.amax();
            let carry: Vec<usize> = active
                .iter()
                .enumerate()
                .filter(|&(c, _)| lambda[c] > POLISH_MULTIPLIER * top)
                .map(|(_, &i)| i)
                .collect();
            let r = DMatrix::from_fn(carry.len(), n, |a, j| g[(carry[a], j)]);
            let rhs = DVector::from_fn(carry.len(), |a, _| h[carry[a]]);
            if let Some(sol) = kkt_solve(hess, q, &r, &rhs) {
                let zp = sol.rows(0, n).into_owned();
                let lp_ok = sol
                    .rows(n, carry.len())
                    .iter()
                    .all(|&l| l >= -POLISH_MULTIPLIER * (1.0 + top));
                if lp_ok && (g * &zp - h).max() <= FINAL_FEAS_TOL * scale {
                    return Some(zp);
                }
            }
            return Some(z);
        }
    }
    None
}

/// Width of the slab `h_i − ACTIVE_SLAB·(1 + ‖h‖∞) ≤ g_i z ≤ h_i` that
/// stands for "row i active" in [`solve_on_active_set`]: above the room
/// the online controller adds to thin sets (3e-13), far below anything a
/// user can see.
pub const ACTIVE_SLAB: f64 = 1e-12;
/// Multipliers below this, relative to the largest, do not make their row
/// an equality of the polishing solve in [`solve_on_active_set`].
pub const POLISH_MULTIPLIER: f64 = 1e-9;
/// Largest duality gap `Σ λ_i·slack_i`, relative to `1 + |objective|`, of
/// an answer of [`solve_on_active_set`].
pub const ACTIVE_GAP_TOL: f64 = 1e-10;

/// The first row outside `work` that the ray `z + t·p` meets for
/// `t < limit`: `(t, row)`; ties (a degenerate vertex, step zero) go to the
/// smallest row index.
fn first_block(
    g: &DMatrix<f64>,
    h: &DVector<f64>,
    z: &DVector<f64>,
    p: &DVector<f64>,
    work: &[usize],
    (parallel, room): (&[usize], f64),
    limit: f64,
) -> Option<(f64, usize)> {
    let (mut step, mut block) = (limit, None);
    for i in 0..g.nrows() {
        if work.contains(&i) {
            continue;
        }
        // A row taken as parallel may be crossed by `room`, no more.
        let extra = if parallel.contains(&i) { room } else { 0.0 };
        let gp = g.row(i).dot(&p.transpose());
        // Along an unlimited ray (a flat direction) every row that the ray
        // approaches at all may block: a bar on g_i'p would let a step of
        // 1e12 cross a row met at a grazing angle.
        let bar = if limit.is_finite() {
            1e-14 * (1.0 + g.row(i).amax())
        } else {
            0.0
        };
        if gp > bar {
            let t = ((h[i] - g.row(i).dot(&z.transpose())).max(0.0) + extra) / gp;
            if t < step - 1e-15 {
                step = t;
                block = Some(i);
            }
        }
    }
    block.map(|i| (step, i))
}

/// A direction `d` with `R d = 0`, `d'Hd = 0` and `grad'd < 0`, scaled like
/// `grad`, when the working rows `R` leave one (the case in which
/// [`kkt_solve`] reports no solution for a bounded QP).
fn flat_descent(
    hess: &DMatrix<f64>,
    grad: &DVector<f64>,
    rows: &DMatrix<f64>,
) -> Option<DVector<f64>> {
    let n = grad.len();
    let svd = padded_svd(rows, n);
    let v_t = svd.v_t?;
    let sigma = svd.singular_values;
    let cut = RANK_TOL * sigma.max().max(f64::MIN_POSITIVE);
    let null: Vec<usize> = (0..sigma.len()).filter(|&j| sigma[j] <= cut).collect();
    if null.is_empty() {
        return None;
    }
    let zb = DMatrix::from_fn(n, null.len(), |i, c| v_t[(null[c], i)]);
    let eig = (zb.transpose() * hess * &zb).symmetric_eigen();
    let top = eig.eigenvalues.amax().max(f64::MIN_POSITIVE);
    let rhs = -(zb.transpose() * grad);
    let mut w = DVector::zeros(null.len());
    for (i, &lam) in eig.eigenvalues.iter().enumerate() {
        if lam <= CURVATURE_TOL * top {
            let e = eig.eigenvectors.column(i);
            w += e * e.dot(&rhs);
        }
    }
    let d = zb * w;
    (d.norm() > KKT_RESIDUAL * (1.0 + grad.amax())).then_some(d)
}

/// The SVD of `rows` padded with zero rows to at least `n` rows, which
/// gives the full `V` (a basis of the null space as well as the row space).
fn padded_svd(
    rows: &DMatrix<f64>,
    n: usize,
) -> nalgebra::linalg::SVD<f64, nalgebra::Dyn, nalgebra::Dyn> {
    let k = rows.nrows();
    let mut padded = DMatrix::zeros(k.max(n), n);
    padded.rows_mut(0, k).copy_from(rows);
    padded.svd(true, true)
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
    let svd = padded_svd(rows, n);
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
            if lam > CURVATURE_TOL * top {
                w += e * (proj / lam);
            } else if proj.abs() > KKT_RESIDUAL * scale {
                return None; // descent along a flat direction: unbounded
            }
        }
        z += zb * w;
    }
    // Multipliers: R'λ = −(Hz + q), least norm: λ = U Σ⁻¹ V'(−(Hz + q)).
    let grad = hess * &z + q;
    // R'λ = −grad through the SVD, refined twice: nalgebra's SVD factors
    // can be accurate to 1e-8 only, and one refinement step on the
    // residual recovers the lost digits.
    let pinv_t = |v: &DVector<f64>| {
        let mut out = DVector::zeros(k);
        for &j in &range {
            out += u.column(j).rows(0, k) * (v_col(j).dot(v) / sigma[j]);
        }
        out
    };
    let mut lambda = pinv_t(&-&grad);
    for _ in 0..2 {
        let residual = -(&grad + rows.transpose() * &lambda);
        lambda += pinv_t(&residual);
    }
    // Backward error: on a working set with cond(R) ~ 1e9 the multipliers
    // are large and only their residual relative to ‖R‖·‖λ‖ is small.
    let backward = scale + sigma.max() * lambda.amax();
    if (&grad + rows.transpose() * &lambda).amax() > KKT_RESIDUAL * backward {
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

/// A row joins the working set only if the set stays this far from rank
/// deficient (smallest over largest singular value): nearer, the least-norm
/// multipliers reach 1e5 times the gradient and their residual is no
/// longer round-off (seen on the triple integrator's extended governor at
/// 1e-10).
pub const INDEPENDENT_TOL: f64 = 1e-10;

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
    sv.min() > INDEPENDENT_TOL * sv.max().max(1e-300)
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
