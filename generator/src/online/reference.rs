//! Clarabel, the independent reference solver: every LP and QP of ibt can
//! also be solved here, by an interior-point method that shares no code
//! with our simplex. Used by the tests and, later, by the fully online
//! controller.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

/// Clarabel's gap and feasibility tolerances. Tighter than its 1e-8
/// defaults so that cross-checks at 1e-8 relative are meaningful.
pub const REFERENCE_TOL: f64 = 1e-10;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RefStatus {
    Optimal,
    Infeasible,
    Unbounded,
    /// Anything else clarabel reports (iteration cap, numerical error).
    Failed,
}

#[derive(Debug, Clone)]
pub struct RefSolution {
    pub status: RefStatus,
    pub x: DVector<f64>,
    pub objective: f64,
    /// The point was polished to a verified KKT point (~1e-14 accuracy).
    pub polished: bool,
}

/// `min ½x'Px + q'x s.t. a x ≤ b, e x = f` (`p` symmetric PSD, or `None`
/// for an LP).
pub fn solve_qp(
    p: Option<&DMatrix<f64>>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: &DMatrix<f64>,
    f: &DVector<f64>,
) -> RefSolution {
    // In variables x = D x̂ whose columns of the rows have unit size (D by
    // powers of two, so the scaled data are exact): clarabel's tolerances
    // and the polish's tests of stationarity and of flat directions are
    // then about the problem, not the units of its variables. On an LP with
    // one input in N·m beside one in rad, whose column is 1e-5 of the
    // other's, the polish took a point 8e-6 short of the optimum for a
    // verified KKT point: the objective's fall along the weak column was
    // below its flat-direction bar.
    let d = DVector::from_fn(q.len(), |j, _| {
        let size = a.column(j).amax().max(e.column(j).amax());
        let size = if size > 0.0 {
            size
        } else {
            p.map_or(0.0, |p| p[(j, j)].abs().sqrt())
        };
        crate::lp::pow2(1.0 / size)
    });
    let dm = DMatrix::from_diagonal(&d);
    let ps = p.map(|p| &dm * p * &dm);
    let mut s = solve_qp_scaled(
        ps.as_ref(),
        &q.component_mul(&d),
        &(a * &dm),
        b,
        &(e * &dm),
        f,
    );
    s.x = s.x.component_mul(&d);
    s
}

/// [`solve_qp`] on data already in scaled variables.
fn solve_qp_scaled(
    p: Option<&DMatrix<f64>>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: &DMatrix<f64>,
    f: &DVector<f64>,
) -> RefSolution {
    let mut s = solve_qp_tol(p, q, a, b, e, f, REFERENCE_TOL);
    if s.status == RefStatus::Failed {
        // Degenerate problems (no strict interior) can stall at the tight
        // tolerance; clarabel's defaults still certify them.
        s = solve_qp_tol(p, q, a, b, e, f, FALLBACK_TOL);
    }
    if s.status == RefStatus::Optimal {
        if let Some(x) = polish(p, q, a, b, e, f, &s.x) {
            s.objective = objective(p, q, &x);
            s.x = x;
            s.polished = true;
        }
    }
    s
}

/// Rows with slack below one of these at clarabel's point are taken as
/// active (tried in turn).
pub const ACTIVE_SLACKS: [f64; 4] = [1e-8, 1e-6, 1e-10, 1e-5];
/// A polished point is kept when every row holds to this and every
/// multiplier is above `−POLISH_TOL`.
pub const POLISH_TOL: f64 = 1e-13;

fn objective(p: Option<&DMatrix<f64>>, q: &DVector<f64>, x: &DVector<f64>) -> f64 {
    q.dot(x) + p.map_or(0.0, |p| 0.5 * x.dot(&(p * x)))
}

/// Active-set polishing: with the active rows of clarabel's point as
/// equalities, the KKT system `[P Gₐ'; Gₐ 0] [x; λ] = [−q; hₐ]` is solved
/// exactly (SVD least squares: P may be singular, the active rows
/// dependent). The result replaces clarabel's point only if it is primal
/// feasible and dual feasible (`λ ≥ 0` on inequalities), i.e. a KKT point,
/// hence optimal. This turns clarabel's ~1e-9 accuracy into ~1e-14.
fn polish(
    p: Option<&DMatrix<f64>>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: &DMatrix<f64>,
    f: &DVector<f64>,
    x0: &DVector<f64>,
) -> Option<DVector<f64>> {
    // The active set is guessed from the slacks; a few thresholds around
    // clarabel's accuracy are tried, the first verified KKT point wins.
    ACTIVE_SLACKS
        .iter()
        .find_map(|&t| polish_with(p, q, a, b, e, f, x0, t))
}

