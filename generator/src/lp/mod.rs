//! Inequality-form LPs with free variables — the form of every LP in ibt:
//!
//! ```text
//!     minimize c'x   subject to   A x ≤ b,   E x = f,   x ∈ Rⁿ.
//! ```
//!
//! Solved through the dual in standard form,
//!
//! ```text
//!     minimize b'y + f'(z⁺ − z⁻)   subject to   A'y + E'(z⁺ − z⁻) = −c,   y, z± ≥ 0,
//! ```
//!
//! whose tableau has `n` rows only. The simplex multipliers of the dual are
//! the primal point, its basic `y` columns the optimal active set.
//!
//! Robust by construction:
//!
//! 1. **Scaling.** Rows are equilibrated, then columns, then the right-hand
//!    side and the cost are brought to unit size, so that the simplex's
//!    tolerances are relative to the data, whatever units the user wrote
//!    (`1e-12·x ≤ 1e-12` is `x ≤ 1`).
//! 2. **Verification.** Every answer is checked on the scaled data before it
//!    is returned: an optimum by its primal and dual residuals and its
//!    duality gap, an infeasibility by its Farkas ray, an unboundedness by a
//!    feasible point and an improving ray — each relative to the size of the
//!    terms it sums ([`VERIFY_TOL`]).
//! 3. **Fallback.** An answer that fails verification (or a pivot limit) is
//!    re-solved on a perturbed right-hand side ([`Pricing::Perturbed`]),
//!    which makes every vertex simple, and its basis evaluated on the true
//!    data. If that answer fails too, the solve is an error
//!    ([`LpError::Unverified`]) that says by how much: never a silent wrong
//!    answer.

pub mod lexicographic;
pub mod qp;
pub mod simplex;

use crate::lp::simplex::{solve_standard_with, Pricing, StdSolution, StdStatus};
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

thread_local! {
    /// The LPs solved on this thread while [`record`] runs.
    static RECORDING: std::cell::RefCell<Option<Vec<Lp>>> = const { std::cell::RefCell::new(None) };
}

/// Runs `f` and returns, with its result, every LP solved meanwhile on this
/// thread: the corpus the tests compare against a second solver.
pub fn record<R>(f: impl FnOnce() -> R) -> (R, Vec<Lp>) {
    RECORDING.with(|r| *r.borrow_mut() = Some(Vec::new()));
    let out = f();
    let lps = RECORDING
        .with(|r| r.borrow_mut().take())
        .unwrap_or_default();
    (out, lps)
}

