//! Assembly of the online problems from the controller data (DESIGN.md §2),
//! written once so that every solver — the runtime's own and the
//! generator's clarabel reference — solves the very same problem.
//!
//! Every problem is `min ½ z'Hz + q'z s.t. G z ≤ h` (some with equalities
//! listed separately), with the matrices written row-major into buffers the
//! caller owns: nothing here allocates (but [`GovernorWeights::new`],
//! once, at load). Sizes are given by the `*_dims` functions.
//!
//! Variable orders:
//! - governor (7), reduced: `ũ` (m); full: `(ũ, α)` (m + 1);
//! - extended governor (11): `(x̃, ũ, α)` (n + m + 1);
//! - IBC LP (10): `(ρ, c)` (n + 1);
//! - vertex LP (17): `(w, λ)` (m + 1).

// Index loops mirror the equations (rows i, columns j).
#![allow(clippy::needless_range_loop)]

use crate::controller::ControllerData;
use crate::matrix::{dot, row_dots, unrolled};
use alloc::vec::Vec;

/// The largest state dimension the assembly's stack buffer holds (a table
/// never exceeds it: `table::MAX_DIM`).
pub const MAX_STATE: usize = 64;

/// Shapes of one problem: variables, inequality rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    pub vars: usize,
    pub rows: usize,
}

/// A problem written into caller buffers: `hess` (vars²), `lin` (vars),
/// `g` (rows × vars), `h` (rows).
pub struct QpBuffers<'a> {
    pub hess: &'a mut [f64],
    pub lin: &'a mut [f64],
    pub g: &'a mut [f64],
    pub h: &'a mut [f64],
}

impl QpBuffers<'_> {
    fn clear(&mut self) {
        self.hess.fill(0.0);
        self.lin.fill(0.0);
        self.g.fill(0.0);
        self.h.fill(0.0);
    }
}

/// Row `i` of the input set over its bound, `Fu,ᵢ / gu,ᵢ` (`gu > 0` by
/// `ControllerData::validate`): every row of every problem then has a
/// right-hand side of order 1, like the gauge rows of `Ωv`, whatever the
/// input's units. With `Fu ũ ≤ gu` as written, one yaw-moment bound of
/// 2000 N·m set `‖h‖∞` and, through it, every tolerance relative to
/// `1 + ‖h‖∞` (the polish's, the active-set method's), 2000× too loose
/// for all the other rows: a degenerate vertex of the extended governor
/// could not be certified.
fn input_row(d: &ControllerData, i: usize, out: &mut [f64]) {
    for (o, f) in out.iter_mut().zip(d.fu.row(i)) {
        *o = f / d.gu[i];
    }
}

/// The size of one unit of each variable in the problems' own units: state
/// `j` in gauge units, `‖Fv e_j‖`, input `j` in units of its bounds,
/// `‖diag(gu)⁻¹ Fu e_j‖` (2-norms; positive, `Ωv` and `U` being bounded,
/// floored at the smallest positive number). Dividing by them makes the
/// variables dimensionless: the extended governor solves its stages in
/// them, and the steady-state basis decides its rank in them, so that
/// neither depends on the units of the file.
pub fn unit_sizes(d: &ControllerData, dx: &mut [f64], du: &mut [f64]) {
    let column_norm = |j: usize, of: &dyn Fn(usize, usize) -> f64, count: usize| {
        crate::matrix::sqrt((0..count).map(|i| of(i, j) * of(i, j)).sum::<f64>())
    };
    for (j, s) in dx.iter_mut().enumerate().take(d.n()) {
        *s = column_norm(j, &|i, j| d.outer.f().get(i, j), d.outer.facets()).max(f64::MIN_POSITIVE);
    }
    for (j, s) in du.iter_mut().enumerate().take(d.m()) {
        *s = column_norm(j, &|i, j| d.fu.get(i, j) / d.gu[i], d.gu.len()).max(f64::MIN_POSITIVE);
    }
}

