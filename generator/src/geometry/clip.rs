//! A polytope given by its vertices, cut by a halfspace, exactly where its
//! H-representation would be ill-posed.
//!
//! Vertices recomputed from rows carry the rows' conditioning: where planes
//! meet at angles of 1e-6 (the sliver cells of the IBC LP, all of whose
//! vertex-LP splits pass through one edge, the cell's face of `Ωo`), a
//! vertex solved from them moved 1e-9 out of its cell, into a neighbour
//! whose `c` has slope 1e6. Cutting the vertex list instead keeps every old
//! vertex bit for bit and puts each new one on an edge, by a ratio of two
//! slacks: accurate whatever the angles.
//!
//! Edges come from the incidence (the rows each vertex lies on): two
//! vertices span an edge when no third vertex lies on every row they
//! share (the smallest face holding both is then just the segment) —
//! right on degenerate vertices too, where more than `n` rows meet.

use nalgebra::DVector;

/// A polytope by its vertices and, per vertex, the rows it lies on (sorted
/// row identifiers; a cut adds its own).
#[derive(Debug, Clone)]
pub struct VertexPolytope {
    pub vertices: Vec<DVector<f64>>,
    pub rows: Vec<Vec<usize>>,
}

impl VertexPolytope {
    /// Whether vertices `a` and `b` span an edge.
    fn is_edge(&self, a: usize, b: usize) -> bool {
        let shared: Vec<usize> = self.rows[a]
            .iter()
            .filter(|r| self.rows[b].binary_search(r).is_ok())
            .copied()
            .collect();
        !shared.is_empty()
            && (0..self.vertices.len()).all(|z| {
                z == a || z == b || !shared.iter().all(|r| self.rows[z].binary_search(r).is_ok())
            })
    }

    /// The part where `slack ≥ 0`, given the slack at each vertex (a vertex
    /// within `tol` of 0 is on the cut, and gains row `row`). The new
    /// vertices are where edges from a vertex inside to one outside cross
    /// the cut. Empty when no vertex is inside.
    pub fn cut(&self, slack: &[f64], tol: f64, row: usize) -> VertexPolytope {
        let inside = |k: usize| slack[k] > tol;
        let outside = |k: usize| slack[k] < -tol;
        let mut out = VertexPolytope {
            vertices: Vec::new(),
            rows: Vec::new(),
        };
        if !(0..self.vertices.len()).any(inside) {
            return out;
        }
        for k in 0..self.vertices.len() {
            if outside(k) {
                continue;
            }
            out.vertices.push(self.vertices[k].clone());
            let mut rows = self.rows[k].clone();
            if !inside(k) {
                rows.push(row);
            }
            out.rows.push(sorted(rows));
        }
        for a in (0..self.vertices.len()).filter(|&a| inside(a)) {
            for b in (0..self.vertices.len()).filter(|&b| outside(b)) {
                if !self.is_edge(a, b) {
                    continue;
                }
                // slack is affine along the edge: 0 at t = s_a/(s_a − s_b).
                let t = slack[a] / (slack[a] - slack[b]);
                let (va, vb) = (&self.vertices[a], &self.vertices[b]);
                out.vertices.push(va + (vb - va) * t);
                let mut rows: Vec<usize> = self.rows[a]
                    .iter()
                    .filter(|r| self.rows[b].binary_search(r).is_ok())
                    .copied()
                    .collect();
                rows.push(row);
                out.rows.push(sorted(rows));
            }
        }
        out
    }
}

