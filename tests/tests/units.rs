//! Trajectories do not depend on units (DESIGN.md §4 "Numbers"): every
//! shipped system with its shipped scenario, written with the states in
//! thousandths (x' = 1000 x) and the inputs in thousands (u' = u / 1000),
//! every weight transformed to match, gives the same trajectories: standard
//! IBT over whole runs to 1e-9 relative, online and with the runtime's step
//! on each unit's own table; extended and smoothed extended IBT
//! step by step, on the same data: online to 1e-9 at every step
//! (`ONLINE_WORST`), the runtime's step to `RUNTIME_TYPICAL` /
//! `RUNTIME_WORST`.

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

/// Agreement of one extended step across units, relative. The online
/// controller, which solves every stage in dimensionless variables, meets
/// the design's 1e-9 at every step (measured, 160 steps of each shipped
/// scenario, `-- --nocapture` prints them: 90th percentiles ≤ 9.8e-13,
/// worst steps ≤ 8.0e-11, the triple integrator without smoothing at
/// k = 65; in raw variables it had been 5.2e-7). The runtime, which also
/// solves in dimensionless variables, is held to `RUNTIME_TYPICAL` in
/// nine steps of ten and `RUNTIME_WORST` at every one (measured: 90th
/// percentiles ≤ 8.8e-12, worst steps ≤ 1.6e-10, the triple integrator
/// without smoothing at k = 18; the bar stays looser because with the
/// triple integrator's earlier `Qg = I` one step, k = 1, was at 6.1e-8 —
/// with the input rows as `Fu ũ ≤ gu` 2.9e-8 at k = 152, in raw variables
/// 5.2e-8 — and the solver has not changed since).
const ONLINE_WORST: f64 = 1e-9;
const RUNTIME_TYPICAL: f64 = 1e-9;
const RUNTIME_WORST: f64 = 1e-7;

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
        // The system file's pre-filter: its projection is in the units too.
        let pre = ibt_tests::prefilter_of(&sys);
        let run = |d: &Design, s: &System, sc: &Scenario| {
            let ctl = OnlineController::new(
                d.controller_data(s),
                Mode::Standard,
                AlphaPolicy::NearestInner,
            )
            .with_prefilter(pre)
            .unwrap();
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
        let (ta, tb) = (loaded_table(&sys, &d).2, loaded_table(&other, &e).2);
        let runtime = |t: &ibt_runtime::Table, s: &System, sc: &Scenario| {
            let settings = ibt_runtime::control::Settings {
                policy: AlphaPolicy::NearestInner,
                rate: 0.0,
                prefilter: pre,
                ..Default::default()
            };
            simulate_runtime(t, settings, &s.state, &s.input, sc)
                .unwrap_or_else(|err| panic!("{name} runtime: {err}"))
                .0
        };
        same(
            &runtime(&ta, &sys, &sc),
            &runtime(&tb, &other, &sc_other),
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
                .with_prefilter(pre)
                .unwrap()
            };
            let (ca, cb) = (make(&d, &sys), make(&e, &other));
            let (rows, _) = simulate(&ca, &sys.state, &sys.input, &sc)
                .unwrap_or_else(|err| panic!("{name} extended μ = {mu}: {err}"));
            let mut pred = match sc.virtual0 {
                ibt::sim::scenario::Virtual0::Origin => DVector::zeros(n),
                ibt::sim::scenario::Virtual0::State => sc.x0.clone(),
            };
            // The runtime's extended step, each unit on its own table.
            let settings = ibt_runtime::control::Settings {
                policy: AlphaPolicy::NearestInner,
                rate: 0.0,
                mode: Mode::Extended,
                smoothing: mu,
                prefilter: pre,
            };
            let runtime = |t| ibt_runtime::control::Controller::new(t, settings, &vec![0.0; n]);
            let (mut ra, mut rb) = (runtime(&ta).unwrap(), runtime(&tb).unwrap());
            let (mut gaps, mut runtime_gaps) = (Vec::new(), Vec::new());
            for row in &rows {
                let r = &sc.reference[row.k + 1];
                let sa = ca.step(&row.x, &pred, r).unwrap();
                let sb = cb
                    .step(&(&dxi * &row.x), &(&dxi * &pred), &(&dxi * r))
                    .unwrap();
                let scale_x = 1.0 + row.x.amax() + pred.amax();
                let gap = |xa: &[f64], xb: &[f64], ua: &[f64], ub: &[f64], aa: f64, ab: f64| {
                    let xb = &dx * DVector::from_column_slice(xb);
                    let ub = &du * DVector::from_column_slice(ub);
                    let gt = (DVector::from_column_slice(xa) - xb).amax() / scale_x;
                    let gu = (DVector::from_column_slice(ua) - ub).amax() / uscale.max(1e-300);
                    gt.max(gu).max((aa - ab).abs())
                };
                let g = gap(
                    sa.xt.as_slice(),
                    sb.xt.as_slice(),
                    sa.u.as_slice(),
                    sb.u.as_slice(),
                    sa.alpha,
                    sb.alpha,
                );
                gaps.push((g, row.k));
                ra.set_virtual_state(pred.as_slice(), None).unwrap();
                rb.set_virtual_state((&dxi * &pred).as_slice(), None)
                    .unwrap();
                let k = row.k;
                let qa = ra
                    .step(row.x.as_slice(), r.as_slice())
                    .unwrap_or_else(|err| {
                        panic!("{name} runtime extended μ = {mu}, k = {k}: {err}")
                    });
                let qb = rb
                    .step((&dxi * &row.x).as_slice(), (&dxi * r).as_slice())
                    .unwrap_or_else(|err| {
                        panic!("{name} runtime extended μ = {mu}, other units, k = {k}: {err}")
                    });
                let g = gap(qa.xt, qb.xt, qa.u, qb.u, qa.alpha, qb.alpha);
                runtime_gaps.push((g, row.k));
                pred = sa.xt_next;
            }
            for (gaps, who) in [(&mut gaps, "online"), (&mut runtime_gaps, "runtime")] {
                gaps.sort_by(|a, b| a.0.total_cmp(&b.0));
                let typical = gaps[gaps.len() * 9 / 10].0;
                let (worst, at) = *gaps.last().expect("steps");
                println!("{name} extended μ = {mu}, {who}: 90th percentile {typical:.1e}, worst {worst:.1e} at k = {at}");
                let (typical_bar, worst_bar) = if who == "online" {
                    (ONLINE_WORST, ONLINE_WORST)
                } else {
                    (RUNTIME_TYPICAL, RUNTIME_WORST)
                };
                assert!(
                    typical <= typical_bar && worst <= worst_bar,
                    "{name} extended μ = {mu}, {who}: 90th percentile {typical:.2e}, worst {worst:.2e} at k = {at} (relative)"
                );
            }
        }
    }
}

