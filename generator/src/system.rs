//! System files (TOML, DESIGN.md §4): parsing and validation.
//!
//! Every refusal names the key at fault, e.g. ``state.lower: the set does not
//! contain the origin in its interior``.

use crate::geometry::polytope::{Polytope, PolytopeError};
use crate::sets::design::{exact_half_extent, half_extent};
use ibt_runtime::control::Prefilter;
use nalgebra::{Complex, DMatrix};
use std::path::Path;
use thiserror::Error;
use toml::{Table, Value};

/// Cholesky pivots below this (relative to the largest diagonal entry) mean
/// "not positive definite": weights that close to singular make the DARE
/// and the governor's Hessian ill-conditioned.
pub const PD_TOL: f64 = 1e-12;

/// Default cap on the facets of an outer-set iterate: far above the shipped
/// systems (344 for the triple integrator at N = 10), low enough that a
/// runaway recursion stops in seconds with a message instead of filling the
/// memory.
pub const DEFAULT_MAX_FACETS: usize = 20_000;
/// `B` (in the units of [`half_extent`]) has full column rank when its
/// smallest singular value is above this, relative to its largest.
pub const B_RANK_TOL: f64 = 1e-12;
/// A governor weight whose eigenvalues, in units where `X` is about the
/// unit box, spread wider than this is warned about
/// ([`System::governor_weight_spread`]): it weighs some directions of the
/// state 1e8 times less than others, and the extended governor's stages
/// then curve that weakly in them — at 1e10 (the default `Qg = I` in units
/// where the states span 3e3 and 2e-2) its proximal iterations did not
/// converge. The shipped systems spread at most 53 (five_state).
pub const QG_SPREAD_WARN: f64 = 1e8;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum SystemError {
    #[error("cannot read {path}: {message}")]
    Io { path: String, message: String },
    #[error("not valid TOML: {0}")]
    Toml(String),
    #[error("{key}: {message}")]
    Key { key: String, message: String },
}

fn key_err(key: &str, message: impl Into<String>) -> SystemError {
    SystemError::Key {
        key: key.to_string(),
        message: message.into(),
    }
}

/// A validated system: dynamics, constraint sets, weights, design options.
#[derive(Debug, Clone)]
pub struct System {
    pub name: String,
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    /// `X = {x : Fx x ≤ gx}`.
    pub state: Polytope,
    /// `U = {u : Fu u ≤ gu}`.
    pub input: Polytope,
    pub q_lqr: DMatrix<f64>,
    pub r_lqr: DMatrix<f64>,
    /// `N` of `C_N(Ωo)`.
    pub steps: usize,
    /// The outer-set recursion stops with an error when a set has more
    /// facets than this (`[outer] max_facets`, or `--max-facets`).
    pub max_facets: usize,
    /// The governor weight `Qg` (identity when absent): positive
    /// semi-definite with `B'QgB ≻ 0`, so that `ũ` is unique.
    pub q_gov: DMatrix<f64>,
    /// `[governor] smoothing`: `μ` of smoothed extended IBT, when given.
    pub smoothing: Option<f64>,
    /// `[governor] rate`: `ν` of the governor's rate term, when given.
    pub rate: Option<f64>,
    /// `[governor] prefilter`: the reference pre-filter, when given.
    pub prefilter: Option<Prefilter>,
}

impl System {
    pub fn n(&self) -> usize {
        self.a.nrows()
    }
    pub fn m(&self) -> usize {
        self.b.ncols()
    }

    /// How far apart `Qg` weighs the state's directions in units where `X`
    /// is about the unit box: the spread `λmax/λmin` of the positive
    /// eigenvalues of `S Qg S`, `S` the half extents of `X` — the same in
    /// any units, `Qg` transformed with them. `None` when `X` is unbounded
    /// or `Qg` is zero.
    pub fn governor_weight_spread(&self) -> Option<f64> {
        // Unrounded (not half_extent's powers of two).
        let s = exact_half_extent(&self.state).ok()?;
        let n = self.n();
        let w = DMatrix::from_fn(n, n, |i, j| s[i] * self.q_gov[(i, j)] * s[j]);
        let eig = w.symmetric_eigenvalues();
        let top = eig.max();
        let low = eig
            .iter()
            .copied()
            .filter(|&e| e > PD_TOL * top)
            .fold(top, f64::min);
        (top > 0.0).then_some(top / low)
    }