/// `out = A x̃ + B ũ` (n).
pub fn predict(d: &ControllerData, x: &[f64], u: &[f64], out: &mut [f64]) {
    let (n, m) = (d.n(), d.m());
    for i in 0..n {
        out[i] = dot(d.a.row(i), &x[..n]) + dot(d.b.row(i), &u[..m]);
    }
}

/// `(B'QgB)_ij`, the curvature of the governor's objective in `ũ`.
pub fn btqb(d: &ControllerData, i: usize, j: usize) -> f64 {
    let n = d.n();
    let mut s = 0.0;
    for k in 0..n {
        for l in 0..n {
            s += d.b.get(k, i) * d.qg.get(k, l) * d.b.get(l, j);
        }
    }
    s
}

/// The weights of the governor's objective, fixed by the data:
/// `H = 2 B'QgB` (m × m) and `B'Qg` (m × n), row-major. With them a step's
/// objective is one product, `q = −2 B'Qg (r − A x̃)`; formed from `B` and
/// `Qg` at every step they had cost as much as the clipped scalar's whole
/// pass over the rows. Computed once (allocates), by whoever assembles
/// the governor.
#[derive(Debug, Clone, PartialEq)]
pub struct GovernorWeights {
    hess: Vec<f64>,
    btq: Vec<f64>,
}

impl GovernorWeights {
    pub fn new(d: &ControllerData) -> GovernorWeights {
        let (n, m) = (d.n(), d.m());
        let mut hess = alloc::vec![0.0; m * m];
        let mut btq = alloc::vec![0.0; m * n];
        for i in 0..m {
            for j in 0..m {
                hess[i * m + j] = 2.0 * btqb(d, i, j);
            }
            for k in 0..n {
                btq[i * n + k] = (0..n).map(|l| d.b.get(l, i) * d.qg.get(l, k)).sum();
            }
        }
        GovernorWeights { hess, btq }
    }

    /// `2 B'QgB`, m × m row-major.
    pub fn hess(&self) -> &[f64] {
        &self.hess
    }
}

/// The governor objective `‖r − A x̃ − B ũ‖²_Qg` as `½ ũ'Hũ + q'ũ + const`
/// in `ũ` at offset `off` of a problem with `vars` variables: `H = 2 B'QgB`,
/// `q = −2 B'Qg (r − A x̃)` (the weights `w`), with `A x̃` given as `ax`
/// when the caller has it (the same numbers). Writes only those entries.
#[allow(clippy::too_many_arguments)]
fn governor_objective(
    d: &ControllerData,
    w: &GovernorWeights,
    xt: &[f64],
    ax: Option<&[f64]>,
    r: &[f64],
    vars: usize,
    off: usize,
    b: &mut QpBuffers<'_>,
) {
    let (n, m) = (d.n(), d.m());
    for i in 0..m {
        let row = (off + i) * vars + off;
        b.hess[row..row + m].copy_from_slice(&w.hess[i * m..(i + 1) * m]);
    }
    for i in 0..m {
        let mut s = 0.0;
        for (k, btq) in w.btq[i * n..(i + 1) * n].iter().enumerate() {
            let axk = match ax {
                Some(ax) => ax[k],
                None => dot(d.a.row(k), &xt[..n]),
            };
            s += btq * (r[k] - axk);
        }
        b.lin[off + i] = -2.0 * s;
    }
}

pub fn governor_reduced_dims(d: &ControllerData) -> Dims {
    Dims {
        vars: d.m(),
        rows: d.gu.len() + d.outer.facets(),
    }
}

