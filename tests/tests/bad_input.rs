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
