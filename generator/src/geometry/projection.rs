//! Projection of a bounded polytope, `{x : ∃y, (x, y) ∈ P}`, the operation
//! behind `Pre(S)`: Fourier–Motzkin elimination, one coordinate at a time,
//! whose candidate rows are *certified by the vertices* instead of being
//! tested by LPs.
//!
//! Eliminating the last coordinate of `Q ⊂ R^d`, every facet of the
//! projection is the projection of either a facet of `Q` parallel to the
//! eliminated axis, or of a ridge `Q_p ∩ Q_q` between an upper facet `p`
//! (last coefficient > 0) and a lower one `q` (< 0), whose Fourier–Motzkin
//! combination is then its inequality. Every candidate is a valid
//! inequality for the projection; it is a facet exactly when the projected
//! vertices tight on it span `d − 2` dimensions — and a vertex is tight on
//! the combination of `p` and `q` exactly when it is tight on both. So the
//! vertex–facet incidence of `Q` sorts the `O(p²)` candidates with no LP:
//! pairs that share fewer than `d − 1` vertices are skipped outright
//! (49,729 candidates for the second input of a 4-state, 2-input system,
//! nearly all of them redundant, each an LP in the plain method).
//!
//! The vertices of a projection are projections of vertices, so one vertex
//! enumeration of `P` ([`crate::geometry::hull::vertices`]) serves every step.

use crate::geometry::hull::{self, TIGHT_TOL};
use crate::geometry::polytope::{affine_basis, from_rows, Polytope, PolytopeError, ZERO_TOL};
use nalgebra::DVector;

/// Two candidate rows (unit normals, offsets relative to the set's size)
/// closer than this are the same facet reached through different pairs.
pub const SAME_ROW_TOL: f64 = 1e-9;

/// `{x : ∃y, (x, y) ∈ P}` with `y` the last `k` coordinates; `P` bounded
/// and full-dimensional, redundant rows allowed. The result has no
/// redundant rows, each of unit norm.
pub fn project_out(p: &Polytope, k: usize) -> Result<Polytope, PolytopeError> {
    let n = p.dim();
    if k >= n {
        return Err(PolytopeError::Shape(format!(
            "cannot eliminate {k} of {n} coordinates"
        )));
    }
    let mut points = hull::vertices(p)?.vertices;
    let mut rows = unit_rows(p, &DVector::zeros(n));
    let size = cloud_size(&points);
    if k == 0 {
        return from_rows(n, &rows).minimal();
    }
    for d in ((n - k + 1)..=n).rev() {
        let tight = incidence(&rows, &points, size);
        let projected: Vec<DVector<f64>> = points
            .iter()
            .map(|x| x.rows(0, d - 1).into_owned())
            .collect();
        let is_facet =
            |on: &[usize]| !on.is_empty() && affine_basis(&projected, on).ncols() == d - 2;
        let mut next: Vec<(DVector<f64>, f64)> = Vec::new();
        let (mut upper, mut lower) = (Vec::new(), Vec::new());
        for (i, (f, g)) in rows.iter().enumerate() {
            let a = f[d - 1];
            if a.abs() <= ZERO_TOL {
                if is_facet(&tight[i]) {
                    next.push((f.rows(0, d - 1).into_owned(), *g));
                }
            } else if a > 0.0 {
                upper.push(i);
            } else {
                lower.push(i);
            }
        }
        for &ip in &upper {
            for &iq in &lower {
                let common = intersect(&tight[ip], &tight[iq]);
                if common.len() + 1 < d || !is_facet(&common) {
                    continue;
                }
                // y ≤ (g_p − f_p x)/a_p and y ≥ (g_q − f_q x)/a_q.
                let (fp, gp) = &rows[ip];
                let (fq, gq) = &rows[iq];
                let (ap, aq) = (fp[d - 1], -fq[d - 1]);
                next.push(unit(
                    fp.rows(0, d - 1) / ap + fq.rows(0, d - 1) / aq,
                    gp / ap + gq / aq,
                ));
            }
        }
        rows = without_repeats(next, size);
        points = projected;
    }
    Ok(from_rows(n - k, &rows))
}

/// The common entries of two sorted lists.
fn intersect(a: &[usize], b: &[usize]) -> Vec<usize> {
    let (mut i, mut j, mut out) = (0, 0, Vec::new());
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                out.push(a[i]);
                i += 1;
                j += 1;
            }
        }
    }
    out
}

