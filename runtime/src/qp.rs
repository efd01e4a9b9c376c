//! A small dense QP solver for the control step (issue 10 item 3):
//! `min ½ z'Hz + q'z  s.t.  G z ≤ h`, `H ≻ 0`, by the dual active-set
//! method of Goldfarb and Idnani — the method of DAQP and QuadProg.
//!
//! It starts at the unconstrained minimizer and adds the most violated
//! row, moving primal and dual together so that the iterate stays optimal
//! for the rows in the active set; a row whose multiplier would turn
//! negative is dropped. Every iterate is dual feasible, so there is no
//! phase 1, and a thin or degenerate feasible set (rows that are nearly
//! equalities, many rows through one point — the governor's set when
//! `α` is near 1) needs no special care: a row linearly dependent on the
//! active ones is added only by dropping another. When no multiplier can
//! block, the rows are infeasible (Goldfarb–Idnani's certificate).
//!
//! The whole state is one [`QpWorkspace`], allocated once for the largest
//! problem; [`QpWorkspace::solve`] allocates nothing. It warm-starts: the
//! rows active at the previous solution (the previous step's, or the
//! previous proximal iteration's) are added first where the new point
//! violates them, and the Hessian's factor is kept while the Hessian does
//! not change. The active set's projections are recomputed from
//! `L⁻¹G_A'` (a QR factorization by reorthogonalized Gram–Schmidt) at each
//! iteration instead of being updated by rotations: with at most `vars`
//! active rows of a few variables that costs little and cannot drift.

// Index loops mirror the formulas (rows i, columns j).
#![allow(clippy::needless_range_loop)]

use crate::matrix::{dot, sqrt, unrolled, Lanes, LANES};
use alloc::vec;
use alloc::vec::Vec;

/// A row holds at the solution when its excess is at most this, relative
/// to the row's scale `Σ_j |g_ij z_j| + |h_i|`: a hundred times the
/// round-off of evaluating it. Not more: the governor's rows are relaxed
/// by EXACT_ROOM (3e-13), and a tolerance above that let rows be crossed
/// by more than the relaxation the online controller allows (a 3e-13
/// difference that moved ũ by 5e-10 along a row nearly parallel to it).
/// Term by term, not `‖g_i‖₁·‖z‖∞`: with the states in thousandths and
/// the inputs in thousands, an input row's coefficients (1e3) times the
/// states' size (1e3) made 1e-6 of excess look like round-off.
pub const QP_FEASIBILITY_TOL: f64 = 1e-14;
/// A row is linearly dependent on the active rows when what is left of it
/// after projection is below this, relative to its norm in the metric of
/// `H` (the same scale Goldfarb–Idnani's step uses).
pub const QP_DEPENDENCE_TOL: f64 = 1e-12;
/// A Cholesky pivot below this, relative to the largest diagonal entry of
/// `H`, means `H` is not positive definite.
pub const QP_PIVOT_TOL: f64 = 1e-14;

/// Why a QP has no answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum QpError {
    /// `H` is not positive definite.
    NotConvex,
    /// No point satisfies the rows; `row` is the one that could not be
    /// met, `excess` by how much (in its own units) at the last iterate.
    /// With one variable `excess` is the least relaxation of every row
    /// that leaves a common point (as the online restoration computes it);
    /// with more, the blocking row's excess. On a degenerate vertex (more
    /// rows through a point than variables) round-off can end here with an
    /// excess of ~1e-17: the caller decides what is round-off, and relaxes
    /// by it (the control step does).
    ///
    /// `least` is a lower bound on the least uniform relaxation `s*` (every
    /// `h_i` raised by `s*`) that leaves the rows a common point, read off
    /// the certificate the solver stopped with (Farkas: `y ≥ 0`, `G'y = 0`,
    /// so `s* ≥ −h'y / 1'y`); with one variable it is `s*` itself. It is
    /// read from a computed certificate, so true to round-off: the control
    /// step takes it as the lower end of its bracket on `s*` and confirms
    /// the upper end by a solve.
    Infeasible { row: usize, excess: f64, least: f64 },
    /// The iteration cap was reached.
    IterationLimit,
    /// A problem larger than the workspace, or non-finite data.
    BadProblem,
}

impl core::fmt::Display for QpError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            QpError::NotConvex => write!(f, "QP Hessian not positive definite"),
            QpError::Infeasible { row, excess, .. } => {
                write!(f, "QP infeasible (row {row} exceeded by {excess:.2e})")
            }
            QpError::IterationLimit => write!(f, "QP iteration limit reached"),
            QpError::BadProblem => write!(f, "QP larger than its workspace or not finite"),
        }
    }
}

