//! Our simplex against clarabel on random LPs — feasible, infeasible,
//! unbounded, degenerate — and its own optimality certificate (KKT).

#![allow(clippy::needless_range_loop)]

use ibt::lp::{Lp, LpStatus};
use ibt::online::reference::{solve_lp, RefStatus};
use ibt_tests::Rng;
use nalgebra::{DMatrix, DVector};

#[derive(Clone, Copy, Debug)]
enum Kind {
    Bounded,
    Degenerate,
    Infeasible,
    Unbounded,
    WithEqualities,
}

const KINDS: [Kind; 5] = [
    Kind::Bounded,
    Kind::Degenerate,
    Kind::Infeasible,
    Kind::Unbounded,
    Kind::WithEqualities,
];

/// A random LP of the given kind, with its expected status.
fn random_lp(rng: &mut Rng, kind: Kind) -> (Lp, LpStatus) {
    let n = 1 + rng.below(6);
    let p = n + 1 + rng.below(12);
    let x0 = rng.vector(n);
    let mut a = rng.matrix(p, n);
    let mut slack = DVector::from_fn(p, |_, _| rng.uniform());
    if let Kind::Degenerate = kind {
        // Many rows active at x0, and duplicated rows: a degenerate vertex.
        for i in 0..p.min(n + 3) {
            slack[i] = 0.0;
        }
        if p > n + 4 {
            let r = a.row(0).into_owned();
            a.row_mut(p - 1).copy_from(&r);
            slack[p - 1] = 0.0;
        }
    }
    let mut b = &a * &x0 + slack;
    // c = −A'y with y ≥ 0 makes the LP bounded below (−c in the row cone).
    let y = DVector::from_fn(p, |i, _| {
        if i % 2 == 0 || rng.uniform() < 0.3 {
            rng.uniform()
        } else {
            0.0
        }
    });
    let mut c = -(a.transpose() * &y);
    let (mut e, mut f) = (DMatrix::zeros(0, n), DVector::zeros(0));
    let expected = match kind {
        Kind::Bounded | Kind::Degenerate => LpStatus::Optimal,
        Kind::WithEqualities => {
            e = rng.matrix(1, n);
            f = &e * &x0;
            LpStatus::Optimal
        }
        Kind::Infeasible => {
            // Append d'x ≤ d'x0 − 1 and −d'x ≤ −d'x0 − 1 … contradictory with
            // d'x ≥ d'x0 + 1 implied by nothing: use a pair that excludes all x.
            let d = rng.vector(n);
            let v = d.dot(&x0);
            a = a.insert_rows(p, 2, 0.0);
            a.row_mut(p).copy_from(&d.transpose());
            a.row_mut(p + 1).copy_from(&(-d.transpose()));
            b = b.insert_rows(p, 2, 0.0);
            b[p] = v - 0.5;
            b[p + 1] = -v - 0.5;
            LpStatus::Infeasible
        }
        Kind::Unbounded => {
            // A recession direction r with A r ≤ 0 and c'r < 0: the rows are
            // replaced by rows whose normals all satisfy a_i'r ≤ 0.
            let r = rng.vector(n);
            for i in 0..p {
                let mut ai = a.row(i).transpose();
                let s = ai.dot(&r);
                if s > 0.0 {
                    ai -= &r * (2.0 * s / r.norm_squared());
                }
                a.row_mut(i).copy_from(&ai.transpose());
            }
            b = &a * &x0 + DVector::from_fn(p, |_, _| rng.uniform());
            c = -&r;
            LpStatus::Unbounded
        }
    };
    (Lp { c, a, b, e, f }, expected)
}

