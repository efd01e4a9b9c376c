//! The extended reference governor (11) and smoothed extended IBT
//! (DESIGN.md §3) for the control step, exactly as the online controller
//! selects (`ibt::online::OnlineController::governor_extended`):
//! lexicographic least-squares stages over the feasible set of (11) in
//! `z = (x̃, ũ, α)`,
//!
//! 1. `‖L(A x̃ + B ũ − r)‖²` (+ `ν‖LB(ũ − ũ_prev)‖²`, + `μ‖L(x̃ − x̃_pred)‖²`
//!    when smoothed), `L'L = Qg`;
//! 2. when `μ = 0`, `‖L(x̃ − x̃_pred)‖²`: the `x̃` nearest the previous
//!    prediction;
//! 3. only when `Qg` is singular, `‖Fv(x̃ − x̃_pred)‖²`.
//!
//! Each stage's optimal image `M z*` is unique and is fixed (a slab of
//! half-width [`FIX_ROOM`] per new direction) before the next stage.
//!
//! Every stage's objective is singular (it never sees `α`, and the first
//! sees only `A x̃ + B ũ`), and the runtime's dual active-set method needs
//! a positive definite Hessian. So each stage is solved by the proximal
//! point method, as DAQP does for semi-definite problems: minimize the
//! stage objective plus `(ε/2)‖P(ẑ − ẑ_c)‖²` in dimensionless variables
//! `ẑ`, move the centre `ẑ_c` to the answer, repeat until it stops moving.
//! At that fixed point the proximal term's gradient vanishes and the
//! answer satisfies the stage's own optimality conditions (to `ε` times
//! the last move); each iteration is a strictly convex QP. `P` leaves out
//! the directions the stage's objective curves strongly: there the
//! objective alone makes the QP strictly convex, and a proximal term would
//! only hold the answer back (each iteration closes the gap in a direction
//! of curvature `λ` by `λ/(ε + λ)` only). Without them a stage takes one
//! or two QPs, not three to seven. The directions fixed by earlier stages
//! keep the term: their slabs pin them, and the centre holds their values.
//!
//! What depends on the data and the settings alone — each stage's rows,
//! their directions, the proximal Hessians and their inverse factors, the
//! slabs' rows — is built once per configuration (a `Plan`: with or
//! without the rate term); a step computes only targets, linear terms and
//! right-hand sides, and solves (on the double integrator this halved the
//! extended step: the stages had been rebuilt and refactored every step).
//!
//! Before the stages, the free optimum: the stages' lexicographic optimum
//! without the rows of (11) is a linear map of `(r, x̃_pred, ũ_prev)`,
//! built with the plan; when some `α` makes the rows hold there, it is the
//! stages' answer too (unique in `(x̃, ũ)`), and no QP is solved
//! ([`ExtendedGovernor::free_optimum`]). At the bench points of the double
//! integrator that is every step, and the governor went from 0.64 µs to
//! 0.12 µs.
//!
//! Everything is allocated by [`ExtendedGovernor::new`]; solving allocates
//! nothing.

// Index loops mirror the formulas (rows i, columns j).
#![allow(clippy::needless_range_loop)]

use crate::control::{StepError, EXACT_ROOM, RESTORE_TOL};
use crate::controller::ControllerData;
use crate::matrix::{dot, psd_root, row_dots, sqrt};
use crate::problem;
use crate::qp::{inverse_factor, FixedRows, QpData, QpError, QpWorkspace};
use alloc::vec;
use alloc::vec::Vec;

/// Half-width of the slab that fixes a stage's optimal image, relative to
/// `1 + |value|` in the dimensionless variables: a hundred times the
/// round-off of evaluating the image. Shared with the online controller.
pub const FIX_ROOM: f64 = 1e-14;
/// A direction of a stage's objective is new (not fixed by an earlier
/// stage) above this norm after projection, relative to the largest row,
/// in the dimensionless variables: round-off of a projection is ~1e-15.
/// Shared with the online controller.
pub const STAGE_RANK_TOL: f64 = 1e-10;
/// Eigenvalues (here: pivots of `Qg`'s Cholesky factor) below this,
/// relative to the largest, are zero: `Qg` is then semi-definite and the
/// third stage breaks the tie left. Shared with the online controller.
pub const QG_RANK_TOL: f64 = 1e-12;
/// The bisection for the least relaxation `s*` stops within this of it: a
/// hundredth of EXACT_ROOM, so that the relaxation is the online one to
/// round-off.
pub const BISECTION_TOL: f64 = 3e-15;
/// The proximal weight `ε`, relative to the largest curvature of the
/// stage in the dimensionless variables. Smaller converges in fewer
/// iterations (the error in a direction of curvature `λ` shrinks by
/// `ε/(ε + λ)` per iteration) but conditions the QP worse (`1/ε`); 1e-6
/// keeps both at a few iterations and a Cholesky factor accurate to 1e-10.
pub const PROX_WEIGHT: f64 = 1e-6;
/// The proximal iteration has converged when its centre moves by less than
/// this, relative to `1 + ‖ẑ‖∞`: the stage's optimality conditions then
/// hold to `ε` times that, far below the round-off of the QP.
pub const PROX_TOL: f64 = 1e-13;
/// The steps of the proximal iteration are taken to shrink geometrically,
/// and the distance left predicted from their ratio, when that ratio is
/// below this: the ratio `ε/(ε + λ)` in a direction of curvature `λ` is
/// ~3e-5 on the shipped systems; one near 1 predicts nothing.
pub const PROX_RATIO: f64 = 1e-2;
/// Two proximal steps within this factor of each other are taken for a
/// slide along a face at constant slope, and the centre is pushed ahead.
pub const PROX_LINEAR: f64 = 2.0;
/// Below this (relative to `1 + ‖ẑ‖∞`) an iteration that moved no less
/// than the one before has stalled on the QP's round-off, and the
/// iteration stops: a thousand times the QP's feasibility tolerance,
/// which the stage's conditioning amplifies.
pub const PROX_STALL: f64 = 1e-9;
/// A direction new to a stage (after projection on the fixed ones) is
/// curved strongly enough to need no proximal term when its norm is at
/// least this, relative to the stage's largest row, in the dimensionless
/// variables: its curvature, at least this squared times the largest
/// (`2‖M̂e‖² ≥ 2ν²`), is then no less than the proximal weight
/// [`PROX_WEIGHT`], so the QP is no worse conditioned than with the term.
pub const CURVED_TOL: f64 = 1e-3;
/// Solves spent following the infeasibility certificates towards the
/// least relaxation `s*` before bisection takes over; one or two suffice on
/// the shipped systems.
pub const CERTIFICATE_TRIES: usize = 8;
/// Proximal iterations per stage before the governor gives up (an error,
/// never a silent answer); a few suffice (1–4 along the paper scenario).
pub const PROX_MAX_ITER: usize = 200;

