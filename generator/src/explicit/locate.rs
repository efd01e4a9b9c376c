//! Building the point-location tree of a table ([`ibt_runtime::locate`]).
//!
//! The tree splits the regions by hyperplanes taken from their own facets,
//! as Tøndel, Johansen and Bemporad do: at each node, the facet that
//! leaves the fewest regions on its fuller side. A region goes to a side
//! when its part inside the node's cell reaches into that side (by more
//! than round-off, [`SPLIT_EPS`]); a region that straddles the split goes
//! to both. The choice of split is scored on the regions' vertices; the
//! side of a region that straddles the chosen split is then decided
//! exactly by LPs over the region intersected with the node's cell.
//!
//! A region that only touches a side is not sent there. Around a point
//! where `Ωo` touches `∂Ωv` the regions form a fan whose every facet passes
//! through its apex; sending touching regions across would put every region
//! on both sides of every split. Nothing is lost: the regions that reach
//! into a side cover it (the partition covers `Ωv`; the touching parts have
//! no volume). Leaves keep region order. Should round-off ever leave a point
//! of `Ωv` in no region of its leaf, the runtime falls back to sequential
//! search ([`ibt_runtime::Table::locate`]); the tests count those.

use super::law::Region;
use super::ExplicitError;
use crate::geometry::polytope::{Polytope, Support};
use ibt_runtime::locate::{LocateTree, Node, LOCATE_TOL};
use nalgebra::DMatrix;
use nalgebra::DVector;
use rayon::prelude::*;

/// A leaf holds at most this many regions unless no split separates them:
/// testing two regions' rows costs about what two more levels would.
pub const LEAF_SIZE: usize = 2;
/// Splits stop at this depth (the runtime refuses deeper trees).
pub const MAX_DEPTH: u32 = 64;
/// A region reaches a side of a split when it passes the split by more
/// than this, relative to the width of `Ωv` across the split: above the
/// round-off of vertices and LP optima (~1e-14), and a thousand times below
/// the runtime's tolerance, so a point in a sliver left out is still within
/// the tolerance of the regions kept.
pub const SPLIT_EPS: f64 = 1e-12;
/// At most this many facets are tried as the split of one node, evenly
/// spread over its regions' facets (the tree's quality barely changes
/// beyond it; its build time grows with it).
pub const MAX_CANDIDATES: usize = 96;
/// A node with at least this many regions tries its candidate splits in
/// parallel; smaller ones cost less than handing them out.
pub const PARALLEL_NODE: usize = 64;

/// The tree over `regions`, a partition of `Ωv` with vertices `outer`.
pub fn tree(regions: &[Region], outer: &[DVector<f64>]) -> Result<LocateTree, ExplicitError> {
    let vertices: Vec<Vec<DVector<f64>>> = regions.iter().map(|r| r.vertices.clone()).collect();
    if vertices.iter().any(|v| v.is_empty()) {
        return Err(ExplicitError::Geometry(
            "a region has no vertices; no point location".into(),
        ));
    }
    // Every split is a region's facet: its SPLIT_EPS once per facet, not
    // once per node that tries it.
    let eps = regions
        .par_iter()
        .map(|r| {
            (0..r.region.rows())
                .map(|i| {
                    let (lo, hi) = range(outer, &r.region.f().row(i).transpose());
                    SPLIT_EPS * (hi - lo)
                })
                .collect()
        })
        .collect();
    let b = Builder {
        regions,
        vertices: &vertices,
        eps,
    };
    b.grow((0..regions.len() as u32).collect(), &[], 0)
}

struct Builder<'a> {
    regions: &'a [Region],
    vertices: &'a [Vec<DVector<f64>>],
    /// [`SPLIT_EPS`] times the width of `Ωv` across each region's facets.
    eps: Vec<Vec<f64>>,
}

/// A split: the hyperplane `a'θ ≤ b`, its margin, and the regions on each
/// side.
struct Split {
    a: DVector<f64>,
    b: f64,
    eps: f64,
    below: Vec<u32>,
    above: Vec<u32>,
}

/// An empty tree, to append nodes to.
fn empty() -> LocateTree {
    LocateTree {
        tolerance: LOCATE_TOL,
        nodes: Vec::new(),
        planes: Vec::new(),
        candidates: Vec::new(),
        depth: 0,
        widest_leaf: 0,
    }
}

