//! The vertex-control LP (17) parametrically on a face of `Ωv`, with the
//! online controller's selection (least `‖diag(gu)⁻¹ Fu w‖` on the optimal
//! face), DESIGN.md §2–§3.
//!
//! `θv = ρ/c` lies on the face `Fv` of the IBC cell (the Cayley facet joins
//! a face of `Ωo` to a face of `Ωv`), so (17) is needed only there: on a
//! face of dimension `d`, in coordinates `y = y₀ + T s`, `s ∈ Φ ⊂ R^d`.
//!
//! At a seed the LP gives a dual vector `ŷ`. Its right-hand side is affine
//! in `y` and its dual feasible set does not depend on `y`, so
//! `ℓ(y) = −ŷ'b(y) ≤ λ*(y)` everywhere (weak duality), with equality at the
//! seed. Where `w` is feasible with `λ = ℓ(y)`, `ℓ(y) = λ*(y)`: the second
//! stage with `λ` fixed at `ℓ` is an ordinary parametric least-norm QP
//! ([`super::mpqp`]), whose critical regions are where its law is feasible
//! and optimal — pieces of the selected `w(y)`. The rows with `ŷ_i > 0` are
//! tight at every optimum there (complementary slackness): the implicit
//! equalities of that QP.

use super::mpqp::{explore, LeastNorm, Piece};
use super::ExplicitError;
use crate::geometry::hull;
use crate::geometry::polytope::{affine_basis, Polytope};
use crate::lp::{Lp, LpStatus};
use nalgebra::{DMatrix, DVector};

/// A dual multiplier above this, relative to the largest, makes its row an
/// implicit equality of the second stage.
pub const DUAL_SUPPORT_TOL: f64 = 1e-9;
/// `ℓ` must reproduce the LP's optimum at the seed to this (λ is
/// dimensionless, in [0, 1]).
pub const DUALITY_GAP_TOL: f64 = 1e-9;

/// The data of (17).
#[derive(Debug, Clone)]
pub struct VertexLp {
    /// `Fv A` and `Fv B`.
    pub fv_a: DMatrix<f64>,
    pub fv_b: DMatrix<f64>,
    pub fu: DMatrix<f64>,
    pub gu: DVector<f64>,
    /// The extent of `Ωv` per coordinate: the faces' frames are found in
    /// coordinates scaled by it, so that `s` does not depend on units.
    pub sigma: DVector<f64>,
    /// A size per input, `e_j = min_i gu_i/|Fu_ij|` (the half extent of a
    /// box `U`): the selection is solved in `ŵ = w ⊘ e`, so that its
    /// tolerances do not depend on the inputs' units. With a steering
    /// angle of ±0.1 beside a yaw moment of ±2000, the least-norm `w` at a
    /// vertex of `Ωv` left `U` by 8.4e-7 (relative).
    pub input_scale: DVector<f64>,
}

/// `w(y)` on one face of `Ωv`: `y = origin + frame·s`, and on each piece
/// (a region in `s`) `w = law·s + offset`.
#[derive(Debug, Clone)]
pub struct FaceLaw {
    pub origin: DVector<f64>,
    /// The face's principal axes scaled by its extents along them, so that
    /// the face is of unit size in `s` however thin it is in `y` (faces of
    /// `C_N` 0.2 by 0.002 stalled the simplex on their LPs).
    pub frame: DMatrix<f64>,
    /// `s = coframe (y − origin)` for `y` on the face.
    pub coframe: DMatrix<f64>,
    pub pieces: Vec<Piece>,
}

/// `(frame, coframe)` of the face through `vertices` about `origin`, its
/// principal axes taken in coordinates scaled by `σ` (`ŷ = y ⊘ σ`): in the
/// user's coordinates, states in units 1e6 apart turned a face's thin
/// direction into another, and ρ's round-off along it into 6e-9 of `κ`
/// outside `U` (triple integrator).
fn principal_frame(
    vertices: &[DVector<f64>],
    origin: &DVector<f64>,
    sigma: &DVector<f64>,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let vertices: Vec<DVector<f64>> = vertices.iter().map(|v| v.component_div(sigma)).collect();
    let origin = &origin.component_div(sigma);
    let all: Vec<usize> = (0..vertices.len()).collect();
    let basis = affine_basis(&vertices, &all);
    let d = basis.ncols();
    if d == 0 {
        return (basis.clone(), basis.transpose());
    }
    let p = DMatrix::from_fn(vertices.len(), d, |k, j| {
        basis.column(j).dot(&(&vertices[k] - origin))
    });
    let axes = p
        .clone()
        .svd(false, true)
        .v_t
        .map(|v| v.transpose())
        .unwrap_or_else(|| DMatrix::identity(d, d));
    let u = &basis * &axes;
    let extent = DVector::from_fn(d, |j, _| {
        (&p * axes.column(j)).amax().max(f64::MIN_POSITIVE)
    });
    // Back to y: y − origin = diag(σ) û·extent·s.
    let frame = DMatrix::from_diagonal(sigma) * &u * DMatrix::from_diagonal(&extent);
    let coframe = DMatrix::from_diagonal(&extent.map(|e| 1.0 / e))
        * u.transpose()
        * DMatrix::from_diagonal(&sigma.map(|s| 1.0 / s));
    (frame, coframe)
}

