//! The IBC LP (10) as a multi-parametric LP that steps between optimal
//! bases: a second construction of its critical regions, independent of
//! the Cayley polytope's lower facets ([`super::cayley`]), against which
//! those cells are checked (issue 9: region count, union, `c*`).
//!
//! In `z = (ρ̂, c)` and `θ̂` — `ρ̂ = ρ ⊘ σ`, `θ̂ = θ ⊘ σ`, `σ` the extent of
//! `Ωv`, so that nothing depends on units — (10) is `min c` subject to
//! `G z ≤ w + S θ̂`:
//!
//! ```text
//!     F̂v ρ̂ − c ≤ 0,    −F̂o ρ̂ + c ≤ 1 − F̂o θ̂,    −c ≤ 0,    c ≤ 1.
//! ```
//!
//! It is degenerate twice over. Inside `Ωo` every row of `F̂v ρ̂ ≤ c` is
//! tight at `ρ̂ = 0, c = 0` (primal degeneracy: many bases, one point), and
//! where a face of `Ωo` is parallel to one of `Ωv` the optimal face is an
//! edge (dual degeneracy: the regions of different optimal bases overlap).
//! Both are settled by a lexicographic rule (Jones, Kerrigan & Maciejowski
//! 2007): the optimizer is the least `c`, then among those the least
//! `ρ̂1`, …, then the least `ρ̂n` — unique, so the regions where one basis
//! gives it have disjoint interiors.
//!
//! At a seed `θ̂`: the lexicographic optimum `z*` by `n + 1` LPs; among the
//! rows tight there, a basis `B` whose multipliers are lexicographically
//! positive for the objectives `(c, ρ̂1, …, ρ̂n)`
//! ([`crate::lp::lexicographic`]). That sign pattern does not depend on
//! `θ̂`: it certifies that `z_B(θ̂') = G_B⁻¹(w_B + S_B θ̂')` is the
//! lexicographic optimum wherever it is feasible, and the critical region
//! is where it is feasible. Neighbours are explored from just beyond each
//! facet ([`super::mpqp::explore`]), whose volume check makes a region
//! missed between two seeds an error.

// The cross-check's tolerances are the partition checks': volumes to 1e-9
// of vol(Ωv), containment as a distance in coordinates scaled by `Ωv`'s
// extent, `c` absolute beyond its round-off.
use super::check::{CONTINUITY_TOL, PARTITION_VOLUME_TOL, POINT_ROUNDOFF, SHARED_TOL};
use super::ibc::IbcPartition;
use super::mpqp::{explore, region_of, LawRows};
use super::ExplicitError;
use crate::geometry::hull;
use crate::geometry::polytope::Polytope;
use crate::lp::lexicographic::{self, lex_sign};
use crate::lp::{Lp, LpStatus};
use crate::sets::certificate::Certificate;
use nalgebra::{DMatrix, DVector};

/// A row is tight at the lexicographic optimum when its slack is below
/// the first of these, relative to `1 + |rhs|`, whose tight rows hold a
/// lexicographic basis (the stage LPs are verified to 1e-9 of their terms
/// and each stage has [`STAGE_ROOM`] to move in).
pub const TIGHT_TOLS: [f64; 3] = [1e-9, 1e-7, 1e-5];
/// Each stage of the lexicographic optimum fixes its objective to its
/// optimum plus this, relative to `1 + |optimum|`: room for the LP's own
/// round-off (at 1e-11 and 1e-9 a last stage on a thin face was refused as
/// infeasible by 2e-10), far below any step between vertices of the
/// optimal face.
pub const STAGE_ROOM: f64 = 1e-8;
/// The multipliers of the chosen basis, recomputed from scratch, must be
/// lexicographically positive with entries below this (relative to a
/// row's largest) read as zero.
pub const MULTIPLIER_ZERO_TOL: f64 = 1e-9;

/// A critical region of the lexicographic optimizer of (10), in the user's
/// coordinates: `c*(θ) = c_law'θ + c_offset` on it.
#[derive(Debug, Clone)]
pub struct CriticalRegion {
    pub region: Polytope,
    pub vertices: Vec<DVector<f64>>,
    pub volume: f64,
    pub c_law: DVector<f64>,
    pub c_offset: f64,
}

