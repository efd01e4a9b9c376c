//! The runtime's control step (its own governor QP — standard, extended,
//! smoothed extended — the α policy, the table's law) against the fully
//! online controller on every shipped scenario, step by step from the same
//! states; and bad input refused with an error, never a panic.

use ibt::online::{AlphaPolicy, Mode, OnlineController};
use ibt::sim::scenario::{Scenario, Virtual0};
use ibt_runtime::control::{Controller, Settings, StepError};
use ibt_tests::{shipped_systems, shipped_table};
use nalgebra::DVector;

/// The runtime's step and the online one must agree to this, relative to
/// `max|gu|` (u, ũ) or absolutely (α, αc): DESIGN.md §4's bar for κ.
const STEP_TOL: f64 = 1e-6;

fn scenarios(name: &str) -> Vec<&'static str> {
    match name {
        "double_integrator" => vec!["paper", "model_inside", "steps", "sinusoid"],
        "four_state" => vec!["four_state"],
        "five_state" => vec!["five_state"],
        "quadruple_tank" => vec!["quadruple_tank"],
        "triple_integrator" => vec!["triple_integrator"],
        "two_input" => vec!["two_input"],
        "unstable" => vec!["unstable"],
        "double_integrator_setpoints" => vec!["double_integrator_setpoints"],
        other => panic!("no scenario listed for {other}"),
    }
}

/// The governors compared: standard IBT, extended IBT (11) with its
/// tie-break (μ = 0), and smoothed extended IBT at the default μ.
const GOVERNORS: [(Mode, f64); 3] = [
    (Mode::Standard, 0.0),
    (Mode::Extended, 0.0),
    (Mode::Extended, ibt::online::DEFAULT_SMOOTHING),
];

#[test]
fn runtime_step_is_the_online_step_on_every_shipped_scenario() {
    for (name, _) in shipped_systems() {
        let (sys, d, t) = shipped_table(&name);
        for file in scenarios(&name) {
            let path = ibt_tests::data_dir().join(format!("scenarios/{file}.toml"));
            let sc = Scenario::from_file(&path, &sys.a, &sys.b).unwrap();
            // Three starts: the scenario's; x̃ = 0 (with x̃ = x the error
            // stays zero in standard IBT and the law is never used); and a
            // state near a vertex of Ωv with x̃ = 0, the whole state an
            // error for the law to regulate (the shipped scenarios of the
            // bigger systems start at the origin).
            let vertex = &d.outer_vertices.vertices[0] * 0.9;
            let starts = [
                (sc.x0.clone(), sc.virtual0),
                (sc.x0.clone(), Virtual0::Origin),
                (vertex, Virtual0::Origin),
            ];
            for (mode, mu) in GOVERNORS {
                for (policy, start) in AlphaPolicy::ALL
                    .into_iter()
                    .flat_map(|p| starts.clone().map(|s| (p, s)))
                {
                    // The triple integrator's online extended governor takes
                    // ~20 ms a step: its standard policy only.
                    if mode == Mode::Extended
                        && name == "triple_integrator"
                        && (policy != AlphaPolicy::NearestInner || start.1 != sc.virtual0)
                    {
                        continue;
                    }
                    step_by_step(&name, file, &sys, &d, &t, &sc, (mode, mu, policy), start);
                }
            }
        }
    }
}