/// The explicit law does not depend on units either: every shipped system,
/// states in thousandths and inputs in thousands (and, separately, each
/// coordinate in a unit of its own), gives as many regions, passes the
/// same checks, as many regions after merging those with the same law,
/// and its table — loaded, located and evaluated by the
/// runtime — gives the same `c` and `κ` (transformed) at points all over
/// `Ωv`, to 1e-9 (`κ` relative to `max|gu|`).
#[test]
fn explicit_tables_do_not_depend_on_units() {
    let mut rng = ibt_tests::Rng::new(909);
    for (name, sys) in shipped_systems() {
        let (n, m) = (sys.n(), sys.m());
        let scalings = [
            (
                DVector::from_element(n, 1e-3),
                DVector::from_element(m, 1e3),
            ),
            (
                DVector::from_fn(n, |i, _| 10f64.powi(i as i32 * 2 - 3)),
                DVector::from_fn(m, |j, _| 10f64.powi(2 - j as i32 * 3)),
            ),
        ];
        let d = Design::compute(&sys).unwrap();
        let (ea, _, ta) = loaded_table(&sys, &d);
        assert!(ea.certified(), "{name}: checks fail in its own units");
        let gu = sys.input.g().amax();
        for (sx, su) in &scalings {
            let other = in_other_units(&sys, sx, su);
            let e = Design::compute(&other).unwrap();
            let (eb, _, tb) = loaded_table(&other, &e);
            assert!(eb.certified(), "{name}: checks fail in other units");
            assert_eq!(
                ea.regions.len(),
                eb.regions.len(),
                "{name}: region count depends on units"
            );
            assert_eq!(
                ea.merged, eb.merged,
                "{name}: the count after merging depends on units"
            );
            let (mut ka, mut kb) = (vec![0.0; m], vec![0.0; m]);
            let mut scratch = vec![0.0; 2 * n];
            let (mut worst_c, mut worst_k) = (0.0f64, 0.0f64);
            for k in 0..2000 {
                // Uniform in gauge, a tenth of them on ∂Ωv.
                let t = if k % 10 == 0 { 1.0 } else { rng.uniform() };
                let theta = ibt_tests::point_in_outer(&mut rng, &d, t);
                let theta_b = theta.component_div(sx);
                let (Some(ra), Some(rb)) =
                    (ta.locate(theta.as_slice()), tb.locate(theta_b.as_slice()))
                else {
                    panic!("{name}: θ = {theta} not located in both units");
                };
                let ca = ta.eval(ra, theta.as_slice(), &mut ka, &mut scratch);
                let cb = tb.eval(rb, theta_b.as_slice(), &mut kb, &mut scratch);
                worst_c = worst_c.max((ca - cb).abs());
                for j in 0..m {
                    worst_k = worst_k.max((ka[j] - su[j] * kb[j]).abs() / gu);
                }
            }
            println!("{name} in other units: |Δc| {worst_c:.1e}, |Δκ|/max|gu| {worst_k:.1e}");
            assert!(
                worst_c <= 1e-9 && worst_k <= 1e-9,
                "{name}: |Δc| {worst_c:.2e}, |Δκ| {worst_k:.2e} across units"
            );
        }
    }
}

