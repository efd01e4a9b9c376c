//! Closed-loop simulation: scenario files ([`scenario`]), the simulator
//! and its summary ([`simulate`]), SVG pictures ([`plot`]). Built on
//! [`crate::online`].

pub mod plot;
pub mod scenario;
pub mod simulate;
