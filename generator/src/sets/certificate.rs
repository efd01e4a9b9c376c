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
//!   thin (the diamond property, [`crate::geometry::lattice`]), which a list with a
//!   vertex missing violates;
//! - the volumes computed from the vertex lists agree with an independent
//!   estimate from the H-representation alone: the fraction of a Halton
//!   point set in the bounding box (found by LPs) that satisfies every row.
//!
//! Each certificate reports its margin: the worst normalized excess, which
//! must be `≤ CERT_TOL`.

use crate::geometry::hull::{VRep, RANK_TOL};
use crate::geometry::lattice::{Lattice, UnitView};
use crate::geometry::polytope::{row_scale, Polytope, PolytopeError, Support};
use crate::lp::{Lp, LpStatus};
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

/// Points of the volume check. A quasi-random (Halton) set: its error is
/// below that of as many random points, whose relative standard deviation
/// `√((1 − f)/(f·N))` for a set filling a fraction `f` of its box is the
/// bound used (0.3 % at `f = 0.5`; measured errors are ten times smaller).
pub const VOLUME_POINTS: usize = 100_000;
/// The volume check passes within this many standard deviations: a wrong
/// vertex list shows as a volume off by tens of percent (21.76 against
/// 75.39 on the triple integrator before the vertex walk), far outside.
pub const VOLUME_SIGMAS: f64 = 6.0;

/// `vol(p)` as reported (from the vertex list) against the Halton estimate
/// from the H-representation.
pub fn volume(
    name: &'static str,
    p: &Polytope,
    reported: f64,
) -> Result<Certificate, PolytopeError> {
    let n = p.dim();
    let mut lo = DVector::zeros(n);
    let mut hi = DVector::zeros(n);
    for j in 0..n {
        let e = DVector::from_fn(n, |i, _| if i == j { 1.0 } else { 0.0 });
        match (p.support(&e)?, p.support(&-e)?) {
            (Support::Finite(a), Support::Finite(b)) => {
                hi[j] = a;
                lo[j] = -b;
            }
            _ => return Err(PolytopeError::Unbounded),
        }
    }
    let width = &hi - &lo;
    let box_volume: f64 = width.iter().product();
    // Plain row-major slices: this loop runs 1e5 × rows × n times.
    let rows: Vec<(Vec<f64>, f64)> = (0..p.rows())
        .map(|i| (p.f().row(i).iter().copied().collect(), p.g()[i]))
        .collect();
    let mut x = vec![0.0; n];
    let inside = (1..=VOLUME_POINTS)
        .filter(|&k| {
            for (j, xj) in x.iter_mut().enumerate() {
                *xj = lo[j] + width[j] * halton(k, PRIMES[j % PRIMES.len()]);
            }
            // Stops at the first row violated: half the points are outside.
            rows.iter()
                .all(|(f, g)| f.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>() <= *g)
        })
        .count();
    let fraction = (inside as f64 / VOLUME_POINTS as f64).max(1.0 / VOLUME_POINTS as f64);
    let estimate = box_volume * fraction;
    // The deviation with `f` at least one point from either end: a set
    // that fills its box (an `Ωo` that is all of a box `X`) has every
    // point inside, a deviation of 0 by the formula, and failed a volume
    // that was exact.
    let one = 1.0 / VOLUME_POINTS as f64;
    let f = fraction.clamp(one, 1.0 - one);
    let sigma = box_volume * (f * (1.0 - f) / VOLUME_POINTS as f64).sqrt();
    let margin = VOLUME_SIGMAS * sigma.max(f64::MIN_POSITIVE);
    Ok(Certificate {
        detail: Some(format!(
            "volume {reported:.6} from the vertex list, {estimate:.6} ± {sigma:.2e} from {VOLUME_POINTS} points of the H-representation"
        )),
        ..Certificate::new(name, (reported - estimate).abs() / margin - 1.0)
    })
}

/// The first primes: the bases of the Halton sequence, one per dimension.
const PRIMES: [u64; 12] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37];

/// The `k`-th element of the van der Corput sequence in base `b`.
fn halton(mut k: usize, b: u64) -> f64 {
    let (mut f, mut r) = (1.0, 0.0);
    while k > 0 {
        f /= b as f64;
        r += f * (k as u64 % b) as f64;
        k = (k as u64 / b) as usize;
    }
    r
}
