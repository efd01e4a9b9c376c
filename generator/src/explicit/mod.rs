//! The explicit solution (DESIGN.md §2): the critical regions of the IBC
//! LP (10) and the selections on them.
//!
//! - [`cayley`]: the cells of (10), the lower facets of the Cayley polytope;
//! - [`mpqp`]: the least-norm selection where a cell's optimal face is more
//!   than a point;
//! - [`ibc`]: both together, `c*(θ)` and `ρ(θ)` affine on each piece;
//! - [`vertex`]: the vertex LP (17) and its selection on a face of `Ωv`;
//! - [`law`]: the composed law `κ(θ)` on the common refinement;
//! - [`check`]: the checks that the regions are right.

pub mod cayley;
pub mod check;
pub mod ibc;
pub mod law;
pub mod mpqp;
pub mod table;
pub mod vertex;

use crate::lp::LpError;
use crate::polytope::PolytopeError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ExplicitError {
    #[error("geometry: {0}")]
    Geometry(String),
    #[error("numerical failure: {0}")]
    Numerical(String),
    #[error("{0}")]
    Polytope(#[from] PolytopeError),
    #[error("{0}")]
    Lp(#[from] LpError),
}

use crate::certificate::Certificate;
use crate::design::Design;
use crate::system::System;
use std::time::{Duration, Instant};

/// The explicit controller of a design: the IBC pieces, the regions of the
/// composed law, and the checks on them.
#[derive(Debug, Clone)]
pub struct Explicit {
    pub ibc: ibc::IbcPartition,
    pub regions: Vec<law::Region>,
    pub checks: Vec<Certificate>,
    /// Generation time (the checks excluded).
    pub elapsed: Duration,
}

impl Explicit {
    /// The partition of `Ωv` for `sys` with its sets `d`.
    pub fn build(sys: &System, d: &Design) -> Result<Explicit, ExplicitError> {
        let start = Instant::now();
        let ibc = ibc::ibc_partition(
            d.inner.f(),
            d.outer.f(),
            &d.inner_vertices.vertices,
            &d.outer_vertices.vertices,
        )?;
        let vertex =
            vertex::VertexLp::new(&sys.a, &sys.b, d.outer.f(), sys.input.f(), sys.input.g());
        let regions = law::compose(&ibc, &vertex, &d.lqr.k, &d.outer_vertices.vertices)?;
        let elapsed = start.elapsed();
        let checks = check::partition_checks(
            &ibc,
            &regions,
            &check::CheckData {
                a: &sys.a,
                b: &sys.b,
                fv: d.outer.f(),
                fu: sys.input.f(),
                gu: sys.input.g(),
                outer_volume: d.outer_volume,
                sets: law::Sets {
                    k: &d.lqr.k,
                    fv: d.outer.f(),
                    fo: d.inner.f(),
                },
            },
        );
        Ok(Explicit {
            ibc,
            regions,
            checks,
            elapsed,
        })
    }

    /// `κ` at `θ` on region `k` (the convex-combination form).
    pub fn kappa(
        &self,
        k: usize,
        theta: &nalgebra::DVector<f64>,
        d: &Design,
    ) -> nalgebra::DVector<f64> {
        self.regions[k].kappa(
            theta,
            law::Sets {
                k: &d.lqr.k,
                fv: d.outer.f(),
                fo: d.inner.f(),
            },
        )
    }

    pub fn certified(&self) -> bool {
        self.checks.iter().all(|c| c.ok)
    }

    /// The regions holding `θ` (to `tol`, rows of unit norm): one inside a
    /// region, more on shared facets, none outside `Ωv`.
    pub fn locate(&self, theta: &nalgebra::DVector<f64>, tol: f64) -> Vec<usize> {
        (0..self.regions.len())
            .filter(|&k| self.regions[k].region.violation(theta) <= tol)
            .collect()
    }
}
