//! The fully online IBT controller (DESIGN.md §2–3): every problem solved at
//! every step, on the matrices assembled by `ibt_runtime::problem`. This is
//! the reference the explicit table must agree with. The QPs go to clarabel
//! where their feasible set has an interior and to our exact active-set
//! method where it has none; the LP stages go to our exact simplex (see
//! `Assembled::solve_with` and `Assembled::solve_lp_exact` for why).
//!
//! Selections (DESIGN.md §3), the same everywhere:
//! - IBC LP (10): `c*` first, then `ρ` minimizing `½‖Fv ρ‖²` over the
//!   optimal face; vertex LP (17): `λ*` first, then `w` minimizing
//!   `½‖diag(gu)⁻¹ Fu w‖²` (norms no change of coordinates alters).
//! - Standard governor (7): the strictly convex QP in `ũ` at
//!   `α_lo = γ_Ωv(x − x̃)`, then `α` from `[α_lo, α_hi]` by the policy.
//! - Extended governor (11): `x̃+ = A x̃ + B ũ` is unique, the split is
//!   not. A lexicographic sequence of least-squares stages (see
//!   [`OnlineController::governor_extended`]): the tracking objective
//!   (plus `μ‖x̃ − x̃_pred‖²_Qg` when smoothed), then the `x̃` nearest the
//!   previous prediction in the `Qg` norm, then — only when `Qg` is
//!   singular — in the norm `‖Fv x‖`, which no change of coordinates
//!   alters. Then `α` by the policy.
//!
//! No silent fallbacks: a step whose selection could not be made exactly
//! is refused ([`StepError::Fallback`]) unless the controller allows
//! fallbacks, and then the step names them ([`Step::fallbacks`]).

pub mod reference;

use crate::online::reference::{solve_qp, RefSolution, RefStatus};
use ibt_runtime::problem::{self, Dims, QpBuffers};
use ibt_runtime::ControllerData;
use nalgebra::{DMatrix, DVector};
use std::fmt;

/// Relaxation of an optimal face in a second stage. Zero: the LP stage
/// comes from our exact simplex, and relaxing the rows by the LP
/// optimizer's own residual (`Assembled::relax`) absorbs its round-off. Any
/// positive value lets the vertex input leave Ωv by that much at every
/// step, and on the boundary of the maximal controlled invariant set
/// (nothing contracts there) it accumulates.
pub const LEX_TOL: f64 = 0.0;
/// `c*` within this of 1 (or 0) is 1 (or 0): the LP's own accuracy (its
/// answers are verified to 1e-9 relative, and are exact to ~1e-15 in
/// practice), so nothing that is not an endpoint is taken for one.
pub const C_END_TOL: f64 = 1e-12;
/// The extended governor's stage constants — the slab that fixes a
/// stage's optimal image, the rank of a stage's new directions, the rank
/// of `Qg` — and the default smoothing: the runtime's, so that both
/// controllers select alike (`ibt_runtime::governor` says why each).
pub use ibt_runtime::control::DEFAULT_SMOOTHING;
/// `α` below this is zero, every relaxation gets `EXACT_ROOM`, and
/// restoration stops at `RESTORE_TOL`: the runtime's constants, so that
/// both controllers decide alike (`ibt_runtime::control` says why each).
pub use ibt_runtime::control::{ALPHA_ZERO, EXACT_ROOM, RESTORE_TOL};
pub use ibt_runtime::governor::{FIX_ROOM, QG_RANK_TOL, STAGE_RANK_TOL};
/// A feasible set narrower than this (relative to `1 + ‖z‖∞`) in every
/// variable an objective sees is a point: the room added to thin sets
/// (EXACT_ROOM) leaves widths of ~1e-12 behind, and a second stage on it
/// cannot move the answer by more.
pub const POINT_WIDTH: f64 = 1e-10;
/// A feasible set whose largest uniform slack is below this has no interior
/// an interior-point method can use.
pub const THIN_SET: f64 = 1e-9;
/// Largest constraint residual, relative to `1 + ‖h‖∞`, of a clarabel point
/// that could not be polished and is still used: its accuracy at its own
/// tolerance (REFERENCE_TOL), no more.
pub const UNPOLISHED_TOL: f64 = 1e-10;
/// `ν` of the governor's rate term when neither the system file nor the
/// command line gives one: from the sweep in the README (it removes the
/// period-2 chattering of `paper.toml` in extended mode, cuts its size
/// six-fold in standard mode, and lowers the tracking cost on most
/// shipped scenarios).
pub const DEFAULT_RATE: f64 = 2.0;
/// The α policies, the same type the runtime uses.
pub use ibt_runtime::control::AlphaPolicy;

/// The governor modes, the same type the runtime uses.
pub use ibt_runtime::control::Mode;
/// The reference pre-filters, the same type the runtime uses.
pub use ibt_runtime::control::Prefilter;

