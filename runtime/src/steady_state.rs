//! The admissible steady states and the reference pre-filter onto them
//! (issue 8 item 5).
//!
//! A one-step governor aims `x̃+` at the reference. A set-point beyond what
//! the plant can hold — outside `X`, or a position of a chain of
//! integrators with a speed it cannot keep — is aimed at for ever: each
//! step buys velocity towards it and the next pays it back (the chattering
//! at a bound of `docs/method.md`). The pre-filter gives the governor,
//! instead of `r`, the admissible steady state nearest it in the `Qg` norm:
//!
//! ```text
//!     minimize ‖xs − r‖²_Qg   over (xs, us)
//!     subject to xs = A xs + B us,   Fv xs ≤ 1,   (Fu/gu) us ≤ 1,
//! ```
//!
//! the states the controller can hold (`x̃ = xs`, `ũ = us`, `α = 0` meet
//! (7c)–(7f) and stay there). The equality is removed by a basis `N` of the
//! steady states, `(xs, us) = N θ`, so the problem is a QP in `θ` with
//! `p = dim ker [I − A, −B] ≥ m` variables and the rows of `Ωv` and `U`.
//! Its Hessian `2 Nx'QgNx` is positive definite when `Qg` is definite on
//! the steady states ([`SteadyStateError`] otherwise), so `xs` is unique
//! and the same whatever basis, solver or units: both controllers and the
//! table compute it each their own way. `θ = 0` is feasible with every row
//! slack (the origin is interior to `Ωv` and to `U`), so no relaxation is
//! needed.

// Index loops mirror the formulas (rows i, columns j).
#![allow(clippy::needless_range_loop)]

use crate::controller::ControllerData;
use crate::matrix::{dot, psd_root};
use crate::problem;
use crate::qp::{QpError, QpWorkspace};
use alloc::vec;
use alloc::vec::Vec;

/// Rank decision on the steady-state equations `(I − A) xs − B us = 0`
/// written in gauge units (below): a pivot below this times the largest
/// entry is zero. A mode of `A` within this of 1 counts as an integrator.
pub const STEADY_RANK_TOL: f64 = 1e-10;
/// `Nx'QgNx` is singular when a pivot of its factor falls below this
/// times its largest diagonal entry (the runtime QP's own test).
pub const STEADY_HESS_TOL: f64 = crate::qp::QP_PIVOT_TOL;

/// Why the pre-filter cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SteadyStateError {
    /// `Qg` is singular on the steady states: the projection would not be
    /// unique (e.g. `Qg = diag(0, 1)` with steady states `(x1, 0)`).
    NotUnique,
}

impl core::fmt::Display for SteadyStateError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SteadyStateError::NotUnique => write!(
                f,
                "the governor weight Qg is singular on the steady states: \
                 the projection of the reference onto them would not be unique"
            ),
        }
    }
}

/// A basis `N` of the steady states, `{(xs, us) : (I − A) xs = B us}`:
/// `(n + m) × p`, row-major, the state part in rows `0..n`. Gauss–Jordan
/// elimination with complete pivoting on the equations in dimensionless
/// variables ([`problem::unit_sizes`]; each equation `i` in the units of
/// state `i`), so that the rank decision is the same whatever units the
/// file is in. Returns `(p, N)`.
pub fn basis(d: &ControllerData) -> (usize, Vec<f64>) {
    let (n, m) = (d.n(), d.m());
    let w = n + m;
    let (mut dx, mut du) = (vec![0.0; n], vec![0.0; m]);
    problem::unit_sizes(d, &mut dx, &mut du);
    let scale = |j: usize| if j < n { dx[j] } else { du[j - n] };
    let mut e = vec![0.0; n * w];
    for i in 0..n {
        for j in 0..n {
            let ij = if i == j { 1.0 } else { 0.0 } - d.a.get(i, j);
            e[i * w + j] = ij * dx[i] / dx[j];
        }
        for j in 0..m {
            e[i * w + n + j] = -d.b.get(i, j) * dx[i] / du[j];
        }
    }
    let top = e.iter().fold(0.0, |s: f64, v| s.max(v.abs()));
    let mut col: Vec<usize> = (0..w).collect();
    let mut rank = 0;
    while rank < n {
        let (mut pi, mut pj, mut pv) = (rank, rank, 0.0);
        for i in rank..n {
            for j in rank..w {
                if e[i * w + j].abs() > pv {
                    (pi, pj, pv) = (i, j, e[i * w + j].abs());
                }
            }
        }
        if pv <= STEADY_RANK_TOL * top {
            break;
        }
        for j in 0..w {
            e.swap(rank * w + j, pi * w + j);
        }
        for i in 0..n {
            e.swap(i * w + rank, i * w + pj);
        }
        col.swap(rank, pj);
        let pivot = e[rank * w + rank];
        for j in 0..w {
            e[rank * w + j] /= pivot;
        }
        for i in 0..n {
            let f = e[i * w + rank];
            if i != rank && f != 0.0 {
                for j in 0..w {
                    e[i * w + j] -= f * e[rank * w + j];
                }
            }
        }
        rank += 1;
    }
    // The equations read [I  E12] (columns permuted); each free column k
    // gives the solution z_k = 1, z_pivots = −E12 e_k.
    let p = w - rank;
    let mut nb = vec![0.0; w * p];
    for (c, k) in (rank..w).enumerate() {
        nb[col[k] * p + c] = 1.0 / scale(col[k]);
        for i in 0..rank {
            nb[col[i] * p + c] = -e[i * w + k] / scale(col[i]);
        }
    }
    (p, nb)
}