/// A problem's Hessian and rows, as [`QpWorkspace::solve_with`] takes
/// them.
#[derive(Debug, Clone, Copy)]
pub enum QpData<'a> {
    /// `H` itself and `G` row-major ([`QpWorkspace::solve`]).
    Hessian { hess: &'a [f64], g: &'a [f64] },
    /// `L⁻¹` of `H`'s Cholesky factor ([`inverse_factor`]) and rows built
    /// once ([`QpWorkspace::solve_factored`]).
    Factored {
        factor: &'a [f64],
        rows: &'a FixedRows,
    },
}

impl QpData<'_> {
    /// The first `r` rows of `v` entries, row-major (fewer if there are
    /// not that many).
    pub fn rows(&self, r: usize, v: usize) -> &[f64] {
        let g = match self {
            QpData::Hessian { g, .. } => g,
            QpData::Factored { rows, .. } => rows.data(),
        };
        &g[..(r * v).min(g.len())]
    }
}

/// Rows `G` that stay the same from solve to solve (the extended
/// governor's), written once: checked finite as they are written, and
/// stored a second time four rows at a time ([`Lanes`]), the form the scan
/// over every row reads fastest (the products of four rows are then one
/// vectorized operation).
#[derive(Debug, Clone)]
pub struct FixedRows {
    data: Vec<f64>,
    lanes: Lanes,
    /// How many rows have an entry that is not finite.
    bad: usize,
}

impl FixedRows {
    /// The rows of the row-major `data` (rows of `cols` entries).
    pub fn new(data: Vec<f64>, cols: usize) -> FixedRows {
        let lanes = Lanes::new(&data, cols);
        let bad = data
            .chunks_exact(cols.max(1))
            .filter(|row| !finite(row))
            .count();
        FixedRows { data, lanes, bad }
    }

    pub fn rows(&self) -> usize {
        self.lanes.rows()
    }

    pub fn cols(&self) -> usize {
        self.lanes.cols()
    }

    /// Row-major.
    pub fn data(&self) -> &[f64] {
        &self.data
    }

    /// Row `i` replaced by `row` (`cols` entries); a row out of range or
    /// of another length is ignored. No allocation.
    pub fn set_row(&mut self, i: usize, row: &[f64]) {
        let v = self.cols();
        if i >= self.rows() || row.len() != v {
            return;
        }
        let old = &mut self.data[i * v..(i + 1) * v];
        self.bad -= usize::from(!finite(old));
        old.copy_from_slice(row);
        self.bad += usize::from(!finite(row));
        self.lanes.set_row(i, row);
    }
}

/// Everything the solver needs, allocated once.
#[derive(Debug, Clone)]
pub struct QpWorkspace {
    vars: usize,
    rows: usize,
    /// `L⁻¹`, the inverse of `H`'s lower Cholesky factor, row-major
    /// (lower triangular): every product with `L⁻¹` or `L⁻ᵀ` a step needs
    /// is then a product, not a substitution — a substitution is a chain
    /// of divisions through every variable, and two of them were a fifth
    /// of an extended governor's solve (DAQP keeps the inverse too).
    inv: Vec<f64>,
    /// The solution.
    z: Vec<f64>,
    /// Active rows and their multipliers.
    active: Vec<usize>,
    dual: Vec<f64>,
    /// `L⁻¹ G_A'`, column k for active row k (vars × vars, column-major);
    /// its first `projected` columns are current.
    proj: Vec<f64>,
    projected: usize,
    /// The QR factors of `M`: `Q` (columns) and `R` (vars × vars each),
    /// current for the first `orthogonal` columns.
    gram: Vec<f64>,
    tri: Vec<f64>,
    orthogonal: usize,
    /// The Hessian whose factor `inv` holds (`factored_vars` = 0: none yet).
    factored: Vec<f64>,
    factored_vars: usize,
    /// The previous solution's active rows, the next solve's first guess.
    warm: Vec<usize>,
    /// Per-variable scratch.
    w: Vec<f64>,
    dz: Vec<f64>,
    dl: Vec<f64>,
    t: Vec<f64>,
    /// The largest `g_i'z − h_i` at the last solution, when its final
    /// check computed it.
    largest: Option<f64>,
    /// Iterations of the last solve.
    pub iterations: usize,
    /// The cap on iterations (default `10·(vars + rows)`).
    pub max_iterations: usize,
}

