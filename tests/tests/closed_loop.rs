//! Closed-loop properties of IBT (Propositions III.1–III.4) on random
//! scenarios for every shipped system and mode, the paper's section V-B
//! claim on the shipped scenarios, and the 10,000-scenario soak.

use ibt::online::{AlphaPolicy, Mode, OnlineController};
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
