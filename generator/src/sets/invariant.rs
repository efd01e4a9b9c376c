//! The paper's section V sets: the inner set `Ωo = O∞` (maximal positively
//! invariant admissible set of `x+ = (A − BK) x`, Gilbert & Tan 1991) and the
//! outer set `Ωv = C_N(Ωo)` (`S0 = Ωo`, `S(i+1) = Pre(S(i)) ∩ X`).

use crate::geometry::polytope::{Polytope, PolytopeError, Support, SET_TOL};
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// Cap on the Gilbert–Tan iteration. For a Schur-stable `A − BK` the
/// iteration is finitely determined; a few hundred steps only happen with a
/// closed-loop radius extremely close to 1, where the set is useless anyway.
pub const MAX_GILBERT_TAN_STEPS: usize = 1000;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum SetError {
    #[error("O∞ not finitely determined within {0} steps (closed loop too close to instability)")]
    IterationCap(usize),
    #[error("step {step} of the outer set has {facets} facets, over the limit of {limit} (outer.max_facets or --max-facets; a smaller outer.steps also helps)")]
    FacetLimit {
        step: usize,
        facets: usize,
        limit: usize,
    },
    #[error("{0}")]
    Polytope(#[from] PolytopeError),
}

/// How far the outer-set recursion goes: `N` steps, each iterate at most
/// `max_facets` facets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Horizon {
    pub steps: usize,
    pub max_facets: usize,
}

/// How the outer-set recursion ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OuterReport {
    /// Steps carried out (≤ N).
    pub steps: usize,
    /// `S(i+1) = S(i)` was reached: `C_N` is the maximal controlled invariant
    /// set contained in X (for any larger N as well).
    pub converged: bool,
}

/// `O∞` for `x+ = ak x` under `x ∈ X`, `−K x ∈ U`, minimal.
/// Also returns the number of Gilbert–Tan steps (the determinedness index).
pub fn inner_set(
    ak: &DMatrix<f64>,
    k: &DMatrix<f64>,
    state: &Polytope,
    input: &Polytope,
) -> Result<(Polytope, usize), SetError> {
    // Admissible set Y = {x : Fx x ≤ gx, −Fu K x ≤ gu}.
    let y = state.intersect(&input.preimage(&(-k))?)?.minimal()?;
    let mut omega = y.clone();
    let mut power = ak.clone(); // ak^t
    for t in 1..=MAX_GILBERT_TAN_STEPS {
        // O_t = O_{t−1} ∩ {H ak^t x ≤ h}; stop when the new block is implied.
        let block = y.preimage(&power)?;
        let mut implied = true;
        for i in 0..block.rows() {
            let fi = block.f().row(i).transpose();
            match omega.support(&fi)? {
                Support::Finite(h) if h <= block.g()[i] + SET_TOL * fi.norm() => {}
                Support::Empty => return Err(PolytopeError::Empty.into()),
                _ => {
                    implied = false;
                    break;
                }
            }
        }
        if implied {
            return Ok((omega, t - 1));
        }
        omega = omega.intersect(&block)?.minimal()?;
        power = &power * ak;
    }
    Err(SetError::IterationCap(MAX_GILBERT_TAN_STEPS))
}

/// `Pre(S) = {x : ∃u ∈ U, A x + B u ∈ S}`. With a box `U` (the common
/// case) it is the preimage under `A` of the Minkowski sum `S ⊕ (−B U)`, a
/// zonotope sum ([`crate::geometry::projection::plus_zonotope`]); otherwise the
/// projection onto x of the lifted polytope
/// `{(x, u) : F_S (A x + B u) ≤ g_S, F_u u ≤ g_u}`.
pub fn pre(
    s: &Polytope,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    input: &Polytope,
) -> Result<Polytope, SetError> {
    if let Some((lower, upper)) = input.as_box() {
        // U = c + Σ_j [−1, 1]·h_j e_j, so −B U = −B c ⊕ Σ_j [−1, 1]·h_j b_j
        // and Pre(S) = {x : A x ∈ S ⊕ (−B U)}.
        let m = b.ncols();
        let c = DVector::from_fn(m, |j, _| 0.5 * (lower[j] + upper[j]));
        let generators: Vec<DVector<f64>> = (0..m)
            .map(|j| b.column(j) * (0.5 * (upper[j] - lower[j])))
            .collect();
        let sum = crate::geometry::projection::plus_zonotope(s, &-(b * c), &generators)?;
        return Ok(sum.preimage(a)?);
    }
    let (n, m) = (a.ncols(), b.ncols());
    let (ps, pu) = (s.rows(), input.rows());
    let mut f = DMatrix::zeros(ps + pu, n + m);
    f.view_mut((0, 0), (ps, n)).copy_from(&(s.f() * a));
    f.view_mut((0, n), (ps, m)).copy_from(&(s.f() * b));
    f.view_mut((ps, n), (pu, m)).copy_from(input.f());
    let mut g = DVector::zeros(ps + pu);
    g.rows_mut(0, ps).copy_from(s.g());
    g.rows_mut(ps, pu).copy_from(input.g());
    Ok(Polytope::new(f, g)?.project_out(m)?)
}

/// `C_N(Ωo)` with `N = horizon.steps`, minimal. Stops early when the recursion has
/// reached a fixed point (then `S(N) = S(i)` for every later `N`), and with
/// [`SetError::FacetLimit`] when an iterate has more than `max_facets`
/// facets. `progress(i, facets)` is called after each step.
pub fn outer_set(
    inner: &Polytope,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    state: &Polytope,
    input: &Polytope,
    horizon: Horizon,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(Polytope, OuterReport), SetError> {
    let Horizon { steps, max_facets } = horizon;
    let mut s = inner.clone();
    for i in 1..=steps {
        let next = pre(&s, a, b, input)?.intersect(state)?.minimal()?;
        if next.rows() > max_facets {
            return Err(SetError::FacetLimit {
                step: i,
                facets: next.rows(),
                limit: max_facets,
            });
        }
        progress(i, next.rows());
        // S(i) ⊂ S(i+1) always holds (S0 is controlled invariant), so
        // S(i+1) ⊂ S(i) means equality.
        if s.contains(&next)? {
            return Ok((
                next,
                OuterReport {
                    steps: i,
                    converged: true,
                },
            ));
        }
        s = next;
    }
    Ok((
        s,
        OuterReport {
            steps,
            converged: false,
        },
    ))
}
