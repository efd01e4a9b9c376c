//! The composed regulation law (9), `κ(θ) = c·w(ρ/c) − K(θ − ρ)`, over the
//! common refinement of the IBC pieces and the vertex-LP pieces (DESIGN.md
//! §2).
//!
//! On an IBC piece `c = γ'θ + γ₀` and `ρ = Rθ + r` are affine and
//! `ρ/c = y₀ + T s` lies on the cell's face of `Ωv`, `s = S(ρ/c − y₀)`. A
//! vertex piece `{H s ≤ h}` with `w = W s + w₀` then reads, multiplied by
//! `c > 0`, `H S(ρ − y₀c) ≤ h·c` — linear in `θ` — and
//! `c·w = W S(ρ − y₀c) + w₀c` is affine: so is `κ` on their intersection.

use super::ibc::{IbcPartition, IbcPiece};
use super::mpqp::Piece;
use super::vertex::{FaceLaw, VertexLp};
use super::{ExplicitError, Progress};
use crate::geometry::hull;
use crate::geometry::polytope::{from_rows, Polytope};
use crate::sets::design::Design;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::collections::HashMap;

/// An intersection thinner than this (Chebyshev radius relative to its IBC
/// piece's) is a shared boundary, not a region.
pub const REGION_THIN_TOL: f64 = 1e-9;
/// A vertex-LP row holds at a vertex of an IBC piece when its slack is
/// above `−VERTEX_SLACK_TOL` relative to the row's size there,
/// `‖f‖·max‖v‖∞ + |g|` (vertices are accurate to ~1e-12 of that). Not
/// relative to `‖f‖` alone: in other units (states ×1000) the vertices'
/// round-off grows with them, and a row tight along a facet of the piece
/// then read as violated at all its vertices — an intersection of 31 % of
/// the piece was dropped as empty (four_state).
pub const VERTEX_SLACK_TOL: f64 = 1e-10;
/// The regions of an IBC piece must add up to its volume to this, relative
/// to `vol(Ωv)`: a vertex-LP boundary within `VERTEX_SLACK_TOL` of a
/// piece's vertex leaves a sliver that thin out (seen: 1e-13 of a piece of
/// 1.4e-7 on the triple integrator); a point there is located in the
/// neighbour region, whose law is the same to that distance (κ is
/// continuous).
pub const REFINE_VOLUME_TOL: f64 = 1e-9;

/// One region of the explicit law: `c = c_law'θ + c_offset`,
/// `ρ = rho_law θ + rho_offset`, `w(y) = w_law y + w_offset` for
/// `y = ρ/c` on the face, and `κ = kappa_law θ + kappa_offset` — exact in
/// exact arithmetic, but its coefficients carry the steep slopes of thin
/// cells (`c` going from 0 to 1 across 3e-6 where `Ωo` touches `∂Ωv`); at
/// such a vertex it left `U` by 4e-7, so `κ` is evaluated by
/// [`Region::kappa`] and the affine form serves reports and merging.
#[derive(Debug, Clone)]
pub struct Region {
    /// The IBC piece it refines.
    pub ibc_piece: usize,
    pub region: Polytope,
    pub c_law: DVector<f64>,
    pub c_offset: f64,
    pub rho_law: DMatrix<f64>,
    pub rho_offset: DVector<f64>,
    pub w_law: DMatrix<f64>,
    pub w_offset: DVector<f64>,
    pub kappa_law: DMatrix<f64>,
    pub kappa_offset: DVector<f64>,
    pub volume: f64,
}

/// What evaluating `κ` in its convex-combination form needs besides the
/// region: `K` and both sets.
#[derive(Debug, Clone, Copy)]
pub struct Sets<'a> {
    pub k: &'a DMatrix<f64>,
    pub fv: &'a DMatrix<f64>,
    pub fo: &'a DMatrix<f64>,
}

/// `c` at or below this is 0 and at or above `1 − C_END` is 1: the parts
/// of the convex combination that vanish there are left out (as online).
pub const C_END: f64 = 1e-12;

