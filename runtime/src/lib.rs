//! `ibt-runtime`: the deployable side of ibt.
//!
//! `no_std`; `alloc` is used only when data are loaded, never inside a
//! control step. This crate holds what a controller needs at run time:
//!
//! - [`controller`]: the system data (A, B, K, the normalized outer and
//!   inner sets, the input set, the governor weight);
//! - [`problem`]: the assembly of the online problems, written once so that
//!   the runtime's own solver and the generator's reference solver solve
//!   the very same problem;
//! - [`table`]: the table file, loading and the stored law;
//! - [`locate`]: the point-location tree;
//! - [`qp`]: the dense QP solver of the governor;
//! - [`clipped`]: the standard governor of a single-input system;
//! - [`governor`]: the extended governor's lexicographic stages;
//! - [`steady_state`]: the admissible steady states, the reference
//!   pre-filter;
//! - [`control`]: the control step.
#![no_std]

extern crate alloc;

pub mod clipped;
pub mod control;
pub mod controller;
pub mod governor;
pub mod locate;
pub mod matrix;
pub mod polytope;
pub mod problem;
pub mod qp;
pub mod steady_state;
pub mod table;

pub use controller::{ControllerData, DataError};
pub use matrix::Matrix;
pub use polytope::NormalizedPolytope;
pub use table::{Table, TableError};

/// For the unit tests: a fixed pseudo-random sequence of numbers in
/// `[−1, 1)` (a linear congruential generator: no dependency, the same
/// numbers on every machine).
#[cfg(test)]
pub(crate) fn test_sequence(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}