#[test]
fn simplex_agrees_with_clarabel_on_random_lps() {
    let mut rng = Rng::new(2026);
    let kinds = KINDS;
    let mut counts = [0usize; 5];
    for t in 0..1500 {
        let k = t % kinds.len();
        let (lp, expected) = random_lp(&mut rng, kinds[k]);
        let ours = lp.solve().expect("no numerical failure");
        assert_eq!(ours.status, expected, "LP {t} ({:?})", kinds[k]);
        let theirs = solve_lp(&lp.c, &lp.a, &lp.b, &lp.e, &lp.f);
        let their_status = clarabel_status(theirs.status, &format!("LP {t}"));
        assert_eq!(ours.status, their_status, "LP {t} ({:?}): status", kinds[k]);
        if ours.status == LpStatus::Optimal {
            let rel = (ours.objective - theirs.objective).abs() / ours.objective.abs().max(1.0);
            assert!(
                rel <= 1e-8,
                "LP {t}: ours {} clarabel {}",
                ours.objective,
                theirs.objective
            );
            check_kkt(&lp, &ours);
        }
        counts[k] += 1;
    }
    assert!(counts.iter().all(|&c| c >= 300));
}

/// Clarabel's status as ours; a clarabel failure fails the test.
fn clarabel_status(s: RefStatus, what: &str) -> LpStatus {
    match s {
        RefStatus::Optimal => LpStatus::Optimal,
        RefStatus::Infeasible => LpStatus::Infeasible,
        RefStatus::Unbounded => LpStatus::Unbounded,
        RefStatus::Failed => panic!("{what}: clarabel failed"),
    }
}

/// Primal and dual feasibility, stationarity, complementary slackness, and
/// the returned active set holding with equality.
fn check_kkt(lp: &Lp, s: &ibt::lp::LpSolution) {
    let tol = 1e-9 * (1.0 + lp.b.amax() + lp.c.amax());
    let slack = &lp.b - &lp.a * &s.x;
    assert!(slack.min() >= -tol, "primal infeasible by {}", -slack.min());
    if lp.e.nrows() > 0 {
        assert!((&lp.e * &s.x - &lp.f).amax() <= tol);
    }
    assert!(s.y.min() >= -tol, "negative multiplier");
    let stationarity = &lp.c + lp.a.transpose() * &s.y + lp.e.transpose() * &s.z;
    assert!(
        stationarity.amax() <= tol,
        "stationarity {}",
        stationarity.amax()
    );
    let gap: f64 =
        s.y.iter()
            .zip(slack.iter())
            .map(|(y, sl)| (y * sl).abs())
            .sum();
    assert!(gap <= tol * (1.0 + s.y.amax()), "complementarity {gap}");
    for &i in &s.active {
        assert!(
            slack[i].abs() <= tol,
            "active row {i} has slack {}",
            slack[i]
        );
    }
}

#[test]
fn fully_degenerate_vertex() {
    // The apex of a pyramid with 12 facets through the optimum: a maximally
    // degenerate vertex (12 active rows in R³), minimized in the axis
    // direction. The optimum is the apex, objective 0 (closed form).
    let k = 12;
    let mut a = DMatrix::zeros(k + 1, 3);
    let mut b = DVector::zeros(k + 1);
    for i in 0..k {
        let t = 2.0 * std::f64::consts::PI * i as f64 / k as f64;
        a[(i, 0)] = t.cos();
        a[(i, 1)] = t.sin();
        a[(i, 2)] = -1.0; // cos t x + sin t y ≤ z
    }
    a[(k, 2)] = 1.0;
    b[k] = 1.0;
    let mut c = DVector::zeros(3);
    c[2] = 1.0;
    let s = Lp::inequalities(c, a, b).solve().unwrap();
    assert_eq!(s.status, LpStatus::Optimal);
    assert!(s.objective.abs() < 1e-12 && s.x.amax() < 1e-12);
}

