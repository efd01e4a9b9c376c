//! Vertices of an H-polytope, right on degenerate input: vertices where
//! many facets meet, nearly parallel facets, sliver faces.
//!
//! The method is a walk on the vertex–edge graph (Balinski: the graph of a
//! polytope is connected), with vertices identified by their *tight sets*
//! rather than by pivots through degenerate bases:
//!
//! 1. An LP vertex, with its optimal basis as the first tight set.
//! 2. At a vertex `v` with tight rows `T`, the edges leave along the extreme
//!    rays of the tangent cone `{d : F_T d ≤ 0}`: `−F_T⁻¹` when `|T| = n`,
//!    the double description of that small cone otherwise.
//! 3. Along each ray, the ratio test over the other rows gives the next
//!    vertex; its tight set is every row with slack within [`TIGHT_TOL`],
//!    and its coordinates are re-solved from those rows (least squares), so
//!    no error accumulates along the walk.
//! 4. A vertex with the tight set of a known one, or within [`MERGE_TOL`]
//!    of it, is that vertex.
//!
//! All of it runs in coordinates centred at the Chebyshev centre and scaled
//! so that the set has unit size: the tolerances are relative to the set.

use crate::geometry::polytope::{double_description, Polytope, PolytopeError};
use nalgebra::{DMatrix, DVector};
use std::collections::{HashMap, VecDeque};

/// A row is tight at a vertex when its slack is below this, relative to the
/// set's size. Vertices are computed from exact row data (a ratio test
/// along an accurate edge, then re-solved on the tight rows), so a row
/// through a vertex has slack at round-off level (1e-16 · cond). A looser
/// tolerance is harmful: where facets nearly meet (within 1e-7, as on the
/// slivers of `C_N`), a whole stretch of points is "tight" on `n` rows, and
/// each would be taken for a vertex.
pub const TIGHT_TOL: f64 = 1e-11;
/// Points closer than this (relative to the set's size) are one vertex: the
/// numerical images of a vertex where more than `n` facets meet. Points
/// with the same tight set are one vertex at any distance (the walk keeps
/// them in a map), so this only has to absorb round-off: distinct vertices
/// of the sets of `C_N` come 1e-8 apart.
pub const MERGE_TOL: f64 = 1e-9;
/// The largest correction a re-solve on the tight rows may make (relative
/// to the set's size). The probe lies on every tight row within
/// [`TIGHT_TOL`], so the exact vertex is within `TIGHT_TOL/σ_min` of it:
/// 1e-6 for the nearly parallel facets (σ_min ≈ 1e-5) of a 4-state
/// `C_3`. A larger correction means the rows do not meet in one point.
pub const POLISH_LIMIT: f64 = 1e-5;
/// An edge direction with `f'd` below this does not meet row `f`.
pub const RATE_TOL: f64 = 1e-12;
/// Singular values below this, relative to the largest, mean "rank
/// deficient": tight rows that do not determine a point.
pub const RANK_TOL: f64 = 1e-10;
/// Two vertices of a polar closer than this (relative to its unit size)
/// are one facet of the hull: where more than `n` points lie on a facet the
/// walk can meet its polar vertex twice with tight sets that differ by a
/// row at the threshold (seen: a quadrilateral facet of a cell listed twice,
/// which doubled the cell's volume).
pub const DUPLICATE_TOL: f64 = 1e-9;
/// Cap on the vertex count, so that a runaway enumeration ends with a clear
/// error instead of exhausting memory.
pub const MAX_VERTICES: usize = 2_000_000;

/// The vertices of a polytope with, for each, the rows tight there.
#[derive(Debug, Clone)]
pub struct VRep {
    pub vertices: Vec<DVector<f64>>,
    /// `incidence[k]`: sorted rows of `F x ≤ g` tight at vertex `k`.
    pub incidence: Vec<Vec<usize>>,
}

impl VRep {
    /// For each of `rows` rows, the vertices on it (sorted).
    pub fn on_rows(&self, rows: usize) -> Vec<Vec<usize>> {
        let mut on = vec![Vec::new(); rows];
        for (v, t) in self.incidence.iter().enumerate() {
            for &i in t {
                on[i].push(v);
            }
        }
        on
    }
}

/// The polytope in local coordinates `x = c + s ξ`: rows of unit norm,
/// `F ξ ≤ h` with `0 < h ≤ 1`.
struct Local {
    f: DMatrix<f64>,
    h: DVector<f64>,
    centre: DVector<f64>,
    scale: f64,
}

impl Local {
    fn new(p: &Polytope) -> Result<Local, PolytopeError> {
        let (centre, radius) = p.chebyshev_ball()?;
        if radius <= 0.0 {
            return Err(PolytopeError::NotFullDimensional(radius));
        }
        let (rows, n) = (p.rows(), p.dim());
        let mut f = DMatrix::zeros(rows, n);
        let mut slack = DVector::zeros(rows);
        for i in 0..rows {
            let fi = p.f().row(i);
            let norm = fi.norm();
            f.row_mut(i).copy_from(&(fi / norm));
            slack[i] = (p.g()[i] - fi.dot(&centre.transpose())) / norm;
        }
        let scale = slack.max();
        Ok(Local {
            f,
            h: slack / scale,
            centre,
            scale,
        })
    }

    fn slack(&self, i: usize, x: &DVector<f64>) -> f64 {
        self.h[i] - self.f.row(i).transpose().dot(x)
    }

    fn tight(&self, x: &DVector<f64>, tol: f64) -> Vec<usize> {
        (0..self.f.nrows())
            .filter(|&i| self.slack(i, x) <= tol)
            .collect()
    }

    /// `x` moved onto the rows `t` (tight there to [`TIGHT_TOL`]) by the
    /// least-norm correction, if those rows determine a point (rank `n`).
    /// Where they are ill-conditioned (nearly parallel facets) the
    /// correction is large and meaningless: then `x` is kept as it is,
    /// already within the tolerance of every row in `t`.
    fn polish(&self, x: &DVector<f64>, t: &[usize]) -> Option<DVector<f64>> {
        let n = self.f.ncols();
        if t.len() < n {
            return None;
        }
        let ft = DMatrix::from_fn(t.len(), n, |r, c| self.f[(t[r], c)]);
        let residual = DVector::from_fn(t.len(), |r, _| self.slack(t[r], x));
        let svd = ft.svd(true, true);
        let smax = svd.singular_values.max();
        if svd.singular_values.min() <= RANK_TOL * smax {
            return None;
        }
        let delta = svd.solve(&residual, 0.0).ok()?;
        Some(if delta.amax() <= POLISH_LIMIT {
            x + delta
        } else {
            x.clone()
        })
    }