#[derive(Debug, Clone, PartialEq)]
pub enum StepError {
    NonFinite(&'static str),
    /// `x − x̃ ∉ Ωv` or `x̃ ∉ Ωv`: (7c)/(7d) cannot hold for any `α ≤ 1`.
    OutsideOuter {
        gauge: f64,
    },
    GovernorInfeasible,
    Solver(&'static str, RefStatus),
    /// A selection could not be made exactly and fallbacks are not allowed.
    Fallback(&'static str),
    /// With an explicit law: `θ` lies in no region of the table (a hole in
    /// the partition; never a guess).
    NotInTable,
    /// The runtime's control step refused (in a simulation with it).
    Runtime(ibt_runtime::control::StepError),
    /// The steady-state pre-filter was asked for with `Qg` singular on the
    /// steady states (the projection would not be unique).
    SteadyStatesNotUnique,
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StepError::NonFinite(what) => write!(f, "non-finite {what}"),
            StepError::OutsideOuter { gauge } => {
                write!(
                    f,
                    "state outside the outer set: γ_Ωv(x − x̃) + γ_Ωv(x̃) = {gauge:.6} > 1"
                )
            }
            StepError::GovernorInfeasible => write!(f, "the reference governor is infeasible"),
            StepError::Solver(p, s) => write!(f, "no solver could solve the {p}: {s:?}"),
            StepError::Fallback(what) => write!(
                f,
                "the {what} could not be solved exactly (a fallback would be needed; \
                 allow it with --allow-fallback)"
            ),
            StepError::NotInTable => {
                write!(f, "the normalized error lies in no region of the table")
            }
            StepError::Runtime(e) => write!(f, "runtime step: {e}"),
            StepError::SteadyStatesNotUnique => write!(
                f,
                "steady-state pre-filter: {}",
                ibt_runtime::steady_state::SteadyStateError::NotUnique
            ),
        }
    }
}

/// Everything one control step decided.
#[derive(Debug, Clone)]
pub struct Step {
    /// The virtual state used at this step (`x̃_k|k`).
    pub xt: DVector<f64>,
    pub ut: DVector<f64>,
    pub alpha: f64,
    pub alpha_interval: (f64, f64),
    pub c: f64,
    pub theta: DVector<f64>,
    pub rho: DVector<f64>,
    /// `κ(θ)`; the applied input is `u = ũ + α κ`.
    pub kappa: DVector<f64>,
    pub u: DVector<f64>,
    /// `x̃_{k+1} = A x̃ + B ũ`.
    pub xt_next: DVector<f64>,
    /// The reference the governor aimed at: `xref_{k+1}`, or its
    /// steady-state projection.
    pub reference: DVector<f64>,
    /// The selections that fell back to a non-exact path (empty when the
    /// step is exact; never empty without `allow_fallback`).
    pub fallbacks: Vec<&'static str>,
}

/// Owned buffers for one assembled problem.
struct Assembled {
    dims: Dims,
    /// Restoration found no interior worth the name (`s* > −THIN_SET`):
    /// the exact active-set method goes first, clarabel would stall.
    thin: bool,
    /// A point feasible for the (relaxed) rows, where one is known: the
    /// restoration's optimizer, or the LP optimizer for a second stage. The
    /// exact method starts there instead of solving an LP for a vertex.
    start: Option<DVector<f64>>,
    hess: Vec<f64>,
    lin: Vec<f64>,
    g: Vec<f64>,
    h: Vec<f64>,
}

impl Assembled {
    fn new(dims: Dims) -> Assembled {
        Assembled {
            dims,
            thin: false,
            start: None,
            hess: vec![0.0; dims.vars * dims.vars],
            lin: vec![0.0; dims.vars],
            g: vec![0.0; dims.rows * dims.vars],
            h: vec![0.0; dims.rows],
        }
    }
    fn buffers(&mut self) -> QpBuffers<'_> {
        QpBuffers {
            hess: &mut self.hess,
            lin: &mut self.lin,
            g: &mut self.g,
            h: &mut self.h,
        }
    }
    fn g_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.dims.rows, self.dims.vars, &self.g)
    }
    fn h_vector(&self) -> DVector<f64> {
        DVector::from_column_slice(&self.h)
    }
    /// Solves with the assembled objective, or with `hess`/`lin` replaced:
    /// clarabel first, kept when polished to a verified KKT point; else our
    /// exact active-set method (feasible sets without interior, where
    /// clarabel stalls); clarabel's unpolished point only as a last resort.
    /// Exactness matters: on the boundary of the maximal controlled
    /// invariant set nothing contracts, so per-step errors add up.
    fn solve_with(&self, hess: Option<&DMatrix<f64>>, lin: &DVector<f64>) -> RefSolution {
        let v = self.dims.vars;
        let (g, h) = (self.g_matrix(), self.h_vector());
        let zero = DMatrix::zeros(v, v);
        let p = hess.unwrap_or(&zero);
        let solution = |x: DVector<f64>| {
            let objective = lin.dot(&x) + hess.map_or(0.0, |p| 0.5 * x.dot(&(p * &x)));
            RefSolution {
                status: RefStatus::Optimal,
                x,
                objective,
                polished: true,
            }
        };
        // Our active-set method: the optimizer, or its last iterate.
        let exact = || {
            let (status, x) = match &self.start {
                Some(z) => crate::lp::qp::solve_from(p, lin, &g, &h, z.clone()),
                None => crate::lp::qp::solve(p, lin, &g, &h),
            };
            if status == crate::lp::qp::QpStatus::Optimal {
                Ok(solution(x))
            } else {
                Err(x)
            }
        };
        let mut guesses: Vec<DVector<f64>> = Vec::new();
        if self.thin {
            match exact() {
                Ok(s) => return s,
                Err(x) => guesses.push(x),
            }
        }
        let mut s = solve_qp(hess, lin, &g, &h, &DMatrix::zeros(0, v), &DVector::zeros(0));
        if s.status == RefStatus::Optimal && s.polished {
            return s;
        }
        // The exact method, unless it already failed above (it is
        // deterministic: a second try would fail the same way).
        if !self.thin {
            match exact() {
                Ok(e) => return e,
                Err(x) => guesses.push(x),
            }
        }
        // The exact method again, from the feasible point nearest
        // clarabel's unpolished one along the segment from the known
        // feasible point: away from the degenerate vertex the restoration
        // starts at (hundreds of rows through one point on the triple
        // integrator, where the method cycled to its iteration cap).
        if let (RefStatus::Optimal, Some(z)) = (s.status, &self.start) {
            let d = &s.x - z;
            let (gz, gd) = (&g * z, &g * &d);
            let t = (0..gz.len())
                .filter(|&i| gd[i] > 0.0)
                .map(|i| ((h[i] - gz[i]) / gd[i]).max(0.0))
                .fold(1.0f64, f64::min);
            let (status, x) = crate::lp::qp::solve_from(p, lin, &g, &h, z + d * t);
            if status == crate::lp::qp::QpStatus::Optimal {
                return solution(x);
            }
        }
        // The KKT conditions on an active set guessed from clarabel's point
        // or the active-set method's last iterate, by the verified simplex:
        // exact too, and indifferent to degenerate working sets.
        if s.status == RefStatus::Optimal {
            guesses.insert(0, s.x.clone());
        }
        for guess in &guesses {
            if let Some(x) = crate::lp::qp::solve_on_active_set(p, lin, &g, &h, guess) {
                return solution(x);
            }
        }
        // A feasible set that is a point in every variable the objective
        // sees: its known feasible point is the optimizer, to the set's
        // width (certified by LPs).
        if let Some(z) = &self.start {
            if point_like(p, lin, &g, &h, z) {
                return solution(z.clone());
            }
        }
        // Clarabel's unpolished point, the last resort (a fallback the
        // caller reports), only when it is feasible to UNPOLISHED_TOL: on a
        // degenerate vertex it can be off by 1e-6 (seen on the triple
        // integrator), which would break the decomposition
        // θ = c·θv + (1 − c)·θo downstream.
        let scale = 1.0 + h.amax();
        if s.status == RefStatus::Optimal && (&g * &s.x - &h).max() > UNPOLISHED_TOL * scale {
            s.status = RefStatus::Failed;
        }
        s
    }

    fn solve(&self) -> RefSolution {
        let hess = DMatrix::from_row_slice(self.dims.vars, self.dims.vars, &self.hess);
        let lin = DVector::from_column_slice(&self.lin);
        let p = (hess.amax() > 0.0).then_some(&hess);
        self.solve_with(p, &lin)
    }

    /// Appends the row `row·z ≤ rhs`.
    fn push_row(&mut self, row: &[f64], rhs: f64) {
        self.g.extend_from_slice(row);
        self.h.push(rhs);
        self.dims.rows += 1;
    }

    /// The LP `min lin'z s.t. G z ≤ h` by our exact simplex. An LP stage
    /// goes here rather than to clarabel: whenever α = α_lo, θ lies on ∂Ωv
    /// and the IBC LP's feasible set is the single point (ρ = θ, c = 1),
    /// on which an interior-point method reports infeasibility. The data
    /// are solved as they are; only if that fails (round-off left them
    /// empty, or the simplex met a singular basis on a point-like set) is
    /// the LP restored and solved again.
    fn solve_lp_exact(&mut self, what: &'static str) -> Result<DVector<f64>, StepError> {
        let solve = |a: &Assembled| {
            crate::lp::Lp::inequalities(
                DVector::from_column_slice(&a.lin),
                a.g_matrix(),
                a.h_vector(),
            )
            .solve()
        };
        let first = match solve(self) {
            Ok(s) if s.status == crate::lp::LpStatus::Optimal => Ok(s),
            _ => {
                self.restore()?;
                solve(self)
            }
        };
        match first {
            Ok(s) if s.status == crate::lp::LpStatus::Optimal => Ok(s.x),
            Ok(_) => Err(StepError::Solver(what, RefStatus::Infeasible)),
            Err(_) => Err(StepError::Solver(what, RefStatus::Failed)),
        }
    }

    /// Feasibility restoration. On the boundary of the maximal controlled
    /// invariant set the governor's feasible set is a single point
    /// (Prop. III.1 guarantees it exists), and the previous step's round-off
    /// can leave it empty by ~1e-10. Our exact simplex finds the smallest
    /// uniform relaxation `s*` (`G z ≤ h + s*`); the rows are relaxed by
    /// `max(0, s*) + EXACT_ROOM`. A relaxation above `RESTORE_TOL` is a
    /// genuine infeasibility.
    fn restore(&mut self) -> Result<f64, StepError> {
        let (r, v) = (self.dims.rows, self.dims.vars);
        let mut g = DMatrix::zeros(r + 1, v + 1);
        g.view_mut((0, 0), (r, v)).copy_from(&self.g_matrix());
        for i in 0..r {
            g[(i, v)] = -1.0;
        }
        g[(r, v)] = -1.0; // s ≥ −1 keeps the LP bounded
        let mut h = DVector::zeros(r + 1);
        h.rows_mut(0, r).copy_from(&self.h_vector());
        h[r] = 1.0;
        let mut c = DVector::zeros(v + 1);
        c[v] = 1.0;
        let s = crate::lp::Lp::inequalities(c, g, h)
            .solve()
            .map_err(|_| StepError::Solver("feasibility restoration", RefStatus::Failed))?;
        let s_star = match s.status {
            crate::lp::LpStatus::Optimal => s.x[v],
            _ => return Err(StepError::GovernorInfeasible),
        };
        self.relax(s_star)?;
        self.thin = s_star > -THIN_SET;
        self.start = Some(s.x.rows(0, v).into_owned());
        Ok(s_star)
    }

    /// Relaxes every row by `max(0, excess) + EXACT_ROOM`, where `excess` is
    /// the largest violation of a point that must be feasible.
    fn relax(&mut self, excess: f64) -> Result<(), StepError> {
        if excess > RESTORE_TOL {
            return Err(StepError::GovernorInfeasible);
        }
        let relax = excess.max(0.0) + EXACT_ROOM;
        self.h.iter_mut().for_each(|h| *h += relax);
        Ok(())
    }
}