/// Most stages a step solves: tracking, nearest to the prediction, and the
/// `Fv` norm when `Qg` is singular.
const MAX_STAGES: usize = 3;

/// Where a stage row's target `t_k = c_k · w` takes its `w` from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    /// The reference `r` (n).
    Reference,
    /// The previous virtual input `ũ_prev` (m).
    Previous,
    /// The previous prediction `x̃_pred` (n).
    Prediction,
}

/// One stage of a [`Plan`]: its least-squares rows `M̂` (dimensionless),
/// how their targets are made, and its proximal QP's Hessian, factored.
#[derive(Debug, Clone, Default)]
struct Stage {
    rows: usize,
    /// `M̂` (rows × vars): the rows in the user's units times `scale`.
    lsq: Vec<f64>,
    /// `c_k` of each row's target `t_k = c_k · w` (rows × max(n, m)), with
    /// `w` from `source`.
    coef: Vec<f64>,
    source: Vec<Option<Source>>,
    /// The proximal weight `ε`, the projector `P` (vars × vars) of the
    /// proximal term, and `L⁻¹` of `H + εP = LL'` ([`inverse_factor`]).
    eps: f64,
    proj: Vec<f64>,
    factor: Vec<f64>,
    /// The directions this stage fixes for the next: the plan's `fixed`
    /// rows `first..first + fresh`, the strongly curved `curved` of them
    /// first.
    first: usize,
    fresh: usize,
    curved: usize,
}

/// What the stages of one configuration share at every step: the stage
/// rows, their directions, the proximal Hessians and their factors, the
/// slabs' rows. They depend on the data, `ν`, `μ` and whether the rate
/// term is on, never on the step's state or reference, so they are built
/// once (the first step of a configuration) and each step computes only
/// the targets, the linear terms and the right-hand sides.
#[derive(Debug, Clone, Default)]
struct Plan {
    /// `(ν, μ)` (as bits) it was built for; `None`: not built.
    built_for: Option<(u64, u64)>,
    stages: usize,
    stage: Vec<Stage>,
    /// Orthonormal directions fixed by the stages (dimensionless), vars × vars.
    fixed: Vec<f64>,
    /// The slabs' rows `±e` (2 per fixed direction, after the base rows).
    slabs: Vec<f64>,
    /// The free optimum ([`ExtendedGovernor::build_free_map`]): `(x̃, ũ)`
    /// in the user's units as a linear map of `w = (r, x̃_pred, ũ_prev)`,
    /// (n + m) × (2n + m); `free_ok` when it was built.
    free: Vec<f64>,
    free_ok: bool,
}

/// The workspace of the extended governor.
#[derive(Debug, Clone)]
pub struct ExtendedGovernor {
    n: usize,
    m: usize,
    vars: usize,
    /// Rows of (11); the slabs of fixed images follow them.
    base: usize,
    rows: usize,
    g: FixedRows,
    h: Vec<f64>,
    /// The plan whose slabs `g` holds now.
    g_plan: Option<usize>,
    /// `(x̃, ũ, α) = (0, 0, 1)`, the unit point `e_(n+m)`: the virtual state
    /// at the origin and all of the state the error. It satisfies every row
    /// of (11) whenever `x ∈ Ωv` ((11c) is `Fv x ≤ 1`; the others hold with
    /// equality, and are computed exactly there), so a step whose rows hold
    /// at it needs no solve to learn that they are feasible as written.
    origin: usize,
    /// Total relaxation of the rows so far (bounded by RESTORE_TOL), and
    /// whether this step's first solve (the restoration) is done.
    relaxed: f64,
    restored: bool,
    qp: QpWorkspace,
    /// Plans without and with the rate term.
    plans: [Plan; 2],
    /// The stage's targets, its linear term `q = −2M̂'t` and the same with
    /// the proximal term; a Hessian while a plan is built.
    target: Vec<f64>,
    lin: Vec<f64>,
    lin_prox: Vec<f64>,
    hess: Vec<f64>,
    /// Dimensionless variables `ẑ = z / scale`: `x̃_j` in units of
    /// `1/‖Fv e_j‖`, `ũ_j` of `1/‖(Fu/gu) e_j‖`, `α` as it is.
    scale: Vec<f64>,
    /// `L` (rank × n) with `L'L = Qg`.
    qg_root: Vec<f64>,
    qg_rank: usize,
    work: Vec<f64>,
    /// The current iterate and the proximal centre, in ẑ; the answer in
    /// the user's units.
    z: Vec<f64>,
    centre: Vec<f64>,
    answer: Vec<f64>,
    /// Scratch of [`ExtendedGovernor::build_free_map`]: a stage's rows on
    /// its directions (stage rows × vars) and the inverse factor of their
    /// normal equations (vars²).
    free_rows: Vec<f64>,
    free_factor: Vec<f64>,
    /// Whether a solve may take the free optimum (on unless switched off
    /// for a comparison), and whether the last one did.
    free_path: bool,
    took_free: bool,
    /// The gauges the free optimum's check computed: `γ_Ωv(x − x̃)`,
    /// `γ_Ωv(x̃)` and `γ_Ωv(A x̃ + B ũ)`.
    free_gauges: [f64; 3],
}