impl<'a> Sets<'a> {
    /// `K`, `Fv` and `Fo` of a design.
    pub fn of(d: &'a Design) -> Sets<'a> {
        Sets {
            k: &d.lqr.k,
            fv: d.outer.f(),
            fo: d.inner.f(),
        }
    }
}

impl Region {
    pub fn c(&self, theta: &DVector<f64>) -> f64 {
        self.c_law.dot(theta) + self.c_offset
    }
    pub fn rho(&self, theta: &DVector<f64>) -> DVector<f64> {
        &self.rho_law * theta + &self.rho_offset
    }
    /// `κ` as the controller evaluates it, the convex combination
    /// `c·w(θv) + (1 − c)·(−K θo)` with `θv = ρ/c` pulled back onto `Ωv`
    /// and `θo = (θ − ρ)/(1 − c)` onto `Ωo` (no-ops in exact arithmetic):
    /// `w ∈ U` and `−KΩo ⊂ U` then keep `κ ∈ U` whatever the round-off,
    /// as in the online controller.
    pub fn kappa(&self, theta: &DVector<f64>, sets: Sets<'_>) -> DVector<f64> {
        let c = self.c(theta).clamp(0.0, 1.0);
        let rho = self.rho(theta);
        let onto = |f: &DMatrix<f64>, v: DVector<f64>| {
            let g = (f * &v).max().max(1.0);
            v / g
        };
        let mut kappa = DVector::zeros(self.w_offset.len());
        if c < 1.0 - C_END {
            let theta_o = onto(sets.fo, (theta - &rho) / (1.0 - c));
            kappa -= sets.k * theta_o * (1.0 - c);
        }
        if c > C_END {
            let theta_v = onto(sets.fv, &rho / c);
            kappa += (&self.w_law * theta_v + &self.w_offset) * c;
        }
        kappa
    }
}

/// The regions of `κ` over `Ωv`. `outer` is the vertex list of `Ωv` that
/// the IBC cells index, `k` the LQR gain.
pub fn compose(
    ibc: &IbcPartition,
    vertex: &VertexLp,
    k: &DMatrix<f64>,
    outer: &[DVector<f64>],
) -> Result<Vec<Region>, ExplicitError> {
    compose_with(ibc, vertex, k, outer, &super::quiet)
}

/// [`compose`], reporting the faces and pieces as they are done.
pub fn compose_with(
    ibc: &IbcPartition,
    vertex: &VertexLp,
    k: &DMatrix<f64>,
    outer: &[DVector<f64>],
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Vec<Region>, ExplicitError> {
    let total: f64 = ibc.pieces.iter().map(|p| p.volume).sum();
    // The faces of Ωv that the cells join, in order of first use; their
    // laws, then the pieces' regions, in parallel and collected in order
    // (the same regions on any number of threads).
    let mut keys: Vec<Vec<usize>> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for piece in &ibc.pieces {
        let key = &ibc.cells[piece.cell].outer;
        if !key.is_empty() && seen.insert(key.clone()) {
            keys.push(key.clone());
        }
    }
    progress(Progress::Stage {
        name: "faces of Ωv (vertex LP)",
        items: keys.len(),
    });
    let laws: Vec<Result<FaceLaw, ExplicitError>> = keys
        .par_iter()
        .map(|key| {
            let _done = Done(progress);
            let vertices: Vec<DVector<f64>> = key.iter().map(|&v| outer[v].clone()).collect();
            vertex.on_face(&vertices).map_err(|e| {
                ExplicitError::Numerical(format!(
                    "the vertex LP on the face of Ωv through vertices {key:?}: {e}"
                ))
            })
        })
        .collect();
    let mut faces: HashMap<Vec<usize>, FaceLaw> = HashMap::new();
    for (key, law) in keys.into_iter().zip(laws) {
        faces.insert(key, law?);
    }
    progress(Progress::Stage {
        name: "regions of κ",
        items: ibc.pieces.len(),
    });
    let per_piece: Vec<Result<Vec<Region>, ExplicitError>> = ibc
        .pieces
        .par_iter()
        .enumerate()
        .map(|(index, piece)| {
            let _done = Done(progress);
            piece_regions(index, piece, ibc, &faces, k, total)
        })
        .collect();
    let mut regions = Vec::new();
    for r in per_piece {
        regions.extend(r?);
    }
    Ok(regions)
}

/// Reports one item done when dropped (whichever way its work ends).
struct Done<'a>(&'a (dyn Fn(Progress) + Sync));

impl Drop for Done<'_> {
    fn drop(&mut self) {
        (self.0)(Progress::Done);
    }
}

