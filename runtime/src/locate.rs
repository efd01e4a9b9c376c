//! Point location with a stated worst case (DESIGN.md §4 "Runtime",
//! issue 10 item 2): a binary search tree over hyperplanes, after Tøndel,
//! Johansen and Bemporad, built by the generator and stored in the table.
//!
//! Each node tests `a'θ ≤ b` for one stored hyperplane (facets of the
//! regions). Each leaf lists, in increasing order, the regions that reach
//! the leaf's cell of the tree by more than a margin (a quarter of the
//! tolerance); a point of the cell is then within the tolerance of one of
//! them (the generator's `explicit::locate` says why, and where the
//! runtime falls back to sequential search).
//!
//! Worst case per query: `depth` hyperplane tests, then at most
//! `widest_leaf` regions tested row by row; both are in the table and
//! checked when it is loaded. No allocation, no recursion.

use crate::matrix::{dot, unrolled};
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// A point belongs to a region when it violates none of its rows (unit
/// norm) by more than this: a thousand times the round-off of the regions'
/// rows on the thinnest cells (~1e-12), far below any physical resolution
/// of a normalized state.
pub const LOCATE_TOL: f64 = 1e-9;

/// Loading refuses trees deeper than this (a corrupted table must not make
/// a query walk a long chain).
pub const MAX_TREE_DEPTH: u32 = 128;

/// A node of the tree.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Node {
    /// `a'θ ≤ b` for hyperplane `plane` goes to `below`, otherwise to
    /// `above`. Children come after their parent in the node list, so
    /// every walk ends.
    Split { plane: u32, below: u32, above: u32 },
    /// The regions `candidates[first .. first + len]`.
    Leaf { first: u32, len: u32 },
}

/// The tree as stored and as used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocateTree {
    /// The tolerance the leaves were built for ([`LOCATE_TOL`]).
    pub tolerance: f64,
    /// The root is `nodes[0]`.
    pub nodes: Vec<Node>,
    /// The hyperplanes, `n + 1` numbers each: `a` then `b`.
    pub planes: Vec<f64>,
    /// The leaves' region lists, concatenated.
    pub candidates: Vec<u32>,
    /// The most splits on a path from the root to a leaf.
    pub depth: u32,
    /// The most regions in one leaf.
    pub widest_leaf: u32,
}

/// Why a stored tree is refused; names what is wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TreeError(pub &'static str);

