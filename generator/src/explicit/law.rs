//! The composed regulation law (9), `κ(θ) = c·w(ρ/c) − K(θ − ρ)`, over the
//! common refinement of the IBC pieces and the vertex-LP pieces (DESIGN.md
//! §2).
//!
//! On an IBC piece `c = γ'δ + γ₀` and `ρ = Rδ + r` are affine in
//! `δ = θ − θ̄` (centred at the piece's centre `θ̄`, [`crate::geometry::affine`]) and
//! `ρ/c = y₀ + T s` lies on the cell's face of `Ωv`, `s = S(ρ/c − y₀)`. A
//! vertex piece `{H s ≤ h}` with `w = W s + w₀` then reads, multiplied by
//! `c > 0`, `H S(ρ − y₀c) ≤ h·c` — linear in `θ` — and
//! `c·w = W S(ρ − y₀c) + w₀c` is affine: so is `κ` on their intersection.

use super::ibc::{IbcPartition, IbcPiece};
use super::mpqp::Piece;
use super::vertex::{FaceLaw, VertexLp};
use super::{ExplicitError, Progress};
use crate::geometry::clip::VertexPolytope;
use crate::geometry::hull;
use crate::geometry::lattice::Lattice;
use crate::geometry::polytope::{from_rows, Polytope};
use crate::sets::design::{to_matrix, Design};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::collections::HashMap;

/// An intersection thinner than this (Chebyshev radius relative to its IBC
/// piece's) is a shared boundary, not a region.
pub const REGION_THIN_TOL: f64 = 1e-9;
/// A vertex-LP row `H(sc) ≤ hc` holds at a vertex of an IBC piece when its
/// slack, in the lifted coordinates `(c, s·c)` (dimensionless), is above
/// `−VERTEX_SLACK_TOL` relative to the row's size there, `|h| + ‖H‖₁·max‖sc‖∞`;
/// within it of 0 the vertex is on the row. The vertex-LP pieces' rows
/// pass through the face's vertices only to ~3e-10 of that (seen: 2.2e-10
/// and −2.0e-10 at one vertex of the triple integrator, from two pieces
/// meeting there): at 1e-10 the vertex was inside one piece and on the
/// other, and 8 % of the cell went missing in other units.
pub const VERTEX_SLACK_TOL: f64 = 1e-9;
/// The regions of an IBC piece must add up to its volume to this, relative
/// to `vol(Ωv)`: a vertex-LP boundary within `VERTEX_SLACK_TOL` of a
/// piece's vertex leaves a sliver that thin out (seen: 1e-13 of a piece of
/// 1.4e-7 on the triple integrator); a point there is located in the
/// neighbour region, whose law is the same to that distance (κ is
/// continuous).
pub const REFINE_VOLUME_TOL: f64 = 1e-9;

