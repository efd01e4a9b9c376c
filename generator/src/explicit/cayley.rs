//! The critical regions of the IBC LP (10), exactly, from the Cayley
//! polytope `C = conv((Ωo × {0}) ∪ (Ωv × {1}))` (DESIGN.md §2, "The shape of
//! the explicit solution").
//!
//! `(θ, c)` is feasible for (10) exactly when `θ ∈ c·Ωv ⊕ (1 − c)·Ωo`, i.e.
//! when `(θ, c) ∈ C`; so `c*(θ)` is the lower boundary of `C`, its critical
//! regions are the projections of the *lower* facets of `C`, and on each
//! `c*` is affine. The bottom facet is `Ωo × {0}` (`c* = 0`).
//!
//! The facets of `C` are found as the vertices of its polar
//! `C° = {(a, s) : a'θ_k + s (t_k − ½) ≤ 1}` over the lifted vertices
//! `(θ_k, t_k)` of both sets, by the tight-set walk of [`crate::geometry::hull`]: a
//! facet is identified by the points on it, never by a pivot, so the
//! degenerate facets (more than `n + 1` points) come out whole. The point
//! `(0, ½)` is interior to `C` (the origin is interior to `Ωo ⊂ Ωv`), so
//! `C°` is bounded.
//!
//! Everything runs in coordinates scaled so that `Ωv`'s vertices fill
//! `[−1, 1]ⁿ` (a diagonal change, so the tolerances are relative to the
//! set and the cells do not depend on the user's units).

use super::ExplicitError;
use crate::geometry::hull;
use crate::geometry::polytope::Polytope;
use nalgebra::{DMatrix, DVector};

/// A facet of `C` with `|s|` below this (relative to the unit-size
/// coordinates, where a lower facet of the double integrator has
/// `|s| ≈ 1`) is vertical: it stands over `∂Ωv` and bounds no cell. A
/// genuine lower facet so steep would project onto a sliver 1e-9 thin.
pub const VERTICAL_TOL: f64 = 1e-9;

/// One critical region of the IBC LP.
#[derive(Debug, Clone)]
pub struct IbcCell {
    /// The vertices of `Ωo` on the facet (indices into the inner vertex
    /// list): the face `Fo` of `Ωo` that the facet joins.
    pub inner: Vec<usize>,
    /// The vertices of `Ωv` on the facet: the face `Fv` of `Ωv`, on which
    /// `θv = ρ/c` lies.
    pub outer: Vec<usize>,
    /// `c*(θ) = g'θ − beta` on the cell (user coordinates).
    pub g: DVector<f64>,
    pub beta: f64,
    /// The cell `{θ : F θ ≤ h}`, one row per facet, rows of unit norm.
    pub region: Polytope,
    /// The cell's vertices (the projections of the facet's points): the
    /// inner ones first, then the outer ones, in the order of `inner` and
    /// `outer`.
    pub vertices: Vec<DVector<f64>>,
    /// Per row of `region`, the indices into `vertices` on it.
    pub on_row: Vec<Vec<usize>>,
}

impl IbcCell {
    /// `dim Fo + dim Fv = n − 1` when the facet is a simplex; then the
    /// optimal `ρ` is unique and affine on the cell (the outer part of the
    /// barycentric coordinates).
    pub fn is_simplex(&self) -> bool {
        self.vertices.len() == self.region.dim() + 1
    }
    /// `c*` at `θ`.
    pub fn c(&self, theta: &DVector<f64>) -> f64 {
        self.g.dot(theta) - self.beta
    }
}

/// The critical regions of (10): the lower facets of `C`, from the vertex
/// lists of `Ωo` and `Ωv` (user coordinates).
pub fn ibc_cells(
    inner: &[DVector<f64>],
    outer: &[DVector<f64>],
) -> Result<Vec<IbcCell>, ExplicitError> {
    let n = outer
        .first()
        .ok_or_else(|| ExplicitError::Geometry("the outer set has no vertices".into()))?
        .len();
    // σ_i: the extent of Ωv along coordinate i.
    let sigma = hull::extent(outer);
    if sigma.iter().any(|&s| !(s > 0.0 && s.is_finite())) {
        return Err(ExplicitError::Geometry(
            "the outer set's vertices do not span every coordinate".into(),
        ));
    }
    let scaled = |v: &DVector<f64>| v.component_div(&sigma);
    let points: Vec<(DVector<f64>, f64)> = inner
        .iter()
        .map(|v| (scaled(v), 0.0))
        .chain(outer.iter().map(|v| (scaled(v), 1.0)))
        .collect();
    let polar = Polytope::new(
        DMatrix::from_fn(points.len(), n + 1, |k, j| {
            if j < n {
                points[k].0[j]
            } else {
                points[k].1 - 0.5
            }
        }),
        DVector::from_element(points.len(), 1.0),
    )?;
    let facets = hull::merge_duplicates(hull::vertices(&polar)?, hull::DUPLICATE_TOL);
    let mut cells = Vec::new();
    for (normal, on) in facets.vertices.iter().zip(&facets.incidence) {
        let s = normal[n];
        if s > -VERTICAL_TOL {
            continue; // the top facet Ωv × {1}, or a vertical one
        }
        // a'θ + s(t − ½) = 1 on the facet: t = g'θ − β.
        let g_scaled = normal.rows(0, n) / -s;
        let beta = 1.0 / -s - 0.5;
        let (inner_on, outer_on): (Vec<usize>, Vec<usize>) =
            on.iter().partition(|&&k| k < inner.len());
        let outer_on: Vec<usize> = outer_on.iter().map(|k| k - inner.len()).collect();
        let cell_vertices: Vec<DVector<f64>> = on
            .iter()
            .map(|&k| {
                if k < inner.len() {
                    inner[k].clone()
                } else {
                    outer[k - inner.len()].clone()
                }
            })
            .collect();
        // A facet of C nearly vertical, though above VERTICAL_TOL, projects
        // onto points that are not full-dimensional to round-off (seen:
        // four points spanning 6.7e-12 of volume, on a random 3-state
        // system): their hull has no n + 1 facets, or no polar. It bounds
        // no cell, like a vertical facet; the volume check of the
        // partition says whether anything of size was dropped.
        let Ok(hull::HRep { f, h, on_row }) = hull::facets_scaled(&cell_vertices, &sigma) else {
            continue;
        };
        if f.nrows() <= n {
            continue;
        }
        cells.push(IbcCell {
            inner: inner_on,
            outer: outer_on.clone(),
            g: g_scaled.component_div(&sigma),
            beta,
            region: Polytope::new(f, h)?,
            vertices: cell_vertices,
            on_row,
        });
    }
    Ok(cells)
}
