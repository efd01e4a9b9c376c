//! The explicit solution (DESIGN.md §2): the critical regions of the IBC
//! LP (10) and the selections on them.
//!
//! - [`cayley`]: the cells of (10), the lower facets of the Cayley polytope;
//! - [`mpqp`]: the least-norm selection where a cell's optimal face is more
//!   than a point;
//! - [`ibc`]: both together, `c*(θ)` and `ρ(θ)` affine on each piece;
//! - [`mplp`]: the cells again, independently, by a multi-parametric LP
//!   that steps between lexicographically optimal bases — the check of
//!   [`cayley`];
//! - [`vertex`]: the vertex LP (17) and its selection on a face of `Ωv`;
//! - [`law`]: the composed law `κ(θ)` on the common refinement;
//! - [`planes`]: one hyperplane per shared facet;
//! - [`check`]: the checks that the regions are right;
//! - [`locate`]: the point-location tree of the table;
//! - [`export`]: the table as C source.

pub mod cayley;
pub mod check;
pub mod export;
pub mod ibc;
pub mod law;
pub mod locate;
pub mod mplp;
pub mod mpqp;
pub mod planes;
pub mod table;
pub mod vertex;

use crate::geometry::polytope::PolytopeError;
use crate::lp::LpError;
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

use crate::sets::certificate::Certificate;
use crate::sets::design::Design;
use crate::system::System;
use std::time::{Duration, Instant};

/// The explicit controller of a design: the IBC pieces, the regions of the
/// composed law, and the checks on them.
#[derive(Debug, Clone)]
pub struct Explicit {
    pub ibc: ibc::IbcPartition,
    pub regions: Vec<law::Region>,
    /// Point location over `regions`, as the table stores it.
    pub tree: ibt_runtime::locate::LocateTree,
    pub checks: Vec<Certificate>,
    /// The regions left if neighbours with the same affine `c` and `κ` were
    /// merged ([`law::merged_count`]).
    pub merged: usize,
    /// Generation time (the checks excluded).
    pub elapsed: Duration,
}

/// What generation reports as it goes (from worker threads).
#[derive(Debug, Clone, Copy)]
pub enum Progress {
    /// A stage starts, with this many items.
    Stage { name: &'static str, items: usize },
    /// One item of the current stage is done.
    Done,
}

/// A progress callback that ignores everything.
pub fn quiet(_: Progress) {}

impl Explicit {
    /// The partition of `Ωv` for `sys` with its sets `d`.
    pub fn build(sys: &System, d: &Design) -> Result<Explicit, ExplicitError> {
        Explicit::build_with(sys, d, &quiet)
    }

    /// [`Explicit::build`], telling `progress` where it is.
    pub fn build_with(
        sys: &System,
        d: &Design,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<Explicit, ExplicitError> {
        let start = Instant::now();
        let ibc = ibc::ibc_partition_with(
            d.inner.f(),
            d.outer.f(),
            &d.inner_vertices.vertices,
            &d.outer_vertices.vertices,
            progress,
        )?;
        let sigma = crate::geometry::hull::extent(&d.outer_vertices.vertices);
        let vertex = vertex::VertexLp::new(
            &sys.a,
            &sys.b,
            d.outer.f(),
            sys.input.f(),
            sys.input.g(),
            &sigma,
        );
        let mut regions = law::compose_with(
            &ibc,
            &vertex,
            &d.lqr.k,
            &d.outer_vertices.vertices,
            progress,
        )?;
        planes::share(&mut regions, &sigma);
        law::choose_forms(&mut regions, law::Sets::of(d));
        let tree = locate::tree(&regions, &d.outer_vertices.vertices)?;
        let elapsed = start.elapsed();
        let merged = law::merged_count(&regions, &sigma, &vertex.input_scale)?;
        let checks = check::partition_checks(&ibc, &regions, &check::CheckData::of(sys, d));
        Ok(Explicit {
            ibc,
            regions,
            tree,
            checks,
            merged,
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
        self.regions[k].kappa(theta, law::Sets::of(d))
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

/// A region cut by the plane `θ3 = … = θn = 0` (the region itself when
/// `n = 2`): its polygon in `(θ1, θ2)` and `c` at the polygon's mean.
#[derive(Debug, Clone)]
pub struct SliceCell {
    pub polygon: Vec<(f64, f64)>,
    pub c: f64,
}

/// Polygons thinner than this (Chebyshev radius, relative to the slice's
/// extent) are where the plane grazes a region: not drawn.
pub const SLICE_THIN_TOL: f64 = 1e-9;

impl Explicit {
    /// The regions in the plane `θ3 = … = θn = 0`, for pictures (none
    /// when `n < 2`).
    pub fn slice(&self) -> Vec<SliceCell> {
        if self.regions.first().is_none_or(|r| r.region.dim() < 2) {
            return Vec::new();
        }
        let scale = self
            .regions
            .iter()
            .map(|r| r.region.g().amax())
            .fold(0.0, f64::max);
        self.regions
            .iter()
            .filter_map(|r| {
                let f = r.region.f().columns(0, 2).into_owned();
                let p = crate::geometry::polytope::Polytope::new(f, r.region.g().clone()).ok()?;
                let (_, radius) = p.chebyshev_ball().ok()?;
                if radius < SLICE_THIN_TOL * scale {
                    return None;
                }
                let v = crate::geometry::hull::vertices(&p.minimal().ok()?)
                    .ok()?
                    .vertices;
                let mean =
                    v.iter().fold(nalgebra::DVector::zeros(2), |s, x| s + x) / v.len() as f64;
                let mut theta = nalgebra::DVector::zeros(r.region.dim());
                theta[0] = mean[0];
                theta[1] = mean[1];
                Some(SliceCell {
                    polygon: v.iter().map(|x| (x[0], x[1])).collect(),
                    c: r.c(&theta).clamp(0.0, 1.0),
                })
            })
            .collect()
    }
}