/// The governor (7) at fixed `α` — by DESIGN.md §3 the optimum is attained
/// at `α = γ_Ωv(x − x̃)`, so (7) is this strictly convex QP in `ũ`:
///
/// ```text
///   min ‖r − A x̃ − B ũ‖²_Qg  s.t.  Fu ũ ≤ (1 − α) gu            (7e)
///                                 Fv B ũ ≤ (1 − α)·1 − Fv A x̃   (7f)
/// ```
///
/// (7c) and (7d) do not involve `ũ`; the caller checks them. The input
/// rows, here and in every problem below, are written over `gu`
/// ([`input_row`]).
pub fn governor_reduced(
    d: &ControllerData,
    w: &GovernorWeights,
    xt: &[f64],
    r: &[f64],
    alpha: f64,
    b: &mut QpBuffers<'_>,
) {
    governor_reduced_rows(d, b.g);
    governor_reduced_data(d, w, xt, r, alpha, b);
}

/// The rows `G` of [`governor_reduced`], `[Fu; Fv B]`: the same at every
/// step, so the runtime writes them once.
pub fn governor_reduced_rows(d: &ControllerData, g: &mut [f64]) {
    let (n, m) = (d.n(), d.m());
    let pu = d.gu.len();
    for i in 0..pu {
        input_row(d, i, &mut g[i * m..(i + 1) * m]);
    }
    for i in 0..d.outer.facets() {
        let fv = d.outer.f().row(i);
        let row = pu + i;
        for j in 0..m {
            g[row * m + j] = (0..n).map(|k| fv[k] * d.b.get(k, j)).sum();
        }
    }
}

/// Everything of [`governor_reduced`] but its rows: the objective and the
/// right-hand side, which move with `x̃`, `r` and `α`. Leaves `b.g` alone.
pub fn governor_reduced_data(
    d: &ControllerData,
    w: &GovernorWeights,
    xt: &[f64],
    r: &[f64],
    alpha: f64,
    b: &mut QpBuffers<'_>,
) {
    governor_reduced_objective(d, w, xt, r, b);
    governor_reduced_rhs(d, xt, alpha, b.h);
}

/// The objective of [`governor_reduced`], `H` (m × m) and `q` (m): every
/// entry written, nothing else touched.
pub fn governor_reduced_objective(
    d: &ControllerData,
    w: &GovernorWeights,
    xt: &[f64],
    r: &[f64],
    b: &mut QpBuffers<'_>,
) {
    with_ax(d, xt, |ax| governor_objective(d, w, xt, ax, r, d.m(), 0, b));
}

/// The right-hand side `h` of [`governor_reduced`]: `(1 − α)` for the
/// input rows, `(1 − α) − Fv,ᵢ A x̃` for the rows of `Ωv`.
pub fn governor_reduced_rhs(d: &ControllerData, xt: &[f64], alpha: f64, h: &mut [f64]) {
    let n = d.n();
    let pu = d.gu.len();
    for i in 0..pu {
        h[i] = 1.0 - alpha;
    }
    let fv = d.outer.f();
    with_ax(d, xt, |ax| match ax {
        Some(ax) => row_dots(fv.data(), n, ax, |i, fax| h[pu + i] = (1.0 - alpha) - fax),
        None => {
            for i in 0..d.outer.facets() {
                let fv = fv.row(i);
                let fax: f64 = (0..n).map(|k| fv[k] * dot(d.a.row(k), &xt[..n])).sum();
                h[pu + i] = (1.0 - alpha) - fax;
            }
        }
    });
}

/// `f(Some(A x̃))`, `A x̃` computed once into a stack buffer of the state's
/// size (one of `MAX_STATE` entries cleared at every step had cost as much
/// as the rows of a small system); `f(None)` for states beyond
/// [`MAX_STATE`] (the caller then forms `A x̃` where it needs it).
fn with_ax<T>(d: &ControllerData, xt: &[f64], f: impl FnOnce(Option<&[f64]>) -> T) -> T {
    let n = d.n();
    let fill = |ax: &mut [f64]| {
        for k in 0..n {
            ax[k] = dot(d.a.row(k), &xt[..n]);
        }
    };
    unrolled!(n, N => {
        let mut ax = [0.0; N];
        fill(&mut ax);
        f(Some(&ax))
    }, _ => {
        let mut ax = [0.0; MAX_STATE];
        match ax.get_mut(..n) {
            Some(ax) => {
                fill(ax);
                f(Some(ax))
            }
            None => f(None),
        }
    })
}