/// Whether `{G z ≤ h}` has width below `POINT_WIDTH` (relative to
/// `1 + ‖z‖∞`) along every variable that the objective `½z'Pz + q'z`
/// sees, by two verified LPs per variable: then the feasible point `z` is
/// an optimizer to that width. Variables the objective ignores (the
/// governor's `α`, a second stage's `c`) may range freely.
fn point_like(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    g: &DMatrix<f64>,
    h: &DVector<f64>,
    z: &DVector<f64>,
) -> bool {
    let v = q.len();
    let reach = POINT_WIDTH * (1.0 + z.amax());
    (0..v)
        .filter(|&j| q[j] != 0.0 || p.row(j).iter().any(|&x| x != 0.0))
        .all(|j| {
            [1.0, -1.0].iter().all(|&sign| {
                let mut c = DVector::zeros(v);
                c[j] = -sign; // maximize sign·z_j
                match crate::lp::Lp::inequalities(c, g.clone(), h.clone()).solve() {
                    Ok(s) if s.status == crate::lp::LpStatus::Optimal => {
                        sign * (s.x[j] - z[j]) <= reach
                    }
                    _ => false,
                }
            })
        })
}

fn ok(s: RefSolution, what: &'static str) -> Result<RefSolution, StepError> {
    match s.status {
        RefStatus::Optimal => Ok(s),
        RefStatus::Infeasible if what.ends_with("governor QP") => {
            Err(StepError::GovernorInfeasible)
        }
        st => Err(StepError::Solver(what, st)),
    }
}

