//! Trajectories do not depend on units (DESIGN.md §4 "Numbers"): every
//! shipped system with its shipped scenario, written with the states in
//! thousandths (x' = 1000 x) and the inputs in thousands (u' = u / 1000),
//! every weight transformed to match, gives the same trajectories: standard
//! IBT over whole runs to 1e-9 relative, online and with the runtime's step
//! on each unit's own table; extended and smoothed extended IBT
//! step by step, on the same data, to `EXTENDED_TYPICAL` / `EXTENDED_WORST`.

use ibt::online::{AlphaPolicy, Mode, OnlineController, DEFAULT_SMOOTHING};
use ibt::sets::design::Design;
use ibt::sim::scenario::Scenario;
use ibt::sim::simulate::{simulate, simulate_runtime, Row};
use ibt::system::System;
use ibt_tests::{data_dir, in_other_units, loaded_table, shipped_systems};
use nalgebra::{DMatrix, DVector};

/// Steps of each scenario that are compared: enough to reach the
/// constraints and the reference changes of every shipped scenario's first
/// part, few enough for CI.
const STEPS: usize = 160;

fn scenario_of(sys: &System) -> Scenario {
    let file = if sys.name == "double_integrator" {
        "paper".to_string()
    } else {
        sys.name.clone()
    };
    let path = data_dir().join("scenarios").join(format!("{file}.toml"));
    let mut sc = Scenario::from_file(&path, &sys.a, &sys.b)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    sc.steps = sc.steps.min(STEPS);
    sc.reference.truncate(sc.steps + 1);
    sc
}

/// Agreement of one extended step across units, relative: nine steps in
/// ten to `EXTENDED_TYPICAL`, every step to `EXTENDED_WORST`. Not yet the
/// design's 1e-9 at every step (standard IBT meets it over whole
/// trajectories, to 1e-13). Measured (160 steps of each shipped scenario,
/// `-- --nocapture` prints them): 90th percentiles ≤ 1.3e-9, worst steps
/// 2e-13 … 1.0e-8, except the triple integrator without smoothing, 1.3e-7
/// at one step.
const EXTENDED_TYPICAL: f64 = 1e-8;
const EXTENDED_WORST: f64 = 1e-5;

#[test]
fn trajectories_do_not_depend_on_units() {
    for (name, sys) in shipped_systems() {
        let (n, m) = (sys.n(), sys.m());
        // x = Dx x', u = Du u': states in thousandths, inputs in thousands.
        let (sx, su) = (
            DVector::from_element(n, 1e-3),
            DVector::from_element(m, 1e3),
        );
        let other = in_other_units(&sys, &sx, &su);
        let (dx, du) = (DMatrix::from_diagonal(&sx), DMatrix::from_diagonal(&su));
        let dxi = DMatrix::from_diagonal(&sx.map(|v| 1.0 / v));
        let sc = scenario_of(&sys);
        let sc_other = Scenario {
            x0: &dxi * &sc.x0,
            reference: sc.reference.iter().map(|r| &dxi * r).collect(),
            ..sc.clone()
        };
        let d = Design::compute(&sys).unwrap();
        let e = Design::compute(&other).unwrap();
        // Standard IBT: the whole closed loop.
        let run = |d: &Design, s: &System, sc: &Scenario| {
            let ctl = OnlineController::new(
                d.controller_data(s),
                Mode::Standard,
                AlphaPolicy::NearestInner,
            );
            simulate(&ctl, &s.state, &s.input, sc)
                .unwrap_or_else(|err| panic!("{name} standard: {err}"))
                .0
        };
        let same = |a: &[Row], b: &[Row], what: &str| {
            let xscale = a.iter().map(|r| r.x.amax()).fold(1e-300, f64::max);
            let uscale = a.iter().map(|r| r.u.amax()).fold(1e-300, f64::max);
            for (ra, rb) in a.iter().zip(b) {
                let gx = (&ra.x - &dx * &rb.x).amax() / xscale;
                let gt = (&ra.xt - &dx * &rb.xt).amax() / xscale;
                let gu = (&ra.u - &du * &rb.u).amax() / uscale;
                assert!(
                    gx.max(gt).max(gu) <= 1e-9 && (ra.alpha - rb.alpha).abs() <= 1e-9,
                    "{name} {what}, k = {}: x {gx:.2e}, x̃ {gt:.2e}, u {gu:.2e} (relative)",
                    ra.k
                );
            }
        };
        let standard = run(&d, &sys, &sc);
        same(&standard, &run(&e, &other, &sc_other), "standard");
        let uscale = standard.iter().map(|r| r.u.amax()).fold(1e-300, f64::max);
        // The runtime's step on each unit's own table: the whole loop too.
        let runtime = |d: &Design, s: &System, sc: &Scenario| {
            let (_, _, t) = loaded_table(s, d);
            let settings = ibt_runtime::control::Settings {
                policy: AlphaPolicy::NearestInner,
                rate: 0.0,
            };
            simulate_runtime(&t, settings, &s.state, &s.input, sc)
                .unwrap_or_else(|err| panic!("{name} runtime: {err}"))
                .0
        };
        same(
            &runtime(&d, &sys, &sc),
            &runtime(&e, &other, &sc_other),
            "runtime step",
        );
        // Extended IBT, plain and smoothed: every step of the trajectory,
        // the same data in both units. (Whole closed loops drift apart
        // faster: the extended governor's optimum is ill-conditioned where
        // its optimal face is a sliver, and 1e-11 differences grow to 1e-6
        // over a hundred steps.)
        for mu in [0.0, DEFAULT_SMOOTHING] {
            let make = |d: &Design, s: &System| {
                OnlineController::new(
                    d.controller_data(s),
                    Mode::Extended,
                    AlphaPolicy::NearestInner,
                )
                .with_smoothing(mu)
            };
            let (ca, cb) = (make(&d, &sys), make(&e, &other));
            let (rows, _) = simulate(&ca, &sys.state, &sys.input, &sc)
                .unwrap_or_else(|err| panic!("{name} extended μ = {mu}: {err}"));
            let mut pred = match sc.virtual0 {
                ibt::sim::scenario::Virtual0::Origin => DVector::zeros(n),
                ibt::sim::scenario::Virtual0::State => sc.x0.clone(),
            };
            let mut gaps = Vec::with_capacity(rows.len());
            for row in &rows {
                let r = &sc.reference[row.k + 1];
                let sa = ca.step(&row.x, &pred, r).unwrap();
                let sb = cb
                    .step(&(&dxi * &row.x), &(&dxi * &pred), &(&dxi * r))
                    .unwrap();
                let scale_x = 1.0 + row.x.amax() + pred.amax();
                let gt = (&sa.xt - &dx * &sb.xt).amax() / scale_x;
                let gu = (&sa.u - &du * &sb.u).amax() / uscale.max(1e-300);
                let ga = (sa.alpha - sb.alpha).abs();
                gaps.push((gt.max(gu).max(ga), row.k));
                pred = sa.xt_next;
            }
            gaps.sort_by(|a, b| a.0.total_cmp(&b.0));
            let typical = gaps[gaps.len() * 9 / 10].0;
            let (worst, at) = *gaps.last().expect("steps");
            println!("{name} extended μ = {mu}: 90th percentile {typical:.1e}, worst {worst:.1e} at k = {at}");
            assert!(
                typical <= EXTENDED_TYPICAL && worst <= EXTENDED_WORST,
                "{name} extended μ = {mu}: 90th percentile {typical:.2e}, worst {worst:.2e} at k = {at} (relative)"
            );
        }
    }
}
