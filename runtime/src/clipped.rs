//! The standard governor (7) of a single-input system: the clipped scalar
//! of issue 10 ("with m = 1 the governor is a clipped scalar").
//!
//! With one input the reduced QP `min ½hũ² + qũ s.t. g_i ũ ≤ h_i` is
//! solved exactly by clipping the unconstrained minimizer `−q/h` to the
//! interval the rows leave. In (7) the rows `g_i` are the same at every
//! step and the right-hand sides are affine in the step's data:
//! `h_i = c_i s − q_i'p` with `s = 1 − α` and `p = x̃` (`c_i = 1`; `q_i = 0`
//! for the input rows (7e), `(Fv A)_i` for (7f)). So each row's bound on
//! `ũ` is an affine function of `(p, s)` whose coefficients are found
//! once, `[q_i, c_i, 1]/|g_i|` (the last for the relaxation's room), and a
//! step's interval is a maximum of products over the rows of each sign —
//! the gauge's computation ([`Lanes`]), four rows at a time — one pass
//! where writing `h` and then dividing it row by row took two.
//!
//! The pass decides both: whether the rows as written leave an interval,
//! and the interval of the rows relaxed by the room. When the rows as
//! written leave none, the step needs the least relaxation (the online
//! restoration): [`ClippedScalar::solve`] returns `None` and the control
//! step takes the general path, which computes it.

use crate::matrix::{unrolled, Lanes, LANES};
use alloc::vec;
use alloc::vec::Vec;

/// A step's data are taken only when every product of the pass stays far
/// from overflow (`max|y| · maxᵢ‖rowᵢ‖₁` below this): no bound is then an
/// infinity or a NaN, which the maxima would skip unseen.
const NO_OVERFLOW: f64 = 1e300;

/// The rows of a one-variable governor, split by sign, as bounds affine in
/// the step's data.
#[derive(Debug, Clone)]
pub struct ClippedScalar {
    /// Rows `g_i > 0`: `ũ ≤ −[q_i, c_i, 1]/g_i · y`, with
    /// `y = (p, −s, −room)`.
    upper: Lanes,
    /// Rows `g_i < 0`: `ũ ≥ [q_i, c_i, 1]/|g_i| · y`.
    lower: Lanes,
    /// Rows `g_i = 0`, `[q_i, c_i, 0]`: they hold when `[q_i, c_i]·(p, −s) ≤ 0`.
    flat: Lanes,
    /// `(p, −s)` of the step (`k + 1` entries).
    y: Vec<f64>,
    /// `maxᵢ ‖rowᵢ‖₁` over all three ([`NO_OVERFLOW`]).
    scale: f64,
}

impl ClippedScalar {
    /// For rows `g_i ũ ≤ c_i s − q_i'p` (`g`, `c` one entry per row, `q`
    /// row-major with `k` entries per row); `None` when the shapes do not
    /// agree or a coefficient is not finite (a row so small that `1/g_i`
    /// overflows included: the general solver then solves, or refuses,
    /// the problem).
    pub fn new(g: &[f64], c: &[f64], q: &[f64], k: usize) -> Option<ClippedScalar> {
        if c.len() != g.len() || q.len() != g.len() * k {
            return None;
        }
        let width = k + 2;
        let (mut upper, mut lower, mut flat) = (Vec::new(), Vec::new(), Vec::new());
        let mut scale = 0.0f64;
        for (i, &gi) in g.iter().enumerate() {
            let qi = &q[i * k..(i + 1) * k];
            let (side, by, room) = if gi > 0.0 {
                (&mut upper, gi, 1.0)
            } else if gi < 0.0 {
                (&mut lower, -gi, 1.0)
            } else {
                (&mut flat, 1.0, 0.0)
            };
            let start = side.len();
            side.extend(qi.iter().map(|v| v / by));
            side.push(c[i] / by);
            side.push(room / by);
            let row = &side[start..];
            if !(gi.is_finite() && row.iter().all(|v| v.is_finite())) {
                return None;
            }
            scale = scale.max(row.iter().map(|v| v.abs()).sum());
        }
        Some(ClippedScalar {
            upper: Lanes::repeating(&upper, width),
            lower: Lanes::repeating(&lower, width),
            flat: Lanes::repeating(&flat, width),
            y: vec![0.0; width - 1],
            scale,
        })
    }