/// The steady-state pre-filter's QP in `θ`, `(xs, us) = N θ`, assembled
/// once by `ibt_runtime::steady_state` (the runtime's own problem), solved
/// here by clarabel and our exact method.
struct SteadyProjection {
    /// `N`, `(n + m) × p`.
    basis: DMatrix<f64>,
    hess: DMatrix<f64>,
    /// `2 Nx'Qg` (p × n): the linear term is `−qnx r`.
    qnx: DMatrix<f64>,
    /// The rows of `Ωv` and `U` (the objective is given at each solve).
    problem: Assembled,
}

impl SteadyProjection {
    fn new(d: &ControllerData) -> Result<SteadyProjection, StepError> {
        use ibt_runtime::steady_state as ss;
        let n = d.n();
        let (p, nb) = ss::basis(d);
        let mut problem = Assembled::new(Dims {
            vars: p,
            rows: d.outer.facets() + d.gu.len(),
        });
        ss::rows(d, p, &nb, &mut problem.g, &mut problem.h);
        let (mut hess, mut qnx) = (vec![0.0; p * p], vec![0.0; p * n]);
        ss::objective(d, p, &nb, &mut hess, &mut qnx);
        let hess = DMatrix::from_row_slice(p, p, &hess);
        // Definite, else the projection is not unique: the runtime's test
        // (its factor), so that both controllers accept the same weights.
        if ss::SteadyStates::new(d).is_err() {
            return Err(StepError::SteadyStatesNotUnique);
        }
        Ok(SteadyProjection {
            basis: DMatrix::from_row_slice(n + d.m(), p, &nb),
            hess,
            qnx: DMatrix::from_row_slice(p, n, &qnx),
            problem,
        })
    }
}

/// The online controller: system data plus its choices.
pub struct OnlineController {
    pub data: ControllerData,
    pub mode: Mode,
    pub policy: AlphaPolicy,
    /// `μ` of smoothed extended IBT (DESIGN.md §3); 0 is (11).
    pub smoothing: f64,
    /// `ν` of the governor's rate term `ν‖B(ũ − ũ_prev)‖²_Qg` (both modes;
    /// 0: none). A change of `ũ` is weighed by the change of the virtual
    /// state it makes, in the `Qg` norm: no units enter.
    pub rate: f64,
    /// Accept a selection that could not be made exactly (and say so in
    /// the step) instead of refusing the step.
    pub allow_fallback: bool,
    k: DMatrix<f64>,
    /// `L` with `L'L = Qg`, full row rank (the eigenvectors of the non-zero
    /// eigenvalues): the tracking and prediction stages are `‖L·‖²`.
    qg_root: DMatrix<f64>,
    /// `Fv` and `diag(gu)⁻¹ Fu`: the selections of the IBC and vertex LPs
    /// are least-norm in `‖Fv ρ‖` and `‖diag(gu)⁻¹ Fu w‖` (full column rank,
    /// both sets being bounded), norms that no linear change of the state
    /// or input coordinates alters; `‖ρ‖` and `‖w‖` in the user's units
    /// would make the selection, hence `κ`, depend on them.
    outer_f: DMatrix<f64>,
    input_f: DMatrix<f64>,
    /// The explicit law to take `c` and `κ` from instead of the LPs (10)
    /// and (17) (`None`: fully online).
    law: Option<std::sync::Arc<ibt_runtime::Table>>,
    /// The steady-state pre-filter (`None`: the reference as it comes).
    steady: Option<SteadyProjection>,
    /// The fallbacks taken during the current step: scratch that
    /// `step_after` clears at its start and hands to the `Step` at its end
    /// (one step at a time per controller; the problems themselves hold no
    /// state between steps).
    log: std::sync::Mutex<Vec<&'static str>>,
}

impl OnlineController {
    pub fn new(data: ControllerData, mode: Mode, policy: AlphaPolicy) -> OnlineController {
        let k = DMatrix::from_row_slice(data.k.rows(), data.k.cols(), data.k.data());
        let n = data.n();
        let qg = DMatrix::from_row_slice(n, n, data.qg.data());
        let eig = nalgebra::SymmetricEigen::new((&qg + qg.transpose()) * 0.5);
        let top = eig.eigenvalues.amax();
        let keep: Vec<usize> = (0..n)
            .filter(|&i| eig.eigenvalues[i] > QG_RANK_TOL * top)
            .collect();
        let qg_root = DMatrix::from_fn(keep.len(), n, |r, c| {
            eig.eigenvalues[keep[r]].sqrt() * eig.eigenvectors[(c, keep[r])]
        });
        let outer_f = DMatrix::from_row_slice(data.outer.facets(), n, data.outer.f().data());
        let m = data.m();
        let input_f = DMatrix::from_fn(data.gu.len(), m, |i, j| data.fu.get(i, j) / data.gu[i]);
        OnlineController {
            data,
            mode,
            policy,
            smoothing: 0.0,
            rate: 0.0,
            allow_fallback: false,
            k,
            qg_root,
            outer_f,
            input_f,
            law: None,
            steady: None,
            log: std::sync::Mutex::new(Vec::new()),
        }
    }

    /// The same controller with the reference pre-filter `prefilter`;
    /// refused when `Qg` is singular on the steady states.
    pub fn with_prefilter(mut self, prefilter: Prefilter) -> Result<OnlineController, StepError> {
        self.steady = match prefilter {
            Prefilter::None => None,
            Prefilter::SteadyState => Some(SteadyProjection::new(&self.data)?),
        };
        Ok(self)
    }

