//! Polytopes in H-representation, `P = {x : F x ≤ g}`, and the set
//! operations the paper's offline design needs: redundancy removal,
//! normalization to `F x ≤ 1`, Chebyshev ball, emptiness and boundedness,
//! containment, intersection, preimage under a linear map, projection
//! (Fourier–Motzkin), vertex enumeration (double description) and volume.
//!
//! Every LP here is the support function `h_P(d) = max { d'x : x ∈ P }` or
//! the Chebyshev-ball LP, solved by our own simplex ([`crate::lp`]).

use crate::lp::{Lp, LpError, LpStatus};
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// Slack, in units of a row's norm, under which a row counts as implied
/// (redundant) or a point as lying on a facet. Sets are O(1) in size (the
/// system files' units), so 1e-9 is well above the LP's round-off (~1e-13)
/// and well below any facet worth keeping.
pub const SET_TOL: f64 = 1e-9;
/// A Chebyshev radius below this means "not full-dimensional".
pub const MIN_RADIUS: f64 = 1e-7;
/// A point adds a dimension to an affine hull when its distance from the
/// hull so far exceeds this, relative to the points' spread. Vertices come
/// from exact row data (`hull`), accurate to ~1e-14; the sliver facets of
/// `C_N` are 1e-10 thin, so a looser threshold takes them for ridges.
pub const AFFINE_RANK_TOL: f64 = 1e-9;
/// Relative size under which a coefficient is treated as zero in
/// Fourier–Motzkin and double description.
pub const ZERO_TOL: f64 = 1e-11;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum PolytopeError {
    #[error("the set is empty")]
    Empty,
    #[error("the set is unbounded")]
    Unbounded,
    #[error("the set is not full-dimensional (Chebyshev radius {0:.3e})")]
    NotFullDimensional(f64),
    #[error("the origin is not in the interior of the set (row {row} has g = {g:.3e})")]
    OriginNotInterior { row: usize, g: f64 },
    #[error("dimension mismatch: {0}")]
    Shape(String),
    #[error("numerical failure: {0}")]
    Numerical(String),
    #[error("{0}")]
    Lp(#[from] LpError),
}

/// The value of a support function.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Support {
    Finite(f64),
    Unbounded,
    Empty,
}

/// `{x ∈ Rⁿ : F x ≤ g}`.
#[derive(Debug, Clone, PartialEq)]
pub struct Polytope {
    f: DMatrix<f64>,
    g: DVector<f64>,
}

impl Polytope {
    pub fn new(f: DMatrix<f64>, g: DVector<f64>) -> Result<Polytope, PolytopeError> {
        if f.nrows() != g.len() {
            return Err(PolytopeError::Shape(format!(
                "F has {} rows, g has {}",
                f.nrows(),
                g.len()
            )));
        }
        Ok(Polytope { f, g })
    }

    /// The box `lower ≤ x ≤ upper`.
    pub fn from_box(lower: &[f64], upper: &[f64]) -> Polytope {
        let n = lower.len();
        let mut f = DMatrix::zeros(2 * n, n);
        let mut g = DVector::zeros(2 * n);
        for i in 0..n {
            f[(2 * i, i)] = 1.0;
            g[2 * i] = upper[i];
            f[(2 * i + 1, i)] = -1.0;
            g[2 * i + 1] = -lower[i];
        }
        Polytope { f, g }
    }

    /// `(lower, upper)` when every row bounds a single coordinate and every
    /// coordinate is bounded both ways: the set is that box.
    pub fn as_box(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        let n = self.dim();
        let mut lower = vec![f64::NEG_INFINITY; n];
        let mut upper = vec![f64::INFINITY; n];
        for i in 0..self.rows() {
            let row = self.f.row(i);
            let nonzero: Vec<usize> = (0..n).filter(|&j| row[j] != 0.0).collect();
            let [j] = nonzero[..] else { return None };
            let bound = self.g[i] / row[j];
            if row[j] > 0.0 {
                upper[j] = upper[j].min(bound);
            } else {
                lower[j] = lower[j].max(bound);
            }
        }
        let bounded =
            (0..n).all(|j| lower[j].is_finite() && upper[j].is_finite() && lower[j] < upper[j]);
        bounded.then_some((lower, upper))
    }

