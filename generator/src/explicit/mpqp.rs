//! A small multi-parametric QP: the least-norm selection on a cell where
//! an LP's optimal face is more than a point (DESIGN.md §3),
//!
//! ```text
//!     z*(θ) = argmin ½ z'Wz   subject to   G z ≤ h + S θ,     θ ∈ K,
//! ```
//!
//! `W ≻ 0`. `z*` is unique, continuous and piecewise affine in `θ`. The
//! pieces are found by exploration: at a point `θ₀` the exact QP gives
//! `z₀`; a basic solution of the KKT conditions `W z₀ + G_T' μ = 0, μ ≥ 0`
//! over the tight rows `T` gives a support `B` with independent rows and
//! positive multipliers; the law of `B`,
//! `z(θ) = W⁻¹G_B'(G_B W⁻¹ G_B')⁻¹ (h_B + S_B θ)` (computed by the
//! null-space method, `least_norm_on_rows`), is optimal exactly where
//! it is feasible and its multipliers are non-negative — a polytope in `θ`,
//! the critical region. The neighbours are explored from points just
//! beyond each of its facets that lie inside `K`. The union is checked by
//! volume, so a piece missed between two steps is an error, not a hole.

use super::ExplicitError;
use crate::geometry::hull;
use crate::geometry::polytope::{Polytope, PolytopeError};
use crate::lp::qp::{self, QpStatus};
use crate::lp::{Lp, LpStatus};
use nalgebra::{DMatrix, DVector};

/// A row is tight at `z₀` when its slack is below this, relative to
/// `1 + |rhs|`: the exact QP's answers are feasible to 1e-12.
pub const TIGHT_TOL: f64 = 1e-9;
/// A KKT multiplier below this (relative to the largest) is zero: the row
/// is weakly active and leaves the support.
pub const MULTIPLIER_TOL: f64 = 1e-10;
/// `z₀` is the least-norm point of the cell's face (no inequality in its
/// support) when the reduced gradient `N'W z₀` is below this, relative to
/// `‖W z₀‖∞` or to `‖W‖` times the size of `z` in the problem, whichever
/// is larger: round-off of the exact QP.
pub const STATIONARY_TOL: f64 = 1e-12;
/// A region row whose coefficients are below this, relative to the sizes
/// of the data that made it, is constant on the cell (module docs); one
/// whose data are below it relative to the problem's largest row is
/// round-off.
pub const ROW_ZERO_TOL: f64 = 1e-10;
/// A region row cuts the domain when some vertex of the domain violates it
/// by more than this (relative to the vertex's size); one that holds at
/// every vertex to this holds on the domain to round-off and is left out.
/// The law's rows are accurate to ~1e-9 where the problem is degenerate
/// (seen: a row of the vertex LP through an edge of a sliver face of a
/// vehicle model's `Ωv`, 1.3e-9 outside two of its vertices, which cut a
/// strip of 1.2e-9 of the face off the only piece, and no seed can reach
/// a strip that thin); a genuine cut that shallow moves the law by that
/// distance times its slope, which the partition checks bound.
pub const CUT_TOL: f64 = 1e-8;
/// The KKT residual accepted, for a unit right-hand side.
pub const KKT_TOL: f64 = 1e-9;
/// A row adds to a support when its distance from the span of the rows
/// already in it exceeds this, relative to its norm.
pub const INDEPENDENT_TOL: f64 = 1e-9;
/// The step beyond a region's facet to the next seed, relative to the
/// cell's diameter: far above round-off, below any piece worth having (a
/// thinner one would be missed, and the volume check below says so).
pub const STEP: f64 = 1e-7;
/// The pieces' volumes must add up to the cell's to this, relative.
pub const VOLUME_TOL: f64 = 1e-9;
/// A piece with a Chebyshev radius below this (relative to the cell's) is
/// not full-dimensional: the seed sat on a boundary between pieces.
pub const THIN_TOL: f64 = 1e-9;
/// A seed is inside a region when it is this fraction of the step beyond
/// the region's rows, at most (and strictly inside when this far within):
/// far below the step, far above round-off.
pub const SEED_MARGIN: f64 = 1e-3;
/// The largest step across a facet, relative to the domain's diameter,
/// when the nearer seeds returned the old law.
pub const MAX_STEP: f64 = 1e-3;
/// The smallest step across a facet, relative to the domain's diameter,
/// when the region beyond did not reach back to the facet (a sliver
/// between): ten times the seed margin.
pub const MIN_STEP: f64 = 1e-9;
/// How much shorter each retried step is.
pub const MIN_STEP_RATIO: f64 = 100.0;
/// How far toward a vertex of the domain the first seed moves when it sits
/// on a boundary between pieces (relative to the distance).
pub const NUDGE: f64 = 0.1;
/// Times a seed on a boundary is moved before it is given up.
pub const MAX_NUDGES: usize = 3;
/// Two pieces have the same law when their slopes and offsets agree to
/// this, relative to their size (the domain is of unit size in its
/// coordinates, so slope and offset are of the law's size): round-off of
/// one KKT solve.
pub const SAME_LAW_TOL: f64 = 1e-12;
/// Cap on the pieces of one cell.
pub const MAX_PIECES: usize = 10_000;
/// Most pieces of one law whose union's volume is computed by
/// inclusion–exclusion (at most `2^k − 1` intersections; empty ones are
/// not extended).
pub const UNION_MAX_PIECES: usize = 12;

/// The parametric problem.
#[derive(Debug, Clone)]
pub struct LeastNorm {
    pub weight: DMatrix<f64>,
    /// Rows that hold with equality on the whole cell (the faces that the
    /// cell joins): always in the law, with free multipliers. Left to the
    /// sign test, a zero multiplier would drop one and the law would leave
    /// the face on one side of the seed.
    pub equalities: Vec<usize>,
    pub g: DMatrix<f64>,
    pub h: DVector<f64>,
    pub s: DMatrix<f64>,
}