impl QpWorkspace {
    /// A workspace for problems of up to `vars` variables and `rows` rows.
    pub fn new(vars: usize, rows: usize) -> QpWorkspace {
        QpWorkspace {
            vars,
            rows,
            inv: vec![0.0; vars * vars],
            z: vec![0.0; vars],
            active: Vec::with_capacity(vars),
            dual: Vec::with_capacity(vars),
            proj: vec![0.0; vars * vars],
            projected: 0,
            gram: vec![0.0; vars * vars],
            tri: vec![0.0; vars * vars],
            orthogonal: 0,
            factored: vec![0.0; vars * vars],
            factored_vars: 0,
            warm: Vec::with_capacity(vars),
            w: vec![0.0; vars],
            dz: vec![0.0; vars],
            dl: vec![0.0; vars],
            t: vec![0.0; vars],
            largest: None,
            iterations: 0,
            max_iterations: 10 * (vars + rows),
        }
    }

    /// The solution of the last successful solve.
    pub fn solution(&self) -> &[f64] {
        &self.z
    }

    /// The largest excess `g_i'z − h_i` over the rows at the last
    /// solution, as the solver's final check over every row computed it
    /// (a caller that needs the residual is spared another pass); `None`
    /// when the last solve did not end with that check (one variable, or
    /// no solution).
    pub fn largest_excess(&self) -> Option<f64> {
        self.largest
    }

    /// The rows active at the last solution.
    pub fn active(&self) -> &[usize] {
        &self.active
    }

    /// Solves `min ½ z'Hz + q'z s.t. G z ≤ h` with `H` (vars², row-major,
    /// symmetric), `q` (vars), `G` (rows × vars, row-major), `h` (rows).
    /// No allocation.
    pub fn solve(
        &mut self,
        hess: &[f64],
        q: &[f64],
        g: &[f64],
        h: &[f64],
    ) -> Result<&[f64], QpError> {
        let v = self.admit(hess, q, g, h)?;
        if !(finite(hess) && finite(g)) {
            return Err(QpError::BadProblem);
        }
        if v == 1 {
            return self.solve_scalar(hess[0], q[0], g, h);
        }
        // The factor of the last Hessian is kept: the proximal iterations
        // of the extended governor solve one Hessian with many `q`.
        if !(self.factored_vars == v && self.factored[..v * v] == *hess) {
            self.factored_vars = 0;
            inverse_factor(hess, v, &mut self.inv)?;
            self.factored[..v * v].copy_from_slice(hess);
            self.factored_vars = v;
        }
        self.solve_from_factor(q, g, None, h)
    }

    /// [`QpWorkspace::solve`] with `H = LL'` given by `L⁻¹`
    /// ([`inverse_factor`]) and the first `h.len()` of `rows`: for a
    /// Hessian and rows that are the same at every step (the extended
    /// governor's stages), only `q` and `h` are checked here, and nothing is
    /// factored. The active-set method runs even for one variable (no
    /// clipped scalar). No allocation.
    pub fn solve_factored(
        &mut self,
        factor: &[f64],
        q: &[f64],
        rows: &FixedRows,
        h: &[f64],
    ) -> Result<&[f64], QpError> {
        let (v, r) = (q.len(), h.len());
        if rows.bad > 0 || rows.cols() != v || r > rows.rows() {
            return Err(QpError::BadProblem);
        }
        let g = &rows.data[..r * v];
        self.admit(factor, q, g, h)?;
        // The kept factor (of `factored`) is replaced.
        self.factored_vars = 0;
        self.inv[..v * v].copy_from_slice(factor);
        self.solve_from_factor(q, g, Some(&rows.lanes), h)
    }

    /// [`QpWorkspace::solve`] or [`QpWorkspace::solve_factored`].
    pub fn solve_with(
        &mut self,
        data: QpData<'_>,
        q: &[f64],
        h: &[f64],
    ) -> Result<&[f64], QpError> {
        match data {
            QpData::Hessian { hess, g } => self.solve(hess, q, g, h),
            QpData::Factored { factor, rows } => self.solve_factored(factor, q, rows, h),
        }
    }

    /// The number of variables of a problem that fits the workspace, with
    /// `square` (the Hessian or its factor, v²) and `g` (rows × v) of its
    /// shape and `q`, `h` finite; the last solution's excess is forgotten.
    fn admit(&mut self, square: &[f64], q: &[f64], g: &[f64], h: &[f64]) -> Result<usize, QpError> {
        self.largest = None;
        let (v, r) = (q.len(), h.len());
        let fits = v > 0 && v <= self.vars && r <= self.rows;
        if !fits || square.len() != v * v || g.len() != r * v || !(finite(q) && finite(h)) {
            return Err(QpError::BadProblem);
        }
        Ok(v)
    }

