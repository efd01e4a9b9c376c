//! `c*(θ)` and the selected `ρ(θ)` of the IBC LP (10), affine on each
//! piece of a partition of `Ωv` (DESIGN.md §2–§3).
//!
//! On a simplex cell the optimal `ρ` is unique: `θ = Σ λ_k p_k` in the
//! barycentric coordinates of the cell's vertices, and `ρ = Σ λ_k v_k`
//! over its outer vertices (every optimal `ρ` is `c·y`, `y ∈ Fv`, and
//! `θ − ρ ∈ (1 − c)·Fo`). On any other cell the least-`‖Fv ρ‖` optimizer is
//! taken, as the online controller takes it: a small parametric QP over
//! the cell ([`super::mpqp`]) with `c` fixed at its affine `c*(θ)`.

use super::cayley::{ibc_cells, IbcCell};
use super::law::plane_through;
use super::mpqp::LeastNorm;
use super::{ExplicitError, Progress};
use crate::geometry::affine::{self, Affine};
use crate::geometry::hull;
use crate::geometry::lattice::Lattice;
use crate::geometry::polytope::Polytope;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// A row of `F θ ≤ 1` is on a face when every vertex of the face is
/// within this of it (dimensionless: the sets are normalized); vertices
/// are accurate to ~1e-12.
pub const FACE_TOL: f64 = 1e-9;

/// A fit of `ρ` to a cell's vertices misfits by at most this, relative to
/// the cell's size and to the law's slope: the vertices are exact to
/// ~1e-12.
pub const FIT_TOL: f64 = 1e-9;

/// One piece: `c = c_law'(θ − centre) + c_offset`,
/// `ρ = rho_law (θ − centre) + rho_offset` (centred: [`affine::Affine`]).
#[derive(Debug, Clone)]
pub struct IbcPiece {
    /// The cell (lower facet of the Cayley polytope) it belongs to.
    pub cell: usize,
    pub region: Polytope,
    /// The region's vertices.
    pub vertices: Vec<DVector<f64>>,
    /// The mean of the cell's vertices, where the laws are centred.
    pub centre: DVector<f64>,
    pub c_law: DVector<f64>,
    pub c_offset: f64,
    pub rho_law: DMatrix<f64>,
    pub rho_offset: DVector<f64>,
    pub volume: f64,
}

impl IbcPiece {
    pub fn c(&self, theta: &DVector<f64>) -> f64 {
        self.c_law.dot(&(theta - &self.centre)) + self.c_offset
    }
    pub fn rho(&self, theta: &DVector<f64>) -> DVector<f64> {
        &self.rho_law * (theta - &self.centre) + &self.rho_offset
    }
}

/// The explicit IBC LP over `Ωv`.
#[derive(Debug, Clone)]
pub struct IbcPartition {
    pub cells: Vec<IbcCell>,
    pub pieces: Vec<IbcPiece>,
}

/// The partition for `Ωo = {Fo θ ≤ 1}`, `Ωv = {Fv θ ≤ 1}` and their
/// vertex lists.
pub fn ibc_partition(
    fo: &DMatrix<f64>,
    fv: &DMatrix<f64>,
    inner: &[DVector<f64>],
    outer: &[DVector<f64>],
) -> Result<IbcPartition, ExplicitError> {
    ibc_partition_with(fo, fv, inner, outer, &super::quiet)
}