/// Accepted residual of a verified answer, relative to the magnitude of the
/// terms the residual sums (a backward error). The simplex refactors its
/// basis at every pivot, so on the scaled data its residuals are round-off
/// times the basis' condition (1e-14 · 1e5 on the slivers of `C_N`).
pub const VERIFY_TOL: f64 = 1e-9;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LpStatus {
    Optimal,
    Infeasible,
    Unbounded,
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum LpError {
    #[error("LP data have inconsistent sizes: {0}")]
    Shape(String),
    #[error("LP data are not finite")]
    NonFinite,
    #[error("simplex pivot limit reached (numerical trouble)")]
    IterationLimit,
    #[error("LP answer failed verification after a re-solve ({0})")]
    Unverified(String),
}

/// `min c'x s.t. a x ≤ b, e x = f`.
#[derive(Debug, Clone)]
pub struct Lp {
    pub c: DVector<f64>,
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
    pub e: DMatrix<f64>,
    pub f: DVector<f64>,
}

#[derive(Debug, Clone)]
pub struct LpSolution {
    pub status: LpStatus,
    /// Optimal point (when optimal).
    pub x: DVector<f64>,
    pub objective: f64,
    /// Multipliers of `a x ≤ b` (≥ 0) and of `e x = f`:
    /// `c + a'y + e'z = 0` at the optimum.
    pub y: DVector<f64>,
    pub z: DVector<f64>,
    /// Inequality rows in the optimal basis (they hold with equality).
    pub active: Vec<usize>,
    /// When unbounded: `a d ≤ 0`, `e d = 0`, `c'd < 0` (`x` is then a
    /// feasible point). When infeasible: the Farkas multipliers in `y`, `z`
    /// (`a'y + e'z = 0`, `y ≥ 0`, `b'y + f'z < 0`).
    pub ray: Option<DVector<f64>>,
}

impl Lp {
    /// An LP with inequalities only.
    pub fn inequalities(c: DVector<f64>, a: DMatrix<f64>, b: DVector<f64>) -> Lp {
        let n = c.len();
        Lp {
            c,
            a,
            b,
            e: DMatrix::zeros(0, n),
            f: DVector::zeros(0),
        }
    }

    fn check(&self) -> Result<(), LpError> {
        let n = self.c.len();
        if self.a.ncols() != n || self.a.nrows() != self.b.len() {
            return Err(LpError::Shape(format!(
                "A is {}x{}, b has {}, c has {}",
                self.a.nrows(),
                self.a.ncols(),
                self.b.len(),
                n
            )));
        }
        if self.e.ncols() != n || self.e.nrows() != self.f.len() {
            return Err(LpError::Shape(format!(
                "E is {}x{}, f has {}, c has {}",
                self.e.nrows(),
                self.e.ncols(),
                self.f.len(),
                n
            )));
        }
        let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
        if !(finite(self.c.as_slice())
            && finite(self.a.as_slice())
            && finite(self.b.as_slice())
            && finite(self.e.as_slice())
            && finite(self.f.as_slice()))
        {
            return Err(LpError::NonFinite);
        }
        Ok(())
    }

    /// Solves the LP: scaled, solved through its dual, verified, re-solved
    /// on a perturbed right-hand side if verification fails (module
    /// documentation).
    pub fn solve(&self) -> Result<LpSolution, LpError> {
        self.check()?;
        RECORDING.with(|r| {
            if let Some(list) = r.borrow_mut().as_mut() {
                list.push(self.clone());
            }
        });
        let scaled = Scaled::new(self);
        let why = match scaled.lp.solve_unscaled(Pricing::DantzigThenBland) {
            Ok(sol) => match scaled.lp.verify(&sol) {
                Ok(()) => return Ok(scaled.unscale(sol)),
                Err(why) => why,
            },
            Err(e) => e.to_string(),
        };
        let second = scaled.lp.solve_unscaled(Pricing::Perturbed)?;
        match scaled.lp.verify(&second) {
            Ok(()) => Ok(scaled.unscale(second)),
            Err(why2) => Err(LpError::Unverified(format!(
                "{why}; perturbed re-solve: {why2}"
            ))),
        }
    }

    /// The dual simplex formulation above, on the data as they are.
    fn solve_unscaled(&self, pricing: Pricing) -> Result<LpSolution, LpError> {
        let n = self.c.len();
        let dual = self.dual_standard(&self.c, pricing);
        match dual.status {
            StdStatus::Optimal => Ok(self.primal_from_dual(&dual)),
            StdStatus::IterationLimit => Err(LpError::IterationLimit),
            // Dual unbounded: its ray is a Farkas certificate, the primal is
            // infeasible.
            StdStatus::Unbounded => Ok(self.infeasible_from_dual_ray(&dual)),
            StdStatus::Infeasible => {
                // Dual infeasible: phase one's multipliers `π` satisfy
                // `a π ≤ 0`, `e π = 0`, `c'π < 0` — an improving ray. The
                // primal is unbounded if feasible: the dual of the
                // feasibility problem (c = 0) is feasible at y = 0 and
                // bounded exactly when the primal is feasible.
                let ray = DVector::from_column_slice(&dual.pi);
                let feas = self.dual_standard(&DVector::zeros(n), pricing);
                match feas.status {
                    StdStatus::Optimal => {
                        let mut s = self.primal_from_dual(&feas);
                        s.status = LpStatus::Unbounded;
                        s.objective = f64::NEG_INFINITY;
                        s.active.clear();
                        s.ray = Some(ray);
                        Ok(s)
                    }
                    StdStatus::Unbounded => Ok(self.infeasible_from_dual_ray(&feas)),
                    _ => Err(LpError::IterationLimit),
                }
            }
        }
    }

    /// A primal infeasibility with the dual's ray as its Farkas multipliers.
    fn infeasible_from_dual_ray(&self, dual: &StdSolution) -> LpSolution {
        let (p, q) = (self.a.nrows(), self.e.nrows());
        let mut s = self.ended(LpStatus::Infeasible);
        if let Some(d) = dual.ray.as_ref().filter(|d| d.len() == p + 2 * q) {
            s.y = DVector::from_iterator(p, d[..p].iter().copied());
            s.z = DVector::from_iterator(q, (0..q).map(|j| d[p + j] - d[p + q + j]));
        }
        s
    }

    /// Checks an answer against the data (module documentation, point 2).
    /// `Err` says which residual failed and by how much.
    fn verify(&self, s: &LpSolution) -> Result<(), String> {
        match s.status {
            LpStatus::Optimal => self.verify_optimal(s),
            LpStatus::Infeasible => self.verify_farkas(&s.y, &s.z),
            LpStatus::Unbounded => {
                self.verify_feasible(&s.x)?;
                self.verify_ray(s.ray.as_ref().ok_or("no ray")?)
            }
        }
    }

    /// `a x ≤ b`, `e x = f`, each row relative to `|b_i| + Σ|a_ij x_j|`.
    /// The floor of the scale is the right-hand side's size, 1 on the
    /// scaled data (a row whose terms are all round-off is not judged by
    /// their size alone).
    fn verify_feasible(&self, x: &DVector<f64>) -> Result<(), String> {
        let floor = self.b.amax().max(self.f.amax());
        for (m, r, eq) in [(&self.a, &self.b, false), (&self.e, &self.f, true)] {
            for i in 0..m.nrows() {
                let (v, size) = row_value(m, i, x);
                let res = if eq { (v - r[i]).abs() } else { v - r[i] };
                if res > VERIFY_TOL * (size + r[i].abs()).max(floor) {
                    return Err(format!("row {i} violated by {res:.2e}"));
                }
            }
        }
        Ok(())
    }

    fn verify_optimal(&self, s: &LpSolution) -> Result<(), String> {
        self.verify_feasible(&s.x)?;
        // Dual feasibility: y ≥ 0 and c + a'y + e'z = 0, each entry relative
        // to the terms it sums.
        if let Some(i) = (0..s.y.len()).find(|&i| s.y[i] < 0.0) {
            return Err(format!("multiplier {i} is negative ({:.2e})", s.y[i]));
        }
        // The floor is the largest term of any entry (the cost's size, 1 on
        // the scaled data, or the multipliers' when c = 0).
        let (stat, size) = self.stationarity(&s.y, &s.z, Some(&self.c));
        let floor = size.amax();
        for j in 0..stat.len() {
            if stat[j].abs() > VERIFY_TOL * size[j].max(floor) {
                return Err(format!("stationarity of x{j} off by {:.2e}", stat[j]));
            }
        }
        // Complementarity: the duality gap Σ y_i (b_i − a_i x), relative to
        // the terms y_i |b_i| + y_i Σ|a_ij x_j|.
        let (mut gap, mut scale) = (0.0, 0.0);
        for i in 0..s.y.len() {
            let (v, sz) = row_value(&self.a, i, &s.x);
            gap += s.y[i] * (self.b[i] - v);
            scale += s.y[i] * (sz + self.b[i].abs());
        }
        if gap.abs() > VERIFY_TOL * scale.max(1.0) {
            return Err(format!("duality gap {gap:.2e}"));
        }
        Ok(())
    }

    /// `y ≥ 0`, `a'y + e'z = 0` and `b'y + f'z < 0`, relative.
    fn verify_farkas(&self, y: &DVector<f64>, z: &DVector<f64>) -> Result<(), String> {
        if y.iter().any(|&v| v < 0.0) {
            return Err("Farkas multipliers not ≥ 0".into());
        }
        let (stat, size) = self.stationarity(y, z, None);
        let value = self.b.dot(y) + self.f.dot(z);
        let value_size: f64 = self.b.abs().dot(&y.abs()) + self.f.abs().dot(&z.abs());
        // The ray may be scaled freely: compare `a'y + e'z` against how far
        // below zero `b'y + f'z` is, relative to the terms of each.
        let floor = size.amax().max(f64::MIN_POSITIVE);
        let worst = (0..stat.len())
            .map(|j| stat[j].abs() / size[j].max(floor))
            .fold(0.0, f64::max);
        let proves = value < -VERIFY_TOL.sqrt() * value_size;
        if !proves || worst > VERIFY_TOL {
            return Err(format!(
                "Farkas ray not certified (b'y + f'z = {value:.2e}, residual {worst:.2e})"
            ));
        }
        Ok(())
    }

    /// `a d ≤ 0`, `e d = 0`, `c'd < 0`, relative.
    fn verify_ray(&self, d: &DVector<f64>) -> Result<(), String> {
        let cd = self.c.dot(d);
        let cd_size = self.c.abs().dot(&d.abs());
        let improves = cd < -VERIFY_TOL.sqrt() * cd_size;
        if !improves {
            return Err(format!("ray does not improve (c'd = {cd:.2e})"));
        }
        let floor = d.amax().max(f64::MIN_POSITIVE);
        for (m, eq) in [(&self.a, false), (&self.e, true)] {
            for i in 0..m.nrows() {
                let (v, size) = row_value(m, i, d);
                let res = if eq { v.abs() } else { v };
                if res > VERIFY_TOL * size.max(floor) {
                    return Err(format!("ray leaves row {i} by {res:.2e}"));
                }
            }
        }
        Ok(())
    }

    /// `c + a'y + e'z` (or without `c`) and, entry by entry, the sum of the
    /// magnitudes of its terms.
    fn stationarity(
        &self,
        y: &DVector<f64>,
        z: &DVector<f64>,
        c: Option<&DVector<f64>>,
    ) -> (DVector<f64>, DVector<f64>) {
        let n = self.c.len();
        let mut v = c.cloned().unwrap_or_else(|| DVector::zeros(n));
        let mut size = c.map(|c| c.abs()).unwrap_or_else(|| DVector::zeros(n));
        v += self.a.transpose() * y + self.e.transpose() * z;
        size += self.a.abs().transpose() * y.abs() + self.e.abs().transpose() * z.abs();
        (v, size)
    }

    fn ended(&self, status: LpStatus) -> LpSolution {
        let n = self.c.len();
        LpSolution {
            status,
            x: DVector::from_element(n, f64::NAN),
            objective: match status {
                LpStatus::Infeasible => f64::INFINITY,
                _ => f64::NEG_INFINITY,
            },
            y: DVector::zeros(self.a.nrows()),
            z: DVector::zeros(self.e.nrows()),
            active: Vec::new(),
            ray: None,
        }
    }

    /// The dual in standard form for cost vector `c` (columns y, z⁺, z⁻).
    fn dual_standard(&self, c: &DVector<f64>, pricing: Pricing) -> StdSolution {
        let n = c.len();
        let (p, q) = (self.a.nrows(), self.e.nrows());
        let cols = p + 2 * q;
        let mut a = vec![0.0; n * cols];
        for i in 0..n {
            let row = &mut a[i * cols..(i + 1) * cols];
            for j in 0..p {
                row[j] = self.a[(j, i)];
            }
            for j in 0..q {
                row[p + j] = self.e[(j, i)];
                row[p + q + j] = -self.e[(j, i)];
            }
        }
        let rhs: Vec<f64> = c.iter().map(|v| -v).collect();
        let mut cost = Vec::with_capacity(cols);
        cost.extend(self.b.iter());
        cost.extend(self.f.iter());
        cost.extend(self.f.iter().map(|v| -v));
        solve_standard_with(&a, &rhs, &cost, pricing)
    }

    fn primal_from_dual(&self, d: &StdSolution) -> LpSolution {
        let (p, q) = (self.a.nrows(), self.e.nrows());
        // Reduced costs b_j − π'A'_j ≥ 0 say A π ≤ b: the multipliers are
        // the primal point.
        let x = DVector::from_column_slice(&d.pi);
        let y = DVector::from_iterator(p, d.x[..p].iter().copied());
        let z = DVector::from_iterator(q, (0..q).map(|j| d.x[p + j] - d.x[p + q + j]));
        let mut active: Vec<usize> = d
            .basis
            .iter()
            .flatten()
            .copied()
            .filter(|&j| j < p)
            .collect();
        active.sort_unstable();
        LpSolution {
            status: LpStatus::Optimal,
            objective: self.c.dot(&x),
            x,
            y,
            z,
            active,
            ray: None,
        }
    }
}

/// `a_i'x` and `Σ_j |a_ij x_j|`.
fn row_value(m: &DMatrix<f64>, i: usize, x: &DVector<f64>) -> (f64, f64) {
    (0..m.ncols()).fold((0.0, 0.0), |(v, s), j| {
        let t = m[(i, j)] * x[j];
        (v + t, s + t.abs())
    })
}

/// A right-hand side below this fraction of its row's largest coefficient
/// takes no part in choosing the row's scale.
pub const SCALE_RHS_FLOOR: f64 = 1e-12;

/// Powers of two nearest `v`: scaling by them is exact in floating point,
/// so scaling never adds round-off of its own.
pub fn pow2(v: f64) -> f64 {
    if v > 0.0 && v.is_finite() {
        2f64.powi(v.log2().round() as i32)
    } else {
        1.0
    }
}

/// The LP scaled to unit size (module documentation, point 1):
/// `x = β D x̃`, rows of `a` and `e` multiplied by `R`, the cost by `D/γ`,
/// so that `a x ≤ b ⟺ R a D x̃ ≤ R b / β` and `c'x = βγ · c̃'x̃`.
struct Scaled {
    lp: Lp,
    row_a: Vec<f64>,
    row_e: Vec<f64>,
    col: Vec<f64>,
    beta: f64,
    gamma: f64,
}

impl Scaled {
    fn new(lp: &Lp) -> Scaled {
        let (p, q, n) = (lp.a.nrows(), lp.e.nrows(), lp.c.len());
        let mut a = lp.a.clone();
        let mut e = lp.e.clone();
        let mut row_a = vec![1.0; p];
        let mut row_e = vec![1.0; q];
        let mut col = vec![1.0; n];
        // Geometric-mean scaling (rows, then columns, by `1/√(max·min)` of
        // their non-zero magnitudes) evens out a column whose entries span
        // many orders, then a final ∞-norm equilibration. A row is scaled
        // with its right-hand side (`|u| ≤ 5e9` becomes `2e-10·u ≤ 1`), so
        // that the columns see each variable's natural size, not only its
        // coefficients.
        // Entries that are round-off next to their row's largest (1e-14 in a
        // row of unit norm, from a coordinate transform) take no part in
        // choosing scales: the geometric mean of a column holding one would
        // scale the column by 1e7, and on the scaled data the verification
        // then let a multiplier of −3e-3 pass (a wrong optimum, seen in
        // `minimal` on a thin region).
        // Likewise a row whose coefficients are all round-off next to its
        // right-hand side (`1.5e-19·x ≤ 0.4`, a constraint of a QP projected
        // onto a null space it is constant on): its coefficients would set
        // its scale to 4e9, the right-hand sides would all be divided by
        // that, and the verification then passed a point 2e-7 outside an
        // ordinary row. It is `0 ≤ b_i` to the data's precision, and scaled
        // by its right-hand side alone.
        let significant = |m: &DMatrix<f64>, rhs: &DVector<f64>| {
            DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| {
                m[(i, j)].abs() > SCALE_RHS_FLOOR * m.row(i).amax().max(rhs[i].abs())
            })
        };
        let (sig_a, sig_e) = (significant(&lp.a, &lp.b), significant(&lp.e, &lp.f));
        for round in 0..4 {
            let geometric = round < 3;
            let factor = |v: &mut dyn Iterator<Item = f64>| {
                let (lo, hi) = v
                    .filter(|x| *x != 0.0)
                    .fold((f64::INFINITY, 0.0_f64), |(l, h), x| (l.min(x), h.max(x)));
                if hi == 0.0 {
                    1.0
                } else if geometric {
                    pow2(1.0 / (lo * hi).sqrt())
                } else {
                    pow2(1.0 / hi)
                }
            };
            for (m, r, rhs, sig) in [
                (&mut a, &mut row_a, &lp.b, &sig_a),
                (&mut e, &mut row_e, &lp.f, &sig_e),
            ] {
                for i in 0..m.nrows() {
                    // A right-hand side that is round-off next to the row's
                    // coefficients (1e-35, from a coordinate of 1e-35 in
                    // the data) would set the row's scale by itself — 3e17
                    // — and wreck the solve: it counts as zero.
                    let b_i = (rhs[i] * r[i]).abs();
                    let row_size = m.row(i).amax();
                    let b_i = if b_i > SCALE_RHS_FLOOR * row_size {
                        b_i
                    } else {
                        0.0
                    };
                    let s = factor(
                        &mut (0..m.ncols())
                            .filter(|&j| sig[(i, j)])
                            .map(|j| m[(i, j)].abs())
                            .chain([b_i]),
                    );
                    m.row_mut(i).scale_mut(s);
                    r[i] *= s;
                }
            }
            for j in 0..n {
                let s = factor(
                    &mut (0..p)
                        .filter(|&i| sig_a[(i, j)])
                        .map(|i| a[(i, j)].abs())
                        .chain((0..q).filter(|&i| sig_e[(i, j)]).map(|i| e[(i, j)].abs())),
                );
                a.column_mut(j).scale_mut(s);
                e.column_mut(j).scale_mut(s);
                col[j] *= s;
            }
        }
        let mut b = DVector::from_fn(p, |i, _| lp.b[i] * row_a[i]);
        let mut f = DVector::from_fn(q, |i, _| lp.f[i] * row_e[i]);
        let beta = pow2(b.amax().max(f.amax()));
        b /= beta;
        f /= beta;
        let mut c = DVector::from_fn(n, |j, _| lp.c[j] * col[j]);
        let gamma = pow2(c.amax());
        c /= gamma;
        Scaled {
            lp: Lp { c, a, b, e, f },
            row_a,
            row_e,
            col,
            beta,
            gamma,
        }
    }

    /// Back to the user's units: `x = β D x̃`, `y = γ R ỹ`, `z = γ R z̃`,
    /// a ray `d = D d̃`; the objective recomputed from `x`.
    fn unscale(&self, mut s: LpSolution) -> LpSolution {
        for j in 0..s.x.len() {
            s.x[j] *= self.beta * self.col[j];
        }
        for i in 0..s.y.len() {
            s.y[i] *= self.gamma * self.row_a[i];
        }
        for i in 0..s.z.len() {
            s.z[i] *= self.gamma * self.row_e[i];
        }
        if let Some(d) = s.ray.as_mut() {
            if s.status == LpStatus::Unbounded {
                for j in 0..d.len() {
                    d[j] *= self.col[j];
                }
            }
        }
        if s.status == LpStatus::Optimal {
            s.objective *= self.beta * self.gamma;
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiny_coefficients_are_scaled_not_mistaken_for_zero() {
        // min −x s.t. 1e-12·x ≤ 1e-12, −x ≤ 1: the optimum is x = 1.
        let lp = Lp::inequalities(
            DVector::from_element(1, -1.0),
            DMatrix::from_column_slice(2, 1, &[1e-12, -1.0]),
            DVector::from_vec(vec![1e-12, 1.0]),
        );
        let s = lp.solve().unwrap();
        assert_eq!(s.status, LpStatus::Optimal);
        assert!((s.x[0] - 1.0).abs() < 1e-15, "{}", s.x[0]);
        // Stationarity c + a'y = 0 in the user's units.
        assert!((-1.0 + 1e-12 * s.y[0] - s.y[1]).abs() < 1e-12);
    }

    #[test]
    fn certificates_of_infeasibility_and_unboundedness() {
        // x ≤ −1, −x ≤ −1 (x ≥ 1): infeasible; y = (1, 1) proves it.
        let lp = Lp::inequalities(
            DVector::from_element(1, 0.0),
            DMatrix::from_column_slice(2, 1, &[1.0, -1.0]),
            DVector::from_vec(vec![-1.0, -1.0]),
        );
        let s = lp.solve().unwrap();
        assert_eq!(s.status, LpStatus::Infeasible);
        assert!(s.y.min() >= 0.0 && (lp.a.transpose() * &s.y).amax() < 1e-12);
        assert!(lp.b.dot(&s.y) < 0.0);
        // min −x1 s.t. x1 − x2 ≤ 0, −x1 ≤ 0: unbounded along (1, 1).
        let lp = Lp::inequalities(
            DVector::from_vec(vec![-1.0, 0.0]),
            DMatrix::from_row_slice(2, 2, &[1.0, -1.0, -1.0, 0.0]),
            DVector::from_vec(vec![0.0, 0.0]),
        );
        let s = lp.solve().unwrap();
        assert_eq!(s.status, LpStatus::Unbounded);
        let d = s.ray.unwrap();
        assert!((&lp.a * &d).max() <= 1e-12 && lp.c.dot(&d) < 0.0);
    }
}
