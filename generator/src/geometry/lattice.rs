//! The face lattice of a polytope, built from its vertex–facet incidence:
//! the check that a vertex list is complete, and the exact volume.
//!
//! Faces are vertex sets. The facets are the vertex sets of the rows; the
//! facets of a `k`-face `H` are its intersections with the facets of the
//! polytope whose affine hull has dimension `k − 1`.
//!
//! **Completeness.** The face lattice of a polytope is *thin* (the diamond
//! property): inside every `k`-face, each `(k − 2)`-face lies in exactly two
//! `(k − 1)`-faces — every edge has two vertices, every vertex of a polygon
//! two edges, every ridge of a facet two neighbours. A vertex list with a
//! vertex missing breaks it where that vertex was (the edges to it are left
//! with one end; the polygons around it, with a vertex in one edge only),
//! and so does a row listed as a facet that is not one.
//!
//! **Volume.** The pyramid decomposition, memoized over the lattice:
//! `vol(H) = Σ_G dist(c_H, aff G) · vol(G) / dim H` over the facets `G` of
//! `H`, `c_H` the mean of its vertices.

use crate::geometry::polytope::{affine_basis, affine_frame, Polytope};
use nalgebra::DVector;
use std::collections::HashMap;

/// A face lattice: `faces[k]` the `k`-faces (sorted vertex sets) and
/// `facets_of[k][i]` the indices in `faces[k − 1]` of the facets of face
/// `i` of `faces[k]`.
#[derive(Debug, Clone)]
pub struct Lattice {
    pub faces: Vec<Vec<Vec<usize>>>,
    pub facets_of: Vec<Vec<Vec<usize>>>,
}

impl Lattice {
    /// The lattice of a full-dimensional polytope in `R^n` with these
    /// vertices and, per row, the vertices on it.
    ///
    /// Built from the incidence alone, with no rank decision: the facets
    /// are the inclusion-maximal row sets, and the facets of a face `H` are
    /// the inclusion-maximal proper, non-empty intersections `H ∩ G` over
    /// the facets `G` (every face of a polytope is the intersection of the
    /// facets containing it, so each proper `H ∩ G` lies in a facet of `H`).
    /// A rank test would have to separate faces a few 1e-10 wide from
    /// round-off of a few 1e-12; the combinatorics need not. Rows that are
    /// not facets are reported by [`not_facets`].
    pub fn new(on_row: &[Vec<usize>], n: usize) -> Lattice {
        let mut faces: Vec<Vec<Vec<usize>>> = vec![Vec::new(); n];
        let mut facets_of: Vec<Vec<Vec<usize>>> = vec![Vec::new(); n];
        let mut rows: Vec<Vec<usize>> = on_row.iter().filter(|s| !s.is_empty()).cloned().collect();
        rows.sort();
        rows.dedup();
        let facets = maximal(rows);
        faces[n - 1] = facets.clone();
        for k in (1..n).rev() {
            let mut below: HashMap<Vec<usize>, usize> = HashMap::new();
            let mut children_all = Vec::with_capacity(faces[k].len());
            for h in &faces[k] {
                let mut subs: Vec<Vec<usize>> = facets
                    .iter()
                    .map(|f| {
                        h.iter()
                            .copied()
                            .filter(|v| f.binary_search(v).is_ok())
                            .collect::<Vec<usize>>()
                    })
                    .filter(|sub| !sub.is_empty() && sub.len() < h.len())
                    .collect();
                subs.sort();
                subs.dedup();
                let children: Vec<usize> = maximal(subs)
                    .into_iter()
                    .map(|sub| {
                        let next = below.len();
                        *below.entry(sub).or_insert(next)
                    })
                    .collect();
                children_all.push(children);
            }
            let mut level = vec![Vec::new(); below.len()];
            for (face, id) in below {
                level[id] = face;
            }
            faces[k - 1] = level;
            facets_of[k] = children_all;
        }
        Lattice { faces, facets_of }
    }

    /// The diamond property (module documentation): `Err` names the first
    /// face where it fails.
    pub fn check(&self) -> Result<(), String> {
        let n = self.faces.len();
        for k in 1..n {
            for (i, children) in self.facets_of[k].iter().enumerate() {
                if k == 1 {
                    if children.len() != 2 {
                        return Err(format!(
                            "an edge with {} vertices (vertices {:?})",
                            children.len(),
                            self.faces[1][i]
                        ));
                    }
                    continue;
                }
                let mut count: HashMap<usize, usize> = HashMap::new();
                for &c in children {
                    for &g in &self.facets_of[k - 1][c] {
                        *count.entry(g).or_default() += 1;
                    }
                }
                if let Some((g, c)) = count.iter().find(|(_, &c)| c != 2) {
                    return Err(format!(
                        "a {}-face of a {k}-face lies in {c} of its facets, not 2 (vertices {:?})",
                        k - 2,
                        self.faces[k - 2][*g]
                    ));
                }
            }
        }
        Ok(())
    }