    /// A warning when [`System::governor_weight_spread`] is above
    /// [`QG_SPREAD_WARN`]; `None` otherwise.
    pub fn governor_weight_warning(&self) -> Option<String> {
        let spread = self.governor_weight_spread()?;
        (spread > QG_SPREAD_WARN).then(|| {
            format!(
                "governor.q (the identity when the file gives none) weighs the state's \
                 directions {spread:.1e} apart relative to X: the extended governor may \
                 not converge (an error at run time); q = \"lqr\" does not depend on units"
            )
        })
    }

    pub fn from_file(path: &Path) -> Result<System, SystemError> {
        let text = std::fs::read_to_string(path).map_err(|e| SystemError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let default_name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        System::from_toml(&text, &default_name)
    }

    pub fn from_toml(text: &str, default_name: &str) -> Result<System, SystemError> {
        let root: Table = text
            .parse()
            .map_err(|e: toml::de::Error| SystemError::Toml(e.to_string()))?;
        let name = match root.get("name") {
            None => default_name.to_string(),
            Some(Value::String(s)) => s.clone(),
            Some(_) => return Err(key_err("name", "must be a string")),
        };
        let a = matrix(&root, "a", "a")?;
        let n = a.nrows();
        if n == 0 || a.ncols() != n {
            return Err(key_err(
                "a",
                format!(
                    "must be a square, non-empty matrix (got {}x{})",
                    n,
                    a.ncols()
                ),
            ));
        }
        let b = matrix(&root, "b", "b")?;
        if b.nrows() != n || b.ncols() == 0 {
            return Err(key_err(
                "b",
                format!("must be {n}xm with m ≥ 1 (got {}x{})", b.nrows(), b.ncols()),
            ));
        }
        let m = b.ncols();
        let state = set(&root, "state", n)?;
        let input = set(&root, "input", m)?;
        let lqr = table(&root, "lqr", "lqr")?;
        let q_lqr = weight(lqr, "q", "lqr.q", n)?;
        let r_lqr = weight(lqr, "r", "lqr.r", m)?;
        only_keys(
            &root,
            "",
            &[
                "name", "a", "b", "state", "input", "lqr", "outer", "governor",
            ],
        )?;
        only_keys(lqr, "lqr.", &["q", "r"])?;
        let outer = table(&root, "outer", "outer")?;
        only_keys(outer, "outer.", &["steps", "max_facets"])?;
        let max_facets = match outer.get("max_facets") {
            None => DEFAULT_MAX_FACETS,
            Some(Value::Integer(s)) if *s >= 1 => *s as usize,
            Some(_) => return Err(key_err("outer.max_facets", "must be an integer ≥ 1")),
        };
        let steps = match outer.get("steps") {
            None => {
                return Err(key_err(
                    "outer.steps",
                    "missing (the N of C_N, an integer ≥ 1)",
                ))
            }
            Some(Value::Integer(s)) if *s >= 1 => *s as usize,
            Some(Value::Integer(s)) => {
                return Err(key_err("outer.steps", format!("must be ≥ 1 (got {s})")))
            }
            Some(_) => return Err(key_err("outer.steps", "must be an integer ≥ 1")),
        };
        // Both rank tests in the units where `X` and `U` are about unit
        // boxes (`x = Dx x̂`, `u = Du û`): a tolerance on the raw numbers
        // called a random system unstabilizable, or its `B` rank
        // deficient, in other units only.
        let (a_hat, b_hat) = match (half_extent(&state), half_extent(&input)) {
            (Ok(dx), Ok(du)) => {
                let dx_inv = DMatrix::from_diagonal(&dx.map(|e| 1.0 / e));
                (
                    &dx_inv * &a * DMatrix::from_diagonal(&dx),
                    &dx_inv * &b * DMatrix::from_diagonal(&du),
                )
            }
            _ => (a.clone(), b.clone()),
        };
        if let Some(l) = unstabilizable_mode(&a_hat, &b_hat) {
            return Err(key_err(
                "a, b",
                format!("(A, B) is not stabilizable: the mode with eigenvalue {l} is uncontrollable and not stable"),
            ));
        }
        // The inputs must act independently (DESIGN §3: the governor's `ũ`
        // is unique only when `B'QgB ≻ 0`, and the extended tie-break needs
        // `B` of full column rank): a random system with two inputs acting
        // as one was accepted, and the governor's QP had no unique answer.
        let sv = b_hat.singular_values();
        let rank = sv.iter().filter(|&&s| s > B_RANK_TOL * sv.max()).count();
        if rank < m {
            return Err(key_err(
                "b",
                format!(
                    "must have full column rank (rank {rank} < {m} inputs): the governor's ũ would not be unique"
                ),
            ));
        }
        let (q_gov, smoothing, rate, prefilter) = match root.get("governor") {
            None => (DMatrix::identity(n, n), None, None, None),
            Some(Value::Table(g)) => {
                only_keys(g, "governor.", &["q", "smoothing", "rate", "prefilter"])?;
                let q = match g.get("q") {
                    None => DMatrix::identity(n, n),
                    Some(Value::String(k)) if k == "lqr" => lqr_weight(&a, &b, &q_lqr, &r_lqr)?,
                    Some(Value::String(k)) => {
                        return Err(key_err(
                            "governor.q",
                            format!("must be a matrix or \"lqr\" (got \"{k}\")"),
                        ))
                    }
                    Some(_) => governor_weight(g, &b)?,
                };
                let mu = non_negative(g, "smoothing", "governor.smoothing")?;
                let nu = non_negative(g, "rate", "governor.rate")?;
                let prefilter = match g.get("prefilter") {
                    None => None,
                    Some(Value::String(k)) => Some(Prefilter::parse(k).ok_or_else(|| {
                        key_err(
                            "governor.prefilter",
                            format!("must be \"none\" or \"steady-state\" (got \"{k}\")"),
                        )
                    })?),
                    Some(_) => {
                        return Err(key_err(
                            "governor.prefilter",
                            "must be \"none\" or \"steady-state\"",
                        ))
                    }
                };
                (q, mu, nu, prefilter)
            }
            Some(_) => return Err(key_err("governor", "must be a table")),
        };
        // What the runtime's governor factorizes: with the default `Qg = I`
        // in units where the inputs' effects differ by 1e6 and more (`B'B`
        // by 1e12), `B'B` is singular in floating point though `B` has full
        // rank.
        if !positive_definite(&(b.transpose() * &q_gov * &b)) {
            return Err(key_err(
                "governor.q",
                "B'QgB is not positive definite in these units (the default Qg is the identity): \
                 give [governor] q, e.g. q = \"lqr\", which does not depend on units",
            ));
        }
        Ok(System {
            name,
            a,
            b,
            state,
            input,
            q_lqr,
            r_lqr,
            steps,
            max_facets,
            q_gov,
            smoothing,
            rate,
            prefilter,
        })
    }
}

/// The first key of `t` not among `allowed` (system and scenario files
/// refuse it: a typo must not fall back to a default silently).
pub(crate) fn unknown_key<'a>(t: &'a Table, allowed: &[&str]) -> Option<&'a String> {
    t.keys().find(|k| !allowed.contains(&k.as_str()))
}

