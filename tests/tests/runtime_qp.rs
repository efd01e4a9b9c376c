//! The runtime's dense QP solver (dual active set) against clarabel, an
//! interior-point method written by others, on random strictly convex QPs:
//! with interiors, with duplicated and opposite rows (thin sets, a row
//! pair that pins a direction), with more active rows than variables at
//! the optimum, and infeasible ones.

use ibt::online::reference::{solve_qp, RefStatus};
use ibt_runtime::clipped::ClippedScalar;
use ibt_runtime::problem::{self, GovernorWeights, QpBuffers};
use ibt_runtime::qp::{inverse_factor, FixedRows, QpError, QpWorkspace};
use ibt_tests::Rng;
use nalgebra::{DMatrix, DVector};

/// Solutions agree to this, relative to `1 + ‖z‖∞` (clarabel polished).
const AGREE: f64 = 1e-7;
/// An infeasibility this small is round-off (the control step relaxes it).
const ROUND_OFF: f64 = 1e-12;

#[test]
fn dense_qp_is_clarabel_on_random_problems() {
    let mut rng = Rng::new(41);
    let (mut optimal, mut infeasible, mut degenerate, mut retried, mut unjudged) = (0, 0, 0, 0, 0);
    for trial in 0..5000 {
        let v = 1 + trial % 5;
        let rows = 2 + rng.below(25);
        let l = rng.matrix(v, v);
        let hess = &l * l.transpose() + DMatrix::identity(v, v) * 0.1;
        let q = rng.vector(v) * 3.0;
        let mut g = rng.matrix(rows, v);
        let mut h = DVector::from_fn(rows, |_, _| rng.range(-0.5, 1.5));
        let kind = trial % 4;
        if kind == 1 {
            // A thin slab: a row and its opposite, 1e-12 apart, plus a copy.
            let r = g.row(0).into_owned();
            g.row_mut(1).copy_from(&(-&r));
            h[1] = -h[0] + 1e-12;
            if rows > 2 {
                g.row_mut(2).copy_from(&r);
                h[2] = h[0];
            }
            degenerate += 1;
        } else if kind == 2 {
            // Many rows through one point: z0 is on all of them.
            let z0 = rng.vector(v);
            for i in 0..rows {
                h[i] = g.row(i).dot(&z0.transpose());
            }
            degenerate += 1;
        }
        let flat = |m: &DMatrix<f64>| -> Vec<f64> {
            (0..m.nrows())
                .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
                .collect()
        };
        let mut ws = QpWorkspace::new(v, rows);
        // As the control step uses it: an infeasibility of round-off size
        // (a degenerate vertex, rows through one point) is relaxed away.
        let mut relaxed = h.clone();
        let ours = loop {
            match ws.solve(&flat(&hess), q.as_slice(), &flat(&g), relaxed.as_slice()) {
                Err(QpError::Infeasible { excess, .. }) if excess <= ROUND_OFF => {
                    relaxed.add_scalar_mut(excess + 3e-13);
                    retried += 1;
                }
                other => break other.map(DVector::from_column_slice),
            }
        };
        let reference = solve_qp(
            Some(&hess),
            &q,
            &g,
            &h,
            &DMatrix::zeros(0, v),
            &DVector::zeros(0),
        );
        match (ours, reference.status) {
            (Ok(z), RefStatus::Optimal) => {
                let gap = (&z - &reference.x).amax() / (1.0 + reference.x.amax());
                assert!(
                    gap <= AGREE,
                    "trial {trial} (kind {kind}): ours {z} vs clarabel {} (gap {gap:.1e})",
                    reference.x
                );
                // Ours is feasible to round-off and no worse than clarabel.
                let excess = (&g * &z - &h).max();
                assert!(
                    excess <= 1e-10 * (1.0 + h.amax()),
                    "trial {trial}: excess {excess:.1e}"
                );
                optimal += 1;
            }
            (Err(QpError::Infeasible { .. }), RefStatus::Infeasible) => infeasible += 1,
            // clarabel itself cannot finish some 1e-12 slabs: no verdict
            // to compare with (counted, and kept rare).
            (_, RefStatus::Failed) => unjudged += 1,
            (ours, status) => {
                panic!("trial {trial} (kind {kind}): ours {ours:?}, clarabel {status:?}")
            }
        }
    }
    println!("{optimal} optimal, {infeasible} infeasible, {degenerate} degenerate, {retried} round-off infeasibilities relaxed, {unjudged} clarabel could not solve");
    assert!(unjudged * 100 <= optimal, "clarabel failed on {unjudged}");
    assert!(
        optimal > 1500 && infeasible > 200,
        "{optimal} optimal, {infeasible} infeasible"
    );
}