/// The regions of IBC piece `index`: its intersections with the
/// vertex-LP pieces of its face, each with its composed law.
fn piece_regions(
    index: usize,
    piece: &IbcPiece,
    ibc: &IbcPartition,
    faces: &HashMap<Vec<usize>, FaceLaw>,
    k: &DMatrix<f64>,
    total: f64,
) -> Result<Vec<Region>, ExplicitError> {
    let cell = &ibc.cells[piece.cell];
    let (gamma, gamma0) = (&piece.c_law, piece.c_offset);
    let (r_law, r_off) = (&piece.rho_law, &piece.rho_offset);
    if cell.outer.is_empty() {
        // Ωo: c = 0, κ = −Kθ.
        return Ok(vec![Region {
            ibc_piece: index,
            region: piece.region.clone(),
            c_law: gamma.clone(),
            c_offset: gamma0,
            rho_law: r_law.clone(),
            rho_offset: r_off.clone(),
            w_law: DMatrix::zeros(k.nrows(), k.ncols()),
            w_offset: DVector::zeros(k.nrows()),
            kappa_law: -k,
            kappa_offset: DVector::zeros(k.nrows()),
            volume: piece.volume,
        }]);
    }
    let face = &faces[&cell.outer];
    let (y0, coframe) = (&face.origin, &face.coframe);
    // s·c = S(ρ − y₀c) = P θ + p (S the face's coframe).
    let sc_law = coframe * (r_law - y0 * gamma.transpose());
    let sc_off = coframe * (r_off - y0 * gamma0);
    let (_, radius) = piece.region.chebyshev_ball()?;
    let mut regions = Vec::new();
    // κ = W (sc) + w₀ c − K θ + K ρ on the piece of w.
    let push = |regions: &mut Vec<Region>, region: Polytope, volume: f64, vp: &Piece| {
        // w(y) = W S (y − y₀) + w₀.
        let w_law = &vp.law * coframe;
        let w_offset = &vp.offset - &w_law * y0;
        regions.push(Region {
            ibc_piece: index,
            region,
            c_law: gamma.clone(),
            c_offset: gamma0,
            rho_law: r_law.clone(),
            rho_offset: r_off.clone(),
            w_law,
            w_offset,
            kappa_law: &vp.law * &sc_law + &vp.offset * gamma.transpose() - k + k * r_law,
            kappa_offset: &vp.law * &sc_off + &vp.offset * gamma0 + k * r_off,
            volume,
        })
    };
    let mut covered = 0.0;
    let mut skipped = 0;
    let size = piece.vertices.iter().map(|v| v.amax()).fold(0.0, f64::max);
    for vp in &face.pieces {
        // H (sc) ≤ h c.
        let hs = vp.region.f();
        let f_extra = hs * &sc_law - vp.region.g() * gamma.transpose();
        let g_extra = vp.region.g() * gamma0 - hs * &sc_off;
        let n = piece.region.dim();
        let mut rows: Vec<(DVector<f64>, f64)> = (0..piece.region.rows())
            .map(|i| (piece.region.f().row(i).transpose(), piece.region.g()[i]))
            .collect();
        let mut empty = false;
        let mut split = false;
        for i in 0..f_extra.nrows() {
            // The row's slack at the piece's vertices decides: held at
            // all of them, it is redundant (the common case of a face
            // with one vertex-LP piece — and an LP on a sliver piece
            // would only add round-off to its volume); violated at all,
            // the intersection is empty.
            let slack = |v: &DVector<f64>| g_extra[i] - f_extra.row(i).dot(&v.transpose());
            let scale = f_extra.row(i).norm();
            let slacks: Vec<f64> = piece.vertices.iter().map(slack).collect();
            let tol = VERTEX_SLACK_TOL * (scale * size + g_extra[i].abs());
            if slacks.iter().all(|&s| s >= -tol) {
                continue;
            }
            if slacks.iter().all(|&s| s <= tol) {
                empty = true;
                break;
            }
            split = true;
            rows.push((f_extra.row(i).transpose() / scale, g_extra[i] / scale));
        }
        if empty {
            continue;
        }
        if !split {
            covered += piece.volume;
            push(&mut regions, piece.region.clone(), piece.volume, vp);
            continue;
        }
        let candidate = from_rows(n, &rows);
        // Thin: a shared boundary, not a region. A Chebyshev LP that fails
        // decides nothing; the steps below have their own fallbacks.
        if let Ok((_, r)) = candidate.chebyshev_ball() {
            if r < REGION_THIN_TOL * radius {
                continue;
            }
        }
        // Where the LPs fail on an intersection (a sliver of a sliver
        // piece), it is left out: the coverage check below then says
        // whether what is left out is more than a sliver.
        let found = candidate
            .minimal()
            .and_then(|r| hull::vertices(&r).map(|v| (r, v)));
        let Ok((region, vrep)) = found else {
            skipped += 1;
            continue;
        };
        let volume = hull::polytope_volume(&region, &vrep);
        covered += volume;
        push(&mut regions, region, volume, vp);
    }
    if (covered - piece.volume).abs() > REFINE_VOLUME_TOL * total {
        return Err(ExplicitError::Numerical(format!(
            "IBC piece {index}: the vertex-LP pieces cover {covered:.12e} of {:.12e} \
             ({skipped} intersections whose LPs failed)",
            piece.volume
        )));
    }
    Ok(regions)
}