    /// A vertex at `x` (near one): its tight rows at `tol`, and the point
    /// polished onto them; a looser tolerance is tried once if they do not
    /// determine a point.
    fn vertex_near(&self, x: &DVector<f64>) -> Option<(DVector<f64>, Vec<usize>)> {
        for tol in [TIGHT_TOL, 100.0 * TIGHT_TOL] {
            let t = self.tight(x, tol);
            if let Some(v) = self.polish(x, &t) {
                let t = self.tight(&v, tol);
                if self.polish(&v, &t).is_some() {
                    return Some((v, t));
                }
            }
        }
        None
    }

    /// Extreme rays of the tangent cone `{d : F_T d ≤ 0}` at a vertex.
    fn edge_directions(&self, t: &[usize]) -> Result<Vec<DVector<f64>>, PolytopeError> {
        let n = self.f.ncols();
        if t.len() == n {
            let ft = DMatrix::from_fn(n, n, |r, c| self.f[(t[r], c)]);
            let inv = ft.try_inverse().ok_or(PolytopeError::Numerical(
                "a simple vertex whose tight rows are singular".into(),
            ))?;
            return Ok((0..n).map(|k| -inv.column(k).normalize()).collect());
        }
        let cons: Vec<DVector<f64>> = t.iter().map(|&i| self.f.row(i).transpose()).collect();
        // The double description's rays are sums of sums: re-solve each
        // from the rows it is tight on (its null space), so that it leaves
        // every row of T by round-off only.
        let mut rays = Vec::new();
        for r in double_description(&cons, n)? {
            let on: Vec<&DVector<f64>> = cons.iter().filter(|a| a.dot(&r).abs() <= 1e-9).collect();
            if on.len() + 1 < n {
                continue;
            }
            // Zero rows pad the matrix to at least n × n, so that the thin
            // SVD still holds the whole right singular basis.
            let rows = on.len().max(n);
            let m = DMatrix::from_fn(rows, n, |i, j| if i < on.len() { on[i][j] } else { 0.0 });
            let svd = m.svd(false, true);
            let v_t = svd
                .v_t
                .ok_or(PolytopeError::Numerical("SVD failed".into()))?;
            let (k, _) = svd.singular_values.argmin();
            let mut d = v_t.row(k).transpose();
            if d.dot(&r) < 0.0 {
                d = -d;
            }
            if cons.iter().all(|a| a.dot(&d) <= RATE_TOL) {
                rays.push(d);
            }
        }
        Ok(rays)
    }
}

/// `‖a − b‖∞ ≤ tol`, without forming `a − b`: the walk asks it of every
/// vertex on a probe's rows, thousands per probe on the polar of a
/// Cayley polytope, where allocating the difference was most of the time.
fn within(a: &DVector<f64>, b: &DVector<f64>, tol: f64) -> bool {
    a.iter().zip(b.iter()).all(|(x, y)| (x - y).abs() <= tol)
}

/// Width of the buckets of [`Nearby`] along the first coordinate, in the
/// walk's coordinates (the polytope about the unit ball): a thousand times
/// MERGE_TOL, so that the points within MERGE_TOL of a probe lie in its
/// bucket or the two beside it.
const NEARBY_BUCKET: f64 = 1e-6;

/// The walk's vertices by buckets of their first coordinate
/// ([`NEARBY_BUCKET`]): whether any lies within a distance of a probe,
/// without a pass over all of them. Coordinates whose bucket index does not
/// fit (or are not finite) share one bucket, searched at every query.
#[derive(Default)]
struct Nearby {
    buckets: HashMap<i64, Vec<usize>>,
}

impl Nearby {
    fn key(x: &DVector<f64>) -> Option<i64> {
        let k = (x.iter().next().copied().unwrap_or(0.0) / NEARBY_BUCKET).floor();
        // Well inside i64, so that k ± 1 does not overflow either.
        (k.abs() < 1e15).then_some(k as i64)
    }

    fn insert(&mut self, x: &DVector<f64>, id: usize) {
        let key = Nearby::key(x).unwrap_or(i64::MAX);
        self.buckets.entry(key).or_default().push(id);
    }

    /// Whether a point of `points` (by the ids inserted) lies within `tol`
    /// (max norm, `tol` at most NEARBY_BUCKET) of `w`.
    fn any_within(&self, points: &[DVector<f64>], w: &DVector<f64>, tol: f64) -> bool {
        let near = |key: i64| {
            self.buckets
                .get(&key)
                .is_some_and(|ids| ids.iter().any(|&u| within(&points[u], w, tol)))
        };
        near(i64::MAX) || Nearby::key(w).is_none_or(|k| near(k - 1) || near(k) || near(k + 1))
    }
}

