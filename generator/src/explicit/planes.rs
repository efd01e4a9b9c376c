//! One hyperplane per facet that regions share: the two sides of an
//! interior facet, and the regions along one facet of `Ωv`, are computed
//! separately and agree to round-off; made one row exactly (equal, or
//! negated), they leave no gap and no overlap between neighbours, and the
//! table stores each plane once (DESIGN.md §4; issue 10's "deduplicated
//! halfplanes").

use super::law::Region;
use crate::geometry::polytope::from_rows;
use nalgebra::DVector;

/// Two rows are one hyperplane when they agree to this in coordinates
/// scaled by `Ωv`'s extent (normal and offset, the rows normalized there):
/// rows fitted through the same vertices agree to ~1e-16; a row farther
/// than this from another is left as it is.
pub const SAME_PLANE_TOL: f64 = 1e-12;

/// The sign that makes the first nonzero entry of `a ⊙ σ` positive: a
/// plane and its opposite share one orientation.
pub fn orientation(a: &DVector<f64>, sigma: &DVector<f64>) -> f64 {
    let first = a
        .component_mul(sigma)
        .iter()
        .copied()
        .find(|&x| x != 0.0)
        .unwrap_or(1.0);
    if first > 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// A row `a'θ ≤ b` in the form compared: `(â, b̂)` with `â = a ⊙ σ`
/// normalized, and the sign that makes the first nonzero entry of `â`
/// positive (so that a plane and its opposite compare equal).
fn canonical(a: &DVector<f64>, b: f64, sigma: &DVector<f64>) -> (Vec<f64>, f64, f64) {
    let scaled = a.component_mul(sigma);
    let norm = scaled.norm().max(f64::MIN_POSITIVE);
    let sign = orientation(a, sigma);
    let mut key: Vec<f64> = scaled.iter().map(|x| sign * x / norm).collect();
    key.push(sign * b / norm);
    (key, sign, norm)
}

/// Makes the rows of `regions` that are one hyperplane (to
/// [`SAME_PLANE_TOL`]) equal or exactly opposite: each takes the first of
/// its group's rows, negated where it faces the other way. A sweep over the
/// rows sorted by their first canonical entry.
pub fn share(regions: &mut [Region], sigma: &DVector<f64>) {
    // (region, row, canonical key, sign)
    let mut rows: Vec<(usize, usize, Vec<f64>, f64)> = Vec::new();
    for (k, r) in regions.iter().enumerate() {
        for i in 0..r.region.rows() {
            let a = r.region.f().row(i).transpose();
            let (key, sign, _) = canonical(&a, r.region.g()[i], sigma);
            rows.push((k, i, key, sign));
        }
    }
    rows.sort_by(|x, y| x.2[0].total_cmp(&y.2[0]));
    // For every row, the row it takes: (region, row, relative sign).
    let mut takes: Vec<Option<(usize, usize, f64)>> = vec![None; rows.len()];
    for p in 0..rows.len() {
        if takes[p].is_some() {
            continue;
        }
        for q in p + 1..rows.len() {
            if rows[q].2[0] - rows[p].2[0] > SAME_PLANE_TOL {
                break;
            }
            if takes[q].is_none()
                && rows[q].0 != rows[p].0
                && rows[p]
                    .2
                    .iter()
                    .zip(&rows[q].2)
                    .all(|(x, y)| (x - y).abs() <= SAME_PLANE_TOL)
            {
                takes[q] = Some((rows[p].0, rows[p].1, rows[p].3 * rows[q].3));
            }
        }
    }
    let mut new_rows: Vec<Vec<(DVector<f64>, f64)>> = regions
        .iter()
        .map(|r| {
            (0..r.region.rows())
                .map(|i| (r.region.f().row(i).transpose(), r.region.g()[i]))
                .collect()
        })
        .collect();
    for (p, take) in takes.iter().enumerate() {
        if let Some((k, i, sign)) = *take {
            let (a, b) = (
                regions[k].region.f().row(i).transpose(),
                regions[k].region.g()[i],
            );
            new_rows[rows[p].0][rows[p].1] = (a * sign, b * sign);
        }
    }
    for (r, rows) in regions.iter_mut().zip(new_rows) {
        r.region = from_rows(r.region.dim(), &rows);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plane_and_its_opposite_compare_equal_in_any_units() {
        let sigma = DVector::from_vec(vec![1e-3, 1e3]);
        let a = DVector::from_vec(vec![0.6, -0.8]);
        let (k1, s1, _) = canonical(&a, 0.5, &sigma);
        let (k2, s2, _) = canonical(&(-&a), -0.5, &sigma);
        assert_eq!(s1, -s2);
        for (x, y) in k1.iter().zip(&k2) {
            assert!((x - y).abs() < 1e-15);
        }
    }
}