/// A point to explore from; `across`: the facet point and normal it was
/// stepped from, `step` how far (relative to the domain's diameter);
/// `hint`: one of the given points, which may be given up.
struct Seed {
    point: DVector<f64>,
    across: Option<(DVector<f64>, DVector<f64>)>,
    step: f64,
    nudges: usize,
    hint: bool,
}

/// The rows that define a piece's law.
struct Support {
    inequalities: Vec<usize>,
    equalities: Vec<usize>,
}

/// `z = law θ + offset` on `region`.
#[derive(Debug, Clone)]
pub struct Piece {
    pub region: Polytope,
    /// The region's vertices.
    pub vertices: Vec<DVector<f64>>,
    pub law: DMatrix<f64>,
    pub offset: DVector<f64>,
    pub volume: f64,
}

impl LeastNorm {
    fn rhs(&self, theta: &DVector<f64>) -> DVector<f64> {
        &self.h + &self.s * theta
    }

    /// `z*(θ)` by the exact active-set QP, in the face that the implicit
    /// equalities leave, `z = z_E(θ) + N ζ`: there the feasible set has an
    /// interior (on the cell's own interior), which a QP on the thin set in
    /// `z` would not.
    pub fn solve(&self, theta: &DVector<f64>) -> Result<DVector<f64>, ExplicitError> {
        let n = self.g.ncols();
        let rhs = self.rhs(theta);
        let equalities = spanning_rows(&self.g, &self.equalities);
        let ge = DMatrix::from_fn(equalities.len(), n, |r, j| self.g[(equalities[r], j)]);
        let he = DVector::from_fn(equalities.len(), |r, _| rhs[equalities[r]]);
        let z_e = if equalities.is_empty() {
            DVector::zeros(n)
        } else {
            let (q1, r1) = row_space(&ge)?;
            let a = r1.transpose().solve_lower_triangular(&he).ok_or_else(|| {
                ExplicitError::Numerical("the cell's face rows are dependent".into())
            })?;
            q1 * a
        };
        let null = null_space(&self.g, &equalities, n);
        if null.ncols() == 0 {
            return Ok(z_e);
        }
        let rest: Vec<usize> = (0..self.g.nrows())
            .filter(|i| !self.equalities.contains(i))
            .collect();
        let g_rest = DMatrix::from_fn(rest.len(), n, |r, j| self.g[(rest[r], j)]);
        let h_rest = DVector::from_fn(rest.len(), |r, _| rhs[rest[r]]) - &g_rest * &z_e;
        let hess = null.transpose() * &self.weight * &null;
        let q = null.transpose() * (&self.weight * &z_e);
        match qp::solve(&hess, &q, &(&g_rest * &null), &h_rest) {
            (QpStatus::Optimal, zeta) => Ok(z_e + null * zeta),
            (status, _) => Err(ExplicitError::Numerical(format!(
                "least-norm selection at a seed: {status:?}"
            ))),
        }
    }

    /// The support of `z₀`: the rows that define its law — the cell's
    /// implicit equalities `E` (free multipliers), then the tight
    /// inequalities with a positive multiplier in the KKT conditions
    /// `W z₀ + G_E'ν + G_T'μ = 0, μ ≥ 0`. Those are solved in the null
    /// space `N` of `G_E` (a dimension or two), where they read
    /// `N'G_T'μ = −N'W z₀`: scaled to a unit right-hand side, so that a
    /// multiplier of 1e-7 (a seed 1e-7 past a facet) counts as fully as
    /// one of 1, by a basic solution of
    /// `min 1'(p + q) s.t. N'G_T'μ + p − q = b, μ, p, q ≥ 0` (its positive
    /// multipliers are on independent rows).
    fn support(&self, theta: &DVector<f64>, z0: &DVector<f64>) -> Result<Support, ExplicitError> {
        let n = z0.len();
        let equalities = spanning_rows(&self.g, &self.equalities);
        let null = null_space(&self.g, &equalities, n);
        let b = -(null.transpose() * (&self.weight * z0));
        let rhs = self.rhs(theta);
        // Relative to `W`'s gradients at the problem's size too: `z₀` at
        // the origin to round-off (2e-22) has a gradient of that size, all
        // of it noise.
        let scale = (&self.weight * z0)
            .amax()
            .max(self.weight.amax() * z_size(&self.g, &rhs));
        if null.ncols() == 0 || b.amax() <= STATIONARY_TOL * scale {
            return Ok(Support {
                inequalities: Vec::new(),
                equalities,
            });
        }
        let b = &b / b.norm();
        let tight: Vec<usize> = (0..self.g.nrows())
            .filter(|&i| {
                !self.equalities.contains(&i)
                    && rhs[i] - self.g.row(i).dot(&z0.transpose())
                        <= TIGHT_TOL * (1.0 + rhs[i].abs())
            })
            .collect();
        let (k, d) = (tight.len(), null.ncols());
        let vars = k + 2 * d;
        let mut e = DMatrix::zeros(d, vars);
        for (c, &i) in tight.iter().enumerate() {
            let a = null.transpose() * self.g.row(i).transpose();
            e.column_mut(c).copy_from(&a);
        }
        for j in 0..d {
            e[(j, k + j)] = 1.0;
            e[(j, k + d + j)] = -1.0;
        }
        let mut cost = DVector::zeros(vars);
        cost.rows_mut(k, 2 * d).fill(1.0);
        let lp = Lp {
            c: cost,
            a: -DMatrix::identity(vars, vars),
            b: DVector::zeros(vars),
            e,
            f: b,
        };
        let s = lp
            .solve()
            .map_err(|e| ExplicitError::Numerical(format!("the KKT multipliers' LP: {e}")))?;
        if s.status != LpStatus::Optimal || s.objective > KKT_TOL {
            return Err(ExplicitError::Numerical(
                "the least-norm selection's KKT conditions have no solution".into(),
            ));
        }
        let largest = s.x.rows(0, k).amax().max(f64::MIN_POSITIVE);
        let mut order: Vec<usize> = (0..k)
            .filter(|&c| s.x[c] > MULTIPLIER_TOL * largest)
            .collect();
        order.sort_by(|&a, &b| s.x[b].total_cmp(&s.x[a]));
        let inequalities = independent_rows(&self.g, order.iter().map(|&c| tight[c]), &equalities);
        Ok(Support {
            inequalities,
            equalities,
        })
    }