/// The same random LPs written in other units: every row and every column
/// scaled by an independent factor in 1e-6 … 1e6 (`x = D x'`, rows times
/// `R`). The status must not change and the objective, which such a change
/// leaves invariant, must agree with the unscaled solve to 1e-9 relative;
/// the scaled point maps back to the unscaled one's objective.
#[test]
fn scaled_lps_give_the_same_answers() {
    let mut rng = Rng::new(909);
    let kinds = KINDS;
    for t in 0..1000 {
        let (lp, expected) = random_lp(&mut rng, kinds[t % kinds.len()]);
        let n = lp.c.len();
        let pow = |rng: &mut Rng| 10f64.powf(rng.range(-6.0, 6.0));
        let d = DVector::from_fn(n, |_, _| pow(&mut rng));
        let r = DVector::from_fn(lp.a.nrows(), |_, _| pow(&mut rng));
        let re = DVector::from_fn(lp.e.nrows(), |_, _| pow(&mut rng));
        let dm = DMatrix::from_diagonal(&d);
        let scaled = Lp {
            c: &dm * &lp.c,
            a: DMatrix::from_diagonal(&r) * &lp.a * &dm,
            b: lp.b.component_mul(&r),
            e: DMatrix::from_diagonal(&re) * &lp.e * &dm,
            f: lp.f.component_mul(&re),
        };
        let ours = lp.solve().expect("no numerical failure");
        let theirs = scaled
            .solve()
            .unwrap_or_else(|e| panic!("LP {t}, scaled: {e}"));
        assert_eq!(ours.status, expected, "LP {t}");
        assert_eq!(theirs.status, expected, "LP {t}, scaled");
        if expected == LpStatus::Optimal {
            let rel = (ours.objective - theirs.objective).abs() / ours.objective.abs().max(1.0);
            assert!(
                rel <= 1e-9,
                "LP {t}: {} vs {}",
                ours.objective,
                theirs.objective
            );
            // The scaled optimum, mapped back, is feasible for the original.
            let x = theirs.x.component_mul(&d);
            let slack = &lp.b - &lp.a * &x;
            let tol = 1e-9 * (1.0 + lp.b.amax() + (lp.a.abs() * x.abs()).amax());
            assert!(
                slack.min() >= -tol,
                "LP {t}: mapped point infeasible by {}",
                -slack.min()
            );
        }
    }
}

/// Every LP that the design of the shipped systems solves (recorded while
/// `Design::compute` runs; a spread sample of at most 400 per system),
/// against clarabel: the same status, the optimum to 1e-8 relative to the
/// objective's terms.
#[test]
fn design_lps_agree_with_clarabel() {
    for (name, sys) in ibt_tests::shipped_systems() {
        let (design, lps) = ibt::lp::record(|| ibt::sets::design::Design::compute(&sys));
        design.unwrap();
        assert!(!lps.is_empty(), "{name}: no LP recorded");
        println!("{name}: {} LPs recorded", lps.len());
        let stride = lps.len().div_ceil(400);
        for (k, lp) in lps.iter().enumerate().step_by(stride) {
            let ours = lp.solve().unwrap_or_else(|e| panic!("{name} LP {k}: {e}"));
            let theirs = solve_lp(&lp.c, &lp.a, &lp.b, &lp.e, &lp.f);
            let their_status = clarabel_status(theirs.status, &format!("{name} LP {k}"));
            assert_eq!(ours.status, their_status, "{name} LP {k}");
            if ours.status == LpStatus::Optimal {
                let size = lp.c.abs().dot(&ours.x.abs()).max(1e-300);
                let diff = (ours.objective - theirs.objective).abs();
                assert!(
                    diff <= 1e-8 * size.max(ours.objective.abs()),
                    "{name} LP {k}: ours {} clarabel {}",
                    ours.objective,
                    theirs.objective
                );
            }
        }
    }
}

/// A needle-shaped region of a random 3-state system's explicit law (two
/// pairs of nearly parallel rows, entries of 1e-15 beside O(1) ones): its
/// Chebyshev LP failed verification while the round-off entries set the
/// column scales. scipy's HiGHS gives radius 0.0063388.
#[test]
fn chebyshev_ball_of_a_needle() {
    let f = DMatrix::from_row_slice(
        6,
        3,
        &[
            0.4981345072160889,
            0.8003292350047211,
            0.33366918994318656,
            -0.5595571016154842,
            -0.7216981056452086,
            -0.40748950212219665,
            -5.210253576259743e-16,
            -3.845797302690406e-16,
            -1.0,
            0.5589680831354881,
            0.7209384092353549,
            0.40963702484642905,
            -0.15521098766823513,
            -0.9873617378462176,
            0.03203666562468587,
            0.4967943245557604,
            0.8018121005080235,
            0.33210352989406305,
        ],
    );
    let g = DVector::from_vec(vec![
        -0.10433813277637852,
        0.14091033875535292,
        3.0099999999999993,
        -0.13300684347256322,
        -0.0015355228418612468,
        -0.10389608539336308,
    ]);
    let p = ibt::geometry::polytope::Polytope::new(f, g).unwrap();
    let (_, r) = p.chebyshev_ball().expect("the Chebyshev LP");
    assert!((r - 0.0063388346811023635).abs() <= 1e-9, "radius {r}");
}

