//! A dense two-phase tableau simplex for LPs in standard form
//!
//! ```text
//!     minimize c'x   subject to   A x = b,   x ≥ 0.
//! ```
//!
//! Why our own: parametric analysis needs exact optimal *bases*, which an
//! interior-point solver does not give. The engine is small on purpose; the
//! front end in [`crate::lp`] solves every inequality-form LP of the project
//! through its dual, so the tableau has one row per primal variable and stays
//! tiny (a few rows, a few hundred columns).
//!
//! Pivoting: Dantzig's rule (most negative reduced cost) while pivots make
//! progress; any pivot whose step would be zero (a degenerate pivot) is chosen
//! by Bland's rule instead. A cycle consists of degenerate pivots only, and
//! Bland's rule admits no cycle, so the method terminates.

/// Entries of magnitude below this are not used as pivots. The tableau data
/// are O(1) after the front end's scaling, so this is far above round-off
/// (1e-16) yet far below any meaningful coefficient.
pub const PIVOT_TOL: f64 = 1e-9;
/// A reduced cost above `-OPT_TOL` counts as non-negative (optimality).
pub const OPT_TOL: f64 = 1e-10;
/// Phase one ends infeasible when the artificial sum exceeds this, relative
/// to `1 + ‖b‖∞`.
pub const FEAS_TOL: f64 = 1e-9;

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

/// Tableau `[B⁻¹A | B⁻¹ | B⁻¹b]` with a reduced-cost row. Artificial columns
/// are kept to the end so that `π = −(reduced costs of the artificials)`.
struct Tableau {
    rows: usize,
    cols: usize, // structural columns
    width: usize,
    t: Vec<f64>,
    obj: Vec<f64>,
    basis: Vec<usize>,
}

impl Tableau {
    fn at(&self, i: usize, j: usize) -> f64 {
        self.t[i * self.width + j]
    }
    fn rhs(&self, i: usize) -> f64 {
        self.t[i * self.width + self.width - 1]
    }
    fn is_artificial(&self, j: usize) -> bool {
        j >= self.cols && j < self.cols + self.rows
    }

    fn pivot(&mut self, r: usize, q: usize) {
        let w = self.width;
        let p = self.t[r * w + q];
        for v in &mut self.t[r * w..(r + 1) * w] {
            *v /= p;
        }
        let (before, rest) = self.t.split_at_mut(r * w);
        let (prow, after) = rest.split_at_mut(w);
        for row in before.chunks_mut(w).chain(after.chunks_mut(w)) {
            let f = row[q];
            if f != 0.0 {
                for (v, pv) in row.iter_mut().zip(prow.iter()) {
                    *v -= f * pv;
                }
                row[q] = 0.0;
            }
        }
        let f = self.obj[q];
        if f != 0.0 {
            for (v, pv) in self.obj.iter_mut().zip(prow.iter()) {
                *v -= f * pv;
            }
            self.obj[q] = 0.0;
        }
        // Round-off may push a zero right-hand side slightly negative.
        let last = w - 1;
        for i in 0..self.rows {
            if self.t[i * w + last] < 0.0 && self.t[i * w + last] > -FEAS_TOL {
                self.t[i * w + last] = 0.0;
            }
        }
        self.basis[r] = q;
    }

    /// Ratio test for entering column `q`: the row with the smallest ratio,
    /// ties broken by the smallest basic index (Bland).
    fn leaving_row(&self, q: usize) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for i in 0..self.rows {
            let a = self.at(i, q);
            if a > PIVOT_TOL {
                let ratio = self.rhs(i).max(0.0) / a;
                best = match best {
                    None => Some((i, ratio)),
                    Some((bi, br)) => {
                        let tie = (ratio - br).abs() <= 1e-12 * (1.0 + br.abs());
                        if ratio < br && !tie || tie && self.basis[i] < self.basis[bi] {
                            Some((i, ratio))
                        } else {
                            Some((bi, br))
                        }
                    }
                };
            }
        }
        best
    }

    /// Runs simplex iterations on the current objective row. `allowed`
    /// decides which columns may enter. Returns the entering column of an
    /// unbounded direction, if one is found.
    fn iterate(
        &mut self,
        allowed: &dyn Fn(usize) -> bool,
        budget: &mut usize,
    ) -> Result<(), IterEnd> {
        let ncand = self.cols + self.rows;
        loop {
            // Dantzig's candidate.
            let mut q = None;
            let mut best = -OPT_TOL;
            for j in 0..ncand {
                if allowed(j) && self.obj[j] < best {
                    best = self.obj[j];
                    q = Some(j);
                }
            }
            let Some(mut q) = q else { return Ok(()) };
            let mut leave = self.leaving_row(q);
            if matches!(leave, Some((_, ratio)) if ratio <= FEAS_TOL) {
                // Degenerate step: choose by Bland's rule (anti-cycling).
                q = (0..ncand)
                    .find(|&j| allowed(j) && self.obj[j] < -OPT_TOL)
                    .expect("a candidate exists");
                leave = self.leaving_row(q);
            }
            let Some((r, _)) = leave else {
                return Err(IterEnd::Unbounded(q));
            };
            if *budget == 0 {
                return Err(IterEnd::Limit);
            }
            *budget -= 1;
            self.pivot(r, q);
        }
    }

    fn set_objective(&mut self, cost: &dyn Fn(usize) -> f64) {
        let w = self.width;
        for j in 0..w {
            self.obj[j] = if j < w - 1 { cost(j) } else { 0.0 };
        }
        for i in 0..self.rows {
            let cb = cost(self.basis[i]);
            if cb != 0.0 {
                for j in 0..w {
                    self.obj[j] -= cb * self.t[i * w + j];
                }
            }
        }
    }
}

