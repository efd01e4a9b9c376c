//! A dense two-phase revised simplex for LPs in standard form
//!
//! ```text
//!     minimize c'x   subject to   A x = b,   x ≥ 0.
//! ```
//!
//! Why our own: parametric analysis needs exact optimal *bases*, which an
//! interior-point solver does not give. The engine is small on purpose; the
//! front end in [`crate::lp`] solves every inequality-form LP of the project
//! through its dual, so the basis has one row per primal variable and stays
//! tiny (a few rows, up to very many columns).
//!
//! Pivoting: Dantzig's rule (most negative reduced cost); after a run of
//! `BLAND_AFTER · rows` consecutive degenerate pivots (steps of length zero)
//! the next degenerate pivots are chosen by Bland's rule until one makes
//! progress. A cycle consists of degenerate pivots only, and Bland's rule
//! admits no cycle, so the method terminates. An optimum to `OPT_TOL` is
//! then cleaned up: a few more pivots on any reduced cost below
//! `-CLEAN_TOL`, so that the primal point crosses no row by more than
//! round-off (kept only if they finish).

/// Entries of magnitude below this are not used as pivots. The tableau data
/// are O(1) after the front end's scaling, so this is far above round-off
/// (1e-16) yet far below any meaningful coefficient.
pub const PIVOT_TOL: f64 = 1e-9;
/// A reduced cost above `-OPT_TOL` counts as non-negative (optimality).
pub const OPT_TOL: f64 = 1e-10;
/// After phase two, the clean-up pivots take every reduced cost below
/// `-CLEAN_TOL`: about ten times the round-off of a reduced cost on the
/// scaled data. A reduced cost of the dual is the slack of a primal row,
/// so one in `(-OPT_TOL, -CLEAN_TOL)` is a primal point outside a row by
/// more than round-off. Seen: a vertex LP (17) of `vehicle_lateral` with
/// the yaw moment 3e-9 of its size beyond its bound (for an objective
/// better by 4e-12), which the closed loop, where nothing contracts on
/// ∂Ωv, carried out of X by 1.6e-8; and at 1e-13 still, a restoration of
/// the double integrator's governor whose `s*` came out 2.3e-14 against
/// an exact 3.5e-14, so that the online and the runtime's relaxation
/// differed and their closed loops drifted apart by 5e-8 over `paper.toml`.
pub const CLEAN_TOL: f64 = 1e-15;
/// Pivots the clean-up may take, per row (plus ten): it starts at an
/// optimum to `OPT_TOL`, so a few pivots finish it; if it does not
/// finish, the phase-two basis stands.
const CLEAN_PIVOTS: usize = 2;
/// Phase one ends infeasible when the artificial sum exceeds this, relative
/// to `1 + ‖b‖∞`.
pub const FEAS_TOL: f64 = 1e-9;

/// Consecutive degenerate pivots (per row, plus ten) after which a run is
/// taken for a cycle of Bland's rule on round-off: the solve stops, and the
/// front end re-solves on a perturbed right-hand side.
pub const STALL_LIMIT: usize = 50;

/// How far below zero Harris' ratio test lets a basic variable go (scaled
/// data): two orders below the front end's verification tolerance, so that
/// clamping such a basic to zero at the end stays invisible to it.
pub const HARRIS_TOL: f64 = 1e-11;

/// Consecutive degenerate pivots (per row) allowed under Dantzig's rule
/// before Bland's rule takes over. Bland's rule on every degenerate pivot
/// is correct but slow (85 phase-one pivots on a 6-row restoration LP);
/// a cycle is an endless run of degenerate pivots, so switching only on a
/// long run still admits none.
pub const BLAND_AFTER: usize = 2;

/// How the simplex treats degeneracy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pricing {
    /// Dantzig's rule, Bland's after a long degenerate run (the default:
    /// fast, and in exact arithmetic it cannot cycle).
    DantzigThenBland,
    /// The same on a right-hand side perturbed by [`PERTURBATION`]
    /// (relative, a fixed pseudo-random pattern), then the final basis
    /// evaluated on the true one. In floating point Bland's rule can still
    /// cycle on a vertex where hundreds of rows meet (a 3,219-row support
    /// LP of a 5-state set stalled for 160,000 pivots): the perturbation
    /// makes every vertex simple, so every pivot makes progress.
    Perturbed,
}