    pub fn dim(&self) -> usize {
        self.f.ncols()
    }
    pub fn rows(&self) -> usize {
        self.f.nrows()
    }
    pub fn f(&self) -> &DMatrix<f64> {
        &self.f
    }
    pub fn g(&self) -> &DVector<f64> {
        &self.g
    }

    /// `h_P(d) = max { d'x : x ∈ P }`.
    pub fn support(&self, d: &DVector<f64>) -> Result<Support, PolytopeError> {
        let lp = Lp::inequalities(-d, self.f.clone(), self.g.clone());
        let s = lp.solve()?;
        Ok(match s.status {
            LpStatus::Optimal => Support::Finite(-s.objective),
            LpStatus::Unbounded => Support::Unbounded,
            LpStatus::Infeasible => Support::Empty,
        })
    }

    /// The maximizer of `d'x` over `P`, when finite.
    pub fn support_point(&self, d: &DVector<f64>) -> Result<Option<DVector<f64>>, PolytopeError> {
        let s = Lp::inequalities(-d, self.f.clone(), self.g.clone()).solve()?;
        Ok((s.status == LpStatus::Optimal).then_some(s.x))
    }

    /// Center and radius of the largest ball inside `P`; `Err(Empty)` when
    /// `P` is empty, `Err(Unbounded)` when the radius is unbounded.
    pub fn chebyshev_ball(&self) -> Result<(DVector<f64>, f64), PolytopeError> {
        let n = self.dim();
        let p = self.rows();
        // max r  s.t.  f_i'x + ‖f_i‖ r ≤ g_i,  r ≥ -1 (keeps the LP bounded
        // below for empty sets so that emptiness reads as r < 0).
        let mut a = DMatrix::zeros(p + 1, n + 1);
        let mut b = DVector::zeros(p + 1);
        for i in 0..p {
            for j in 0..n {
                a[(i, j)] = self.f[(i, j)];
            }
            a[(i, n)] = self.f.row(i).norm();
            b[i] = self.g[i];
        }
        // The bound on r in the set's own units (the largest distance of a
        // row from the origin), so that the LP is the same in any units.
        a[(p, n)] = -1.0;
        b[p] = (0..p)
            .map(|i| self.g[i].abs() / self.f.row(i).norm().max(f64::MIN_POSITIVE))
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE);
        let r_bound = b[p];
        let mut c = DVector::zeros(n + 1);
        c[n] = -1.0;
        let s = Lp::inequalities(c, a, b).solve()?;
        match s.status {
            LpStatus::Optimal => {
                let r = s.x[n];
                if r < -SET_TOL * r_bound {
                    Err(PolytopeError::Empty)
                } else {
                    Ok((s.x.rows(0, n).into_owned(), r.max(0.0)))
                }
            }
            LpStatus::Unbounded => Err(PolytopeError::Unbounded),
            LpStatus::Infeasible => Err(PolytopeError::Empty),
        }
    }

    pub fn is_empty(&self) -> Result<bool, PolytopeError> {
        match self.chebyshev_ball() {
            Err(PolytopeError::Empty) => Ok(true),
            Err(PolytopeError::Unbounded) | Ok(_) => Ok(false),
            Err(e) => Err(e),
        }
    }

    /// Bounded iff every coordinate is bounded above and below (2n LPs).
    pub fn is_bounded(&self) -> Result<bool, PolytopeError> {
        for i in 0..self.dim() {
            for s in [1.0, -1.0] {
                let mut d = DVector::zeros(self.dim());
                d[i] = s;
                if self.support(&d)? == Support::Unbounded {
                    return Ok(false);
                }
            }
        }
        Ok(true)
    }

    /// The largest violation `max_i (f_i'x − g_i)/‖f_i‖` (≤ 0 inside).
    pub fn violation(&self, x: &DVector<f64>) -> f64 {
        (0..self.rows())
            .map(|i| {
                let fi = self.f.row(i);
                (fi.dot(&x.transpose()) - self.g[i]) / fi.norm().max(f64::MIN_POSITIVE)
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The largest violation as a distance in coordinates scaled by `σ`
    /// (`x̂ = x ⊘ σ`), `max_i (f_i'x − g_i)/‖f_i ⊙ σ‖`: with `σ` the extent
    /// of a set, a tolerance on it is relative to that set in every
    /// coordinate, whatever units each is written in.
    pub fn scaled_violation(&self, x: &DVector<f64>, sigma: &DVector<f64>) -> f64 {
        (0..self.rows())
            .map(|i| self.row_scaled_violation(i, x, sigma))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Whether `x` violates no row by more than `tol` as a distance scaled
    /// by `σ` ([`Polytope::scaled_violation`] `≤ tol`), stopping at the
    /// first row that it does: the partition checks ask it of every region
    /// at every vertex, and most regions fail on their first rows.
    pub fn scaled_within(&self, x: &DVector<f64>, sigma: &DVector<f64>, tol: f64) -> bool {
        (0..self.rows()).all(|i| self.row_scaled_violation(i, x, sigma) <= tol)
    }

    /// Row `i`'s term of [`Polytope::scaled_violation`], without allocating.
    fn row_scaled_violation(&self, i: usize, x: &DVector<f64>, sigma: &DVector<f64>) -> f64 {
        let (mut dot, mut norm2) = (0.0, 0.0);
        for j in 0..self.dim() {
            let f = self.f[(i, j)];
            dot += f * x[j];
            norm2 += (f * sigma[j]) * (f * sigma[j]);
        }
        (dot - self.g[i]) / norm2.sqrt().max(f64::MIN_POSITIVE)
    }

    /// `(f_i'v_k − g_i)/(‖f_i ⊙ σ‖·s)` for every row `i` (a matrix row) and
    /// vertex `k` (a column), `s = max_k ‖v_k ⊘ σ‖∞`: each vertex's signed
    /// distance from each row (positive outside) in coordinates scaled by
    /// `σ`, relative to the vertices' size there — unit-free, for incidence
    /// tests and the agreement of a vertex list with the rows.
    pub fn scaled_slacks(&self, vertices: &[DVector<f64>], sigma: &DVector<f64>) -> DMatrix<f64> {
        let size = vertices
            .iter()
            .map(|v| v.component_div(sigma).amax())
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE);
        DMatrix::from_fn(self.rows(), vertices.len(), |i, k| {
            let fi = self.f.row(i);
            let norm = fi
                .transpose()
                .component_mul(sigma)
                .norm()
                .max(f64::MIN_POSITIVE);
            (fi.dot(&vertices[k].transpose()) - self.g[i]) / (norm * size)
        })
    }

    /// The largest violation relative to each row's scale,
    /// `max_i (f_i'x − g_i)/max(|g_i|, ‖f_i‖)` — the measure of DESIGN.md §4
    /// for closed-loop constraint satisfaction.
    pub fn relative_violation(&self, x: &DVector<f64>) -> f64 {
        (0..self.rows())
            .map(|i| {
                let fi = self.f.row(i);
                (fi.dot(&x.transpose()) - self.g[i])
                    / fi.norm().max(self.g[i].abs()).max(f64::MIN_POSITIVE)
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }

    pub fn contains_point(&self, x: &DVector<f64>) -> bool {
        self.violation(x) <= SET_TOL
    }

    /// `other ⊂ self`: `h_other(f_i) ≤ g_i` for every row of `self`.
    /// Returns the largest excess relative to the row's offset, `(h − g_i)
    /// / g_i` (dimensionless, so the same in any units; the sets of ibt hold
    /// the origin inside, `g_i > 0`), or to `‖f_i‖` where `g_i ≤ 0`.
    /// `≤` a tolerance means contained.
    pub fn containment_excess(&self, other: &Polytope) -> Result<f64, PolytopeError> {
        let mut worst = f64::NEG_INFINITY;
        for i in 0..self.rows() {
            let fi = self.f.row(i).transpose();
            match other.support(&fi)? {
                Support::Finite(h) => {
                    worst = worst.max((h - self.g[i]) / row_scale(&fi, self.g[i]))
                }
                Support::Unbounded => return Ok(f64::INFINITY),
                Support::Empty => return Ok(f64::NEG_INFINITY),
            }
        }
        Ok(worst)
    }

    pub fn contains(&self, other: &Polytope) -> Result<bool, PolytopeError> {
        Ok(self.containment_excess(other)? <= SET_TOL)
    }

    /// `P ∩ Q` (rows stacked; call [`Polytope::minimal`] to reduce).
    pub fn intersect(&self, other: &Polytope) -> Result<Polytope, PolytopeError> {
        if self.dim() != other.dim() {
            return Err(PolytopeError::Shape(format!(
                "intersection of sets in R^{} and R^{}",
                self.dim(),
                other.dim()
            )));
        }
        let mut f = DMatrix::zeros(self.rows() + other.rows(), self.dim());
        f.rows_mut(0, self.rows()).copy_from(&self.f);
        f.rows_mut(self.rows(), other.rows()).copy_from(&other.f);
        let mut g = DVector::zeros(self.rows() + other.rows());
        g.rows_mut(0, self.rows()).copy_from(&self.g);
        g.rows_mut(self.rows(), other.rows()).copy_from(&other.g);
        Ok(Polytope { f, g })
    }

    /// `{x : M x ∈ P}`.
    pub fn preimage(&self, m: &DMatrix<f64>) -> Result<Polytope, PolytopeError> {
        if m.nrows() != self.dim() {
            return Err(PolytopeError::Shape(format!(
                "map with {} outputs into a set in R^{}",
                m.nrows(),
                self.dim()
            )));
        }
        Ok(Polytope {
            f: &self.f * m,
            g: self.g.clone(),
        })
    }

    /// Rows scaled to unit norm, zero rows dropped (an infeasible zero row,
    /// `0 ≤ g < 0`, is kept so that emptiness is not lost).
    fn row_scaled(&self) -> Polytope {
        let n = self.dim();
        let mut rows: Vec<(DVector<f64>, f64)> = Vec::new();
        for i in 0..self.rows() {
            let fi = self.f.row(i).transpose();
            let norm = fi.norm();
            if norm <= ZERO_TOL * (1.0 + self.g[i].abs()) {
                if self.g[i] < -SET_TOL {
                    rows.push((DVector::zeros(n), -1.0));
                }
                continue;
            }
            rows.push((fi / norm, self.g[i] / norm));
        }
        from_rows(n, &rows)
    }

    /// The same set without redundant rows (rows scaled to unit norm).
    ///
    /// Clarkson's output-sensitive method: from an interior point `c`, row
    /// `i` is tested by one LP over the rows already certified (`K`), with
    /// row `i` itself relaxed to bound the LP. If the optimum satisfies row
    /// `i`, the row is implied by a subset, hence redundant. Otherwise the
    /// ray from `c` to the optimum leaves the set through a facet: the first
    /// row it crosses is irredundant and joins `K`. Every LP has `|K| + 1`
    /// rows instead of all of them, which matters after Fourier–Motzkin.
    pub fn minimal(&self) -> Result<Polytope, PolytopeError> {
        match self.minimal_clarkson() {
            // An LP of Clarkson's method that the simplex could not finish
            // (seen: a pivot limit on five rows in 3-D, two of them a slab
            // 8e-4 thin): the sequential test, one LP over the other rows
            // per row, is posed differently and finishes.
            Err(PolytopeError::Lp(_)) => {
                self.row_scaled().without_duplicates().minimal_sequential()
            }
            other => other,
        }
    }

    fn minimal_clarkson(&self) -> Result<Polytope, PolytopeError> {
        let n = self.dim();
        let scaled = self.row_scaled().without_duplicates();
        let (centre, radius) = match scaled.chebyshev_ball() {
            Ok(b) => b,
            // Unbounded radius: a polyhedron containing arbitrarily large
            // balls (a slab, a cone). Any feasible point with slack works
            // as the ray origin, found with the radius capped.
            Err(PolytopeError::Unbounded) => scaled.capped_chebyshev_ball()?,
            Err(e) => return Err(e),
        };
        if radius < MIN_RADIUS {
            return scaled.minimal_sequential();
        }
        // Translate so that the interior point is the origin: slack s_i > 0.
        let slack: Vec<f64> = (0..scaled.rows())
            .map(|i| scaled.g[i] - scaled.f.row(i).transpose().dot(&centre))
            .collect();
        let p = scaled.rows();
        // The exact test: row i is implied by all the others.
        let implied_by_others = |i: usize| -> Result<bool, PolytopeError> {
            let others: Vec<(DVector<f64>, f64)> = (0..p)
                .filter(|&j| j != i)
                .map(|j| (scaled.f.row(j).transpose(), slack[j]))
                .collect();
            let fi = scaled.f.row(i).transpose();
            Ok(matches!(
                from_rows(n, &others).support(&fi)?,
                Support::Finite(h) if h <= slack[i] + SET_TOL
            ))
        };
        let mut in_k = vec![false; p];
        let mut k_rows: Vec<usize> = Vec::new();
        for i in 0..p {
            if in_k[i] {
                continue;
            }
            let fi = scaled.f.row(i).transpose();
            loop {
                let mut rows: Vec<(DVector<f64>, f64)> = k_rows
                    .iter()
                    .map(|&j| (scaled.f.row(j).transpose(), slack[j]))
                    .collect();
                // Relaxed copy of row i keeps the LP bounded.
                rows.push((fi.clone(), slack[i] + 1.0));
                let x = match from_rows(n, &rows).support_point(&fi) {
                    Ok(Some(x)) => x,
                    Ok(None) => return scaled.minimal_sequential(),
                    // The LP over K can be ill-posed where K's rows nearly
                    // coincide with row i (normals 4e-6 apart meet 2.5e5
                    // away, and the simplex stalled there): the exact test
                    // over all rows is well-posed.
                    Err(_) => {
                        if !implied_by_others(i)? {
                            in_k[i] = true;
                            k_rows.push(i);
                        }
                        break;
                    }
                };
                if fi.dot(&x) <= slack[i] + SET_TOL {
                    break; // implied by K: redundant
                }
                match first_crossing(&scaled.f, &slack, &x) {
                    Some(j) if !in_k[j] => {
                        in_k[j] = true;
                        k_rows.push(j);
                        if j == i {
                            break;
                        }
                    }
                    // A tie at a lower-dimensional face, or numerical
                    // trouble: decide this row by the exact test.
                    _ => {
                        if !implied_by_others(i)? {
                            in_k[i] = true;
                            k_rows.push(i);
                        }
                        break;
                    }
                }
            }
        }
        k_rows.sort_unstable();
        let kept: Vec<(DVector<f64>, f64)> = k_rows
            .iter()
            .map(|&j| (scaled.f.row(j).transpose(), scaled.g[j]))
            .collect();
        Ok(from_rows(n, &kept))
    }

    /// A point with positive slack in every row, for unbounded polyhedra:
    /// the Chebyshev LP with the radius capped at 1.
    fn capped_chebyshev_ball(&self) -> Result<(DVector<f64>, f64), PolytopeError> {
        let n = self.dim();
        let mut row = DMatrix::zeros(1, n + 1);
        row[(0, n)] = 1.0;
        let lifted = Polytope::new(
            DMatrix::from_fn(self.rows(), n + 1, |i, j| {
                if j < n {
                    self.f[(i, j)]
                } else {
                    self.f.row(i).norm()
                }
            }),
            self.g.clone(),
        )?
        .intersect(&Polytope::new(row, DVector::from_element(1, 1.0))?)?;
        let mut d = DVector::zeros(n + 1);
        d[n] = 1.0;
        let x = lifted.support_point(&d)?.ok_or(PolytopeError::Empty)?;
        Ok((x.rows(0, n).into_owned(), x[n]))
    }

    /// Rows with the same unit normal merged (the tightest kept). Sorting
    /// by the first coordinate keeps this near-linear.
    fn without_duplicates(&self) -> Polytope {
        let n = self.dim();
        let mut order: Vec<usize> = (0..self.rows()).collect();
        let key = |i: usize| if n > 0 { self.f[(i, 0)] } else { 0.0 };
        order.sort_by(|&a, &b| key(a).total_cmp(&key(b)));
        let mut rows: Vec<(DVector<f64>, f64)> = Vec::new();
        let mut window_start = 0;
        for &i in &order {
            let fi = self.f.row(i).transpose();
            while window_start < rows.len() && rows[window_start].0[0] < fi[0] - SET_TOL {
                window_start += 1;
            }
            if let Some(r) = rows[window_start..]
                .iter_mut()
                .find(|r| (&r.0 - &fi).amax() <= SET_TOL)
            {
                r.1 = r.1.min(self.g[i]);
            } else {
                rows.push((fi, self.g[i]));
            }
        }
        from_rows(n, &rows)
    }

    /// The plain method, one LP per row against all rows still kept; used
    /// for sets that are not full-dimensional.
    fn minimal_sequential(&self) -> Result<Polytope, PolytopeError> {
        let n = self.dim();
        if self.is_empty()? {
            return Err(PolytopeError::Empty);
        }
        let rows: Vec<(DVector<f64>, f64)> = (0..self.rows())
            .map(|i| (self.f.row(i).transpose(), self.g[i]))
            .collect();
        let mut keep = vec![true; rows.len()];
        for i in 0..rows.len() {
            keep[i] = false;
            let others: Vec<(DVector<f64>, f64)> = rows
                .iter()
                .zip(&keep)
                .filter(|(_, &k)| k)
                .map(|(r, _)| r.clone())
                .collect();
            keep[i] = match from_rows(n, &others).support(&rows[i].0)? {
                Support::Finite(h) => h > rows[i].1 + SET_TOL,
                Support::Unbounded => true,
                Support::Empty => return Err(PolytopeError::Empty),
            };
        }
        let kept: Vec<(DVector<f64>, f64)> = rows
            .into_iter()
            .zip(keep)
            .filter(|(_, k)| *k)
            .map(|(r, _)| r)
            .collect();
        Ok(from_rows(n, &kept))
    }

    /// `{x : F̂ x ≤ 1}` with `F̂_i = F_i / g_i`; needs the origin in the
    /// interior (every `g_i > 0`).
    pub fn normalized(&self) -> Result<Polytope, PolytopeError> {
        let mut f = self.f.clone();
        for i in 0..self.rows() {
            let gi = self.g[i];
            if gi <= SET_TOL * self.f.row(i).norm().max(1.0) {
                return Err(PolytopeError::OriginNotInterior { row: i, g: gi });
            }
            f.row_mut(i).scale_mut(1.0 / gi);
        }
        Ok(Polytope {
            g: DVector::from_element(self.rows(), 1.0),
            f,
        })
    }

    /// Eliminates the last `k` coordinates of a bounded polytope,
    /// `{x : ∃y, (x, y) ∈ P}` ([`crate::geometry::projection`]).
    pub fn project_out(&self, k: usize) -> Result<Polytope, PolytopeError> {
        crate::geometry::projection::project_out(self, k)
    }

    /// The vertices of a bounded, full-dimensional polytope (the walk of
    /// [`crate::geometry::hull::vertices`] on its minimal form).
    pub fn vertices(&self) -> Result<Vec<DVector<f64>>, PolytopeError> {
        Ok(crate::geometry::hull::vertices(&self.minimal()?)?.vertices)
    }

    /// Volume (Lebesgue measure in Rⁿ), exact up to round-off in any
    /// dimension: the pyramid decomposition over the face lattice
    /// ([`crate::geometry::lattice`]).
    pub fn volume(&self) -> Result<f64, PolytopeError> {
        let p = self.minimal()?;
        let vrep = crate::geometry::hull::vertices(&p)?;
        let lattice = crate::geometry::lattice::Lattice::new(&vrep.on_rows(p.rows()), p.dim());
        Ok(lattice.volume(&vrep.vertices))
    }
}

/// What a row's excess is measured against: its offset where positive (a
/// dimensionless excess), else its norm.
pub(crate) fn row_scale(f: &DVector<f64>, g: f64) -> f64 {
    if g > 0.0 {
        g
    } else {
        f.norm().max(f64::MIN_POSITIVE)
    }
}

/// Ray shooting from the origin (interior: every `slack > 0`) towards `x`:
/// the row first crossed, if it is unique. A tie means the ray meets a
/// lower-dimensional face, where the crossing row is not certainly a facet.
fn first_crossing(f: &DMatrix<f64>, slack: &[f64], x: &DVector<f64>) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    let mut tied = false;
    for j in 0..f.nrows() {
        let rate = f.row(j).transpose().dot(x);
        if rate <= 0.0 {
            continue;
        }
        let t = slack[j] / rate;
        match best {
            None => best = Some((j, t)),
            Some((_, bt)) if t < bt * (1.0 - 1e-9) => {
                best = Some((j, t));
                tied = false;
            }
            Some((_, bt)) if t <= bt * (1.0 + 1e-9) => tied = true,
            _ => {}
        }
    }
    if tied {
        None
    } else {
        best.map(|(j, _)| j)
    }
}

pub(crate) fn from_rows(n: usize, rows: &[(DVector<f64>, f64)]) -> Polytope {
    let mut f = DMatrix::zeros(rows.len(), n);
    let mut g = DVector::zeros(rows.len());
    for (i, (fi, gi)) in rows.iter().enumerate() {
        f.row_mut(i).copy_from(&fi.transpose());
        g[i] = *gi;
    }
    Polytope { f, g }
}

/// Orthonormal basis of `span{p − p0 : p ∈ face}` (columns) by
/// column-pivoted modified Gram–Schmidt, orthogonalized twice: a
/// rank-revealing QR whose basis stays orthonormal to machine precision even
/// for sliver faces (nalgebra's SVD vectors lose accuracy there).
/// An empty face has an empty basis.
pub(crate) fn affine_basis(verts: &[DVector<f64>], face: &[usize]) -> DMatrix<f64> {
    pivoted_basis(verts, face, usize::MAX, AFFINE_RANK_TOL)
}

/// The `dim` leading directions of [`affine_basis`], with no rank
/// decision: for a face whose dimension is known from the face lattice.
pub(crate) fn affine_frame(verts: &[DVector<f64>], face: &[usize], dim: usize) -> DMatrix<f64> {
    pivoted_basis(verts, face, dim, 0.0)
}

fn pivoted_basis(verts: &[DVector<f64>], face: &[usize], limit: usize, tol: f64) -> DMatrix<f64> {
    let Some(&first) = face.first() else {
        return DMatrix::zeros(verts.first().map_or(0, |v| v.len()), 0);
    };
    let n = verts[first].len();
    let mut rest: Vec<DVector<f64>> = face[1..]
        .iter()
        .map(|&v| &verts[v] - &verts[face[0]])
        .collect();
    // Relative to the face's own size, so that the rank does not depend on
    // the units.
    let scale = rest
        .iter()
        .map(|v| v.norm())
        .fold(f64::MIN_POSITIVE, f64::max);
    let mut basis: Vec<DVector<f64>> = Vec::new();
    while basis.len() < n.min(limit) {
        let Some((k, norm)) = rest
            .iter()
            .enumerate()
            .map(|(k, v)| (k, v.norm()))
            .max_by(|a, b| a.1.total_cmp(&b.1))
        else {
            break;
        };
        if norm <= tol * scale || norm == 0.0 {
            break;
        }
        let mut q = rest.swap_remove(k) / norm;
        for _ in 0..2 {
            for b in &basis {
                q -= b * b.dot(&q);
            }
            q = q.normalize();
        }
        for v in rest.iter_mut() {
            for _ in 0..2 {
                let c = q.dot(v);
                *v -= &q * c;
            }
        }
        basis.push(q);
    }
    DMatrix::from_fn(n, basis.len(), |r, c| basis[c][r])
}

/// Extreme rays of the pointed cone `{y ∈ R^d : a_i'y ≤ 0}` by the double
/// description method (Motzkin et al.) with the combinatorial adjacency test.
pub(crate) fn double_description(
    cons: &[DVector<f64>],
    d: usize,
) -> Result<Vec<DVector<f64>>, PolytopeError> {
    // Initial basis: d linearly independent constraints, greedily.
    let mut chosen: Vec<usize> = Vec::new();
    let mut q: Vec<DVector<f64>> = Vec::new(); // Gram–Schmidt of chosen rows
    for (i, a) in cons.iter().enumerate() {
        let mut v = a.clone();
        for b in &q {
            v -= b * b.dot(&v);
        }
        if v.norm() > 1e-8 * a.norm() {
            q.push(v.normalize());
            chosen.push(i);
            if chosen.len() == d {
                break;
            }
        }
    }
    if chosen.len() < d {
        return Err(PolytopeError::Unbounded);
    }
    let a0 = DMatrix::from_fn(d, d, |r, c| cons[chosen[r]][c]);
    let inv = a0.try_inverse().ok_or(PolytopeError::Unbounded)?;
    let words = cons.len().div_ceil(64);
    let mut rays: Vec<(DVector<f64>, Vec<u64>)> = Vec::new();
    for j in 0..d {
        // A0 r = −e_j: tight on every chosen row but j.
        let r = -inv.column(j);
        let mut z = vec![0u64; words];
        for (k, &ci) in chosen.iter().enumerate() {
            if k != j {
                z[ci / 64] |= 1 << (ci % 64);
            }
        }
        rays.push((r.normalize(), z));
    }
    for (i, a) in cons.iter().enumerate() {
        if chosen.contains(&i) {
            continue;
        }
        let vals: Vec<f64> = rays.iter().map(|(r, _)| a.dot(r)).collect();
        let tol = ZERO_TOL.max(1e-10) * a.norm();
        let pos: Vec<usize> = (0..rays.len()).filter(|&k| vals[k] > tol).collect();
        if pos.is_empty() {
            for (k, (_, z)) in rays.iter_mut().enumerate() {
                if vals[k].abs() <= tol {
                    z[i / 64] |= 1 << (i % 64);
                }
            }
            continue;
        }
        let neg: Vec<usize> = (0..rays.len()).filter(|&k| vals[k] < -tol).collect();
        let mut next: Vec<(DVector<f64>, Vec<u64>)> = Vec::new();
        for &p in &pos {
            for &m in &neg {
                let common: Vec<u64> = rays[p]
                    .1
                    .iter()
                    .zip(&rays[m].1)
                    .map(|(x, y)| x & y)
                    .collect();
                let count: u32 = common.iter().map(|w| w.count_ones()).sum();
                if (count as usize) + 2 < d {
                    continue;
                }
                let adjacent = !rays.iter().enumerate().any(|(k, (_, z))| {
                    k != p && k != m && common.iter().zip(z).all(|(c, zz)| c & !zz == 0)
                });
                if adjacent {
                    let r = &rays[m].0 * vals[p] - &rays[p].0 * vals[m];
                    let mut z = common;
                    z[i / 64] |= 1 << (i % 64);
                    next.push((r.normalize(), z));
                }
            }
        }
        for (k, ray) in rays.into_iter().enumerate() {
            if vals[k] <= tol {
                let mut ray = ray;
                if vals[k].abs() <= tol {
                    ray.1[i / 64] |= 1 << (i % 64);
                }
                next.push(ray);
            }
        }
        rays = next;
    }
    Ok(rays.into_iter().map(|(r, _)| r).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box(n: usize) -> Polytope {
        Polytope::from_box(&vec![-1.0; n], &vec![1.0; n])
    }

    #[test]
    fn box_vertices_and_volume() {
        for n in 1..=4 {
            let b = unit_box(n);
            assert_eq!(b.vertices().unwrap().len(), 1 << n);
            let v = b.volume().unwrap();
            assert!((v - (1 << n) as f64).abs() < 1e-9, "n={n} v={v}");
        }
    }

    #[test]
    fn simplex_volume_closed_form() {
        // {x ≥ 0, Σx ≤ 1} has volume 1/n!.
        for n in 2..=4 {
            let mut f = DMatrix::zeros(n + 1, n);
            let mut g = DVector::zeros(n + 1);
            for i in 0..n {
                f[(i, i)] = -1.0;
                f[(n, i)] = 1.0;
            }
            g[n] = 1.0;
            let p = Polytope::new(f, g).unwrap();
            let fact: f64 = (1..=n).map(|k| k as f64).product();
            assert!((p.volume().unwrap() - 1.0 / fact).abs() < 1e-12);
        }
    }

    #[test]
    fn redundancy_and_projection() {
        // The box with an extra implied row x1 + x2 ≤ 3.
        let b = unit_box(2);
        let extra = Polytope::new(
            DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
            DVector::from_element(1, 3.0),
        )
        .unwrap();
        assert_eq!(b.intersect(&extra).unwrap().minimal().unwrap().rows(), 4);
        // Projecting the 3-cube onto two coordinates gives the square.
        let sq = unit_box(3).project_out(1).unwrap();
        assert_eq!(sq.rows(), 4);
        assert!(sq.contains(&unit_box(2)).unwrap() && unit_box(2).contains(&sq).unwrap());
    }

    #[test]
    fn empty_and_unbounded() {
        let f = DMatrix::from_row_slice(2, 1, &[1.0, -1.0]);
        let empty = Polytope::new(f.clone(), DVector::from_vec(vec![-1.0, -1.0])).unwrap();
        assert!(empty.is_empty().unwrap());
        let half = Polytope::new(
            DMatrix::from_row_slice(1, 1, &[1.0]),
            DVector::from_element(1, 1.0),
        )
        .unwrap();
        assert!(!half.is_bounded().unwrap());
        assert!(unit_box(3).is_bounded().unwrap());
    }
}