/// The governor weight's spread (what `ibt` warns about above
/// `QG_SPREAD_WARN`) is the same in any units, `Qg` transformed with them:
/// on every shipped system (none is warned about) and on the double
/// integrator with `Qg = diag(1, 1e-10)`, whose spread is, in closed form,
/// `(1·2.6²)/(1e-10·3²)` (the half extents of `X` are 2.6 and 3), and is.
#[test]
fn the_governor_weight_spread_does_not_depend_on_units() {
    let mut systems: Vec<(System, bool)> = shipped_systems()
        .into_iter()
        .map(|(_, s)| (s, false))
        .collect();
    let (mut far, _) = ibt_tests::shipped("double_integrator");
    far.q_gov = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 1e-10]));
    let exact = 2.6f64.powi(2) / (1e-10 * 3.0f64.powi(2));
    let spread = far.governor_weight_spread().unwrap();
    assert!(
        (spread / exact - 1.0).abs() <= 1e-9,
        "spread {spread:e}, closed form {exact:e}"
    );
    assert!(far.governor_weight_warning().is_some());
    systems.push((far, true));
    for (sys, warned) in &systems {
        let (n, m) = (sys.n(), sys.m());
        let dx = DVector::from_fn(n, |i, _| 10f64.powi(3 - 2 * i as i32));
        let du = DVector::from_fn(m, |j, _| 10f64.powi(-3 + j as i32));
        let other = in_other_units(sys, &dx, &du);
        let (a, b) = (
            sys.governor_weight_spread().unwrap(),
            other.governor_weight_spread().unwrap(),
        );
        assert!(
            (a / b - 1.0).abs() <= 1e-9,
            "{}: spread {a:e}, in other units {b:e}",
            sys.name
        );
        assert_eq!(
            sys.governor_weight_warning().is_some(),
            *warned,
            "{}",
            sys.name
        );
    }
}