/// The runtime's step against the online one from the same states along
/// the online run of `sc` from `start`.
#[allow(clippy::too_many_arguments)]
fn step_by_step(
    name: &str,
    file: &str,
    sys: &ibt::system::System,
    d: &ibt::sets::design::Design,
    t: &ibt_runtime::Table,
    sc: &Scenario,
    (mode, mu, policy): (Mode, f64, AlphaPolicy),
    (x0, start): (DVector<f64>, Virtual0),
) {
    let gu = sys.input.g().amax();
    let pre = ibt_tests::prefilter_of(sys);
    let online = OnlineController::new(d.controller_data(sys), mode, policy)
        .with_rate(2.0)
        .with_smoothing(mu)
        .with_prefilter(pre)
        .unwrap();
    let xt0 = match start {
        Virtual0::Origin => DVector::zeros(sys.n()),
        Virtual0::State => x0.clone(),
    };
    let settings = Settings {
        policy,
        rate: 2.0,
        mode,
        smoothing: mu,
        prefilter: pre,
    };
    let mut runtime = Controller::new(t, settings, xt0.as_slice()).unwrap();
    let (mut x, mut xt) = (x0.clone(), xt0);
    let mut prev: Option<DVector<f64>> = None;
    let (mut worst, mut regulated) = (0.0f64, 0);
    let amax = |a: &DVector<f64>, b: &[f64]| {
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()))
    };
    let what = format!("{name} {file} {} μ={mu} {policy:?}", mode.name());
    for k in 0..sc.steps {
        let r = &sc.reference[k + 1];
        let so = online.step_after(&x, &xt, r, prev.as_ref()).unwrap();
        let sr = runtime
            .step(x.as_slice(), r.as_slice())
            .unwrap_or_else(|e| panic!("{what} step {k}: runtime refused: {e}"));
        let diff = (amax(&so.u, sr.u) / gu)
            .max(amax(&so.ut, sr.ut) / gu)
            .max((so.alpha - sr.alpha).abs())
            // c·α, not c: where α is at round-off (x̃ within 1e-11 of x,
            // as the extended governor makes it), θ = ε/α is noise and so
            // is c, but their product is what the input sees.
            .max((so.c * so.alpha - sr.c * sr.alpha).abs());
        worst = worst.max(diff);
        regulated += usize::from(sr.region.is_some());
        assert!(
            diff <= STEP_TOL,
            "{what} step {k}: u {} vs {:?}, ũ {} vs {:?}, α {} vs {}, c {} vs {}",
            so.u,
            sr.u,
            so.ut,
            sr.ut,
            so.alpha,
            sr.alpha,
            so.c,
            sr.c
        );
        // Both from the same state: the runtime's virtual states (the one
        // used, chosen by the extended governor, and the next) must be the
        // online ones.
        // In units of Ωv (max|Fv Δx̃|), the same in any coordinates.
        let outer = &t.data.outer;
        let dxt = outer
            .distance(so.xt.as_slice(), sr.xt)
            .max(outer.distance(so.xt_next.as_slice(), sr.xt_next));
        assert!(dxt <= STEP_TOL, "{what} step {k}: x̃ {dxt:.1e}");
        x = &sys.a * &x + &sys.b * &so.u;
        xt = so.xt_next;
        prev = Some(so.ut);
        // Keep the runtime on the online virtual state, so that round-off
        // does not accumulate into a different run.
        runtime
            .set_virtual_state(xt.as_slice(), prev.as_ref().map(|p| p.as_slice()))
            .unwrap();
    }
    println!(
        "{what} from {:?} ({start:?}): {} steps, {regulated} through the table, worst difference {worst:.1e}",
        x0.as_slice(),
        sc.steps
    );
    if start == Virtual0::Origin && x0.amax() > 0.0 && mode == Mode::Standard {
        assert!(regulated > 0, "{what}: the law was never used");
    }
}

/// four_state with the governor weighing the position only (`Qg = e1 e1'`),
/// its sets and its loaded table.
fn four_state_position_weight() -> (
    ibt::system::System,
    ibt::sets::design::Design,
    ibt_runtime::Table,
) {
    let (mut sys, _) = ibt_tests::shipped("four_state");
    let mut q = nalgebra::DMatrix::zeros(4, 4);
    q[(0, 0)] = 1.0;
    sys.q_gov = q;
    let d = ibt::sets::design::Design::compute(&sys).unwrap();
    let (_, _, t) = ibt_tests::loaded_table(&sys, &d);
    (sys, d, t)
}

/// A semi-definite governor weight (`Qg = e1 e1'` on four_state, the
/// README's set-point advice): the extended governor's third stage, the
/// `‖Fv(x̃ − x̃_pred)‖` norm, runs in both controllers, and the runtime's
/// step is the online one from the same states, with each governor.
#[test]
fn runtime_step_with_a_semidefinite_governor_weight() {
    let (sys, d, t) = four_state_position_weight();
    let path = ibt_tests::data_dir().join("scenarios/four_state.toml");
    let sc = Scenario::from_file(&path, &sys.a, &sys.b).unwrap();
    let vertex = &d.outer_vertices.vertices[0] * 0.9;
    for (mode, mu) in GOVERNORS {
        for start in [
            (sc.x0.clone(), sc.virtual0),
            (vertex.clone(), Virtual0::Origin),
        ] {
            step_by_step(
                "four_state Qg = e1e1'",
                "four_state",
                &sys,
                &d,
                &t,
                &sc,
                (mode, mu, AlphaPolicy::NearestInner),
                start,
            );
        }
    }
}

