//! The control step of the deployed controller (DESIGN.md §4 "Runtime",
//! issue 10 item 4): the reference governor — standard (7), or extended
//! (11) and smoothed extended ([`crate::governor`]) — by the runtime's own
//! QP solver, the scaling factor `α` by its policy, point location in the
//! table and the stored affine law.
//!
//! Exactly as the online controller (`ibt::online`) does it (standard IBT;
//! extended IBT replaces 1–2 by the extended governor, which chooses `x̃`
//! too, its previous prediction serving as the tie-break's anchor):
//!
//! 0. with [`Prefilter::SteadyState`], the reference replaced by the
//!    admissible steady state nearest it ([`crate::steady_state`]);
//! 1. `α_lo = γ_Ωv(x − x̃)`; (7c)–(7d) need `α_lo + γ_Ωv(x̃) ≤ 1`;
//! 2. (7) is the strictly convex QP in `ũ` at `α = α_lo` (DESIGN.md §3),
//!    plus the rate term `ν‖B(ũ − ũ_prev)‖²_Qg` after the first step, every
//!    row relaxed by [`EXACT_ROOM`] (more, up to [`RESTORE_TOL`], only if
//!    round-off left the rows without a common point);
//! 3. `α` in `[α_lo, α_hi]` by the policy;
//! 4. `θ = (x − x̃)/α` (pulled onto `Ωv`), its region, `c` and `κ(θ)`;
//! 5. `u = ũ + α κ`, and `x̃ ← A x̃ + B ũ`.
//!
//! [`Controller::new`] allocates every buffer; [`Controller::step`]
//! allocates nothing and never panics: bad input, a state outside `Ωv`, an
//! infeasible governor, an exhausted iteration cap are errors.

// Index loops mirror the formulas (rows i, columns j).
#![allow(clippy::needless_range_loop)]

use crate::clipped::ClippedScalar;
use crate::governor::{solve_relaxed, ExtendedGovernor};
use crate::matrix::{copy_short, dot};
use crate::problem::{self, GovernorWeights, QpBuffers};
use crate::qp::{QpData, QpError, QpWorkspace};
use crate::steady_state::{SteadyStateError, SteadyStates};
use crate::table::Table;
use alloc::vec;
use alloc::vec::Vec;

/// `α` below this counts as zero: the error is then zero and the
/// regulation term vanishes (`θ = ε/α` is undefined). Shared with the
/// online controller.
pub const ALPHA_ZERO: f64 = 1e-12;
/// Room added to every relaxation (the governor's rows here; restoration
/// and second stages online), so that a feasible set reduced to a point is
/// not declared empty by round-off (the online simplex, solving through
/// the dual, reports even a 1e-16 infeasibility). A few solves a step for
/// 200 steps stay below the 1e-9 constraint bar even where nothing
/// contracts; 1e-13 proved too little room on the triple integrator, 1e-12
/// too much drift on the double integrator. Shared with the online
/// controller.
pub const EXACT_ROOM: f64 = 3e-13;
/// The largest relaxation before the governor is declared infeasible:
/// round-off of a few steps (1e-10 each), far below any real infeasibility
/// (a state outside `Ωv` by a visible amount). Shared with the online
/// controller.
pub const RESTORE_TOL: f64 = 1e-8;

/// `μ` of smoothed extended IBT when the settings give none: chosen from
/// the sweep in the README. Shared with the online controller.
pub const DEFAULT_SMOOTHING: f64 = 1.0;

/// Which governor.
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
    /// The point of `[lo, hi]` this policy takes; `inner` is `γ_Ωo(ε)`.
    pub fn select(self, lo: f64, hi: f64, inner: f64) -> f64 {
        let hi = hi.max(lo);
        match self {
            AlphaPolicy::Smallest => lo,
            AlphaPolicy::Largest => hi,
            AlphaPolicy::NearestInner => inner.clamp(lo, hi),
        }
    }
}

/// What the governor is given as its reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prefilter {
    /// The reference as it comes (the paper's governor).
    None,
    /// The admissible steady state nearest the reference in the `Qg` norm
    /// ([`crate::steady_state`]): for set-points, which the state then
    /// reaches and holds even when the set-point itself cannot be held.
    SteadyState,
}

impl Prefilter {
    pub const ALL: [Prefilter; 2] = [Prefilter::None, Prefilter::SteadyState];
    pub fn name(self) -> &'static str {
        match self {
            Prefilter::None => "none",
            Prefilter::SteadyState => "steady-state",
        }
    }
    pub fn parse(s: &str) -> Option<Prefilter> {
        Prefilter::ALL.into_iter().find(|p| p.name() == s)
    }
}