    /// The critical region and law of a support.
    fn piece(
        &self,
        support: &Support,
        cell: &Polytope,
        cell_vertices: &[DVector<f64>],
    ) -> Result<(Polytope, DMatrix<f64>, DVector<f64>), ExplicitError> {
        let (n, p) = (self.g.ncols(), self.s.ncols());
        let rows: Vec<usize> = support
            .inequalities
            .iter()
            .chain(&support.equalities)
            .copied()
            .collect();
        let gb = DMatrix::from_fn(rows.len(), n, |r, j| self.g[(rows[r], j)]);
        // KKT on the support, W z + G_B'μ = 0 and G_B z = h_B + S_B θ, for
        // the offset (right-hand side h_B) and each column of the law (S_B).
        let mut rhs = DMatrix::zeros(rows.len(), p + 1);
        for (r, &i) in rows.iter().enumerate() {
            rhs[(r, 0)] = self.h[i];
            for j in 0..p {
                rhs[(r, j + 1)] = self.s[(i, j)];
            }
        }
        let (z, mu) = least_norm_on_rows(&self.weight, &gb, &rhs)?;
        let (offset, law) = (z.column(0).into_owned(), z.columns(1, p).into_owned());
        let (mu_off, mu_law) = (mu.column(0).into_owned(), mu.columns(1, p).into_owned());
        // Rows: the cell; μ(θ) ≥ 0 on the inequalities of the support;
        // G z(θ) ≤ h + S θ on every row not in the support (the rows of
        // the support hold with equality).
        let mut extra: Vec<(DVector<f64>, f64)> = (0..support.inequalities.len())
            .map(|r| (-mu_law.row(r).transpose(), mu_off[r]))
            .collect();
        let law_rows = LawRows {
            g: &self.g,
            h: &self.h,
            s: &self.s,
        };
        extra.extend(law_rows.feasibility(&law, &offset, &rows, cell.g().amax()));
        Ok((region_of(cell, cell_vertices, extra)?, law, offset))
    }

    /// Whether the cell's implicit equalities fix `z` (a unique optimizer,
    /// affine on the whole cell).
    pub fn is_determined(&self) -> bool {
        spanning_rows(&self.g, &self.equalities).len() == self.g.ncols()
    }

    /// The pieces of `z*` over `cell` (module documentation).
    pub fn partition(
        &self,
        cell: &Polytope,
        cell_vertices: &[DVector<f64>],
        cell_volume: f64,
    ) -> Result<Vec<Piece>, ExplicitError> {
        // Face rows that fix `z` completely (a unique optimizer, as on a
        // pyramid cell): one law on the whole cell, no exploration — and no
        // LP on a sliver cell, whose round-off can outgrow it.
        let equalities = spanning_rows(&self.g, &self.equalities);
        if equalities.len() == self.g.ncols() {
            let support = Support {
                inequalities: Vec::new(),
                equalities,
            };
            let (_, law, offset) = self.piece(&support, cell, cell_vertices)?;
            return Ok(vec![Piece {
                region: cell.clone(),
                vertices: cell_vertices.to_vec(),
                law,
                offset,
                volume: cell_volume,
            }]);
        }
        explore(cell, cell_vertices, cell_volume, &[], |seed| {
            self.piece_at(seed, cell, cell_vertices).map(Some)
        })
    }

    /// The critical region and law at `seed` (a region, not yet checked
    /// for thinness).
    pub fn piece_at(
        &self,
        seed: &DVector<f64>,
        cell: &Polytope,
        cell_vertices: &[DVector<f64>],
    ) -> Result<(Polytope, DMatrix<f64>, DVector<f64>), ExplicitError> {
        let z0 = self.solve(seed)?;
        let support = self.support(seed, &z0)?;
        self.piece(&support, cell, cell_vertices)
    }
}

/// The rows `G z ≤ h + S θ` of a parametric problem.
pub(super) struct LawRows<'a> {
    pub g: &'a DMatrix<f64>,
    pub h: &'a DVector<f64>,
    pub s: &'a DMatrix<f64>,
}

impl LawRows<'_> {
    /// `G z(θ) ≤ h + S θ` in `θ` for the law `z(θ) = law θ + offset`, on
    /// every row not in `support` (those hold with equality), with
    /// `theta_scale` the size of the domain of `θ`.
    pub fn feasibility(
        &self,
        law: &DMatrix<f64>,
        offset: &DVector<f64>,
        support: &[usize],
        theta_scale: f64,
    ) -> Vec<(DVector<f64>, f64)> {
        let gl = self.g * law - self.s;
        let go = self.h - self.g * offset;
        // The sizes a row's terms are judged by: of `z` and of `θ` (the
        // domain's).
        let z_scale = z_size(self.g, self.h);
        let size: Vec<f64> = (0..self.g.nrows())
            .map(|i| {
                self.g.row(i).amax() * z_scale
                    + self.s.row(i).amax() * theta_scale
                    + self.h[i].abs()
            })
            .collect();
        // A row whose data are all round-off next to the problem's largest
        // (a facet of `Ωv` that holds the whole face: `0·w ≤ 0 + 9e-17·s`)
        // is no row: judged by its own size, its round-off was a cut
        // through the middle of the face.
        let noise = ROW_ZERO_TOL * size.iter().copied().fold(0.0, f64::max);
        (0..self.g.nrows())
            .filter(|i| !support.contains(i) && size[*i] > noise)
            .filter_map(|i| {
                // A row whose θ-coefficients vanish to round-off (a face row
                // that the support implies) is constant on the domain:
                // scaled to unit norm it would be a random cut. Holding, it
                // is left out; violated, the law is feasible nowhere, and
                // the row `0 ≤ go < 0` says so.
                if gl.row(i).amax() * theta_scale > ROW_ZERO_TOL * size[i] {
                    Some((gl.row(i).transpose(), go[i]))
                } else if go[i] < -ROW_ZERO_TOL * size[i] {
                    Some((DVector::zeros(gl.ncols()), go[i]))
                } else {
                    None
                }
            })
            .collect()
    }
}

