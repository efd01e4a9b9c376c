//! Checks that the explicit law is right, on what the controller uses (the
//! regions and their affine laws), issue 9 item 6:
//!
//! - the regions' volumes add up to `vol(Ωv)`;
//! - each region's vertices (computed by cutting, [`crate::geometry::clip`])
//!   agree with its rows, which the runtime uses: the checks below run at
//!   the vertices;
//! - `c` and `κ` agree between neighbours at every shared vertex;
//! - on every region, at its vertices (enough: `κ` is affine there and the
//!   sets are convex; `c*` is convex): `κ ∈ U`, `Aθ + Bκ ∈ Ωv` and
//!   `c*(Aθ + Bκ) ≤ c(θ)` — Propositions III.2–III.3: the regulation never
//!   leaves `Ωv` and the interpolation coefficient never grows.
//!
//! `c*` is evaluated as the upper envelope of the IBC pieces' affine laws
//! (and 0): a convex piecewise-affine function is the maximum of its
//! pieces, so no point location is involved.

use super::ibc::IbcPartition;
use super::law::{Region, Sets};
use crate::geometry::boxes::BoxIndex;
use crate::sets::certificate::Certificate;
use crate::sets::design::Design;
use crate::system::System;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Volumes add up to `vol(Ωv)` to this, relative (issue 9).
pub const PARTITION_VOLUME_TOL: f64 = 1e-9;
/// Constraint excess allowed at a vertex, relative to the row's scale
/// (DESIGN.md §4: 1e-9 for closed-loop constraint satisfaction).
pub const VERTEX_EXCESS_TOL: f64 = 1e-9;

/// Two regions' laws may differ by this at a shared vertex (`c`, and `κ`
/// relative to `max|gu|`): the laws are exact to ~1e-12 on fat regions.
pub const CONTINUITY_TOL: f64 = 1e-9;
/// A vertex of one region belongs to another when it violates none of its
/// rows by more than this, as a distance in coordinates scaled by `Ωv`'s
/// extent (where `Ωv` fills `[−1, 1]ⁿ`) — sought only among the regions
/// whose bounding box it is within [`crate::geometry::boxes::BOX_MARGIN`]
/// of (the others are farther from it than that).
pub const SHARED_TOL: f64 = 1e-9;

/// The data the closed-loop checks need.
pub struct CheckData<'a> {
    pub a: &'a DMatrix<f64>,
    pub b: &'a DMatrix<f64>,
    pub fv: &'a DMatrix<f64>,
    pub fu: &'a DMatrix<f64>,
    pub gu: &'a DVector<f64>,
    pub outer_volume: f64,
    pub sets: Sets<'a>,
    /// The extent of `Ωv` per coordinate: distances are judged in
    /// coordinates scaled by it
    /// ([`crate::geometry::polytope::Polytope::scaled_violation`]), so that
    /// the tolerances do not depend on the units of each coordinate.
    pub sigma: DVector<f64>,
}

impl<'a> CheckData<'a> {
    /// The data of `sys` with its sets `d`.
    pub fn of(sys: &'a System, d: &'a Design) -> CheckData<'a> {
        CheckData {
            a: &sys.a,
            b: &sys.b,
            fv: d.outer.f(),
            fu: sys.input.f(),
            gu: sys.input.g(),
            outer_volume: d.outer_volume,
            sets: Sets::of(d),
            sigma: crate::geometry::hull::extent(&d.outer_vertices.vertices),
        }
    }
}

/// `c*(θ)` from the IBC pieces' laws: the largest of them (and 0) over
/// the pieces holding `θ` to [`SHARED_TOL`] (in coordinates scaled by `σ`,
/// the extent of `Ωv`), or over all pieces if none
/// does. The other pieces' laws only bound `c*` from below (it is convex),
/// and evaluated across the whole of `Ωv` a law of slope 1e6 is off by
/// `1e6·ε·diam Ωv ≈ 1e-9`: enough to fake an increase of `c`. At most 1:
/// `c = 1` is feasible for (10) at every `θ ∈ Ωv` (the caller's points
/// are), and on `∂Ωv` a steep law read 1 + 1e-9 from round-off of the
/// boundary point.
pub fn c_star(ibc: &IbcPartition, theta: &DVector<f64>, sigma: &DVector<f64>) -> f64 {
    c_star_and_slope(ibc, theta, sigma).0
}