/// Refuses a key the format does not define.
fn only_keys(t: &Table, prefix: &str, allowed: &[&str]) -> Result<(), SystemError> {
    match unknown_key(t, allowed) {
        Some(k) => Err(key_err(
            &format!("{prefix}{k}"),
            format!("unknown key (expected one of: {})", allowed.join(", ")),
        )),
        None => Ok(()),
    }
}

fn table<'a>(root: &'a Table, name: &str, key: &str) -> Result<&'a Table, SystemError> {
    match root.get(name) {
        Some(Value::Table(t)) => Ok(t),
        Some(_) => Err(key_err(key, "must be a table")),
        None => Err(key_err(key, "missing")),
    }
}

fn number(v: &Value, key: &str) -> Result<f64, SystemError> {
    let x = match v {
        Value::Float(x) => *x,
        Value::Integer(i) => *i as f64,
        _ => return Err(key_err(key, "must contain numbers")),
    };
    if !x.is_finite() {
        return Err(key_err(key, format!("contains a non-finite number ({x})")));
    }
    Ok(x)
}

fn vector_of(v: &Value, key: &str) -> Result<Vec<f64>, SystemError> {
    match v {
        Value::Array(xs) => xs.iter().map(|x| number(x, key)).collect(),
        _ => Err(key_err(key, "must be an array of numbers")),
    }
}

fn vector(t: &Table, name: &str, key: &str) -> Result<Vec<f64>, SystemError> {
    vector_of(t.get(name).ok_or_else(|| key_err(key, "missing"))?, key)
}

fn matrix(t: &Table, name: &str, key: &str) -> Result<DMatrix<f64>, SystemError> {
    let rows = match t.get(name) {
        Some(Value::Array(rows)) => rows,
        Some(_) => return Err(key_err(key, "must be an array of rows")),
        None => return Err(key_err(key, "missing")),
    };
    let rows: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| vector_of(r, key))
        .collect::<Result<_, _>>()?;
    let cols = rows.first().map_or(0, |r| r.len());
    if let Some(i) = rows.iter().position(|r| r.len() != cols) {
        return Err(key_err(
            key,
            format!(
                "row {} has {} entries, row 1 has {cols}",
                i + 1,
                rows[i].len()
            ),
        ));
    }
    Ok(DMatrix::from_fn(rows.len(), cols, |i, j| rows[i][j]))
}