/// The size of `z` in the rows `G z ≤ rhs`: the largest distance of a
/// constraint from the origin. A row without `z` (a facet of `Ωv` that `B`
/// does not reach) bounds `θ` alone and says nothing of it; counted, its
/// `|rhs|/0` made every size infinite and every row of a law negligible.
fn z_size(g: &DMatrix<f64>, rhs: &DVector<f64>) -> f64 {
    (0..g.nrows())
        .filter(|&i| g.row(i).amax() > 0.0)
        .map(|i| rhs[i].abs() / g.row(i).amax())
        .fold(0.0, f64::max)
}

/// The polytope of `domain`'s rows and the rows `extra` that cut it (at
/// some vertex of the domain, by more than [`CUT_TOL`]), every row of unit
/// norm. A row that holds at every vertex of the domain is redundant
/// there: left in, the hundreds of such rows (every constraint of the
/// problem gives one) make the region's LPs large and fragile.
pub(super) fn region_of(
    domain: &Polytope,
    domain_vertices: &[DVector<f64>],
    extra: Vec<(DVector<f64>, f64)>,
) -> Result<Polytope, ExplicitError> {
    let domain_rows = domain.rows();
    let out: Vec<(DVector<f64>, f64)> = (0..domain_rows)
        .map(|i| (domain.f().row(i).transpose(), domain.g()[i]))
        .chain(extra)
        .enumerate()
        .filter(|(k, (f, g))| {
            if f.amax() == 0.0 {
                // `0 ≤ g`: nothing, or nowhere.
                return *g < 0.0;
            }
            *k < domain_rows
                || domain_vertices
                    .iter()
                    .any(|v| f.dot(v) - g > CUT_TOL * f.norm() * (1.0 + v.amax()))
        })
        .map(|(_, (f, g))| {
            let norm = f.norm();
            if norm == 0.0 {
                (f, g)
            } else {
                (f / norm, g / norm)
            }
        })
        .collect();
    let p = domain.dim();
    let f = DMatrix::from_fn(out.len(), p, |i, j| out[i].0[j]);
    let g = DVector::from_fn(out.len(), |i, _| out[i].1);
    Ok(Polytope::new(f, g)?)
}