/// One region of the explicit law, in `δ = θ − centre`: `c = c_law'δ + c_offset`,
/// `ρ = rho_law δ + rho_offset`, `w(y) = w_law y + w_offset` for
/// `y = ρ/c` on the face, and `κ = kappa_law δ + kappa_offset` — exact in
/// exact arithmetic, and composed by the runtime's own arithmetic
/// ([`ibt_runtime::table::composed_kappa`]), as loading composes it. Where
/// the laws satisfy the IBC LP's rows at every vertex ([`choose_forms`])
/// the controller evaluates `κ` by it; elsewhere — the thin cells (`c`
/// going from 0 to 1 across 3e-6 where `Ωo` touches `∂Ωv`), whose steep
/// laws miss those rows by 1e-9 at some vertex, where the affine form
/// left `U` by 1e-9 — as the convex combination ([`Region::kappa`]).
#[derive(Debug, Clone)]
pub struct Region {
    /// The IBC piece it refines.
    pub ibc_piece: usize,
    pub region: Polytope,
    /// The region's vertices (computed by cutting, never from its rows).
    pub vertices: Vec<DVector<f64>>,
    /// Where the laws in `θ` are centred: its IBC piece's centre.
    pub centre: DVector<f64>,
    pub c_law: DVector<f64>,
    pub c_offset: f64,
    pub rho_law: DMatrix<f64>,
    pub rho_offset: DVector<f64>,
    pub w_law: DMatrix<f64>,
    pub w_offset: DVector<f64>,
    pub kappa_law: DMatrix<f64>,
    pub kappa_offset: DVector<f64>,
    /// `κ` by `kappa_law` ([`choose_forms`]).
    pub affine: bool,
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
pub use ibt_runtime::table::C_END;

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
        self.c_law.dot(&(theta - &self.centre)) + self.c_offset
    }
    pub fn rho(&self, theta: &DVector<f64>) -> DVector<f64> {
        &self.rho_law * (theta - &self.centre) + &self.rho_offset
    }
    /// `κ` as the controller evaluates it, the convex combination
    /// `c·w(θv) + (1 − c)·(−K θo)` with `θv = ρ/c` pulled back onto `Ωv`
    /// and `θo = (θ − ρ)/(1 − c)` onto `Ωo` (no-ops in exact arithmetic):
    /// `w ∈ U` and `−KΩo ⊂ U` then keep `κ ∈ U` whatever the round-off,
    /// as in the online controller. At the ends `ρ` is exact, as online:
    /// `c = 1` leaves `θ − ρ ∈ 0·Ωo`, so `ρ = θ`, and `c = 0` leaves `ρ = 0`
    /// (a steep least-norm law read `ρ` 1e-10 off `θ` at a vertex of `Ωv`
    /// where its neighbour read it exactly: a jump of 4.9e-9 in `κ`).
    ///
    /// On a region marked [`Region::affine`], the composed law instead
    /// (the runtime's [`ibt_runtime::table::Region::affine_kappa`], each
    /// product summed in the same order: the same bits).
    pub fn kappa(&self, theta: &DVector<f64>, sets: Sets<'_>) -> DVector<f64> {
        let c = self.c(theta).clamp(0.0, 1.0);
        if self.affine {
            // Rows of the laws as slices: columns of their transposes.
            let (law, w, k) = (
                self.kappa_law.transpose(),
                self.w_law.transpose(),
                sets.k.transpose(),
            );
            return DVector::from_fn(self.kappa_offset.len(), |j, _| {
                ibt_runtime::table::affine_kappa_entry(
                    (theta.as_slice(), c),
                    (
                        law.column(j).as_slice(),
                        self.kappa_offset[j],
                        self.centre.as_slice(),
                    ),
                    (w.column(j).as_slice(), self.w_offset[j]),
                    k.column(j).as_slice(),
                )
            });
        }
        let rho = if c >= 1.0 - C_END {
            theta.clone()
        } else if c <= C_END {
            DVector::zeros(theta.len())
        } else {
            self.rho(theta)
        };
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

/// The excess of the IBC LP's rows (10) by a region's laws, `Fv ρ ≤ c·1`
/// and `Fo(θ − ρ) ≤ (1 − c)·1` (in units of the sets), allowed at its
/// vertices for `κ` to be evaluated by its composed affine law.
pub const AFFINE_TOL: f64 = 1e-12;

/// Marks the regions whose `κ` the controller evaluates by the composed
/// affine law ([`Region::affine`]): those whose laws satisfy the IBC LP's
/// rows at every vertex to [`AFFINE_TOL`]. The rows' excess is a maximum
/// of affine functions of `θ` on a region, so its largest value there is
/// at a vertex: the convex combination's pulls of `θv = ρ/c` onto `Ωv` and
/// of `θo = (θ − ρ)/(1 − c)` onto `Ωo` then move `c·θv` and `(1 − c)·θo`
/// by at most that excess, and the two forms of `κ` agree to it times the
/// laws' size (`|Kθo|`, `|W θv|`: `max|gu|` or less). Where the steep laws
/// of thin cells miss the rows (by 1e-9 at a vertex of the needle of
/// `tests/tests/explicit.rs`), only the pulls keep `κ ∈ U`: the region keeps
/// the convex combination.
pub fn choose_forms(regions: &mut [Region], sets: Sets<'_>) {
    regions.par_iter_mut().for_each(|r| {
        r.affine = r.vertices.iter().all(|v| {
            let (c, rho) = (r.c(v), r.rho(v));
            let outer = (sets.fv * &rho).add_scalar(-c).max();
            let inner = (sets.fo * (v - &rho)).add_scalar(c - 1.0).max();
            outer.max(inner) <= AFFINE_TOL
        });
    });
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
    // The extent of Ωv per coordinate: the cuts' incidences and facets are
    // judged in coordinates scaled by it, as the cells' are, so that they do
    // not depend on the units of each coordinate.
    let sigma = hull::extent(outer);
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
            piece_regions(index, piece, ibc, &faces, k, total, &sigma)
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

/// `κ`'s affine law on a region of IBC `piece` whose face law is
/// `w(y) = w_law y + w_offset`, `k` the LQR gain: by the runtime's
/// arithmetic ([`ibt_runtime::table::composed_kappa`]), the bits the
/// loaded table holds.
fn composed(
    k: &DMatrix<f64>,
    piece: &IbcPiece,
    w_law: &DMatrix<f64>,
    w_offset: &DVector<f64>,
) -> (DMatrix<f64>, DVector<f64>) {
    let (law, offset) = ibt_runtime::table::composed_kappa(
        &to_matrix(k),
        piece.centre.as_slice(),
        (piece.c_law.as_slice(), piece.c_offset),
        (&to_matrix(&piece.rho_law), piece.rho_offset.as_slice()),
        (&to_matrix(w_law), w_offset.as_slice()),
    );
    (
        DMatrix::from_row_slice(k.nrows(), k.ncols(), law.data()),
        DVector::from_vec(offset),
    )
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
    sigma: &DVector<f64>,
) -> Result<Vec<Region>, ExplicitError> {
    let cell = &ibc.cells[piece.cell];
    let (gamma, gamma0) = (&piece.c_law, piece.c_offset);
    let (r_law, r_off) = (&piece.rho_law, &piece.rho_offset);
    if cell.outer.is_empty() {
        // Ωo: c = 0, κ = −Kθ.
        let (w_law, w_offset) = (
            DMatrix::zeros(k.nrows(), k.ncols()),
            DVector::zeros(k.nrows()),
        );
        let (kappa_law, kappa_offset) = composed(k, piece, &w_law, &w_offset);
        return Ok(vec![Region {
            ibc_piece: index,
            region: piece.region.clone(),
            vertices: piece.vertices.clone(),
            centre: piece.centre.clone(),
            c_law: gamma.clone(),
            c_offset: gamma0,
            rho_law: r_law.clone(),
            rho_offset: r_off.clone(),
            w_law,
            w_offset,
            kappa_law,
            kappa_offset,
            affine: false,
            volume: piece.volume,
        }]);
    }
    let face = &faces[&cell.outer];
    let (y0, coframe) = (&face.origin, &face.coframe);
    let (_, radius) = piece.region.chebyshev_ball()?;
    let mut regions = Vec::new();
    // κ = c·w(ρ/c) − K(θ − ρ) on the piece of w.
    let push = |regions: &mut Vec<Region>,
                region: Polytope,
                vertices: Vec<DVector<f64>>,
                volume: f64,
                vp: &Piece| {
        // w(y) = W S (y − y₀) + w₀.
        let w_law = &vp.law * coframe;
        let w_offset = &vp.offset - &w_law * y0;
        let (kappa_law, kappa_offset) = composed(k, piece, &w_law, &w_offset);
        regions.push(Region {
            ibc_piece: index,
            region,
            vertices,
            centre: piece.centre.clone(),
            c_law: gamma.clone(),
            c_offset: gamma0,
            rho_law: r_law.clone(),
            rho_offset: r_off.clone(),
            w_law,
            w_offset,
            kappa_law,
            kappa_offset,
            affine: false,
            volume,
        })
    };
    let mut covered = 0.0;
    let mut skipped = 0;
    let n = piece.region.dim();
    // The piece's vertices lifted to `(θ, c, s·c)`: exact at the cell's own
    // vertices (c = 0 and ρ = 0 at those of Ωo, c = 1 and ρ = θ at those of
    // Ωv), from the laws elsewhere. A vertex-LP row `H(sc) ≤ hc` is affine
    // along every edge in these coordinates, so its slacks at cut vertices
    // come by interpolation, never through `c`'s slope of 1e6 on a sliver
    // (the row as a plane in θ misses the cell's face of Ωo by 1e-10 there).
    let lifted: Vec<DVector<f64>> = piece
        .vertices
        .iter()
        .map(|v| {
            let (c, rho) = match cell.vertices.iter().position(|u| u == v) {
                Some(j) if j < cell.inner.len() => (0.0, DVector::zeros(n)),
                Some(_) => (1.0, v.clone()),
                None => (piece.c(v), piece.rho(v)),
            };
            let sc = coframe * (rho - y0 * c);
            let mut x = DVector::zeros(n + 1 + sc.len());
            x.rows_mut(0, n).copy_from(v);
            x[n] = c;
            x.rows_mut(n + 1, sc.len()).copy_from(&sc);
            x
        })
        .collect();
    let sc_size = lifted
        .iter()
        .map(|x| x.rows(n + 1, x.len() - n - 1).amax())
        .fold(0.0, f64::max);
    for vp in &face.pieces {
        // The slack of row i of H(sc) ≤ hc at a lifted point.
        let (hs, hh) = (vp.region.f(), vp.region.g());
        let slack = |i: usize, x: &DVector<f64>| {
            hh[i] * x[n] - hs.row(i).dot(&x.rows(n + 1, x.len() - n - 1).transpose())
        };
        let tol = |i: usize| VERTEX_SLACK_TOL * (hh[i].abs() + hs.row(i).abs().sum() * sc_size);
        // The row's slack at the piece's vertices decides: held at all of
        // them, it is redundant (the common case of a face with one
        // vertex-LP piece); violated at all, the intersection is empty.
        let mut splits = Vec::new();
        let mut empty = false;
        for i in 0..hs.nrows() {
            let slacks: Vec<f64> = lifted.iter().map(|x| slack(i, x)).collect();
            if slacks.iter().all(|&s| s >= -tol(i)) {
                continue;
            }
            if slacks.iter().all(|&s| s <= tol(i)) {
                empty = true;
                break;
            }
            splits.push(i);
        }
        if empty {
            continue;
        }
        if splits.is_empty() {
            covered += piece.volume;
            push(
                &mut regions,
                piece.region.clone(),
                piece.vertices.clone(),
                piece.volume,
                vp,
            );
            continue;
        }
        // The region's vertices by cutting the piece's vertex list
        // ([`crate::geometry::clip`]), its rows through them. Where that
        // fails (a sliver of a sliver piece), it is left out: the
        // coverage check below says whether that is more than a sliver.
        let rows = piece.region.rows();
        let mut cut = VertexPolytope {
            vertices: lifted.clone(),
            rows: piece_incidence(piece, sigma),
        };
        for &i in &splits {
            let slacks: Vec<f64> = cut.vertices.iter().map(|x| slack(i, x)).collect();
            cut = cut.cut(&slacks, tol(i), rows + i).merged(CUT_MERGE_TOL);
        }
        let vertices: Vec<DVector<f64>> = cut
            .vertices
            .iter()
            .map(|x| x.rows(0, n).into_owned())
            .collect();
        let inside = |id: usize| {
            // The vertex deepest inside row `id`, to orient a fitted row.
            let i = id - rows;
            let k = (0..cut.vertices.len())
                .max_by(|&a, &b| slack(i, &cut.vertices[a]).total_cmp(&slack(i, &cut.vertices[b])))
                .unwrap_or(0);
            vertices[k].clone()
        };
        let Some((region, on_row)) = facets_through(piece, &vertices, &cut.rows, inside, sigma)
        else {
            skipped += 1;
            continue;
        };
        // Thin: a shared boundary, not a region.
        match region.chebyshev_ball() {
            Ok((_, r)) if r < REGION_THIN_TOL * radius => continue,
            Ok(_) => {}
            Err(_) => {
                skipped += 1;
                continue;
            }
        }
        let volume = cut_volume(&region, &vertices, &on_row);
        covered += volume;
        push(&mut regions, region, vertices, volume, vp);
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

/// The volume of a cut region from the cut's incidence (`on_row`: per
/// row of `region`, the vertices on it) when its face lattice is thin (the
/// diamond property, [`Lattice::check`]), else by
/// [`hull::polytope_volume`], from the incidence of the vertices on the
/// rows themselves. A cut through a pyramid's apex (four rows meeting at a
/// vertex of an IBC piece of a random 3-state system) left a vertex off
/// one of its facets: the lattice's volume came out 20 % short
/// (1.097e-5 for 1.372e-5, the hull of the same vertices), and the piece
/// failed its coverage check.
fn cut_volume(region: &Polytope, vertices: &[DVector<f64>], on_row: &[Vec<usize>]) -> f64 {
    let n = region.dim();
    let lattice = Lattice::new(on_row, n);
    if lattice.check().is_ok() {
        return lattice.volume(vertices);
    }
    let mut incidence = vec![Vec::new(); vertices.len()];
    for (i, on) in on_row.iter().enumerate() {
        for &k in on {
            incidence[k].push(i);
        }
    }
    let vrep = hull::VRep {
        vertices: vertices.to_vec(),
        incidence,
    };
    hull::polytope_volume(region, &vrep)
}

/// A vertex of an IBC piece lies on one of its rows (unit norm) when
/// within this of it, relative to the piece's size: the rows are fitted to
/// the vertices (residuals ~1e-16), and a vertex off a row is at least the
/// piece's inradius (≥ 1e-7 on the thinnest cells) away.
pub const INCIDENCE_TOL: f64 = 1e-10;

/// Points of a cut closer than this, relative to the spread of the
/// vertices in each coordinate, are one vertex ([`VertexPolytope::merged`]):
/// the vertex-LP pieces' rows are accurate to ~1e-10 on their face.
pub const CUT_MERGE_TOL: f64 = 1e-9;

/// Per vertex of the piece, the rows of its region it lies on (distances
/// in coordinates scaled by `σ`, the extent of Ωv).
fn piece_incidence(piece: &IbcPiece, sigma: &DVector<f64>) -> Vec<Vec<usize>> {
    let slacks = piece.region.scaled_slacks(&piece.vertices, sigma);
    (0..piece.vertices.len())
        .map(|k| {
            (0..slacks.nrows())
                .filter(|&i| slacks[(i, k)].abs() <= INCIDENCE_TOL)
                .collect()
        })
        .collect()
}

/// The facets of a cut piece, from its `vertices` and the rows each lies
/// on (`incidence`): a row is a facet when its vertices span `n − 1`
/// dimensions. The piece's own rows are kept as they are (fitted to the
/// cell's exact vertices); a cut's row is fitted through its vertices,
/// oriented away from `inside(row)`. With the rows through each facet's
/// vertices (`on_row`).
fn facets_through(
    piece: &IbcPiece,
    vertices: &[DVector<f64>],
    incidence: &[Vec<usize>],
    inside: impl Fn(usize) -> DVector<f64>,
    sigma: &DVector<f64>,
) -> Option<(Polytope, Vec<Vec<usize>>)> {
    let n = piece.region.dim();
    let mut ids: Vec<usize> = incidence.iter().flatten().copied().collect();
    ids.sort_unstable();
    ids.dedup();
    let mut rows = Vec::new();
    let mut on_row = Vec::new();
    for id in ids {
        let on: Vec<usize> = (0..vertices.len())
            .filter(|&k| incidence[k].contains(&id))
            .collect();
        let points: Vec<DVector<f64>> = on.iter().map(|&k| vertices[k].clone()).collect();
        let Some((mut a, mut b)) = plane_through(&points, sigma) else {
            continue; // fewer than n − 1 dimensions: not a facet
        };
        if id < piece.region.rows() {
            (a, b) = (piece.region.f().row(id).transpose(), piece.region.g()[id]);
        } else if a.dot(&inside(id)) > b {
            (a, b) = (-a, -b);
        }
        rows.push((a, b));
        on_row.push(on);
    }
    if rows.len() <= n {
        return None;
    }
    Some((from_rows(n, &rows), on_row))
}

/// The hyperplane `a'x = b` (`‖a‖ = 1`) through `points` in the least-
/// squares sense in coordinates scaled by `σ` (unit-free), if they span
/// `n − 1` dimensions: at least `n` of them, their centred `(n−1)`-th
/// singular value above [`FACET_RANK_TOL`] of the first (with `n = 1`
/// any point is a facet). Oriented arbitrarily: callers orient it.
pub(super) fn plane_through(
    points: &[DVector<f64>],
    sigma: &DVector<f64>,
) -> Option<(DVector<f64>, f64)> {
    let n = sigma.len();
    if points.len() < n || n == 0 {
        return None;
    }
    let scaled: Vec<DVector<f64>> = points.iter().map(|p| p.component_div(sigma)).collect();
    let mean = scaled.iter().fold(DVector::zeros(n), |s, p| s + p) / scaled.len() as f64;
    let centred = DMatrix::from_fn(scaled.len(), n, |k, j| scaled[k][j] - mean[j]);
    let svd = centred.svd(false, true);
    let v_t = svd.v_t?;
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let sv = |k: usize| svd.singular_values[order[k]];
    if order.len() < n || (n > 1 && sv(n - 2) <= FACET_RANK_TOL * sv(0)) {
        return None;
    }
    // â'x̂ = â'm̂ in scaled coordinates is (â ⊘ σ)'x = â'm̂.
    let a_hat = v_t.row(order[n - 1]).transpose();
    let a = a_hat.component_div(sigma);
    let norm = a.norm();
    Some((a / norm, a_hat.dot(&mean) / norm))
}

/// The vertices of a facet span `n − 1` dimensions when their `(n−1)`-th
/// singular value (centred) is above this, relative to the first: the
/// facets of the thinnest cells are triangles 4e-6 by 3e-3.
pub const FACET_RANK_TOL: f64 = 1e-10;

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
///
/// Judged in units of the problem, so that the count does not depend on
/// the user's: `θ ⊘ σ` (`σ` the extent of `Ωv`) and `κ_j / e_j` (`e` a
/// size per input, [`super::vertex::VertexLp::input_scale`]). In raw coefficients a law's slopes in different
/// units were weighed against each other (the triple integrator gave 1,118
/// in its own units and 1,170 in others).
pub fn merged_count(
    regions: &[Region],
    sigma: &DVector<f64>,
    input_extent: &DVector<f64>,
) -> Result<usize, ExplicitError> {
    // A region's laws in those units: c and κ against θ ⊘ σ, at its centre.
    let unit_laws = |r: &Region| {
        let c_law = r.c_law.component_mul(sigma);
        let kappa_law = DMatrix::from_fn(r.kappa_law.nrows(), r.kappa_law.ncols(), |i, j| {
            r.kappa_law[(i, j)] * sigma[j] / input_extent[i]
        });
        let kappa_offset = r.kappa_offset.component_div(input_extent);
        (c_law, kappa_law, kappa_offset)
    };
    let laws: Vec<(DVector<f64>, DMatrix<f64>, DVector<f64>)> =
        regions.iter().map(unit_laws).collect();
    let same = |a: usize, b: usize| {
        let ((ac, ak, ako), (bc, bk, bko)) = (&laws[a], &laws[b]);
        let (ra, rb) = (&regions[a], &regions[b]);
        let scale = ak
            .amax()
            .max(ako.amax())
            .max(ac.amax())
            .max(ra.c_offset.abs())
            .max(f64::MIN_POSITIVE);
        let close = |x: &[f64], y: &[f64]| {
            x.iter()
                .zip(y)
                .all(|(p, q)| (p - q).abs() <= SAME_LAW_TOL * scale)
        };
        // The slopes first, without allocating: most pairs differ there.
        if !close(ac.as_slice(), bc.as_slice()) || !close(ak.as_slice(), bk.as_slice()) {
            return false;
        }
        // The offsets are values at each region's own centre: b's laws
        // are compared at a's.
        let shift = (&ra.centre - &rb.centre).component_div(sigma);
        let b_kappa = bk * &shift + bko;
        let b_c = bc.dot(&shift) + rb.c_offset;
        close(ako.as_slice(), b_kappa.as_slice())
            && (ra.c_offset - b_c).abs() <= SAME_LAW_TOL * scale
    };
    let scaled = |r: &Region| -> Vec<DVector<f64>> {
        r.vertices.iter().map(|v| v.component_div(sigma)).collect()
    };
    let unit = sigma.iter().product::<f64>();
    // Each group: a representative region, its points and volume (scaled).
    let mut groups: Vec<(usize, Vec<DVector<f64>>, f64)> = Vec::new();
    for (k, r) in regions.iter().enumerate() {
        let points = scaled(r);
        let volume = r.volume / unit;
        let mut joined = false;
        for (rep, group_points, group_volume) in groups.iter_mut() {
            if !same(*rep, k) {
                continue;
            }
            let mut union = group_points.clone();
            union.extend(points.iter().cloned());
            let total = *group_volume + volume;
            if let Ok(hull_volume) = hull::volume_of(&union) {
                if hull_volume <= total * (1.0 + CONVEX_UNION_TOL) {
                    *group_points = union;
                    *group_volume = total;
                    joined = true;
                    break;
                }
            }
        }
        if !joined {
            groups.push((k, points, volume));
        }
    }
    Ok(groups.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square pyramid (base `[0, 1]²`, apex `(½, ½, 1)`, volume 1/3)
    /// whose incidence leaves the apex off one side, as the cut through the
    /// apex of `r31_115`'s piece did: the lattice of that incidence gives
    /// another volume, [`cut_volume`] the pyramid's — and with the full
    /// incidence the lattice's own.
    #[test]
    fn a_cut_missing_an_incidence_keeps_its_volume() {
        let p = |x: f64, y: f64, z: f64| DVector::from_vec(vec![x, y, z]);
        let vertices = vec![
            p(0.0, 0.0, 0.0),
            p(1.0, 0.0, 0.0),
            p(1.0, 1.0, 0.0),
            p(0.0, 1.0, 0.0),
            p(0.5, 0.5, 1.0),
        ];
        let row = |a: [f64; 3], b: f64| {
            let a = DVector::from_vec(a.to_vec());
            let norm = a.norm();
            (a / norm, b / norm)
        };
        let region = from_rows(
            3,
            &[
                row([0.0, 0.0, -1.0], 0.0),
                row([0.0, -2.0, 1.0], 0.0),
                row([2.0, 0.0, 1.0], 2.0),
                row([0.0, 2.0, 1.0], 2.0),
                row([-2.0, 0.0, 1.0], 0.0),
            ],
        );
        let full = vec![
            vec![0, 1, 2, 3],
            vec![0, 1, 4],
            vec![1, 2, 4],
            vec![2, 3, 4],
            vec![0, 3, 4],
        ];
        let mut short = full.clone();
        short[1] = vec![0, 1];
        let third = 1.0 / 3.0;
        assert!((Lattice::new(&full, 3).volume(&vertices) - third).abs() < 1e-14);
        let lattice_short = Lattice::new(&short, 3).volume(&vertices);
        assert!(
            (lattice_short - third).abs() > 1e-3,
            "the short incidence's lattice gives {lattice_short}"
        );
        for on_row in [&full, &short] {
            let v = cut_volume(&region, &vertices, on_row);
            assert!((v - third).abs() < 1e-14, "cut volume {v}");
        }
    }
}