/// The least uniform relaxation `s*` that makes `G z ≤ h` feasible, by the
/// generator's exact simplex (min s over (z, s), s ≥ −1), as the online
/// restoration computes it.
fn least_relaxation_lp(g: &DMatrix<f64>, h: &DVector<f64>) -> f64 {
    let (r, v) = g.shape();
    let mut gs = DMatrix::zeros(r + 1, v + 1);
    gs.view_mut((0, 0), (r, v)).copy_from(g);
    for i in 0..=r {
        gs[(i, v)] = -1.0;
    }
    let mut hs = DVector::zeros(r + 1);
    hs.rows_mut(0, r).copy_from(h);
    hs[r] = 1.0;
    let mut c = DVector::zeros(v + 1);
    c[v] = 1.0;
    let s = ibt::lp::Lp::inequalities(c, gs, hs)
        .solve()
        .expect("LP solves");
    assert_eq!(s.status, ibt::lp::LpStatus::Optimal);
    s.x[v]
}

/// What the control step builds on when it relaxes an empty governor set:
/// the `least` an infeasible solve reports is a lower bound on `s*` (its
/// certificate is a Farkas one), and following those bounds — relax to
/// the bound, solve again — reaches `s*` (cutting planes on the LP's
/// dual). Checked against the exact simplex's `s*` on random empty sets.
#[test]
fn infeasibility_certificates_bound_the_least_relaxation() {
    let mut rng = Rng::new(43);
    let (mut checked, mut solves, mut worst_below) = (0, 0, 0.0f64);
    for trial in 0..3000 {
        let v = 1 + trial % 5;
        let rows = 2 + rng.below(25);
        let l = rng.matrix(v, v);
        let hess = &l * l.transpose() + DMatrix::identity(v, v) * 0.1;
        let q = rng.vector(v);
        let g = rng.matrix(rows, v);
        let h = DVector::from_fn(rows, |_, _| rng.range(-1.5, 0.5));
        let flat: Vec<f64> = (0..rows)
            .flat_map(|i| (0..v).map(move |j| (i, j)))
            .map(|(i, j)| g[(i, j)])
            .collect();
        let hess_flat: Vec<f64> = hess.transpose().as_slice().to_vec();
        let mut ws = QpWorkspace::new(v, rows);
        let Err(QpError::Infeasible { least, .. }) =
            ws.solve(&hess_flat, q.as_slice(), &flat, h.as_slice())
        else {
            continue;
        };
        let s_star = least_relaxation_lp(&g, &h);
        let scale = 1e-12 * (1.0 + h.amax() + s_star.abs());
        assert!(
            least <= s_star + scale,
            "trial {trial}: the bound {least:e} exceeds s* = {s_star:e}"
        );
        // Follow the bounds: relax to each, solve again.
        let mut bound = least;
        let mut reached = false;
        for _ in 0..20 {
            solves += 1;
            let relaxed = h.add_scalar(bound + scale);
            match ws.solve(&hess_flat, q.as_slice(), &flat, relaxed.as_slice()) {
                Ok(_) => {
                    reached = true;
                    break;
                }
                Err(QpError::Infeasible { least, .. }) => {
                    assert!(least > -scale, "trial {trial}: no progress ({least:e})");
                    bound += scale + least;
                    assert!(bound <= s_star + 2.0 * scale, "trial {trial}: past s*");
                }
                Err(e) => panic!("trial {trial}: {e}"),
            }
        }
        assert!(
            reached,
            "trial {trial}: 20 bounds did not reach s* = {s_star:e}"
        );
        worst_below = worst_below.max(s_star - bound);
        checked += 1;
    }
    println!("{checked} empty sets, {solves} solves to reach s*, worst bound below s* when feasible {worst_below:.1e}");
    assert!(checked > 1000, "only {checked} empty sets");
    assert!(worst_below <= 1e-9, "feasible {worst_below:e} below s*");
}