impl VertexLp {
    pub fn new(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        fv: &DMatrix<f64>,
        fu: &DMatrix<f64>,
        gu: &DVector<f64>,
        sigma: &DVector<f64>,
    ) -> VertexLp {
        let input_scale = DVector::from_fn(fu.ncols(), |j, _| {
            (0..fu.nrows())
                .filter(|&i| fu[(i, j)] != 0.0)
                .map(|i| gu[i] / fu[(i, j)].abs())
                .fold(f64::INFINITY, f64::min)
        });
        let input_scale = input_scale.map(|e| if e.is_finite() && e > 0.0 { e } else { 1.0 });
        VertexLp {
            fv_a: fv * a,
            fv_b: fv * b,
            fu: fu.clone(),
            gu: gu.clone(),
            sigma: sigma.clone(),
            input_scale,
        }
    }

    fn m(&self) -> usize {
        self.fv_b.ncols()
    }

    /// The dual of (17) at `y`: `ℓ(y) = ℓ_y'y + ℓ₀` and the rows (of
    /// `[Fv B; Fu]`) in its support.
    fn dual_at(&self, y: &DVector<f64>) -> Result<(DVector<f64>, f64, Vec<usize>), ExplicitError> {
        let (pv, pu, m) = (self.fv_b.nrows(), self.fu.nrows(), self.m());
        // Without the row λ ≤ 1 of (17): it is implied on Ωv = C_N
        // (controlled invariance), and on ∂Ωv, where λ* = 1 is common, the
        // LP's round-off can make it the one row that leaves the set empty
        // (seen: "infeasible" on a face of the four-state Ωv).
        let rows = pv + pu + 1;
        let mut g = DMatrix::zeros(rows, m + 1);
        let mut h = DVector::zeros(rows);
        let fv_a_y = &self.fv_a * y;
        for i in 0..pv {
            g.view_mut((i, 0), (1, m)).copy_from(&self.fv_b.row(i));
            g[(i, m)] = -1.0;
            h[i] = -fv_a_y[i];
        }
        for i in 0..pu {
            g.view_mut((pv + i, 0), (1, m)).copy_from(&self.fu.row(i));
            h[pv + i] = self.gu[i];
        }
        g[(pv + pu, m)] = -1.0;
        let mut c = DVector::zeros(m + 1);
        c[m] = 1.0;
        let s = Lp::inequalities(c, g, h)
            .solve()
            .map_err(|e| ExplicitError::Numerical(format!("the vertex LP at a seed: {e}")))?;
        if s.status != LpStatus::Optimal {
            return Err(ExplicitError::Numerical(format!(
                "the vertex LP at a seed: {:?}",
                s.status
            )));
        }
        // ℓ(y) = −ŷ'b(y) with b = [−Fv A y; gu; 0].
        let yv = s.y.rows(0, pv);
        let yu = s.y.rows(pv, pu);
        let l_y = self.fv_a.transpose() * yv;
        let l_0 = -yu.dot(&self.gu);
        if (l_y.dot(y) + l_0 - s.x[m]).abs() > DUALITY_GAP_TOL {
            return Err(ExplicitError::Numerical(format!(
                "the vertex LP's dual gives λ = {} against {}",
                l_y.dot(y) + l_0,
                s.x[m]
            )));
        }
        let largest = s.y.rows(0, pv + pu).amax().max(f64::MIN_POSITIVE);
        let support = (0..pv + pu)
            .filter(|&i| s.y[i] > DUAL_SUPPORT_TOL * largest)
            .collect();
        Ok((l_y, l_0, support))
    }