/// The controller's settings, with the online controller's defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Default [`AlphaPolicy::NearestInner`] (the README's comparison).
    pub policy: AlphaPolicy,
    /// The rate weight `ν ≥ 0` (default 2, the online default).
    pub rate: f64,
    /// Default [`Mode::Standard`].
    pub mode: Mode,
    /// `μ ≥ 0` of smoothed extended IBT (extended mode only; 0 is (11)
    /// with its tie-break; default [`DEFAULT_SMOOTHING`]).
    pub smoothing: f64,
    /// The reference pre-filter (default [`Prefilter::None`]).
    pub prefilter: Prefilter,
}

impl Default for Settings {
    fn default() -> Settings {
        Settings {
            policy: AlphaPolicy::NearestInner,
            rate: 2.0,
            mode: Mode::Standard,
            smoothing: DEFAULT_SMOOTHING,
            prefilter: Prefilter::None,
        }
    }
}

/// Why a step was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepError {
    /// An input of the wrong length; names it.
    Length(&'static str),
    /// A NaN or an infinity; names the input.
    NonFinite(&'static str),
    /// `x − x̃ ∉ Ωv` or `x̃ ∉ Ωv`: (7c)/(7d) cannot hold for any `α ≤ 1`.
    OutsideOuter { gauge: f64 },
    /// The governor QP has no solution (beyond round-off).
    GovernorInfeasible,
    /// The QP solver stopped (iteration cap, non-convex data).
    Solver(QpError),
    /// The extended governor's proximal iterations reached their cap
    /// ([`crate::governor::PROX_MAX_ITER`]) before they converged.
    ProxLimit,
    /// `θ` lies in no region of the table (a hole: never a guess).
    NotInTable,
    /// The steady-state pre-filter cannot be built (at construction only).
    SteadyStates(SteadyStateError),
    /// The steady-state pre-filter's QP stopped.
    Prefilter(QpError),
    /// The table is not certified: one of the generator's checks failed
    /// when it was written (or it records none; [`Table::failed_check`]).
    /// At construction only.
    NotCertified,
}

impl core::fmt::Display for StepError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            StepError::Length(what) => write!(f, "{what} has the wrong length"),
            StepError::NonFinite(what) => write!(f, "non-finite {what}"),
            StepError::OutsideOuter { gauge } => write!(
                f,
                "state outside the outer set: γ_Ωv(x − x̃) + γ_Ωv(x̃) = {gauge:.6} > 1"
            ),
            StepError::GovernorInfeasible => write!(f, "the reference governor is infeasible"),
            StepError::Solver(e) => write!(f, "governor: {e}"),
            StepError::ProxLimit => write!(
                f,
                "extended governor: the proximal iterations did not converge"
            ),
            StepError::NotInTable => {
                write!(f, "the normalized error lies in no region of the table")
            }
            StepError::SteadyStates(e) => write!(f, "steady-state pre-filter: {e}"),
            StepError::Prefilter(e) => write!(f, "steady-state pre-filter: {e}"),
            StepError::NotCertified => write!(
                f,
                "the table is not certified: a check of the generator failed when it was written"
            ),
        }
    }
}

/// What one step decided (borrowed from the controller until the next
/// step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step<'a> {
    /// The input to apply, `u = ũ + α κ`.
    pub u: &'a [f64],
    /// The virtual input `ũ`.
    pub ut: &'a [f64],
    /// The scaling factor.
    pub alpha: f64,
    /// The interpolation coefficient `c(θ)` (0 when `α = 0`).
    pub c: f64,
    /// The region of `θ` (`None` when `α = 0`: no regulation).
    pub region: Option<usize>,
    /// The virtual state this step used, `x̃_k`.
    pub xt: &'a [f64],
    /// The new virtual state `x̃_(k+1) = A x̃ + B ũ`.
    pub xt_next: &'a [f64],
    /// The reference the governor aimed at: `xref_next`, or its
    /// steady-state projection ([`Prefilter::SteadyState`]).
    pub reference: &'a [f64],
}