/// The vertices of a bounded, full-dimensional polytope, with their tight
/// rows (module documentation). Redundant rows do no harm: a strictly
/// redundant row is never tight, a weakly redundant one is listed where it
/// touches.
pub fn vertices(p: &Polytope) -> Result<VRep, PolytopeError> {
    let n = p.dim();
    let local = Local::new(p)?;
    let rows = local.f.nrows();
    // A generic direction, so that the LP optimum is a vertex.
    let d = DVector::from_fn(n, |i, _| {
        1.0 + 0.5 * ((i + 1) as f64 * 0.7548776662).fract()
    });
    let lp = Polytope::new(local.f.clone(), local.h.clone())?;
    // Any vertex will do to start. Where the simplex cannot finish the LP
    // in the generic direction (seen: a needle-shaped region, 1e5 times
    // longer than wide, stalled it), a coordinate direction is tried.
    let directions = std::iter::once(d.clone()).chain((0..2 * n).map(|k| {
        DVector::from_fn(n, |i, _| match (i == k / 2, k % 2) {
            (true, 0) => 1.0,
            (true, _) => -1.0,
            _ => 0.0,
        })
    }));
    let mut start = Err(PolytopeError::Numerical("no start vertex".into()));
    for dir in directions {
        start = lp.support_point(&dir);
        if !matches!(start, Err(PolytopeError::Lp(_))) {
            break;
        }
    }
    let x0 = start?.ok_or(PolytopeError::Unbounded)?;
    let (v0, t0) = local
        .vertex_near(&x0)
        .ok_or_else(|| PolytopeError::Numerical("the LP optimum is not a vertex".into()))?;

    let mut out = VRep {
        vertices: vec![v0],
        incidence: vec![t0],
    };
    // Vertices by row, to find a known vertex near a new point quickly.
    let mut by_row: Vec<Vec<usize>> = vec![Vec::new(); rows];
    for &i in &out.incidence[0] {
        by_row[i].push(0);
    }
    let mut by_tight: HashMap<Vec<usize>, usize> = HashMap::from([(out.incidence[0].clone(), 0)]);
    let mut nearby = Nearby::default();
    nearby.insert(&out.vertices[0], 0);
    let mut queue = VecDeque::from([0usize]);
    while let Some(k) = queue.pop_front() {
        let v = out.vertices[k].clone();
        let t = out.incidence[k].clone();
        // A tight set of too low a rank for a pointed cone (rows nearly
        // dependent at 1e-8) gives no edges here; the vertex's neighbours
        // are still reached from theirs, and an incomplete list fails the
        // callers' checks (face lattice, volumes), never passes them.
        let directions = match local.edge_directions(&t) {
            Err(PolytopeError::Unbounded) => continue,
            other => other?,
        };
        for dir in directions {
            // Ratio test over the rows not tight at v.
            let mut step = f64::INFINITY;
            for i in 0..rows {
                let rate = local.f.row(i).transpose().dot(&dir);
                if rate > RATE_TOL && t.binary_search(&i).is_err() {
                    step = step.min(local.slack(i, &v).max(0.0) / rate);
                }
            }
            if !step.is_finite() {
                // Every row that the ray moves toward is tight at v: the
                // ray leaves the polytope at once, so it is no edge (the
                // tangent cone's rays of a degenerate vertex carry round-off;
                // seen on the polar of a thin cell, which is bounded).
                // Unbounded only if no row blocks it.
                let blocked = (0..rows).any(|i| local.f.row(i).transpose().dot(&dir) > RATE_TOL);
                if blocked {
                    continue;
                }
                return Err(PolytopeError::Unbounded);
            }
            let Some((w, tw)) = local.vertex_near(&(&v + &dir * step)) else {
                // The ray was not an edge (a non-extreme ray of a degenerate
                // cone ends inside a face): nothing to add.
                continue;
            };
            // A vertex seen before shares the rows solidly tight at w, but
            // a row near the tightness threshold may be listed at one probe
            // and not at the other: search the lists of every tight row.
            //
            // The same tight set is the same vertex, however far apart the
            // two probes: rows of rank n meet in one point, and where they
            // are nearly parallel (a cluster of near-duplicate facets) the
            // probes of that point can differ by more than MERGE_TOL.
            //
            // The lists are long on the polar of a Cayley polytope (its
            // vertices are the cells, thousands to a row), and a new vertex
            // searched them all: most of a 4-state generation. Only when a
            // known vertex lies within MERGE_TOL at all (`nearby`) are they
            // searched, in their order, as before.
            let known = by_tight.get(&tw).copied().or_else(|| {
                if !nearby.any_within(&out.vertices, &w, MERGE_TOL) {
                    return None;
                }
                tw.iter().find_map(|&i| {
                    by_row[i]
                        .iter()
                        .copied()
                        .find(|&u| within(&out.vertices[u], &w, MERGE_TOL))
                })
            });
            if let Some(u) = known {
                // The same vertex, and its rows near the threshold are
                // tight at it: where more than n rows nearly meet (within
                // 1e-10, the quadrilateral sides of a prism whose polar
                // came out as one simple vertex per side), the edges along
                // them start at the probe across the tiny gap, whose
                // vertex is this one. Leaving them out lost a facet of a
                // six-point hull (its polar vertex reached only along
                // those edges) and made the hull unbounded.
                let added: Vec<usize> = tw
                    .iter()
                    .copied()
                    .filter(|i| out.incidence[u].binary_search(i).is_err())
                    .collect();
                if !added.is_empty() {
                    for &i in &added {
                        by_row[i].push(u);
                    }
                    let mut united = out.incidence[u].clone();
                    united.extend(added);
                    united.sort_unstable();
                    by_tight.insert(united.clone(), u);
                    out.incidence[u] = united;
                    queue.push_back(u);
                }
            } else {
                if out.vertices.len() >= MAX_VERTICES {
                    return Err(PolytopeError::Numerical(format!(
                        "more than {MAX_VERTICES} vertices"
                    )));
                }
                let id = out.vertices.len();
                for &i in &tw {
                    by_row[i].push(id);
                }
                by_tight.insert(tw.clone(), id);
                nearby.insert(&w, id);
                out.vertices.push(w);
                out.incidence.push(tw);
                queue.push_back(id);
            }
        }
    }
    // Back to the user's coordinates.
    for v in out.vertices.iter_mut() {
        *v = &local.centre + &*v * local.scale;
    }
    Ok(out)
}

/// The facets of the convex hull of full-dimensional `points`, as rows of
/// unit norm `F x ≤ h`, with the points on each row: the vertices of the
/// polar `{a : a'(p_k − m) ≤ 1}` about the points' mean `m`, by the walk
/// above (the tight sets are the facets' point sets, degenerate facets
/// whole). Points that are not full-dimensional make the polar unbounded.
///
/// Thin point sets (the centred points' smallest singular value below
/// [`THIN_HULL_RATIO`] of the largest) are taken in their principal frame,
/// each axis scaled to unit spread — an affine change, so the facets and
/// their points are the same — and the rows mapped back: otherwise the
/// polar reaches out to the inverse of the thickness, and on cells 1e-6
/// thin (a vehicle model's, where `Ωo` nearly touches `∂Ωv`) it was
/// "unbounded" for points that span every dimension.
pub fn facets(points: &[DVector<f64>]) -> Result<HRep, PolytopeError> {
    let n = points.first().map_or(0, |p| p.len());
    let Some((frame, mean, thin)) = principal_frame(points) else {
        return facets_unframed(points);
    };
    if thin {
        return facets_framed(points, &frame, &mean);
    }
    // A full-dimensional hull has more than n facets. Fewer, or no polar
    // at all, from points not thin by THIN_HULL_RATIO: the polar's walk
    // lost vertices (seen: simplices of a random 4-state system, spreads
    // 3.1 to 2.3e-3, came out with 2 or 4 rows, and 6e-7 of Ωv went
    // missing with them); in their frame they are the unit-spread case.
    match facets_unframed(points) {
        Ok(hrep) if hrep.f.nrows() > n => Ok(hrep),
        _ => facets_framed(points, &frame, &mean),
    }
}