    /// The dual active-set method from `H`'s inverse factor in `inv`, on
    /// the rows `g` (also as `lanes`, when given: the same rows).
    fn solve_from_factor(
        &mut self,
        q: &[f64],
        g: &[f64],
        lanes: Option<&Lanes>,
        h: &[f64],
    ) -> Result<&[f64], QpError> {
        let (v, r) = (q.len(), h.len());
        // The unconstrained minimizer z = −H⁻¹q.
        for i in 0..v {
            self.w[i] = -q[i];
        }
        self.solve_h(v);
        self.z[..v].copy_from_slice(&self.w[..v]);
        // Warm start: the rows active at the last solution are added
        // first, those the new point violates (Goldfarb–Idnani may add any
        // violated row; the order only saves scans over all rows).
        self.warm.clear();
        self.warm.extend_from_slice(&self.active);
        self.active.clear();
        self.dual.clear();
        (self.projected, self.orthogonal) = (0, 0);
        self.iterations = 0;
        for k in 0..self.warm.len() {
            let p = self.warm[k];
            if p < r && !self.active.contains(&p) && self.excess(g, h, v, p).is_some() {
                self.add(p, g, h, v)?;
            }
        }
        loop {
            let Some(p) = self.most_violated(g, lanes, h, v) else {
                return Ok(&self.z[..v]);
            };
            // Not the solution's: the point moves.
            self.largest = None;
            self.add(p, g, h, v)?;
        }
    }

    /// One variable (the governor of a single-input system): the
    /// unconstrained minimizer clipped to the interval the rows leave — the
    /// exact solution, in one pass over the rows.
    fn solve_scalar(&mut self, hess: f64, q: f64, g: &[f64], h: &[f64]) -> Result<&[f64], QpError> {
        if hess.is_nan() || hess <= 0.0 {
            return Err(QpError::NotConvex);
        }
        self.active.clear();
        self.dual.clear();
        self.iterations = 1;
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        let (mut lo_row, mut hi_row) = (usize::MAX, usize::MAX);
        for i in 0..h.len() {
            if g[i] > 0.0 {
                let b = h[i] / g[i];
                if b < hi {
                    (hi, hi_row) = (b, i);
                }
            } else if g[i] < 0.0 {
                let b = h[i] / g[i];
                if b > lo {
                    (lo, lo_row) = (b, i);
                }
            }
        }
        let flat_infeasible = (0..h.len()).any(|i| g[i] == 0.0 && h[i] < 0.0);
        if lo > hi || flat_infeasible {
            let least = least_relaxation(g, h);
            return Err(QpError::Infeasible {
                row: if lo > hi { hi_row } else { lo_row },
                excess: least,
                least,
            });
        }
        let free = -q / hess;
        let z = free.clamp(lo, hi);
        if z == hi && free > hi {
            self.active.push(hi_row);
            self.dual.push((free - hi) * hess / g[hi_row]);
        } else if z == lo && free < lo {
            self.active.push(lo_row);
            self.dual.push((free - lo) * hess / g[lo_row]);
        }
        self.z[0] = z;
        Ok(&self.z[..1])
    }

    /// `w ← L⁻¹ w`.
    fn forward(&mut self, v: usize) {
        triangular(&self.inv, &mut self.w, v, false);
    }

    /// `w ← L⁻ᵀ w`.
    fn backward(&mut self, v: usize) {
        triangular(&self.inv, &mut self.w, v, true);
    }

    /// `w ← H⁻¹ w`.
    fn solve_h(&mut self, v: usize) {
        self.forward(v);
        self.backward(v);
    }

    /// The row, not active, that the current point violates most relative
    /// to its scale; `None` when every row holds. Records the largest raw
    /// excess `g_i'z − h_i` on the way ([`QpWorkspace::largest_excess`]).
    fn most_violated(
        &mut self,
        g: &[f64],
        lanes: Option<&Lanes>,
        h: &[f64],
        v: usize,
    ) -> Option<usize> {
        // The scan is most of a solve's time: for the sizes of the shipped
        // governors (up to 8 variables) the row length is a const parameter
        // and the compiler unrolls the inner loop — the same sums in the
        // same order, so the same answer bit for bit.
        let (best, largest) = unrolled!(
            v,
            V => self.scan::<V>(g, lanes, h, v),
            _ => self.scan::<0>(g, None, h, v)
        );
        self.largest = Some(largest);
        best
    }