pub fn governor_full_dims(d: &ControllerData) -> Dims {
    Dims {
        vars: d.m() + 1,
        rows: 2 * d.outer.facets() + d.gu.len() + d.outer.facets() + 2,
    }
}

/// The full governor (7) in `(ũ, α)`; its Hessian is singular in `α`.
pub fn governor_full(
    d: &ControllerData,
    w: &GovernorWeights,
    x: &[f64],
    xt: &[f64],
    r: &[f64],
    b: &mut QpBuffers<'_>,
) {
    let (n, m) = (d.n(), d.m());
    let vars = m + 1;
    b.clear();
    governor_objective(d, w, xt, None, r, vars, 0, b);
    let pv = d.outer.facets();
    let mut row = 0;
    // (7c) Fv (x − x̃) ≤ α.
    for i in 0..pv {
        let fv = d.outer.f().row(i);
        b.g[row * vars + m] = -1.0;
        b.h[row] = -(0..n).map(|k| fv[k] * (x[k] - xt[k])).sum::<f64>();
        row += 1;
    }
    // (7d) Fv x̃ ≤ 1 − α.
    for i in 0..pv {
        b.g[row * vars + m] = 1.0;
        b.h[row] = 1.0 - dot(d.outer.f().row(i), &xt[..n]);
        row += 1;
    }
    // (7e) Fu ũ + α gu ≤ gu, over gu.
    for i in 0..d.gu.len() {
        input_row(d, i, &mut b.g[row * vars..row * vars + m]);
        b.g[row * vars + m] = 1.0;
        b.h[row] = 1.0;
        row += 1;
    }
    // (7f) Fv B ũ + α ≤ 1 − Fv A x̃.
    for i in 0..pv {
        let fv = d.outer.f().row(i);
        for j in 0..m {
            b.g[row * vars + j] = (0..n).map(|k| fv[k] * d.b.get(k, j)).sum();
        }
        b.g[row * vars + m] = 1.0;
        b.h[row] = 1.0
            - (0..n)
                .map(|k| fv[k] * dot(d.a.row(k), &xt[..n]))
                .sum::<f64>();
        row += 1;
    }
    // 0 ≤ α ≤ 1.
    b.g[row * vars + m] = -1.0;
    b.h[row] = 0.0;
    b.g[(row + 1) * vars + m] = 1.0;
    b.h[row + 1] = 1.0;
}

pub fn governor_extended_dims(d: &ControllerData) -> Dims {
    Dims {
        vars: d.n() + d.m() + 1,
        rows: 3 * d.outer.facets() + d.gu.len() + 2,
    }
}

/// The extended governor (11) in `(x̃, ũ, α)`: (7) with `x̃` free.
/// Objective `‖r − A x̃ − B ũ‖²_Qg`; Hessian singular (rank ≤ n).
pub fn governor_extended(d: &ControllerData, x: &[f64], r: &[f64], b: &mut QpBuffers<'_>) {
    let (n, m) = (d.n(), d.m());
    let vars = n + m + 1;
    b.clear();
    // Objective in z = (x̃, ũ): ‖r − M z‖²_Qg with M = [A B].
    let mcol = |k: usize, j: usize| {
        if j < n {
            d.a.get(k, j)
        } else {
            d.b.get(k, j - n)
        }
    };
    for i in 0..n + m {
        for j in 0..n + m {
            let mut s = 0.0;
            for k in 0..n {
                for l in 0..n {
                    s += mcol(k, i) * d.qg.get(k, l) * mcol(l, j);
                }
            }
            b.hess[i * vars + j] = 2.0 * s;
        }
        let mut s = 0.0;
        for k in 0..n {
            for l in 0..n {
                s += mcol(l, i) * d.qg.get(l, k) * r[k];
            }
        }
        b.lin[i] = -2.0 * s;
    }
    governor_extended_rows(d, b.g);
    governor_extended_rhs(d, x, b.h);
}