/// The runtime alone, closed loop, with the semi-definite weight: 100
/// random scenarios (starts all over `Ωv`, references far outside X),
/// extended IBT with and without smoothing, every policy. Every step
/// succeeds and the closed-loop properties hold. (Run 26 once stopped at
/// k = 120: a stage's proximal iteration slid along a face at a constant
/// 6.7e-4 an iteration and hit its cap of 200; the centre is now pushed on
/// along such a slide.)
#[test]
fn runtime_extended_with_a_semidefinite_weight_never_refuses() {
    let (sys, d, t) = four_state_position_weight();
    for run in 0..100 {
        let mut rng = ibt_tests::Rng::new((4u64 << 32) + run as u64);
        let sc = ibt_tests::random_scenario(&mut rng, &d, run, 200);
        let settings = ibt_runtime::control::Settings {
            policy: AlphaPolicy::ALL[run % 3],
            rate: 0.0,
            mode: Mode::Extended,
            smoothing: if run % 2 == 1 {
                ibt::online::DEFAULT_SMOOTHING
            } else {
                0.0
            },
            prefilter: ibt_tests::random_prefilter(run / 6),
        };
        let what = format!("four_state Qg = e1e1' runtime run {run} ({settings:?})");
        let (_, s) =
            ibt::sim::simulate::simulate_runtime(&t, settings, &sys.state, &sys.input, &sc)
                .unwrap_or_else(|e| panic!("{what}: {e}"));
        ibt_tests::assert_within(&what, &s, 1e-9);
    }
}

/// Whole trajectories must agree to this: `x` in units of `Ωv`
/// (`max|Fv Δx|`, the same in any coordinates), `u` relative to `max|gu|`
/// (issue 10's bar).
const TRAJECTORY_TOL: f64 = 1e-6;

/// The runtime on its own, closed loop, against the online controller on
/// its own — each trajectory from its own decisions — on every shipped
/// scenario with each governor, over the whole horizon.
///
/// One exception, measured and bounded rather than hidden: extended IBT
/// (11) without smoothing on `paper.toml`. From k = 124 the state rides the
/// constraint x1 = 2.6 while the reference lies outside X, and there
/// nothing contracts: the per-step differences (≤ 5e-10 in ũ, the two
/// governors' round-off on a face nearly parallel to ũ) grow steadily,
/// past the bar at k = 342 and to 6.2e-6 by the end: with α down to 1e-15
/// there, the step's u moves 75–100 times as far as the state it is given
/// (k = 245: states 1.7e-8 apart, inputs 2.0e-6). The smoothed governor
/// (the default) and standard IBT stay within the bar on the same scenario
/// (5.8e-10 and 3.2e-15).
#[test]
fn runtime_trajectories_are_the_online_ones() {
    for (name, _) in shipped_systems() {
        let (sys, d, t) = shipped_table(&name);
        let gu = sys.input.g().amax();
        for file in scenarios(&name) {
            let path = ibt_tests::data_dir().join(format!("scenarios/{file}.toml"));
            let sc = Scenario::from_file(&path, &sys.a, &sys.b).unwrap();
            for (mode, mu) in GOVERNORS {
                let policy = AlphaPolicy::NearestInner;
                let rate = ibt::online::DEFAULT_RATE;
                let pre = ibt_tests::prefilter_of(&sys);
                let online = OnlineController::new(d.controller_data(&sys), mode, policy)
                    .with_rate(rate)
                    .with_smoothing(mu)
                    .with_prefilter(pre)
                    .unwrap();
                let what = format!("{name} {file} {} μ={mu}", mode.name());
                let (a, _) = ibt::sim::simulate::simulate(&online, &sys.state, &sys.input, &sc)
                    .unwrap_or_else(|e| panic!("{what} online: {e}"));
                let settings = Settings {
                    policy,
                    rate,
                    mode,
                    smoothing: mu,
                    prefilter: pre,
                };
                let (b, _) =
                    ibt::sim::simulate::simulate_runtime(&t, settings, &sys.state, &sys.input, &sc)
                        .unwrap_or_else(|e| panic!("{what} runtime: {e}"));
                assert_eq!(a.len(), b.len(), "{what}");
                let outer = &t.data.outer;
                let gaps: Vec<f64> = a
                    .iter()
                    .zip(&b)
                    .map(|(p, q)| {
                        let dx = outer.distance(p.x.as_slice(), q.x.as_slice());
                        dx.max((&p.u - &q.u).amax() / gu)
                    })
                    .collect();
                let worst = gaps.iter().copied().fold(0.0, f64::max);
                let within = gaps
                    .iter()
                    .position(|&g| g > TRAJECTORY_TOL)
                    .unwrap_or(gaps.len());
                println!("{what}: worst difference {worst:.1e}, within {TRAJECTORY_TOL:.0e} for {within} of {} steps", gaps.len());
                let exception = (name.as_str(), file, mode, mu)
                    == ("double_integrator", "paper", Mode::Extended, 0.0);
                if exception {
                    assert!(within >= 200, "{what}: left the online run at k = {within}");
                } else {
                    assert!(
                        within == gaps.len(),
                        "{what}: left the online run at k = {within} (worst {worst:.1e})"
                    );
                }
            }
        }
    }
}