/// The solve from a given Cholesky factor (the extended governor's stages
/// factor their Hessians once) is the solve from the Hessian: the same
/// answer bit for bit, or the same refusal, on random problems with two
/// to five variables (with one, `solve` takes the clipped scalar, exact
/// too: the two agree to round-off). Where it succeeds, the largest row
/// excess it reports is the one computed here from its answer.
#[test]
fn a_factored_solve_is_the_solve() {
    let mut rng = Rng::new(43);
    let (mut optimal, mut refused) = (0, 0);
    for trial in 0..3000 {
        let v = 1 + trial % 5;
        let rows = 1 + rng.below(30);
        let l = rng.matrix(v, v);
        let hess = &l * l.transpose() + DMatrix::identity(v, v) * 0.1;
        let flat = |m: &DMatrix<f64>| -> Vec<f64> {
            (0..m.nrows())
                .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
                .collect()
        };
        let (hess, g) = (flat(&hess), rng.matrix(rows, v));
        let (q, h) = (
            rng.vector(v) * 3.0,
            DVector::from_fn(rows, |_, _| rng.range(-0.5, 1.5)),
        );
        let mut factor = vec![0.0; v * v];
        inverse_factor(&hess, v, &mut factor).expect("positive definite");
        let (mut plain, mut factored) = (QpWorkspace::new(v, rows), QpWorkspace::new(v, rows));
        let a = plain
            .solve(&hess, q.as_slice(), &flat(&g), h.as_slice())
            .map(<[f64]>::to_vec);
        // The fixed rows hold more rows than the problem uses (as the
        // extended governor's hold the slabs of later stages): those after
        // the first `h.len()` must not count.
        let mut fixed = flat(&g);
        fixed.extend(flat(&rng.matrix(1 + trial % 6, v)));
        let fixed = FixedRows::new(fixed, v);
        let b = factored
            .solve_factored(&factor, q.as_slice(), &fixed, h.as_slice())
            .map(<[f64]>::to_vec);
        match (&a, &b) {
            (Ok(a), Ok(b)) => {
                if v > 1 {
                    assert_eq!(a, b, "trial {trial}");
                } else {
                    assert!(
                        (a[0] - b[0]).abs() <= 1e-12 * (1.0 + a[0].abs()),
                        "trial {trial}"
                    );
                }
                let z = DVector::from_column_slice(b);
                let excess = &g * &z - &h;
                let scale = 1.0 + (g.abs() * z.abs()).max() + h.amax();
                let reported = factored
                    .largest_excess()
                    .expect("computed by the final check");
                assert!(
                    (reported - excess.max()).abs() <= 1e-14 * scale,
                    "trial {trial}: reported {reported:e}, computed {:e}",
                    excess.max()
                );
                optimal += 1;
            }
            (Err(QpError::Infeasible { .. }), Err(QpError::Infeasible { .. })) => {
                assert!(factored.largest_excess().is_none(), "trial {trial}");
                refused += 1;
            }
            _ => panic!("trial {trial}: solve {a:?}, factored {b:?}"),
        }
    }
    assert!(
        optimal > 1000 && refused > 200,
        "{optimal} optimal, {refused} infeasible"
    );
}

/// How a clipped scalar's `answer` on the rows `g ũ ≤ h` (objective
/// `½hess·ũ² + lin·ũ`) stands against two independent computations: the
/// exact simplex's least relaxation `s*` decides whether the rows as
/// written leave an interval (room to spare either way, else the case is
/// not judged), and clarabel solves the rows relaxed by `room`, whose
/// solution the answer must be. Panics, naming `what`, on a disagreement.
fn judge_clip(
    answer: Option<f64>,
    hess: f64,
    lin: f64,
    g: &DMatrix<f64>,
    h: &DVector<f64>,
    room: f64,
    what: &str,
) -> Judged {
    let least = least_relaxation_lp(g, h);
    if least > 1e-12 {
        assert!(
            answer.is_none(),
            "{what}: answered an empty set (s* = {least:e})"
        );
        return Judged::Declined;
    }
    if least > -1e-12 {
        return Judged::Unjudged; // round-off either way
    }
    let u = answer.unwrap_or_else(|| panic!("{what}: declined a set with s* = {least:e}"));
    let reference = solve_qp(
        Some(&DMatrix::from_element(1, 1, hess)),
        &DVector::from_element(1, lin),
        g,
        &h.add_scalar(room),
        &DMatrix::zeros(0, 1),
        &DVector::zeros(0),
    );
    assert_eq!(reference.status, RefStatus::Optimal, "{what}");
    let gap = (u - reference.x[0]).abs() / (1.0 + reference.x[0].abs());
    assert!(
        gap <= AGREE,
        "{what}: {u} vs clarabel {} ({gap:.1e})",
        reference.x[0]
    );
    Judged::Answered(u)
}