/// The principal frame `q = D⁻¹ V'(p − m)` of `points` (D the centred
/// points' singular values: unit spread along each axis), their mean `m`,
/// and whether they are thin (the smallest singular value below
/// [`THIN_HULL_RATIO`] of the largest); `None` when they do not span
/// every dimension.
fn principal_frame(points: &[DVector<f64>]) -> Option<(DMatrix<f64>, DVector<f64>, bool)> {
    let n = points.first().map_or(0, |p| p.len());
    if points.len() <= n {
        return None;
    }
    let mean = points.iter().fold(DVector::zeros(n), |s, p| s + p) / points.len() as f64;
    let centred = DMatrix::from_fn(points.len(), n, |k, j| points[k][j] - mean[j]);
    let svd = centred.svd(false, true);
    let v_t = svd.v_t?;
    let sv = &svd.singular_values;
    // NaN or zero: not full-dimensional, or no numbers.
    if sv.min().is_nan() || sv.min() <= 0.0 {
        return None;
    }
    let frame = DMatrix::from_fn(n, n, |r, c| v_t[(r, c)] / sv[r]);
    Some((frame, mean, sv.min() < THIN_HULL_RATIO * sv.max()))
}

/// [`facets_unframed`] of the points in the frame `q = T(p − m)`, the rows
/// mapped back: `a'q ≤ b` is `(a'T) p ≤ b + (a'T) m`.
fn facets_framed(
    points: &[DVector<f64>],
    frame: &DMatrix<f64>,
    mean: &DVector<f64>,
) -> Result<HRep, PolytopeError> {
    let framed: Vec<DVector<f64>> = points.iter().map(|p| frame * (p - mean)).collect();
    let HRep { f, h, on_row } = facets_unframed(&framed)?;
    let mut f_p = &f * frame;
    let mut h_p = h + &f_p * mean;
    for i in 0..f_p.nrows() {
        let norm = f_p.row(i).norm();
        f_p.row_mut(i).scale_mut(1.0 / norm);
        h_p[i] /= norm;
    }
    Ok(HRep {
        f: f_p,
        h: h_p,
        on_row,
    })
}

/// Points whose spread along some direction is below this fraction of
/// their largest are thin for [`facets`] (seen: 3.4e-7 on the cells that
/// failed). Not more: the frame scales the points' round-off up with the
/// thin axis, and a facet whose points are coplanar to 1e-8 of their size
/// (a slab 0.01 thin) came out as two.
pub const THIN_HULL_RATIO: f64 = 1e-5;

/// [`facets`] in the points' own coordinates.
fn facets_unframed(points: &[DVector<f64>]) -> Result<HRep, PolytopeError> {
    let n = points.first().map_or(0, |p| p.len());
    let mean = points.iter().fold(DVector::zeros(n), |s, p| s + p) / points.len().max(1) as f64;
    let polar = Polytope::new(
        DMatrix::from_fn(points.len(), n, |k, j| points[k][j] - mean[j]),
        DVector::from_element(points.len(), 1.0),
    )?;
    let normals = merge_duplicates(vertices(&polar)?, DUPLICATE_TOL);
    let rows = normals.vertices.len();
    let mut f = DMatrix::zeros(rows, n);
    let mut h = DVector::zeros(rows);
    for (i, a) in normals.vertices.iter().enumerate() {
        // a'(x − m) ≤ 1, scaled to a unit normal.
        let norm = a.norm();
        f.row_mut(i).copy_from(&(a / norm).transpose());
        h[i] = (1.0 + a.dot(&mean)) / norm;
    }
    let size = points
        .iter()
        .map(|p| (p - &mean).amax())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let (f, h, on_row) = merged_rows(f, h, normals.incidence, size);
    // Completed, copies of a facet come to hold the same points.
    let on_row = completed_incidence(points, size, &f, &h, on_row);
    let (f, h, on_row) = merged_rows(f, h, on_row, size);
    Ok(without_sub_facets(HRep { f, h, on_row }))
}

/// `hrep` without the rows whose points are a proper part of another row's:
/// the facets of a polytope hold incomparable point sets (`n` affinely
/// independent points of one facet, all in another's hyperplane, make it
/// that hyperplane). Seen: a facet of five points of a vehicle cell, also
/// listed as four rows through four of them each, tilted by 1e-9 — which
/// left vertices of the cell on too few rows.
fn without_sub_facets(hrep: HRep) -> HRep {
    let HRep { f, h, on_row } = hrep;
    let is_part = |i: usize| {
        (0..on_row.len()).any(|j| {
            j != i
                && on_row[j].len() > on_row[i].len()
                && on_row[i].iter().all(|p| on_row[j].contains(p))
        })
    };
    let keep: Vec<usize> = (0..on_row.len()).filter(|&i| !is_part(i)).collect();
    if keep.len() == on_row.len() {
        return HRep { f, h, on_row };
    }
    let (f, h) = rows_of(&f, &h, &keep);
    HRep {
        f,
        h,
        on_row: keep.iter().map(|&i| on_row[i].clone()).collect(),
    }
}

/// The rows `keep` of `f x ≤ h`.
fn rows_of(f: &DMatrix<f64>, h: &DVector<f64>, keep: &[usize]) -> (DMatrix<f64>, DVector<f64>) {
    (
        DMatrix::from_fn(keep.len(), f.ncols(), |r, c| f[(keep[r], c)]),
        DVector::from_fn(keep.len(), |r, _| h[keep[r]]),
    )
}

/// Two facets of a hull are one when their unit normals agree to this and
/// their offsets to this times the points' size. The polar's own duplicate
/// test ([`DUPLICATE_TOL`]) is absolute on normals whose size is the
/// inverse of the hull's thickness: a thin 4-D cell of a vehicle model
/// had one facet listed 25 times, normals 1e-12 apart, and its Chebyshev
/// LP failed on the near-copies.
pub const ROW_DUPLICATE_TOL: f64 = 1e-9;

/// `f x ≤ h` with the rows that are one facet merged into the first of
/// them, their points united: rows on the same points (a facet is the hull
/// of its points: the polar fitted one of six points four more times from
/// different bases, normals 5e-8 apart), and rows whose coefficients agree
/// to [`ROW_DUPLICATE_TOL`].
fn merged_rows(
    f: DMatrix<f64>,
    h: DVector<f64>,
    mut on_row: Vec<Vec<usize>>,
    size: f64,
) -> (DMatrix<f64>, DVector<f64>, Vec<Vec<usize>>) {
    for on in on_row.iter_mut() {
        on.sort_unstable();
    }
    let mut keep: Vec<usize> = Vec::new();
    let mut merged: Vec<Vec<usize>> = Vec::new();
    for i in 0..f.nrows() {
        let same = keep.iter().position(|&j| {
            on_row[i] == on_row[j]
                || (h[i] - h[j]).abs() <= ROW_DUPLICATE_TOL * size
                    && f.row(i)
                        .iter()
                        .zip(f.row(j).iter())
                        .all(|(a, b)| (a - b).abs() <= ROW_DUPLICATE_TOL)
        });
        match same {
            Some(k) => {
                for &p in &on_row[i] {
                    if !merged[k].contains(&p) {
                        merged[k].push(p);
                    }
                }
            }
            None => {
                keep.push(i);
                merged.push(on_row[i].clone());
            }
        }
    }
    if keep.len() == f.nrows() {
        return (f, h, on_row);
    }
    let (f, h) = rows_of(&f, &h, &keep);
    (f, h, merged)
}