    /// [`QpWorkspace::most_violated`] over rows of `v` entries (`V = v`:
    /// known at compile time, the inner loop unrolled; `V = 0`: any): the
    /// row not active that the point violates most relative to its scale,
    /// and the largest raw excess. From `lanes` when given (the same rows,
    /// four at a time), else row by row.
    fn scan<const V: usize>(
        &self,
        g: &[f64],
        lanes: Option<&Lanes>,
        h: &[f64],
        v: usize,
    ) -> (Option<usize>, f64) {
        let v = if V > 0 { V } else { v };
        let mut best: Option<(usize, f64)> = None;
        // A row the point violates competes for `best` in index order (of
        // equal excesses the first wins).
        let mut consider = |i: usize, raw: f64| {
            let Some(excess) = self.relative_excess(g, h, v, i, raw) else {
                return;
            };
            if !self.active.contains(&i) && !matches!(best, Some((_, e)) if e >= excess) {
                best = Some((i, excess));
            }
        };
        let lanes = lanes.filter(|l| V > 0 && l.cols() == V && l.rows() >= h.len());
        let largest = match (lanes, self.z.first_chunk::<V>()) {
            (Some(lanes), Some(z)) => scan_lanes(lanes, z, h, &mut consider),
            _ => {
                let z = &self.z[..v];
                let mut largest = f64::NEG_INFINITY;
                for (i, (row, &hi)) in g.chunks_exact(v).zip(h).enumerate() {
                    let mut value = 0.0;
                    for j in 0..v {
                        value += row[j] * z[j];
                    }
                    let raw = value - hi;
                    if raw > largest {
                        largest = raw;
                    }
                    consider(i, raw);
                }
                largest
            }
        };
        (best.map(|(i, _)| i), largest)
    }

    /// Row `i`'s excess at the current point relative to its scale, when
    /// it is violated beyond QP_FEASIBILITY_TOL.
    fn excess(&self, g: &[f64], h: &[f64], v: usize, i: usize) -> Option<f64> {
        self.relative_excess(g, h, v, i, self.raw_excess(g, h, v, i))
    }

    /// `g_i'z − h_i` at the current point.
    fn raw_excess(&self, g: &[f64], h: &[f64], v: usize, i: usize) -> f64 {
        let row = &g[i * v..(i + 1) * v];
        let mut value = 0.0;
        for (a, b) in row.iter().zip(&self.z[..v]) {
            value += a * b;
        }
        value - h[i]
    }

    /// The relative excess of row `i`, whose raw excess is `raw`, when it
    /// is beyond QP_FEASIBILITY_TOL of the row's scale `Σ|g_ij z_j| + |h_i|`.
    /// The scale, a second pass over the row, only for a row that the point
    /// violates at all (`raw > 0`; none, at most iterations of a scan that
    /// runs over every row).
    fn relative_excess(&self, g: &[f64], h: &[f64], v: usize, i: usize, raw: f64) -> Option<f64> {
        // A NaN excess is no violation either.
        if raw.is_nan() || raw <= 0.0 {
            return None;
        }
        let row = &g[i * v..(i + 1) * v];
        let mut scale = h[i].abs();
        for (a, b) in row.iter().zip(&self.z[..v]) {
            scale += (a * b).abs();
        }
        (raw > QP_FEASIBILITY_TOL * scale).then(|| raw / scale.max(f64::MIN_POSITIVE))
    }