impl ExtendedGovernor {
    pub fn new(d: &ControllerData) -> ExtendedGovernor {
        let (n, m) = (d.n(), d.m());
        let dims = problem::governor_extended_dims(d);
        let vars = dims.vars;
        let rows = dims.rows + 2 * vars;
        let pv = d.outer.facets();
        let mut scale = vec![1.0; vars];
        let (dx, du) = scale[..n + m].split_at_mut(n);
        problem::unit_sizes(d, dx, du);
        for s in &mut scale[..n + m] {
            *s = 1.0 / *s;
        }
        let mut qg_root = vec![0.0; n * n];
        let mut work = vec![0.0; (n * n).max(vars)];
        let qg_rank = psd_root(d.qg.data(), n, QG_RANK_TOL, &mut qg_root, &mut work);
        let stage_rows = (3 * n).max(pv);
        // The rows in the dimensionless variables ẑ = z / scale: every
        // solve, tolerance and rank decision then sees the same numbers in
        // any units (in raw variables the triple integrator's steps
        // differed between unit systems by 5e-8).
        let mut g = vec![0.0; rows * vars];
        problem::governor_extended_rows(d, &mut g);
        for row in g[..dims.rows * vars].chunks_exact_mut(vars) {
            row.iter_mut().zip(&scale).for_each(|(g, s)| *g *= s);
        }
        let stage = || Stage {
            lsq: vec![0.0; stage_rows * vars],
            coef: vec![0.0; stage_rows * n.max(m)],
            source: vec![None; stage_rows],
            proj: vec![0.0; vars * vars],
            factor: vec![0.0; vars * vars],
            ..Stage::default()
        };
        let plan = || Plan {
            stage: (0..MAX_STAGES).map(|_| stage()).collect(),
            fixed: vec![0.0; vars * vars],
            slabs: vec![0.0; 2 * vars * vars],
            free: vec![0.0; (n + m) * (2 * n + m)],
            ..Plan::default()
        };
        ExtendedGovernor {
            n,
            m,
            vars,
            base: dims.rows,
            rows: dims.rows,
            g: FixedRows::new(g, vars),
            h: vec![0.0; rows],
            g_plan: None,
            origin: n + m,
            relaxed: 0.0,
            restored: false,
            qp: QpWorkspace::new(vars, rows),
            plans: [plan(), plan()],
            target: vec![0.0; stage_rows],
            lin: vec![0.0; vars],
            lin_prox: vec![0.0; vars],
            hess: vec![0.0; vars * vars],
            scale,
            qg_root,
            qg_rank,
            work,
            z: vec![0.0; vars],
            centre: vec![0.0; vars],
            answer: vec![0.0; vars],
            free_rows: vec![0.0; stage_rows * vars],
            free_factor: vec![0.0; vars * vars],
            free_path: true,
            took_free: false,
            free_gauges: [0.0; 3],
        }
    }

    /// Whether solves may take the free optimum when it satisfies the rows
    /// of (11) (the default), or must always run the stages: for comparing
    /// the two (they agree to round-off: the optimum is unique).
    pub fn set_free_path(&mut self, on: bool) {
        self.free_path = on;
    }

    /// Whether the last solve took the free optimum.
    pub fn took_free_path(&self) -> bool {
        self.took_free
    }

    /// When the last solve took the free optimum, the gauges its check
    /// computed at the answer: `γ_Ωv(x − x̃)`, `γ_Ωv(x̃)` and
    /// `γ_Ωv(A x̃ + B ũ)` — what the control step needs for `α`, the same
    /// numbers it would compute.
    pub fn free_gauges(&self) -> Option<[f64; 3]> {
        self.took_free.then_some(self.free_gauges)
    }

    /// The selected virtual state `x̃` of the last solve.
    pub fn virtual_state(&self) -> &[f64] {
        &self.answer[..self.n]
    }

    /// The selected virtual input `ũ` of the last solve.
    pub fn virtual_input(&self) -> &[f64] {
        &self.answer[self.n..self.n + self.m]
    }