/// The projection's rows `[Fv Nx; (Fu/gu) Nu] θ ≤ 1` into `g` (rows × p,
/// row-major; rows = facets of `Ωv` + rows of `U`) and `h`.
pub fn rows(d: &ControllerData, p: usize, nb: &[f64], g: &mut [f64], h: &mut [f64]) {
    let (n, m) = (d.n(), d.m());
    let f = d.outer.f();
    for k in 0..f.rows() {
        for c in 0..p {
            g[k * p + c] = (0..n).map(|i| f.get(k, i) * nb[i * p + c]).sum();
        }
    }
    for k in 0..d.gu.len() {
        let row = f.rows() + k;
        for c in 0..p {
            g[row * p + c] = (0..m)
                .map(|j| d.fu.get(k, j) / d.gu[k] * nb[(n + j) * p + c])
                .sum();
        }
    }
    h.fill(1.0);
}

/// The objective `‖Nx θ − r‖²_Qg` as `½ θ'Hθ + q'θ + const`: `H = 2 Nx'QgNx`
/// into `hess` (p², row-major) and `qnx = 2 Nx'Qg` (p × n), so that
/// `q = −qnx r`.
pub fn objective(d: &ControllerData, p: usize, nb: &[f64], hess: &mut [f64], qnx: &mut [f64]) {
    let n = d.n();
    for c in 0..p {
        for i in 0..n {
            qnx[c * n + i] = 2.0 * (0..n).map(|k| nb[k * p + c] * d.qg.get(k, i)).sum::<f64>();
        }
    }
    for c in 0..p {
        for e in 0..p {
            hess[c * p + e] = (0..n).map(|i| qnx[c * n + i] * nb[i * p + e]).sum();
        }
    }
    // Symmetric to the last bit, as the QP's factor expects.
    for c in 0..p {
        for e in 0..c {
            let s = 0.5 * (hess[c * p + e] + hess[e * p + c]);
            hess[c * p + e] = s;
            hess[e * p + c] = s;
        }
    }
}

/// The pre-filter: the problem written once, solved at every step by the
/// runtime's QP. [`SteadyStates::project`] allocates nothing.
#[derive(Debug, Clone)]
pub struct SteadyStates {
    p: usize,
    nb: Vec<f64>,
    hess: Vec<f64>,
    qnx: Vec<f64>,
    lin: Vec<f64>,
    g: Vec<f64>,
    h: Vec<f64>,
    qp: QpWorkspace,
    xs: Vec<f64>,
    /// The reference `xs` was computed for (set-points repeat for many
    /// steps: the same `r` gives the same `xs` without a solve).
    last: Vec<f64>,
    has_last: bool,
}

impl SteadyStates {
    /// The problem for `d` (allocates), refused when `Qg` is singular on
    /// the steady states.
    pub fn new(d: &ControllerData) -> Result<SteadyStates, SteadyStateError> {
        let n = d.n();
        let (p, nb) = basis(d);
        let rows_count = d.outer.facets() + d.gu.len();
        let (mut g, mut h) = (vec![0.0; rows_count * p], vec![0.0; rows_count]);
        rows(d, p, &nb, &mut g, &mut h);
        let (mut hess, mut qnx) = (vec![0.0; p * p], vec![0.0; p * n]);
        objective(d, p, &nb, &mut hess, &mut qnx);
        let (mut root, mut work) = (vec![0.0; p * p], vec![0.0; p * p]);
        if psd_root(&hess, p, STEADY_HESS_TOL, &mut root, &mut work) < p {
            return Err(SteadyStateError::NotUnique);
        }
        Ok(SteadyStates {
            p,
            nb,
            hess,
            qnx,
            lin: vec![0.0; p],
            g,
            h,
            qp: QpWorkspace::new(p, rows_count),
            xs: vec![0.0; n],
            last: vec![0.0; n],
            has_last: false,
        })
    }

    /// The admissible steady state nearest `r` in the `Qg` norm (`r` of
    /// length n, else `BadProblem`; finite: the QP refuses it otherwise).
    /// No allocation; no solve when `r` is the previous call's.
    pub fn project(&mut self, r: &[f64]) -> Result<&[f64], QpError> {
        let (n, p) = (self.xs.len(), self.p);
        if r.len() != n {
            return Err(QpError::BadProblem);
        }
        if self.has_last && self.last[..] == r[..] {
            return Ok(&self.xs);
        }
        self.has_last = false;
        for c in 0..p {
            self.lin[c] = -dot(&self.qnx[c * n..(c + 1) * n], r);
        }
        let theta = self.qp.solve(&self.hess, &self.lin, &self.g, &self.h)?;
        for i in 0..n {
            self.xs[i] = dot(&self.nb[i * p..(i + 1) * p], theta);
        }
        self.last.copy_from_slice(r);
        self.has_last = true;
        Ok(&self.xs)
    }
}
