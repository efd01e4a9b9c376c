//! The offline sets of the paper: the LQR gain ([`lqr`]), `Ωo = O∞` and
//! `Ωv = C_N(Ωo)` ([`invariant`]), their LP certificates
//! ([`certificate`]) and the whole design in unit-size coordinates
//! ([`design`]). Built on [`crate::geometry`] and [`crate::system`].

pub mod certificate;
pub mod design;
pub mod invariant;
pub mod lqr;
