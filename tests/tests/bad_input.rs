//! Every bad system file is refused with an error naming its key.

#![allow(clippy::needless_range_loop)]

use ibt::system::{System, SystemError};
use ibt_tests::bad_systems::{case_text, CASES, GOOD};

#[test]
fn the_good_file_is_accepted() {
    let sys = System::from_toml(GOOD, "x").unwrap();
    assert_eq!((sys.n(), sys.m(), sys.steps), (2, 1, 10));
    // Qg defaults to the identity.
    assert_eq!(sys.q_gov, nalgebra::DMatrix::identity(2, 2));
}

/// `[governor] q = "lqr"` is the Riccati solution `P` of the file's LQR
/// weights: checked against the DARE itself,
/// `P = Q + A'PA − A'PB (R + B'PB)⁻¹ B'PA`, to 1e-9 relative, and `P` is
/// symmetric positive definite.
#[test]
fn the_lqr_governor_weight_solves_the_riccati_equation() {
    let text = GOOD.replace("steps = 10", "steps = 10\n[governor]\nq = \"lqr\"");
    let sys = System::from_toml(&text, "x").unwrap();
    let (a, b, p) = (&sys.a, &sys.b, &sys.q_gov);
    let gain = (&sys.r_lqr + b.transpose() * p * b)
        .try_inverse()
        .expect("R + B'PB invertible");
    let rhs =
        &sys.q_lqr + a.transpose() * p * a - a.transpose() * p * b * gain * b.transpose() * p * a;
    let residual = (p - rhs).amax() / p.amax();
    assert!(residual <= 1e-9, "DARE residual {residual:.2e}");
    assert_eq!(p, &p.transpose());
    assert!(p.clone().symmetric_eigen().eigenvalues.min() > 0.0);
}

#[test]
fn each_bad_file_names_its_key() {
    for (what, from, to, key) in CASES {
        let text = case_text(from, to);
        match System::from_toml(&text, "x") {
            Err(SystemError::Key { key: k, message }) => {
                assert_eq!(k, *key, "{what}: error names `{k}`: {message}");
                assert!(!message.is_empty());
            }
            Err(other) => panic!("{what}: expected a key error, got {other}"),
            Ok(_) => panic!("{what}: accepted"),
        }
    }
}

#[test]
fn invalid_toml_is_refused() {
    assert!(matches!(
        System::from_toml("a = [[1.0", "x"),
        Err(SystemError::Toml(_))
    ));
}
