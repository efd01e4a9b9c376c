//! The online controller on systems nobody shipped: random `(A, B)` (open
//! loop near the unit circle, some unstable), random boxes, random weights,
//! `n ∈ {2, 3}`, `m ∈ {1, 2}`. Each system goes through the system-file
//! parser, the set computation with its certificates, and the closed-loop
//! check of Propositions III.1–III.4 in both modes.

use ibt::design::Design;
use ibt::online::Mode;
use ibt::system::System;
use ibt_tests::{closed_loop, Rng};

/// A random system file: `A = I + 0.15·N(0, 1)`, `B = 0.2·N(0, 1)`, state
/// bounds in [1, 4], input bounds in [0.5, 2], `N = 4`.
fn random_system_toml(rng: &mut Rng, n: usize, m: usize) -> String {
    let mat = |rng: &mut Rng, r: usize, c: usize, scale: f64, eye: bool| {
        let rows: Vec<String> = (0..r)
            .map(|i| {
                let row: Vec<String> = (0..c)
                    .map(|j| {
                        let v = scale * rng.normal() + if eye && i == j { 1.0 } else { 0.0 };
                        format!("{v:.6}")
                    })
                    .collect();
                format!("[{}]", row.join(", "))
            })
            .collect();
        format!("[{}]", rows.join(", "))
    };
    let bounds = |rng: &mut Rng, k: usize, lo: f64, hi: f64| {
        let v: Vec<String> = (0..k)
            .map(|_| format!("{:.3}", rng.range(lo, hi)))
            .collect();
        v.join(", ")
    };
    let a = mat(rng, n, n, 0.15, true);
    let b = mat(rng, n, m, 0.2, false);
    let (xb, ub) = (bounds(rng, n, 1.0, 4.0), bounds(rng, m, 0.5, 2.0));
    let neg = |s: &str| {
        s.split(", ")
            .map(|v| format!("-{v}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let eye = |k: usize, w: f64| {
        let rows: Vec<String> = (0..k)
            .map(|i| {
                let row: Vec<String> = (0..k)
                    .map(|j| if i == j { format!("{w}") } else { "0.0".into() })
                    .collect();
                format!("[{}]", row.join(", "))
            })
            .collect();
        format!("[{}]", rows.join(", "))
    };
    let r_weight = rng.range(0.1, 1.0);
    format!(
        "a = {a}\nb = {b}\n[state]\nlower = [{}]\nupper = [{xb}]\n[input]\nlower = [{}]\nupper = [{ub}]\n\
         [lqr]\nq = {}\nr = {}\n[outer]\nsteps = 4\n",
        neg(&xb),
        neg(&ub),
        eye(n, 1.0),
        eye(m, r_weight)
    )
}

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