    /// (11) at state `x`, previous prediction `xt_pred`, reference `r`,
    /// with the rate term `rate·‖LB(ũ − prev)‖²` when `prev` is given and
    /// smoothing `mu`. The rows are relaxed as online ([`solve_relaxed`]).
    /// The first solve with a given `rate`, `mu` and rate term builds its
    /// `Plan` into the buffers of [`ExtendedGovernor::new`]: no solve
    /// allocates.
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &mut self,
        d: &ControllerData,
        x: &[f64],
        xt_pred: &[f64],
        r: &[f64],
        prev: Option<&[f64]>,
        rate: f64,
        mu: f64,
    ) -> Result<(), StepError> {
        let (n, m, base) = (self.n, self.m, self.base);
        // Data of another shape than the workspace's, or inputs of the
        // wrong length, are refused, never indexed out of bounds.
        if d.n() != n || d.m() != m || problem::governor_extended_dims(d).rows != base {
            return Err(StepError::Length("controller data"));
        }
        for (v, len, what) in [
            (x, n, "state"),
            (xt_pred, n, "virtual state"),
            (r, n, "reference"),
        ] {
            if v.len() != len {
                return Err(StepError::Length(what));
            }
        }
        if prev.is_some_and(|p| p.len() != m) {
            return Err(StepError::Length("previous virtual input"));
        }
        let prev = prev.filter(|_| rate > 0.0);
        let slot = usize::from(prev.is_some());
        if self.plans[slot].built_for != Some((rate.to_bits(), mu.to_bits())) {
            self.build_plan(d, slot, rate, mu)?;
        }
        let v = self.vars;
        let plan = core::mem::take(&mut self.plans[slot]);
        if self.g_plan != Some(slot) {
            for (k, slab) in plan.slabs.chunks_exact(v).enumerate() {
                self.g.set_row(base + k, slab);
            }
            self.g_plan = Some(slot);
        }
        let solved = self.solve_plan(d, &plan, x, xt_pred, r, prev);
        self.plans[slot] = plan;
        solved
    }

    /// The stages of `plan` at this step's data.
    fn solve_plan(
        &mut self,
        d: &ControllerData,
        plan: &Plan,
        x: &[f64],
        xt_pred: &[f64],
        r: &[f64],
        prev: Option<&[f64]>,
    ) -> Result<(), StepError> {
        let (n, m, base) = (self.n, self.m, self.base);
        // The rows of (11) were written once (new) and the slabs' with the
        // plan; only h moves.
        self.took_free = self.free_path && self.free_optimum(d, plan, x, xt_pred, r, prev);
        if self.took_free {
            return Ok(());
        }
        problem::governor_extended_rhs(d, x, &mut self.h[..base]);
        self.rows = base;
        self.relaxed = 0.0;
        self.restored = false;
        // The first centre: the previous prediction and input, and the
        // least α that (11c) allows there, `γ_Ωv(x − x̃_pred)` — any point
        // would do, a near one saves iterations: where the prediction is
        // kept, so is the α that admits it, and the first QP is exact.
        self.centre[..n].copy_from_slice(xt_pred);
        match prev {
            Some(p) => self.centre[n..n + m].copy_from_slice(p),
            None => self.centre[n..n + m].fill(0.0),
        }
        for j in 0..n {
            self.work[j] = x[j] - xt_pred[j];
        }
        self.centre[n + m] = d.outer.gauge(&self.work[..n]).clamp(0.0, 1.0);
        for (c, s) in self.centre.iter_mut().zip(&self.scale) {
            *c /= s;
        }
        for k in 0..plan.stages {
            let stage = &plan.stage[k];
            self.stage_linear(stage, r, prev, xt_pred);
            self.prox_solve(stage)?;
            if k + 1 < plan.stages {
                self.fix_image(plan, stage)?;
            }
        }
        for ((a, z), s) in self.answer.iter_mut().zip(&self.z).zip(&self.scale) {
            *a = z * s;
        }
        Ok(())
    }

    /// The free optimum at this step's data, taken (into `answer`) when it
    /// satisfies the rows of (11) relaxed by EXACT_ROOM, as the stages'
    /// first solve relaxes them; returns whether it was taken.
    ///
    /// The lexicographic optimum of the stages over the rows of (11) is
    /// unique in `(x̃, ũ)` (the stages fix every direction of it, or there
    /// is no free map): when the optimum of the stages without the rows
    /// (the free optimum) satisfies them, it is that optimum, and the
    /// stages would find it too, at the cost of two or three QPs on every
    /// row. No stage sees `α`: the rows admit the free optimum when some
    /// `α` satisfies them there, and `α_lo = γ_Ωv(x − x̃)` does exactly
    /// when `α_lo ≤ α_hi` (DESIGN.md §3, the closed form of the interval
    /// that the control step takes `α` from; (11c) holds at `α_lo` by the
    /// gauge's definition, and (11d)–(11f) are `α ≤ α_hi`).
    fn free_optimum(
        &mut self,
        d: &ControllerData,
        plan: &Plan,
        x: &[f64],
        xt_pred: &[f64],
        r: &[f64],
        prev: Option<&[f64]>,
    ) -> bool {
        if !plan.free_ok {
            return false;
        }
        let (n, m) = (self.n, self.m);
        let inputs = 2 * n + m;
        for (j, map) in plan.free.chunks_exact(inputs).enumerate() {
            let mut s = dot(&map[..n], r) + dot(&map[n..2 * n], xt_pred);
            if let Some(p) = prev {
                s += dot(&map[2 * n..], p);
            }
            self.answer[j] = s;
        }
        let (xt, ut) = self.answer[..n + m].split_at(n);
        for i in 0..n {
            self.work[i] = x[i] - xt[i];
        }
        let lo = d.outer.gauge(&self.work[..n]);
        let xt_gauge = d.outer.gauge(xt);
        problem::predict(d, xt, ut, &mut self.work[..n]);
        let next_gauge = d.outer.gauge(&self.work[..n]);
        let (lo, hi) = problem::alpha_interval_given(d, lo, xt_gauge, ut, next_gauge);
        // False for a NaN as well: the stages then report it.
        let admitted = lo <= hi + EXACT_ROOM;
        if !admitted {
            return false;
        }
        self.free_gauges = [lo, xt_gauge, next_gauge];
        self.answer[n + m] = lo.min(1.0);
        true
    }

    /// Builds `plan.free`, the free optimum as a linear map: the
    /// lexicographic least-squares optimum of the plan's stages with none
    /// of the rows of (11), column `i` at the data `w = e_i` (`w = (r,
    /// x̃_pred, ũ_prev)`; targets are linear in `w`). Each stage moves the
    /// point along its own directions `E` alone, by the least squares of
    /// its rows there: its rows lie in the span of its directions and the
    /// earlier stages', which stay fixed. Built only when the stages fix
    /// every direction of `(x̃, ũ)` (the optimum is then unique and does not
    /// depend on the proximal centre) and every direction is strongly
    /// curved (CURVED_TOL: the normal equations are then conditioned as
    /// the proximal QPs' Hessians are); otherwise every step runs the
    /// stages.
    fn build_free_map(&mut self, plan: &mut Plan) {
        let (n, m) = (self.n, self.m);
        let inputs = 2 * n + m;
        plan.free_ok = false;
        let stages = &plan.stage[..plan.stages];
        let fixed: usize = stages.iter().map(|s| s.fresh).sum();
        if fixed != n + m || stages.iter().any(|s| s.curved != s.fresh) {
            return;
        }
        for i in 0..inputs {
            self.z.fill(0.0);
            // A stage whose rows earlier stages fixed already moves nothing.
            for stage in stages.iter().filter(|s| s.fresh > 0) {
                if !self.free_stage(stage, &plan.fixed, i) {
                    return;
                }
            }
            for j in 0..n + m {
                plan.free[j * inputs + i] = self.z[j] * self.scale[j];
            }
        }
        plan.free_ok = plan.free.iter().all(|x| x.is_finite());
    }

    /// One stage of the free optimum at the data `w = e_i`, from `z` (ẑ):
    /// `z += E'y` with `y` the least squares of `(M̂E') y ≈ t − M̂z` by its
    /// normal equations. `target`, `hess`, `lin` and `lin_prox` serve as
    /// scratch (the plan is being built: no step's data is in them).
    fn free_stage(&mut self, stage: &Stage, fixed: &[f64], i: usize) -> bool {
        let (n, m, v, w) = (self.n, self.m, self.vars, self.n.max(self.m));
        let f = stage.fresh;
        let e = &fixed[stage.first * v..(stage.first + f) * v];
        let a = &mut self.free_rows;
        for k in 0..stage.rows {
            let row = &stage.lsq[k * v..(k + 1) * v];
            let start = match stage.source[k] {
                Some(Source::Reference) => Some((0, n)),
                Some(Source::Prediction) => Some((n, n)),
                Some(Source::Previous) => Some((2 * n, m)),
                None => None,
            };
            let t = match start {
                Some((s, len)) if (s..s + len).contains(&i) => stage.coef[k * w + i - s],
                _ => 0.0,
            };
            self.target[k] = t - dot(row, &self.z);
            for (c, dir) in e.chunks_exact(v).enumerate() {
                a[k * v + c] = dot(row, dir);
            }
        }
        let rows = stage.rows;
        for p in 0..f {
            for q in 0..f {
                self.hess[p * f + q] = (0..rows).map(|k| a[k * v + p] * a[k * v + q]).sum();
            }
            self.lin[p] = (0..rows).map(|k| a[k * v + p] * self.target[k]).sum();
        }
        let l = &mut self.free_factor[..f * f];
        if inverse_factor(&self.hess[..f * f], f, l).is_err() {
            return false;
        }
        // y = L⁻ᵀ L⁻¹ g.
        for p in 0..f {
            self.lin_prox[p] = (0..=p).map(|q| l[p * f + q] * self.lin[q]).sum();
        }
        for p in 0..f {
            let y: f64 = (p..f).map(|q| l[q * f + p] * self.lin_prox[q]).sum();
            for j in 0..v {
                self.z[j] += y * e[p * v + j];
            }
        }
        true
    }

    /// Builds the plan of slot `slot` (0: no rate term, 1: with it) for
    /// `rate` and `mu`: each stage's rows, directions and proximal Hessian,
    /// and the slabs' rows.
    fn build_plan(
        &mut self,
        d: &ControllerData,
        slot: usize,
        rate: f64,
        mu: f64,
    ) -> Result<(), StepError> {
        let (n, v) = (self.n, self.vars);
        let mut plan = core::mem::take(&mut self.plans[slot]);
        plan.built_for = None;
        self.g_plan = None;
        let smoothed = mu > 0.0;
        plan.stages = 1 + usize::from(!smoothed) + usize::from(self.qg_rank < n);
        let mut nfixed = 0;
        let mut built = Ok(());
        for k in 0..plan.stages {
            let stage = &mut plan.stage[k];
            stage.rows = 0;
            match k {
                0 => {
                    self.push_tracking(d, stage, (slot == 1).then_some(rate));
                    if smoothed {
                        self.push_nearest(stage, mu);
                    }
                }
                1 if !smoothed => self.push_nearest(stage, 1.0),
                _ => push_outer_norm(d, stage, v),
            }
            self.stage_hessian(stage);
            stage.first = nfixed;
            let curved = stage_directions(stage, v, &mut plan.fixed, nfixed, &mut self.work);
            stage.curved = curved;
            built = self.prox_hessian(stage, &plan.fixed[nfixed * v..(nfixed + curved) * v]);
            if built.is_err() {
                break;
            }
            if k + 1 < plan.stages {
                for f in nfixed..nfixed + stage.fresh {
                    let e = &plan.fixed[f * v..(f + 1) * v];
                    let (up, down) = (2 * f * v, (2 * f + 1) * v);
                    for j in 0..v {
                        plan.slabs[up + j] = e[j];
                        plan.slabs[down + j] = -e[j];
                    }
                }
            }
            nfixed += stage.fresh;
        }
        // The rows, checked once here (data of absurd size could overflow
        // them): refused at the plan's build rather than at each solve
        // (FixedRows counts them too, and solve_factored refuses them).
        let finite = self.g.data()[..self.base * v]
            .iter()
            .chain(&plan.slabs)
            .all(|x| x.is_finite());
        if built.is_ok() && !finite {
            built = Err(StepError::Solver(QpError::BadProblem));
        }
        if built.is_ok() {
            self.build_free_map(&mut plan);
            plan.built_for = Some((rate.to_bits(), mu.to_bits()));
        }
        self.plans[slot] = plan;
        built
    }

    /// Stage rows `L(A x̃ + B ũ) ≈ L r`, then, with `rate` `ν`,
    /// `√ν LB ũ ≈ √ν LB ũ_prev`.
    fn push_tracking(&self, d: &ControllerData, stage: &mut Stage, rate: Option<f64>) {
        let (n, m, v) = (self.n, self.m, self.vars);
        let w = n.max(m);
        let l = &self.qg_root;
        let mut k = stage.rows;
        for i in 0..self.qg_rank {
            let li = &l[i * n..(i + 1) * n];
            let row = &mut stage.lsq[k * v..(k + 1) * v];
            row.fill(0.0);
            for j in 0..n {
                row[j] = (0..n).map(|q| li[q] * d.a.get(q, j)).sum();
            }
            for j in 0..m {
                row[n + j] = (0..n).map(|q| li[q] * d.b.get(q, j)).sum();
            }
            stage.coef[k * w..k * w + n].copy_from_slice(li);
            stage.source[k] = Some(Source::Reference);
            k += 1;
        }
        if let Some(rate) = rate {
            let s = sqrt(rate);
            for i in 0..self.qg_rank {
                let li = &l[i * n..(i + 1) * n];
                let row = &mut stage.lsq[k * v..(k + 1) * v];
                row.fill(0.0);
                for j in 0..m {
                    row[n + j] = s * (0..n).map(|q| li[q] * d.b.get(q, j)).sum::<f64>();
                }
                stage.coef[k * w..k * w + m].copy_from_slice(&row[n..n + m]);
                stage.source[k] = Some(Source::Previous);
                k += 1;
            }
        }
        stage.rows = k;
    }

    /// Stage rows `√w L x̃ ≈ √w L x̃_pred`.
    fn push_nearest(&self, stage: &mut Stage, weight: f64) {
        let (n, v, w) = (self.n, self.vars, self.n.max(self.m));
        let s = sqrt(weight);
        let mut k = stage.rows;
        for i in 0..self.qg_rank {
            let li = &self.qg_root[i * n..(i + 1) * n];
            let row = &mut stage.lsq[k * v..(k + 1) * v];
            row.fill(0.0);
            for j in 0..n {
                row[j] = s * li[j];
            }
            stage.coef[k * w..k * w + n].copy_from_slice(&row[..n]);
            stage.source[k] = Some(Source::Prediction);
            k += 1;
        }
        stage.rows = k;
    }

    /// The stage's rows scaled to ẑ (`M̂ = M·S`, the rows having been
    /// written in the user's units) and its Hessian `H = 2M̂'M̂` into `hess`.
    fn stage_hessian(&mut self, stage: &mut Stage) {
        let v = self.vars;
        self.hess.fill(0.0);
        for k in 0..stage.rows {
            let row = &mut stage.lsq[k * v..(k + 1) * v];
            row.iter_mut().zip(&self.scale).for_each(|(r, s)| *r *= s);
            for i in 0..v {
                if row[i] == 0.0 {
                    continue;
                }
                for j in 0..v {
                    self.hess[i * v + j] += 2.0 * row[i] * row[j];
                }
            }
        }
    }

    /// The proximal term of the stage: `ε` (PROX_WEIGHT of the largest
    /// curvature), `P = I − E'E` with `E` the stage's strongly curved
    /// directions `curved`, and the factor of `H + εP`.
    fn prox_hessian(&mut self, stage: &mut Stage, curved: &[f64]) -> Result<(), StepError> {
        let v = self.vars;
        let top = (0..v).map(|j| self.hess[j * v + j]).fold(0.0, f64::max);
        stage.eps = if top > 0.0 { PROX_WEIGHT * top } else { 1.0 };
        for i in 0..v {
            for j in 0..v {
                let mut p = if i == j { 1.0 } else { 0.0 };
                for e in curved.chunks_exact(v) {
                    p -= e[i] * e[j];
                }
                stage.proj[i * v + j] = p;
                self.hess[i * v + j] += stage.eps * p;
            }
        }
        inverse_factor(&self.hess, v, &mut stage.factor).map_err(StepError::Solver)
    }

    /// This step's targets `t_k = c_k · w` of the stage's rows and its
    /// linear term `q = −2M̂'t`.
    fn stage_linear(&mut self, stage: &Stage, r: &[f64], prev: Option<&[f64]>, xt_pred: &[f64]) {
        let (v, w) = (self.vars, self.n.max(self.m));
        self.lin.fill(0.0);
        for k in 0..stage.rows {
            let input = match stage.source[k] {
                Some(Source::Reference) => r,
                Some(Source::Previous) => prev.unwrap_or(&[]),
                Some(Source::Prediction) => xt_pred,
                None => &[],
            };
            let coef = &stage.coef[k * w..k * w + input.len()];
            self.target[k] = dot(coef, input);
            let row = &stage.lsq[k * v..(k + 1) * v];
            for i in 0..v {
                if row[i] == 0.0 {
                    continue;
                }
                self.lin[i] -= 2.0 * row[i] * self.target[k];
            }
        }
    }

    /// The stage by proximal point iterations from the current centre; the
    /// answer is left in `z` and `centre`. The proximal term is
    /// `(ε/2)‖P(ẑ − ẑ_c)‖²` with `P = I − E'E`, `E` the stage's strongly
    /// curved directions, in the dimensionless variables `ẑ = z / scale`.
    fn prox_solve(&mut self, stage: &Stage) -> Result<(), StepError> {
        let v = self.vars;
        let (eps, proj) = (stage.eps, &stage.proj);
        let (mut last, mut push) = (f64::INFINITY, 0.0f64);
        for _ in 0..PROX_MAX_ITER {
            // q − εP ẑ_c.
            let (lin, lin_prox) = (&self.lin, &mut self.lin_prox);
            row_dots(proj, v, &self.centre, |i, pc| {
                lin_prox[i] = lin[i] - eps * pc
            });
            self.solve_relaxed(&stage.factor)?;
            // The move in the proximal term's directions (in the strongly
            // curved ones the answer moves freely: no term pulls it back).
            let (mut step, mut size) = (0.0f64, 0.0f64);
            for (j, (c, z)) in self.centre.iter_mut().zip(&self.z).enumerate() {
                self.work[j] = z - *c;
                *c = *z;
            }
            row_dots(proj, v, &self.work[..v], |_, pd| step = step.max(pd.abs()));
            for z in &self.z {
                size = size.max(z.abs());
            }
            // Converged; or converging geometrically (linearly, once the
            // active set settles) with the distance left that the steps
            // predict, `step·ρ/(1 − ρ)` at ratio `ρ`, below PROX_TOL, which
            // saves the iteration that would only confirm it; or stalled on
            // the QP's own round-off: in exact arithmetic the proximal steps
            // never grow (the proximal map is firmly non-expansive), but
            // the QP's rows hold only to QP_FEASIBILITY_TOL, wider than a
            // fixed image's slab, and the answer wanders by that much.
            let tol = 1.0 + size;
            let ratio = step / last;
            let left = if last.is_finite() && ratio < PROX_RATIO {
                step * ratio / (1.0 - ratio)
            } else {
                f64::INFINITY
            };
            if step <= PROX_TOL * tol
                || left <= PROX_TOL * tol
                || (step <= PROX_STALL * tol && step >= last)
            {
                return Ok(());
            }
            // A step like the last: the answer slides along a face where
            // the objective falls at a constant slope, `slope/ε` an
            // iteration (a weight that is singular on the face: seen at
            // 6.7e-4 an iteration for 280 iterations). The centre is
            // pushed on along the move, twice as far each time, until a
            // step differs; the push changes only the path, since the
            // answer is taken at a fixed point alone.
            push = if last.is_finite() && ratio > 1.0 / PROX_LINEAR && ratio < PROX_LINEAR {
                (2.0 * push).max(1.0)
            } else {
                0.0
            };
            for j in 0..v {
                self.centre[j] += push * self.work[j];
            }
            last = step;
        }
        Err(StepError::ProxLimit)
    }

    /// One strictly convex QP on the current rows, `H + εP` given by its
    /// factor (see [`solve_relaxed`]).
    fn solve_relaxed(&mut self, factor: &[f64]) -> Result<(), StepError> {
        let rows = self.rows;
        let room = if self.restored { 0.0 } else { EXACT_ROOM };
        let data = QpData::Factored {
            factor,
            rows: &self.g,
        };
        solve_relaxed(
            &mut self.qp,
            (data, &self.lin_prox),
            &mut self.h[..rows],
            &mut self.relaxed,
            room,
            (!self.restored).then_some(self.origin),
        )?;
        self.restored = true;
        self.z.copy_from_slice(self.qp.solution());
        Ok(())
    }

    /// Ends a stage: the directions of its rows not yet fixed
    /// ([`stage_directions`]) are fixed at their values at the stage's
    /// optimizer, each by a slab of half-width FIX_ROOM (the slabs' rows
    /// are the plan's, in `g` already). The rows so far are relaxed only
    /// by the optimizer's own residual (none, for an exact one), as online.
    fn fix_image(&mut self, plan: &Plan, stage: &Stage) -> Result<(), StepError> {
        let v = self.vars;
        // The QP's final check computed every row's excess at `z` already
        // (the last solve was on these rows and this `h`).
        let mut residual = 0.0f64;
        match self.qp.largest_excess() {
            Some(largest) => residual = residual.max(largest),
            None => {
                for i in 0..self.rows {
                    residual =
                        residual.max(dot(&self.g.data()[i * v..(i + 1) * v], &self.z) - self.h[i]);
                }
            }
        }
        if residual > RESTORE_TOL {
            return Err(StepError::GovernorInfeasible);
        }
        if residual > 0.0 {
            self.h[..self.rows].iter_mut().for_each(|h| *h += residual);
        }
        for f in stage.first..stage.first + stage.fresh {
            let value = dot(&plan.fixed[f * v..(f + 1) * v], &self.z);
            let room = FIX_ROOM * (1.0 + value.abs());
            self.h[self.rows] = value + room;
            self.h[self.rows + 1] = -value + room;
            self.rows += 2;
        }
        Ok(())
    }
}