/// The rows `G` of [`governor_extended`] (rows × vars, row-major): the
/// same at every step, so the runtime writes them once. Every entry of
/// `g` is written.
pub fn governor_extended_rows(d: &ControllerData, g: &mut [f64]) {
    let (n, m) = (d.n(), d.m());
    let vars = n + m + 1;
    let al = n + m;
    let rows = governor_extended_dims(d).rows;
    g[..rows * vars].fill(0.0);
    let pv = d.outer.facets();
    let mut row = 0;
    // (11c) −Fv x̃ − α ≤ −Fv x.
    for i in 0..pv {
        let fv = d.outer.f().row(i);
        for k in 0..n {
            g[row * vars + k] = -fv[k];
        }
        g[row * vars + al] = -1.0;
        row += 1;
    }
    // (11d) Fv x̃ + α ≤ 1.
    for i in 0..pv {
        g[row * vars..row * vars + n].copy_from_slice(d.outer.f().row(i));
        g[row * vars + al] = 1.0;
        row += 1;
    }
    // (11e) Fu ũ + α gu ≤ gu, over gu.
    for i in 0..d.gu.len() {
        input_row(d, i, &mut g[row * vars + n..row * vars + n + m]);
        g[row * vars + al] = 1.0;
        row += 1;
    }
    // (11f) Fv (A x̃ + B ũ) + α ≤ 1.
    for i in 0..pv {
        let fv = d.outer.f().row(i);
        for j in 0..n {
            g[row * vars + j] = (0..n).map(|k| fv[k] * d.a.get(k, j)).sum();
        }
        for j in 0..m {
            g[row * vars + n + j] = (0..n).map(|k| fv[k] * d.b.get(k, j)).sum();
        }
        g[row * vars + al] = 1.0;
        row += 1;
    }
    // 0 ≤ α ≤ 1.
    g[row * vars + al] = -1.0;
    g[(row + 1) * vars + al] = 1.0;
}

/// The right-hand side `h` of [`governor_extended`] at state `x`: what
/// moves from step to step. Every entry of `h` is written.
pub fn governor_extended_rhs(d: &ControllerData, x: &[f64], h: &mut [f64]) {
    let n = d.n();
    let pv = d.outer.facets();
    row_dots(d.outer.f().data(), n, &x[..n], |i, v| h[i] = -v);
    let mut row = pv;
    for _ in 0..pv {
        h[row] = 1.0;
        row += 1;
    }
    for _ in 0..d.gu.len() {
        h[row] = 1.0;
        row += 1;
    }
    for _ in 0..pv {
        h[row] = 1.0;
        row += 1;
    }
    h[row] = 0.0;
    h[row + 1] = 1.0;
}

pub fn ibc_dims(d: &ControllerData) -> Dims {
    Dims {
        vars: d.n() + 1,
        rows: d.outer.facets() + d.inner.facets() + 2,
    }
}

/// The IBC LP (10) in normalized coordinates `θ = ε/α ∈ Ωv`:
///
/// ```text
///   min c  s.t.  Fv ρ − c·1 ≤ 0,  −Fo ρ + c·1 ≤ 1 − Fo θ,  0 ≤ c ≤ 1.
/// ```
pub fn ibc_lp(d: &ControllerData, theta: &[f64], b: &mut QpBuffers<'_>) {
    let n = d.n();
    let vars = n + 1;
    b.clear();
    b.lin[n] = 1.0;
    let mut row = 0;
    for i in 0..d.outer.facets() {
        b.g[row * vars..row * vars + n].copy_from_slice(d.outer.f().row(i));
        b.g[row * vars + n] = -1.0;
        row += 1;
    }
    for i in 0..d.inner.facets() {
        let fo = d.inner.f().row(i);
        for k in 0..n {
            b.g[row * vars + k] = -fo[k];
        }
        b.g[row * vars + n] = 1.0;
        b.h[row] = 1.0 - dot(fo, &theta[..n]);
        row += 1;
    }
    b.g[row * vars + n] = -1.0;
    b.g[(row + 1) * vars + n] = 1.0;
    b.h[row + 1] = 1.0;
}