    /// The volume of the polytope (module documentation).
    pub fn volume(&self, vertices: &[DVector<f64>]) -> f64 {
        let n = self.faces.len();
        if n == 0 {
            return 1.0;
        }
        // vol[k][i]: the k-volume of face i of dimension k.
        let mut vol: Vec<Vec<f64>> = vec![vec![1.0; self.faces[0].len()]];
        for k in 1..n {
            let level: Vec<f64> = (0..self.faces[k].len())
                .map(|i| {
                    self.pyramid(
                        vertices,
                        k,
                        &self.faces[k][i],
                        &self.facets_of[k][i],
                        &vol[k - 1],
                    )
                })
                .collect();
            vol.push(level);
        }
        let all: Vec<usize> = (0..vertices.len()).collect();
        let top: Vec<usize> = (0..self.faces[n - 1].len()).collect();
        self.pyramid(vertices, n, &all, &top, &vol[n - 1])
    }

    fn pyramid(
        &self,
        vertices: &[DVector<f64>],
        k: usize,
        face: &[usize],
        children: &[usize],
        child_volume: &[f64],
    ) -> f64 {
        let dim = vertices[0].len();
        let centre = face
            .iter()
            .fold(DVector::zeros(dim), |s, &v| s + &vertices[v])
            / face.len() as f64;
        let below = &self.faces[k - 1];
        children
            .iter()
            .map(|&c| {
                let g = &below[c];
                let basis = affine_frame(vertices, g, k - 1);
                let r = &centre - &vertices[g[0]];
                let dist = (&r - &basis * (basis.transpose() * &r)).norm();
                dist * child_volume[c] / k as f64
            })
            .sum()
    }
}

/// The inclusion-maximal sets among distinct sorted sets.
fn maximal(sets: Vec<Vec<usize>>) -> Vec<Vec<usize>> {
    let contains = |big: &[usize], small: &[usize]| {
        big.len() > small.len() && small.iter().all(|v| big.binary_search(v).is_ok())
    };
    sets.iter()
        .filter(|s| !sets.iter().any(|t| contains(t, s)))
        .cloned()
        .collect()
}

/// Rows whose vertices do not span `n − 1` dimensions: not facets.
pub fn not_facets(vertices: &[DVector<f64>], on_row: &[Vec<usize>], n: usize) -> Vec<usize> {
    (0..on_row.len())
        .filter(|&i| on_row[i].is_empty() || affine_basis(vertices, &on_row[i]).ncols() + 1 != n)
        .collect()
}

/// A row counts as tight at a vertex within this slack, in the coordinates
/// of [`UnitView`]: a hundred times the walk's own tolerance
/// ([`crate::geometry::hull::TIGHT_TOL`]), so that a decision does not depend on which
/// side of that threshold a round-off fell.
pub const VERTEX_TIGHT_TOL: f64 = 1e-9;

/// A polytope and a vertex list seen in coordinates where the vertex cloud
/// has unit half extent along every axis (powers of two, so without
/// round-off): slacks and ranks there are the same in any units. The
/// incidence is recomputed from the H-representation.
pub struct UnitView {
    /// The vertices in unit coordinates.
    pub vertices: Vec<DVector<f64>>,
    /// For each row, the vertices on it.
    pub on_row: Vec<Vec<usize>>,
    /// For each vertex, the rows tight there.
    pub tight: Vec<Vec<usize>>,
    /// The rows of `F` in unit coordinates, normalized.
    pub rows: Vec<DVector<f64>>,
    /// The largest violation of a row by a vertex (a distance in unit
    /// coordinates; ≤ 0 when every vertex is inside).
    pub worst_violation: f64,
}

impl UnitView {
    pub fn new(p: &Polytope, vertices: &[DVector<f64>]) -> UnitView {
        let n = p.dim();
        let mut lo = DVector::from_element(n, f64::INFINITY);
        let mut hi = DVector::from_element(n, f64::NEG_INFINITY);
        for v in vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        let d = DVector::from_fn(n, |j, _| crate::lp::pow2(0.5 * (hi[j] - lo[j])));
        let unit: Vec<DVector<f64>> = vertices.iter().map(|v| v.component_div(&d)).collect();
        let (rows, offsets): (Vec<DVector<f64>>, Vec<f64>) = (0..p.rows())
            .map(|i| {
                let f = p.f().row(i).transpose().component_mul(&d);
                let norm = f.norm().max(f64::MIN_POSITIVE);
                (f / norm, p.g()[i] / norm)
            })
            .unzip();
        let mut on_row = vec![Vec::new(); rows.len()];
        let mut tight = vec![Vec::new(); unit.len()];
        let mut worst_violation = f64::NEG_INFINITY;
        for (k, v) in unit.iter().enumerate() {
            for (i, f) in rows.iter().enumerate() {
                let slack = offsets[i] - f.dot(v);
                worst_violation = worst_violation.max(-slack);
                if slack.abs() <= VERTEX_TIGHT_TOL {
                    tight[k].push(i);
                    on_row[i].push(k);
                }
            }
        }
        UnitView {
            vertices: unit,
            on_row,
            tight,
            rows,
            worst_violation,
        }
    }

    /// Rows whose vertices do not span `n − 1` dimensions: not facets.
    pub fn not_facets(&self) -> Vec<usize> {
        let n = self.rows.first().map_or(0, |r| r.len());
        not_facets(&self.vertices, &self.on_row, n)
    }
}