/// Two laws are the same when their coefficients agree to this, relative
/// to the largest coefficient of either.
pub const SAME_LAW_TOL: f64 = 1e-9;
/// A union of regions is convex when the volume of its hull exceeds the
/// sum of their volumes by no more than this, relative.
pub const CONVEX_UNION_TOL: f64 = 1e-9;

/// How many regions a merge of neighbours with the same affine law (`c`
/// and `κ`) would leave: greedily, a region joins a group when its law is
/// the group's and the union stays convex (its hull's volume is the sum of
/// the volumes). A report: the table keeps the unmerged regions, on which
/// `ρ` and `w` — which the runtime evaluates — are affine too.
pub fn merged_count(regions: &[Region]) -> Result<usize, ExplicitError> {
    let same = |a: &Region, b: &Region| {
        let scale = a
            .kappa_law
            .amax()
            .max(a.kappa_offset.amax())
            .max(a.c_law.amax())
            .max(a.c_offset.abs())
            .max(f64::MIN_POSITIVE);
        (&a.kappa_law - &b.kappa_law).amax() <= SAME_LAW_TOL * scale
            && (&a.kappa_offset - &b.kappa_offset).amax() <= SAME_LAW_TOL * scale
            && (&a.c_law - &b.c_law).amax() <= SAME_LAW_TOL * scale
            && (a.c_offset - b.c_offset).abs() <= SAME_LAW_TOL * scale
    };
    // Each group: a representative region, its points and volume.
    let mut groups: Vec<(usize, Vec<DVector<f64>>, f64)> = Vec::new();
    for (k, r) in regions.iter().enumerate() {
        let points = hull::vertices(&r.region)?.vertices;
        let mut joined = false;
        for (rep, group_points, volume) in groups.iter_mut() {
            if !same(&regions[*rep], r) {
                continue;
            }
            let mut union = group_points.clone();
            union.extend(points.iter().cloned());
            let total = *volume + r.volume;
            if let Ok(hull_volume) = hull::volume_of(&union) {
                if hull_volume <= total * (1.0 + CONVEX_UNION_TOL) {
                    *group_points = union;
                    *volume = total;
                    joined = true;
                    break;
                }
            }
        }
        if !joined {
            groups.push((k, points, r.volume));
        }
    }
    Ok(groups.len())
}
