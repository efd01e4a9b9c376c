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
/// ~1e-14 on well-conditioned problems and Newton steps ([`NEWTON_FROM`])
/// bring the others to round-off: anything above 1e-9 after them signals
/// an ill-posed problem.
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
    let mut p = (&hk + hk.transpose()) * 0.5;
    let (mut k, mut residual) = gain_and_residual(a, b, q, r, &p)?;
    // Newton steps (Hewer's iteration) from the doubling's `P`: where a
    // mode is nearly uncontrollable `P` is large and the doubling's inverse
    // of `I + G H` leaves it accurate to 4e-9 only (a random 4-state system
    // whose input reaches two states); each step squares the error.
    for _ in 0..MAX_NEWTON {
        if residual <= NEWTON_FROM {
            break;
        }
        let Some(next) = newton_step(a, b, q, r, &k) else {
            break;
        };
        let (k_next, residual_next) = gain_and_residual(a, b, q, r, &next)?;
        if residual_next.is_nan() || residual_next >= residual {
            break;
        }
        (p, k, residual) = (next, k_next, residual_next);
    }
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

/// Newton steps are taken while the DARE residual is above this (the
/// doubling alone reaches ~1e-14 on well-posed problems).
pub const NEWTON_FROM: f64 = 1e-13;
const MAX_NEWTON: usize = 5;

/// `K = (R + B'PB)⁻¹ B'PA` and the DARE residual `‖DARE(P)‖_F / ‖P‖_F`.
fn gain_and_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, f64), LqrError> {
    let s = r + b.transpose() * p * b;
    let s_inv = s.try_inverse().ok_or(LqrError::Singular("R + B'PB"))?;
    let k = &s_inv * b.transpose() * p * a;
    let res = q + a.transpose() * p * a - a.transpose() * p * b * &k - p;
    Ok((k, res.norm() / p.norm().max(1.0)))
}

/// One step of Hewer's iteration: the cost `P` of the gain `K`, from the
/// Stein equation `P = A_K' P A_K + Q + K'RK`, `A_K = A − BK`, solved as
/// the linear system `(I − A_K' ⊗ A_K') vec P = vec(Q + K'RK)`. `None`
/// where that system is singular (`A_K` not stable).
fn newton_step(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let ak = a - b * k;
    let rhs = q + k.transpose() * r * k;
    // vec(A_K' P A_K) = (A_K' ⊗ A_K') vec P, column-major vec.
    let kron = ak.transpose().kronecker(&ak.transpose());
    let system = DMatrix::<f64>::identity(n * n, n * n) - kron;
    let vec_p = system
        .lu()
        .solve(&nalgebra::DVector::from_column_slice(rhs.as_slice()))?;
    let p = DMatrix::from_column_slice(n, n, vec_p.as_slice());
    Some((&p + p.transpose()) * 0.5)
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

    /// A random 4-state system whose input reaches two states, one mode
    /// nearly uncontrollable (`K` ≈ 1e3): the doubling alone stopped at a
    /// residual of 3.8e-9 and the system was refused; the Newton steps
    /// bring it to round-off. The residual is recomputed here from `P`.
    #[test]
    fn nearly_uncontrollable_mode_converges() {
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                1.129181, 0.053580, 0.047692, -0.138133, -0.138160, 0.950684, -0.182341, -0.187176,
                -0.176776, -0.032840, 0.982452, -0.054414, -0.081987, 0.076524, 0.106027, 1.018623,
            ],
        );
        let b = DMatrix::from_column_slice(4, 1, &[0.0, 0.0, 0.344763, -0.062390]);
        let q = DMatrix::identity(4, 4);
        let r = DMatrix::from_element(1, 1, 0.2584887239493558);
        let s = lqr(&a, &b, &q, &r).unwrap();
        let p = &s.p;
        let gain = (&r + b.transpose() * p * &b).try_inverse().unwrap() * b.transpose() * p * &a;
        let dare = &q + a.transpose() * p * &a - a.transpose() * p * &b * &gain - p;
        assert!(s.k.amax() > 100.0, "not the case under test: K = {}", s.k);
        assert!(
            dare.norm() <= 1e-12 * p.norm(),
            "DARE residual {:.2e}",
            dare.norm() / p.norm()
        );
        assert!(spectral_radius(&(&a - &b * &s.k)) < 1.0);
    }

    #[test]
    fn unstabilizable_is_refused() {
        let a = DMatrix::from_row_slice(2, 2, &[1.1, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        assert!(unstabilizable_mode(&a, &b).is_some());
    }
}
