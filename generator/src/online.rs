//! The fully online IBT controller (DESIGN.md §2–3): every problem solved at
//! every step, on the matrices assembled by `ibt_runtime::problem`. This is
//! the reference the explicit table must agree with. The QPs go to clarabel
//! where their feasible set has an interior and to our exact active-set
//! method where it has none; the LP stages go to our exact simplex (see
//! `Assembled::solve_with` and `Assembled::solve_lp_exact` for why).
//!
//! Selections (DESIGN.md §3), the same everywhere:
//! - IBC LP (10): `c*` first, then `ρ` minimizing `½‖ρ‖²` over the optimal
//!   face; vertex LP (17): `λ*` first, then `w` minimizing `½‖w‖²`.
//! - Standard governor (7): the strictly convex QP in `ũ` at
//!   `α_lo = γ_Ωv(x − x̃)`, then `α` from `[α_lo, α_hi]` by the policy.
//! - Extended governor (11): `x̃+ = A x̃ + B ũ` is unique, the split is
//!   not; the objective gets `μ(‖x̃ − x̃_pred‖² + ‖ũ‖²)` (`μ = 1e-6`,
//!   nearest the previous prediction), then `α` by the policy.

use crate::reference::{solve_qp, RefSolution, RefStatus};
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
/// `α` below this counts as zero: the error is then zero and the
/// regulation term vanishes (θ = ε/α is undefined).
pub const ALPHA_ZERO: f64 = 1e-12;
/// Room added to every relaxation (restoration, second stage), so that a
/// feasible set reduced to a point
/// is not declared empty by round-off (our simplex, solving through the
/// dual, reports even a 1e-16 infeasibility). A few solves a step for 200
/// steps stay below the 1e-9 constraint bar even where nothing contracts;
/// 1e-13 proved too little room on the triple integrator, 1e-12 too much
/// drift on the double integrator.
pub const EXACT_ROOM: f64 = 3e-13;
/// A feasible set whose largest uniform slack is below this has no interior
/// an interior-point method can use.
pub const THIN_SET: f64 = 1e-9;
/// The largest relaxation restoration may apply before the governor is
/// declared infeasible: round-off of a few steps (1e-10 each), far below any
/// real infeasibility (a state outside Ωv by a visible amount).
pub const RESTORE_TOL: f64 = 1e-8;
/// Largest constraint residual, relative to `1 + ‖h‖∞`, of a clarabel point
/// that could not be polished and is still used: its accuracy at its own
/// tolerance (REFERENCE_TOL), no more.
pub const UNPOLISHED_TOL: f64 = 1e-10;
/// Weight of the split tie-break in the extended governor: small enough
/// that the tracking cost moves by O(1e-6), large enough to keep the QP
/// well conditioned for clarabel.
pub const SPLIT_WEIGHT: f64 = 1e-6;

/// Which point of the optimal interval `[α_lo, α_hi]` the governor takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlphaPolicy {
    /// `α_lo = γ_Ωv(x − x̃)`: the governor gets the most authority.
    Smallest,
    /// `α_hi`: the regulation gets the most authority.
    Largest,
    /// The point nearest `γ_Ωo(ε)`: the error sits in `αΩo` (pure LQR on
    /// the error) whenever the governor can afford it.
    NearestInner,
}