    /// The reference the governor aims at: `r`, or the admissible steady
    /// state nearest it in the `Qg` norm (`ibt_runtime::steady_state`).
    pub fn aimed_reference(&self, r: &DVector<f64>) -> Result<DVector<f64>, StepError> {
        let Some(sp) = &self.steady else {
            return Ok(r.clone());
        };
        let lin = -(&sp.qnx * r);
        const WHAT: &str = "steady-state projection";
        let s = self.exact(sp.problem.solve_with(Some(&sp.hess), &lin), WHAT)?;
        let n = self.data.n();
        Ok(sp.basis.rows(0, n) * s.x)
    }

    /// The same controller with smoothing `μ ≥ 0` (extended mode only).
    pub fn with_smoothing(mut self, mu: f64) -> OnlineController {
        self.smoothing = mu;
        self
    }

    /// The same controller with the rate term `ν ≥ 0`.
    pub fn with_rate(mut self, nu: f64) -> OnlineController {
        self.rate = nu;
        self
    }

    /// The same controller with `c` and `κ` from the explicit law `table`
    /// (its point location and its evaluation of κ);
    /// the governor stays this controller's.
    pub fn with_law(mut self, table: std::sync::Arc<ibt_runtime::Table>) -> OnlineController {
        self.law = Some(table);
        self
    }

    /// The same controller, accepting fallbacks or not.
    pub fn with_fallback(mut self, allow: bool) -> OnlineController {
        self.allow_fallback = allow;
        self
    }

    /// A selection that could not be made exactly: an error, or — when
    /// allowed — a note in the step.
    fn fallback(&self, what: &'static str) -> Result<(), StepError> {
        if !self.allow_fallback {
            return Err(StepError::Fallback(what));
        }
        self.log.lock().expect("not poisoned").push(what);
        Ok(())
    }

    /// A solution from [`Assembled::solve_with`], refusing an unpolished
    /// interior-point point unless fallbacks are allowed.
    fn exact(&self, s: RefSolution, what: &'static str) -> Result<RefSolution, StepError> {
        let s = ok(s, what)?;
        if !s.polished {
            self.fallback(what)?;
        }
        Ok(s)
    }

    /// One step at state `x`, virtual state `xt` (standard: `x̃_k`;
    /// extended: the previous prediction, used for the tie-break) and
    /// reference `r = xref_{k+1}`.
    pub fn step(
        &self,
        x: &DVector<f64>,
        xt: &DVector<f64>,
        r: &DVector<f64>,
    ) -> Result<Step, StepError> {
        self.step_after(x, xt, r, None)
    }

    /// [`OnlineController::step`] after a step whose virtual input was
    /// `prev` (the rate term's `ũ_prev`; `None` at the first step, or
    /// without a rate term).
    pub fn step_after(
        &self,
        x: &DVector<f64>,
        xt: &DVector<f64>,
        r: &DVector<f64>,
        prev: Option<&DVector<f64>>,
    ) -> Result<Step, StepError> {
        for (v, what) in [(x, "state"), (xt, "virtual state"), (r, "reference")] {
            if !v.iter().all(|a| a.is_finite()) {
                return Err(StepError::NonFinite(what));
            }
        }
        if prev.is_some_and(|p| !p.iter().all(|a| a.is_finite())) {
            return Err(StepError::NonFinite("previous virtual input"));
        }
        let prev = prev.filter(|_| self.rate > 0.0);
        self.log.lock().expect("not poisoned").clear();
        let reference = self.aimed_reference(r)?;
        let r = &reference;
        let (xt, ut) = match self.mode {
            Mode::Standard => (xt.clone(), self.governor_standard_after(x, xt, r, prev)?),
            Mode::Extended => self.governor_extended_after(x, xt, r, prev)?,
        };
        let n = self.data.n();
        let mut scratch = vec![0.0; n];
        let interval = problem::alpha_interval(
            &self.data,
            x.as_slice(),
            xt.as_slice(),
            ut.as_slice(),
            &mut scratch,
        );
        let alpha = self.select_alpha(interval, &(x - &xt));
        let eps = x - &xt;
        let (theta, c, rho, kappa) = if alpha <= ALPHA_ZERO {
            (
                DVector::zeros(n),
                0.0,
                DVector::zeros(n),
                DVector::zeros(self.data.m()),
            )
        } else {
            // α ≥ γ_Ωv(ε) by the interval, so θ ∈ Ωv up to rounding.
            let theta = &eps / alpha;
            let theta = &theta / self.data.outer.gauge(theta.as_slice()).max(1.0);
            match &self.law {
                None => {
                    let (c, rho) = self.ibc(&theta)?;
                    let kappa = self.kappa(&theta, c, &rho)?;
                    (theta, c, rho, kappa)
                }
                Some(table) => {
                    let (c, rho, kappa) = explicit_law(table, &theta)?;
                    (theta, c, rho, kappa)
                }
            }
        };
        let u = &ut + &kappa * alpha;
        let mut xt_next = vec![0.0; n];
        problem::predict(&self.data, xt.as_slice(), ut.as_slice(), &mut xt_next);
        Ok(Step {
            xt,
            ut,
            alpha,
            alpha_interval: interval,
            c,
            theta,
            rho,
            kappa,
            u,
            xt_next: DVector::from_vec(xt_next),
            reference,
            fallbacks: std::mem::take(&mut *self.log.lock().expect("not poisoned")),
        })
    }

    fn select_alpha(&self, (lo, hi): (f64, f64), eps: &DVector<f64>) -> f64 {
        self.policy
            .select(lo, hi, self.data.inner.gauge(eps.as_slice()))
    }

    /// (7) as the QP in `ũ` at `α_lo` (DESIGN.md §3).
    pub fn governor_standard(
        &self,
        x: &DVector<f64>,
        xt: &DVector<f64>,
        r: &DVector<f64>,
    ) -> Result<DVector<f64>, StepError> {
        self.governor_standard_after(x, xt, r, None)
    }