impl VertexPolytope {
    /// The vertices with those closer than `rel` times the vertices' spread
    /// in every coordinate merged into the first of them, their rows
    /// united. A cut within round-off of a vertex, though outside the
    /// slack's tolerance, puts new points a hair from it (seen: 2.7e-10
    /// along edges of length 1): as separate vertices they make a facet
    /// out of round-off. Relative per coordinate, so units do not matter.
    pub fn merged(self, rel: f64) -> VertexPolytope {
        let Some(first) = self.vertices.first() else {
            return self;
        };
        let spread = DVector::from_fn(first.len(), |j, _| {
            let (lo, hi) = self
                .vertices
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v[j]), hi.max(v[j]))
                });
            hi - lo
        });
        let close = |a: &DVector<f64>, b: &DVector<f64>| {
            (0..a.len()).all(|j| (a[j] - b[j]).abs() <= rel * spread[j])
        };
        let mut out = VertexPolytope {
            vertices: Vec::new(),
            rows: Vec::new(),
        };
        for (v, rows) in self.vertices.into_iter().zip(self.rows) {
            match out.vertices.iter().position(|u| close(u, &v)) {
                Some(k) => {
                    let mut united = out.rows[k].clone();
                    united.extend(rows);
                    out.rows[k] = sorted(united);
                }
                None => {
                    out.vertices.push(v);
                    out.rows.push(rows);
                }
            }
        }
        out
    }
}

fn sorted(mut rows: Vec<usize>) -> Vec<usize> {
    rows.sort_unstable();
    rows.dedup();
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> VertexPolytope {
        // [0, 1]³, rows 0..6: x ≥ 0, x ≤ 1, y ≥ 0, y ≤ 1, z ≥ 0, z ≤ 1.
        let mut vertices = Vec::new();
        let mut rows = Vec::new();
        for k in 0..8 {
            let v = DVector::from_fn(3, |i, _| ((k >> i) & 1) as f64);
            rows.push((0..3).map(|i| 2 * i + ((k >> i) & 1)).collect());
            vertices.push(v);
        }
        VertexPolytope { vertices, rows }
    }

    #[test]
    fn a_corner_cut_off_a_cube_is_a_tetrahedron_and_the_rest() {
        let c = cube();
        // x + y + z ≤ 1/2 keeps a corner: slack ½ − Σx.
        let slack: Vec<f64> = c.vertices.iter().map(|v| 0.5 - v.sum()).collect();
        let corner = c.cut(&slack, 1e-12, 6);
        assert_eq!(corner.vertices.len(), 4);
        for v in &corner.vertices[1..] {
            assert!((v.sum() - 0.5).abs() < 1e-15 && v.amin() >= 0.0);
        }
        // The rest: 7 old vertices and 3 new ones.
        let minus: Vec<f64> = slack.iter().map(|s| -s).collect();
        let rest = c.cut(&minus, 1e-12, 7);
        assert_eq!(rest.vertices.len(), 10);
    }

    #[test]
    fn a_cut_a_hair_from_a_vertex_merges_into_it() {
        let c = cube();
        // x + y ≤ 1 + 1e-13 (slack beyond the tolerance 1e-14 at the four
        // vertices with x + y = 1): the new points 1e-13 from those merge
        // into them, which gain the cut's row — a prism, not a sliver.
        let slack: Vec<f64> = c
            .vertices
            .iter()
            .map(|v| 1.0 + 1e-13 - v[0] - v[1])
            .collect();
        let cut = c.cut(&slack, 1e-14, 6);
        assert_eq!(cut.vertices.len(), 10);
        let merged = cut.merged(1e-9);
        assert_eq!(merged.vertices.len(), 6);
        assert!(merged.rows.iter().filter(|r| r.contains(&6)).count() == 4);
    }

    #[test]
    fn a_cut_through_vertices_adds_none_between_them() {
        let c = cube();
        // x ≤ y: through the four vertices with x = y; the diagonal faces
        // are not edges, so the cut adds no vertex.
        let slack: Vec<f64> = c.vertices.iter().map(|v| v[1] - v[0]).collect();
        let half = c.cut(&slack, 1e-12, 6);
        assert_eq!(half.vertices.len(), 6);
        assert!(half.vertices.iter().all(|v| v[0] <= v[1]));
    }
}