    /// The standard governor's rows at `s = 1 − α`, `p = x̃`: `g` the rows of
    /// [`crate::problem::governor_reduced_rows`] (one input), every
    /// `c_i = 1`, `q_i` zero for the input rows and `(Fv A)_i` for the rows
    /// of `Ωv`, which is how [`crate::problem::governor_reduced_data`]
    /// writes their right-hand sides.
    pub fn governor(d: &crate::ControllerData, g: &[f64]) -> Option<ClippedScalar> {
        let (n, pu) = (d.n(), d.gu.len());
        if d.m() != 1 || g.len() != pu + d.outer.facets() {
            return None;
        }
        let mut q = vec![0.0; g.len() * n];
        for i in 0..d.outer.facets() {
            let fv = d.outer.f().row(i);
            for j in 0..n {
                q[(pu + i) * n + j] = (0..n).map(|k| fv[k] * d.a.get(k, j)).sum();
            }
        }
        ClippedScalar::new(g, &vec![1.0; g.len()], &q, n)
    }

    /// `argmin ½hess·ũ² + lin·ũ` over the rows at `(s, p)` relaxed by
    /// `room` (`g_i ũ ≤ c_i s − q_i'p + room`), when the rows as written
    /// leave an interval; `None` when they leave none, or when the data are
    /// not finite or not convex, or `p` has not `k` entries (the general
    /// path then relaxes, or refuses, exactly). No allocation.
    pub fn solve(&mut self, hess: f64, lin: f64, s: f64, p: &[f64], room: f64) -> Option<f64> {
        let width = self.y.len() + 1;
        if !(hess.is_finite() && hess > 0.0 && lin.is_finite() && room >= 0.0)
            || p.len() + 2 != width
        {
            return None;
        }
        // `f64::max` passes over a NaN: finiteness first, then the size.
        if !(s.is_finite() && room.is_finite() && p.iter().all(|v| v.is_finite())) {
            return None;
        }
        let size = p.iter().fold(s.abs().max(room), |a, v| a.max(v.abs()));
        if size * self.scale >= NO_OVERFLOW {
            return None;
        }
        self.y[..width - 2].copy_from_slice(p);
        self.y[width - 2] = -s;
        let y = &self.y[..];
        let pass = |set: &Lanes| {
            unrolled!(width, W => maxima::<W>(set, width, y, room),
                _ => maxima::<0>(set, width, y, room))
        };
        // Finite products (NO_OVERFLOW): no bound is NaN, and the relaxed
        // interval contains the one as written.
        let (hi, hi_room) = pass(&self.upper);
        let (hi, hi_room) = (-hi, -hi_room);
        let (lo, lo_room) = pass(&self.lower);
        let flat = self.flat.rows() == 0 || pass(&self.flat).0 <= 0.0;
        (flat && lo <= hi).then(|| (-lin / hess).max(lo_room).min(hi_room))
    }
}

/// Over the rows `[a, r]` of `set` (`width` entries, `W = width` when known
/// at compile time, else 0): `maxᵢ a_i·y` (the rows as written) and
/// `maxᵢ (a_i·y − r_i·room)` (relaxed), `−∞` for no rows — in one pass,
/// four rows at a time. The relaxed product adds one non-positive term to
/// the written one, and rounding is monotone: it is never the larger.
fn maxima<const W: usize>(set: &Lanes, width: usize, y: &[f64], room: f64) -> (f64, f64) {
    let w = if W > 0 { W } else { width };
    let mut written = [f64::NEG_INFINITY; LANES];
    let mut relaxed = [f64::NEG_INFINITY; LANES];
    for block in set.blocks().chunks_exact(LANES * w) {
        let mut v = [-0.0f64; LANES];
        for (j, &yj) in y.iter().enumerate().take(w - 1) {
            for l in 0..LANES {
                v[l] += block[j * LANES + l] * yj;
            }
        }
        for l in 0..LANES {
            let r = v[l] + block[(w - 1) * LANES + l] * -room;
            // Plain comparisons: no NaN to handle.
            written[l] = if v[l] > written[l] { v[l] } else { written[l] };
            relaxed[l] = if r > relaxed[l] { r } else { relaxed[l] };
        }
    }
    let most = |v: [f64; LANES]| {
        v.into_iter()
            .fold(f64::NEG_INFINITY, |a, x| if x > a { x } else { a })
    };
    (most(written), most(relaxed))
}
