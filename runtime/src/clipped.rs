//! The standard governor (7) of a single-input system: the clipped scalar
//! of issue 10 ("with m = 1 the governor is a clipped scalar").
//!
//! With one input the reduced QP `min ½hũ² + qũ s.t. g_i ũ ≤ h_i` is
//! solved exactly by clipping the unconstrained minimizer `−q/h` to the
//! interval the rows leave. The rows `g_i` of (7) are the same at every
//! step (only `h` moves with `x̃` and `α`), so their reciprocals and their
//! signs are found once: a step then takes one pass of products over the
//! rows, where the general solver took two (the rows as written, then
//! relaxed by EXACT_ROOM: [`crate::governor::solve_relaxed`]) with a
//! division per row. That pass decides both: whether the rows as written
//! leave an interval, and the interval of the rows relaxed by the room.
//!
//! When the rows as written leave none, the step needs the least
//! relaxation (the online restoration): [`ClippedScalar::solve`] returns
//! `None` and the control step takes the general path, which computes it.

use crate::qp::finite;
use alloc::vec::Vec;

/// The rows of a one-variable governor, split by sign, with reciprocals.
#[derive(Debug, Clone)]
pub struct ClippedScalar {
    /// Rows `g_i > 0` (upper bounds `ũ ≤ h_i/g_i`) and `g_i < 0` (lower
    /// bounds): the row's index and `1/g_i`.
    upper: Vec<(usize, f64)>,
    lower: Vec<(usize, f64)>,
    /// Rows `g_i = 0`: they hold when `h_i ≥ 0`.
    flat: Vec<usize>,
    /// How many rows (every index above is below it).
    rows: usize,
}

impl ClippedScalar {
    /// For the rows `g` (one entry per row); `None` when a row or its
    /// reciprocal is not finite (a row so small that `1/g_i` overflows
    /// would make `0·∞` a NaN bound, skipped unseen: the general solver
    /// then solves, or refuses, the problem).
    pub fn new(g: &[f64]) -> Option<ClippedScalar> {
        let mut c = ClippedScalar {
            upper: Vec::new(),
            lower: Vec::new(),
            flat: Vec::new(),
            rows: g.len(),
        };
        for (i, &gi) in g.iter().enumerate() {
            if !(gi.is_finite() && (gi == 0.0 || (1.0 / gi).is_finite())) {
                return None;
            }
            if gi > 0.0 {
                c.upper.push((i, 1.0 / gi));
            } else if gi < 0.0 {
                c.lower.push((i, 1.0 / gi));
            } else {
                c.flat.push(i);
            }
        }
        Some(c)
    }

    /// `argmin ½hess·ũ² + lin·ũ` over the rows relaxed by `room`
    /// (`g_i ũ ≤ h_i + room`), when the rows as written leave an interval;
    /// `None` when they leave none, or when the data are not finite or not
    /// convex, or `h` has not one entry per row (the general path then
    /// relaxes, or refuses, exactly).
    pub fn solve(&self, hess: f64, lin: f64, h: &[f64], room: f64) -> Option<f64> {
        if !(hess.is_finite() && hess > 0.0 && lin.is_finite() && room >= 0.0) {
            return None;
        }
        // Finite h and reciprocals: no bound is NaN (a NaN would be
        // skipped by min and max), and the relaxed interval contains the
        // one as written (rounding is monotone), so it is never empty.
        if h.len() != self.rows || !finite(h) {
            return None;
        }
        // Plain comparisons, not `f64::min`/`max`: no NaN to handle.
        let (mut hi, mut hi_room) = (f64::INFINITY, f64::INFINITY);
        for &(i, r) in &self.upper {
            let (b, b_room) = (h[i] * r, (h[i] + room) * r);
            hi = if b < hi { b } else { hi };
            hi_room = if b_room < hi_room { b_room } else { hi_room };
        }
        let (mut lo, mut lo_room) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for &(i, r) in &self.lower {
            let (b, b_room) = (h[i] * r, (h[i] + room) * r);
            lo = if b > lo { b } else { lo };
            lo_room = if b_room > lo_room { b_room } else { lo_room };
        }
        let flat = self.flat.iter().all(|&i| h[i] >= 0.0);
        (flat && lo <= hi).then(|| (-lin / hess).max(lo_room).min(hi_room))
    }
}