    /// Adds row `p` to the active set (Goldfarb–Idnani's step 2), dropping
    /// rows whose multipliers reach zero on the way.
    fn add(&mut self, p: usize, g: &[f64], h: &[f64], v: usize) -> Result<(), QpError> {
        let row = &g[p * v..(p + 1) * v];
        let mut lambda_p = 0.0;
        loop {
            self.iterations += 1;
            if self.iterations > self.max_iterations {
                return Err(QpError::IterationLimit);
            }
            let q = self.active.len();
            // w = L⁻¹ g_p; the active rows' M = L⁻¹ G_A' (columns).
            self.w[..v].copy_from_slice(row);
            self.forward(v);
            let norm_w2 = self.w[..v].iter().map(|x| x * x).sum::<f64>();
            self.project(g, v, q);
            // dλ_A = −(M'M)⁻¹ M'w = −R⁻¹Q'w, and what is left of w:
            // w + M dλ_A = (I − QQ')w.
            self.split(q, v);
            let left2 = self.t[..v].iter().map(|x| x * x).sum::<f64>();
            // With `vars` rows active they span everything: any other row
            // depends on them (and the workspace holds no more).
            let dependent = q >= v || left2 <= QP_DEPENDENCE_TOL * QP_DEPENDENCE_TOL * norm_w2;
            // dz = −L⁻ᵀ (w + M dλ_A): the primal move per unit of λ_p.
            if dependent {
                self.dz[..v].fill(0.0);
            } else {
                self.w[..v].copy_from_slice(&self.t[..v]);
                self.backward(v);
                for i in 0..v {
                    self.dz[i] = -self.w[i];
                }
            }
            let excess = dot(row, &self.z[..v]) - h[p];
            // Full step: the row becomes tight (g_p'dz = −‖w + M dλ‖² < 0).
            let full = if dependent {
                f64::INFINITY
            } else {
                excess / left2
            };
            // Partial step: the first active multiplier to reach zero.
            let mut partial = f64::INFINITY;
            let mut blocking = usize::MAX;
            for k in 0..q {
                if self.dl[k] < 0.0 {
                    let t = self.dual[k] / -self.dl[k];
                    if t < partial {
                        partial = t;
                        blocking = k;
                    }
                }
            }
            if full == f64::INFINITY && partial == f64::INFINITY {
                // The certificate: row p plus the active rows with the
                // multipliers dλ ≥ 0 of the step (g_p + G_A'dλ = 0).
                let (mut hy, mut ones) = (h[p], 1.0);
                for k in 0..q {
                    hy += self.dl[k] * h[self.active[k]];
                    ones += self.dl[k];
                }
                let least = -hy / ones;
                return Err(QpError::Infeasible {
                    row: p,
                    excess,
                    least,
                });
            }
            let step = full.min(partial).max(0.0);
            for i in 0..v {
                self.z[i] += step * self.dz[i];
            }
            for k in 0..q {
                self.dual[k] = (self.dual[k] + step * self.dl[k]).max(0.0);
            }
            lambda_p += step;
            if full <= partial {
                self.active.push(p);
                self.dual.push(lambda_p);
                return Ok(());
            }
            self.drop_active(blocking, v);
        }
    }

    /// `proj` ← `M = L⁻¹ G_A'` for the `q` active rows, and its QR
    /// factorization `M = QR`: `gram` ← `Q` (columns), `tri` ← `R` (upper,
    /// stride `v`), by Gram–Schmidt with reorthogonalization. A QR rather
    /// than a Cholesky factor of `M'M`: the proximal stages of the extended
    /// governor give `H` a condition number of 1e6, `M'M` would square it
    /// and the dependence test would read round-off as a direction.
    fn project(&mut self, g: &[f64], v: usize, q: usize) {
        // Column k depends on active row k and `L` alone, and its QR
        // column on the columns before it: the columns kept from the last
        // call (`projected`, `orthogonal`) are what recomputing them would
        // give, bit for bit, so only the new ones are computed.
        for k in self.projected..q {
            let a = self.active[k];
            let row = &g[a * v..(a + 1) * v];
            for i in 0..v {
                self.proj[k * v + i] = dot(&self.inv[i * v..i * v + i + 1], &row[..=i]);
            }
        }
        self.projected = q;
        for k in self.orthogonal..q {
            self.gram[k * v..(k + 1) * v].copy_from_slice(&self.proj[k * v..(k + 1) * v]);
            for j in 0..q {
                self.tri[j * v + k] = 0.0;
            }
            for _ in 0..2 {
                for j in 0..k {
                    let c = dot(
                        &self.gram[j * v..(j + 1) * v],
                        &self.gram[k * v..(k + 1) * v],
                    );
                    self.tri[j * v + k] += c;
                    for i in 0..v {
                        self.gram[k * v + i] -= c * self.gram[j * v + i];
                    }
                }
            }
            let norm = sqrt(dot(
                &self.gram[k * v..(k + 1) * v],
                &self.gram[k * v..(k + 1) * v],
            ))
            .max(f64::MIN_POSITIVE);
            self.tri[k * v + k] = norm;
            for i in 0..v {
                self.gram[k * v + i] /= norm;
            }
        }
        self.orthogonal = q;
    }

