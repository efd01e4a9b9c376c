//! Certificates for the inner and outer sets, checked by LPs every time the
//! sets are computed:
//!
//! - `Ωo` is positively invariant under `A − BK`: `h_Ωo(Fo_j (A − BK)) ≤ 1`
//!   for every facet `j` (one LP per facet);
//! - `Ωo` is admissible: `Ωo ⊂ X` and `−K Ωo ⊂ U`;
//! - `Ωv` is controlled invariant: for every vertex `v`, an input `u ∈ U`
//!   with `A v + B u ∈ Ωv` exists (convexity extends it to all of `Ωv`);
//! - `Ωo ⊂ Ωv ⊂ X` (eq. 2);
//! - the vertex lists reported for `Ωo` and `Ωv` are those of their
//!   H-representations: every vertex satisfies every row and is tight on
//!   `n` linearly independent ones, every row holds `n` affinely
//!   independent vertices, and the face lattice the incidence spans is
//!   thin (the diamond property, [`crate::lattice`]), which a list with a
//!   vertex missing violates.
//!
//! Each certificate reports its margin: the worst normalized excess, which
//! must be `≤ CERT_TOL`.

use crate::hull::{VRep, RANK_TOL};
use crate::lattice::{Lattice, UnitView};
use crate::lp::{Lp, LpStatus};
use crate::polytope::{row_scale, Polytope, PolytopeError, Support};
use nalgebra::{DMatrix, DVector};

/// Accepted excess in a certificate, relative to the row's offset (a
/// dimensionless gauge excess, the same in any units): the sets are built
/// with `SET_TOL = 1e-9` per operation, and a handful of operations
/// compound, so the check allows ten times that.
pub const CERT_TOL: f64 = 1e-8;

#[derive(Debug, Clone, PartialEq)]
pub struct Certificate {
    pub name: &'static str,
    /// Worst normalized excess (negative: strict margin).
    pub excess: f64,
    pub ok: bool,
    /// What failed, for a check that is not a margin.
    pub detail: Option<String>,
}

impl Certificate {
    fn new(name: &'static str, excess: f64) -> Certificate {
        Certificate {
            name,
            excess,
            ok: excess <= CERT_TOL,
            detail: None,
        }
    }
}

/// `max_j (h_P(f_j M) − g_j)/g_j` for `P = {F x ≤ g}`: how far `M P`
/// leaves `P`, relative (≤ 0 means `M P ⊂ P`).
fn invariance_excess(p: &Polytope, map: &DMatrix<f64>) -> Result<f64, PolytopeError> {
    let mut worst = f64::NEG_INFINITY;
    for j in 0..p.rows() {
        let d = (p.f().row(j) * map).transpose();
        let scale = row_scale(&p.f().row(j).transpose(), p.g()[j]);
        match p.support(&d)? {
            Support::Finite(h) => worst = worst.max((h - p.g()[j]) / scale),
            Support::Unbounded => return Ok(f64::INFINITY),
            Support::Empty => return Err(PolytopeError::Empty),
        }
    }
    Ok(worst)
}

pub fn inner_invariant(inner: &Polytope, ak: &DMatrix<f64>) -> Result<Certificate, PolytopeError> {
    Ok(Certificate::new(
        "inner set invariant under A-BK",
        invariance_excess(inner, ak)?,
    ))
}

pub fn inner_admissible(
    inner: &Polytope,
    k: &DMatrix<f64>,
    state: &Polytope,
    input: &Polytope,
) -> Result<Certificate, PolytopeError> {
    let in_x = state.containment_excess(inner)?;
    let in_u = input.preimage(&(-k))?.containment_excess(inner)?;
    Ok(Certificate::new(
        "inner set admissible (in X, -K x in U)",
        in_x.max(in_u),
    ))
}

/// The vertex-control LP at `v`: `min λ s.t. F_v(A v + B u) ≤ λ g_v,
/// F_u u ≤ g_u`. `λ ≤ 1` certifies the vertex.
pub fn vertex_lambda(
    outer: &Polytope,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    input: &Polytope,
    v: &DVector<f64>,
) -> Result<f64, PolytopeError> {
    let m = b.ncols();
    let (po, pu) = (outer.rows(), input.rows());
    let mut lhs = DMatrix::zeros(po + pu, m + 1);
    let mut rhs = DVector::zeros(po + pu);
    let fb = outer.f() * b;
    let fav = outer.f() * (a * v);
    for i in 0..po {
        for j in 0..m {
            lhs[(i, j)] = fb[(i, j)];
        }
        lhs[(i, m)] = -outer.g()[i];
        rhs[i] = -fav[i];
    }
    lhs.view_mut((po, 0), (pu, m)).copy_from(input.f());
    rhs.rows_mut(po, pu).copy_from(input.g());
    let mut c = DVector::zeros(m + 1);
    c[m] = 1.0;
    let s = Lp::inequalities(c, lhs, rhs).solve()?;
    Ok(match s.status {
        LpStatus::Optimal => s.objective,
        _ => f64::INFINITY,
    })
}

pub fn outer_controlled_invariant(
    outer: &Polytope,
    vertices: &[DVector<f64>],
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    input: &Polytope,
) -> Result<Certificate, PolytopeError> {
    let mut worst = f64::NEG_INFINITY;
    for v in vertices {
        worst = worst.max(vertex_lambda(outer, a, b, input, v)? - 1.0);
    }
    Ok(Certificate::new(
        "outer set controlled invariant (every vertex)",
        worst,
    ))
}

pub fn nested(
    inner: &Polytope,
    outer: &Polytope,
    state: &Polytope,
) -> Result<Certificate, PolytopeError> {
    let e = outer
        .containment_excess(inner)?
        .max(state.containment_excess(outer)?);
    Ok(Certificate::new("inner in outer in X", e))
}

/// The vertex list `vrep` is that of `p` (module documentation). The
/// incidence is recomputed here from the H-representation, not taken from
/// the enumeration.
pub fn vertex_list(name: &'static str, p: &Polytope, vrep: &VRep) -> Certificate {
    let n = p.dim();
    let fail = |why: String| Certificate {
        detail: Some(why),
        ok: false,
        ..Certificate::new(name, f64::INFINITY)
    };
    if vrep.vertices.len() <= n {
        return fail(format!(
            "{} vertices cannot span R^{n}",
            vrep.vertices.len()
        ));
    }
    let view = UnitView::new(p, &vrep.vertices);
    if view.worst_violation > CERT_TOL {
        return fail(format!(
            "a vertex violates a row by {:.2e} (relative)",
            view.worst_violation
        ));
    }
    for (k, t) in view.tight.iter().enumerate() {
        let ft = DMatrix::from_fn(t.len().max(n), n, |r, c| {
            t.get(r).map_or(0.0, |&i| view.rows[i][c])
        });
        let sv = ft.singular_values();
        if sv.min() <= RANK_TOL * sv.max() {
            return fail(format!(
                "vertex {k} is tight on {} rows of rank < {n}",
                t.len()
            ));
        }
    }
    if let Some(&i) = view.not_facets().first() {
        return fail(format!(
            "row {i} holds {} vertices, not n affinely independent",
            view.on_row[i].len()
        ));
    }
    if let Err(why) = Lattice::new(&view.on_row, n).check() {
        return fail(why);
    }
    Certificate::new(name, view.worst_violation)
}