/// Appends `sub`, a tree of its own, to `tree`: its node, plane and
/// candidate indices shifted past `tree`'s. A tree built as node, then
/// the subtree below, then the one above is node for node the tree a
/// depth-first walk would have built in place.
fn append(tree: &mut LocateTree, sub: LocateTree, n: usize) {
    let (nodes, planes, candidates) = (
        tree.nodes.len() as u32,
        (tree.planes.len() / (n + 1)) as u32,
        tree.candidates.len() as u32,
    );
    tree.nodes
        .extend(sub.nodes.into_iter().map(|node| match node {
            Node::Split {
                plane,
                below,
                above,
            } => Node::Split {
                plane: plane + planes,
                below: below + nodes,
                above: above + nodes,
            },
            Node::Leaf { first, len } => Node::Leaf {
                first: first + candidates,
                len,
            },
        }));
    tree.planes.extend(sub.planes);
    tree.candidates.extend(sub.candidates);
    tree.depth = tree.depth.max(sub.depth);
    tree.widest_leaf = tree.widest_leaf.max(sub.widest_leaf);
}

impl Builder<'_> {
    /// The subtree of `regions` in the cell `cell` (rows `a'θ ≤ b`) at
    /// depth `depth`, its root first.
    fn grow(
        &self,
        regions: Vec<u32>,
        cell: &[(DVector<f64>, f64)],
        depth: u32,
    ) -> Result<LocateTree, ExplicitError> {
        let split = match self.best_split(&regions) {
            Some(s) if regions.len() > LEAF_SIZE && depth < MAX_DEPTH => {
                Some(self.in_cell(s, cell)?)
            }
            _ => None,
        };
        // The exact sides may separate less than the vertices promised.
        let split = split.filter(|s| s.below.len().max(s.above.len()) < regions.len());
        let mut tree = empty();
        let Some(s) = split else {
            tree.nodes.push(Node::Leaf {
                first: 0,
                len: regions.len() as u32,
            });
            tree.depth = depth;
            tree.widest_leaf = regions.len() as u32;
            tree.candidates = regions;
            return Ok(tree);
        };
        let n = s.a.len();
        tree.planes.extend(s.a.iter().copied());
        tree.planes.push(s.b);
        tree.nodes.push(Node::Leaf { first: 0, len: 0 }); // replaced below
        let (mut below_cell, mut above_cell) = (cell.to_vec(), cell.to_vec());
        below_cell.push((s.a.clone(), s.b));
        above_cell.push((-&s.a, -s.b));
        let grow_below = || self.grow(s.below, &below_cell, depth + 1);
        let grow_above = || self.grow(s.above, &above_cell, depth + 1);
        // The two sides of a big node in parallel; spliced in the same
        // order either way, so the tree does not depend on the threads.
        let (below, above) = if regions.len() >= PARALLEL_NODE {
            rayon::join(grow_below, grow_above)
        } else {
            (grow_below(), grow_above())
        };
        let below_root = tree.nodes.len() as u32;
        append(&mut tree, below?, n);
        let above_root = tree.nodes.len() as u32;
        append(&mut tree, above?, n);
        tree.nodes[0] = Node::Split {
            plane: 0,
            below: below_root,
            above: above_root,
        };
        Ok(tree)
    }

    /// `s` with the sides of the regions that straddle it decided on their
    /// parts inside `cell`: LPs for the least and greatest `a'θ` there.
    fn in_cell(&self, s: Split, cell: &[(DVector<f64>, f64)]) -> Result<Split, ExplicitError> {
        let eps = s.eps;
        // In region order, as both sides are.
        let straddling: Vec<u32> = s
            .below
            .iter()
            .copied()
            .filter(|k| s.above.binary_search(k).is_ok())
            .collect();
        let sides = straddling
            .par_iter()
            .map(|&k| {
                let p = with_cell(&self.regions[k as usize].region, cell)?;
                // Empty, or an LP that cannot tell (seen: a region that only
                // touches the cell, whose infeasibility certificate was
                // −1.5e-10, too weak to certify): kept on both sides,
                // which is always safe — a leaf only has to hold every
                // region that reaches into it.
                let reach = |d: DVector<f64>| match p.support(&d) {
                    Ok(Support::Finite(h)) => Some(h),
                    _ => None,
                };
                let (hi, lo) = (reach(s.a.clone()), reach(-&s.a).map(|v| -v));
                Ok(match (lo, hi) {
                    (Some(lo), Some(hi)) => (lo < s.b - eps, hi > s.b + eps),
                    _ => (false, false),
                })
            })
            .collect::<Result<Vec<_>, ExplicitError>>()?;
        let side = |k: u32| straddling.binary_search(&k).ok().map(|i| sides[i]);
        let keep = |k: &u32, below: bool| match side(*k) {
            Some((down, up)) => {
                let (reach, other) = if below { (down, up) } else { (up, down) };
                reach || !other
            }
            None => true,
        };
        Ok(Split {
            below: s.below.iter().filter(|k| keep(k, true)).copied().collect(),
            above: s.above.iter().filter(|k| keep(k, false)).copied().collect(),
            a: s.a,
            b: s.b,
            eps: s.eps,
        })
    }

    /// The facet of one of `regions` that leaves the fewest of them on its
    /// fuller side (then the fewest in all), if that is fewer than all.
    fn best_split(&self, regions: &[u32]) -> Option<Split> {
        let facets: Vec<(u32, usize)> = regions
            .iter()
            .flat_map(|&k| (0..self.regions[k as usize].region.rows()).map(move |i| (k, i)))
            .collect();
        let stride = facets.len().div_ceil(MAX_CANDIDATES).max(1);
        let candidates: Vec<(u32, usize)> = facets.into_iter().step_by(stride).collect();
        let try_split = |&(k, i): &(u32, usize)| {
            let r = &self.regions[k as usize].region;
            let a: DVector<f64> = r.f().row(i).transpose();
            let s = self.split_by(regions, a, r.g()[i], self.eps[k as usize][i]);
            // A split that separates nothing is no candidate.
            (s.below.len().max(s.above.len()) < regions.len())
                .then(|| (split_score(regions.len(), s.below.len(), s.above.len()), s))
        };
        // The candidates of a big node in parallel (its splits are the
        // tree's cost); either way the first of the best scores wins, so
        // the tree does not depend on the number of threads.
        let scored: Vec<Option<((usize, usize), Split)>> = if regions.len() >= PARALLEL_NODE {
            candidates.par_iter().map(try_split).collect()
        } else {
            candidates.iter().map(try_split).collect()
        };
        let mut best: Option<((usize, usize), Split)> = None;
        for (score, s) in scored.into_iter().flatten() {
            if !matches!(&best, Some((q, _)) if *q <= score) {
                best = Some((score, s));
            }
        }
        best.map(|(_, s)| s)
    }

    /// The regions whose vertices reach below `a'θ = b` and those whose
    /// vertices reach above it, by more than [`SPLIT_EPS`]. A region that
    /// reaches neither side goes to both: no region is dropped.
    fn split_by(&self, regions: &[u32], a: DVector<f64>, b: f64, eps: f64) -> Split {
        let (mut below, mut above) = (Vec::new(), Vec::new());
        for &k in regions {
            let (lo, hi) = range(&self.vertices[k as usize], &a);
            let (down, up) = (lo < b - eps, hi > b + eps);
            if down || !up {
                below.push(k);
            }
            if up || !down {
                above.push(k);
            }
        }
        Split {
            a,
            b,
            eps,
            below,
            above,
        }
    }
}

