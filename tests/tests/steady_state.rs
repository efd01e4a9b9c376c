//! The reference pre-filter (issue 8 item 5): the admissible steady state
//! nearest a reference in the `Qg` norm, as the runtime
//! (`ibt_runtime::steady_state`, its own QP on a basis of the steady
//! states) and the online controller (the same reduced problem, clarabel
//! and our exact method) compute it, against clarabel on the problem as
//! stated, in `(xs, us)` with its equality — on every shipped system, a
//! semi-definite weight, random systems, and in other units.

use ibt::online::{AlphaPolicy, Mode, OnlineController, Prefilter};
use ibt::sets::design::Design;
use ibt::system::System;
use ibt_runtime::control::{Controller, Settings, StepError};
use ibt_runtime::steady_state::{SteadyStateError, SteadyStates};
use ibt_tests::{in_other_units, shipped_systems, steady_state_by_clarabel, Rng};
use nalgebra::{DMatrix, DVector};

/// Agreement with the independent solve, relative to X's half extents:
/// clarabel's accuracy (its tolerances are 1e-10, and it is polished).
const AGREE_TOL: f64 = 1e-8;
/// The projection of an admissible steady state is itself, to round-off.
const FIXED_TOL: f64 = 1e-12;

/// References per system: half within reach, half far outside X.
const REFERENCES: usize = 200;

/// Runtime, online and clarabel agree on `REFERENCES` references; the
/// answer is an admissible steady state; an admissible steady state is its
/// own projection. Returns the worst difference.
fn check_system(name: &str, sys: &System, rng: &mut Rng) -> f64 {
    let d = Design::compute(sys).unwrap_or_else(|e| panic!("{name}: {e}"));
    let data = d.controller_data(sys);
    let mut runtime = SteadyStates::new(&data).unwrap_or_else(|e| panic!("{name}: {e}"));
    let online = OnlineController::new(data.clone(), Mode::Standard, AlphaPolicy::NearestInner)
        .with_prefilter(Prefilter::SteadyState)
        .unwrap();
    let half = ibt::sim::simulate::half_extents(&sys.state);
    let n = sys.n();
    let mut worst = 0.0f64;
    for k in 0..REFERENCES {
        let spread = if k % 2 == 0 { 0.5 } else { 4.0 };
        let r = rng.vector(n).component_mul(&half) * spread;
        let (xs, us) = steady_state_by_clarabel(sys, &d, &r);
        let ours = DVector::from_column_slice(runtime.project(r.as_slice()).unwrap());
        let theirs = online.aimed_reference(&r).unwrap();
        for (who, x) in [("runtime", &ours), ("online", &theirs)] {
            let gap = (x - &xs).component_div(&half).amax();
            worst = worst.max(gap);
            assert!(
                gap <= AGREE_TOL,
                "{name} reference {k} = {r}: {who} {x} vs clarabel {xs} ({gap:.1e} of X)"
            );
        }
        // In Ωv, and a steady state: (I − A) xs ∈ range B, with the input
        // clarabel found (unique: B has full column rank).
        assert!(
            d.outer.relative_violation(&ours) <= FIXED_TOL,
            "{name}: outside Ωv"
        );
        let residual = (&ours - &sys.a * &ours - &sys.b * &us).component_div(&half);
        assert!(residual.amax() <= AGREE_TOL, "{name}: not a steady state");
        // An admissible steady state is its own projection: xs itself,
        // and a point between it and the origin (S is convex, 0 ∈ S).
        for target in [&ours, &(&ours * 0.5)] {
            let again = DVector::from_column_slice(runtime.project(target.as_slice()).unwrap());
            let moved = (&again - target).component_div(&half).amax();
            assert!(
                moved <= FIXED_TOL,
                "{name}: the projection moved the admissible steady state {target} by {moved:.1e}"
            );
        }
    }
    worst
}

#[test]
fn the_projection_is_the_nearest_admissible_steady_state() {
    let mut rng = Rng::new(4040);
    for (name, sys) in shipped_systems() {
        let worst = check_system(&name, &sys, &mut rng);
        println!("{name}: worst difference from clarabel {worst:.1e} of X");
    }
    // A semi-definite weight that sees the steady states: four_state with
    // Qg = e1 e1' (its steady states are (x1, 0, 0, 0)).
    let (mut sys, _) = ibt_tests::shipped("four_state");
    sys.q_gov = DMatrix::from_fn(4, 4, |i, j| if i == 0 && j == 0 { 1.0 } else { 0.0 });
    check_system("four_state Qg = e1e1'", &sys, &mut rng);
    // Random systems (steady states (I − A)⁻¹ B us, a basis of m columns)
    // with random governor weights.
    for (n, m, seed) in [(2, 1, 1u64), (3, 2, 2), (4, 2, 3), (3, 1, 4)] {
        let mut rng_sys = Rng::new(7000 + seed);
        let text = ibt_tests::random_system_toml(&mut rng_sys, n, m);
        let mut sys = System::from_toml(&text, "random").unwrap();
        let l = DMatrix::from_fn(n, n, |_, _| rng_sys.normal());
        sys.q_gov = &l * l.transpose() + DMatrix::identity(n, n) * 0.1;
        check_system(&format!("random n = {n}, m = {m}"), &sys, &mut rng);
    }
}