    /// (7) with the rate term `ν‖B(ũ − prev)‖²_Qg` when `prev` is given.
    fn governor_standard_after(
        &self,
        x: &DVector<f64>,
        xt: &DVector<f64>,
        r: &DVector<f64>,
        prev: Option<&DVector<f64>>,
    ) -> Result<DVector<f64>, StepError> {
        let d = &self.data;
        let lo = d.outer.gauge((x - xt).as_slice());
        let total = lo + d.outer.gauge(xt.as_slice());
        // Up to RESTORE_TOL of round-off is absorbed by restoration below.
        if total > 1.0 + RESTORE_TOL {
            return Err(StepError::OutsideOuter { gauge: total });
        }
        let mut a = Assembled::new(problem::governor_reduced_dims(d));
        problem::governor_reduced(
            d,
            &problem::GovernorWeights::new(d),
            xt.as_slice(),
            r.as_slice(),
            lo.min(1.0),
            &mut a.buffers(),
        );
        a.restore()?;
        if let Some(prev) = prev {
            // + ν‖LB(ũ − prev)‖²: Hessian 2ν B'QgB, linear term −2ν B'QgB·prev.
            let m = d.m();
            let lb = &self.qg_root * DMatrix::from_row_slice(d.n(), m, d.b.data());
            let w = lb.transpose() * &lb * (2.0 * self.rate);
            let g = &w * prev;
            for i in 0..m {
                for j in 0..m {
                    a.hess[i * m + j] += w[(i, j)];
                }
                a.lin[i] -= g[i];
            }
        }
        Ok(self.exact(a.solve(), "governor QP")?.x)
    }

    /// (11) with its selection, as lexicographic least-squares stages over
    /// the feasible set of (11) in `z = (x̃, ũ, α)`:
    ///
    /// 1. `‖L(A x̃ + B ũ) − L r‖²` (+ `μ‖L(x̃ − x̃_pred)‖²` when smoothed),
    ///    `L'L = Qg`: the governor's objective (11a);
    /// 2. `‖L(x̃ − x̃_pred)‖²`: the `x̃` nearest the previous prediction
    ///    (not needed when `μ > 0`, stage 1 already weighs it);
    /// 3. only when `Qg` is singular, `‖Fv(x̃ − x̃_pred)‖²`, a norm that no
    ///    change of coordinates alters (DESIGN.md §3 asks for one in which
    ///    the constraint set is the unit ball; `X` is not part of the
    ///    controller data, `Ωv ⊂ X` is).
    ///
    /// A least-squares objective has a unique optimal image `M z*`, so each
    /// stage ends by fixing it (`M z = M z*`, two rows per new direction,
    /// relaxed by the residual and `EXACT_ROOM`) and the next stage
    /// minimizes over that optimal face. After the last stage `x̃` and `ũ`
    /// are unique (`B'QgB ≻ 0`), and nothing depends on units: every
    /// objective is written in `Qg` or `Fv`, and the rank decisions are made
    /// in dimensionless variables.
    pub fn governor_extended(
        &self,
        x: &DVector<f64>,
        xt_pred: &DVector<f64>,
        r: &DVector<f64>,
    ) -> Result<(DVector<f64>, DVector<f64>), StepError> {
        self.governor_extended_after(x, xt_pred, r, None)
    }

    /// (11) and its stages, the rate term `ν‖LB(ũ − prev)‖²` joining stage
    /// 1 when `prev` is given.
    fn governor_extended_after(
        &self,
        x: &DVector<f64>,
        xt_pred: &DVector<f64>,
        r: &DVector<f64>,
        prev: Option<&DVector<f64>>,
    ) -> Result<(DVector<f64>, DVector<f64>), StepError> {
        let d = &self.data;
        let (n, m) = (d.n(), d.m());
        let v = n + m + 1;
        let mut a = Assembled::new(problem::governor_extended_dims(d));
        problem::governor_extended(d, x.as_slice(), r.as_slice(), &mut a.buffers());
        // Every stage is solved in the dimensionless variables ẑ = z / scale
        // (x̃_j in units of 1/‖Fv e_j‖, ũ_j of 1/‖(Fu/gu) e_j‖, as the
        // runtime does): the rows' columns, the stage objectives and the
        // answers are scaled, so that clarabel, the active-set polish and
        // its rank decisions see the same numbers in any units (in raw
        // variables, states in thousandths beside inputs in thousands
        // made the polish's KKT matrix 1e12 worse conditioned, and the
        // triple integrator's extended steps differed by 5e-7 between units).
        let scale = self.var_scale();
        for row in a.g.chunks_exact_mut(v) {
            row.iter_mut().zip(scale.iter()).for_each(|(g, s)| *g *= s);
        }
        a.restore()?;
        let l = &self.qg_root;
        let ab = DMatrix::from_fn(n, v, |i, j| {
            if j < n {
                d.a.get(i, j)
            } else if j < n + m {
                d.b.get(i, j - n)
            } else {
                0.0
            }
        });
        let pick = DMatrix::from_fn(n, v, |i, j| if i == j { 1.0 } else { 0.0 });
        let mut track = (l * &ab, l * r);
        if let Some(prev) = prev {
            let pick_u = DMatrix::from_fn(m, v, |i, j| if j == n + i { 1.0 } else { 0.0 });
            let lb = l * DMatrix::from_row_slice(n, m, d.b.data());
            let s = self.rate.sqrt();
            track = (
                stack(&track.0, &(&lb * &pick_u * s)),
                stack_v(&track.1, &(&lb * prev * s)),
            );
        }
        let near = (l * &pick, l * xt_pred);
        let mu = self.smoothing;
        let mut stages: Vec<(DMatrix<f64>, DVector<f64>)> = Vec::new();
        if mu > 0.0 {
            let s = mu.sqrt();
            stages.push((
                stack(&track.0, &(&near.0 * s)),
                stack_v(&track.1, &(&near.1 * s)),
            ));
        } else {
            stages.push(track);
            stages.push(near);
        }
        if l.nrows() < n {
            let fv = DMatrix::from_row_slice(d.outer.facets(), n, d.outer.f().data());
            stages.push((&fv * &pick, &fv * xt_pred));
        }
        let unit = DVector::from_element(v, 1.0);
        let mut fixed: Vec<DVector<f64>> = Vec::new(); // orthonormal, in ẑ
        let mut z: Option<DVector<f64>> = None;
        for (k, (mk, tk)) in stages.iter().enumerate() {
            let what = match k {
                0 => "extended governor QP",
                _ => "extended governor tie-break",
            };
            let mk = &(mk * DMatrix::from_diagonal(&scale));
            let hess = mk.transpose() * mk * 2.0;
            let lin = -(mk.transpose() * tk) * 2.0;
            let solved = a.solve_with(Some(&hess), &lin);
            let s = if k == 0 {
                self.exact(solved, what)?
            } else if solved.status == RefStatus::Optimal && solved.polished {
                solved
            } else {
                // The earlier stages' point is feasible and optimal for
                // them; it is not the selection.
                self.fallback(what)?;
                break;
            };
            if k + 1 < stages.len() {
                self.fix_image(&mut a, mk, &s.x, &unit, &mut fixed)?;
            }
            z = Some(s.x);
        }
        let z = z
            .expect("stage 1 either solved or returned")
            .component_mul(&scale);
        Ok((z.rows(0, n).into_owned(), z.rows(n, m).into_owned()))
    }