/// The deployed IBT controller over a loaded table.
#[derive(Debug, Clone)]
pub struct Controller<'t> {
    table: &'t Table,
    settings: Settings,
    /// The extended governor's workspace (extended mode only).
    extended: Option<ExtendedGovernor>,
    /// The reference pre-filter ([`Prefilter::SteadyState`] only).
    steady: Option<SteadyStates>,
    /// The reference the governor aims at this step.
    reference: Vec<f64>,
    qp: QpWorkspace,
    /// The standard governor of a single-input system, clipped
    /// ([`ClippedScalar`]); `None`: more inputs (or rows not finite).
    clipped: Option<ClippedScalar>,
    /// The objective's fixed part, `2B'QgB` and `B'Qg`.
    weights: GovernorWeights,
    hess: Vec<f64>,
    lin: Vec<f64>,
    g: Vec<f64>,
    h: Vec<f64>,
    /// `2ν B'QgB`, the rate term's Hessian (m × m).
    rate_hess: Vec<f64>,
    xt: Vec<f64>,
    /// `γ_Ωv(x̃)` when known: the step computes it as its next virtual
    /// state's gauge (for `α_hi`), and standard IBT reads it at the next
    /// step for (7d) instead of computing it again. `None` after the
    /// virtual state was set from outside.
    xt_gauge: Option<f64>,
    /// This step's `A x̃ + B ũ`, kept apart until the step succeeds.
    xt_next: Vec<f64>,
    xt_used: Vec<f64>,
    ut: Vec<f64>,
    /// This step's ũ, kept apart until the step succeeds.
    ut_new: Vec<f64>,
    has_prev: bool,
    u: Vec<f64>,
    kappa: Vec<f64>,
    theta: Vec<f64>,
    scratch: Vec<f64>,
}

