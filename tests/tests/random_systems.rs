//! The online controller on systems nobody shipped: random `(A, B)` (open
//! loop near the unit circle, some unstable), random boxes, random weights,
//! `n ∈ {2, 3}`, `m ∈ {1, 2}`. Each system goes through the system-file
//! parser, the set computation with its certificates, and the closed-loop
//! check of Propositions III.1–III.4 in both modes.

use ibt::online::Mode;
use ibt::sets::design::Design;
use ibt::system::System;
use ibt_tests::{closed_loop, random_system_toml, Rng};

/// Six systems in CI; `IBT_RANDOM_SYSTEMS=N` draws more.
#[test]
fn closed_loop_on_random_systems() {
    let count: usize = std::env::var("IBT_RANDOM_SYSTEMS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(6);
    let shapes = [(2, 1), (2, 2), (3, 1), (3, 2)];
    let mut rng = Rng::new(2026);
    let mut tested = 0;
    for i in 0..count {
        let (n, m) = shapes[i % shapes.len()];
        let text = random_system_toml(&mut rng, n, m);
        // An unstabilizable draw is refused by the parser (PBH): skip it.
        let Ok(sys) = System::from_toml(&text, "random") else {
            continue;
        };
        let d = Design::compute(&sys).unwrap_or_else(|e| panic!("{text}\n{e}"));
        assert!(d.certified(), "certificates failed for\n{text}");
        let name = format!(
            "random n={n} m={m} ({} + {} facets)",
            d.inner.rows(),
            d.outer.rows()
        );
        for mode in [Mode::Standard, Mode::Extended] {
            let (violation, excess) = closed_loop(&name, &sys, &d, mode, 20, 150, 1e-9);
            println!("{name} {mode:?}: worst violation {violation:.2e}, error excess {excess:.2e}");
        }
        tested += 1;
    }
    assert!(
        tested * 3 >= count * 2,
        "only {tested} of {count} random systems were stabilizable"
    );
}