impl LocateTree {
    /// Checks everything a query relies on, so that a query never indexes
    /// out of bounds nor loops: children after their parents, hyperplanes
    /// that exist and are finite, leaves inside the candidate list and
    /// sorted, every candidate a region, every region in some leaf, and the
    /// stated depth and widest leaf the true ones.
    pub fn validate(&self, n: usize, regions: usize) -> Result<(), TreeError> {
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(TreeError("tree: tolerance"));
        }
        if self.nodes.is_empty() {
            return Err(TreeError("tree: no nodes"));
        }
        if self.depth > MAX_TREE_DEPTH {
            return Err(TreeError("tree: depth"));
        }
        if !self.planes.len().is_multiple_of(n + 1) {
            return Err(TreeError("tree: hyperplane list"));
        }
        if !self.planes.iter().all(|v| v.is_finite()) {
            return Err(TreeError("tree: hyperplane not finite"));
        }
        let planes = self.planes.len() / (n + 1);
        let count = self.nodes.len();
        // Depth of each node: children come later, so one forward pass.
        let mut depth: Vec<u32> = alloc::vec![0; count];
        let mut reached = alloc::vec![false; count];
        reached[0] = true;
        let mut listed = alloc::vec![false; regions];
        let (mut deepest, mut widest) = (0u32, 0u32);
        for (i, node) in self.nodes.iter().enumerate() {
            if !reached[i] {
                return Err(TreeError("tree: unreachable node"));
            }
            match *node {
                Node::Split {
                    plane,
                    below,
                    above,
                } => {
                    if plane as usize >= planes {
                        return Err(TreeError("tree: hyperplane index"));
                    }
                    let d = depth[i] + 1;
                    if d > MAX_TREE_DEPTH {
                        return Err(TreeError("tree: depth"));
                    }
                    for child in [below as usize, above as usize] {
                        if child <= i || child >= count {
                            return Err(TreeError("tree: child index"));
                        }
                        depth[child] = depth[child].max(d);
                        reached[child] = true;
                    }
                }
                Node::Leaf { first, len } => {
                    let (first, len) = (first as usize, len as usize);
                    let list = first
                        .checked_add(len)
                        .and_then(|end| self.candidates.get(first..end))
                        .ok_or(TreeError("tree: leaf range"))?;
                    if list.windows(2).any(|w| w[0] >= w[1]) {
                        return Err(TreeError("tree: leaf order"));
                    }
                    for &k in list {
                        *listed
                            .get_mut(k as usize)
                            .ok_or(TreeError("tree: candidate index"))? = true;
                    }
                    deepest = deepest.max(depth[i]);
                    widest = widest.max(len as u32);
                }
            }
        }
        if listed.iter().any(|&l| !l) {
            return Err(TreeError("tree: a region in no leaf"));
        }
        if deepest != self.depth {
            return Err(TreeError("tree: stated depth"));
        }
        if widest != self.widest_leaf {
            return Err(TreeError("tree: stated widest leaf"));
        }
        Ok(())
    }

    /// The candidate regions of the leaf holding `θ` (length n, on a tree
    /// that passed [`LocateTree::validate`] for n).
    pub fn leaf(&self, theta: &[f64]) -> &[u32] {
        let n = theta.len();
        unrolled!(n, N => self.leaf_fixed::<N>(theta), _ => self.leaf_any(theta))
    }

    /// [`LocateTree::leaf`] for any `n`.
    fn leaf_any(&self, theta: &[f64]) -> &[u32] {
        let n = theta.len();
        self.walk(|plane| {
            let p = &self.planes[plane * (n + 1)..][..n + 1];
            dot(&p[..n], theta) <= p[n]
        })
    }

    /// [`LocateTree::leaf`] for `n = N`: each test's products unrolled,
    /// without the length's dispatch at every node (a descent is a chain
    /// of tests, each waiting for the one before).
    fn leaf_fixed<const N: usize>(&self, theta: &[f64]) -> &[u32] {
        let Some(theta) = theta.first_chunk::<N>() else {
            return self.leaf_any(theta);
        };
        self.walk(|plane| {
            let Some((a, b)) = self
                .planes
                .get(plane * (N + 1)..)
                .and_then(|p| p.first_chunk::<N>().zip(p.get(N)))
            else {
                return false; // a plane past the list (none, once validated): above
            };
            let mut v = -0.0;
            for j in 0..N {
                v += a[j] * theta[j];
            }
            v <= *b
        })
    }

    /// The leaf reached when `below(plane)` says on which side of each
    /// split's hyperplane the point lies.
    #[inline(always)]
    fn walk(&self, below: impl Fn(usize) -> bool) -> &[u32] {
        let mut i = 0;
        loop {
            match self.nodes[i] {
                Node::Split {
                    plane,
                    below: to_below,
                    above,
                } => {
                    // A NaN goes above; the caller refuses non-finite input
                    // before it gets here. A select, not a branch: which
                    // side a point falls is as good as random to the
                    // branch predictor.
                    let side = below(plane as usize);
                    i = [above, to_below][usize::from(side)] as usize;
                }
                Node::Leaf { first, len } => {
                    return &self.candidates[first as usize..first as usize + len as usize];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    /// The unrolled descent ([`LocateTree::leaf`] for `n ≤ 8`) reaches the
    /// leaf the plain one reaches, in every dimension it covers and beyond:
    /// a complete tree of depth 3 on pseudo-random hyperplanes, a leaf per
    /// cell, at pseudo-random points (some on a hyperplane's `b`, where
    /// `≤` decides).
    #[test]
    fn unrolled_descent_is_the_plain_one() {
        let mut next = crate::test_sequence(0x5851_f42d_4c95_7f2d);
        for n in 1..=10 {
            let planes: Vec<f64> = (0..7 * (n + 1)).map(|_| next()).collect();
            let mut nodes = Vec::new();
            for i in 0..7u32 {
                nodes.push(Node::Split {
                    plane: i,
                    below: 2 * i + 1,
                    above: 2 * i + 2,
                });
            }
            for leaf in 0..8u32 {
                nodes.push(Node::Leaf {
                    first: leaf,
                    len: 1,
                });
            }
            let tree = LocateTree {
                tolerance: LOCATE_TOL,
                nodes,
                planes,
                candidates: (0..8).collect(),
                depth: 3,
                widest_leaf: 1,
            };
            assert_eq!(tree.validate(n, 8), Ok(()));
            let mut reached = [false; 8];
            for trial in 0..400 {
                let mut theta: Vec<f64> = (0..n).map(|_| 2.0 * next()).collect();
                if trial % 9 == 0 {
                    // On the root's hyperplane when θ₁ alone decides it.
                    theta.iter_mut().skip(1).for_each(|t| *t = 0.0);
                    let (a, b) = (tree.planes[0], tree.planes[n]);
                    theta[0] = b / a;
                }
                let (fast, plain) = (tree.leaf(&theta), tree.leaf_any(&theta));
                assert_eq!(fast, plain, "n = {n}, trial {trial}");
                reached[fast[0] as usize] = true;
            }
            assert!(reached.iter().filter(|&&r| r).count() >= 2, "n = {n}");
        }
        // A tree whose one node is a leaf.
        let single = LocateTree {
            tolerance: LOCATE_TOL,
            nodes: vec![Node::Leaf { first: 0, len: 1 }],
            planes: Vec::new(),
            candidates: vec![0],
            depth: 0,
            widest_leaf: 1,
        };
        assert_eq!(single.leaf(&[0.3, -0.1]), &[0]);
    }
}