    /// Drops active row `k`: the later columns of `M` move up one place
    /// (each still `L⁻¹g` of its row), the QR factors hold up to `k`.
    fn drop_active(&mut self, k: usize, v: usize) {
        let q = self.active.len();
        self.active.remove(k);
        self.dual.remove(k);
        let kept = self.projected.min(q);
        if k < kept {
            self.proj.copy_within((k + 1) * v..kept * v, k * v);
            self.projected = kept - 1;
        } else {
            self.projected = self.projected.min(k);
        }
        self.orthogonal = self.orthogonal.min(k);
    }

    /// With `w` = `L⁻¹ g_p`: `t ← (I − QQ')w` (twice, for orthogonality to
    /// round-off) and `dl ← −R⁻¹Q'w`.
    fn split(&mut self, q: usize, v: usize) {
        self.t[..v].copy_from_slice(&self.w[..v]);
        self.dl[..q].fill(0.0);
        for _ in 0..2 {
            for k in 0..q {
                let c = dot(&self.gram[k * v..(k + 1) * v], &self.t[..v]);
                self.dl[k] += c;
                for i in 0..v {
                    self.t[i] -= c * self.gram[k * v + i];
                }
            }
        }
        for a in (0..q).rev() {
            let mut s = self.dl[a];
            for k in a + 1..q {
                s -= self.tri[a * v + k] * self.dl[k];
            }
            self.dl[a] = s / self.tri[a * v + a];
        }
        for a in 0..q {
            self.dl[a] = -self.dl[a];
        }
    }
}

/// `w ← T w` with `T = L⁻¹` (lower triangular, `v × v` row-major) or, with
/// `transpose`, `L⁻ᵀ`: each entry a sum in order over the triangle's
/// entries (from `0.0`). For up to 8 variables the size is a const
/// parameter and every loop unrolled: the unconstrained minimizer of each
/// solve and every active-set step take two of these.
fn triangular(inv: &[f64], w: &mut [f64], v: usize, transpose: bool) {
    unrolled!(
        v,
        V => triangular_fixed::<V>(inv, w, transpose),
        _ => triangular_any(inv, w, v, transpose)
    )
}

fn triangular_any(inv: &[f64], w: &mut [f64], v: usize, transpose: bool) {
    if transpose {
        // Entry i reads entries k ≥ i only: from the first up, in place.
        for i in 0..v {
            let mut s = 0.0;
            for k in i..v {
                s += inv[k * v + i] * w[k];
            }
            w[i] = s;
        }
    } else {
        // Row i reads entries k ≤ i only: from the last up, in place.
        for i in (0..v).rev() {
            let mut s = 0.0;
            for k in 0..=i {
                s += inv[i * v + k] * w[k];
            }
            w[i] = s;
        }
    }
}

fn triangular_fixed<const V: usize>(inv: &[f64], w: &mut [f64], transpose: bool) {
    let (Some(t), Some(w)) = (inv.get(..V * V), w.first_chunk_mut::<V>()) else {
        return triangular_any(inv, w, V, transpose);
    };
    let x = *w;
    for i in 0..V {
        let mut s = 0.0;
        if transpose {
            for k in i..V {
                s += t[k * V + i] * x[k];
            }
        } else {
            for k in 0..=i {
                s += t[i * V + k] * x[k];
            }
        }
        w[i] = s;
    }
}

/// The scan over the first `h.len()` rows of `lanes` at `z`: every raw
/// excess `g_i'z − h_i` (summed as the row-by-row scan sums it, from `0.0`
/// in order: the same values), their largest (over [`LANES`] running
/// maxima: the maximum of a set is the same in any order), and each row
/// that the point violates at all handed to `consider` in index order —
/// a block of four rows with none is skipped whole (a row not violated
/// never competes).
fn scan_lanes<const V: usize>(
    lanes: &Lanes,
    z: &[f64; V],
    h: &[f64],
    consider: &mut impl FnMut(usize, f64),
) -> f64 {
    let r = h.len();
    let mut top = [f64::NEG_INFINITY; LANES];
    let blocks = lanes
        .blocks()
        .chunks_exact(LANES * V)
        .take(r.div_ceil(LANES));
    for (b, block) in blocks.enumerate() {
        let first = b * LANES;
        let mut value = [0.0f64; LANES];
        for j in 0..V {
            for l in 0..LANES {
                value[l] += block[j * LANES + l] * z[j];
            }
        }
        match h[first..].first_chunk::<LANES>() {
            Some(hs) => {
                // Selects and a non-short-circuiting test: the whole
                // block in vector registers.
                let mut raw = [0.0f64; LANES];
                let mut violated = false;
                for l in 0..LANES {
                    raw[l] = value[l] - hs[l];
                    top[l] = if raw[l] > top[l] { raw[l] } else { top[l] };
                    violated |= raw[l] > 0.0;
                }
                if violated {
                    for l in 0..LANES {
                        consider(first + l, raw[l]);
                    }
                }
            }
            None => {
                for l in 0..r - first {
                    let raw = value[l] - h[first + l];
                    if raw > top[l] {
                        top[l] = raw;
                    }
                    consider(first + l, raw);
                }
            }
        }
    }
    let mut largest = top[0];
    for &t in &top[1..] {
        if t > largest {
            largest = t;
        }
    }
    largest
}