/// One row per facet: rows with the same unit normal and offset (within
/// [`SAME_ROW_TOL`], offsets relative to `size`) merged, sorted by their
/// first coefficient so that only neighbours are compared.
fn without_repeats(mut rows: Vec<(DVector<f64>, f64)>, size: f64) -> Vec<(DVector<f64>, f64)> {
    rows.sort_by(|a, b| a.0[0].total_cmp(&b.0[0]));
    let mut out: Vec<(DVector<f64>, f64)> = Vec::new();
    let mut start = 0;
    for (f, g) in rows {
        while start < out.len() && out[start].0[0] < f[0] - SAME_ROW_TOL {
            start += 1;
        }
        let same = out[start..]
            .iter()
            .any(|(h, e)| (h - &f).amax() <= SAME_ROW_TOL && (e - g).abs() <= SAME_ROW_TOL * size);
        if !same {
            out.push((f, g));
        }
    }
    out
}

/// `P ⊕ (c + Σ_j [−1, 1]·b_j)`, the Minkowski sum with a zonotope, as
/// successive sums with segments. Summing `[−b, b]`, every facet
/// `f'x ≤ g` of `P` stays, moved out to `g + |f'b|`, and each ridge
/// `P_i ∩ P_j` with `f_i'b > 0 > f_j'b` (the silhouette seen along `b`)
/// sweeps a new facet with normal `−(f_j'b) f_i + (f_i'b) f_j` — the
/// Fourier–Motzkin combination, restricted to ridges. Ridges are read off
/// the vertex–facet incidence (common vertices spanning `n − 2`
/// dimensions), and the vertices of the sum are among `v ± b`, so one
/// vertex enumeration of `P` serves every segment. `Pre(S)` with a box `U`
/// is `A⁻¹(S ⊕ (−B U))`, such a sum: no lifted polytope, no LP.
pub fn plus_zonotope(
    p: &Polytope,
    centre: &DVector<f64>,
    generators: &[DVector<f64>],
) -> Result<Polytope, PolytopeError> {
    let n = p.dim();
    let mut points = hull::vertices(p)?.vertices;
    let mut rows = unit_rows(p, centre);
    for v in points.iter_mut() {
        *v += centre;
    }
    for b in generators {
        let size = cloud_size(&points);
        let tight = incidence(&rows, &points, size);
        let is_ridge =
            |on: &[usize]| on.len() + 1 >= n && affine_basis(&points, on).ncols() + 2 == n;
        let rate: Vec<f64> = rows.iter().map(|(f, _)| f.dot(b)).collect();
        let scale = b.norm();
        let mut next: Vec<(DVector<f64>, f64)> = rows
            .iter()
            .zip(&rate)
            .map(|((f, g), a)| (f.clone(), g + a.abs()))
            .collect();
        for i in 0..rows.len() {
            if rate[i] <= ZERO_TOL * scale {
                continue;
            }
            for j in 0..rows.len() {
                if rate[j] >= -ZERO_TOL * scale {
                    continue;
                }
                let common = intersect(&tight[i], &tight[j]);
                if !is_ridge(&common) {
                    continue;
                }
                let (fi, gi) = &rows[i];
                let (fj, gj) = &rows[j];
                let (ai, aj) = (rate[i], -rate[j]);
                next.push(unit(fi * aj + fj * ai, gi * aj + gj * ai));
            }
        }
        rows = without_repeats(next, size);
        points = points.iter().flat_map(|v| [v + b, v - b]).collect();
    }
    Ok(from_rows(n, &rows))
}

/// The rows of `p` moved by `shift` (`{x : F (x − shift) ≤ g}`), each
/// scaled to unit norm; zero rows dropped.
fn unit_rows(p: &Polytope, shift: &DVector<f64>) -> Vec<(DVector<f64>, f64)> {
    (0..p.rows())
        .filter(|&i| p.f().row(i).norm() > 0.0)
        .map(|i| {
            let f = p.f().row(i).transpose();
            let g = p.g()[i] + f.dot(shift);
            unit(f, g)
        })
        .collect()
}

/// `f'x ≤ g` with `f` scaled to unit norm.
fn unit(f: DVector<f64>, g: f64) -> (DVector<f64>, f64) {
    let norm = f.norm();
    (f / norm, g / norm)
}

/// The largest coordinate distance from the points' mean: the size that
/// tolerances on the points are relative to.
fn cloud_size(points: &[DVector<f64>]) -> f64 {
    let n = points.first().map_or(0, |p| p.len());
    let mean = points.iter().fold(DVector::zeros(n), |s, x| s + x) / points.len().max(1) as f64;
    points
        .iter()
        .map(|x| (x - &mean).amax())
        .fold(f64::MIN_POSITIVE, f64::max)
}

/// For each row (unit normal), the points on it.
fn incidence(rows: &[(DVector<f64>, f64)], points: &[DVector<f64>], size: f64) -> Vec<Vec<usize>> {
    rows.iter()
        .map(|(f, g)| {
            (0..points.len())
                .filter(|&v| g - f.dot(&points[v]) <= TIGHT_TOL * size)
                .collect()
        })
        .collect()
}