impl CriticalRegion {
    pub fn c(&self, theta: &DVector<f64>) -> f64 {
        self.c_law.dot(theta) + self.c_offset
    }
}

/// (10) in the scaled coordinates (module documentation).
struct IbcLp {
    g: DMatrix<f64>,
    w: DVector<f64>,
    s: DMatrix<f64>,
    /// The lexicographic objectives as columns: `c`, then `ρ̂1 … ρ̂n`.
    objectives: DMatrix<f64>,
}

impl IbcLp {
    fn new(fo: &DMatrix<f64>, fv: &DMatrix<f64>) -> IbcLp {
        let (mv, mo, n) = (fv.nrows(), fo.nrows(), fv.ncols());
        let m = mv + mo + 2;
        let mut g = DMatrix::zeros(m, n + 1);
        let mut w = DVector::zeros(m);
        let mut s = DMatrix::zeros(m, n);
        for i in 0..mv {
            g.view_mut((i, 0), (1, n)).copy_from(&fv.row(i));
            g[(i, n)] = -1.0;
        }
        for i in 0..mo {
            g.view_mut((mv + i, 0), (1, n)).copy_from(&-fo.row(i));
            g[(mv + i, n)] = 1.0;
            w[mv + i] = 1.0;
            s.view_mut((mv + i, 0), (1, n)).copy_from(&-fo.row(i));
        }
        g[(mv + mo, n)] = -1.0;
        g[(mv + mo + 1, n)] = 1.0;
        w[mv + mo + 1] = 1.0;
        let objectives = DMatrix::from_fn(n + 1, n + 1, |i, k| {
            f64::from(u8::from(i == (k + n) % (n + 1)))
        });
        IbcLp {
            g,
            w,
            s,
            objectives,
        }
    }

    /// The lexicographic optimum at `θ̂`: `c`, then each `ρ̂j`, minimized
    /// in turn with the earlier objectives held at their optima.
    fn lex_optimum(&self, theta: &DVector<f64>) -> Result<DVector<f64>, ExplicitError> {
        let rhs = &self.w + &self.s * theta;
        let (mut a, mut b) = (self.g.clone(), rhs);
        let mut z = DVector::zeros(self.g.ncols());
        for k in 0..self.objectives.ncols() {
            let f = self.objectives.column(k).into_owned();
            let s = Lp::inequalities(f.clone(), a.clone(), b.clone()).solve()?;
            if s.status != LpStatus::Optimal {
                return Err(ExplicitError::Numerical(format!(
                    "the IBC LP at a seed is {:?}",
                    s.status
                )));
            }
            let rows = a.nrows();
            a = a.insert_row(rows, 0.0);
            a.set_row(rows, &f.transpose());
            b = b.push(s.objective + STAGE_ROOM * (1.0 + s.objective.abs()));
            z = s.x;
        }
        Ok(z)
    }