/// The random closed-loop scenarios of the online controller (starts all
/// over Ωv, references jumping far outside X, all policies, with and
/// without the rate term) with the runtime's step: at every step u ∈ U,
/// x ∈ X, x − x̃ ∈ αΩv, every step feasible (Propositions III.1–III.4), to
/// DESIGN.md's 1e-9.
#[test]
fn runtime_closed_loop_properties_on_random_scenarios() {
    for (name, _) in shipped_systems() {
        let (sys, d, t) = shipped_table(&name);
        // DESIGN.md's 1e-9, on every shipped system.
        let tol = 1e-9;
        let (viol, excess) = ibt_tests::runtime_closed_loop(&name, &sys, &d, &t, 60, 200, tol);
        println!("{name}: 60 random runs × 200 steps, worst violation {viol:.1e}, error excess {excess:.1e}");
    }
}

/// The extended governor builds each configuration's stages (their rows,
/// directions and factored proximal Hessians) at its first solve with a
/// given `ν`, `μ` and rate term, and reuses them. One governor switching
/// among configurations at random must answer every call as a fresh
/// governor does: a stale plan (another `ν`'s rate rows, another `μ`'s
/// stages) moves `ũ` far beyond round-off, as the check that some calls'
/// configurations matter shows.
#[test]
fn the_extended_governor_follows_its_settings_from_call_to_call() {
    use ibt_runtime::governor::ExtendedGovernor;
    let configs = [
        (0.0, 0.0, false),
        (2.0, 0.0, true),
        (0.5, 0.0, true),
        (2.0, 1.0, true),
        (2.0, 1.0, false),
        (0.5, 3.0, true),
    ];
    for name in [
        "double_integrator",
        "two_input",
        "four_state",
        "triple_integrator",
    ] {
        let (sys, d, t) = shipped_table(name);
        let data = &t.data;
        let size = ibt::sim::simulate::half_extents(&sys.input);
        let mut shared = ExtendedGovernor::new(data);
        let mut rng = ibt_tests::Rng::new(5);
        let (mut worst, mut mattered) = (0.0f64, 0);
        for call in 0..120 {
            let which = rng.below(configs.len());
            let (rate, mu, with_prev) = configs[which];
            let t1 = 0.95 * rng.uniform();
            let x = ibt_tests::point_in_outer(&mut rng, &d, t1);
            let t2 = 0.5 * rng.uniform();
            let pred = ibt_tests::point_in_outer(&mut rng, &d, t2);
            let r = rng.vector(sys.n()) * 3.0;
            let prev = rng.vector(sys.m()).component_mul(&size);
            let (x, pred, r) = (x.as_slice(), pred.as_slice(), r.as_slice());
            let solve = |gov: &mut ExtendedGovernor, (rate, mu, with_prev): (f64, f64, bool)| {
                let prev = with_prev.then_some(prev.as_slice());
                gov.solve(data, x, pred, r, prev, rate, mu)
                    .unwrap_or_else(|e| panic!("{name} call {call}: {e}"));
            };
            solve(&mut shared, configs[which]);
            let mut fresh = ExtendedGovernor::new(data);
            solve(&mut fresh, (rate, mu, with_prev));
            let du = |a: &[f64], b: &[f64]| {
                (0..a.len())
                    .map(|j| (a[j] - b[j]).abs() / size[j])
                    .fold(0.0, f64::max)
            };
            let dx = |a: &[f64], b: &[f64]| {
                let e = DVector::from_iterator(a.len(), (0..a.len()).map(|j| a[j] - b[j]));
                (d.outer.f() * e).amax()
            };
            worst = worst
                .max(du(shared.virtual_input(), fresh.virtual_input()))
                .max(dx(shared.virtual_state(), fresh.virtual_state()));
            // The same call in the next configuration: does it matter?
            let mut other = ExtendedGovernor::new(data);
            solve(&mut other, configs[(which + 1) % configs.len()]);
            if du(other.virtual_input(), fresh.virtual_input()) > 1e-3 {
                mattered += 1;
            }
        }
        println!("{name}: shared vs fresh governor, worst {worst:.1e}; {mattered} of 120 calls differ by configuration");
        assert!(
            worst <= 1e-9,
            "{name}: a shared governor's answer differs from a fresh one's by {worst:e}"
        );
        assert!(
            mattered >= 30,
            "{name}: the configurations barely matter ({mattered} of 120)"
        );
    }
}