/// [`judge_clip`]'s verdict.
enum Judged {
    /// The rows leave no interval, and the clip declined.
    Declined,
    /// Within round-off of leaving none: either answer is right.
    Unjudged,
    /// The clip's answer, clarabel's.
    Answered(f64),
}

/// The clipped scalar as the control step builds it
/// (`ClippedScalar::governor`: the rows of (7) with their right-hand sides
/// as affine functions of `(1 − α, x̃)`, coefficients `(Fv A)_i` formed
/// once) against the reduced QP as `problem` writes it at the step's data
/// (`h` from `A x̃`), on every shipped single-input system at random
/// virtual states, `α` and references (far outside `X` too): where the
/// exact simplex finds those rows feasible with room to spare the clip
/// answers clarabel's solution of the rows relaxed by the room, and where
/// it finds them infeasible the clip declines.
#[test]
fn the_governor_clip_is_the_reduced_qp() {
    const ROOM: f64 = ibt_runtime::control::EXACT_ROOM;
    let mut systems = 0;
    for (name, sys) in ibt_tests::shipped_systems() {
        if sys.b.ncols() != 1 {
            continue;
        }
        let (sys, design) = ibt_tests::shipped(&name);
        let data = design.controller_data(&sys);
        let dims = problem::governor_reduced_dims(&data);
        let mut g = vec![0.0; dims.rows];
        problem::governor_reduced_rows(&data, &mut g);
        let mut clipped = ClippedScalar::governor(&data, &g).expect("one input, finite rows");
        let weights = GovernorWeights::new(&data);
        let gm = DMatrix::from_column_slice(dims.rows, 1, &g);
        let mut rng = Rng::new(53);
        let (mut answered, mut declined) = (0, 0);
        for trial in 0..300 {
            let depth = rng.range(0.0, 1.0);
            let xt = ibt_tests::point_in_outer(&mut rng, &design, depth);
            let room = 1.0 - data.outer.gauge(xt.as_slice());
            // Inside the interval (7d) leaves, at its ends, and beyond it.
            let alpha = match trial % 4 {
                0 => 0.0,
                1 => room,
                2 => room + 0.05,
                _ => rng.range(0.0, room),
            }
            .clamp(0.0, 1.0);
            let far = rng.range(0.0, 3.0);
            let r = ibt_tests::point_in_outer(&mut rng, &design, far);
            let (mut hess, mut lin, mut h) = ([0.0], [0.0], vec![0.0; dims.rows]);
            let mut buffers = QpBuffers {
                hess: &mut hess,
                lin: &mut lin,
                g: &mut g,
                h: &mut [],
            };
            problem::governor_reduced_objective(
                &data,
                &weights,
                xt.as_slice(),
                r.as_slice(),
                &mut buffers,
            );
            problem::governor_reduced_rhs(&data, xt.as_slice(), alpha, &mut h);
            let answer = clipped.solve(hess[0], lin[0], 1.0 - alpha, xt.as_slice(), ROOM);
            let h = DVector::from_vec(h);
            match judge_clip(
                answer,
                hess[0],
                lin[0],
                &gm,
                &h,
                ROOM,
                &format!("{name}, trial {trial}"),
            ) {
                Judged::Declined => declined += 1,
                Judged::Unjudged => {}
                Judged::Answered(_) => answered += 1,
            }
        }
        println!("{name}: {answered} answered, {declined} declined");
        assert!(
            answered > 100 && declined > 20,
            "{name}: {answered} answered, {declined} declined"
        );
        systems += 1;
    }
    assert!(systems >= 4, "{systems} single-input systems");
}

