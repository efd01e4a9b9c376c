//! An affine function fitted to its values at the vertices of a
//! full-dimensional polytope (exact data: the fit is an interpolation).
//!
//! The design is centred at the points' mean and its columns scaled to
//! unit norm before a QR solve: on the sliver cells of the IBC LP the
//! laws' slopes reach 1e6, and an SVD of the raw design `[v 1]` left a
//! residual of 4e-6 where the values are exact (an LU solve: 1.5e-11).

use nalgebra::{DMatrix, DVector};

/// Columns of the centred design whose QR pivot is below this, relative to
/// the largest, carry no direction: the points are not full-dimensional.
pub const FIT_RANK_TOL: f64 = 1e-13;

/// An affine function in centred form, `value(p) = law·(p − centre) + at_centre`:
/// evaluated so, its round-off is that of `law` times the distance to the
/// centre, not times `‖p‖` (with slopes of 1e6, `law·p + offset` lost 1e-9
/// to cancellation).
#[derive(Debug, Clone)]
pub struct Affine {
    pub law: DMatrix<f64>,
    pub at_centre: DVector<f64>,
    pub centre: DVector<f64>,
}

/// The affine function through `values` (a row per point) at `points`,
/// centred at the points' mean, with the largest residual. `None` when the
/// points do not span their space.
pub fn fit(points: &[DVector<f64>], values: &DMatrix<f64>) -> Option<(Affine, f64)> {
    let n = points.first()?.len();
    let k = points.len();
    if k < n + 1 || values.nrows() != k {
        return None;
    }
    let mean = points.iter().fold(DVector::zeros(n), |s, p| s + p) / k as f64;
    let mut design = DMatrix::from_fn(
        k,
        n + 1,
        |i, j| if j < n { points[i][j] - mean[j] } else { 1.0 },
    );
    let scale = DVector::from_fn(n + 1, |j, _| design.column(j).norm());
    if scale.iter().any(|&s| s.is_nan() || s <= 0.0) {
        return None;
    }
    for j in 0..=n {
        design.column_mut(j).unscale_mut(scale[j]);
    }
    let qr = design.clone().qr();
    let r = qr.r();
    let largest = r.diagonal().amax();
    if r.diagonal()
        .iter()
        .any(|d| d.abs() <= FIT_RANK_TOL * largest)
    {
        return None;
    }
    let coef = r.solve_upper_triangular(&(qr.q().transpose() * values))?;
    let residual = (&design * &coef - values).amax();
    // Undo the scaling: value = L (p − mean) + c0.
    let law = DMatrix::from_fn(values.ncols(), n, |i, j| coef[(j, i)] / scale[j]);
    let at_centre = DVector::from_fn(values.ncols(), |i, _| coef[(n, i)] / scale[n]);
    Some((
        Affine {
            law,
            at_centre,
            centre: mean,
        },
        residual,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plane_through_a_thin_simplex_is_recovered() {
        // value = 3 + 1e6·x2 − y on a simplex 1e-6 thin in x2.
        let points = vec![
            DVector::from_vec(vec![0.0, 0.0, 0.0]),
            DVector::from_vec(vec![1.0, 0.0, 0.0]),
            DVector::from_vec(vec![0.0, 1e-6, 0.0]),
            DVector::from_vec(vec![0.0, 0.0, 1.0]),
        ];
        let exact = |p: &DVector<f64>| 3.0 + 1e6 * p[1] - p[2];
        let values = DMatrix::from_fn(4, 1, |i, _| exact(&points[i]));
        let (f, residual) = fit(&points, &values).unwrap();
        assert!(residual < 1e-12, "{residual}");
        let probe = DVector::from_vec(vec![0.25, 0.5e-6, 0.25]);
        let at = (&f.law * (&probe - &f.centre))[0] + f.at_centre[0];
        assert!((at - exact(&probe)).abs() < 1e-9);
        // Points in a plane: no fit.
        let flat: Vec<DVector<f64>> = points
            .iter()
            .map(|p| DVector::from_vec(vec![p[0], 0.0, p[2]]))
            .collect();
        assert!(fit(&flat, &values).is_none());
    }
}