    /// The critical region and law `z = law θ̂ + offset` at a seed (module
    /// documentation).
    fn region_at(
        &self,
        theta: &DVector<f64>,
        domain: &Polytope,
        domain_vertices: &[DVector<f64>],
    ) -> Result<(Polytope, DMatrix<f64>, DVector<f64>), ExplicitError> {
        let z = self.lex_optimum(theta)?;
        let rhs = &self.w + &self.s * theta;
        // The rows within a tolerance of tight, the tolerance widened until
        // their cone holds a lexicographic basis: the stage LPs' room lets
        // the optimum drift off a vertex of a thin face (a row 1.2e-9 from
        // tight was missed at 1e-9, on a random 3-state system). A row taken
        // in wrongly gives a basis whose point is not feasible at the seed,
        // and a region that does not hold it, which the exploration refuses.
        let slack: Vec<f64> = (0..self.g.nrows())
            .map(|i| (rhs[i] - self.g.row(i).dot(&z.transpose())) / (1.0 + rhs[i].abs()))
            .collect();
        let basis = TIGHT_TOLS
            .iter()
            .find_map(|&tol| {
                let tight: Vec<usize> = (0..slack.len()).filter(|&i| slack[i] <= tol).collect();
                let m =
                    -DMatrix::from_fn(self.g.ncols(), tight.len(), |j, c| self.g[(tight[c], j)]);
                let basis = lexicographic::feasible_basis(&m, &self.objectives)?;
                Some(basis.into_iter().map(|c| tight[c]).collect::<Vec<usize>>())
            })
            .ok_or_else(|| {
                ExplicitError::Numerical(
                    "no lexicographically optimal basis among the rows tight at a seed".into(),
                )
            })?;
        let p = basis.len();
        let gb = DMatrix::from_fn(p, p, |r, j| self.g[(basis[r], j)]);
        let lu = gb.clone().lu();
        let singular = || ExplicitError::Numerical("a lexicographic basis is singular".into());
        // The certificate, from scratch: multipliers −G_B'⁻¹·(objectives)
        // with lexicographically positive rows.
        let multipliers = -gb
            .transpose()
            .lu()
            .solve(&self.objectives)
            .ok_or_else(singular)?;
        for r in 0..p {
            let row: Vec<f64> = multipliers.row(r).iter().copied().collect();
            if lex_sign(&row, MULTIPLIER_ZERO_TOL) != 1 {
                return Err(ExplicitError::Numerical(format!(
                    "a basis' multipliers are not lexicographically positive: {row:?}"
                )));
            }
        }
        let sb = DMatrix::from_fn(p, self.s.ncols(), |r, j| self.s[(basis[r], j)]);
        let wb = DVector::from_fn(p, |r, _| self.w[basis[r]]);
        let law = lu.solve(&sb).ok_or_else(singular)?;
        let offset = lu.solve(&wb).ok_or_else(singular)?;
        let rows = LawRows {
            g: &self.g,
            h: &self.w,
            s: &self.s,
        };
        let extra = rows.feasibility(&law, &offset, &basis, domain.g().amax());
        Ok((region_of(domain, domain_vertices, extra)?, law, offset))
    }
}

/// The critical regions of (10) over `Ωv = {Fv θ ≤ 1}` (`outer` its
/// vertices), `Ωo = {Fo θ ≤ 1}`, by exploration (module documentation),
/// seeded also at the points `start` (user coordinates).
///
/// Stepping 1e-7 of `Ωv` across a facet jumps over a sliver thinner than
/// that (the triple integrator has two, 1.6e-10 of `vol(Ωv)` each); with
/// the Cayley cells' centres as `start`, every cell is visited. The
/// regions are still the LP's alone: a seed only says where to look.
pub fn critical_regions(
    fo: &DMatrix<f64>,
    fv: &DMatrix<f64>,
    outer: &[DVector<f64>],
    start: &[DVector<f64>],
) -> Result<Vec<CriticalRegion>, ExplicitError> {
    let sigma = hull::extent(outer);
    let scale = DMatrix::from_diagonal(&sigma);
    let lp = IbcLp::new(&(fo * &scale), &(fv * &scale));
    let domain =
        Polytope::new(fv * &scale, DVector::from_element(fv.nrows(), 1.0))?.normalized()?;
    let vrep = hull::vertices(&domain)?;
    let volume = hull::polytope_volume(&domain, &vrep);
    let start: Vec<DVector<f64>> = start.iter().map(|p| p.component_div(&sigma)).collect();
    let pieces = explore(&domain, &vrep.vertices, volume, &start, |seed| {
        lp.region_at(seed, &domain, &vrep.vertices).map(Some)
    })?;
    let n = sigma.len();
    let jacobian: f64 = sigma.iter().product();
    let unscale = DMatrix::from_diagonal(&sigma.map(|s| 1.0 / s));
    pieces
        .into_iter()
        .map(|p| {
            Ok(CriticalRegion {
                region: Polytope::new(p.region.f() * &unscale, p.region.g().clone())?,
                vertices: p.vertices.iter().map(|v| v.component_mul(&sigma)).collect(),
                volume: p.volume * jacobian,
                c_law: p.law.row(n).transpose().component_div(&sigma),
                c_offset: p.offset[n],
            })
        })
        .collect()
}

