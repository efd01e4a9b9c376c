//! `ibt`: the offline side of Interpolation-Based Tracking (Soyer, Olaru,
//! Fang, ECC 2020). From a system file it computes the LQR gain, the inner
//! set `Ωo = O∞` and the outer set `Ωv = C_N(Ωo)` with certificates, runs
//! the fully online controller, and builds the explicit law and its table.
//!
//! Folders, bottom up (each uses only those before it; DESIGN.md §5):
//! - [`lp`]: our own dense simplex (exact bases) for every LP, scaled and
//!   verified, and the exact active-set QP;
//! - [`geometry`]: polytopes, vertices and hulls, the face lattice and
//!   volume, projections;
//! - [`system`]: system files, parsed and validated;
//! - [`sets`]: the LQR gain, `O∞`, `C_N`, their certificates, the design;
//! - [`online`]: the fully online controller and clarabel, the independent
//!   solver;
//! - [`explicit`]: the critical regions of the IBC and vertex LPs, the
//!   composed law, its checks, the table file;
//! - [`sim`]: scenarios, the closed-loop simulator, pictures.

// Index loops mirror the equations (rows i, columns j) in numerical code.
#![allow(clippy::needless_range_loop)]

pub mod explicit;
pub mod geometry;
pub mod lp;
pub mod online;
pub mod sets;
pub mod sim;
pub mod system;

/// For the unit tests: a fixed pseudo-random sequence uniform in `[0, 1)`
/// (a linear congruential generator: no dependency, the same numbers on
/// every machine).
#[cfg(test)]
pub(crate) fn test_uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}
