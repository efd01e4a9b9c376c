//! The offline design of section V, end to end: the LQR gain `K`, the
//! inner set `Ωo = O∞`, the outer set `Ωv = C_N(Ωo)`, both minimal and
//! normalized, with their certificates and the time each step took.

use crate::geometry::hull::{self, VRep};
use crate::geometry::lattice::Lattice;
use crate::geometry::polytope::{Polytope, PolytopeError, Support};
use crate::lp::pow2;
use crate::sets::certificate::{self, Certificate};
use crate::sets::invariant::{inner_set, outer_set, Horizon, OuterReport, SetError};
use crate::sets::lqr::{lqr, Lqr, LqrError};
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
    #[error("{0}")]
    Geometry(#[from] PolytopeError),
}

/// Where [`Design::compute_with`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Step `step` of the outer-set recursion is done; `facets` so far.
    OuterStep { step: usize, facets: usize },
    /// Enumerating the vertices of both sets, and their volumes.
    Vertices,
    /// Running the certificates.
    Certificates,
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
    /// The design of `sys`, computed in the coordinates of [`Scaling`] and
    /// mapped back; the certificates run on the mapped sets, in the user's
    /// units, which is what the controller uses.
    pub fn compute(sys: &System) -> Result<Design, DesignError> {
        Design::compute_with(sys, &mut |_| {})
    }

    /// [`Design::compute`], telling `progress` where it is.
    pub fn compute_with(
        sys: &System,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Design, DesignError> {
        let mut timings = Timings::default();
        let scaling = Scaling::of(sys)?;
        let hat = scaling.system(sys);
        let t = Instant::now();
        let lqr_hat = lqr(&hat.a, &hat.b, &hat.q_lqr, &hat.r_lqr)?;
        let lqr = scaling.lqr(&lqr_hat);
        timings.lqr = t.elapsed();

        let t = Instant::now();
        let ak_hat = &hat.a - &hat.b * &lqr_hat.k;
        let (inner_hat, inner_steps) =
            inner_set(&ak_hat, &lqr_hat.k, &hat.state, &hat.input).map_err(DesignError::Inner)?;
        let inner_hat = inner_hat
            .normalized()
            .map_err(|e| DesignError::Inner(e.into()))?;
        timings.inner = t.elapsed();

        let t = Instant::now();
        let (outer_hat, outer_report) = outer_set(
            &inner_hat,
            &hat.a,
            &hat.b,
            &hat.state,
            &hat.input,
            Horizon {
                steps: sys.steps,
                max_facets: sys.max_facets,
            },
            &mut |step, facets| progress(Progress::OuterStep { step, facets }),
        )
        .map_err(DesignError::Outer)?;
        let outer_hat = outer_hat
            .normalized()
            .map_err(|e| DesignError::Outer(e.into()))?;
        timings.outer = t.elapsed();

        progress(Progress::Vertices);
        let t = Instant::now();
        let volume = |p: &Polytope, v: &VRep| {
            Lattice::new(&v.on_rows(p.rows()), p.dim()).volume(&v.vertices)
        };
        let inner_vertices = hull::vertices(&inner_hat)?;
        let outer_vertices = hull::vertices(&outer_hat)?;
        let inner_volume = volume(&inner_hat, &inner_vertices) * scaling.det_x();
        let outer_volume = volume(&outer_hat, &outer_vertices) * scaling.det_x();
        let (inner, inner_vertices) = scaling.set(&inner_hat, inner_vertices);
        let (outer, outer_vertices) = scaling.set(&outer_hat, outer_vertices);
        timings.vertices = t.elapsed();

        let ak = &sys.a - &sys.b * &lqr.k;

        progress(Progress::Certificates);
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
            certificate::volume(
                "inner set volume (independent estimate)",
                &inner,
                inner_volume,
            )?,
            certificate::volume(
                "outer set volume (independent estimate)",
                &outer,
                outer_volume,
            )?,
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

/// The half extent of `p` along each coordinate, rounded to a power of
/// two (an exact scaling): the unit of that coordinate in which `p` is
/// about the unit box.
pub fn half_extent(p: &Polytope) -> Result<DVector<f64>, PolytopeError> {
    Ok(exact_half_extent(p)?.map(pow2))
}

/// The half extent of `p` along each coordinate, `(max x_i − min x_i)/2`,
/// by two support LPs each.
pub fn exact_half_extent(p: &Polytope) -> Result<DVector<f64>, PolytopeError> {
    let n = p.dim();
    let mut e = DVector::zeros(n);
    for i in 0..n {
        let mut d = DVector::zeros(n);
        d[i] = 1.0;
        let hi = p.support(&d)?;
        let lo = p.support(&-&d)?;
        match (hi, lo) {
            (Support::Finite(h), Support::Finite(l)) => e[i] = 0.5 * (h + l),
            _ => return Err(PolytopeError::Unbounded),
        }
    }
    Ok(e)
}

/// Coordinates in which `X` and `U` have unit size: `x = Dx x̂`, `u = Du û`
/// with `Dx`, `Du` diagonal, each entry the power of two nearest the half
/// extent of `X` (`U`) along that axis. Every tolerance of the geometry is
/// then relative to the sets, so the design does not depend on the units
/// the system file was written in (DESIGN.md §4); and a power of two
/// scales without round-off, so a system rescaled by powers of two gives
/// bit-for-bit the transformed design.
#[derive(Debug, Clone)]
pub struct Scaling {
    pub dx: DVector<f64>,
    pub du: DVector<f64>,
    /// The LQR weights are divided by this common power of two, which
    /// leaves `K` unchanged and keeps the Riccati iteration at unit size.
    pub weight: f64,
}

impl Scaling {
    pub fn of(sys: &System) -> Result<Scaling, PolytopeError> {
        let dx = half_extent(&sys.state)?;
        let du = half_extent(&sys.input)?;
        let q = DMatrix::from_diagonal(&dx) * &sys.q_lqr * DMatrix::from_diagonal(&dx);
        let r = DMatrix::from_diagonal(&du) * &sys.r_lqr * DMatrix::from_diagonal(&du);
        let weight = pow2(q.amax().max(r.amax()));
        Ok(Scaling { dx, du, weight })
    }

    /// The system in the scaled coordinates: `Â = Dx⁻¹ A Dx`,
    /// `B̂ = Dx⁻¹ B Du`, `X̂ = {Fx Dx x̂ ≤ gx}`, `Û = {Fu Du û ≤ gu}`,
    /// `Q̂ = Dx Q Dx / w`, `R̂ = Du R Du / w`, `Q̂g = Dx Qg Dx`.
    pub fn system(&self, sys: &System) -> System {
        let dx = DMatrix::from_diagonal(&self.dx);
        let du = DMatrix::from_diagonal(&self.du);
        let dx_inv = DMatrix::from_diagonal(&self.dx.map(|v| 1.0 / v));
        System {
            name: sys.name.clone(),
            a: &dx_inv * &sys.a * &dx,
            b: &dx_inv * &sys.b * &du,
            state: Polytope::new(sys.state.f() * &dx, sys.state.g().clone()).expect("sizes"),
            input: Polytope::new(sys.input.f() * &du, sys.input.g().clone()).expect("sizes"),
            q_lqr: &dx * &sys.q_lqr * &dx / self.weight,
            r_lqr: &du * &sys.r_lqr * &du / self.weight,
            steps: sys.steps,
            max_facets: sys.max_facets,
            q_gov: &dx * &sys.q_gov * &dx,
            smoothing: sys.smoothing,
            rate: sys.rate,
            prefilter: sys.prefilter,
        }
    }

    /// `K = Du K̂ Dx⁻¹` and `P = w Dx⁻¹ P̂ Dx⁻¹` (`w` the weights' divisor).
    pub fn lqr(&self, hat: &Lqr) -> Lqr {
        let du = DMatrix::from_diagonal(&self.du);
        let dx_inv = DMatrix::from_diagonal(&self.dx.map(|v| 1.0 / v));
        Lqr {
            k: &du * &hat.k * &dx_inv,
            p: &dx_inv * &hat.p * &dx_inv * self.weight,
            ..hat.clone()
        }
    }

    /// A set `{F̂ x̂ ≤ g}` and its vertices back in the user's coordinates:
    /// `{F̂ Dx⁻¹ x ≤ g}`, `v = Dx v̂` (the tight rows are the same).
    pub fn set(&self, hat: &Polytope, mut vrep: VRep) -> (Polytope, VRep) {
        let dx_inv = DMatrix::from_diagonal(&self.dx.map(|v| 1.0 / v));
        for v in vrep.vertices.iter_mut() {
            v.component_mul_assign(&self.dx);
        }
        let set = Polytope::new(hat.f() * &dx_inv, hat.g().clone()).expect("sizes");
        (set, vrep)
    }

    pub fn det_x(&self) -> f64 {
        self.dx.iter().product()
    }
}