/// Relative size of the perturbation of [`Pricing::Perturbed`]: far above
/// round-off, so that it separates the rows meeting at a vertex, and far
/// below the front end's verification tolerance.
pub const PERTURBATION: f64 = 1e-11;

/// How a standard-form solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StdStatus {
    Optimal,
    Infeasible,
    Unbounded,
    /// The pivot cap was reached: never expected with Bland's rule, reported
    /// rather than looping.
    IterationLimit,
}

use nalgebra::{DMatrix, DVector};

/// The result of [`solve_standard`].
#[derive(Debug, Clone)]
pub struct StdSolution {
    pub status: StdStatus,
    /// Primal point (length = number of columns); meaningful when optimal.
    pub x: Vec<f64>,
    /// Simplex multipliers `π` with `c_j − π'A_j ≥ 0` at the optimum.
    pub pi: Vec<f64>,
    /// Basic column of each row; `None` for a redundant row whose artificial
    /// stays basic at zero.
    pub basis: Vec<Option<usize>>,
    pub objective: f64,
    /// When unbounded: `d ≥ 0`, `A d = 0`, `c'd < 0`.
    pub ray: Option<Vec<f64>>,
}

/// Revised simplex state. The problem always has few rows (one per primal
/// variable of the front end) and many columns, so the `rows × rows` basis
/// is refactored from the original data at every iteration: nothing
/// accumulates round-off, and an iteration costs `O(rows · cols)` for pricing,
/// the same as a tableau pivot.
struct Revised<'a> {
    rows: usize,
    cols: usize,
    /// Column-major `rows × cols` (column `j` is `a[j·rows..(j+1)·rows]`:
    /// pricing reads whole columns), rows already sign-adjusted so that
    /// `b ≥ 0`.
    a: &'a [f64],
    b: &'a [f64],
    /// `1 + ‖b‖∞`, the scale of the basics' feasibility.
    b_size: f64,
    basis: Vec<usize>, // column index; `cols + i` is the artificial of row i
}

/// Basis quantities at one iteration.
struct Point {
    lu: nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>,
    x_b: DVector<f64>,
    y: DVector<f64>,
}