/// The same projection in any units: states in thousandths, inputs in
/// thousands, every weight transformed.
#[test]
fn the_projection_does_not_depend_on_units() {
    let mut rng = Rng::new(5151);
    for (name, sys) in shipped_systems() {
        let (n, m) = (sys.n(), sys.m());
        let (sx, su) = (
            DVector::from_element(n, 1e-3),
            DVector::from_element(m, 1e3),
        );
        let other = in_other_units(&sys, &sx, &su);
        let project = |s: &System| {
            let d = Design::compute(s).unwrap();
            SteadyStates::new(&d.controller_data(s)).unwrap()
        };
        let (mut a, mut b) = (project(&sys), project(&other));
        let half = ibt::sim::simulate::half_extents(&sys.state);
        for _ in 0..REFERENCES {
            let r = rng.vector(n).component_mul(&half) * 4.0;
            let xa = DVector::from_column_slice(a.project(r.as_slice()).unwrap());
            let xb =
                DVector::from_column_slice(b.project(r.component_div(&sx).as_slice()).unwrap());
            let gap = (xa - xb.component_mul(&sx)).component_div(&half).amax();
            assert!(gap <= 1e-9, "{name}: {gap:.1e} of X apart across units");
        }
    }
}

/// A weight blind to the steady states makes the projection non-unique:
/// both controllers refuse it when built, with the reason. The double
/// integrator's steady states are `(x1, 0)`; `Qg = diag(0, 1)` does not
/// see `x1`.
#[test]
fn a_weight_blind_to_the_steady_states_is_refused() {
    let (mut sys, d) = ibt_tests::shipped("double_integrator");
    sys.q_gov = DMatrix::from_diagonal(&DVector::from_vec(vec![0.0, 1.0]));
    let data = d.controller_data(&sys);
    assert_eq!(
        SteadyStates::new(&data).unwrap_err(),
        SteadyStateError::NotUnique
    );
    let online = OnlineController::new(data, Mode::Standard, AlphaPolicy::NearestInner)
        .with_prefilter(Prefilter::SteadyState);
    assert!(matches!(
        online,
        Err(ibt::online::StepError::SteadyStatesNotUnique)
    ));
    let e = ibt::explicit::Explicit::build(&sys, &d).unwrap();
    let body = ibt::explicit::table::body(&sys, &d, &e);
    let t = ibt_runtime::Table::from_bytes(&ibt_runtime::Table::encode(&body).unwrap()).unwrap();
    let settings = Settings {
        prefilter: Prefilter::SteadyState,
        ..Settings::default()
    };
    assert_eq!(
        Controller::new(&t, settings, &[0.0, 0.0]).unwrap_err(),
        StepError::SteadyStates(SteadyStateError::NotUnique)
    );
    // Without the pre-filter the same weight is a valid governor weight
    // (B'QgB = 0.08² > 0).
    assert!(Controller::new(&t, Settings::default(), &[0.0, 0.0]).is_ok());
}

/// A reference of the wrong length is an error, not a panic; a repeated
/// reference (a set-point, step after step) gives the same projection
/// without a solve, and a new one is solved again.
#[test]
fn the_projection_refuses_a_wrong_length_and_repeats_itself() {
    let (sys, d) = ibt_tests::shipped("four_state");
    let data = d.controller_data(&sys);
    let mut s = SteadyStates::new(&data).unwrap();
    assert_eq!(
        s.project(&[1.0, 0.0]).unwrap_err(),
        ibt_runtime::qp::QpError::BadProblem
    );
    let far = [3.0, 0.0, 0.0, 0.0];
    let first = s.project(&far).unwrap().to_vec();
    assert_eq!(s.project(&far).unwrap(), &first[..]);
    let inside = [-1.0, 0.0, 0.0, 0.0];
    let (xs, _) = steady_state_by_clarabel(&sys, &d, &DVector::from_column_slice(&inside));
    let again = DVector::from_column_slice(s.project(&inside).unwrap());
    assert!(
        (again - xs).amax() <= AGREE_TOL,
        "a new reference is solved again"
    );
    assert!(s.project(&[f64::NAN, 0.0, 0.0, 0.0]).is_err());
}