/// The pieces of a piecewise-affine map over `domain`, explored from its
/// Chebyshev centre and from `start` (points where pieces are expected
/// that stepping might jump over; none are needed otherwise):
/// `piece_at(seed)` gives the critical region and law at
/// a seed (`None`: the seed belongs to no piece of this map, as where an
/// LP's dual is not optimal); the neighbours are explored from points just
/// beyond each facet of each region, inside `domain`. The volumes must add
/// up to `domain_volume`: a piece missed between two seeds is an error.
pub fn explore(
    domain: &Polytope,
    domain_vertices: &[DVector<f64>],
    domain_volume: f64,
    start: &[DVector<f64>],
    mut piece_at: impl FnMut(
        &DVector<f64>,
    )
        -> Result<Option<(Polytope, DMatrix<f64>, DVector<f64>)>, ExplicitError>,
) -> Result<Vec<Piece>, ExplicitError> {
    let (centre, radius) = domain.chebyshev_ball()?;
    let diameter = cell_diameter(domain)?;
    let margin = SEED_MARGIN * STEP * diameter;
    let mut pieces: Vec<Piece> = Vec::new();
    let mut given_up = 0;
    let mut seeds = vec![Seed {
        point: centre.clone(),
        across: None,
        step: STEP,
        nudges: 0,
        hint: false,
    }];
    // The given points first (the stack's top), never nudged.
    seeds.extend(start.iter().rev().map(|p| Seed {
        point: p.clone(),
        across: None,
        step: STEP,
        nudges: MAX_NUDGES,
        hint: true,
    }));
    while let Some(current) = seeds.pop() {
        let seed = current.point.clone();
        if pieces.iter().any(|p| p.region.violation(&seed) < -margin) {
            continue;
        }
        if pieces.len() >= MAX_PIECES {
            return Err(ExplicitError::Numerical(format!(
                "more than {MAX_PIECES} pieces of a parametric solution"
            )));
        }
        let Some((region, law, offset)) = piece_at(&seed)? else {
            continue;
        };
        // A region thinner than THIN_TOL (or one whose LPs fail for being
        // nearly empty) belongs to a seed on a boundary between pieces:
        // nudge the seed toward the domain's centre, a few times. A piece
        // missed that way fails the volume check below.
        let (inside, r) = region
            .chebyshev_ball()
            .unwrap_or_else(|_| (seed.clone(), 0.0));
        // A seed close to a facet can return the law of the region it was
        // stepped from, which holds it to round-off: the same region again,
        // not a new one. (Not holding it, it is handled below.)
        let held = region.violation(&seed);
        let region = match pieces
            .iter()
            .find(|p| p.region.violation(&inside) < -margin)
        {
            None => region,
            Some(_) if held.abs() <= margin => continue,
            // Holding the seed well beyond every piece, yet reaching into
            // one: where the problem is degenerate, a second support with a
            // region of its own, or a region that reaches over the crossed
            // facet by round-off. Its part beyond that facet is new; the
            // rest is found from further seeds, and an overlap left fails
            // the volume check (and a wrong law the check against the
            // online solver).
            Some(_) if held < -margin => match &current.across {
                Some((mid, normal)) => beyond(&region, mid, normal)?,
                None => continue,
            },
            Some(_) => region,
        };
        let minimal = region
            .minimal()
            .and_then(|m| hull::vertices(&m).map(|v| (m, v)));
        let found = match minimal {
            Ok(found) if r >= THIN_TOL * radius => Some(found),
            _ => None,
        };
        let contains = |region: &Polytope| region.violation(&seed) <= margin;
        let (region, vrep) = match found {
            Some((region, vrep)) if contains(&region) => (region, vrep),
            found => {
                // A thin region (the seed on a boundary between pieces), or
                // the old law found at a seed just past a facet (its solver
                // could not tell the two laws apart so close to their
                // boundary): step further across the facet, up to MAX_STEP;
                // the first seed is nudged toward the centre instead.
                match current.across {
                    // Only inside the domain: near its boundary a longer
                    // step leaves it, and there the problem has no point
                    // at all (seen: "infeasible" 3e-4 outside a cell of a
                    // two-cart system).
                    Some((mid, normal))
                        if current.step * 10.0 <= MAX_STEP
                            && domain.violation(
                                &(&mid + &normal * (current.step * 10.0 * diameter)),
                            ) < 0.0 =>
                    {
                        let step = current.step * 10.0;
                        seeds.push(Seed {
                            point: &mid + &normal * (step * diameter),
                            across: Some((mid, normal)),
                            step,
                            nudges: current.nudges,
                            hint: current.hint,
                        });
                    }
                    None if current.nudges < MAX_NUDGES => {
                        // Toward a vertex of the domain, a different one
                        // each time: off whatever boundary the centre is on.
                        let v = &domain_vertices[current.nudges % domain_vertices.len()];
                        seeds.push(Seed {
                            point: &centre + (v - &centre) * NUDGE,
                            nudges: current.nudges + 1,
                            ..current
                        })
                    }
                    _ => match found {
                        // A given point only says where to look.
                        Some(_) if current.hint => given_up += 1,
                        // A piece that does not hold its own seed is wrong.
                        Some((region, _)) => {
                            return Err(ExplicitError::Numerical(format!(
                                "a piece does not contain the seed it was computed at \
                                 (violation {:.2e}, domain diameter {diameter:.2e})",
                                region.violation(&seed)
                            )))
                        }
                        // A missed piece fails the volume check below.
                        None => given_up += 1,
                    },
                }
                continue;
            }
        };
        // The region beyond a facet must reach back to it: one that does
        // not (by more than the step's margin) was reached by stepping over
        // a thinner region between, which a shorter step finds.
        if let Some((mid, normal)) = &current.across {
            let step = current.step / MIN_STEP_RATIO;
            if region.violation(mid) > margin && step >= MIN_STEP {
                seeds.push(Seed {
                    point: mid + normal * (step * diameter),
                    across: Some((mid.clone(), normal.clone())),
                    step,
                    nudges: current.nudges,
                    hint: current.hint,
                });
            }
        }
        let on_row = vrep.on_rows(region.rows());
        let volume = hull::polytope_volume(&region, &vrep);
        for (i, on) in on_row.iter().enumerate().filter(|(_, on)| !on.is_empty()) {
            // The mean of a facet's vertices is in its relative interior.
            let mid = on
                .iter()
                .fold(DVector::zeros(domain.dim()), |s, &v| s + &vrep.vertices[v])
                / on.len() as f64;
            let normal = region.f().row(i).transpose();
            let next = &mid + &normal * (STEP * diameter);
            if domain.violation(&next) < 0.0 {
                seeds.push(Seed {
                    point: next,
                    across: Some((mid, normal)),
                    step: STEP,
                    nudges: 0,
                    hint: false,
                });
            }
        }
        pieces.push(Piece {
            region,
            vertices: vrep.vertices,
            law,
            offset,
            volume,
        });
    }
    let total: f64 = pieces.iter().map(|p| p.volume).sum();
    let tol = VOLUME_TOL * domain_volume.max(f64::MIN_POSITIVE);
    let one_law = pieces.len() > 1 && pieces.iter().all(|p| same_law(p, &pieces[0]));
    // Pieces of one law that overlap (seen: two dual vertices of (17), on
    // nearly parallel facets of Ωv, that agree to 1e-8 across a face, each
    // one's piece spanning it, 1.7 times its volume in all) still cover
    // the domain when their union's volume is the domain's: no hole of
    // another law is left, and the law is theirs everywhere.
    let union = if total > domain_volume + tol && one_law && pieces.len() <= UNION_MAX_PIECES {
        union_volume(&pieces, tol, margin)?
    } else {
        total
    };
    if (union - domain_volume).abs() > tol {
        return Err(ExplicitError::Numerical(format!(
            "{} pieces cover {total:.12e} of a domain of volume {domain_volume:.12e} \
             (their union {union:.12e}; {given_up} seeds on boundaries given up)",
            pieces.len()
        )));
    }
    // Pieces of one law that cover the domain (the volumes just checked)
    // are one piece: where the input saturates on a face of Ωv, `w` is
    // constant and its pieces differ only in which dual vertex of (17)
    // gives λ*. Only after the check: pieces that overlap and leave a hole
    // of another law stay an error.
    if one_law {
        let first = pieces.swap_remove(0);
        return Ok(vec![Piece {
            region: domain.clone(),
            vertices: domain_vertices.to_vec(),
            volume: domain_volume,
            ..first
        }]);
    }
    Ok(pieces)
}

/// The volume of the union of the pieces' regions, by inclusion–exclusion
/// over their intersections ([`overlaps`]).
fn union_volume(pieces: &[Piece], tol: f64, margin: f64) -> Result<f64, ExplicitError> {
    let mut sum = 0.0;
    for (i, piece) in pieces.iter().enumerate() {
        let first = (&piece.region, &piece.vertices[..]);
        sum += piece.volume + overlaps(pieces, i + 1, first, 1.0, (tol, margin))?;
    }
    Ok(sum)
}