impl Revised<'_> {
    fn column(&self, j: usize) -> DVector<f64> {
        if j >= self.cols {
            let mut e = DVector::zeros(self.rows);
            e[j - self.cols] = 1.0;
            e
        } else {
            DVector::from_column_slice(&self.a[j * self.rows..(j + 1) * self.rows])
        }
    }

    fn dot_column(&self, y: &DVector<f64>, j: usize) -> f64 {
        if j >= self.cols {
            y[j - self.cols]
        } else {
            let col = &self.a[j * self.rows..(j + 1) * self.rows];
            col.iter().zip(y.iter()).map(|(a, y)| a * y).sum()
        }
    }

    fn factor(&self, cost: &dyn Fn(usize) -> f64) -> Option<Point> {
        let m = self.rows;
        let mut bm = DMatrix::zeros(m, m);
        for (k, &j) in self.basis.iter().enumerate() {
            bm.set_column(k, &self.column(j));
        }
        let lu = bm.clone().lu();
        let x_b = lu.solve(&DVector::from_column_slice(self.b))?;
        let c_b = DVector::from_iterator(m, self.basis.iter().map(|&j| cost(j)));
        let y = bm.transpose().lu().solve(&c_b)?;
        Some(Point { lu, x_b, y })
    }

    /// Harris' two-pass ratio test for entering column `q`: the bound
    /// `θ = min (x_i + δ)/w_i` with basics allowed `δ = FEAS_TOL` below zero,
    /// then, among the rows whose own ratio is within `θ`, the largest pivot
    /// `w_i` (ties: the smallest basic index, as Bland's rule needs). A
    /// large pivot keeps the next basis well conditioned; the smallest
    /// ratio alone can pick a pivot of 1e-9 and throw the basics far
    /// negative.
    ///
    /// Under Bland's rule (`bland`) the bound has no slack (`δ = 0`): the
    /// smallest ratio, ties to the smallest basic index, which is the rule
    /// whose termination is proven.
    ///
    /// The rows with `0 < w_i ≤ PIVOT_TOL` cannot leave, but a long step
    /// moves their basics too: one the step would take below
    /// `−FEAS_TOL·(1 + ‖b‖∞)` blocks the column ([`Leave::Blocked`]). Seen:
    /// a step of 3,903 across a row with `w = 7.3e-10` took an artificial to
    /// −2.8e-6, and phase one ended on a basis with a basic at −1 (the
    /// Chebyshev LP of a sliver region of a 3-state system).
    fn leaving(&self, pt: &Point, q: usize, bland: bool) -> Leave {
        let Some(w) = pt.lu.solve(&self.column(q)) else {
            return Leave::Blocked;
        };
        // The bound uses the basics as they are: one already `δ` below zero
        // allows no step, so round-off never accumulates below `−δ`.
        let delta = if bland { 0.0 } else { HARRIS_TOL };
        let bound = (0..self.rows)
            .filter(|&i| w[i] > PIVOT_TOL)
            .map(|i| ((pt.x_b[i] + delta) / w[i]).max(0.0))
            .fold(f64::INFINITY, f64::min)
            * (1.0 + 1e-12);
        if !bound.is_finite() {
            return Leave::Unbounded;
        }
        let mut best: Option<usize> = None;
        for i in 0..self.rows {
            if w[i] > PIVOT_TOL && pt.x_b[i].max(0.0) / w[i] <= bound {
                let keep = |b: usize| {
                    let smaller_index = self.basis[b] < self.basis[i];
                    if bland {
                        smaller_index
                    } else {
                        w[b] > w[i] || (w[b] == w[i] && smaller_index)
                    }
                };
                best = match best {
                    Some(b) if keep(b) => Some(b),
                    _ => Some(i),
                };
            }
        }
        let Some(r) = best else {
            return Leave::Unbounded;
        };
        let step = pt.x_b[r].max(0.0) / w[r];
        let floor = -FEAS_TOL * self.b_size;
        let blocker = (0..self.rows)
            .filter(|&i| w[i] > 0.0 && w[i] <= PIVOT_TOL && pt.x_b[i] - step * w[i] < floor)
            .min_by(|&a, &b| (pt.x_b[a].max(0.0) / w[a]).total_cmp(&(pt.x_b[b].max(0.0) / w[b])));
        match blocker {
            Some(i) => Leave::BlockedBy(i, pt.x_b[i].max(0.0) / w[i]),
            None => Leave::Row(r, step),
        }
    }

    /// Simplex iterations for `cost` over the columns `allowed` admits.
    fn iterate(
        &mut self,
        cost: &dyn Fn(usize) -> f64,
        allowed: &dyn Fn(usize) -> bool,
        budget: &mut usize,
        opt_tol: f64,
    ) -> Result<Point, IterEnd> {
        let ncand = self.cols + self.rows;
        let mut in_basis = vec![false; ncand];
        let mut reduced = vec![0.0; ncand];
        let mut blocked: Vec<usize> = Vec::new();
        let mut stall = 0;
        loop {
            let pt = self.factor(cost).ok_or(IterEnd::Singular)?;
            in_basis.iter_mut().for_each(|b| *b = false);
            for &j in &self.basis {
                in_basis[j] = true;
            }
            // Reduced costs of the candidates, priced once per iteration.
            let candidate = |j: usize| allowed(j) && !in_basis[j];
            for (j, d) in reduced.iter_mut().enumerate() {
                *d = if candidate(j) {
                    cost(j) - self.dot_column(&pt.y, j)
                } else {
                    0.0
                };
            }
            // Dantzig's candidate (the first of the most negative), passing
            // over the columns whose step is blocked.
            blocked.clear();
            let mut first_blocked = None;
            let open = |j: usize, blocked: &[usize]| reduced[j] < -opt_tol && !blocked.contains(&j);
            let choice = loop {
                let Some(q) = (0..ncand)
                    .filter(|&j| open(j, &blocked))
                    .min_by(|&a, &b| reduced[a].total_cmp(&reduced[b]))
                else {
                    break None;
                };
                match self.leaving(&pt, q, false) {
                    Leave::Blocked => blocked.push(q),
                    Leave::BlockedBy(i, ratio) => {
                        first_blocked.get_or_insert((q, Leave::Row(i, ratio)));
                        blocked.push(q)
                    }
                    leave => break Some((q, leave)),
                }
            };
            let choice = choice.or(first_blocked.take());
            let Some((mut q, mut leave)) = choice else {
                // Every improving column blocked: numerical trouble, for the
                // perturbed re-solve.
                return if blocked.is_empty() {
                    Ok(pt)
                } else {
                    Err(IterEnd::Singular)
                };
            };
            if matches!(leave, Leave::Row(_, ratio) if ratio <= FEAS_TOL) {
                stall += 1;
                if stall > STALL_LIMIT * (self.rows + 10) {
                    // Bland's rule cycling on round-off: give up, for the
                    // perturbed re-solve.
                    return Err(IterEnd::Limit);
                }
                if stall > BLAND_AFTER * self.rows {
                    // A long run of degenerate steps: Bland's rule, under
                    // which the run cannot cycle.
                    if let Some((j, l)) = (0..ncand)
                        .filter(|&j| open(j, &blocked))
                        .map(|j| (j, self.leaving(&pt, j, true)))
                        .find(|(_, l)| matches!(l, Leave::Row(..) | Leave::Unbounded))
                    {
                        (q, leave) = (j, l);
                    }
                }
            } else {
                stall = 0;
            }
            let Leave::Row(r, _) = leave else {
                return Err(IterEnd::Unbounded(q, Box::new(pt)));
            };
            if *budget == 0 {
                return Err(IterEnd::Limit);
            }
            *budget -= 1;
            self.basis[r] = q;
        }
    }
}