#[allow(clippy::too_many_arguments)]
fn polish_with(
    p: Option<&DMatrix<f64>>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: &DMatrix<f64>,
    f: &DVector<f64>,
    x0: &DVector<f64>,
    threshold: f64,
) -> Option<DVector<f64>> {
    let n = q.len();
    let slack = b - a * x0;
    let active: Vec<usize> = (0..a.nrows())
        .filter(|&i| slack[i] <= threshold * (1.0 + b[i].abs()))
        .collect();
    let k = active.len() + e.nrows();
    let mut rows = DMatrix::zeros(k, n);
    let mut r = DVector::zeros(k);
    for (j, &i) in active.iter().enumerate() {
        rows.row_mut(j).copy_from(&a.row(i));
        r[j] = b[i];
    }
    rows.rows_mut(active.len(), e.nrows()).copy_from(e);
    r.rows_mut(active.len(), e.nrows()).copy_from(f);
    let zero = DMatrix::zeros(n, n);
    let sol = crate::lp::qp::kkt_solve(p.unwrap_or(&zero), q, &rows, &r)?;
    let x = sol.rows(0, n).into_owned();
    let tol = POLISH_TOL * (1.0 + b.amax().max(f.amax()));
    let feasible = (b - a * &x).min() >= -tol && (e.nrows() == 0 || (e * &x - f).amax() <= tol);
    // Stationarity of the KKT solve gives P x + q + Gₐ'λ = 0 with λ = sol[n..]
    // for the active inequalities.
    let dual_ok =
        (0..active.len()).all(|r| sol[n + r] >= -POLISH_TOL * (1.0 + sol.rows(n, k).amax()));
    (feasible && dual_ok).then_some(x)
}

/// Clarabel's default gap and feasibility tolerance, the fallback.
pub const FALLBACK_TOL: f64 = 1e-8;

fn solve_qp_tol(
    p: Option<&DMatrix<f64>>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: &DMatrix<f64>,
    f: &DVector<f64>,
    tol: f64,
) -> RefSolution {
    let n = q.len();
    let p_csc = match p {
        Some(p) => dense_to_csc(&p.upper_triangle()),
        None => CscMatrix::zeros((n, n)),
    };
    // Clarabel's rows: equalities (zero cone) first, then inequalities.
    let mut stacked = DMatrix::zeros(e.nrows() + a.nrows(), n);
    stacked.rows_mut(0, e.nrows()).copy_from(e);
    stacked.rows_mut(e.nrows(), a.nrows()).copy_from(a);
    let rhs: Vec<f64> = f.iter().chain(b.iter()).copied().collect();
    let mut cones = Vec::new();
    if e.nrows() > 0 {
        cones.push(SupportedConeT::ZeroConeT(e.nrows()));
    }
    if a.nrows() > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(a.nrows()));
    }
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(tol)
        .tol_gap_rel(tol)
        .tol_feas(tol)
        .max_iter(100)
        .build()
        .expect("valid settings");
    let failed = RefSolution {
        status: RefStatus::Failed,
        x: DVector::from_element(n, f64::NAN),
        objective: f64::NAN,
        polished: false,
    };
    let Ok(mut solver) = DefaultSolver::new(
        &p_csc,
        q.as_slice(),
        &dense_to_csc(&stacked),
        &rhs,
        &cones,
        settings,
    ) else {
        return failed;
    };
    solver.solve();
    let sol = &solver.solution;
    let status = match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => RefStatus::Optimal,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            RefStatus::Infeasible
        }
        SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => RefStatus::Unbounded,
        _ => RefStatus::Failed,
    };
    RefSolution {
        status,
        x: DVector::from_column_slice(&sol.x),
        objective: sol.obj_val,
        polished: false,
    }
}

/// `min c'x s.t. a x ≤ b, e x = f`.
pub fn solve_lp(
    c: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: &DMatrix<f64>,
    f: &DVector<f64>,
) -> RefSolution {
    solve_qp(None, c, a, b, e, f)
}

fn dense_to_csc(m: &DMatrix<f64>) -> CscMatrix<f64> {
    let mut colptr = vec![0];
    let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            if m[(i, j)] != 0.0 {
                rowval.push(i);
                nzval.push(m[(i, j)]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m.nrows(), m.ncols(), colptr, rowval, nzval)
}