/// Every entry finite, without a branch per entry (the solver is called
/// many times per step on the same rows; a short-circuiting test cost a
/// tenth of the extended governor's time): an entry is infinite or NaN
/// exactly when its exponent bits are all ones, and the smallest count of
/// zero bits among the exponents is a plain integer reduction, which the
/// compiler vectorizes (a chain of `&` over `is_finite` it did not).
pub(crate) fn finite(s: &[f64]) -> bool {
    const EXPONENT: u64 = 0x7ff0_0000_0000_0000;
    s.iter().fold(0u64, |any, x| {
        any | u64::from(x.to_bits() & EXPONENT == EXPONENT)
    }) == 0
}

/// `H = L L'` (`hess` v², row-major) into `chol` (lower, row-major, zeros
/// above the diagonal); [`QpError::NotConvex`] when a pivot falls below
/// QP_PIVOT_TOL of the largest diagonal entry.
pub fn cholesky(hess: &[f64], v: usize, chol: &mut [f64]) -> Result<(), QpError> {
    if hess.len() < v * v || chol.len() < v * v {
        return Err(QpError::BadProblem);
    }
    let scale = (0..v).map(|i| hess[i * v + i].abs()).fold(0.0, f64::max);
    if scale <= 0.0 {
        return Err(QpError::NotConvex);
    }
    for i in 0..v {
        for j in 0..=i {
            let mut s = hess[i * v + j];
            for k in 0..j {
                s -= chol[i * v + k] * chol[j * v + k];
            }
            if i == j {
                if s <= QP_PIVOT_TOL * scale {
                    return Err(QpError::NotConvex);
                }
                chol[i * v + i] = sqrt(s);
            } else {
                chol[i * v + j] = s / chol[j * v + j];
            }
        }
        for j in i + 1..v {
            chol[i * v + j] = 0.0;
        }
    }
    Ok(())
}

/// `L⁻¹` of `H = L L'` (`hess` v², row-major) into `inv` (lower,
/// row-major, zeros above the diagonal): the curvature
/// [`QpWorkspace::solve_factored`] takes. [`cholesky`], then the factor
/// inverted in place column by column (column `j` of `L⁻¹` reads `L`'s
/// columns `j..` alone, which are not yet overwritten).
pub fn inverse_factor(hess: &[f64], v: usize, inv: &mut [f64]) -> Result<(), QpError> {
    cholesky(hess, v, inv)?;
    for j in 0..v {
        let pivot = 1.0 / inv[j * v + j];
        inv[j * v + j] = pivot;
        for i in j + 1..v {
            let mut s = 0.0;
            for k in j..i {
                s += inv[i * v + k] * inv[k * v + j];
            }
            inv[i * v + j] = -s / inv[i * v + i];
        }
    }
    Ok(())
}

/// For one variable, the least `s` such that every row relaxed by `s`,
/// `g_i z ≤ h_i + s`, leaves a common point: the online controller's
/// restoration value (its LP `min s s.t. G z − s ≤ h`), here in closed
/// form. A pair of rows `a z ≤ h_i` (`a > 0`) and `−b z ≤ h_j` (`b > 0`)
/// needs `s ≥ −(a h_j + b h_i)/(a + b)`; a row without `z` needs
/// `s ≥ −h`. Relaxing by the excess of one row instead over-relaxes by up
/// to `a/b` (800× on the double integrator's thin governor sets), and the
/// steps then drift apart from the online ones.
fn least_relaxation(g: &[f64], h: &[f64]) -> f64 {
    let mut s = f64::NEG_INFINITY;
    for i in 0..h.len() {
        if g[i] == 0.0 {
            s = s.max(-h[i]);
        } else if g[i] > 0.0 {
            for j in 0..h.len() {
                if g[j] < 0.0 {
                    let (a, b) = (g[i], -g[j]);
                    s = s.max(-(a * h[j] + b * h[i]) / (a + b));
                }
            }
        }
    }
    s
}