/// [`c_star`], with the steepest of the laws it took, `max ‖γ ⊙ σ‖₁` (the
/// change of `c` per unit of `max|Δθ ⊘ σ|`).
fn c_star_and_slope(ibc: &IbcPartition, theta: &DVector<f64>, sigma: &DVector<f64>) -> (f64, f64) {
    c_star_among(ibc, 0..ibc.pieces.len(), theta, sigma)
}

/// [`c_star_and_slope`] with the pieces near `θ` sought among `candidates`
/// only (a superset of them: a [`BoxIndex`] query).
fn c_star_among(
    ibc: &IbcPartition,
    candidates: impl Iterator<Item = usize>,
    theta: &DVector<f64>,
    sigma: &DVector<f64>,
) -> (f64, f64) {
    let slope = |p: &super::ibc::IbcPiece| p.c_law.component_mul(sigma).abs().sum();
    let near: Vec<&super::ibc::IbcPiece> = candidates
        .map(|k| &ibc.pieces[k])
        .filter(|p| p.region.scaled_within(theta, sigma, SHARED_TOL))
        .collect();
    let pieces = if near.is_empty() {
        ibc.pieces.iter().collect()
    } else {
        near
    };
    let (c, steepest) = pieces
        .iter()
        .fold((f64::NEG_INFINITY, 0.0f64), |(c, s), p| {
            (c.max(p.c(theta)), s.max(slope(p)))
        });
    (c.clamp(0.0, 1.0), steepest)
}

/// The relative round-off of a computed next state `Aθ + Bκ` (then pulled
/// back onto `Ωv`), in coordinates scaled by `Ωv`'s extent: a few `ε`.
/// Times the steepest law there it is what `c*` at that point cannot be
/// known better than — 1e-9 at an apex of cells of slope 4e6, where the
/// next state of a neighbour's vertex lands.
pub const POINT_ROUNDOFF: f64 = 8.0 * f64::EPSILON;

/// The checks, each a named certificate (a check that cannot be completed
/// fails).
pub fn partition_checks(
    ibc: &IbcPartition,
    regions: &[Region],
    data: &CheckData<'_>,
) -> Vec<Certificate> {
    let total: f64 = regions.iter().map(|r| r.volume).sum();
    let relative = (total / data.outer_volume - 1.0).abs();
    let mut out = vec![Certificate {
        name: "regions cover Ωv (volumes)",
        excess: relative,
        ok: relative <= PARTITION_VOLUME_TOL,
        detail: Some(format!(
            "Σ vol = {total:.12e}, vol(Ωv) = {:.12e}",
            data.outer_volume
        )),
    }];
    let (excess, loose) = representation_gap(regions, &data.sigma);
    out.push(Certificate {
        name: "region vertices agree with their rows",
        excess,
        ok: excess <= REPRESENTATION_TOL && loose == 0,
        detail: Some(format!(
            "relative to the region's size; {loose} vertices or rows tight on fewer than n"
        )),
    });
    let (c, kappa) = continuity_gap(regions, data);
    out.push(Certificate {
        name: "c continuous across shared facets",
        excess: c,
        ok: c <= CONTINUITY_TOL,
        detail: None,
    });
    out.push(Certificate {
        name: "κ continuous across shared facets",
        excess: kappa,
        ok: kappa <= CONTINUITY_TOL,
        detail: Some("relative to max|gu|".into()),
    });
    let (u, x, c) = closed_loop_excess(ibc, regions, data);
    out.push(Certificate {
        name: "κ ∈ U at every region vertex",
        excess: u,
        ok: u <= VERTEX_EXCESS_TOL,
        detail: None,
    });
    out.push(Certificate {
        name: "Aθ + Bκ ∈ Ωv at every region vertex",
        excess: x,
        ok: x <= VERTEX_EXCESS_TOL,
        detail: None,
    });
    out.push(Certificate {
        name: "c does not increase (Prop. III.3)",
        excess: c,
        ok: c <= VERTEX_EXCESS_TOL,
        detail: None,
    });
    out
}

/// A region's vertices lie within this of its rows, relative to the
/// region's size (both in coordinates scaled by `Ωv`'s extent), and a row
/// holds a vertex within it: the rows are fitted through the vertices
/// (residuals ~1e-15).
pub const REPRESENTATION_TOL: f64 = 1e-10;