/// The ratio test's answer for an entering column.
enum Leave {
    /// The row that leaves, and the step.
    Row(usize, f64),
    /// No row bounds the step.
    Unbounded,
    /// The column could not be solved for in the basis.
    Blocked,
    /// The step would take the basic of this row, which cannot leave (its
    /// pivot is below `PIVOT_TOL`), below zero; with the row's own ratio,
    /// the step to pivot on it if no other column is open.
    BlockedBy(usize, f64),
}

enum IterEnd {
    Unbounded(usize, Box<Point>),
    Limit,
    Singular,
}

/// Solves `min c'x s.t. A x = b, x ≥ 0`; `a` is row-major `rows × cols`.
pub fn solve_standard(a: &[f64], b: &[f64], c: &[f64]) -> StdSolution {
    solve_standard_with(a, b, c, Pricing::DantzigThenBland)
}

/// [`solve_standard`] with a chosen pricing rule.
///
/// When infeasible, `pi` holds phase one's multipliers: `π'A_j ≤ 0` for
/// every column and `π'b > 0`, a Farkas certificate of infeasibility.
pub fn solve_standard_with(a: &[f64], b: &[f64], c: &[f64], pricing: Pricing) -> StdSolution {
    let rows = b.len();
    let cols = c.len();
    assert_eq!(a.len(), rows * cols, "matrix size");
    // Rows with negative right-hand side are negated so that the artificial
    // basis is feasible; `sign` remembers it for the multipliers.
    let sign: Vec<f64> = b
        .iter()
        .map(|&v| if v < 0.0 { -1.0 } else { 1.0 })
        .collect();
    let mut sa = vec![0.0; rows * cols];
    for i in 0..rows {
        for j in 0..cols {
            sa[j * rows + i] = a[i * cols + j] * sign[i];
        }
    }
    let sb: Vec<f64> = b.iter().zip(&sign).map(|(v, s)| v * s).collect();
    let perturbed: Vec<f64> = match pricing {
        Pricing::DantzigThenBland => sb.clone(),
        Pricing::Perturbed => (0..rows)
            .map(|i| sb[i] + PERTURBATION * (1.0 + sb[i]) * (0.5 + (i as f64 * 0.618_034).fract()))
            .collect(),
    };
    let mut lp = Revised {
        rows,
        cols,
        a: &sa,
        b: &perturbed,
        b_size: 1.0 + sb.iter().fold(0.0_f64, |m, v| m.max(v.abs())),
        basis: (cols..cols + rows).collect(),
    };
    let mut budget = 50 * (rows + cols) + 1000;
    let fail = |status: StdStatus| StdSolution {
        status,
        x: vec![0.0; cols],
        pi: vec![0.0; rows],
        basis: vec![None; rows],
        objective: f64::NAN,
        ray: None,
    };

    // Phase one: minimize the sum of the artificials.
    let phase1 = |j: usize| if j >= cols { 1.0 } else { 0.0 };
    let pt = match lp.iterate(&phase1, &|j| j < cols, &mut budget, OPT_TOL) {
        Ok(pt) => pt,
        // Phase one is bounded below by zero: anything else is numerical.
        Err(_) => return fail(StdStatus::IterationLimit),
    };
    let bscale = 1.0 + b.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let infeas: f64 = lp
        .basis
        .iter()
        .zip(pt.x_b.iter())
        .filter(|(&j, _)| j >= cols)
        .map(|(_, v)| v.max(0.0))
        .sum();
    if infeas > FEAS_TOL * bscale {
        // Phase one's optimal multipliers: reduced costs `0 − π'A_j ≥ 0` of
        // the structural columns and `π'b` = the artificial sum > 0.
        return StdSolution {
            pi: (0..rows).map(|i| pt.y[i] * sign[i]).collect(),
            ..fail(StdStatus::Infeasible)
        };
    }
    // Drive the artificials out of the basis; a row of B⁻¹A with no
    // structural entry left is linearly dependent, and its artificial stays
    // basic at zero for good (no entering column touches that row).
    for r in 0..rows {
        if lp.basis[r] < cols {
            continue;
        }
        let mut e = DVector::zeros(rows);
        e[r] = 1.0;
        // Row r of B⁻¹: solve B' z = e_r.
        let mut bm = DMatrix::zeros(rows, rows);
        for (k, &j) in lp.basis.iter().enumerate() {
            bm.set_column(k, &lp.column(j));
        }
        let Some(z) = bm.transpose().lu().solve(&e) else {
            return fail(StdStatus::IterationLimit);
        };
        let mut best = (PIVOT_TOL, None);
        for j in (0..cols).filter(|j| !lp.basis.contains(j)) {
            let v = lp.dot_column(&z, j).abs();
            if v > best.0 {
                best = (v, Some(j));
            }
        }
        if let Some(j) = best.1 {
            lp.basis[r] = j;
        }
    }

    // Phase two on the true costs; artificials may not re-enter.
    let phase2 = |j: usize| if j < cols { c[j] } else { 0.0 };
    let mut end = lp.iterate(&phase2, &|j| j < cols, &mut budget, OPT_TOL);
    if pricing == Pricing::Perturbed {
        // The optimal basis of the perturbed problem, on the true data.
        lp.b = &sb;
        if end.is_ok() {
            end = lp.factor(&phase2).ok_or(IterEnd::Singular);
        }
    }
    // Clean-up (CLEAN_TOL): on from the optimal basis with the tight
    // tolerance; the phase-two basis stands if it does not finish.
    if end.is_ok() {
        let kept = lp.basis.clone();
        let mut pivots = CLEAN_PIVOTS * rows + 10;
        match lp.iterate(&phase2, &|j| j < cols, &mut pivots, CLEAN_TOL) {
            Ok(pt) => end = Ok(pt),
            Err(_) => lp.basis = kept,
        }
    }
    let basis: Vec<Option<usize>> = lp.basis.iter().map(|&j| (j < cols).then_some(j)).collect();
    let primal = |pt: &Point| {
        let mut x = vec![0.0; cols];
        for (k, &j) in lp.basis.iter().enumerate() {
            if j < cols {
                x[j] = pt.x_b[k].max(0.0);
            }
        }
        x
    };
    match end {
        Ok(pt) => {
            let x = primal(&pt);
            StdSolution {
                status: StdStatus::Optimal,
                objective: x.iter().zip(c).map(|(a, b)| a * b).sum(),
                pi: (0..rows).map(|i| pt.y[i] * sign[i]).collect(),
                x,
                basis,
                ray: None,
            }
        }
        Err(IterEnd::Unbounded(q, pt)) => {
            let w = pt
                .lu
                .solve(&lp.column(q))
                .unwrap_or_else(|| DVector::zeros(rows));
            let mut d = vec![0.0; cols];
            d[q] = 1.0;
            for (k, &j) in lp.basis.iter().enumerate() {
                if j < cols {
                    // No entry of w exceeds PIVOT_TOL here (no ratio test
                    // row); the ones in (0, PIVOT_TOL] are round-off of
                    // zeros. The caller verifies `A d = 0` all the same.
                    d[j] = (-w[k]).max(0.0);
                }
            }
            StdSolution {
                status: StdStatus::Unbounded,
                x: primal(&pt),
                pi: (0..rows).map(|i| pt.y[i] * sign[i]).collect(),
                basis,
                objective: f64::NEG_INFINITY,
                ray: Some(d),
            }
        }
        Err(_) => fail(StdStatus::IterationLimit),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_known_lp() {
        // min -x1 - x2  s.t. x1 + 2x2 + s1 = 4, 3x1 + x2 + s2 = 6.
        // Optimum at x = (1.6, 1.2), objective -2.8 (closed form).
        let a = [1.0, 2.0, 1.0, 0.0, 3.0, 1.0, 0.0, 1.0];
        let s = solve_standard(&a, &[4.0, 6.0], &[-1.0, -1.0, 0.0, 0.0]);
        assert_eq!(s.status, StdStatus::Optimal);
        assert!((s.objective + 2.8).abs() < 1e-12);
        assert!((s.x[0] - 1.6).abs() < 1e-12 && (s.x[1] - 1.2).abs() < 1e-12);
        // Dual feasibility: c_j - π'A_j ≥ 0.
        let c = [-1.0, -1.0, 0.0, 0.0];
        for j in 0..4 {
            let r = c[j] - s.pi[0] * a[j] - s.pi[1] * a[4 + j];
            assert!(r > -1e-12);
        }
    }

    #[test]
    fn infeasible_and_unbounded() {
        // x1 + x2 = -1 with x ≥ 0 is infeasible.
        let s = solve_standard(&[1.0, 1.0], &[-1.0], &[0.0, 0.0]);
        assert_eq!(s.status, StdStatus::Infeasible);
        // min -x1 s.t. x1 - x2 = 0 is unbounded along (1, 1).
        let s = solve_standard(&[1.0, -1.0], &[0.0], &[-1.0, 0.0]);
        assert_eq!(s.status, StdStatus::Unbounded);
        let d = s.ray.unwrap();
        assert!(d[0] - d[1] == 0.0 && -d[0] < 0.0);
    }

    #[test]
    fn beales_cycling_example_terminates_at_the_optimum() {
        // Beale (1955): Dantzig's rule with a naive ratio tie-break cycles
        // on it. Optimum −5/4 at x1 = 3/4, x4 = 1, x6 = 1 (closed form).
        #[rustfmt::skip]
        let a = [
            1.0, 0.0, 0.0, 0.25, -8.0, -1.0, 9.0,
            0.0, 1.0, 0.0, 0.5, -12.0, -0.5, 3.0,
            0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0,
        ];
        let c = [0.0, 0.0, 0.0, -0.75, 20.0, -0.5, 6.0];
        let s = solve_standard(&a, &[0.0, 0.0, 1.0], &c);
        assert_eq!(s.status, StdStatus::Optimal);
        assert!((s.objective + 1.25).abs() < 1e-12, "{}", s.objective);
    }

    #[test]
    fn dependent_rows_are_tolerated() {
        // The second row is twice the first.
        let a = [1.0, 1.0, 2.0, 2.0];
        let s = solve_standard(&a, &[1.0, 2.0], &[1.0, 2.0]);
        assert_eq!(s.status, StdStatus::Optimal);
        assert!((s.objective - 1.0).abs() < 1e-12);
    }
}