    /// Dimensionless variables for rank decisions: `x̃_j` in units of
    /// `1/‖Fv e_j‖`, `ũ_j` of `1/‖(Fu/gu) e_j‖`, `α` as it is. A diagonal
    /// change of coordinates scales both the same way.
    fn var_scale(&self) -> DVector<f64> {
        let d = &self.data;
        let (n, m) = (d.n(), d.m());
        let col = |mat: &ibt_runtime::Matrix, j: usize, row_scale: &dyn Fn(usize) -> f64| {
            (0..mat.rows())
                .map(|i| (mat.get(i, j) / row_scale(i)).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        DVector::from_fn(n + m + 1, |j, _| {
            let norm = if j < n {
                col(d.outer.f(), j, &|_| 1.0)
            } else if j < n + m {
                col(&d.fu, j - n, &|i| d.gu[i])
            } else {
                1.0
            };
            1.0 / norm.max(f64::MIN_POSITIVE)
        })
    }

    /// Ends a stage: the directions of `mk`'s row space not yet fixed (an
    /// orthonormal basis in the scaled variables, extended from `fixed`)
    /// are fixed at their values at the stage's optimizer `z`.
    fn fix_image(
        &self,
        a: &mut Assembled,
        mk: &DMatrix<f64>,
        z: &DVector<f64>,
        scale: &DVector<f64>,
        fixed: &mut Vec<DVector<f64>>,
    ) -> Result<(), StepError> {
        // Rows of mk in scaled variables ẑ = z / scale: m̂ = mk · diag(scale).
        let mut rows: Vec<DVector<f64>> = (0..mk.nrows())
            .map(|i| mk.row(i).transpose().component_mul(scale))
            .collect();
        let top = rows.iter().map(|r| r.norm()).fold(0.0, f64::max);
        for r in rows.iter_mut() {
            for _ in 0..2 {
                for e in fixed.iter() {
                    *r -= e * e.dot(r);
                }
            }
        }
        let new: Vec<DVector<f64>> = {
            let cand = DMatrix::from_fn(rows.len(), scale.len(), |i, j| rows[i][j]);
            let svd = cand.svd(false, true);
            let vt = svd.v_t.expect("requested");
            (0..svd.singular_values.len())
                .filter(|&i| svd.singular_values[i] > STAGE_RANK_TOL * top)
                .map(|i| vt.row(i).transpose())
                .collect()
        };
        // The rows so far are relaxed only by z's own residual (none, for
        // a verified optimizer); the new slab gets FIX_ROOM on each side.
        // Relaxing every row again at every stage would widen the earlier
        // slabs stage after stage, and the answer would then depend on
        // which solver's residual happened to widen them.
        let residual = (a.g_matrix() * z - a.h_vector()).max();
        if residual > RESTORE_TOL {
            return Err(StepError::GovernorInfeasible);
        }
        if residual > 0.0 {
            a.h.iter_mut().for_each(|h| *h += residual);
        }
        let zhat = z.component_div(scale);
        for e in &new {
            let row: Vec<f64> = e.component_div(scale).iter().copied().collect();
            let neg: Vec<f64> = row.iter().map(|x| -x).collect();
            let value = e.dot(&zhat);
            a.push_row(&row, value + FIX_ROOM * (1.0 + value.abs()));
            a.push_row(&neg, -value + FIX_ROOM * (1.0 + value.abs()));
        }
        fixed.extend(new);
        a.thin = true;
        a.start = Some(z.clone());
        Ok(())
    }

    /// (10) and its second stage: `(c*, ρ)`.
    pub fn ibc(&self, theta: &DVector<f64>) -> Result<(f64, DVector<f64>), StepError> {
        let n = self.data.n();
        let mut a = Assembled::new(problem::ibc_dims(&self.data));
        problem::ibc_lp(&self.data, theta.as_slice(), &mut a.buffers());
        let first = a.solve_lp_exact("IBC LP")?;
        let c_star = first[n].clamp(0.0, 1.0);
        // The optimal face is a point at both ends: c* = 1 leaves
        // θ − ρ ∈ 0·Ωo, so ρ = θ; c* = 0 leaves ρ ∈ 0·Ωv. A second stage on
        // the relaxed rows there could only wander along a sliver (seen:
        // ρ 3.6e-4 from θ at c* = 1 − 1e-16, and the state then left Ωv by
        // 3e-9).
        if c_star >= 1.0 - C_END_TOL {
            return Ok((1.0, theta.clone()));
        }
        if c_star <= C_END_TOL {
            return Ok((0.0, DVector::zeros(n)));
        }
        let weight = self.outer_f.transpose() * &self.outer_f;
        let rho = match self.second_stage(a, &first, &weight, "IBC second stage") {
            Ok(rho) => rho,
            Err(_) => {
                self.fallback("IBC second stage (least-norm ρ)")?;
                first.rows(0, n).into_owned()
            }
        };
        Ok((c_star, rho))
    }

    /// (17) at `y` and its second stage: `w`.
    pub fn vertex_input(&self, y: &DVector<f64>) -> Result<DVector<f64>, StepError> {
        let m = self.data.m();
        let mut a = Assembled::new(problem::vertex_dims(&self.data));
        problem::vertex_lp(&self.data, y.as_slice(), &mut a.buffers());
        let first = a.solve_lp_exact("vertex LP")?;
        let weight = self.input_f.transpose() * &self.input_f;
        match self.second_stage(a, &first, &weight, "vertex second stage") {
            Ok(w) => Ok(w),
            Err(_) => {
                self.fallback("vertex second stage (least-norm w)")?;
                Ok(first.rows(0, m).into_owned())
            }
        }
    }

    /// The lexicographic second stage of an LP whose last variable `t` is
    /// the objective: minimize `½ z'Wz` (`W = weight`, see `outer_f`) over the other variables on the
    /// optimal face `t ≤ t* + LEX_TOL`, from the LP optimizer `first`. The
    /// face has no interior by construction, so the exact active-set method
    /// goes first, started at `first` (feasible once the rows are relaxed by
    /// its own residual). Where every solver fails on it, the callers keep
    /// the exact LP optimizer (feasible and optimal, if not the least-norm
    /// one) only when fallbacks are allowed.
    fn second_stage(
        &self,
        mut a: Assembled,
        first: &DVector<f64>,
        weight: &DMatrix<f64>,
        what: &'static str,
    ) -> Result<DVector<f64>, StepError> {
        let k = first.len() - 1;
        let mut cap = vec![0.0; k + 1];
        cap[k] = 1.0;
        a.push_row(&cap, first[k] + LEX_TOL);
        let residual = (a.g_matrix() * first - a.h_vector()).max();
        if residual > RESTORE_TOL {
            return Err(StepError::GovernorInfeasible);
        }
        let mut hess = DMatrix::zeros(k + 1, k + 1);
        hess.view_mut((0, 0), (k, k)).copy_from(weight);
        // First on the face itself, relaxed only by `first`'s own residual
        // (it stays feasible): EXACT_ROOM on every row widens the face by
        // EXACT_ROOM/|coefficient| along a row nearly parallel to it — at
        // the start vertex of `paper.toml` a facet of Ωv with |Fv B| =
        // 2.6e-3 turned w = −5 into −4.999999999884, and the closed loop,
        // which nothing contracts on the constraint, carried that 1.2e-10
        // to 2.1e-5 in x against the explicit law's exact −5. Only if no
        // solver finishes there, with EXACT_ROOM as before.
        let h0 = a.h.clone();
        for room in [0.0, EXACT_ROOM] {
            a.h.copy_from_slice(&h0);
            a.h.iter_mut().for_each(|h| *h += residual.max(0.0) + room);
            a.thin = true;
            a.start = Some(first.clone());
            let s = a.solve_with(Some(&hess), &DVector::zeros(k + 1));
            if s.status == RefStatus::Optimal && s.polished {
                return Ok(s.x.rows(0, k).into_owned());
            }
            if room > 0.0 {
                ok(s, what)?;
            }
        }
        Err(StepError::Fallback(what))
    }

    /// `κ(θ) = c·w(ρ/c) − K(θ − ρ)` (eq. 9), evaluated as the convex
    /// combination it is: `c·w(θv) + (1 − c)·(−K θo)` with `θv = ρ/c` pulled
    /// back onto Ωv and `θo = (θ − ρ)/(1 − c)` onto Ωo. Both are no-ops in
    /// exact arithmetic. They matter at a vertex of Ωv, where the IBC LP's
    /// feasible set is a sliver: there a 1e-11 residual of `(ρ, c)` moves `c`
    /// by ~1e-9, `θo` leaves Ωo by a factor of 30 and `K(θ − ρ)` pushes `u`
    /// out of U (seen on the triple integrator). `w ∈ U` (17) and `−KΩo ⊂ U`
    /// (the inner set is admissible) then give `κ ∈ U` whatever the LP's
    /// round-off.
    pub fn kappa(
        &self,
        theta: &DVector<f64>,
        c: f64,
        rho: &DVector<f64>,
    ) -> Result<DVector<f64>, StepError> {
        let onto = |set: &ibt_runtime::NormalizedPolytope, v: DVector<f64>| {
            let g = set.gauge(v.as_slice()).max(1.0);
            v / g
        };
        let mut kappa = DVector::zeros(self.data.m());
        if c < 1.0 - ALPHA_ZERO {
            let theta_o = onto(&self.data.inner, (theta - rho) / (1.0 - c));
            kappa -= &self.k * theta_o * (1.0 - c);
        }
        if c > ALPHA_ZERO {
            let theta_v = onto(&self.data.outer, rho / c);
            kappa += self.vertex_input(&theta_v)? * c;
        }
        Ok(kappa)
    }
}

pub use ibt_runtime::locate::LOCATE_TOL;

/// `c`, `ρ` and `κ` at `θ` from an explicit law.
fn explicit_law(
    table: &ibt_runtime::Table,
    theta: &DVector<f64>,
) -> Result<(f64, DVector<f64>, DVector<f64>), StepError> {
    let (n, m) = (table.n(), table.m());
    let k = table
        .locate(theta.as_slice())
        .ok_or(StepError::NotInTable)?;
    let mut kappa = DVector::zeros(m);
    let mut scratch = vec![0.0; 2 * n];
    let c = table.eval(k, theta.as_slice(), kappa.as_mut_slice(), &mut scratch);
    let r = &table.regions[k];
    let mut rho = DVector::zeros(n);
    r.rho(theta.as_slice(), rho.as_mut_slice());
    Ok((c, rho, kappa))
}

fn stack(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let mut s = DMatrix::zeros(a.nrows() + b.nrows(), a.ncols());
    s.rows_mut(0, a.nrows()).copy_from(a);
    s.rows_mut(a.nrows(), b.nrows()).copy_from(b);
    s
}

fn stack_v(a: &DVector<f64>, b: &DVector<f64>) -> DVector<f64> {
    let mut s = DVector::zeros(a.len() + b.len());
    s.rows_mut(0, a.len()).copy_from(a);
    s.rows_mut(a.len(), b.len()).copy_from(b);
    s
}