/// A symmetric positive definite `dim × dim` weight.
fn weight(t: &Table, name: &str, key: &str, dim: usize) -> Result<DMatrix<f64>, SystemError> {
    let w = matrix(t, name, key)?;
    if w.nrows() != dim || w.ncols() != dim {
        return Err(key_err(
            key,
            format!("must be {dim}x{dim} (got {}x{})", w.nrows(), w.ncols()),
        ));
    }
    symmetric(&w, key)?;
    if !positive_definite(&w) {
        return Err(key_err(key, "must be positive definite"));
    }
    Ok(w)
}

/// An optional finite number ≥ 0.
fn non_negative(t: &Table, name: &str, key: &str) -> Result<Option<f64>, SystemError> {
    match t.get(name) {
        None => Ok(None),
        Some(v) => match v.as_float().or(v.as_integer().map(|i| i as f64)) {
            Some(x) if x.is_finite() && x >= 0.0 => Ok(Some(x)),
            _ => Err(key_err(key, "must be a finite number ≥ 0")),
        },
    }
}

/// `[governor] q`: symmetric, positive semi-definite, and `B'QgB ≻ 0` (the
/// governor's `ũ` is then unique; a semi-definite `Qg` lets a set-point
/// weigh only the states it cares about).
fn governor_weight(g: &Table, b: &DMatrix<f64>) -> Result<DMatrix<f64>, SystemError> {
    let key = "governor.q";
    let n = b.nrows();
    let w = matrix(g, "q", key)?;
    if w.nrows() != n || w.ncols() != n {
        return Err(key_err(
            key,
            format!("must be {n}x{n} (got {}x{})", w.nrows(), w.ncols()),
        ));
    }
    symmetric(&w, key)?;
    let eig = nalgebra::SymmetricEigen::new(w.clone());
    let top = eig.eigenvalues.amax().max(f64::MIN_POSITIVE);
    if eig.eigenvalues.min() < -PD_TOL * top {
        return Err(key_err(key, "must be positive semi-definite"));
    }
    if !positive_definite(&(b.transpose() * &w * b)) {
        return Err(key_err(
            key,
            "B'·Qg·B must be positive definite (else the governor's ũ is not unique)",
        ));
    }
    Ok(w)
}