/// The inclusion–exclusion terms of `common` (an intersection of pieces,
/// with its vertices, whose term has the sign `sign`) met with each piece
/// from `from` on, and of those met with further pieces, depth first. An
/// intersection of volume below `tol` (empty, or thinner than round-off)
/// is not extended: every intersection with more pieces lies within it.
/// Sets that are [`apart`] meet in no volume, and no LP is asked —
/// neighbours meet so, and their thin intersections are where LPs fail.
fn overlaps(
    pieces: &[Piece],
    from: usize,
    (common, vertices): (&Polytope, &[DVector<f64>]),
    sign: f64,
    (tol, margin): (f64, f64),
) -> Result<f64, ExplicitError> {
    let mut sum = 0.0;
    for (j, piece) in pieces.iter().enumerate().skip(from) {
        if apart((common, vertices), (&piece.region, &piece.vertices), margin) {
            continue;
        }
        let both = common.intersect(&piece.region)?;
        let found = both
            .minimal()
            .and_then(|m| hull::vertices(&m).map(|v| (m, v)));
        let (both, vrep) = match found {
            Ok(found) => found,
            // Empty, or thinner than round-off: of no volume.
            Err(PolytopeError::Empty | PolytopeError::NotFullDimensional(_)) => continue,
            Err(e) => return Err(e.into()),
        };
        let volume = hull::polytope_volume(&both, &vrep);
        if volume > tol {
            sum -= sign * volume;
            sum += overlaps(pieces, j + 1, (&both, &vrep.vertices), -sign, (tol, margin))?;
        }
    }
    Ok(sum)
}

/// Whether one of the two sets has a facet with all of the other's
/// vertices on its far side, to `margin` (a distance): they then meet in
/// a face at most, or in a sliver thinner than `margin`.
fn apart(
    (a, va): (&Polytope, &[DVector<f64>]),
    (b, vb): (&Polytope, &[DVector<f64>]),
    margin: f64,
) -> bool {
    let beyond = |p: &Polytope, vertices: &[DVector<f64>]| {
        (0..p.rows()).any(|i| {
            let f = p.f().row(i);
            let room = margin * f.norm();
            vertices
                .iter()
                .all(|v| f.dot(&v.transpose()) >= p.g()[i] - room)
        })
    };
    beyond(a, vb) || beyond(b, va)
}

/// `region` cut to the side of the facet through `mid` with outward
/// normal `normal` (of the region stepped from) that the step went to.
fn beyond(
    region: &Polytope,
    mid: &DVector<f64>,
    normal: &DVector<f64>,
) -> Result<Polytope, ExplicitError> {
    let cut = Polytope::new(
        DMatrix::from_fn(1, normal.len(), |_, j| -normal[j]),
        DVector::from_element(1, -normal.dot(mid)),
    )?;
    Ok(region.intersect(&cut)?)
}

/// Whether `a` and `b` have the same law ([`SAME_LAW_TOL`], relative to
/// the larger of their sizes: the laws are in the user's units of `z`).
fn same_law(a: &Piece, b: &Piece) -> bool {
    let size = [&a.law, &b.law]
        .iter()
        .map(|l| l.amax())
        .chain([a.offset.amax(), b.offset.amax()])
        .fold(f64::MIN_POSITIVE, f64::max);
    a.law.shape() == b.law.shape()
        && (&a.law - &b.law).amax() <= SAME_LAW_TOL * size
        && (&a.offset - &b.offset).amax() <= SAME_LAW_TOL * size
}

/// The largest extent of the cell along a coordinate (two LPs each).
fn cell_diameter(cell: &Polytope) -> Result<f64, ExplicitError> {
    let mut d: f64 = 0.0;
    for j in 0..cell.dim() {
        let e = DVector::from_fn(cell.dim(), |i, _| if i == j { 1.0 } else { 0.0 });
        let hi = cell.support_point(&e)?.map(|x| x[j]);
        let lo = cell.support_point(&-e)?.map(|x| x[j]);
        if let (Some(hi), Some(lo)) = (hi, lo) {
            d = d.max(hi - lo);
        }
    }
    Ok(d)
}

/// `G_B' = Q₁R₁` (thin QR, `Q₁` orthonormal n × k, `R₁` k × k upper
/// triangular) of rows that must be independent: a diagonal of `R₁` below
/// INDEPENDENT_TOL of its row's norm is an error.
fn row_space(gb: &DMatrix<f64>) -> Result<(DMatrix<f64>, DMatrix<f64>), ExplicitError> {
    let (k, n) = gb.shape();
    let dependent = || ExplicitError::Numerical("the selection's support is dependent".into());
    if k > n {
        return Err(dependent());
    }
    let qr = gb.transpose().qr();
    let (q1, r1) = (qr.q(), qr.r());
    for r in 0..k {
        // |R_rr|: row r's distance from the span of the rows before it.
        let pivot = r1[(r, r)].abs();
        if pivot.is_nan() || pivot <= INDEPENDENT_TOL * gb.row(r).norm() {
            return Err(dependent());
        }
    }
    Ok((q1, r1))
}

