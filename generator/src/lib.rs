//! `ibt`: the offline side of Interpolation-Based Tracking (Soyer, Olaru,
//! Fang, ECC 2020). From a system file it computes the LQR gain, the inner
//! set `Ωo = O∞` and the outer set `Ωv = C_N(Ωo)` with certificates.
//!
//! Modules, bottom up:
//! - [`simplex`], [`lp`]: our own dense simplex (exact bases) for every LP,
//!   scaled and verified;
//! - [`polytope`]: H-polytopes and their operations;
//! - [`hull`]: vertices (a walk on tight sets); [`lattice`]: the face
//!   lattice, volume and the completeness check; [`projection`]:
//!   projections and the zonotope sums behind `Pre`;
//! - [`lqr`]: the DARE and the gain `K`;
//! - [`invariant`]: `O∞` (Gilbert–Tan) and `C_N` (`Pre(·) ∩ X`);
//! - [`certificate`]: the LP checks of invariance and inclusion, and of
//!   the reported vertex lists;
//! - [`system`]: system files; [`design`]: the whole offline design, in
//!   coordinates where `X` and `U` have unit size;
//! - [`reference`]: clarabel, the independent solver used for cross-checks.

// Index loops mirror the equations (rows i, columns j) in numerical code.
#![allow(clippy::needless_range_loop)]

pub mod certificate;
pub mod design;
pub mod explicit;
pub mod hull;
pub mod invariant;
pub mod lattice;
pub mod lp;
pub mod lqr;
pub mod online;
pub mod plot;
pub mod polytope;
pub mod projection;
pub mod qp;
pub mod reference;
pub mod scenario;
pub mod simplex;
pub mod simulate;
pub mod system;