/// A sliver region of a random 3-state system whose input reaches only the
/// third state: three of its four rows nearly parallel. In the Chebyshev
/// LP's dual, a ratio test that ignored a pivot of 7.3e-10 (below
/// `PIVOT_TOL`) took a step of 3,903 across it, its basic (an artificial)
/// to −2.8e-6, and phase one ended on a basis with a basic at −1: the
/// answer failed verification, and the law's coverage check with it. The
/// radius must be clarabel's on the same LP, and the ball inside every row.
#[test]
fn chebyshev_ball_of_a_sliver_with_three_nearly_parallel_rows() {
    let f = DMatrix::from_row_slice(
        4,
        3,
        &[
            0.26384181123241274,
            0.41897906428915654,
            -0.868817611661379,
            5.266395926778675e-13,
            -1.0,
            -1.9281038127467696e-12,
            -0.23454258970335576,
            -0.42195137109551345,
            0.8757549965862939,
            0.2330866845101825,
            0.42209332087420687,
            -0.8760752399066158,
        ],
    );
    let g = DVector::from_vec(vec![
        0.011705704266656684,
        1.9190000000018108,
        -0.012071557603039363,
        0.01210080093316804,
    ]);
    let p = ibt::geometry::polytope::Polytope::new(f.clone(), g.clone()).unwrap();
    let (centre, r) = p.chebyshev_ball().expect("the Chebyshev LP");
    for i in 0..4 {
        let slack = g[i] - f.row(i).dot(&centre.transpose()) - r * f.row(i).norm();
        assert!(
            slack >= -1e-12,
            "row {i}: the ball leaves it by {:.2e}",
            -slack
        );
    }
    // max r s.t. f_i'x + ‖f_i‖ r ≤ g_i, by clarabel.
    let a = DMatrix::from_fn(4, 4, |i, j| if j < 3 { f[(i, j)] } else { f.row(i).norm() });
    let c = DVector::from_vec(vec![0.0, 0.0, 0.0, -1.0]);
    let reference = solve_lp(&c, &a, &g, &DMatrix::zeros(0, 4), &DVector::zeros(0));
    assert_eq!(
        clarabel_status(reference.status, "sliver"),
        LpStatus::Optimal
    );
    assert!(
        (r - reference.x[3]).abs() <= 1e-9 * (1.0 + r),
        "radius {r}, clarabel {}",
        reference.x[3]
    );
}

/// The LP behind a wrong redundancy decision: `max f0'y` over three rows
/// and a relaxed copy of row 0. One row carries entries of 1e-14 beside
/// O(1) ones; while those set the column scales, the engine answered
/// "optimal" at a vertex whose multiplier for that row is −3.3e-3 (0.011
/// instead of 1.011, so `minimal` dropped a facet). scipy's HiGHS: 1.011.
#[test]
fn round_off_entries_do_not_set_the_scales() {
    let rows = [
        [-1.0, 1.1168610875927836e-14, 6.728028409078825e-15],
        [-0.48254326407600817, 0.7666008307883752, 0.4236450926535617],
        [0.5002176883021253, -0.7714062870842502, -0.3933377741287624],
        [-0.43497603099650745, 0.7522498971931569, 0.4948898308021799],
    ];
    let a = DMatrix::from_fn(4, 3, |i, j| rows[i][j]);
    // The rows' slacks at the region's Chebyshev centre; the relaxed copy of
    // row 0 one unit beyond its own.
    let b = DVector::from_vec(vec![
        0.0019068573388105747,
        0.0019068573388104637,
        0.0019068573388102972,
        1.0110538556293494,
    ]);
    let c = -DVector::from_vec(rows[3].to_vec());
    let s = Lp::inequalities(c, a, b).solve().expect("solves");
    assert_eq!(s.status, LpStatus::Optimal);
    assert!(
        (-s.objective - 1.0110538556293).abs() <= 1e-9,
        "optimum {}",
        -s.objective
    );
}