/// [`ibc_partition`], reporting the cells as they are done.
pub fn ibc_partition_with(
    fo: &DMatrix<f64>,
    fv: &DMatrix<f64>,
    inner: &[DVector<f64>],
    outer: &[DVector<f64>],
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<IbcPartition, ExplicitError> {
    let sigma = hull::extent(outer);
    let cells = ibc_cells(inner, outer)?
        .into_iter()
        .map(|cell| on_exact_faces(cell, fo, fv, &sigma))
        .collect::<Result<Vec<_>, _>>()?;
    progress(Progress::Stage {
        name: "IBC cells",
        items: cells.len(),
    });
    // The cells are independent: in parallel, collected in cell order (the
    // same pieces, in the same order, on any number of threads).
    let per_cell: Vec<Result<Vec<IbcPiece>, ExplicitError>> = cells
        .par_iter()
        .enumerate()
        .map(|(k, cell)| {
            let pieces = cell_pieces(fo, fv, k, cell);
            progress(Progress::Done);
            pieces
        })
        .collect();
    let mut pieces = Vec::new();
    for p in per_cell {
        pieces.extend(p?);
    }
    Ok(IbcPartition { cells, pieces })
}

/// `cell` with each row refitted to the points on it, where they span
/// its hyperplane: the facet's own row where they all lie on a facet of
/// `Ωv` or of `Ωo`, else the plane through them (least squares in
/// coordinates scaled by `σ`), oriented as the hull's row. The hull's
/// rows come from its polar and carry their points' round-off divided by
/// the face's width: on a random 3-state system a cell's face on the
/// facet `x₁ = −3.013` of `Ωv`, three points 4e-3 apart, came out tilted
/// by 3e-5 with two of them 9e-10 off it; on a 4-state one, a face of
/// exactly four points missed two by 1.4e-10. Too few rows then held those
/// vertices, and the cell's law could not be cut (or was cut with the
/// wrong volume). The facet's own row, from which the vertices were
/// computed, holds them to round-off, and a plane through `n` points holds
/// them exactly. Points that span less do not fix the hyperplane (four
/// points of a row of a vehicle model's cell lie on a facet of the sets
/// that is not the row's, 0.5 apart in normal): the row is kept.
fn on_exact_faces(
    mut cell: IbcCell,
    fo: &DMatrix<f64>,
    fv: &DMatrix<f64>,
    sigma: &DVector<f64>,
) -> Result<IbcCell, ExplicitError> {
    let mut f = cell.region.f().clone();
    let mut h = cell.region.g().clone();
    for (r, on) in cell.on_row.iter().enumerate() {
        let points: Vec<DVector<f64>> = on.iter().map(|&k| cell.vertices[k].clone()).collect();
        let Some((plane, offset)) = plane_through(&points, sigma) else {
            continue;
        };
        let on_facet = |set: &DMatrix<f64>, i: usize| {
            points
                .iter()
                .all(|p| (set.row(i).dot(&p.transpose()) - 1.0).abs() <= FACE_TOL)
        };
        let facet = [fv, fo].into_iter().find_map(|set| {
            (0..set.nrows())
                .find(|&i| on_facet(set, i))
                .map(|i| set.row(i).transpose())
        });
        let (row, rhs) = match facet {
            Some(row) => {
                let norm = row.norm();
                (row / norm, 1.0 / norm)
            }
            None => (plane, offset),
        };
        let sign = if row.dot(&f.row(r).transpose()) < 0.0 {
            -1.0
        } else {
            1.0
        };
        f.row_mut(r).copy_from(&(row.transpose() * sign));
        h[r] = rhs * sign;
    }
    cell.region = Polytope::new(f, h)?;
    Ok(cell)
}

/// The pieces of cell `k`: the whole cell where `ρ` is unique, else the
/// pieces of its least-norm selection.
fn cell_pieces(
    fo: &DMatrix<f64>,
    fv: &DMatrix<f64>,
    k: usize,
    cell: &IbcCell,
) -> Result<Vec<IbcPiece>, ExplicitError> {
    let volume = Lattice::new(&cell.on_row, cell.region.dim()).volume(&cell.vertices);
    // c* = 0 at the vertices of Ωo, 1 at those of Ωv, affine between.
    let c_values = DMatrix::from_fn(cell.vertices.len(), 1, |i, _| {
        if i < cell.inner.len() {
            0.0
        } else {
            1.0
        }
    });
    let c_fit = exact_fit(cell, &c_values, "c*")
        .map_err(|e| ExplicitError::Numerical(format!("IBC cell {k}: {e}")))?;
    let centre = c_fit.centre.clone();
    let (c_law, c_offset) = (c_fit.law.row(0).transpose(), c_fit.at_centre[0]);
    let whole = |rho_law, rho_offset| IbcPiece {
        cell: k,
        region: cell.region.clone(),
        vertices: cell.vertices.clone(),
        centre: centre.clone(),
        c_law: c_law.clone(),
        c_offset,
        rho_law,
        rho_offset,
        volume,
    };
    if cell.outer.is_empty() {
        // The bottom facet: Ωo itself, c* = 0, ρ = 0.
        let n = cell.region.dim();
        return Ok(vec![whole(DMatrix::zeros(n, n), DVector::zeros(n))]);
    }
    let problem = selection(fo, fv, cell);
    if cell.is_simplex() || problem.is_determined() {
        let rho =
            fitted_rho(cell).map_err(|e| ExplicitError::Numerical(format!("IBC cell {k}: {e}")))?;
        return Ok(vec![whole(rho.law, rho.at_centre)]);
    }
    let within = problem
        .partition(&cell.region, &cell.vertices, volume)
        .map_err(|e| {
            ExplicitError::Numerical(format!(
                "IBC cell {k} ({} vertices of Ωo, {} of Ωv, volume {volume:.3e}): {e}",
                cell.inner.len(),
                cell.outer.len()
            ))
        })?;
    Ok(within
        .into_iter()
        .map(|piece| IbcPiece {
            cell: k,
            region: piece.region,
            vertices: piece.vertices,
            centre: centre.clone(),
            c_law: c_law.clone(),
            c_offset,
            // The selection's law is uncentred: its value at the centre.
            rho_offset: &piece.law * &centre + piece.offset,
            rho_law: piece.law,
            volume: piece.volume,
        })
        .collect())
}

/// `ρ` on a cell where it is unique, fitted to its exact values at the
/// cell's vertices: `ρ = 0` at a vertex of `Ωo` (`c = 0`), `ρ = v` at a
/// vertex `v` of `Ωv` (`c = 1`). On a simplex this is the barycentric
/// interpolation. Solving the face equalities instead goes through `c`'s
/// plane, whose slope reaches 1e5 on a sliver cell: `ρ` came out 2e-6 from
/// `θ` where `c = 1`. Exact data misfit by an affine map is an error (the
/// optimizer was not unique after all).
fn fitted_rho(cell: &IbcCell) -> Result<Affine, String> {
    let (n, k) = (cell.region.dim(), cell.vertices.len());
    let values = DMatrix::from_fn(k, n, |i, j| {
        if i < cell.inner.len() {
            0.0
        } else {
            cell.vertices[i][j]
        }
    });
    exact_fit(cell, &values, "ρ")
}

/// The affine function through exact `values` at the cell's vertices
/// ([`affine::fit`]); a misfit beyond the vertices' round-off is an error.
fn exact_fit(cell: &IbcCell, values: &DMatrix<f64>, what: &str) -> Result<Affine, String> {
    let (f, residual) = affine::fit(&cell.vertices, values)
        .ok_or_else(|| format!("fitting {what}: the cell's vertices are not full-dimensional"))?;
    let size = cell.vertices.iter().map(|v| v.amax()).fold(0.0, f64::max);
    // The vertices' own round-off, multiplied by the law's slope: steep on
    // a cell 3e-6 thin where Ωo touches ∂Ωv (c goes from 0 to 1 across it).
    let slope = f.law.amax();
    if residual > FIT_TOL * size * (1.0 + slope * size) {
        return Err(format!(
            "{what} is not affine over the cell's vertices (residual {residual:.1e})"
        ));
    }
    Ok(f)
}

/// The least-`‖Fv ρ‖` selection on a cell, as the parametric QP
/// `min ½ ρ'Fv'Fv ρ` s.t. `Fv ρ ≤ c(θ)·1`, `Fo(θ − ρ) ≤ (1 − c(θ))·1`,
/// `c(θ) = g'θ − β`.
fn selection(fo: &DMatrix<f64>, fv: &DMatrix<f64>, cell: &IbcCell) -> LeastNorm {
    let n = fv.ncols();
    let (pv, po) = (fv.nrows(), fo.nrows());
    let mut g = DMatrix::zeros(pv + po, n);
    let mut h = DVector::zeros(pv + po);
    let mut s = DMatrix::zeros(pv + po, n);
    for i in 0..pv {
        g.row_mut(i).copy_from(&fv.row(i));
        h[i] = -cell.beta;
        s.row_mut(i).copy_from(&cell.g.transpose());
    }
    for i in 0..po {
        // −Fo ρ ≤ 1 − c(θ) − Fo θ = 1 + β − (g + Fo_i)'θ.
        g.row_mut(pv + i).copy_from(&(-fo.row(i)));
        h[pv + i] = 1.0 + cell.beta;
        s.row_mut(pv + i)
            .copy_from(&(-(cell.g.transpose() + fo.row(i))));
    }
    // The faces the cell joins: Fv_i ρ = c on Fv, Fo_i(θ − ρ) = 1 − c on Fo.
    let on_all = |f: &DMatrix<f64>, i: usize, points: &[DVector<f64>]| {
        points
            .iter()
            .all(|p| (f.row(i).dot(&p.transpose()) - 1.0).abs() <= FACE_TOL)
    };
    let outer: Vec<DVector<f64>> = cell.vertices[cell.inner.len()..].to_vec();
    let inner: Vec<DVector<f64>> = cell.vertices[..cell.inner.len()].to_vec();
    let mut equalities: Vec<usize> = (0..pv).filter(|&i| on_all(fv, i, &outer)).collect();
    equalities.extend((0..po).filter(|&i| on_all(fo, i, &inner)).map(|i| pv + i));
    LeastNorm {
        weight: fv.transpose() * fv,
        equalities,
        g,
        h,
        s,
    }
}