/// A point lies on a facet of its hull when within this of it, relative to
/// the points' size: the facets are fitted through points accurate to
/// round-off, and a point off a facet is at least the hull's inradius away.
/// Tried in turn, each kept only if the face lattice is thin: points given
/// in a face's own frame, scaled to unit size along its thin axes, carry
/// their round-off amplified (seen: 1.3e-9 off the bottom facet of a 3-D
/// face of a vehicle model's `Ωv`, whose volume came out 1.22 for qhull's
/// 2.20).
pub const FACET_INCIDENCE_TOLS: [f64; 3] = [1e-10, 1e-9, 1e-8];

/// The polar's incidence, completed by the points that lie on a facet to
/// [`FACET_INCIDENCE_TOLS`] when the face lattice of the result is thin.
/// The polar judges tightness on the normals' scale, which is the inverse
/// of the hull's thickness: on a thin cell of a 4-D partition it left a
/// point 4e-13 (relative) off a facet out of it, so that the point was on
/// three facets only — no vertex of a 4-D polytope — and the cuts of that
/// cell, reading their incidence off the rows, doubled its volume (the
/// quadruple tank in other units). The polar's own incidence comes second,
/// after the tightest completion: it stands when its lattice is thin.
fn completed_incidence(
    points: &[DVector<f64>],
    size: f64,
    f: &DMatrix<f64>,
    h: &DVector<f64>,
    polar: Vec<Vec<usize>>,
) -> Vec<Vec<usize>> {
    let n = f.ncols();
    let complete = |tol: f64| {
        let mut completed = polar.clone();
        for (i, on) in completed.iter_mut().enumerate() {
            for (k, p) in points.iter().enumerate() {
                let slack = h[i]
                    - f.row(i)
                        .iter()
                        .zip(p.iter())
                        .map(|(a, x)| a * x)
                        .sum::<f64>();
                if slack.abs() <= tol * size && !on.contains(&k) {
                    on.push(k);
                }
            }
            on.sort_unstable();
        }
        completed
    };
    let thin = |on_row: &[Vec<usize>]| {
        crate::geometry::lattice::Lattice::new(on_row, n)
            .check()
            .is_ok()
    };
    let [first, rest @ ..] = FACET_INCIDENCE_TOLS;
    std::iter::once(complete(first))
        .chain(std::iter::once(polar.clone()))
        .chain(rest.iter().map(|&tol| complete(tol)))
        .find(|on_row| thin(on_row))
        .unwrap_or(polar)
}

/// The extent of a point set along each coordinate, `σ_i = max_k |p_k,i|`.
pub fn extent(points: &[DVector<f64>]) -> DVector<f64> {
    let n = points.first().map_or(0, |p| p.len());
    DVector::from_fn(n, |i, _| {
        points.iter().map(|v| v[i].abs()).fold(0.0, f64::max)
    })
}

/// [`facets`] of points in a diagonal change of coordinates `x̂ = x ⊘ σ`
/// (`σ` the extent of a set the points belong to), rows back in `x` with
/// unit norm: the polar's tolerances are then relative to that set, and
/// the facets do not depend on the units of each coordinate.
pub fn facets_scaled(points: &[DVector<f64>], sigma: &DVector<f64>) -> Result<HRep, PolytopeError> {
    let scaled: Vec<DVector<f64>> = points.iter().map(|v| v.component_div(sigma)).collect();
    let HRep { f, mut h, on_row } = facets(&scaled)?;
    let mut f_user = DMatrix::zeros(f.nrows(), f.ncols());
    for i in 0..f.nrows() {
        let row = f.row(i).transpose().component_div(sigma);
        let norm = row.norm();
        f_user.row_mut(i).copy_from(&(row / norm).transpose());
        h[i] /= norm;
    }
    Ok(HRep {
        f: f_user,
        h,
        on_row,
    })
}

/// Facets `F x ≤ h` of a hull of points, with the points on each row.
#[derive(Debug, Clone)]
pub struct HRep {
    pub f: DMatrix<f64>,
    pub h: DVector<f64>,
    pub on_row: Vec<Vec<usize>>,
}

/// `vrep` with the vertices closer than `tol` (max norm) merged, their
/// tight sets united.
pub fn merge_duplicates(vrep: VRep, tol: f64) -> VRep {
    let count = vrep.vertices.len();
    let mut order: Vec<usize> = (0..count).collect();
    let key = |k: usize| vrep.vertices[k].iter().next().copied().unwrap_or(0.0);
    order.sort_by(|&a, &b| key(a).total_cmp(&key(b)));
    let mut into: Vec<usize> = (0..count).collect();
    for (pos, &a) in order.iter().enumerate() {
        if into[a] != a {
            continue;
        }
        for &b in &order[pos + 1..] {
            if key(b) - key(a) > tol {
                break;
            }
            if into[b] == b && (&vrep.vertices[a] - &vrep.vertices[b]).amax() <= tol {
                into[b] = a;
            }
        }
    }
    let mut out = VRep {
        vertices: Vec::new(),
        incidence: Vec::new(),
    };
    let mut slot = vec![usize::MAX; count];
    for k in 0..count {
        let root = into[k];
        if slot[root] == usize::MAX {
            slot[root] = out.vertices.len();
            out.vertices.push(vrep.vertices[root].clone());
            out.incidence.push(Vec::new());
        }
        out.incidence[slot[root]].extend(&vrep.incidence[k]);
    }
    for t in out.incidence.iter_mut() {
        t.sort_unstable();
        t.dedup();
    }
    out
}

/// The volume of the convex hull of full-dimensional `points`, from the
/// incidence that [`facets`] derives from the points themselves. Where the
/// points are vertices that the walk found on a thin region, the walk's own
/// tight sets can miss a row at one vertex (round-off of rows meeting at a
/// sharp apex): the lattice then halved a pyramid's volume. The polar's
/// incidence comes from the coordinates, which are accurate.
pub fn volume_of(points: &[DVector<f64>]) -> Result<f64, PolytopeError> {
    let n = points.first().map_or(0, |p| p.len());
    let on_row = facets(points)?.on_row;
    Ok(crate::geometry::lattice::Lattice::new(&on_row, n).volume(points))
}

