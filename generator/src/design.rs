//! The offline design of section V, end to end: the LQR gain `K`, the
//! inner set `Ωo = O∞`, the outer set `Ωv = C_N(Ωo)`, both minimal and
//! normalized, with their certificates and the time each step took.

use crate::certificate::{self, Certificate};
use crate::hull::{self, VRep};
use crate::invariant::{inner_set, outer_set, OuterReport, SetError};
use crate::lattice::Lattice;
use crate::lqr::{lqr, Lqr, LqrError};
use crate::polytope::{Polytope, PolytopeError};
use crate::system::System;
use ibt_runtime::{ControllerData, Matrix, NormalizedPolytope};
use nalgebra::{DMatrix, DVector};
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum DesignError {
    #[error("LQR: {0}")]
    Lqr(#[from] LqrError),
    #[error("inner set: {0}")]
    Inner(SetError),
    #[error("outer set: {0}")]
    Outer(SetError),
    #[error("certificates: {0}")]
    Certificate(#[from] PolytopeError),
}

/// Wall-clock time of each design step.
#[derive(Debug, Clone, Default)]
pub struct Timings {
    pub lqr: Duration,
    pub inner: Duration,
    pub outer: Duration,
    /// Vertex enumeration and volumes of both sets.
    pub vertices: Duration,
    pub certificates: Duration,
}

#[derive(Debug, Clone)]
pub struct Design {
    pub lqr: Lqr,
    /// `Ωo`, normalized: `{Fo x ≤ 1}`.
    pub inner: Polytope,
    /// `Ωv`, normalized: `{Fv x ≤ 1}`.
    pub outer: Polytope,
    /// Gilbert–Tan determinedness index of `O∞`.
    pub inner_steps: usize,
    pub outer_report: OuterReport,
    /// Vertices of `Ωo` and `Ωv`, certified against `inner` and `outer`.
    pub inner_vertices: VRep,
    pub outer_vertices: VRep,
    /// Volumes from the face lattices of those vertex lists.
    pub inner_volume: f64,
    pub outer_volume: f64,
    pub certificates: Vec<Certificate>,
    pub timings: Timings,
}

impl Design {
    pub fn compute(sys: &System) -> Result<Design, DesignError> {
        let mut timings = Timings::default();
        let t = Instant::now();
        let lqr = lqr(&sys.a, &sys.b, &sys.q_lqr, &sys.r_lqr)?;
        timings.lqr = t.elapsed();

        let t = Instant::now();
        let ak = &sys.a - &sys.b * &lqr.k;
        let (inner, inner_steps) =
            inner_set(&ak, &lqr.k, &sys.state, &sys.input).map_err(DesignError::Inner)?;
        let inner = inner
            .normalized()
            .map_err(|e| DesignError::Inner(e.into()))?;
        timings.inner = t.elapsed();

        let t = Instant::now();
        let (outer, outer_report) =
            outer_set(&inner, &sys.a, &sys.b, &sys.state, &sys.input, sys.steps)
                .map_err(DesignError::Outer)?;
        let outer = outer
            .normalized()
            .map_err(|e| DesignError::Outer(e.into()))?;
        timings.outer = t.elapsed();

        let t = Instant::now();
        let inner_vertices = hull::vertices(&inner)?;
        let outer_vertices = hull::vertices(&outer)?;
        let volume = |p: &Polytope, v: &VRep| {
            Lattice::new(&v.vertices, &v.on_rows(p.rows()), p.dim()).volume(&v.vertices)
        };
        let (inner_volume, outer_volume) = (
            volume(&inner, &inner_vertices),
            volume(&outer, &outer_vertices),
        );
        timings.vertices = t.elapsed();

        let t = Instant::now();
        let certificates = vec![
            certificate::inner_invariant(&inner, &ak)?,
            certificate::inner_admissible(&inner, &lqr.k, &sys.state, &sys.input)?,
            certificate::outer_controlled_invariant(
                &outer,
                &outer_vertices.vertices,
                &sys.a,
                &sys.b,
                &sys.input,
            )?,
            certificate::nested(&inner, &outer, &sys.state)?,
            certificate::vertex_list("inner set vertex list complete", &inner, &inner_vertices),
            certificate::vertex_list("outer set vertex list complete", &outer, &outer_vertices),
        ];
        timings.certificates = t.elapsed();
        Ok(Design {
            lqr,
            inner,
            outer,
            inner_steps,
            outer_report,
            inner_vertices,
            outer_vertices,
            inner_volume,
            outer_volume,
            certificates,
            timings,
        })
    }

    pub fn certified(&self) -> bool {
        self.certificates.iter().all(|c| c.ok)
    }

    /// What the runtime needs, in its own types.
    pub fn controller_data(&self, sys: &System) -> ControllerData {
        ControllerData {
            a: to_matrix(&sys.a),
            b: to_matrix(&sys.b),
            k: to_matrix(&self.lqr.k),
            outer: NormalizedPolytope::new(to_matrix(self.outer.f())),
            inner: NormalizedPolytope::new(to_matrix(self.inner.f())),
            fu: to_matrix(sys.input.f()),
            gu: sys.input.g().iter().copied().collect(),
            qg: to_matrix(&sys.q_gov),
        }
    }
}

/// nalgebra (column-major) to the runtime's row-major matrix.
pub fn to_matrix(m: &DMatrix<f64>) -> Matrix {
    let data = (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect();
    Matrix::from_row_major(m.nrows(), m.ncols(), data).expect("sizes agree")
}

pub fn to_dvector(v: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(v)
}