pub fn vertex_dims(d: &ControllerData) -> Dims {
    Dims {
        vars: d.m() + 1,
        rows: d.outer.facets() + d.gu.len() + 2,
    }
}

/// The vertex-control LP (17) at `y ∈ Ωv`:
///
/// ```text
///   min λ  s.t.  Fv B w − λ·1 ≤ −Fv A y,  Fu w ≤ gu,  0 ≤ λ ≤ 1.
/// ```
pub fn vertex_lp(d: &ControllerData, y: &[f64], b: &mut QpBuffers<'_>) {
    let (n, m) = (d.n(), d.m());
    let vars = m + 1;
    b.clear();
    b.lin[m] = 1.0;
    let mut row = 0;
    for i in 0..d.outer.facets() {
        let fv = d.outer.f().row(i);
        for j in 0..m {
            b.g[row * vars + j] = (0..n).map(|k| fv[k] * d.b.get(k, j)).sum();
        }
        b.g[row * vars + m] = -1.0;
        b.h[row] = -(0..n)
            .map(|k| fv[k] * dot(d.a.row(k), &y[..n]))
            .sum::<f64>();
        row += 1;
    }
    for i in 0..d.gu.len() {
        input_row(d, i, &mut b.g[row * vars..row * vars + m]);
        b.h[row] = 1.0;
        row += 1;
    }
    b.g[row * vars + m] = -1.0;
    b.g[(row + 1) * vars + m] = 1.0;
    b.h[row + 1] = 1.0;
}

/// The interval `[α_lo, α_hi]` of optimal `α` given the optimal `ũ`
/// (DESIGN.md §3), in closed form from (7c)–(7f):
/// `α_lo = γ_Ωv(x − x̃)`; `α_hi = 1 − max(maxᵢ Fv,ᵢ x̃, maxᵢ Fu,ᵢ ũ / gu,ᵢ,
/// maxᵢ Fv,ᵢ (A x̃ + B ũ), 0)`. `scratch` holds n values. Empty (lo > hi)
/// when the data are infeasible.
pub fn alpha_interval(
    d: &ControllerData,
    x: &[f64],
    xt: &[f64],
    ut: &[f64],
    scratch: &mut [f64],
) -> (f64, f64) {
    let n = d.n();
    for k in 0..n {
        scratch[k] = x[k] - xt[k];
    }
    let lo = d.outer.gauge(&scratch[..n]);
    let xt_gauge = d.outer.gauge(&xt[..n]);
    predict(d, xt, ut, scratch);
    alpha_interval_given(d, lo, xt_gauge, ut, d.outer.gauge(&scratch[..n]))
}

/// [`alpha_interval`] given `α_lo = γ_Ωv(x − x̃)`, `γ_Ωv(x̃)` and
/// `γ_Ωv(A x̃ + B ũ)`, the gauge of the next virtual state, which the
/// control step has computed (and keeps for its next step).
pub fn alpha_interval_given(
    d: &ControllerData,
    lo: f64,
    xt_gauge: f64,
    ut: &[f64],
    next_gauge: f64,
) -> (f64, f64) {
    let mut worst = xt_gauge;
    for i in 0..d.gu.len() {
        worst = worst.max(dot(d.fu.row(i), ut) / d.gu[i]);
    }
    worst = worst.max(next_gauge);
    (lo, 1.0 - worst)
}