/// The Cayley cells against the mpLP's regions: every region lies in one
/// cell and carries its `c*`, the regions of each cell fill it, and they
/// fill `Ωv` — so the cells are the regions where `c*` is affine, no more
/// and no fewer.
pub fn cross_check(
    ibc: &IbcPartition,
    regions: &[CriticalRegion],
    sigma: &DVector<f64>,
    outer_volume: f64,
) -> Vec<Certificate> {
    let cells = &ibc.cells;
    let mut cell_volume = vec![0.0; cells.len()];
    for p in &ibc.pieces {
        cell_volume[p.cell] += p.volume;
    }
    let mut filled = vec![0.0; cells.len()];
    let (mut outside, mut c_gap) = (0.0f64, 0.0f64);
    for r in regions {
        // The cell that holds the region's vertices best.
        let excess = |cell: &super::cayley::IbcCell| {
            r.vertices
                .iter()
                .map(|v| cell.region.scaled_violation(v, sigma))
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let Some((k, worst)) = cells
            .iter()
            .enumerate()
            .map(|(k, cell)| (k, excess(cell)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            outside = f64::INFINITY;
            continue;
        };
        outside = outside.max(worst);
        filled[k] += r.volume;
        // Both laws are exact to a few ε of their terms, which on the
        // steep slivers (slopes of 1e6) is 1e-9: allowed, as the closed-loop
        // check allows it.
        for v in &r.vertices {
            let terms = cells[k].g.component_mul(v).abs().sum();
            let gap = (r.c(v) - cells[k].c(v)).abs() - POINT_ROUNDOFF * terms;
            c_gap = c_gap.max(gap);
        }
    }
    let total: f64 = regions.iter().map(|r| r.volume).sum();
    let cover = (total / outer_volume - 1.0).abs();
    let reached = filled.iter().filter(|&&v| v > 0.0).count();
    // Relative to vol(Ωv), not to the cell: a sliver's region computed
    // from its rows has vertices only as good as those nearly parallel rows
    // allow (1e-7 on the triple integrator's slivers of 1e-10 of vol(Ωv),
    // where the Cayley cell's vertices are exact).
    let fill = (0..cells.len())
        .map(|k| (filled[k] - cell_volume[k]).abs() / outer_volume)
        .fold(0.0, f64::max);
    vec![
        Certificate {
            name: "mpLP regions cover Ωv (volumes)",
            excess: cover,
            ok: cover <= PARTITION_VOLUME_TOL,
            detail: Some(format!("{} regions", regions.len())),
        },
        Certificate {
            name: "mpLP regions lie in one Cayley cell each",
            excess: outside,
            ok: outside <= SHARED_TOL,
            detail: None,
        },
        Certificate {
            name: "mpLP c* equals the Cayley cells' c*",
            excess: c_gap,
            ok: c_gap <= CONTINUITY_TOL,
            detail: None,
        },
        Certificate {
            name: "mpLP regions fill every Cayley cell (volumes)",
            excess: fill,
            ok: fill <= PARTITION_VOLUME_TOL && reached == cells.len(),
            detail: Some(format!(
                "{reached} of {} cells reached; relative to vol(Ωv)",
                cells.len()
            )),
        },
    ]
}

/// Where the cross-check seeds the mpLP: the Cayley cells' Chebyshev
/// centres ([`critical_regions`]). A cell without one (an empty or
/// unbounded row set, which the partition checks fail on) gives no seed.
pub fn cell_centres(ibc: &IbcPartition) -> Vec<DVector<f64>> {
    ibc.cells
        .iter()
        .filter_map(|c| c.region.chebyshev_ball().ok().map(|(centre, _)| centre))
        .collect()
}

/// The whole cross-check of the cells of `ibc` for `Ωo = {Fo θ ≤ 1}`,
/// `Ωv = {Fv θ ≤ 1}` (vertices `outer`, volume `outer_volume`): the mpLP's
/// regions, then [`cross_check`]. An mpLP that cannot finish is a failed
/// check, named, never a pass.
pub fn cross_check_cells(
    ibc: &IbcPartition,
    fo: &DMatrix<f64>,
    fv: &DMatrix<f64>,
    outer: &[DVector<f64>],
    outer_volume: f64,
) -> Vec<Certificate> {
    match critical_regions(fo, fv, outer, &cell_centres(ibc)) {
        Ok(regions) => cross_check(ibc, &regions, &hull::extent(outer), outer_volume),
        Err(e) => vec![Certificate {
            name: "mpLP regions of the IBC LP computed",
            excess: f64::INFINITY,
            ok: false,
            detail: Some(e.to_string()),
        }],
    }
}