/// Stage rows `Fv x̃ ≈ Fv x̃_pred` (a norm no change of coordinates
/// alters, for a semi-definite `Qg`).
fn push_outer_norm(d: &ControllerData, stage: &mut Stage, v: usize) {
    let n = d.n();
    let w = n.max(d.m());
    let mut k = stage.rows;
    for i in 0..d.outer.facets() {
        let row = &mut stage.lsq[k * v..(k + 1) * v];
        row.fill(0.0);
        row[..n].copy_from_slice(d.outer.f().row(i));
        stage.coef[k * w..k * w + n].copy_from_slice(&row[..n]);
        stage.source[k] = Some(Source::Prediction);
        k += 1;
    }
    stage.rows = k;
}

/// The directions of the stage's rows new to it: orthonormal (in the
/// dimensionless variables) by Gram–Schmidt against the `nfixed` fixed
/// before (rows of `fixed`) and each other, rows whose remainder is below
/// STAGE_RANK_TOL of the largest left out. Stored after the fixed ones,
/// the strongly curved (remainder ≥ CURVED_TOL of the largest) first;
/// their count is returned, the stage's `fresh` set. The directions depend
/// on the data alone.
fn stage_directions(
    stage: &mut Stage,
    v: usize,
    fixed: &mut [f64],
    nfixed: usize,
    work: &mut [f64],
) -> usize {
    let mut top = 0.0f64;
    for k in 0..stage.rows {
        let row = &stage.lsq[k * v..(k + 1) * v];
        top = top.max(sqrt(dot(row, row)));
    }
    stage.fresh = 0;
    let mut curved = 0;
    // Two passes: the strong directions first (the proximal term's
    // projector needs them together), then the weak ones.
    for strong in [true, false] {
        for k in 0..stage.rows {
            let known = nfixed + stage.fresh;
            if known == v {
                return curved;
            }
            let e = &mut work[..v];
            e.copy_from_slice(&stage.lsq[k * v..(k + 1) * v]);
            // Twice, for orthogonality to round-off.
            for _ in 0..2 {
                for f in 0..known {
                    let fixed = &fixed[f * v..(f + 1) * v];
                    let p = dot(fixed, e);
                    for j in 0..v {
                        e[j] -= p * fixed[j];
                    }
                }
            }
            let norm = sqrt(dot(e, e));
            let is_strong = norm >= CURVED_TOL * top;
            if norm <= STAGE_RANK_TOL * top || is_strong != strong {
                continue;
            }
            e.iter_mut().for_each(|x| *x /= norm);
            fixed[known * v..(known + 1) * v].copy_from_slice(e);
            stage.fresh += 1;
            if strong {
                curved += 1;
            }
        }
    }
    curved
}