impl<'t> Controller<'t> {
    /// A controller on `table` whose virtual state starts at `xt0` (the
    /// origin, or the initial state: Lemma III.3). Allocates every buffer
    /// the steps need. A table that is not certified (a check of the
    /// generator failed when it was written) is refused: its law is not
    /// known to be the online controller's.
    pub fn new(
        table: &'t Table,
        settings: Settings,
        xt0: &[f64],
    ) -> Result<Controller<'t>, StepError> {
        if table.failed_check().is_some() {
            return Err(StepError::NotCertified);
        }
        let d = &table.data;
        let (n, m) = (d.n(), d.m());
        if xt0.len() != n {
            return Err(StepError::Length("initial virtual state"));
        }
        if !xt0.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFinite("initial virtual state"));
        }
        if !(settings.rate.is_finite() && settings.rate >= 0.0) {
            return Err(StepError::NonFinite("rate weight"));
        }
        if !(settings.smoothing.is_finite() && settings.smoothing >= 0.0) {
            return Err(StepError::NonFinite("smoothing weight"));
        }
        let dims = problem::governor_reduced_dims(d);
        let weights = GovernorWeights::new(d);
        // 2νB'QgB (the weights' 2B'QgB times ν).
        let rate_hess = weights.hess().iter().map(|h| settings.rate * h).collect();
        // The governor's rows do not move: written once.
        let mut g = vec![0.0; dims.rows * dims.vars];
        problem::governor_reduced_rows(d, &mut g);
        let steady = match settings.prefilter {
            Prefilter::None => None,
            Prefilter::SteadyState => Some(SteadyStates::new(d).map_err(StepError::SteadyStates)?),
        };
        Ok(Controller {
            table,
            settings,
            extended: (settings.mode == Mode::Extended).then(|| ExtendedGovernor::new(d)),
            steady,
            reference: vec![0.0; n],
            qp: QpWorkspace::new(dims.vars, dims.rows),
            clipped: ClippedScalar::governor(d, &g),
            weights,
            hess: vec![0.0; dims.vars * dims.vars],
            lin: vec![0.0; dims.vars],
            g,
            h: vec![0.0; dims.rows],
            rate_hess,
            xt: xt0.to_vec(),
            xt_gauge: None,
            xt_next: vec![0.0; n],
            xt_used: vec![0.0; n],
            ut: vec![0.0; m],
            ut_new: vec![0.0; m],
            has_prev: false,
            u: vec![0.0; m],
            kappa: vec![0.0; m],
            theta: vec![0.0; n],
            scratch: vec![0.0; 2 * n],
        })
    }

    /// Whether the last step's extended governor took its free optimum
    /// (no QP: [`ExtendedGovernor::took_free_path`]); `None` in standard
    /// mode.
    pub fn took_free_optimum(&self) -> Option<bool> {
        self.extended.as_ref().map(|e| e.took_free_path())
    }

    /// The current virtual state `x̃`.
    pub fn virtual_state(&self) -> &[f64] {
        &self.xt
    }

    /// Sets the virtual state to `xt` and the previous virtual input (the
    /// rate term's `ũ_prev`) to `prev` (`None`: as at the first step). For
    /// restarts, and for holding two controllers on one state. No
    /// allocation.
    pub fn set_virtual_state(&mut self, xt: &[f64], prev: Option<&[f64]>) -> Result<(), StepError> {
        let (n, m) = (self.xt.len(), self.ut.len());
        if xt.len() != n || prev.is_some_and(|p| p.len() != m) {
            return Err(StepError::Length("virtual state"));
        }
        if !xt.iter().chain(prev.unwrap_or(&[])).all(|v| v.is_finite()) {
            return Err(StepError::NonFinite("virtual state"));
        }
        copy_short(&mut self.xt, xt);
        self.xt_gauge = None;
        self.has_prev = prev.is_some();
        if let Some(p) = prev {
            copy_short(&mut self.ut, p);
        }
        Ok(())
    }

    /// One step at state `x` toward the reference `xref_next`
    /// (`xref_(k+1)`). On an error the controller's state is unchanged.
    pub fn step(&mut self, x: &[f64], xref_next: &[f64]) -> Result<Step<'_>, StepError> {
        let table = self.table;
        let d = &table.data;
        let (n, m) = (d.n(), d.m());
        check_inputs(n, x, xref_next)?;
        // 1–2. The governor: x̃ (standard: the current one) and ũ.
        let (lo, xt_gauge, next_gauge) = self.select_virtual(x, xref_next)?;
        // 3. α, with the next virtual state and its gauge (kept for the
        // next step).
        problem::predict(d, &self.xt_used, &self.ut_new, &mut self.xt_next);
        let next_gauge = next_gauge.unwrap_or_else(|| d.outer.gauge(&self.xt_next));
        let (alpha_lo, alpha_hi) =
            problem::alpha_interval_given(d, lo, xt_gauge, &self.ut_new, next_gauge);
        // θ still holds x − x̃.
        let inner = d.inner.gauge(&self.theta);
        let alpha = self.settings.policy.select(alpha_lo, alpha_hi, inner);
        // 4. The law at θ.
        let (c, region) = if alpha <= ALPHA_ZERO {
            self.kappa.fill(0.0);
            (0.0, None)
        } else {
            for i in 0..n {
                self.theta[i] /= alpha;
            }
            // Pulled onto Ωv, as online: round-off can leave θ a few ulps
            // outside (a division by 1 would change nothing).
            let g = d.outer.gauge(&self.theta);
            if g > 1.0 {
                for i in 0..n {
                    self.theta[i] /= g;
                }
            }
            let k = table.locate(&self.theta).ok_or(StepError::NotInTable)?;
            let c = table.eval(k, &self.theta, &mut self.kappa, &mut self.scratch);
            (c, Some(k))
        };
        // 5. u and the new virtual state.
        copy_short(&mut self.ut, &self.ut_new);
        for j in 0..m {
            self.u[j] = self.ut[j] + alpha * self.kappa[j];
        }
        core::mem::swap(&mut self.xt, &mut self.xt_next);
        self.xt_gauge = Some(next_gauge);
        self.has_prev = true;
        Ok(Step {
            u: &self.u,
            ut: &self.ut,
            alpha,
            c,
            region,
            xt: &self.xt_used,
            xt_next: &self.xt,
            reference: &self.reference,
        })
    }

    /// The reference governor alone at state `x` (steps 1–2 of
    /// [`Controller::step`]): the virtual input `ũ` it selects. The
    /// controller's state (virtual state, previous input) is unchanged: for
    /// timing the governor on its own (`ibt bench`).
    pub fn governor_input(&mut self, x: &[f64], xref_next: &[f64]) -> Result<&[f64], StepError> {
        check_inputs(self.table.data.n(), x, xref_next)?;
        self.select_virtual(x, xref_next)?;
        Ok(&self.ut_new)
    }

    /// Steps 1–2, the governor: `x̃` (standard: the current one) into
    /// `xt_used` and `ũ` into `ut_new`; returns `γ_Ωv(x − x̃)`, `γ_Ωv(x̃)`
    /// and, when the governor computed it already, `γ_Ωv(A x̃ + B ũ)`, with
    /// `x − x̃` left in `theta`. `x` and `xref_next` are checked by the
    /// caller.
    fn select_virtual(
        &mut self,
        x: &[f64],
        xref_next: &[f64],
    ) -> Result<(f64, f64, Option<f64>), StepError> {
        let table = self.table;
        let d = &table.data;
        let n = d.n();
        match self.steady.as_mut() {
            None => copy_short(&mut self.reference, xref_next),
            Some(s) => {
                let xs = s.project(xref_next).map_err(StepError::Prefilter)?;
                copy_short(&mut self.reference, xs);
            }
        }
        match self.extended.as_mut() {
            None => {
                // α_lo and (7c)–(7d).
                for i in 0..n {
                    self.theta[i] = x[i] - self.xt[i];
                }
                let lo = d.outer.gauge(&self.theta);
                let xt_gauge = self.xt_gauge.unwrap_or_else(|| d.outer.gauge(&self.xt));
                let total = lo + xt_gauge;
                if total.is_nan() || total > 1.0 + RESTORE_TOL {
                    return Err(StepError::OutsideOuter { gauge: total });
                }
                // The QP in ũ (its rate term reads the previous ũ, which
                // is replaced only once the step has succeeded).
                self.governor(lo.min(1.0))?;
                copy_short(&mut self.xt_used, &self.xt);
                Ok((lo, xt_gauge, None))
            }
            Some(ext) => {
                let prev = (self.has_prev && self.settings.rate > 0.0).then_some(&self.ut[..]);
                ext.solve(
                    d,
                    x,
                    &self.xt,
                    &self.reference,
                    prev,
                    self.settings.rate,
                    self.settings.smoothing,
                )?;
                copy_short(&mut self.ut_new, ext.virtual_input());
                copy_short(&mut self.xt_used, ext.virtual_state());
                for i in 0..n {
                    self.theta[i] = x[i] - self.xt_used[i];
                }
                // The free optimum's check computed the gauges at this
                // (x̃, ũ), from the same numbers.
                Ok(match ext.free_gauges() {
                    Some([lo, xt_gauge, next_gauge]) => (lo, xt_gauge, Some(next_gauge)),
                    None => (
                        d.outer.gauge(&self.theta),
                        d.outer.gauge(&self.xt_used),
                        None,
                    ),
                })
            }
        }
    }

    /// (7) at `α` toward `self.reference`, its `ũ` into `ut_new`: the
    /// reduced QP with the rate term, the rows relaxed as the online
    /// restoration relaxes them ([`solve_relaxed`]; with one input, the
    /// clipped scalar when the rows as written leave an interval).
    fn governor(&mut self, alpha: f64) -> Result<(), StepError> {
        let table = self.table;
        let d = &table.data;
        let m = d.m();
        let mut buffers = QpBuffers {
            hess: &mut self.hess,
            lin: &mut self.lin,
            g: &mut self.g,
            h: &mut self.h,
        };
        let (xt, r) = (&self.xt, &self.reference);
        problem::governor_reduced_objective(d, &self.weights, xt, r, &mut buffers);
        if self.has_prev && self.settings.rate > 0.0 {
            // + ν‖B(ũ − ũ_prev)‖²_Qg: Hessian 2νB'QgB, linear −2νB'QgB ũ_prev.
            for i in 0..m {
                for j in 0..m {
                    self.hess[i * m + j] += self.rate_hess[i * m + j];
                }
                self.lin[i] -= dot(&self.rate_hess[i * m..(i + 1) * m], &self.ut);
            }
        }
        // One input: the clip, with the rows' right-hand sides as affine
        // functions of (1 − α, x̃) (the `h` below, not written).
        if let Some(u) = self
            .clipped
            .as_mut()
            .and_then(|c| c.solve(self.hess[0], self.lin[0], 1.0 - alpha, &self.xt, EXACT_ROOM))
        {
            self.ut_new[0] = u;
            return Ok(());
        }
        problem::governor_reduced_rhs(d, &self.xt, alpha, &mut self.h);
        solve_relaxed(
            &mut self.qp,
            (
                QpData::Hessian {
                    hess: &self.hess,
                    g: &self.g,
                },
                &self.lin,
            ),
            &mut self.h,
            &mut 0.0,
            EXACT_ROOM,
            None,
        )?;
        copy_short(&mut self.ut_new, &self.qp.solution()[..m]);
        Ok(())
    }
}

/// A state and a reference of length `n`, finite.
fn check_inputs(n: usize, x: &[f64], xref_next: &[f64]) -> Result<(), StepError> {
    for (v, what) in [(x, "state"), (xref_next, "reference")] {
        if v.len() != n {
            return Err(StepError::Length(what));
        }
        if !v.iter().all(|a| a.is_finite()) {
            return Err(StepError::NonFinite(what));
        }
    }
    Ok(())
}
