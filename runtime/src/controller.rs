//! The data a controller needs at run time (DESIGN.md §4, table file):
//! `A, B, K`, the outer set `Ωv = {Fv x ≤ 1}`, the inner set
//! `Ωo = {Fo x ≤ 1}`, the input set `U = {Fu u ≤ gu}` and the governor
//! weight `Qg`.

use crate::matrix::Matrix;
use crate::polytope::NormalizedPolytope;
use alloc::vec::Vec;

#[derive(Debug, Clone, PartialEq)]
pub struct ControllerData {
    pub a: Matrix,
    pub b: Matrix,
    pub k: Matrix,
    pub outer: NormalizedPolytope,
    pub inner: NormalizedPolytope,
    pub fu: Matrix,
    pub gu: Vec<f64>,
    pub qg: Matrix,
}

/// Why a set of controller data is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataError {
    /// A matrix has the wrong shape; names the field.
    Shape(&'static str),
    /// A field holds a NaN or an infinity.
    NonFinite(&'static str),
    /// `gu` must be positive (the origin interior to U).
    InputSetOrigin,
}

impl core::fmt::Display for DataError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DataError::Shape(k) => write!(f, "controller data: `{k}` has the wrong shape"),
            DataError::NonFinite(k) => write!(f, "controller data: `{k}` is not finite"),
            DataError::InputSetOrigin => write!(f, "controller data: `gu` must be positive"),
        }
    }
}

impl ControllerData {
    pub fn n(&self) -> usize {
        self.a.rows()
    }
    pub fn m(&self) -> usize {
        self.b.cols()
    }

    /// Checks shapes and finiteness, so that a step never indexes out of
    /// bounds on loaded data.
    pub fn validate(&self) -> Result<(), DataError> {
        let (n, m) = (self.a.rows(), self.b.cols());
        let shapes: [(&'static str, &Matrix, usize, usize); 4] = [
            ("a", &self.a, n, n),
            ("b", &self.b, n, m),
            ("k", &self.k, m, n),
            ("qg", &self.qg, n, n),
        ];
        for (name, mat, r, c) in shapes {
            if mat.rows() != r || mat.cols() != c {
                return Err(DataError::Shape(name));
            }
            if !mat.is_finite() {
                return Err(DataError::NonFinite(name));
            }
        }
        for (name, set) in [("fv", &self.outer), ("fo", &self.inner)] {
            if set.dim() != n || set.facets() == 0 {
                return Err(DataError::Shape(name));
            }
            if !set.f().is_finite() {
                return Err(DataError::NonFinite(name));
            }
        }
        if self.fu.cols() != m || self.fu.rows() != self.gu.len() || self.gu.is_empty() {
            return Err(DataError::Shape("fu"));
        }
        if !self.fu.is_finite() || !self.gu.iter().all(|v| v.is_finite()) {
            return Err(DataError::NonFinite("fu"));
        }
        if self.gu.iter().any(|&g| g <= 0.0) {
            return Err(DataError::InputSetOrigin);
        }
        Ok(())
    }
}