enum IterEnd {
    Unbounded(usize),
    Limit,
}

/// Solves `min c'x s.t. A x = b, x ≥ 0`; `a` is row-major `rows × cols`.
pub fn solve_standard(a: &[f64], b: &[f64], c: &[f64]) -> StdSolution {
    let rows = b.len();
    let cols = c.len();
    assert_eq!(a.len(), rows * cols, "matrix size");
    let width = cols + rows + 1;
    // Rows with negative right-hand side are negated so that the artificial
    // basis is feasible; `sign` remembers it for the multipliers.
    let sign: Vec<f64> = b
        .iter()
        .map(|&v| if v < 0.0 { -1.0 } else { 1.0 })
        .collect();
    let mut t = vec![0.0; rows * width];
    for i in 0..rows {
        for j in 0..cols {
            t[i * width + j] = sign[i] * a[i * cols + j];
        }
        t[i * width + cols + i] = 1.0;
        t[i * width + width - 1] = sign[i] * b[i];
    }
    let mut tab = Tableau {
        rows,
        cols,
        width,
        t,
        obj: vec![0.0; width],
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
    tab.set_objective(&|j| if j >= cols { 1.0 } else { 0.0 });
    match tab.iterate(&|j| j < cols, &mut budget) {
        Ok(()) => {}
        Err(IterEnd::Limit) => return fail(StdStatus::IterationLimit),
        // Phase one is bounded below by zero.
        Err(IterEnd::Unbounded(_)) => return fail(StdStatus::IterationLimit),
    }
    let bscale = 1.0 + b.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    if -tab.obj[width - 1] > FEAS_TOL * bscale {
        return fail(StdStatus::Infeasible);
    }
    // Drive the artificials out of the basis; a row with no structural entry
    // left is linearly dependent and keeps its artificial at zero for good
    // (pivots elsewhere never change a row whose entering entry is zero).
    for i in 0..rows {
        if tab.is_artificial(tab.basis[i]) {
            let mut best = (PIVOT_TOL, None);
            for j in 0..cols {
                if tab.at(i, j).abs() > best.0 {
                    best = (tab.at(i, j).abs(), Some(j));
                }
            }
            if let Some(j) = best.1 {
                tab.pivot(i, j);
            }
        }
    }

    // Phase two on the true costs; artificials may not re-enter.
    tab.set_objective(&|j| if j < cols { c[j] } else { 0.0 });
    let end = tab.iterate(&|j| j < cols, &mut budget);
    let mut x = vec![0.0; cols];
    for i in 0..rows {
        if tab.basis[i] < cols {
            x[tab.basis[i]] = tab.rhs(i).max(0.0);
        }
    }
    let pi: Vec<f64> = (0..rows).map(|i| -tab.obj[cols + i] * sign[i]).collect();
    let basis = tab
        .basis
        .iter()
        .map(|&j| if j < cols { Some(j) } else { None })
        .collect();
    match end {
        Ok(()) => StdSolution {
            status: StdStatus::Optimal,
            objective: x.iter().zip(c).map(|(a, b)| a * b).sum(),
            x,
            pi,
            basis,
            ray: None,
        },
        Err(IterEnd::Limit) => fail(StdStatus::IterationLimit),
        Err(IterEnd::Unbounded(q)) => {
            let mut d = vec![0.0; cols];
            d[q] = 1.0;
            for i in 0..rows {
                if tab.basis[i] < cols {
                    d[tab.basis[i]] = -tab.at(i, q);
                }
            }
            StdSolution {
                status: StdStatus::Unbounded,
                x,
                pi,
                basis,
                objective: f64::NEG_INFINITY,
                ray: Some(d),
            }
        }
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
    fn dependent_rows_are_tolerated() {
        // The second row is twice the first.
        let a = [1.0, 1.0, 2.0, 2.0];
        let s = solve_standard(&a, &[1.0, 2.0], &[1.0, 2.0]);
        assert_eq!(s.status, StdStatus::Optimal);
        assert!((s.objective - 1.0).abs() < 1e-12);
    }
}