/// The checks at vertices stand for the H-representation that the
/// runtime uses only if the two agree (DESIGN.md §4, "Certificates"): the
/// largest excess of a row at a vertex, relative to the region's size, and
/// how many vertices are tight on fewer than `n` rows or rows on fewer than
/// `n` vertices.
fn representation_gap(regions: &[Region], sigma: &DVector<f64>) -> (f64, usize) {
    let (mut excess, mut loose) = (0.0f64, 0);
    for r in regions {
        let n = r.region.dim();
        let slacks = r.region.scaled_slacks(&r.vertices, sigma);
        excess = excess.max(slacks.max());
        let tight = slacks.map(|s| u8::from(s.abs() <= REPRESENTATION_TOL) as usize);
        loose += tight.column_sum().iter().filter(|&&t| t < n).count();
        loose += tight.row_sum().iter().filter(|&&t| t < n).count();
    }
    (excess, loose)
}

/// The largest excesses over all region vertices: of `Fu κ ≤ gu`
/// (relative to `gu`), of `Fv(Aθ + Bκ) ≤ 1`, and of `c*(Aθ + Bκ) − c(θ)`
/// beyond what the next state's round-off allows ([`POINT_ROUNDOFF`]).
fn closed_loop_excess(
    ibc: &IbcPartition,
    regions: &[Region],
    data: &CheckData<'_>,
) -> (f64, f64, f64) {
    let worst = |a: (f64, f64, f64), b: (f64, f64, f64)| (a.0.max(b.0), a.1.max(b.1), a.2.max(b.2));
    let none = (f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    let pieces = BoxIndex::new(
        ibc.pieces.iter().map(|p| p.vertices.as_slice()),
        &data.sigma,
    );
    // Regions in parallel: a maximum does not depend on the order.
    regions
        .par_iter()
        .map(|r| {
            let (mut u_excess, mut x_excess, mut c_increase) = none;
            for v in &r.vertices {
                let kappa = r.kappa(v, data.sets);
                let fu = data.fu * &kappa;
                for i in 0..fu.len() {
                    u_excess = u_excess.max((fu[i] - data.gu[i]) / data.gu[i]);
                }
                let next = data.a * v + data.b * &kappa;
                x_excess = x_excess.max((data.fv * &next).max() - 1.0);
                // c* of the point pulled back onto Ωv: the excess outside is
                // the check above, and the steep planes of sliver cells (slopes
                // of 1e5) would turn a 1e-8 excess into a false increase of c.
                let gauge = (data.fv * &next).max().max(1.0);
                let next = next / gauge;
                let (c_next, steepest) =
                    c_star_among(ibc, pieces.candidates(&next), &next, &data.sigma);
                let room = steepest * POINT_ROUNDOFF * next.component_div(&data.sigma).amax();
                c_increase = c_increase.max(c_next - r.c(v) - room);
            }
            (u_excess, x_excess, c_increase)
        })
        .reduce(|| none, worst)
}

/// The largest differences of `c` and of `κ` (relative to `max|gu|`)
/// between two regions at a vertex of one that lies in the other: every
/// vertex of a shared facet is seen from both sides, so a jump across a
/// facet shows at its vertices (the laws are affine on the facet).
fn continuity_gap(regions: &[Region], data: &CheckData<'_>) -> (f64, f64) {
    let gu = data.gu.amax();
    let boxes = BoxIndex::new(regions.iter().map(|r| r.vertices.as_slice()), &data.sigma);
    // Regions in parallel: a maximum does not depend on the order.
    regions
        .par_iter()
        .enumerate()
        .map(|(a, r)| {
            let (mut c_gap, mut k_gap) = (0.0f64, 0.0f64);
            for v in &r.vertices {
                let (c, kappa) = (r.c(v), r.kappa(v, data.sets));
                for b in boxes.candidates(v) {
                    let q = &regions[b];
                    if a == b || !q.region.scaled_within(v, &data.sigma, SHARED_TOL) {
                        continue;
                    }
                    c_gap = c_gap.max((q.c(v) - c).abs());
                    k_gap = k_gap.max((q.kappa(v, data.sets) - &kappa).amax() / gu);
                }
            }
            (c_gap, k_gap)
        })
        .reduce(|| (0.0, 0.0), |x, y| (x.0.max(y.0), x.1.max(y.1)))
}