/// The feasibility LP behind a failed least-norm selection (a two-cart
/// system's IBC cell, the QP projected onto a null space): two nearly equal
/// upper bounds on `z`, and rows whose coefficients are round-off (1e-19)
/// beside a right-hand side of 0.4. While those rows set their own scale
/// (4e9) and so every right-hand side's, the engine answered "optimal" at
/// `z = −1.3644111`, outside the tighter bound `0.2304 z ≤ −0.3143`
/// (`z ≤ −1.3644121`) by 2.2e-7. By hand: the feasible set is
/// `[−1.4962852, −1.3644121]`.
#[test]
fn rows_of_round_off_beside_their_right_hand_side_do_not_set_the_scales() {
    let rows: [(f64, f64); 8] = [
        (0.23035582675275262, -0.3143002735866933),
        (0.167870183291406, -0.22904394310370796),
        (-0.00876229211193738, 0.013110887679327887),
        (0.09167376438075409, -0.12277539685734395),
        (-1.5289876141603334e-19, 0.40001019303547714),
        (1.7020442974302167e-18, 1.5999898069645697),
        (-4.49938413344107e-18, 0.37615631310731434),
        (0.0, 1.0945101507245099),
    ];
    let a = DMatrix::from_fn(rows.len(), 1, |i, _| rows[i].0);
    let b = DVector::from_fn(rows.len(), |i, _| rows[i].1);
    let (lo, hi) = (
        0.013110887679327887 / -0.00876229211193738,
        -0.3143002735866933 / 0.23035582675275262,
    );
    for (c, want) in [(0.0, None), (1.0, Some(lo)), (-1.0, Some(hi))] {
        let s = Lp::inequalities(DVector::from_element(1, c), a.clone(), b.clone())
            .solve()
            .expect("solves");
        assert_eq!(s.status, LpStatus::Optimal);
        let z = s.x[0];
        assert!(
            z >= lo - 1e-12 && z <= hi + 1e-12,
            "c = {c}: z = {z} outside [{lo}, {hi}]"
        );
        if let Some(w) = want {
            assert!((z - w).abs() <= 1e-12, "c = {c}: z = {z}, optimum {w}");
        }
    }
}

/// Rows of a vertex LP (17) of `data/bench/vehicle_lateral.toml` at a state
/// on ∂Ωv (`w` = steering in rad and yaw moment in N·m, then `λ`): the
/// yaw moment's column is 1e-5 of the steering's, and at the optimum both
/// inputs sit on their bounds while two facet rows nearly tie. A basis
/// that is optimal to the simplex's `OPT_TOL` there put the yaw moment
/// 3e-9 of its size beyond its bound, for an objective better by 4e-12,
/// and the verification, a backward error of 1e-9, passed it. The
/// clean-up pivots (`CLEAN_TOL`) must leave every row feasible to
/// round-off, at clarabel's optimum (to its accuracy, 1e-9).
const WEAK_COLUMN_ROWS: [[f64; 4]; 9] = [
    [0.06281864425, 1.757062116e-08, -1.0, -1.00624672266486],
    [-3.340931074, -3.407032462e-05, -1.0, -0.7340475415344724],
    [
        0.13215186388586916,
        -2.689978980341751e-07,
        -1.0,
        -1.0073646225382302,
    ],
    [10.0, 0.0, 0.0, 1.0],
    [-10.0, 0.0, 0.0, 1.0],
    [0.0, 0.0005, 0.0, 1.0],
    [0.0, -0.0005, 0.0, 1.0],
    [0.0, 0.0, -1.0, 0.0],
    [0.0, 0.0, 1.0, 1.0],
];