/// `[governor] q = "lqr"`: `Qg = P`, the LQR's cost-to-go (the DARE's
/// solution for the file's `[lqr]` weights). Then `‖x̃+ − r‖²_P` is the
/// cost of the LQR bringing `x̃+` to a steady state `r` of the model, a
/// control Lyapunov function: unconstrained, the governor's one-step
/// minimizer lowers it at least as much as the LQR's own input does, so
/// `x̃` converges to a set-point instead of creeping (a chain of
/// integrators with `Qg = I` buys no velocity: a velocity error weighs as
/// much as the position error it would remove). `P ≻ 0`, so `B'PB ≻ 0`.
fn lqr_weight(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, SystemError> {
    let key = "governor.q";
    let l = crate::sets::lqr::lqr(a, b, q, r)
        .map_err(|e| key_err(key, format!("\"lqr\": the DARE has no solution ({e})")))?;
    let p = (&l.p + l.p.transpose()) * 0.5;
    if !positive_definite(&(b.transpose() * &p * b)) {
        return Err(key_err(key, "\"lqr\": B'·P·B is not positive definite"));
    }
    Ok(p)
}

fn symmetric(w: &DMatrix<f64>, key: &str) -> Result<(), SystemError> {
    let asym = (w - w.transpose()).amax();
    if asym > 1e-12 * w.amax().max(1.0) {
        return Err(key_err(
            key,
            format!("must be symmetric (asymmetry {asym:.3e})"),
        ));
    }
    Ok(())
}

fn positive_definite(w: &DMatrix<f64>) -> bool {
    let scale = w.diagonal().amax().max(f64::MIN_POSITIVE);
    w.clone()
        .cholesky()
        .is_some_and(|c| c.l().diagonal().iter().all(|d| d * d > PD_TOL * scale))
}

/// `[state]` or `[input]`: `lower`/`upper` (a box) or `f`/`g` (a polytope);
/// must be non-empty, bounded, with the origin in its interior.
fn set(root: &Table, name: &str, dim: usize) -> Result<Polytope, SystemError> {
    let t = table(root, name, name)?;
    only_keys(t, &format!("{name}."), &["lower", "upper", "f", "g"])?;
    let has = |k: &str| t.contains_key(k);
    let (p, key) = if has("lower") || has("upper") {
        if has("f") || has("g") {
            return Err(key_err(
                name,
                "give either lower/upper (a box) or f/g (a polytope), not both",
            ));
        }
        let (kl, ku) = (format!("{name}.lower"), format!("{name}.upper"));
        let lower = vector(t, "lower", &kl)?;
        let upper = vector(t, "upper", &ku)?;
        for (k, v) in [(&kl, &lower), (&ku, &upper)] {
            if v.len() != dim {
                return Err(key_err(
                    k,
                    format!("must have {dim} entries (got {})", v.len()),
                ));
            }
        }
        if let Some(i) = (0..dim).find(|&i| lower[i] > upper[i]) {
            return Err(key_err(
                &kl,
                format!(
                    "the set is empty: lower[{i}] = {} > upper[{i}] = {}",
                    lower[i], upper[i]
                ),
            ));
        }
        if let Some(i) = (0..dim).find(|&i| !(lower[i] < 0.0 && 0.0 < upper[i])) {
            return Err(key_err(
                &kl,
                format!(
                    "the set does not contain the origin in its interior (entry {i}: [{}, {}])",
                    lower[i], upper[i]
                ),
            ));
        }
        (Polytope::from_box(&lower, &upper), kl)
    } else {
        let (kf, kg) = (format!("{name}.f"), format!("{name}.g"));
        if !has("f") && !has("g") {
            return Err(key_err(
                name,
                "needs lower/upper (a box) or f/g (a polytope)",
            ));
        }
        let f = matrix(t, "f", &kf)?;
        let g = vector(t, "g", &kg)?;
        if f.ncols() != dim {
            return Err(key_err(
                &kf,
                format!("must have {dim} columns (got {})", f.ncols()),
            ));
        }
        if g.len() != f.nrows() {
            return Err(key_err(
                &kg,
                format!(
                    "must have one entry per row of f ({}, got {})",
                    f.nrows(),
                    g.len()
                ),
            ));
        }
        let p = Polytope::new(f, nalgebra::DVector::from_vec(g))
            .map_err(|e| key_err(&kf, e.to_string()))?;
        (p, kf)
    };
    let lp = |e: PolytopeError| key_err(&key, e.to_string());
    if p.is_empty().map_err(lp)? {
        return Err(key_err(&key, "the set is empty"));
    }
    if !p.is_bounded().map_err(lp)? {
        return Err(key_err(&key, "the set is unbounded"));
    }
    // The origin is interior iff every row holds strictly at 0 (g_i > 0);
    // a row with g_i ≤ 0 puts the origin on or outside the boundary (an
    // all-zero row `0 ≤ g` is vacuous when g ≥ 0).
    if let Some(i) = (0..p.rows()).find(|&i| p.g()[i] <= 0.0 && p.f().row(i).amax() > 0.0) {
        return Err(key_err(
            &key,
            format!(
                "the set does not contain the origin in its interior (row {} has g = {})",
                i + 1,
                p.g()[i]
            ),
        ));
    }
    Ok(p)
}

/// An eigenvalue with modulus above `1 − STABILITY_MARGIN` counts as
/// not strictly stable (for the PBH test and the closed-loop check).
pub const STABILITY_MARGIN: f64 = 1e-9;

/// The PBH test: every eigenvalue `λ` of `A` with `|λ| ≥ 1` must have
/// `rank [A − λI, B] = n`; the first that has not, if any.
pub fn unstabilizable_mode(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Option<String> {
    let n = a.nrows();
    for lam in a.complex_eigenvalues().iter() {
        if lam.norm() < 1.0 - STABILITY_MARGIN {
            continue;
        }
        let mut m = DMatrix::<Complex<f64>>::zeros(n, n + b.ncols());
        for i in 0..n {
            for j in 0..n {
                m[(i, j)] = Complex::new(a[(i, j)], 0.0)
                    - if i == j { *lam } else { Complex::new(0.0, 0.0) };
            }
            for j in 0..b.ncols() {
                m[(i, n + j)] = Complex::new(b[(i, j)], 0.0);
            }
        }
        let sv = m.singular_values();
        let scale = sv.max().max(1.0);
        if sv.min() <= 1e-9 * scale {
            return Some(format!("{:.6}{:+.6}i", lam.re, lam.im));
        }
    }
    None
}