/// A vertex lies on a row of its polytope (unit norm) for
/// [`polytope_volume`] when within this of it, relative to the polytope's
/// size: its vertices are accurate to ~1e-11 where rows meet at small
/// angles, and a vertex off a row is at least the inradius away.
pub const VOLUME_INCIDENCE_TOL: f64 = 1e-9;

/// The volume of a minimal polytope `p` with its vertices `vrep`: from the
/// incidence of the vertices on `p`'s own rows (to [`VOLUME_INCIDENCE_TOL`]),
/// when that face lattice has the diamond property; else from the walk's
/// tight sets, when theirs has it; else from the points alone
/// ([`volume_of`]). The rows are exact, the vertices nearly so: the polar
/// of the points (its tight tolerance 1e-11) dropped a vertex 1.7e-11 off a
/// quadrilateral facet of a vertex-LP piece, and the volume came out 28 %
/// short (a face of the 4-state coupled masses' `Ωv`); on a sliver whose
/// vertices come in pairs 1.5e-8 apart (a least-norm piece of a two-cart
/// system) the rows' incidence fails the diamond check and the polar of
/// the points gave 0 for a volume of 5.1e-5, where the walk's tight sets
/// give it right.
pub fn polytope_volume(p: &Polytope, vrep: &VRep) -> f64 {
    let unscaled = DVector::from_element(p.dim(), 1.0);
    let slacks = p.scaled_slacks(&vrep.vertices, &unscaled);
    let on_row: Vec<Vec<usize>> = (0..p.rows())
        .map(|i| {
            (0..vrep.vertices.len())
                .filter(|&k| slacks[(i, k)].abs() <= VOLUME_INCIDENCE_TOL)
                .collect()
        })
        .collect();
    for on_row in [on_row, vrep.on_rows(p.rows())] {
        let lattice = crate::geometry::lattice::Lattice::new(&on_row, p.dim());
        if lattice.check().is_ok() {
            return lattice.volume(&vrep.vertices);
        }
    }
    volume_of(&vrep.vertices).unwrap_or_else(|_| {
        crate::geometry::lattice::Lattice::new(&vrep.on_rows(p.rows()), p.dim())
            .volume(&vrep.vertices)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// A least-norm piece of a two-cart system's IBC cell: a sliver whose
    /// eight vertices come in pairs 1.5e-8 apart. The incidence on its rows
    /// fails the diamond check there, and the polar of the points gave a
    /// volume of 0; the walk's own tight sets give qhull's 5.1091414e-5
    /// (scipy.spatial.ConvexHull of the same vertices).
    #[test]
    fn sliver_with_paired_vertices_has_its_volume() {
        let rows = [
            [
                -0.15103805732041706,
                0.5150635403284414,
                -0.398948108364187,
                -0.7434631540956441,
            ],
            [
                -0.01752211905104527,
                0.5186090556905195,
                -0.4035274160733143,
                -0.7535935556896323,
            ],
            [
                -6.637468352467224e-13,
                -1.7901236048370248e-12,
                -2.0529355992162236e-11,
                -1.0,
            ],
            [
                0.01632133667559609,
                -0.6076261483035491,
                0.37587387669140215,
                0.699459010012661,
            ],
            [
                0.020404133517168382,
                0.035956591128081014,
                0.45341354159419417,
                0.8903409207651144,
            ],
            [
                0.07956266719886104,
                -0.20689816665955205,
                0.454031236694271,
                0.8629707797642923,
            ],
        ];
        let g = [
            1.2671603170986332,
            1.0179869401893797,
            0.999999999979325,
            -1.060326194875228,
            -0.5765738321459155,
            -0.9041222624080149,
        ];
        let p = Polytope::new(
            DMatrix::from_fn(6, 4, |i, j| rows[i][j]),
            DVector::from_row_slice(&g),
        )
        .unwrap();
        let vrep = vertices(&p).unwrap();
        let volume = polytope_volume(&p, &vrep);
        let qhull = 5.109141415778655e-05;
        assert!(
            (volume - qhull).abs() <= 1e-6 * qhull,
            "volume {volume:e}, qhull {qhull:e}"
        );
    }

    fn points<const N: usize>(rows: &[[f64; N]]) -> Vec<DVector<f64>> {
        rows.iter().map(|r| DVector::from_row_slice(r)).collect()
    }

    /// `Nearby` answers as the pass over every point would: points in
    /// clusters straddling bucket edges (multiples of NEARBY_BUCKET, where
    /// a neighbour bucket must be searched), probes at and just beyond the
    /// tolerance, and points too large for a bucket index.
    #[test]
    fn nearby_is_the_pass_over_every_point() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let tol = MERGE_TOL;
        let mut points = Vec::new();
        let mut nearby = Nearby::default();
        for k in 0..400 {
            let edge = (k % 7) as f64 * NEARBY_BUCKET;
            let x0 = match k % 5 {
                0 => 1e20 * next(),
                1 => edge + 0.5 * tol * next(),
                _ => edge + 3.0 * NEARBY_BUCKET * next(),
            };
            let p = DVector::from_vec(vec![x0, next() * 1e-8, next() * 1e-8]);
            nearby.insert(&p, points.len());
            points.push(p);
        }
        let mut hits = 0;
        for k in 0..4000 {
            let base = &points[k % points.len()];
            let scale = [0.0, 0.9, 1.0, 1.1, 5.0][k % 5] * tol;
            let w = DVector::from_fn(3, |i, _| base[i] + scale * next());
            let brute = points.iter().any(|p| within(p, &w, tol));
            assert_eq!(
                nearby.any_within(&points, &w, tol),
                brute,
                "probe {k}: {w:?}"
            );
            hits += usize::from(brute);
        }
        assert!(hits > 1000 && hits < 4000, "{hits} probes near a point");
    }

    /// IBC cells of a random 4-state system (`Ωv` scaled to `[−1, 1]⁴`):
    /// simplices, and one six-point cell, spread 3.1 along one axis and
    /// 2.3e-3 to 3.2e-5 along the narrowest — not thin by
    /// THIN_HULL_RATIO, yet the polar's walk lost vertices on them and
    /// they came out with 2 or 4 rows; dropped as cells, 6.4e-7 of `Ωv`
    /// went missing. A simplex's volume is `|det(p_k − p_0)|/n!`; qhull
    /// (scipy.spatial.ConvexHull): 6 facets (8 triangles, two pairs in one
    /// plane) and a volume of 3.1216141e-9 for the six points.
    #[test]
    fn elongated_simplices_have_all_their_facets() {
        let simplices = [
            [
                [
                    1.0,
                    0.9428022849775309,
                    -0.9816192641134712,
                    0.409920820956105,
                ],
                [
                    1.0,
                    0.9372836151528089,
                    -0.9832654434957101,
                    0.4135598779810405,
                ],
                [
                    0.8973086868315902,
                    0.8777091545472346,
                    -0.9195556036616571,
                    0.34877998471254074,
                ],
                [
                    -1.0,
                    -0.09613115499584847,
                    0.1765886469997627,
                    -0.9927184869682801,
                ],
                [-1.0, -0.09536370678702755, 0.17833152667571497, -1.0],
            ],
            [
                [
                    1.0,
                    0.7279528534916192,
                    -0.8148009554370945,
                    0.7160926131766331,
                ],
                [
                    -1.0,
                    -0.5217844793107996,
                    0.47611116121833075,
                    -0.4642882051478882,
                ],
                [1.0, 0.5173760374719756, -0.6334502016229859, 1.0],
                [
                    0.9989434572801642,
                    0.5167597536626631,
                    -0.6324599803944364,
                    1.0,
                ],
                [1.0, 0.5167193817661123, -0.6332123114662913, 1.0],
            ],
            [
                [
                    -1.0,
                    -0.9134248219810635,
                    0.9751270585901909,
                    -0.42591631626164944,
                ],
                [
                    -0.8179149736954205,
                    -0.8060587916322229,
                    0.8631428858293637,
                    -0.3084178462538044,
                ],
                [
                    -1.0,
                    -0.925401741412454,
                    0.9811137845729866,
                    -0.4186397629629685,
                ],
                [
                    1.0,
                    0.15628512993048682,
                    -0.19637167758935445,
                    0.9136947586511416,
                ],
                [
                    1.0,
                    0.18773640820127513,
                    -0.21251427838525994,
                    0.8906104677074266,
                ],
            ],
        ];
        for rows in &simplices {
            let v = points(rows);
            let hrep = facets(&v).unwrap();
            assert_eq!(hrep.f.nrows(), 5, "a 4-simplex has 5 facets");
            for on in &hrep.on_row {
                assert_eq!(on.len(), 4, "each facet holds 4 of the 5 points");
            }
            let edges = DMatrix::from_fn(4, 4, |i, j| v[i + 1][j] - v[0][j]);
            let exact = edges.determinant().abs() / 24.0;
            let volume = crate::geometry::lattice::Lattice::new(&hrep.on_row, 4).volume(&v);
            assert!(
                (volume - exact).abs() <= 1e-9 * exact,
                "volume {volume:e}, determinant {exact:e}"
            );
        }
        let v = points(&[
            [
                0.49633532281665443,
                0.5960871020645618,
                -0.6530746513273182,
                0.11251144272600856,
            ],
            [
                0.6609590274200976,
                0.6993259196114038,
                -0.7583891529820234,
                0.21391391083431596,
            ],
            [
                0.40291687441435853,
                0.5229209173394076,
                -0.5843472882998971,
                0.05814395166181254,
            ],
            [
                0.5308467021565638,
                0.6073247352516082,
                -0.6687553935097764,
                0.13603488056167146,
            ],
            [
                -1.0,
                -0.22379924437885543,
                0.23255621164222418,
                -0.8689594915580046,
            ],
            [
                -1.0,
                -0.2648482091966829,
                0.25668120840362735,
                -0.8484401184187081,
            ],
        ]);
        let hrep = facets(&v).unwrap();
        assert_eq!(hrep.f.nrows(), 6, "qhull: 6 facets");
        let volume = crate::geometry::lattice::Lattice::new(&hrep.on_row, 4).volume(&v);
        let qhull = 3.1216140976641296e-9;
        assert!(
            (volume - qhull).abs() <= 1e-9 * qhull,
            "volume {volume:e}, qhull {qhull:e}"
        );
    }

    /// An IBC cell of the quadruple tank in other units (states ×1e-3 …
    /// ×1e3): thin, and point 4 lies on the facet of points 0, 3, 5, 6 to
    /// 4e-13 (relative). The polar left it out, so that it was on three
    /// facets only — no vertex of a 4-D polytope — and the lattice volume
    /// came out 2.26e-3 for qhull's 4.42e-3 (scipy.spatial.ConvexHull of
    /// the same points).
    #[test]
    fn a_point_on_a_facet_of_a_thin_hull_is_on_it() {
        let v = points(&[
            [
                -3218.9844511580013,
                32.242673175863175,
                -0.11822147591800075,
                0.0014323922029806663,
            ],
            [-5000.0, 50.00000000000001, -0.04419259523534129, 0.0015],
            [
                -4382.718587551783,
                50.00000000000001,
                -0.05930526239037889,
                0.0015,
            ],
            [
                -5000.0,
                50.00000000000001,
                -0.061932081624629015,
                0.0012494081783427757,
            ],
            [-5000.0, 45.90347937650357, -0.08557427282184621, 0.0015],
            [
                -4379.835260617403,
                50.00000000000001,
                -0.06077408210714427,
                0.0014802483243972786,
            ],
            [
                -4376.424812006857,
                49.697863977804495,
                -0.06251142729069124,
                0.0015,
            ],
        ]);
        let sigma = DVector::from_row_slice(&[5000.0, 50.00000000000001, 0.15, 0.0015]);
        let hrep = facets_scaled(&v, &sigma).unwrap();
        assert_eq!(hrep.f.nrows(), 6, "qhull: 6 facets");
        for k in 0..v.len() {
            let on = hrep.on_row.iter().filter(|on| on.contains(&k)).count();
            assert!(on >= 4, "point {k} on {on} facets");
        }
        let lattice = crate::geometry::lattice::Lattice::new(&hrep.on_row, 4);
        assert!(lattice.check().is_ok());
        let volume = lattice.volume(&v);
        let qhull = 4.424959280720434e-3;
        assert!(
            (volume - qhull).abs() <= 1e-9 * qhull,
            "volume {volume:e}, qhull {qhull:e}"
        );
    }

    /// An IBC cell of a vehicle model, 17 points, a slab 0.03 thin in
    /// unit coordinates: the polar's walk met its wide facets again and
    /// again with tight sets that differ at the threshold, and listed 60
    /// rows, one of them 25 times with normals 1e-12 apart (its Chebyshev
    /// LP then failed); merged by their normals, 15 were left, four of
    /// them one facet of six points with normals 5e-8 apart. qhull: 11
    /// facets, volume 1.2403488e-7.
    #[test]
    fn a_facet_met_many_times_is_one_row() {
        let v = points(&[
            [
                0.9986524677896669,
                -1.0,
                0.05197969945471715,
                -0.14286414733414032,
            ],
            [
                0.9740719960583607,
                0.89357350451577,
                -0.005645441719144969,
                -0.44770880002711166,
            ],
            [
                0.990767625185191,
                -0.7102044408764971,
                0.04792800816198938,
                -0.3944411373506685,
            ],
            [
                0.9789355973024154,
                0.9661083545303226,
                -0.01368713698871568,
                -0.4501179626753561,
            ],
            [
                0.9748612645722237,
                0.8149650942487319,
                -0.002990504875517509,
                -0.44509791097375917,
            ],
            [
                0.9740769117095102,
                0.8679027588446877,
                -0.004404454003969547,
                -0.5,
            ],
            [
                0.9939857662645806,
                -1.0,
                0.05740717789093861,
                -0.38481590704143065,
            ],
            [
                0.9907764405509811,
                -0.7562404605178783,
                0.05015350389016422,
                -0.48821631395842024,
            ],
            [1.0, -1.0, 0.0513929441555197, -0.3848159070416196],
            [
                1.0,
                0.9036567333339263,
                -0.032015239491729124,
                -0.448043703018131,
            ],
            [
                0.97894028647946,
                0.941620312672274,
                -0.012503324118468348,
                -0.5,
            ],
            [
                0.9748664256608471,
                0.788012613430549,
                -0.0016875548943501729,
                -0.5,
            ],
            [
                0.987076332033966,
                -0.40145831241242746,
                0.03830893250466349,
                -0.5,
            ],
            [
                0.9934833577648735,
                -1.0,
                0.058126842249074766,
                -0.4801201177483336,
            ],
            [1.0, -1.0, 0.05161020001394831, -0.4801201177483317],
            [1.0, 0.8781651144463065, -0.030777961523654022, -0.5],
            [1.0, -0.4014583124125267, 0.02538526453863382, -0.5],
        ]);
        // The extent of the vehicle's Ωv, as the cells are computed.
        let sigma = DVector::from_row_slice(&[1.0, 1.0, 0.2, 0.5]);
        let hrep = facets_scaled(&v, &sigma).unwrap();
        assert_eq!(hrep.f.nrows(), 11, "qhull: 11 facets");
        let p = Polytope::new(hrep.f, hrep.h).unwrap();
        assert!(p.chebyshev_ball().is_ok());
        let volume = volume_of(&v).unwrap();
        let qhull = 1.240348804269229e-7;
        assert!(
            (volume - qhull).abs() <= 1e-9 * qhull,
            "volume {volume:e}, qhull {qhull:e}"
        );
    }

    /// A thin IBC cell of a vehicle model (9 points, spread 1e-6 across,
    /// 2.8 along): its polar's walk met degenerate vertices whose tangent
    /// cones came out not pointed, and rays that leave at once, and called
    /// the bounded polar "unbounded"; the cell was dropped and the cells
    /// covered 3.4e-7 too little of `Ωv`. qhull: volume 8.9713939e-9.
    #[test]
    fn a_cell_a_millionth_thin_has_its_facets() {
        let v = points(&[
            [1.0, -1.0, 0.2530033705822174, -0.26479740179808786],
            [
                0.9986524677896669,
                -1.0,
                0.2598984972735857,
                -0.28572829466828065,
            ],
            [
                0.9740719960583607,
                0.89357350451577,
                -0.02822720859572484,
                -0.8954176000542233,
            ],
            [
                0.990767625185191,
                -0.7102044408764971,
                0.23964004080994689,
                -0.788882274701337,
            ],
            [
                0.9789355973024154,
                0.9661083545303226,
                -0.06843568494357839,
                -0.9002359253507122,
            ],
            [
                0.9748612645722237,
                0.8149650942487319,
                -0.014952524377587545,
                -0.8901958219475183,
            ],
            [
                0.9939857662645806,
                -1.0,
                0.28703588945469305,
                -0.7696318140828613,
            ],
            [1.0, -1.0, 0.25696472077759847, -0.7696318140832392],
            [
                1.0,
                0.9036567333339263,
                -0.1600761974586456,
                -0.896087406036262,
            ],
        ]);
        let hrep = facets(&v).unwrap();
        assert!(crate::geometry::lattice::Lattice::new(&hrep.on_row, 4)
            .check()
            .is_ok());
        let volume = volume_of(&v).unwrap();
        let qhull = 8.971393880477619e-9;
        assert!(
            (volume - qhull).abs() <= 1e-9 * qhull,
            "volume {volume:e}, qhull {qhull:e}"
        );
    }

    /// A face of a random 4-state system's `Ωv` in its own frame: a
    /// triangular prism whose three sides are planar to 1e-11 only. Their
    /// polar vertices, four rows within 1e-10 of meeting, came out simple,
    /// the edges toward the end facet `{0, 1, 2}` started across the gap,
    /// and that facet was never reached: four rows, an unbounded "hull"
    /// (the vertex LP over the face then found no piece). Independent
    /// check: the prism's volume as three tetrahedra `0123`, `1234`, `2345`.
    #[test]
    fn a_prism_with_nearly_planar_sides_has_both_ends() {
        let v = points(&[
            [
                -0.9971153057715515,
                -0.02453094075723783,
                -0.9999999999997726,
            ],
            [-0.9957914161510352, -0.976954570841615, 0.5171138327243625],
            [-1.0000000000000002, 0.9970304550317675, 0.48209758349474896],
            [0.998269217656029, -0.02156073426789895, -0.9994742475810767],
            [0.9996973505929911, -0.9739842091633513, 0.5176396125939959],
            [0.994940153673569, 0.9999999999999254, 0.4826232187705841],
        ]);
        let hrep = facets(&v).unwrap();
        assert_eq!(hrep.f.nrows(), 5, "two ends and three sides");
        for k in 0..v.len() {
            let on = hrep.on_row.iter().filter(|on| on.contains(&k)).count();
            assert_eq!(on, 3, "point {k} on {on} facets");
            for i in 0..hrep.f.nrows() {
                assert!(hrep.h[i] - hrep.f.row(i).dot(&v[k].transpose()) >= -1e-12);
            }
        }
        let tetra = |a: usize, b: usize, c: usize, d: usize| {
            let m = DMatrix::from_columns(&[&v[b] - &v[a], &v[c] - &v[a], &v[d] - &v[a]]);
            m.determinant().abs() / 6.0
        };
        let prism = tetra(0, 1, 2, 3) + tetra(1, 2, 3, 4) + tetra(2, 3, 4, 5);
        let volume = volume_of(&v).unwrap();
        assert!(
            (volume - prism).abs() <= 1e-9 * prism,
            "volume {volume:e}, as three tetrahedra {prism:e}"
        );
    }
}