/// Solves the QP `(hess, lin, g)` on the rows' right-hand side `h`,
/// relaxed as the online restoration relaxes them: by `max(0, s*) + room`,
/// `s*` the least uniform relaxation that leaves the rows a common point
/// (`room` = [`EXACT_ROOM`] at a step's first solve; 0 later, and then only
/// an empty set is relaxed, by `s* + EXACT_ROOM`). `relaxed` accumulates
/// the total up to [`RESTORE_TOL`] (beyond it the governor is infeasible).
/// Adding `room` only to what is already feasible, not `EXACT_ROOM` on top
/// of an `s*` the runtime never computed, matters: along a row nearly
/// parallel to `ũ` (|Fv B| = 1e-3 on the double integrator) 3e-13 of
/// relaxation moves `ũ` by 5e-10, and the closed loop carries that. With one
/// variable the solver gives `s*` itself; with more, the excess of the row
/// that blocked can exceed `s*` many times (the steps then drift from the
/// online ones, and the constraints are met only to the larger
/// relaxation), so `s*` is bracketed to BISECTION_TOL by solves: near the
/// lower bounds of the solver's infeasibility certificates first (two to
/// four solves), by bisection where they leave it open (~25 more; before
/// the certificates, a sixth of the paper scenario's extended steps spent
/// 15–25 solves here). `feasible_at = Some(j)`, when given, names a unit
/// point `e_j` that may satisfy every row as written: when it does, the
/// rows need no first solve to be known feasible.
pub(crate) fn solve_relaxed(
    qp: &mut QpWorkspace,
    (data, lin): (QpData<'_>, &[f64]),
    h: &mut [f64],
    relaxed: &mut f64,
    room: f64,
    feasible_at: Option<usize>,
) -> Result<(), StepError> {
    // A point at which every row holds as written proves them feasible
    // without a solve (the rows are relaxed by `room` alone then, as when
    // the solve succeeds).
    let v = lin.len();
    let known = feasible_at.is_some_and(|j| holds_at_unit(data.rows(h.len(), v), h, v, j));
    let first = match if known {
        Ok(())
    } else {
        qp.solve_with(data, lin, h).map(|_| ())
    } {
        Ok(_) if room == 0.0 => return Ok(()),
        Ok(_) => {
            h.iter_mut().for_each(|h| *h += room);
            *relaxed += room;
            return match qp.solve_with(data, lin, h) {
                Ok(_) => Ok(()),
                Err(QpError::Infeasible { .. }) => Err(StepError::GovernorInfeasible),
                Err(e) => Err(StepError::Solver(e)),
            };
        }
        Err(QpError::Infeasible { least, .. }) => least,
        Err(e) => return Err(StepError::Solver(e)),
    };
    let budget = RESTORE_TOL - *relaxed;
    // Whether the rows relaxed by `s` (beyond what `h` held on entry) have
    // a common point: `None` when they do, else the lower bound on `s*`
    // that the solver's certificate gives. `applied` is the relaxation `h`
    // holds now.
    let mut applied = 0.0;
    let mut feasible = |s: f64, h: &mut [f64], qp: &mut QpWorkspace| {
        h.iter_mut().for_each(|h| *h += s - applied);
        applied = s;
        match qp.solve_with(data, lin, h) {
            Ok(_) => Ok(None),
            Err(QpError::Infeasible { least, .. }) => Ok(Some(s + least)),
            Err(e) => Err(StepError::Solver(e)),
        }
    };
    let mut least = first.max(0.0);
    if lin.len() > 1 {
        // `s*` bracketed: `s* ≥ lo`, the rows feasible at `hi`. Each
        // infeasible solve's certificate bounds `s*` from below (Farkas;
        // the exact simplex of the online restoration finds the best such
        // bound, which is `s*`), so the next try is just above that bound:
        // cutting planes on the dual, the bounds rise to `s*` in one or two
        // solves. Bisection closes a bracket the certificates leave open —
        // and bisection alone, before, stopped where the QP's feasibility
        // tolerance let it, 7e-15 below the online `s*`.
        let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
        let mut guess = least;
        for _ in 0..CERTIFICATE_TRIES {
            let up = guess + 0.5 * BISECTION_TOL;
            if up > budget {
                break;
            }
            match feasible(up, h, qp)? {
                None => {
                    hi = up;
                    break;
                }
                Some(bound) => {
                    lo = up;
                    // No progress (or a NaN bound): bisection takes over.
                    if bound.partial_cmp(&up) != Some(core::cmp::Ordering::Greater) {
                        break;
                    }
                    guess = bound;
                }
            }
        }
        if hi.is_finite() {
            // Feasible just above a certificate's bound: s* is that bound
            // (the last `guess`) to BISECTION_TOL / 2. A try just below
            // would prove nothing: the QP calls rows feasible to
            // QP_FEASIBILITY_TOL of their scale, ~1e-14 here, wider than
            // the bracket.
            lo = guess;
        } else {
            hi = lo.max(EXACT_ROOM);
            while feasible(hi, h, qp)?.is_some() {
                lo = hi;
                hi *= 2.0;
                if hi > budget {
                    feasible(0.0, h, qp)?;
                    return Err(StepError::GovernorInfeasible);
                }
            }
        }
        while hi - lo > BISECTION_TOL {
            let mid = 0.5 * (lo + hi);
            if feasible(mid, h, qp)?.is_none() {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        least = hi;
    }
    let total = least + room.max(EXACT_ROOM);
    if total > budget || feasible(total, h, qp)?.is_some() {
        return Err(StepError::GovernorInfeasible);
    }
    *relaxed += total;
    Ok(())
}

/// Whether every row `g_i'z ≤ h_i` holds at the unit point `z = e_j`
/// (rows of `v` entries): `g_i'e_j` is `g_ij` exactly (the other products
/// are zeros, the rows being finite), so no product is formed.
fn holds_at_unit(g: &[f64], h: &[f64], v: usize, j: usize) -> bool {
    j < v && g.chunks_exact(v).zip(h).all(|(row, &hi)| row[j] <= hi)
}
