//! Inequality-form LPs with free variables — the form of every LP in ibt:
//!
//! ```text
//!     minimize c'x   subject to   A x ≤ b,   E x = f,   x ∈ Rⁿ.
//! ```
//!
//! Solved through the dual in standard form,
//!
//! ```text
//!     minimize b'y + f'(z⁺ − z⁻)   subject to   A'y + E'(z⁺ − z⁻) = −c,   y, z± ≥ 0,
//! ```
//!
//! whose tableau has `n` rows only. The simplex multipliers of the dual are
//! the primal point, its basic `y` columns the optimal active set.

use crate::simplex::{solve_standard, StdSolution, StdStatus};
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LpStatus {
    Optimal,
    Infeasible,
    Unbounded,
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum LpError {
    #[error("LP data have inconsistent sizes: {0}")]
    Shape(String),
    #[error("LP data are not finite")]
    NonFinite,
    #[error("simplex pivot limit reached (numerical trouble)")]
    IterationLimit,
}

/// `min c'x s.t. a x ≤ b, e x = f`.
#[derive(Debug, Clone)]
pub struct Lp {
    pub c: DVector<f64>,
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
    pub e: DMatrix<f64>,
    pub f: DVector<f64>,
}

#[derive(Debug, Clone)]
pub struct LpSolution {
    pub status: LpStatus,
    /// Optimal point (when optimal).
    pub x: DVector<f64>,
    pub objective: f64,
    /// Multipliers of `a x ≤ b` (≥ 0) and of `e x = f`:
    /// `c + a'y + e'z = 0` at the optimum.
    pub y: DVector<f64>,
    pub z: DVector<f64>,
    /// Inequality rows in the optimal basis (they hold with equality).
    pub active: Vec<usize>,
}

impl Lp {
    /// An LP with inequalities only.
    pub fn inequalities(c: DVector<f64>, a: DMatrix<f64>, b: DVector<f64>) -> Lp {
        let n = c.len();
        Lp {
            c,
            a,
            b,
            e: DMatrix::zeros(0, n),
            f: DVector::zeros(0),
        }
    }

    fn check(&self) -> Result<(), LpError> {
        let n = self.c.len();
        if self.a.ncols() != n || self.a.nrows() != self.b.len() {
            return Err(LpError::Shape(format!(
                "A is {}x{}, b has {}, c has {}",
                self.a.nrows(),
                self.a.ncols(),
                self.b.len(),
                n
            )));
        }
        if self.e.ncols() != n || self.e.nrows() != self.f.len() {
            return Err(LpError::Shape(format!(
                "E is {}x{}, f has {}, c has {}",
                self.e.nrows(),
                self.e.ncols(),
                self.f.len(),
                n
            )));
        }
        let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
        if !(finite(self.c.as_slice())
            && finite(self.a.as_slice())
            && finite(self.b.as_slice())
            && finite(self.e.as_slice())
            && finite(self.f.as_slice()))
        {
            return Err(LpError::NonFinite);
        }
        Ok(())
    }

    /// Solves the LP with the dual simplex formulation above.
    pub fn solve(&self) -> Result<LpSolution, LpError> {
        self.check()?;
        let n = self.c.len();
        let dual = self.dual_standard(&self.c);
        match dual.status {
            StdStatus::Optimal => Ok(self.primal_from_dual(&dual)),
            StdStatus::IterationLimit => Err(LpError::IterationLimit),
            // Dual unbounded: a Farkas certificate, the primal is infeasible.
            StdStatus::Unbounded => Ok(self.ended(LpStatus::Infeasible)),
            StdStatus::Infeasible => {
                // Primal unbounded or infeasible: the dual of the feasibility
                // problem (c = 0) is feasible at y = 0; it is bounded exactly
                // when the primal is feasible.
                let feas = self.dual_standard(&DVector::zeros(n));
                match feas.status {
                    StdStatus::Optimal => Ok(self.ended(LpStatus::Unbounded)),
                    StdStatus::Unbounded => Ok(self.ended(LpStatus::Infeasible)),
                    _ => Err(LpError::IterationLimit),
                }
            }
        }
    }

    fn ended(&self, status: LpStatus) -> LpSolution {
        let n = self.c.len();
        LpSolution {
            status,
            x: DVector::from_element(n, f64::NAN),
            objective: match status {
                LpStatus::Infeasible => f64::INFINITY,
                _ => f64::NEG_INFINITY,
            },
            y: DVector::zeros(self.a.nrows()),
            z: DVector::zeros(self.e.nrows()),
            active: Vec::new(),
        }
    }

    /// The dual in standard form for cost vector `c` (columns y, z⁺, z⁻).
    fn dual_standard(&self, c: &DVector<f64>) -> StdSolution {
        let n = c.len();
        let (p, q) = (self.a.nrows(), self.e.nrows());
        let cols = p + 2 * q;
        let mut a = vec![0.0; n * cols];
        for i in 0..n {
            let row = &mut a[i * cols..(i + 1) * cols];
            for j in 0..p {
                row[j] = self.a[(j, i)];
            }
            for j in 0..q {
                row[p + j] = self.e[(j, i)];
                row[p + q + j] = -self.e[(j, i)];
            }
        }
        let rhs: Vec<f64> = c.iter().map(|v| -v).collect();
        let mut cost = Vec::with_capacity(cols);
        cost.extend(self.b.iter());
        cost.extend(self.f.iter());
        cost.extend(self.f.iter().map(|v| -v));
        solve_standard(&a, &rhs, &cost)
    }

    fn primal_from_dual(&self, d: &StdSolution) -> LpSolution {
        let (p, q) = (self.a.nrows(), self.e.nrows());
        // Reduced costs b_j − π'A'_j ≥ 0 say A π ≤ b: the multipliers are
        // the primal point.
        let x = DVector::from_column_slice(&d.pi);
        let y = DVector::from_iterator(p, d.x[..p].iter().copied());
        let z = DVector::from_iterator(q, (0..q).map(|j| d.x[p + j] - d.x[p + q + j]));
        let mut active: Vec<usize> = d
            .basis
            .iter()
            .flatten()
            .copied()
            .filter(|&j| j < p)
            .collect();
        active.sort_unstable();
        LpSolution {
            status: LpStatus::Optimal,
            objective: self.c.dot(&x),
            x,
            y,
            z,
            active,
        }
    }
}