    /// The second stage with `λ = ℓ(y)`, in the face's coordinates.
    fn selection(
        &self,
        origin: &DVector<f64>,
        frame: &DMatrix<f64>,
        l_y: &DVector<f64>,
        l_0: f64,
        support: Vec<usize>,
    ) -> LeastNorm {
        let (pv, pu, m, d) = (self.fv_b.nrows(), self.fu.nrows(), self.m(), frame.ncols());
        let mut g = DMatrix::zeros(pv + pu, m);
        let mut h = DVector::zeros(pv + pu);
        let mut s = DMatrix::zeros(pv + pu, d);
        // Fv B w ≤ ℓ(y) − Fv A y, y = origin + frame·s.
        let l_s = frame.transpose() * l_y;
        let l_o = l_y.dot(origin) + l_0;
        let fv_a_o = &self.fv_a * origin;
        let fv_a_t = &self.fv_a * frame;
        for i in 0..pv {
            g.row_mut(i).copy_from(&self.fv_b.row(i));
            h[i] = l_o - fv_a_o[i];
            s.row_mut(i).copy_from(&(l_s.transpose() - fv_a_t.row(i)));
        }
        for i in 0..pu {
            g.row_mut(pv + i).copy_from(&self.fu.row(i));
            h[pv + i] = self.gu[i];
        }
        let fu_n = DMatrix::from_fn(pu, m, |i, j| self.fu[(i, j)] / self.gu[i]);
        // In ŵ = w ⊘ e: columns of G and both sides of the weight times e.
        let e = &self.input_scale;
        let g = DMatrix::from_fn(pv + pu, m, |i, j| g[(i, j)] * e[j]);
        let weight = DMatrix::from_fn(m, m, |i, j| {
            (fu_n.column(i).dot(&fu_n.column(j))) * e[i] * e[j]
        });
        LeastNorm {
            weight,
            equalities: support,
            g,
            h,
            s,
        }
    }

    /// `w = e ⊙ ŵ` for a law `ŵ = law·s + offset` of the selection.
    fn unscaled(&self, law: DMatrix<f64>, offset: DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let e = &self.input_scale;
        (
            DMatrix::from_fn(law.nrows(), law.ncols(), |i, j| law[(i, j)] * e[i]),
            offset.component_mul(e),
        )
    }

    /// `w(y)` on the face of `Ωv` with these vertices.
    pub fn on_face(&self, vertices: &[DVector<f64>]) -> Result<FaceLaw, ExplicitError> {
        let n = vertices[0].len();
        let origin = vertices.iter().fold(DVector::zeros(n), |s, v| s + v) / vertices.len() as f64;
        let (frame, coframe) = principal_frame(vertices, &origin, &self.sigma);
        let d = frame.ncols();
        if d == 0 {
            // A vertex: one law, w constant.
            let (l_y, l_0, support) = self.dual_at(&origin)?;
            let problem = self.selection(&origin, &frame, &l_y, l_0, support);
            let w = problem
                .solve(&DVector::zeros(0))?
                .component_mul(&self.input_scale);
            let region = Polytope::new(DMatrix::zeros(0, 0), DVector::zeros(0))?;
            return Ok(FaceLaw {
                origin,
                frame,
                coframe,
                pieces: vec![Piece {
                    region,
                    vertices: vec![DVector::zeros(0)],
                    law: DMatrix::zeros(self.m(), 0),
                    offset: w,
                    volume: 1.0,
                }],
            });
        }
        let points: Vec<DVector<f64>> = vertices.iter().map(|v| &coframe * (v - &origin)).collect();
        let hull::HRep { f, h: g, on_row } = hull::facets(&points)?;
        let face = Polytope::new(f, g)?;
        // The face's volume from its rows' incidence, as the pieces' is
        // ([`hull::polytope_volume`]): the polar's own incidence can drop a
        // vertex a hair off a facet, and the face then seemed 2.5× smaller
        // than its pieces (4-state coupled masses).
        let mut incidence = vec![Vec::new(); points.len()];
        for (i, on) in on_row.iter().enumerate() {
            for &k in on {
                incidence[k].push(i);
            }
        }
        let volume = hull::polytope_volume(
            &face,
            &hull::VRep {
                vertices: points.clone(),
                incidence,
            },
        );
        let pieces = explore(&face, &points, volume, &[], |seed| {
            let y = &origin + &frame * seed;
            let (l_y, l_0, support) = self.dual_at(&y)?;
            let problem = self.selection(&origin, &frame, &l_y, l_0, support);
            problem
                .piece_at(seed, &face, &points)
                .map(|(region, law, offset)| {
                    let (law, offset) = self.unscaled(law, offset);
                    Some((region, law, offset))
                })
        })?;
        Ok(FaceLaw {
            origin,
            frame,
            coframe,
            pieces,
        })
    }
}