/// The extended governor refuses inputs of the wrong length and data of
/// another shape than its workspace's, with an error; the extended
/// controller refuses non-finite input as the standard one does.
#[test]
fn extended_governor_refuses_bad_input() {
    use ibt_runtime::governor::ExtendedGovernor;
    let (_, _, t) = shipped_table("double_integrator");
    let (_, _, other) = shipped_table("four_state");
    let d = &t.data;
    let mut gov = ExtendedGovernor::new(d);
    let z = [0.0, 0.0];
    assert_eq!(
        gov.solve(d, &[0.0], &z, &z, None, 0.0, 0.0),
        Err(StepError::Length("state"))
    );
    assert_eq!(
        gov.solve(d, &z, &z, &z, Some(&[0.0, 0.0]), 1.0, 0.0),
        Err(StepError::Length("previous virtual input"))
    );
    assert_eq!(
        gov.solve(&other.data, &z, &z, &z, None, 0.0, 0.0),
        Err(StepError::Length("controller data"))
    );
    assert!(gov.solve(d, &z, &z, &z, None, 0.0, 0.0).is_ok());
    let settings = Settings {
        mode: Mode::Extended,
        ..Settings::default()
    };
    let mut c = Controller::new(&t, settings, &z).unwrap();
    assert_eq!(
        c.step(&[f64::NAN, 0.0], &z).unwrap_err(),
        StepError::NonFinite("state")
    );
    assert!(c.step(&[1.0, 0.0], &z).is_ok());
}