/// Largest violation of `a x ≤ b` over the rows, each relative to its
/// terms `|b_i| + Σ|a_ij x_j|`.
fn relative_violation(lp: &Lp, x: &DVector<f64>) -> f64 {
    (0..lp.a.nrows())
        .map(|i| {
            let size = lp.b[i].abs() + lp.a.row(i).abs().dot(&x.abs().transpose());
            (lp.a.row(i).dot(&x.transpose()) - lp.b[i]) / size.max(f64::MIN_POSITIVE)
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

/// A violation above this, relative to a row's terms, is not round-off.
const ROUND_OFF: f64 = 1e-13;

#[test]
fn a_weak_column_at_a_degenerate_optimum_stays_feasible() {
    let r = &WEAK_COLUMN_ROWS;
    let a = DMatrix::from_fn(r.len(), 3, |i, j| r[i][j]);
    let b = DVector::from_fn(r.len(), |i, _| r[i][3]);
    let lp = Lp::inequalities(DVector::from_vec(vec![0.0, 0.0, 1.0]), a, b);
    let ours = lp.solve().expect("solves");
    assert_eq!(ours.status, LpStatus::Optimal);
    let v = relative_violation(&lp, &ours.x);
    assert!(v <= ROUND_OFF, "x = {}: a row violated by {v:.2e}", ours.x);
    let theirs = solve_lp(&lp.c, &lp.a, &lp.b, &lp.e, &lp.f);
    assert_eq!(theirs.status, RefStatus::Optimal);
    // Clarabel's accuracy (its point is not polished on this degenerate
    // vertex: four rows meet in three variables).
    assert!(
        (ours.objective - theirs.objective).abs() <= 1e-9,
        "ours {} at {}, clarabel {} at {} (polished: {})",
        ours.objective,
        ours.x,
        theirs.objective,
        theirs.x,
        theirs.polished
    );
}

/// The same structure at random: one input column 1e-3 … 1e-7 the size of
/// the other, inputs boxed at bounds 2·10⁴ apart in size, twenty facet
/// rows with right-hand sides near one another. Every optimum of ours is
/// feasible to round-off, and clarabel (which solves in variables scaled
/// to unit columns) finds the same objective to 1e-9 relative: on the raw
/// variables its polish accepted a point 8e-6 short of the optimum (HiGHS
/// agreed with ours), the weak column's fall below its flat-direction bar.
#[test]
fn weak_columns_leave_no_row_violated() {
    let mut rng = Rng::new(31);
    for t in 0..2000 {
        let p = 20;
        let weak = 10f64.powf(rng.range(-7.0, -3.0));
        let mut a = DMatrix::zeros(p + 6, 3);
        let mut b = DVector::zeros(p + 6);
        for i in 0..p {
            a[(i, 0)] = rng.range(-4.0, 4.0);
            a[(i, 1)] = rng.range(-1.0, 1.0) * weak;
            a[(i, 2)] = -1.0;
            b[i] = -1.0 + 0.01 * rng.range(-1.0, 1.0);
        }
        for (k, (col, bound)) in [(0, 0.1), (1, 2000.0)].into_iter().enumerate() {
            a[(p + 2 * k, col)] = 1.0 / bound;
            a[(p + 2 * k + 1, col)] = -1.0 / bound;
            b[p + 2 * k] = 1.0;
            b[p + 2 * k + 1] = 1.0;
        }
        a[(p + 4, 2)] = -1.0;
        a[(p + 5, 2)] = 1.0;
        b[p + 5] = 10.0;
        let lp = Lp::inequalities(DVector::from_vec(vec![0.0, 0.0, 1.0]), a, b);
        let ours = lp.solve().unwrap_or_else(|e| panic!("LP {t}: {e}"));
        assert_eq!(ours.status, LpStatus::Optimal, "LP {t}");
        let v = relative_violation(&lp, &ours.x);
        assert!(
            v <= ROUND_OFF,
            "LP {t}: x = {}, a row violated by {v:.2e}",
            ours.x
        );
        let theirs = solve_lp(&lp.c, &lp.a, &lp.b, &lp.e, &lp.f);
        assert_eq!(theirs.status, RefStatus::Optimal, "LP {t}: clarabel");
        let rel = (ours.objective - theirs.objective).abs() / ours.objective.abs().max(1.0);
        assert!(
            rel <= 1e-9,
            "LP {t}: {} vs clarabel {}",
            ours.objective,
            theirs.objective
        );
    }
}
