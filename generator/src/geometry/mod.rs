//! Polytopes and their operations: H-polytopes with redundancy removal
//! ([`polytope`]), vertices and hulls ([`hull`]), V-polytopes cut by a
//! halfspace ([`clip`]), the face lattice with the
//! completeness check and the volume ([`lattice`]), projections and the
//! zonotope sums behind `Pre` ([`projection`]), bounding boxes for point
//! queries over many polytopes ([`boxes`]). Built on [`crate::lp`].

pub mod affine;
pub mod boxes;
pub mod clip;
pub mod hull;
pub mod lattice;
pub mod polytope;
pub mod projection;