#[test]
fn runtime_step_refuses_bad_input() {
    let (_, _, t) = shipped_table("double_integrator");
    let mut c = Controller::new(&t, Settings::default(), &[0.0, 0.0]).unwrap();
    assert_eq!(
        c.step(&[0.0], &[0.0, 0.0]).unwrap_err(),
        StepError::Length("state")
    );
    assert_eq!(
        c.step(&[f64::NAN, 0.0], &[0.0, 0.0]).unwrap_err(),
        StepError::NonFinite("state")
    );
    assert_eq!(
        c.step(&[0.0, 0.0], &[f64::INFINITY, 0.0]).unwrap_err(),
        StepError::NonFinite("reference")
    );
    assert!(matches!(
        c.step(&[50.0, 0.0], &[0.0, 0.0]),
        Err(StepError::OutsideOuter { .. })
    ));
    // After the refusals the controller is as it was.
    assert_eq!(c.virtual_state(), &[0.0, 0.0]);
    // A refusal after the governor (a point in no region of a table cut
    // down to one region) leaves the virtual state and the rate term's
    // ũ_prev as they were: the next step is that of a controller that
    // never met the refusal.
    let mut holed = t.clone();
    holed.tree.candidates.iter_mut().for_each(|k| *k = 0);
    holed.regions.truncate(1);
    let (mut hit, mut clean) = (
        Controller::new(&holed, Settings::default(), &[0.0, 0.0]).unwrap(),
        Controller::new(&holed, Settings::default(), &[0.0, 0.0]).unwrap(),
    );
    // x = x̃: α = 0, no point location; both then have a ũ_prev.
    let r = [1.0, 0.0];
    hit.step(&[0.0, 0.0], &r).unwrap();
    clean.step(&[0.0, 0.0], &r).unwrap();
    let refused = hit.step(&[2.0, -0.5], &r);
    assert_eq!(refused.unwrap_err(), StepError::NotInTable);
    assert_eq!(hit.virtual_state(), clean.virtual_state());
    let xt = clean.virtual_state().to_vec();
    let a = hit.step(&xt, &r).unwrap().u.to_vec();
    let b = clean.step(&xt, &r).unwrap().u.to_vec();
    assert_eq!(a, b, "the refused step left its ũ behind");
    assert!(c.step(&[1.0, 0.0], &[0.0, 0.0]).is_ok());
    assert!(Controller::new(&t, Settings::default(), &[0.0]).is_err());
    assert!(Controller::new(
        &t,
        Settings {
            rate: -1.0,
            ..Settings::default()
        },
        &[0.0, 0.0]
    )
    .is_err());
}

/// The lexicographic optimum of the extended governor's stages computed
/// here with none of the rows of (11), independently of the runtime: in
/// `z = (x̃, ũ)`, stage 1 `‖A x̃ + B ũ − r‖²_Qg`, plus
/// `ν‖B(ũ − ũ_prev)‖²_Qg` with the rate term and `μ‖x̃ − x̃_pred‖²_Qg` when
/// smoothed, then, when `μ = 0`, `‖x̃ − x̃_pred‖²_Qg` over the first
/// stage's optimal set, by pseudo-inverses and null spaces (SVD).
/// `Qg ≻ 0`.
fn free_optimum_by_svd(
    sys: &ibt::system::System,
    (x_pred, r, prev): (&DVector<f64>, &DVector<f64>, Option<&DVector<f64>>),
    (rate, mu): (f64, f64),
) -> DVector<f64> {
    use nalgebra::DMatrix;
    let (n, m) = (sys.a.nrows(), sys.b.ncols());
    let l = sys
        .q_gov
        .clone()
        .cholesky()
        .expect("Qg ≻ 0")
        .l()
        .transpose();
    let (mut rows, mut targets) = (Vec::new(), Vec::new());
    let push = |rows: &mut Vec<DMatrix<f64>>, t: &mut Vec<DVector<f64>>, x, u, target| {
        let mut row = DMatrix::zeros(n, n + m);
        row.view_mut((0, 0), (n, n)).copy_from(&(&l * x));
        row.view_mut((0, n), (n, m)).copy_from(&(&l * u));
        rows.push(row);
        t.push(&l * target);
    };
    push(
        &mut rows,
        &mut targets,
        sys.a.clone(),
        sys.b.clone(),
        r.clone(),
    );
    if let Some(p) = prev {
        let s = rate.sqrt();
        push(
            &mut rows,
            &mut targets,
            DMatrix::zeros(n, n),
            &sys.b * s,
            &sys.b * p * s,
        );
    }
    let nearest = |w: f64| (DMatrix::identity(n, n) * w.sqrt(), x_pred * w.sqrt());
    let stack = |rows: &[DMatrix<f64>], t: &[DVector<f64>]| {
        let k = rows.iter().map(|r| r.nrows()).sum();
        let mut m1 = DMatrix::zeros(k, n + m);
        let mut t1 = DVector::zeros(k);
        let mut at = 0;
        for (row, ti) in rows.iter().zip(t) {
            m1.view_mut((at, 0), (row.nrows(), n + m)).copy_from(row);
            t1.rows_mut(at, row.nrows()).copy_from(ti);
            at += row.nrows();
        }
        (m1, t1)
    };
    let pinv = |a: &DMatrix<f64>| a.clone().pseudo_inverse(1e-12 * a.norm()).unwrap();
    if mu > 0.0 {
        let (x, t) = nearest(mu);
        push(&mut rows, &mut targets, x, DMatrix::zeros(n, m), t);
        let (m1, t1) = stack(&rows, &targets);
        return pinv(&m1) * t1;
    }
    let (m1, t1) = stack(&rows, &targets);
    let z1 = pinv(&m1) * &t1;
    // The null space of M1: the right singular vectors past its rank (of
    // M1 padded with zero rows: nalgebra's SVD is thin).
    let padded = m1.clone().resize_vertically(m1.nrows().max(n + m), 0.0);
    let svd = padded.svd(false, true);
    let vt = svd.v_t.unwrap();
    let rank = svd
        .singular_values
        .iter()
        .filter(|&&s| s > 1e-12 * m1.norm())
        .count();
    if rank == n + m {
        return z1;
    }
    let null = vt.rows(rank, n + m - rank).transpose();
    let (x, t2) = nearest(1.0);
    let mut m2 = DMatrix::zeros(n, n + m);
    m2.view_mut((0, 0), (n, n)).copy_from(&(&l * x));
    let t2 = &l * t2;
    let y = pinv(&(&m2 * &null)) * (t2 - &m2 * &z1);
    z1 + null * y
}