/// For each column `r` of `rhs`, `z = argmin ½ z'Wz s.t. G_B z = r` and
/// its multipliers `μ` (`W z + G_B'μ = 0`), by the null-space method on
/// `G_B' = Q₁R₁`: `Q₁'z = R₁'⁻¹r`, the rest of `z` from the reduced
/// weight, `μ = −R₁⁻¹Q₁'W z`. Its error grows with the condition of `G_B`;
/// the normal equations `(G_B W⁻¹ G_B')⁻¹` it replaces grew with its
/// square, and left `w` 8e-10 past an input bound whose row was in the
/// support (a random 3-state, 2-input system), which the pieces' rows
/// then carried as overlaps of 4e-9.
fn least_norm_on_rows(
    weight: &DMatrix<f64>,
    gb: &DMatrix<f64>,
    rhs: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ExplicitError> {
    let (k, n) = gb.shape();
    let cols = rhs.ncols();
    if k == 0 {
        return Ok((DMatrix::zeros(n, cols), DMatrix::zeros(0, cols)));
    }
    let (q1, r1) = row_space(gb)?;
    let dependent = || ExplicitError::Numerical("the selection's support is dependent".into());
    let a = r1
        .transpose()
        .solve_lower_triangular(rhs)
        .ok_or_else(dependent)?;
    let mut z = &q1 * a;
    let null = null_space(gb, &(0..k).collect::<Vec<_>>(), n);
    if null.ncols() > 0 {
        // min over b of (z_p + N b)'W(z_p + N b): N'WN b = −N'W z_p.
        let reduced = null.transpose() * weight * &null;
        let pull = -(null.transpose() * (weight * &z));
        let b = reduced.cholesky().ok_or_else(|| {
            ExplicitError::Numerical("the selection's weight is not positive definite".into())
        })?;
        z += &null * b.solve(&pull);
    }
    let mu = -r1
        .solve_upper_triangular(&(q1.transpose() * (weight * &z)))
        .ok_or_else(dependent)?;
    Ok((z, mu))
}

/// The rows of `candidates`, in order, that are independent of `base` and
/// of each other (Gram–Schmidt with reorthogonalization).
fn independent_rows(
    g: &DMatrix<f64>,
    candidates: impl Iterator<Item = usize>,
    base: &[usize],
) -> Vec<usize> {
    let mut basis: Vec<DVector<f64>> = Vec::new();
    let add = |i: usize, basis: &mut Vec<DVector<f64>>| {
        let row = g.row(i).transpose();
        let mut r = row.clone();
        for _ in 0..2 {
            for b in basis.iter() {
                r -= b * b.dot(&r);
            }
        }
        let norm = r.norm();
        if norm > INDEPENDENT_TOL * row.norm() {
            basis.push(r / norm);
            true
        } else {
            false
        }
    };
    for &i in base {
        add(i, &mut basis);
    }
    candidates.filter(|&i| add(i, &mut basis)).collect()
}

/// An orthonormal basis of the directions orthogonal to the (independent)
/// rows `rows` of `g`.
fn null_space(g: &DMatrix<f64>, rows: &[usize], n: usize) -> DMatrix<f64> {
    let mut basis: Vec<DVector<f64>> = rows.iter().map(|&i| g.row(i).transpose()).collect();
    // Orthonormalize the rows, then complete with the coordinate vectors.
    let mut ortho: Vec<DVector<f64>> = Vec::new();
    let mut out: Vec<DVector<f64>> = Vec::new();
    let candidates = basis.drain(..).map(|v| (v, false)).chain((0..n).map(|j| {
        (
            DVector::from_fn(n, |i, _| if i == j { 1.0 } else { 0.0 }),
            true,
        )
    }));
    for (v, complement) in candidates {
        let mut r = v.clone();
        for _ in 0..2 {
            for b in &ortho {
                r -= b * b.dot(&r);
            }
        }
        let norm = r.norm();
        if norm > INDEPENDENT_TOL * v.norm() {
            let u = r / norm;
            if complement {
                out.push(u.clone());
            }
            ortho.push(u);
        }
    }
    if out.is_empty() {
        return DMatrix::zeros(n, 0);
    }
    DMatrix::from_columns(&out)
}

/// A well-conditioned basis of the span of `rows`: pivoted Gram–Schmidt,
/// at each step the row with the largest component left. Taken in their
/// given order, nearly dependent rows can be chosen over a clean one (seen:
/// a facet row of `Ωv` nearly parallel to the line two rows of `Ωo` cut
/// out, which amplified round-off in `c` by 1e6 in `ρ`).
fn spanning_rows(g: &DMatrix<f64>, rows: &[usize]) -> Vec<usize> {
    let mut left: Vec<(usize, DVector<f64>, f64)> = rows
        .iter()
        .map(|&i| {
            let r = g.row(i).transpose();
            let norm = r.norm();
            (i, r, norm)
        })
        .collect();
    let mut chosen = Vec::new();
    loop {
        let Some(best) = (0..left.len())
            .filter(|&k| left[k].1.norm() > INDEPENDENT_TOL * left[k].2)
            .max_by(|&a, &b| {
                (left[a].1.norm() / left[a].2).total_cmp(&(left[b].1.norm() / left[b].2))
            })
        else {
            return chosen;
        };
        let (i, r, _) = left.swap_remove(best);
        let u = &r / r.norm();
        for (_, v, _) in left.iter_mut() {
            for _ in 0..2 {
                let d = u.dot(v);
                *v -= &u * d;
            }
        }
        chosen.push(i);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defining conditions on random problems: `G_B z = r` and
    /// `W z + G_B'μ = 0` for every column, with `W ≻ 0` and `k ≤ n`
    /// independent rows (a fixed pseudo-random sequence).
    #[test]
    fn least_norm_satisfies_its_kkt_conditions() {
        let mut uniform = crate::test_uniform(0x853c_49e6_748f_ea9b);
        let mut next = || uniform() * 2.0 - 1.0;
        for trial in 0..200 {
            let n = 1 + trial % 5;
            let k = trial % (n + 1);
            let root = DMatrix::from_fn(n, n, |_, _| next());
            let weight = &root * root.transpose() + DMatrix::identity(n, n) * 0.1;
            let gb = DMatrix::from_fn(k, n, |_, _| next());
            let rhs = DMatrix::from_fn(k, 3, |_, _| 10.0 * next());
            let (z, mu) = least_norm_on_rows(&weight, &gb, &rhs).unwrap();
            let scale = 1.0 + z.amax() + mu.amax();
            assert!((&gb * &z - &rhs).amax() <= 1e-10 * scale, "trial {trial}");
            let stationary = &weight * &z + gb.transpose() * &mu;
            assert!(stationary.amax() <= 1e-10 * scale, "trial {trial}");
        }
    }

    /// `[−1, 1]²`, its vertices and its volume.
    fn square() -> (Polytope, Vec<DVector<f64>>, f64) {
        let f = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0]);
        let vertices = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
            .iter()
            .map(|&(a, b)| DVector::from_vec(vec![a, b]))
            .collect();
        (
            Polytope::new(f, DVector::from_element(4, 1.0)).unwrap(),
            vertices,
            4.0,
        )
    }

    /// What [`explore`] asks of its closure at a seed.
    type Found = Result<Option<(Polytope, DMatrix<f64>, DVector<f64>)>, ExplicitError>;

    /// The square's halves `x ≤ 0` (seeds left of the axis) and `x ≥ 0`,
    /// with constant laws `left` and `right`.
    fn halves(seed: &DVector<f64>, left: f64, right: f64) -> Found {
        let side = if seed[0] < 0.0 { 1.0 } else { -1.0 };
        let (domain, _, _) = square();
        let half = Polytope::new(
            DMatrix::from_row_slice(1, 2, &[side, 0.0]),
            DVector::zeros(1),
        )?;
        let value = if seed[0] < 0.0 { left } else { right };
        Ok(Some((
            domain.intersect(&half)?,
            DMatrix::zeros(1, 2),
            DVector::from_element(1, value),
        )))
    }

    /// Pieces of one law are one piece, the whole domain; pieces of two
    /// laws stay apart; pieces of one law that leave part of the domain
    /// uncovered are still a hole, never merged over.
    #[test]
    fn pieces_of_one_law_are_one_piece() {
        let (domain, vertices, volume) = square();
        let one = explore(&domain, &vertices, volume, &[], |s| halves(s, 0.5, 0.5)).unwrap();
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].volume, volume);
        assert!(vertices.iter().all(|v| one[0].region.violation(v) <= 1e-12));
        assert_eq!(one[0].offset[0], 0.5);
        let two = explore(&domain, &vertices, volume, &[], |s| halves(s, 0.25, 0.5)).unwrap();
        assert_eq!(two.len(), 2);
        let total: f64 = two.iter().map(|p| p.volume).sum();
        assert!((total - volume).abs() <= 1e-12);
        // The right half's two quadrants, of one law; seeds to the left
        // find no piece: half the square is a hole, not one piece.
        let hole = explore(&domain, &vertices, volume, &[], |s| {
            if s[0] < 0.0 {
                return Ok(None);
            }
            let side = if s[1] < 0.0 { 1.0 } else { -1.0 };
            let rows = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 0.0, side]);
            let quadrant = domain.intersect(&Polytope::new(rows, DVector::zeros(2))?)?;
            Ok(Some((
                quadrant,
                DMatrix::zeros(1, 2),
                DVector::from_element(1, 0.5),
            )))
        });
        assert!(hole.is_err());
    }

    /// The square cut by the rows `rows · θ ≤ rhs` (2 entries each).
    fn square_cut(rows: &[f64], rhs: &[f64]) -> Result<Polytope, ExplicitError> {
        let (domain, _, _) = square();
        let cut = Polytope::new(
            DMatrix::from_row_slice(rhs.len(), 2, rows),
            DVector::from_column_slice(rhs),
        )?;
        Ok(domain.intersect(&cut)?)
    }

    /// Pieces of one law that overlap: `x ≥ −0.2` and `x ≤ 0.2` (each
    /// one's centre outside the other, so neither is cut back), 4.8 in
    /// all on a square of 4. Their union, by inclusion–exclusion, is the
    /// square: one piece. With `y ≥ −0.5` on the second and no piece at
    /// all in `x < −0.2, y < −0.5`, 4.2 in all, the union is 3.6: a hole,
    /// an error that says so.
    #[test]
    fn overlapping_pieces_of_one_law_cover_by_their_union() {
        let (domain, vertices, volume) = square();
        let law = |region| {
            Ok(Some((
                region,
                DMatrix::zeros(1, 2),
                DVector::from_element(1, 0.5),
            )))
        };
        let one = explore(&domain, &vertices, volume, &[], |s| {
            if s[0] >= 0.0 {
                law(square_cut(&[-1.0, 0.0], &[0.2])?)
            } else {
                law(square_cut(&[1.0, 0.0], &[0.2])?)
            }
        })
        .unwrap();
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].volume, volume);
        let hole = explore(&domain, &vertices, volume, &[], |s| {
            if s[0] < -0.2 && s[1] < -0.5 {
                Ok(None)
            } else if s[0] >= 0.0 {
                law(square_cut(&[-1.0, 0.0], &[0.2])?)
            } else {
                law(square_cut(&[1.0, 0.0, 0.0, -1.0], &[0.2, 0.5])?)
            }
        });
        let message = hole.unwrap_err().to_string();
        assert!(
            message.contains("cover 4.2") && message.contains("union 3.6"),
            "{message}"
        );
    }

    /// Closed forms: `min ½‖z‖² s.t. z₀ = 2` is `z = (2, 0, 0)`, `μ = −2`;
    /// and on nearly parallel rows `z₀ = 5`, `z₀ + δz₁ = 5 + 3δ`
    /// (`δ = 1e-6`), `z = (5, 3)` — whose `z₀` the normal equations
    /// `(G_B W⁻¹G_B')⁻¹`, of condition 1/δ², missed by 2.4e-4 (numpy).
    #[test]
    fn least_norm_closed_forms() {
        let (z, mu) = least_norm_on_rows(
            &DMatrix::identity(3, 3),
            &DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]),
            &DMatrix::from_row_slice(1, 1, &[2.0]),
        )
        .unwrap();
        assert!((z.column(0) - DVector::from_vec(vec![2.0, 0.0, 0.0])).amax() <= 1e-15);
        assert!((mu[(0, 0)] + 2.0).abs() <= 1e-15);
        let d = 1e-6;
        let weight = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let gb = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 1.0, d]);
        let rhs = DMatrix::from_row_slice(2, 1, &[5.0, 5.0 + 3.0 * d]);
        let (z, _) = least_norm_on_rows(&weight, &gb, &rhs).unwrap();
        assert!((z[(0, 0)] - 5.0).abs() <= 1e-14, "{z}");
        assert!((z[(1, 0)] - 3.0).abs() <= 1e-8, "{z}");
        // Dependent rows are refused, not solved.
        let twice = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        assert!(least_norm_on_rows(&weight, &twice, &rhs).is_err());
    }
}