impl AlphaPolicy {
    pub const ALL: [AlphaPolicy; 3] = [
        AlphaPolicy::Smallest,
        AlphaPolicy::Largest,
        AlphaPolicy::NearestInner,
    ];
    pub fn name(self) -> &'static str {
        match self {
            AlphaPolicy::Smallest => "smallest",
            AlphaPolicy::Largest => "largest",
            AlphaPolicy::NearestInner => "nearest-inner",
        }
    }
    pub fn parse(s: &str) -> Option<AlphaPolicy> {
        AlphaPolicy::ALL.into_iter().find(|p| p.name() == s)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// IBT (7): `x̃+ = A x̃ + B ũ`.
    Standard,
    /// Extended IBT (11): `x̃` re-optimized at every step.
    Extended,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Standard => "standard",
            Mode::Extended => "extended",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum StepError {
    NonFinite(&'static str),
    /// `x − x̃ ∉ Ωv` or `x̃ ∉ Ωv`: (7c)/(7d) cannot hold for any `α ≤ 1`.
    OutsideOuter {
        gauge: f64,
    },
    GovernorInfeasible,
    Solver(&'static str, RefStatus),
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
        let exact = || {
            let p = hess.unwrap_or(&zero);
            let (status, x) = match &self.start {
                Some(z) => crate::qp::solve_from(p, lin, &g, &h, z.clone()),
                None => crate::qp::solve(p, lin, &g, &h),
            };
            (status == crate::qp::QpStatus::Optimal).then(|| {
                let objective = lin.dot(&x) + hess.map_or(0.0, |p| 0.5 * x.dot(&(p * &x)));
                RefSolution {
                    status: RefStatus::Optimal,
                    x,
                    objective,
                    polished: true,
                }
            })
        };
        if self.thin {
            if let Some(s) = exact() {
                return s;
            }
        }
        let mut s = solve_qp(hess, lin, &g, &h, &DMatrix::zeros(0, v), &DVector::zeros(0));
        if s.status == RefStatus::Optimal && s.polished {
            return s;
        }
        // The exact method, unless it already failed above (it is
        // deterministic: a second try would fail the same way).
        if !self.thin {
            if let Some(e) = exact() {
                return e;
            }
        }
        // Clarabel's unpolished point, the last resort, only when it is
        // feasible to UNPOLISHED_TOL: on a degenerate vertex it can be off
        // by 1e-6 (seen on the triple integrator), which would break the
        // decomposition θ = c·θv + (1 − c)·θo downstream.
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

fn ok(s: RefSolution, what: &'static str) -> Result<RefSolution, StepError> {
    match s.status {
        RefStatus::Optimal => Ok(s),
        RefStatus::Infeasible if what.ends_with("governor QP") => {
            Err(StepError::GovernorInfeasible)
        }
        st => Err(StepError::Solver(what, st)),
    }
}

/// The online controller: system data plus the two choices.
pub struct OnlineController {
    pub data: ControllerData,
    pub mode: Mode,
    pub policy: AlphaPolicy,
    k: DMatrix<f64>,
}

impl OnlineController {
    pub fn new(data: ControllerData, mode: Mode, policy: AlphaPolicy) -> OnlineController {
        let k = DMatrix::from_row_slice(data.k.rows(), data.k.cols(), data.k.data());
        OnlineController {
            data,
            mode,
            policy,
            k,
        }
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
        for (v, what) in [(x, "state"), (xt, "virtual state"), (r, "reference")] {
            if !v.iter().all(|a| a.is_finite()) {
                return Err(StepError::NonFinite(what));
            }
        }
        let (xt, ut) = match self.mode {
            Mode::Standard => (xt.clone(), self.governor_standard(x, xt, r)?),
            Mode::Extended => self.governor_extended(x, xt, r)?,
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
            let (c, rho) = self.ibc(&theta)?;
            let kappa = self.kappa(&theta, c, &rho)?;
            (theta, c, rho, kappa)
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
        })
    }

    fn select_alpha(&self, (lo, hi): (f64, f64), eps: &DVector<f64>) -> f64 {
        let hi = hi.max(lo);
        match self.policy {
            AlphaPolicy::Smallest => lo,
            AlphaPolicy::Largest => hi,
            AlphaPolicy::NearestInner => self.data.inner.gauge(eps.as_slice()).clamp(lo, hi),
        }
    }

    /// (7) as the QP in `ũ` at `α_lo` (DESIGN.md §3).
    pub fn governor_standard(
        &self,
        x: &DVector<f64>,
        xt: &DVector<f64>,
        r: &DVector<f64>,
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
            xt.as_slice(),
            r.as_slice(),
            lo.min(1.0),
            &mut a.buffers(),
        );
        a.restore()?;
        Ok(ok(a.solve(), "governor QP")?.x)
    }

    /// (11) with the tie-break for the split of `x̃+` into `(x̃, ũ)` folded
    /// in: `‖r − A x̃ − B ũ‖²_Qg + μ(‖x̃ − x̃_pred‖² + ‖ũ‖²)`, `μ =
    /// SPLIT_WEIGHT`. Strictly convex, so the optimizer is unique and
    /// piecewise affine in the data; it is within O(μ) of the set of
    /// optimizers of (11), at the one nearest the previous prediction.
    fn governor_extended(
        &self,
        x: &DVector<f64>,
        xt_pred: &DVector<f64>,
        r: &DVector<f64>,
    ) -> Result<(DVector<f64>, DVector<f64>), StepError> {
        let d = &self.data;
        let (n, m) = (d.n(), d.m());
        let mut a = Assembled::new(problem::governor_extended_dims(d));
        problem::governor_extended(d, x.as_slice(), r.as_slice(), &mut a.buffers());
        a.restore()?;
        let v = a.dims.vars;
        for i in 0..n + m {
            a.hess[i * v + i] += 2.0 * SPLIT_WEIGHT;
        }
        for i in 0..n {
            a.lin[i] -= 2.0 * SPLIT_WEIGHT * xt_pred[i];
        }
        let s = ok(a.solve(), "extended governor QP")?;
        Ok((s.x.rows(0, n).into_owned(), s.x.rows(n, m).into_owned()))
    }

    /// (10) and its second stage: `(c*, ρ)`.
    pub fn ibc(&self, theta: &DVector<f64>) -> Result<(f64, DVector<f64>), StepError> {
        let n = self.data.n();
        let mut a = Assembled::new(problem::ibc_dims(&self.data));
        problem::ibc_lp(&self.data, theta.as_slice(), &mut a.buffers());
        let first = a.solve_lp_exact("IBC LP")?;
        let c_star = first[n].clamp(0.0, 1.0);
        let rho = self
            .second_stage(a, &first, "IBC second stage")
            .unwrap_or_else(|_| first.rows(0, n).into_owned());
        Ok((c_star, rho))
    }

    /// (17) at `y` and its second stage: `w`.
    pub fn vertex_input(&self, y: &DVector<f64>) -> Result<DVector<f64>, StepError> {
        let m = self.data.m();
        let mut a = Assembled::new(problem::vertex_dims(&self.data));
        problem::vertex_lp(&self.data, y.as_slice(), &mut a.buffers());
        let first = a.solve_lp_exact("vertex LP")?;
        Ok(self
            .second_stage(a, &first, "vertex second stage")
            .unwrap_or_else(|_| first.rows(0, m).into_owned()))
    }

    /// The lexicographic second stage of an LP whose last variable `t` is
    /// the objective: minimize `½‖z‖²` over the other variables on the
    /// optimal face `t ≤ t* + LEX_TOL`, from the LP optimizer `first`. The
    /// face has no interior by construction, so the exact active-set method
    /// goes first, started at `first` (feasible once the rows are relaxed by
    /// its own residual). Where every solver fails on it (seen only on a
    /// 200-facet set, at a face reduced to a point), the callers keep the
    /// exact LP optimizer: feasible and optimal, if not the least-norm one.
    fn second_stage(
        &self,
        mut a: Assembled,
        first: &DVector<f64>,
        what: &'static str,
    ) -> Result<DVector<f64>, StepError> {
        let k = first.len() - 1;
        let mut cap = vec![0.0; k + 1];
        cap[k] = 1.0;
        a.push_row(&cap, first[k] + LEX_TOL);
        let residual = (a.g_matrix() * first - a.h_vector()).max();
        a.relax(residual)?;
        a.thin = true;
        a.start = Some(first.clone());
        let mut hess = DMatrix::identity(k + 1, k + 1);
        hess[(k, k)] = 0.0;
        let s = ok(a.solve_with(Some(&hess), &DVector::zeros(k + 1)), what)?;
        Ok(s.x.rows(0, k).into_owned())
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