/// The standard governor's clipped scalar (one input) against two
/// independent computations, on random one-variable problems whose rows'
/// right-hand sides are affine in the step's data, `h = c s − Q p` (as in
/// (7): `s = 1 − α`, `p = x̃`), with rows of both signs, rows without the
/// variable, and intervals from wide to empty: where the exact simplex
/// finds the rows as written feasible with room to spare, the clipped
/// scalar answers, and its answer is clarabel's on the rows relaxed by
/// the room; where the simplex finds them infeasible, it declines (the
/// control step then relaxes them by the general path).
#[test]
fn the_clipped_scalar_is_the_relaxed_solve() {
    const ROOM: f64 = 3e-13;
    let mut rng = Rng::new(47);
    let (mut answered, mut declined) = (0, 0);
    for trial in 0..4000 {
        let rows = 1 + rng.below(24);
        let k = rng.below(5);
        let mut g = rng.vector(rows);
        let mut c = DVector::from_fn(rows, |_, _| rng.range(0.2, 1.5));
        for i in 0..rows {
            if rng.below(6) == 0 {
                g[i] = 0.0;
            }
            if rng.below(5) == 0 {
                c[i] = 0.0;
            }
        }
        let q = rng.matrix(rows, k);
        let p = rng.vector(k) * 0.5;
        // Wider or narrower intervals: s shifted down empties some.
        let s = [1.2, 0.6, 0.1][trial % 3] + rng.range(-0.2, 0.2);
        let h = &c * s - &q * &p;
        let (hess, lin) = (rng.range(0.1, 3.0), 3.0 * rng.normal());
        let q_rows: Vec<f64> = q.transpose().as_slice().to_vec();
        let mut clipped =
            ClippedScalar::new(g.as_slice(), c.as_slice(), &q_rows, k).expect("finite rows");
        let answer = clipped.solve(hess, lin, s, p.as_slice(), ROOM);
        let gm = DMatrix::from_column_slice(rows, 1, g.as_slice());
        let u = match judge_clip(answer, hess, lin, &gm, &h, ROOM, &format!("trial {trial}")) {
            Judged::Declined => {
                declined += 1;
                continue;
            }
            Judged::Unjudged => continue,
            Judged::Answered(u) => u,
        };
        let relaxed = h.add_scalar(ROOM);
        // Feasible for the relaxed rows to the round-off of their terms
        // (each bound is a sum of k + 2 products, the row's terms over g).
        for i in 0..rows {
            let excess = g[i] * u - relaxed[i];
            let terms = (c[i] * s).abs() + (0..k).map(|j| (q[(i, j)] * p[j]).abs()).sum::<f64>();
            let bar = 8.0 * (k + 3) as f64 * f64::EPSILON * (terms + ROOM + (g[i] * u).abs());
            assert!(
                excess <= bar,
                "trial {trial}: row {i} by {excess:e} (bar {bar:e})"
            );
        }
        answered += 1;
    }
    // Rows it cannot take exactly go to the general path: not finite, or
    // so small that 1/g overflows (∞ coefficients would make NaN bounds,
    // skipped).
    for g in [[f64::NAN, 1.0], [1e-320, 1.0], [f64::INFINITY, 1.0]] {
        assert!(
            ClippedScalar::new(&g, &[1.0, 1.0], &[], 0).is_none(),
            "{g:?}"
        );
    }
    assert!(ClippedScalar::new(&[0.0, -1e-300, 1.0], &[1.0; 3], &[], 0).is_some());
    // Shapes that disagree, and step data it cannot take.
    assert!(ClippedScalar::new(&[1.0, -1.0], &[1.0], &[], 0).is_none());
    let mut pair = ClippedScalar::new(&[1.0, -1.0], &[1.0; 2], &[0.5, -0.5], 1).unwrap();
    assert_eq!(pair.solve(2.0, -1.0, 1.0, &[0.0], ROOM), Some(0.5));
    // At a bound, the bound relaxed by the room (outward, at both ends):
    // ũ ≤ 1 − 0.5·0.4 and −ũ ≤ 1 + 0.5·0.4.
    let upper = pair.solve(2.0, -10.0, 1.0, &[0.4], ROOM).unwrap();
    let lower = pair.solve(2.0, 10.0, 1.0, &[0.4], ROOM).unwrap();
    assert!((upper - (0.8 + ROOM)).abs() <= 4e-16, "{upper}");
    assert!((lower + (1.2 + ROOM)).abs() <= 4e-16, "{lower}");
    for (s, p) in [
        (f64::NAN, 0.0),
        (1.0, f64::NAN),
        (1.0, f64::INFINITY),
        (1.0, 1e305),
    ] {
        assert_eq!(pair.solve(2.0, -1.0, s, &[p], ROOM), None, "s {s}, p {p}");
    }
    assert_eq!(pair.solve(2.0, -1.0, 1.0, &[0.0, 0.0], ROOM), None);
    println!("{answered} answered, {declined} declined");
    assert!(
        answered > 1000 && declined > 500,
        "{answered} answered, {declined} declined"
    );
}