/// The extended governor takes the optimum of its stages without the rows
/// of (11) (the free optimum, a precomputed linear map of `r`, `x̃_pred`
/// and `ũ_prev`) whenever some `α` makes those rows hold there, and runs
/// the stages otherwise. On shipped and random systems, over every
/// configuration (`μ`, the rate term), random states, predictions and
/// references near and far: whenever it is taken, the answer is the free
/// optimum computed independently (SVD, [`free_optimum_by_svd`]), it
/// satisfies the rows (an `α` in `[γ_Ωv(x − x̃), α_hi]`), and a governor
/// that always runs the stages gives the same `(x̃, ũ)`; whenever it is
/// declined, the independent free optimum indeed violates the rows for
/// every `α`. Both cases occur on every system.
#[test]
fn the_extended_governor_takes_the_free_optimum_exactly_when_it_is_feasible() {
    use ibt_runtime::governor::ExtendedGovernor;
    let configs = [
        (0.0, 0.0, false),
        (2.0, 0.0, true),
        (0.5, 1.0, true),
        (0.0, 3.0, false),
    ];
    let mut systems: Vec<(String, ibt::system::System, ibt::sets::design::Design)> = [
        "double_integrator",
        "two_input",
        "four_state",
        "triple_integrator",
        "unstable",
    ]
    .iter()
    .map(|name| {
        let (sys, d) = ibt_tests::shipped(name);
        (name.to_string(), sys, d)
    })
    .collect();
    let mut rng = ibt_tests::Rng::new(77);
    for (n, m) in [(2, 1), (3, 2), (3, 1), (4, 2)] {
        loop {
            let text = ibt_tests::random_system_toml(&mut rng, n, m);
            let Ok(sys) = ibt::system::System::from_toml(&text, "random") else {
                continue;
            };
            let d =
                ibt::sets::design::Design::compute(&sys).unwrap_or_else(|e| panic!("{text}\n{e}"));
            systems.push((format!("random {n}x{m}"), sys, d));
            break;
        }
    }
    for (name, sys, d) in &systems {
        let data = d.controller_data(sys);
        let size = ibt::sim::simulate::half_extents(&sys.input);
        let mut free = ExtendedGovernor::new(&data);
        let mut staged = ExtendedGovernor::new(&data);
        staged.set_free_path(false);
        let gauge = |y: &DVector<f64>| {
            let f = d.outer.f() * y;
            (0..f.len())
                .map(|i| f[i] / d.outer.g()[i])
                .fold(0.0, f64::max)
        };
        let (fu, gu) = (sys.input.f(), sys.input.g());
        let (mut taken, mut declined, mut worst) = ([0; 4], 0, 0.0f64);
        for call in 0..400 {
            let (rate, mu, with_prev) = configs[call % configs.len()];
            let t = 0.6 * rng.uniform();
            let pred = ibt_tests::point_in_outer(&mut rng, d, t);
            let t = 0.3 * rng.uniform();
            let x = &pred + ibt_tests::point_in_outer(&mut rng, d, t);
            // References from next to the prediction to far outside X.
            let far = [0.05, 0.5, 3.0][call % 3];
            let t = far * rng.uniform();
            let r = &pred + ibt_tests::point_in_outer(&mut rng, d, t);
            let prev = rng.vector(sys.b.ncols()).component_mul(&size) * 0.8;
            let prev = with_prev.then_some(&prev);
            let args = (x.as_slice(), pred.as_slice(), r.as_slice());
            let p = prev.map(|p| p.as_slice());
            let (x_, pred_, r_) = args;
            free.solve(&data, x_, pred_, r_, p, rate, mu)
                .unwrap_or_else(|e| panic!("{name} call {call}: {e}"));
            staged
                .solve(&data, x_, pred_, r_, p, rate, mu)
                .unwrap_or_else(|e| panic!("{name} call {call}, staged: {e}"));
            let expect = free_optimum_by_svd(sys, (&pred, &r, prev), (rate, mu));
            let n = sys.a.nrows();
            let (xt, ut) = (
                expect.rows(0, n).into_owned(),
                expect.rows(n, sys.b.ncols()).into_owned(),
            );
            let lo = gauge(&(&x - &xt));
            let input = (fu * &ut).component_div(gu).max().max(0.0);
            let hi = 1.0
                - gauge(&xt)
                    .max(input)
                    .max(gauge(&(&sys.a * &xt + &sys.b * &ut)));
            // x̃ in gauge units, each ũ_j relative to U's extent.
            let differ = |xa: &[f64], ua: &[f64], xb: &DVector<f64>, ub: &DVector<f64>| {
                let dx = gauge(&(DVector::from_column_slice(xa) - xb))
                    .max(gauge(&(xb - DVector::from_column_slice(xa))));
                let du = (DVector::from_column_slice(ua) - ub)
                    .component_div(&size)
                    .amax();
                dx.max(du)
            };
            let sx = DVector::from_column_slice(staged.virtual_state());
            let su = DVector::from_column_slice(staged.virtual_input());
            let vs_staged = differ(free.virtual_state(), free.virtual_input(), &sx, &su);
            assert!(
                vs_staged <= 1e-9,
                "{name} call {call}: free path and stages differ by {vs_staged:.2e} (taken: {})",
                free.took_free_path()
            );
            worst = worst.max(vs_staged);
            if free.took_free_path() {
                taken[call % configs.len()] += 1;
                let vs_svd = differ(free.virtual_state(), free.virtual_input(), &xt, &ut);
                assert!(
                    vs_svd <= 1e-9,
                    "{name} call {call}: not the free optimum ({vs_svd:.2e})"
                );
                assert!(
                    lo <= hi + 1e-9,
                    "{name} call {call}: taken where infeasible ({lo} > {hi})"
                );
            } else {
                declined += 1;
                assert!(
                    lo > hi - 1e-9,
                    "{name} call {call}: declined where feasible ({lo} ≤ {hi})"
                );
            }
        }
        println!("{name}: free optimum taken {taken:?} (by configuration), declined {declined} of 400; free vs staged worst {worst:.1e}");
        assert!(
            taken.iter().all(|&t| t >= 5) && declined >= 30,
            "{name}: taken {taken:?}, declined {declined}"
        );
    }
}

/// A table that is not certified — one of the generator's checks failed
/// when it was written, or it records none — is refused by
/// `Controller::new` in every mode, with its own error; the same table
/// with its checks passing is accepted.
#[test]
fn the_controller_refuses_a_table_that_is_not_certified() {
    use ibt_runtime::control::Mode;
    let (_, _, t) = shipped_table("double_integrator");
    assert_eq!(t.failed_check(), None);
    let mut failed = t.clone();
    failed.checks[2].ok = false;
    assert_eq!(failed.failed_check(), Some(t.checks[2].name.as_str()));
    let mut none = t.clone();
    none.checks.clear();
    assert!(none.failed_check().is_some());
    for mode in [Mode::Standard, Mode::Extended] {
        let settings = Settings {
            mode,
            ..Settings::default()
        };
        let z = [0.0, 0.0];
        assert!(Controller::new(&t, settings, &z).is_ok());
        for bad in [&failed, &none] {
            assert_eq!(
                Controller::new(bad, settings, &z).err(),
                Some(StepError::NotCertified)
            );
        }
    }
}
