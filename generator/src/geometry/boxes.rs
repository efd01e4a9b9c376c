//! Bounding boxes of many polytopes, bucketed along the first coordinate:
//! which of them may hold a point. The partition checks compare every
//! region with every other at each vertex, and look up `c*` among all the
//! IBC pieces at each next state; over all pairs those scans grew with the
//! square of the region count (a random 3-state system of 6,245 regions
//! spent three quarters of its 25 s there).

use nalgebra::DVector;

/// A point farther than this from a polytope's bounding box, in
/// coordinates scaled by `σ` (where `Ωv` spans about `[−1, 1]ⁿ`), is
/// farther from the polytope: not one of its points, nor a vertex it
/// shares. A thousand times the checks' own tolerance for a shared vertex
/// ([`crate::explicit::check::SHARED_TOL`]), so that a point within that
/// of every row of a region but outside its box (beyond an apex sharper
/// than 1e-3 rad) is the only one ever left out.
pub const BOX_MARGIN: f64 = 1e-6;

/// The boxes, grown by [`BOX_MARGIN`], and for each bucket of the first
/// coordinate the boxes reaching into it, in increasing order.
#[derive(Debug, Clone)]
pub struct BoxIndex {
    sigma: DVector<f64>,
    lo: Vec<DVector<f64>>,
    hi: Vec<DVector<f64>>,
    origin: f64,
    width: f64,
    buckets: Vec<Vec<usize>>,
}

impl BoxIndex {
    /// The boxes of polytopes given by their vertices (each list
    /// non-empty), in coordinates scaled by `σ`.
    pub fn new<'a>(
        vertex_lists: impl Iterator<Item = &'a [DVector<f64>]>,
        sigma: &DVector<f64>,
    ) -> BoxIndex {
        let (mut lo, mut hi) = (Vec::new(), Vec::new());
        for list in vertex_lists {
            let scaled: Vec<DVector<f64>> = list.iter().map(|v| v.component_div(sigma)).collect();
            let bound = |pick: fn(f64, f64) -> f64, grow: f64| {
                DVector::from_fn(sigma.len(), |j, _| {
                    scaled.iter().map(|v| v[j]).fold(scaled[0][j], pick) + grow
                })
            };
            lo.push(bound(f64::min, -BOX_MARGIN));
            hi.push(bound(f64::max, BOX_MARGIN));
        }
        let count = lo.len().max(1);
        let origin = lo.iter().map(|l| l[0]).fold(f64::INFINITY, f64::min);
        let end = hi.iter().map(|h| h[0]).fold(f64::NEG_INFINITY, f64::max);
        let width = if origin.is_finite() && end > origin {
            (end - origin) / count as f64
        } else {
            1.0
        };
        let mut index = BoxIndex {
            sigma: sigma.clone(),
            lo,
            hi,
            origin: if origin.is_finite() { origin } else { 0.0 },
            width,
            buckets: vec![Vec::new(); count],
        };
        for k in 0..index.lo.len() {
            let (first, last) = (index.bucket(index.lo[k][0]), index.bucket(index.hi[k][0]));
            for b in first..=last {
                index.buckets[b].push(k);
            }
        }
        index
    }

    /// The bucket of first coordinate `t` (scaled), clamped to the range.
    fn bucket(&self, t: f64) -> usize {
        let b = ((t - self.origin) / self.width).floor();
        if b.is_nan() || b < 0.0 {
            0
        } else {
            (b as usize).min(self.buckets.len() - 1)
        }
    }

    /// The polytopes whose grown box holds `x`, in increasing order.
    pub fn candidates<'a>(&'a self, x: &'a DVector<f64>) -> impl Iterator<Item = usize> + 'a {
        let scaled = x.component_div(&self.sigma);
        let bucket = self.bucket(scaled[0]);
        self.buckets[bucket].iter().copied().filter(move |&k| {
            (0..scaled.len()).all(|j| self.lo[k][j] <= scaled[j] && scaled[j] <= self.hi[k][j])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The candidates are exactly the boxes (grown by the margin) that
    /// hold the point, against a scan of all of them: random boxes of
    /// every size, points inside, on the edges and outside the range.
    #[test]
    fn candidates_are_the_boxes_that_hold_the_point() {
        let mut uniform = crate::test_uniform(0x9e37_79b9_7f4a_7c15);
        let sigma = DVector::from_vec(vec![2.0, 0.5, 3.0]);
        let lists: Vec<Vec<DVector<f64>>> = (0..300)
            .map(|k| {
                let size = [1e-4, 1e-2, 0.3, 2.0][k % 4];
                let centre = DVector::from_fn(3, |j, _| (2.0 * uniform() - 1.0) * sigma[j]);
                (0..1 + k % 5)
                    .map(|_| {
                        DVector::from_fn(3, |j, _| centre[j] + size * sigma[j] * (uniform() - 0.5))
                    })
                    .collect()
            })
            .collect();
        let index = BoxIndex::new(lists.iter().map(|l| l.as_slice()), &sigma);
        let mut points: Vec<DVector<f64>> = (0..2000)
            .map(|_| DVector::from_fn(3, |j, _| (3.0 * uniform() - 1.5) * sigma[j]))
            .collect();
        // The corners of some boxes, just inside and just outside the margin.
        for l in lists.iter().take(40) {
            let v = &l[0];
            points.push(v.clone());
            points.push(v + DVector::from_element(3, 0.9 * BOX_MARGIN).component_mul(&sigma));
            points.push(v + DVector::from_element(3, 2.0 * BOX_MARGIN).component_mul(&sigma));
        }
        for x in &points {
            let scaled = x.component_div(&sigma);
            let holds = |l: &Vec<DVector<f64>>| {
                (0..3).all(|j| {
                    let s = l.iter().map(|v| v[j] / sigma[j]);
                    let (lo, hi) = s.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
                        (a.min(t), b.max(t))
                    });
                    lo - BOX_MARGIN <= scaled[j] && scaled[j] <= hi + BOX_MARGIN
                })
            };
            let all: Vec<usize> = (0..lists.len()).filter(|&k| holds(&lists[k])).collect();
            let found: Vec<usize> = index.candidates(x).collect();
            assert_eq!(found, all, "at {x}");
        }
    }
}