#[test]
fn dense_qp_refuses_what_it_cannot_solve() {
    let mut ws = QpWorkspace::new(2, 2);
    // Not positive definite.
    assert_eq!(
        ws.solve(&[1.0, 0.0, 0.0, -1.0], &[0.0, 0.0], &[1.0, 0.0], &[1.0]),
        Err(QpError::NotConvex)
    );
    // Larger than the workspace, or not finite.
    assert_eq!(
        ws.solve(&[1.0; 9], &[0.0; 3], &[0.0; 3], &[1.0]),
        Err(QpError::BadProblem)
    );
    assert_eq!(
        ws.solve(&[1.0, 0.0, 0.0, 1.0], &[f64::NAN, 0.0], &[1.0, 0.0], &[1.0]),
        Err(QpError::BadProblem)
    );
    // A factor of the wrong size, a non-finite q or h, rows of another
    // width, fewer rows than h, or a row not finite, are refused too; a
    // row mended is accepted again.
    let identity = [1.0, 0.0, 0.0, 1.0];
    let mut rows = FixedRows::new(vec![1.0, 0.0], 2);
    let refused = |ws: &mut QpWorkspace, f: &[f64], q: &[f64], rows: &FixedRows, h: &[f64]| {
        ws.solve_factored(f, q, rows, h).map(<[f64]>::to_vec)
    };
    assert_eq!(
        refused(&mut ws, &[1.0; 3], &[0.0, 0.0], &rows, &[1.0]),
        Err(QpError::BadProblem)
    );
    assert_eq!(
        refused(&mut ws, &identity, &[0.0, 0.0], &rows, &[f64::INFINITY]),
        Err(QpError::BadProblem)
    );
    let wide = FixedRows::new(vec![1.0, 0.0, 0.0], 3);
    assert_eq!(
        refused(&mut ws, &identity, &[0.0, 0.0], &wide, &[1.0]),
        Err(QpError::BadProblem)
    );
    assert_eq!(
        refused(&mut ws, &identity, &[0.0, 0.0], &rows, &[1.0, 1.0]),
        Err(QpError::BadProblem)
    );
    rows.set_row(0, &[f64::NAN, 0.0]);
    assert_eq!(
        refused(&mut ws, &identity, &[0.0, 0.0], &rows, &[1.0]),
        Err(QpError::BadProblem)
    );
    rows.set_row(0, &[1.0, 0.0]);
    assert_eq!(
        refused(&mut ws, &identity, &[-2.0, 0.0], &rows, &[1.0]),
        Ok(vec![1.0, 0.0])
    );
    // x ≤ −1 and −x ≤ −1 (x ≥ 1): infeasible, in one variable and in two.
    let mut one = QpWorkspace::new(1, 2);
    assert!(matches!(
        one.solve(&[1.0], &[0.0], &[1.0, -1.0], &[-1.0, -1.0]),
        Err(QpError::Infeasible { .. })
    ));
    assert!(matches!(
        ws.solve(
            &[1.0, 0.0, 0.0, 1.0],
            &[0.0, 0.0],
            &[1.0, 0.0, -1.0, 0.0],
            &[-1.0, -1.0]
        ),
        Err(QpError::Infeasible { .. })
    ));
}

/// The runtime's `no_std` square root against std's, correctly rounded:
/// bit for bit on x86-64 (the SSE2 instruction), within one unit in the
/// last place elsewhere (Newton's iteration), over 40 decades and at the
/// edges.
#[test]
fn the_runtime_square_root_is_std_s() {
    let mut rng = ibt_tests::Rng::new(7);
    let mut worst_ulps = 0u64;
    for k in 0..200_000 {
        let x = 10f64.powf(40.0 * rng.uniform() - 20.0) * (1.0 + k as f64 * 1e-9);
        let (ours, std) = (ibt_runtime::matrix::sqrt(x), x.sqrt());
        worst_ulps = worst_ulps.max(ours.to_bits().abs_diff(std.to_bits()));
    }
    let bar = if cfg!(target_arch = "x86_64") { 0 } else { 1 };
    assert!(worst_ulps <= bar, "{worst_ulps} ulps");
    for (x, root) in [(0.0, 0.0), (-1.0, 0.0), (f64::NAN, 0.0), (4.0, 2.0)] {
        assert_eq!(ibt_runtime::matrix::sqrt(x), root, "√{x}");
    }
    assert_eq!(ibt_runtime::matrix::sqrt(f64::INFINITY), f64::INFINITY);
    assert_eq!(
        ibt_runtime::matrix::sqrt(f64::MIN_POSITIVE),
        f64::MIN_POSITIVE.sqrt()
    );
}
