//! The online IBT controller: the reduced governor against the full QP (7),
//! the closed-form α interval against clarabel, and closed-loop properties
//! (Propositions III.1–III.4) on random scenarios.

use ibt::design::Design;
use ibt::online::{AlphaPolicy, Mode, OnlineController};
use ibt::reference::{solve_lp, solve_qp, RefStatus};
use ibt::scenario::{Scenario, Virtual0};
use ibt::simulate::simulate;
use ibt::system::System;
use ibt_runtime::problem::{self, QpBuffers};
use ibt_tests::{shipped_systems, Rng};
use nalgebra::{DMatrix, DVector};

fn setup(name: &str) -> (System, Design) {
    let sys = shipped_systems()
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap()
        .1;
    let d = Design::compute(&sys).unwrap();
    (sys, d)
}

/// A random point of Ωv: a random direction scaled to gauge `t ∈ [0, 1]`.
fn point_in_outer(rng: &mut Rng, d: &Design, t: f64) -> DVector<f64> {
    let v = rng.vector(d.outer.dim());
    let g = (d.outer.f() * &v).max().max(1e-12);
    v * (t / g)
}

/// Feasible governor data: x̃ ∈ (1 − α)Ωv and x − x̃ ∈ αΩv.
fn governor_data(rng: &mut Rng, d: &Design) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
    let alpha = rng.uniform();
    let (t1, t2) = (rng.uniform(), rng.uniform());
    let xt = point_in_outer(rng, d, (1.0 - alpha) * t1);
    let x = &xt + point_in_outer(rng, d, alpha * t2);
    let r = rng.vector(d.outer.dim()) * 4.0;
    (x, xt, r)
}

/// The full governor (7) in (ũ, α) as dense matrices (H, q, G, h).
fn full_governor(
    data: &ibt_runtime::ControllerData,
    x: &DVector<f64>,
    xt: &DVector<f64>,
    r: &DVector<f64>,
) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>, DVector<f64>) {
    let dims = problem::governor_full_dims(data);
    let (mut hess, mut lin) = (vec![0.0; dims.vars * dims.vars], vec![0.0; dims.vars]);
    let (mut g, mut h) = (vec![0.0; dims.rows * dims.vars], vec![0.0; dims.rows]);
    let mut buffers = QpBuffers {
        hess: &mut hess,
        lin: &mut lin,
        g: &mut g,
        h: &mut h,
    };
    problem::governor_full(
        data,
        x.as_slice(),
        xt.as_slice(),
        r.as_slice(),
        &mut buffers,
    );
    (
        DMatrix::from_row_slice(dims.vars, dims.vars, &hess),
        DVector::from_vec(lin),
        DMatrix::from_row_slice(dims.rows, dims.vars, &g),
        DVector::from_vec(h),
    )
}

/// DESIGN.md §3: (7) is the strictly convex QP in ũ at α = γ_Ωv(x − x̃).
/// The full problem in (ũ, α), singular Hessian, solved by clarabel, has
/// the same optimal value and the same ũ.
#[test]
fn reduced_governor_equals_full_qp() {
    for name in ["double_integrator", "two_input", "triple_integrator"] {
        let (sys, d) = setup(name);
        let data = d.controller_data(&sys);
        let ctl = OnlineController::new(data.clone(), Mode::Standard, AlphaPolicy::Smallest);
        let mut rng = Rng::new(3);
        let dims = problem::governor_full_dims(&data);
        for _ in 0..40 {
            let (x, xt, r) = governor_data(&mut rng, &d);
            let ut = ctl.governor_standard(&x, &xt, &r).unwrap();
            let (p, lin, gm, h) = full_governor(&data, &x, &xt, &r);
            let full = solve_qp(
                Some(&p),
                &lin,
                &gm,
                &h,
                &DMatrix::zeros(0, dims.vars),
                &DVector::zeros(0),
            );
            assert_eq!(full.status, RefStatus::Optimal, "{name}");
            let cost = |u: &DVector<f64>| {
                (&r - &sys.a * &xt - &sys.b * u).transpose()
                    * &sys.q_gov
                    * (&r - &sys.a * &xt - &sys.b * u)
            };
            let (j_red, j_full) = (
                cost(&ut)[(0, 0)],
                cost(&full.x.rows(0, sys.m()).into_owned())[(0, 0)],
            );
            assert!(
                (j_red - j_full).abs() <= 1e-6 * (1.0 + j_full),
                "{name}: {j_red} vs {j_full}"
            );
            assert!(
                (&ut - full.x.rows(0, sys.m())).amax() <= 1e-4,
                "{name}: ũ differs"
            );
        }
    }
}

