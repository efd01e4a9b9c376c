//! Discrete LQR gain from the DARE
//! `P = Q + A'PA − A'PB (R + B'PB)⁻¹ B'PA`, `K = (R + B'PB)⁻¹ B'PA`,
//! so that `u = −K x` (the paper's eq. 12).
//!
//! The DARE is solved by the structured doubling algorithm (quadratic
//! convergence; Chu, Fan, Lin 2005), then the residual and the closed-loop
//! spectral radius are checked.

use crate::system::{unstabilizable_mode, STABILITY_MARGIN};
use nalgebra::DMatrix;
use thiserror::Error;

/// Doubling stops when successive `P` differ by less than this, relative.
pub const DARE_STEP_TOL: f64 = 1e-13;
/// The DARE residual, relative to `‖P‖`, that we accept. Doubling reaches
/// ~1e-14; anything above 1e-9 signals an ill-posed problem.
pub const DARE_RESIDUAL_TOL: f64 = 1e-9;
const MAX_DOUBLING: usize = 200;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum LqrError {
    #[error(
        "(A, B) is not stabilizable: the mode with eigenvalue {0} is uncontrollable and not stable"
    )]
    NotStabilizable(String),
    #[error("the Riccati iteration did not converge (residual {0:.3e})")]
    NoConvergence(f64),
    #[error("matrix {0} is singular")]
    Singular(&'static str),
}

#[derive(Debug, Clone)]
pub struct Lqr {
    pub k: DMatrix<f64>,
    pub p: DMatrix<f64>,
    /// `‖DARE(P)‖_F / ‖P‖_F`.
    pub residual: f64,
    /// Spectral radius of `A − B K`.
    pub closed_loop_radius: f64,
}

pub fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

/// Solves the DARE and returns the LQR gain. `q ≻ 0`, `r ≻ 0` are checked by
/// the caller (the system file).
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Lqr, LqrError> {
    if let Some(mode) = unstabilizable_mode(a, b) {
        return Err(LqrError::NotStabilizable(mode));
    }
    let n = a.nrows();
    let r_inv = r.clone().try_inverse().ok_or(LqrError::Singular("R"))?;
    let eye = DMatrix::<f64>::identity(n, n);
    let (mut ak, mut gk, mut hk) = (a.clone(), b * &r_inv * b.transpose(), q.clone());
    for _ in 0..MAX_DOUBLING {
        let w = (&eye + &gk * &hk)
            .try_inverse()
            .ok_or(LqrError::Singular("I + G H"))?;
        let a_next = &ak * &w * &ak;
        let g_next = &gk + &ak * &w * &gk * ak.transpose();
        let h_next = &hk + ak.transpose() * &hk * &w * &ak;
        let step = (&h_next - &hk).norm() / h_next.norm().max(1.0);
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if step < DARE_STEP_TOL {
            break;
        }
    }
    let p = (&hk + hk.transpose()) * 0.5;
    let s = r + b.transpose() * &p * b;
    let s_inv = s.try_inverse().ok_or(LqrError::Singular("R + B'PB"))?;
    let k = &s_inv * b.transpose() * &p * a;
    let res = q + a.transpose() * &p * a - a.transpose() * &p * b * &k - &p;
    let residual = res.norm() / p.norm().max(1.0);
    if !residual.is_finite() || residual > DARE_RESIDUAL_TOL {
        return Err(LqrError::NoConvergence(residual));
    }
    let closed_loop_radius = spectral_radius(&(a - b * &k));
    if closed_loop_radius >= 1.0 - STABILITY_MARGIN {
        return Err(LqrError::NoConvergence(residual));
    }
    Ok(Lqr {
        k,
        p,
        residual,
        closed_loop_radius,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_closed_form() {
        // x+ = a x + b u: the scalar DARE b²p² + (r − a²r − q b²)p − q r = 0.
        let (a, b, q, r): (f64, f64, f64, f64) = (1.2, 0.5, 1.0, 0.3);
        let c1 = b * b;
        let c2 = r - a * a * r - q * b * b;
        let c3 = -q * r;
        let p = (-c2 + (c2 * c2 - 4.0 * c1 * c3).sqrt()) / (2.0 * c1);
        let k = b * p * a / (r + b * b * p);
        let m = |v: f64| DMatrix::from_element(1, 1, v);
        let s = lqr(&m(a), &m(b), &m(q), &m(r)).unwrap();
        assert!((s.p[(0, 0)] - p).abs() < 1e-10 && (s.k[(0, 0)] - k).abs() < 1e-10);
    }

    #[test]
    fn unstabilizable_is_refused() {
        let a = DMatrix::from_row_slice(2, 2, &[1.1, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        assert!(unstabilizable_mode(&a, &b).is_some());
    }
}