/// What a split costs (less is better): the regions on its fuller side,
/// and a quarter of those it copies to both sides. Measured on the shipped
/// systems: without the copies the triple integrator's tree has 117,000
/// nodes (3.4 MB); weighing them fully leaves leaves of 125 regions; a
/// quarter gives 25,000 nodes and at most 2 regions a leaf.
fn split_score(total: usize, below: usize, above: usize) -> (usize, usize) {
    (
        4 * below.max(above) + (below + above - total),
        below + above,
    )
}

/// The least and greatest `a'v` over `points`.
fn range(points: &[DVector<f64>], a: &DVector<f64>) -> (f64, f64) {
    points
        .iter()
        .map(|v| a.dot(v))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
            (l.min(x), h.max(x))
        })
}

/// `region` with the rows of `cell` added.
fn with_cell(region: &Polytope, cell: &[(DVector<f64>, f64)]) -> Result<Polytope, ExplicitError> {
    let (rows, n) = (region.rows(), region.dim());
    let f = DMatrix::from_fn(rows + cell.len(), n, |i, j| {
        if i < rows {
            region.f()[(i, j)]
        } else {
            cell[i - rows].0[j]
        }
    });
    let g = DVector::from_fn(rows + cell.len(), |i, _| {
        if i < rows {
            region.g()[i]
        } else {
            cell[i - rows].1
        }
    });
    Ok(Polytope::new(f, g)?)
}