/// The α interval in closed form equals "min α" and "max α" over (7c)–(7f)
/// at fixed ũ*, solved by clarabel.
#[test]
fn alpha_interval_matches_min_and_max_alpha() {
    for name in ["double_integrator", "two_input", "unstable"] {
        let (sys, d) = setup(name);
        let data = d.controller_data(&sys);
        let ctl = OnlineController::new(data.clone(), Mode::Standard, AlphaPolicy::Smallest);
        let dims = problem::governor_full_dims(&data);
        let m = sys.m();
        let mut rng = Rng::new(17);
        for _ in 0..40 {
            let (x, xt, r) = governor_data(&mut rng, &d);
            let ut = ctl.governor_standard(&x, &xt, &r).unwrap();
            let mut scratch = vec![0.0; sys.n()];
            let (lo, hi) = problem::alpha_interval(
                &data,
                x.as_slice(),
                xt.as_slice(),
                ut.as_slice(),
                &mut scratch,
            );
            let (_, _, gm, h) = full_governor(&data, &x, &xt, &r);
            let col = gm.column(m).into_owned();
            let rhs = h - gm.columns(0, m) * &ut;
            let a = DMatrix::from_column_slice(dims.rows, 1, col.as_slice());
            for (sign, expect) in [(1.0, lo), (-1.0, hi)] {
                let s = solve_lp(
                    &DVector::from_element(1, sign),
                    &a,
                    &rhs,
                    &DMatrix::zeros(0, 1),
                    &DVector::zeros(0),
                );
                assert_eq!(s.status, RefStatus::Optimal, "{name}");
                assert!(
                    (s.x[0] - expect).abs() <= 1e-7,
                    "{name}: {} vs {expect}",
                    s.x[0]
                );
            }
        }
    }
}

/// Random scenarios: random initial states in Ωv, both initial virtual
/// states, all three α policies, references that jump far outside X. At
/// every step: u ∈ U, x ∈ X, x − x̃ ∈ αΩv, every problem feasible —
/// Propositions III.1–III.4, to `tol` relative to each row's scale.
fn closed_loop_properties(name: &str, mode: Mode, runs: usize, steps: usize, tol: f64) {
    let (sys, d) = setup(name);
    let n = sys.n();
    let mut rng = Rng::new(runs as u64 + n as u64);
    for run in 0..runs {
        let policy = AlphaPolicy::ALL[run % 3];
        let ctl = OnlineController::new(d.controller_data(&sys), mode, policy);
        let t = rng.uniform();
        let x0 = point_in_outer(&mut rng, &d, t);
        let mut reference = Vec::new();
        let mut level = rng.vector(n) * 3.0;
        for k in 0..=steps {
            if rng.below(25) == 0 {
                level = rng.vector(n) * 3.0; // a jump, often outside X
            }
            reference.push(&level + DVector::from_element(n, (k as f64 / 9.0).sin()));
        }
        let virtual0 = if run % 2 == 0 {
            Virtual0::Origin
        } else {
            Virtual0::State
        };
        let sc = Scenario {
            steps,
            x0,
            virtual0,
            reference,
        };
        let (_, s) = simulate(&ctl, &sys.state, &sys.input, &sc)
            .unwrap_or_else(|e| panic!("{name} {mode:?} run {run}: {e}"));
        assert!(
            s.max_violation <= tol,
            "{name} {mode:?} run {run}: violation {}",
            s.max_violation
        );
        assert!(
            s.max_error_excess <= tol,
            "{name} {mode:?} run {run}: error excess {}",
            s.max_error_excess
        );
    }
}

/// The bar of DESIGN.md §4.
const TOL: f64 = 1e-9;
const STEPS: usize = 200;

/// Scenarios per mode and shipped system (the bar for CI).
const RUNS: usize = 200;

#[test]
fn closed_loop_double_integrator_standard() {
    closed_loop_properties("double_integrator", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_double_integrator_extended() {
    closed_loop_properties("double_integrator", Mode::Extended, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_two_input_standard() {
    closed_loop_properties("two_input", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_two_input_extended() {
    closed_loop_properties("two_input", Mode::Extended, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_unstable_standard() {
    closed_loop_properties("unstable", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_unstable_extended() {
    closed_loop_properties("unstable", Mode::Extended, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_triple_integrator_standard() {
    closed_loop_properties("triple_integrator", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_triple_integrator_extended() {
    closed_loop_properties("triple_integrator", Mode::Extended, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_four_state_standard() {
    closed_loop_properties("four_state", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_four_state_extended() {
    closed_loop_properties("four_state", Mode::Extended, RUNS, STEPS, TOL);
}

/// The soak: 10,000 random scenarios per mode on the paper's system
/// (`IBT_SOAK_RUNS` overrides the count).
/// `cargo test --release -p ibt-tests --test online soak -- --ignored`
#[test]
#[ignore = "soak run (long): cargo test --release -p ibt-tests --test online soak -- --ignored"]
fn soak_double_integrator() {
    let runs = std::env::var("IBT_SOAK_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    closed_loop_properties("double_integrator", Mode::Standard, runs, STEPS, TOL);
    closed_loop_properties("double_integrator", Mode::Extended, runs, STEPS, TOL);
}
