//! Closed-loop properties of IBT (Propositions III.1–III.4) on random
//! scenarios for every shipped system and mode, the paper's section V-B
//! claim on the shipped scenarios, and the 10,000-scenario soak.

use ibt::online::{AlphaPolicy, Mode, OnlineController, Prefilter, DEFAULT_SMOOTHING};
use ibt::sim::scenario::Scenario;
use ibt::sim::simulate::simulate;
use ibt_tests::{closed_loop, shipped};

/// The closed-loop check on a shipped system (`ibt_tests::closed_loop`).
fn closed_loop_properties(
    name: &str,
    mode: Mode,
    runs: usize,
    steps: usize,
    tol: f64,
) -> (f64, f64) {
    let (sys, d) = shipped(name);
    closed_loop(name, &sys, &d, mode, runs, steps, tol)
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
fn closed_loop_double_integrator_setpoints_standard() {
    closed_loop_properties(
        "double_integrator_setpoints",
        Mode::Standard,
        RUNS,
        STEPS,
        TOL,
    );
}
#[test]
fn closed_loop_double_integrator_setpoints_extended() {
    closed_loop_properties(
        "double_integrator_setpoints",
        Mode::Extended,
        RUNS,
        STEPS,
        TOL,
    );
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
#[test]
fn closed_loop_quadruple_tank_standard() {
    closed_loop_properties("quadruple_tank", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_quadruple_tank_extended() {
    closed_loop_properties("quadruple_tank", Mode::Extended, RUNS, STEPS, TOL);
}

/// A positive semi-definite `Qg` (the set-point weight of docs/method.md:
/// the position only), both modes (extended with and without smoothing,
/// and so with the third stage in the `‖Fv·‖` norm): the closed-loop
/// properties hold and no step needs a fallback.
#[test]
fn closed_loop_semidefinite_governor_weight() {
    let (mut sys, _) = shipped("four_state");
    let mut q = nalgebra::DMatrix::zeros(4, 4);
    q[(0, 0)] = 1.0;
    sys.q_gov = q;
    let d = ibt::sets::design::Design::compute(&sys).unwrap();
    for mode in [Mode::Standard, Mode::Extended] {
        closed_loop("four_state, Qg = e1 e1'", &sys, &d, mode, RUNS, STEPS, TOL);
    }
}

/// The paper's section V-B claim, on every shipped double-integrator
/// scenario: extended IBT, free to reset x̃, tracks the *virtual* reference
/// at least as well as standard IBT (the sum of the governors' objectives).
/// On the state it is checked on model_inside, whose reference stays clear
/// of ∂Ωv; on paper.toml it loses there (README, "Standard or extended").
#[test]
fn extended_tracks_the_virtual_reference_better_on_shipped_scenarios() {
    let (sys, d) = shipped("double_integrator");
    for name in ["paper", "model_inside", "steps", "sinusoid"] {
        let path = ibt_tests::data_dir().join(format!("scenarios/{name}.toml"));
        let sc = Scenario::from_file(&path, &sys.a, &sys.b).unwrap();
        let run = |mode| {
            let ctl =
                OnlineController::new(d.controller_data(&sys), mode, AlphaPolicy::NearestInner);
            simulate(&ctl, &sys.state, &sys.input, &sc).unwrap().1
        };
        let (std, ext) = (run(Mode::Standard), run(Mode::Extended));
        assert!(
            ext.virtual_cost <= std.virtual_cost,
            "{name}: virtual cost extended {} vs standard {}",
            ext.virtual_cost,
            std.virtual_cost
        );
        if name == "model_inside" {
            assert!(ext.cost <= std.cost, "{name}: {} vs {}", ext.cost, std.cost);
        }
    }
}

/// The soak: 10,000 random scenarios per mode on the paper's system
/// (`IBT_SOAK_RUNS` overrides the count), the two modes in parallel:
/// `cargo test --release -p ibt-tests --test closed_loop soak -- --ignored --nocapture`
fn soak(mode: Mode) {
    let runs = std::env::var("IBT_SOAK_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let (violation, excess) = closed_loop_properties("double_integrator", mode, runs, STEPS, TOL);
    println!("soak {mode:?}: {runs} scenarios × {STEPS} steps, worst violation {violation:.3e}, worst error excess {excess:.3e}");
}
#[test]
#[ignore = "soak run (long): cargo test --release -p ibt-tests --test closed_loop soak -- --ignored"]
fn soak_standard() {
    soak(Mode::Standard);
}
#[test]
#[ignore = "soak run (long): cargo test --release -p ibt-tests --test closed_loop soak -- --ignored"]
fn soak_extended() {
    soak(Mode::Extended);
}

/// `data/bench/vehicle_lateral.toml` and its sets.
fn vehicle() -> (ibt::system::System, ibt::sets::design::Design) {
    let path = ibt_tests::data_dir().join("bench/vehicle_lateral.toml");
    let sys = ibt::system::System::from_file(&path).expect("vehicle_lateral");
    let d = ibt::sets::design::Design::compute(&sys).expect("vehicle_lateral: sets");
    (sys, d)
}

/// Random scenarios on `data/bench/vehicle_lateral.toml`, whose inputs
/// differ by 2·10⁴ in size, both modes (extended with and without
/// smoothing, with and without the rate term). Without the simplex's
/// clean-up pivots (`ibt::lp::simplex::CLEAN_TOL`), 2 of these 40 extended
/// runs left X by 3e-9 and 1.6e-8: a vertex LP (17) put the yaw moment
/// 3e-9 of its size beyond its bound, and on ∂Ωv nothing contracts it away.
#[test]
fn closed_loop_vehicle_lateral() {
    let (sys, d) = vehicle();
    for mode in [Mode::Standard, Mode::Extended] {
        closed_loop("vehicle_lateral", &sys, &d, mode, 40, STEPS, TOL);
    }
}

/// A lane change on a system nobody shipped, whose inputs differ by 2·10⁴
/// in size (`data/bench/vehicle_lateral.toml`: steering in rad, yaw moment
/// in N·m): extended IBT, plain and smoothed (μ = 0.1, 1, 10), makes every
/// selection exactly — no step refused, none with a fallback — and each
/// step's `(x̃, ũ)` is the runtime's extended governor's on the same data
/// (its own active-set QP, no clarabel). With the input rows written as
/// `Fu ũ ≤ gu`, the 2000 N·m bound set every tolerance relative to
/// `1 + ‖h‖∞` 2000× too loose, and at the degenerate vertex where the car
/// reaches ∂Ωv (214 rows tight, α = 0) the online controller refused the
/// step (k = 58 at μ = 1, 66 at μ = 0.1, 41 at μ = 10).
#[test]
fn vehicle_lane_change_is_exact_in_extended_mode() {
    let (sys, d) = vehicle();
    let scenario = "steps = 150\nx0 = [0.0, 0.0, 0.0, 0.0]\nvirtual0 = \"state\"\n\
        [reference]\nkind = \"steps\"\nat = [0, 80]\n\
        values = [[1.5, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]\n";
    let sc = Scenario::from_toml(scenario, std::path::Path::new("."), &sys.a, &sys.b)
        .expect("lane change");
    let data = d.controller_data(&sys);
    // The size of each input: U's half extent along it.
    let size = ibt::sim::simulate::half_extents(&sys.input);
    let mut worst = 0.0f64;
    for mu in [0.0, 0.1, 1.0, 10.0] {
        let ctl = OnlineController::new(data.clone(), Mode::Extended, AlphaPolicy::NearestInner)
            .with_smoothing(mu)
            .with_rate(ibt::online::DEFAULT_RATE);
        let (rows, summary) = simulate(&ctl, &sys.state, &sys.input, &sc)
            .unwrap_or_else(|e| panic!("vehicle lane change, μ = {mu}: {e}"));
        assert_eq!(summary.fallback_steps, 0, "μ = {mu}");
        // The runtime's governor on each step's data: the previous
        // prediction and ũ as the online loop had them.
        let mut gov = ibt_runtime::governor::ExtendedGovernor::new(&data);
        let mut pred = sc.x0.clone();
        let mut prev: Option<nalgebra::DVector<f64>> = None;
        for row in &rows {
            let r = &sc.reference[row.k + 1];
            gov.solve(
                &data,
                row.x.as_slice(),
                pred.as_slice(),
                r.as_slice(),
                prev.as_ref().map(|p| p.as_slice()),
                ibt::online::DEFAULT_RATE,
                mu,
            )
            .unwrap_or_else(|e| panic!("runtime governor, μ = {mu}, k = {}: {e}", row.k));
            let xt = nalgebra::DVector::from_column_slice(gov.virtual_state());
            let ut = nalgebra::DVector::from_column_slice(gov.virtual_input());
            // x̃ relative to the state's size, each ũ_j to U's extent.
            let gx = (&xt - &row.xt).amax() / (1.0 + row.x.amax());
            let gu = (&ut - &row.ut).component_div(&size).amax();
            worst = worst.max(gx.max(gu));
            pred = &sys.a * &row.xt + &sys.b * &row.ut;
            prev = Some(row.ut.clone());
        }
    }
    // Measured 9.9e-11 (`-- --nocapture`); the design's per-step bar.
    println!("vehicle lane change: online vs runtime governor, worst step {worst:.1e}");
    assert!(
        worst <= 1e-9,
        "online and runtime governors differ by {worst:.2e}"
    );
}

/// Issue 8 item 5: every shipped system's set-point scenario (standard IBT
/// and the default smoothed extended IBT, the system file's settings)
/// reaches a constraint and stops there.
/// - With the steady-state pre-filter (`four_state`, `five_state`,
///   `triple_integrator`, `two_input`, `double_integrator_setpoints`):
///   before each set-point change, and
///   at the end, the state has settled on `xs`, the admissible steady
///   state nearest the set-point — computed here independently, by
///   clarabel on the problem in `(xs, us)` with its equality — within
///   `SETTLE_TOL` of X's half extent in each coordinate, and moves less
///   than `STILL_TOL` of it per step, for `STOP_STEPS` steps; and for at
///   least one set-point `xs` lies on a constraint (a row of X active at
///   `xs`, or of U at `us`).
/// - Without it (`unstable`, `quadruple_tank`, whose set-points beyond X
///   the governor meets at a bound by itself): for `STOP_STEPS` steps
///   before a change a row of X or U is active to `ACTIVE_TOL` and the
///   state still.
#[test]
fn set_points_reach_a_constraint_and_stop_there() {
    const STOP_STEPS: usize = 10;
    const ACTIVE_TOL: f64 = 1e-6;
    const SETTLE_TOL: f64 = 1e-2;
    const STILL_TOL: f64 = 1e-3;
    let mut checked = Vec::new();
    for (name, sys) in ibt_tests::shipped_systems() {
        if name == "double_integrator" {
            continue;
        }
        let d = ibt::sets::design::Design::compute(&sys).unwrap();
        let path = ibt_tests::data_dir().join(format!("scenarios/{name}.toml"));
        let sc = Scenario::from_file(&path, &sys.a, &sys.b).unwrap();
        let pre = ibt_tests::prefilter_of(&sys);
        let half = ibt::sim::simulate::half_extents(&sys.state);
        // The steps at which the set-point changes, and the end.
        let mut ends: Vec<usize> = (1..=sc.steps)
            .filter(|&k| (&sc.reference[k] - &sc.reference[k - 1]).amax() > 0.0)
            .collect();
        ends.push(sc.steps);
        let governors: &[(Mode, f64)] = match pre {
            Prefilter::SteadyState => &[(Mode::Standard, 0.0), (Mode::Extended, DEFAULT_SMOOTHING)],
            Prefilter::None => &[(Mode::Standard, 0.0)],
        };
        for &(mode, mu) in governors {
            let what = format!("{name} {} μ = {mu}", mode.name());
            let ctl =
                OnlineController::new(d.controller_data(&sys), mode, AlphaPolicy::NearestInner)
                    .with_rate(sys.rate.unwrap_or(ibt::online::DEFAULT_RATE))
                    .with_smoothing(mu)
                    .with_prefilter(pre)
                    .unwrap();
            let (rows, _) = simulate(&ctl, &sys.state, &sys.input, &sc)
                .unwrap_or_else(|e| panic!("{what}: {e}"));
            let still =
                |k: usize| (&rows[k + 1].x - &rows[k].x).component_div(&half).amax() <= STILL_TOL;
            let window = |end: usize| end - 1 - STOP_STEPS..end - 1;
            match pre {
                Prefilter::SteadyState => {
                    let mut on_a_constraint = false;
                    for &end in &ends {
                        let (xs, us) =
                            ibt_tests::steady_state_by_clarabel(&sys, &d, &sc.reference[end - 1]);
                        for k in window(end) {
                            let off = (&rows[k].x - &xs).component_div(&half).amax();
                            assert!(
                                off <= SETTLE_TOL && still(k),
                                "{what}, k = {k}: x = {} is {off:.1e} (of X) from the steady state {xs}",
                                rows[k].x
                            );
                        }
                        on_a_constraint |= sys.state.relative_violation(&xs) >= -ACTIVE_TOL
                            || sys.input.relative_violation(&us) >= -ACTIVE_TOL;
                    }
                    assert!(
                        on_a_constraint,
                        "{what}: no set-point's steady state is on a constraint"
                    );
                }
                Prefilter::None => {
                    let active = |k: usize| {
                        sys.state.relative_violation(&rows[k].x) >= -ACTIVE_TOL
                            || sys.input.relative_violation(&rows[k].u) >= -ACTIVE_TOL
                    };
                    assert!(
                        ends.iter()
                            .any(|&end| window(end).all(|k| active(k) && still(k))),
                        "{what}: the state never stops at a constraint before a set-point change"
                    );
                }
            }
            checked.push(name.clone());
        }
    }
    checked.dedup();
    assert_eq!(
        checked.len(),
        7,
        "every shipped system but the paper's: {checked:?}"
    );
}

/// `[governor] q = "lqr"` (`Qg = P`, the LQR's cost-to-go), the shipped
/// triple integrator's weight, without the pre-filter (the set-point is
/// admissible): asked for `(−1, 0, 0)` inside X from rest at the origin,
/// it is within 1e-2 of it by step `SETTLED` and stays there; with
/// `Qg = I` it is not (it creeps: the velocity it needs weighs as much as
/// the position error).
#[test]
fn the_lqr_weight_settles_a_chain_of_integrators_on_its_set_point() {
    const SETTLED: usize = 150;
    let text =
        std::fs::read_to_string(ibt_tests::data_dir().join("systems/triple_integrator.toml"))
            .unwrap();
    let lqr = ibt::system::System::from_toml(&text, "triple_integrator").unwrap();
    let without = text.replace("q = \"lqr\"\n", "");
    assert_ne!(without, text, "the shipped file sets q = \"lqr\"");
    let sys = ibt::system::System::from_toml(&without, "triple_identity").unwrap();
    assert_eq!(sys.q_gov, nalgebra::DMatrix::identity(3, 3));
    let scenario = "steps = 200\nx0 = [0.0, 0.0, 0.0]\nvirtual0 = \"state\"\n\
        [reference]\nkind = \"steps\"\nat = [0]\nvalues = [[-1.0, 0.0, 0.0]]\n";
    let sc = Scenario::from_toml(scenario, std::path::Path::new("."), &sys.a, &sys.b).unwrap();
    let target = nalgebra::DVector::from_vec(vec![-1.0, 0.0, 0.0]);
    let settled = |s: &ibt::system::System| {
        let d = ibt::sets::design::Design::compute(s).unwrap();
        let ctl = OnlineController::new(
            d.controller_data(s),
            Mode::Standard,
            AlphaPolicy::NearestInner,
        );
        let (rows, _) = simulate(&ctl, &s.state, &s.input, &sc).unwrap();
        rows[SETTLED..]
            .iter()
            .all(|r| (&r.x - &target).amax() <= 1e-2)
    };
    assert!(settled(&lqr), "q = \"lqr\": not settled on the set-point");
    assert!(
        !settled(&sys),
        "Qg = I settles too: the test would not tell"
    );
}
