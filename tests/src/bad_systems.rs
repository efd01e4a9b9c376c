//! Bad system files, each with the key its refusal must name. Built from
//! the paper's double integrator by replacing one line.

pub const GOOD: &str = r#"name = "di"
a = [[1.0, 0.08], [0.0, 1.0]]
b = [[0.0032], [0.08]]
[state]
lower = [-2.6, -3.0]
upper = [2.6, 3.0]
[input]
lower = [-5.0]
upper = [5.0]
[lqr]
q = [[1.0, 0.0], [0.0, 1.0]]
r = [[0.1]]
[outer]
steps = 10
"#;

/// (what is wrong, the line replaced, its replacement, key expected in the error)
pub const CASES: &[(&str, &str, &str, &str)] = &[
    (
        "a not square",
        "a = [[1.0, 0.08], [0.0, 1.0]]",
        "a = [[1.0, 0.08]]",
        "a",
    ),
    (
        "ragged a",
        "a = [[1.0, 0.08], [0.0, 1.0]]",
        "a = [[1.0, 0.08], [0.0]]",
        "a",
    ),
    (
        "b wrong rows",
        "b = [[0.0032], [0.08]]",
        "b = [[0.0032]]",
        "b",
    ),
    (
        "state bound length",
        "lower = [-2.6, -3.0]",
        "lower = [-2.6]",
        "state.lower",
    ),
    (
        "lqr.q size",
        "q = [[1.0, 0.0], [0.0, 1.0]]",
        "q = [[1.0]]",
        "lqr.q",
    ),
    (
        "NaN in a",
        "a = [[1.0, 0.08], [0.0, 1.0]]",
        "a = [[1.0, nan], [0.0, 1.0]]",
        "a",
    ),
    (
        "inf bound",
        "upper = [2.6, 3.0]",
        "upper = [2.6, inf]",
        "state.upper",
    ),
    ("string number", "r = [[0.1]]", "r = [[\"x\"]]", "lqr.r"),
    (
        "empty box",
        "upper = [5.0]",
        "upper = [-6.0]",
        "input.lower",
    ),
    (
        "origin on boundary",
        "lower = [-2.6, -3.0]",
        "lower = [0.0, -3.0]",
        "state.lower",
    ),
    (
        "empty polytope",
        "lower = [-2.6, -3.0]\nupper = [2.6, 3.0]",
        "f = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]\ng = [-1.0, -1.0, 1.0, 1.0]",
        "state.f",
    ),
    (
        "unbounded polytope",
        "lower = [-2.6, -3.0]\nupper = [2.6, 3.0]",
        "f = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]]\ng = [1.0, 1.0, 1.0]",
        "state.f",
    ),
    (
        "origin outside polytope",
        "lower = [-2.6, -3.0]\nupper = [2.6, 3.0]",
        "f = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]\ng = [2.0, -1.0, 1.0, 1.0]",
        "state.f",
    ),
    (
        "g length",
        "lower = [-2.6, -3.0]\nupper = [2.6, 3.0]",
        "f = [[1.0, 0.0], [-1.0, 0.0]]\ng = [1.0]",
        "state.g",
    ),
    (
        "box and polytope",
        "lower = [-2.6, -3.0]",
        "lower = [-2.6, -3.0]\nf = [[1.0, 0.0]]",
        "state",
    ),
    (
        "not stabilizable",
        "b = [[0.0032], [0.08]]",
        "b = [[0.0], [0.0]]",
        "a, b",
    ),
    (
        "q not PD",
        "q = [[1.0, 0.0], [0.0, 1.0]]",
        "q = [[1.0, 0.0], [0.0, -1.0]]",
        "lqr.q",
    ),
    (
        "q not symmetric",
        "q = [[1.0, 0.0], [0.0, 1.0]]",
        "q = [[1.0, 0.5], [0.0, 1.0]]",
        "lqr.q",
    ),
    ("r zero", "r = [[0.1]]", "r = [[0.0]]", "lqr.r"),
    ("steps zero", "steps = 10", "steps = 0", "outer.steps"),
    ("steps missing", "steps = 10", "", "outer.steps"),
    ("steps float", "steps = 10", "steps = 2.5", "outer.steps"),
    (
        "governor q",
        "steps = 10",
        "steps = 10\n[governor]\nq = [[1.0]]",
        "governor.q",
    ),
    (
        "governor q an unknown name",
        "steps = 10",
        "steps = 10\n[governor]\nq = \"lq\"",
        "governor.q",
    ),
    (
        "missing input",
        "[input]\nlower = [-5.0]\nupper = [5.0]\n",
        "",
        "input",
    ),
    (
        "governor prefilter an unknown name",
        "steps = 10",
        "steps = 10\n[governor]\nprefilter = \"steady\"",
        "governor.prefilter",
    ),
    (
        "governor prefilter not a string",
        "steps = 10",
        "steps = 10\n[governor]\nprefilter = true",
        "governor.prefilter",
    ),
    (
        "typo in governor",
        "steps = 10",
        "steps = 10\n[governor]\nqq = [[1.0, 0.0], [0.0, 1.0]]",
        "governor.qq",
    ),
    (
        "typo in outer",
        "steps = 10",
        "steps = 10\nmax_facet = 5",
        "outer.max_facet",
    ),
    (
        "unknown top key",
        "steps = 10",
        "steps = 10\n[extra]\nx = 1",
        "extra",
    ),
    (
        "typo in state",
        "lower = [-2.6, -3.0]",
        "lowr = [-2.6, -3.0]",
        "state.lowr",
    ),
    (
        // Two inputs that act as one: with the default `Qg = I` the
        // governor's `ũ` had no unique answer (the runtime's QP refused its
        // singular Hessian at the first step).
        "b rank deficient",
        "b = [[0.0032], [0.08]]\n[state]\nlower = [-2.6, -3.0]\nupper = [2.6, 3.0]\n[input]\n\
         lower = [-5.0]\nupper = [5.0]\n[lqr]\nq = [[1.0, 0.0], [0.0, 1.0]]\nr = [[0.1]]",
        "b = [[0.0032, 0.0064], [0.08, 0.16]]\n[state]\nlower = [-2.6, -3.0]\nupper = [2.6, 3.0]\n\
         [input]\nlower = [-5.0, -5.0]\nupper = [5.0, 5.0]\n[lqr]\nq = [[1.0, 0.0], [0.0, 1.0]]\n\
         r = [[0.1, 0.0], [0.0, 0.1]]",
        "b",
    ),
    (
        // Full rank and well conditioned in the units of `X` and `U`, but
        // with the default `Qg = I` in units where the two inputs' effects
        // differ by 1e7 (`B'B` by 1e14) the runtime's governor refused
        // `B'B` at the first step.
        "default governor weight singular in these units",
        "b = [[0.0032], [0.08]]\n[state]\nlower = [-2.6, -3.0]\nupper = [2.6, 3.0]\n[input]\n\
         lower = [-5.0]\nupper = [5.0]\n[lqr]\nq = [[1.0, 0.0], [0.0, 1.0]]\nr = [[0.1]]",
        "b = [[1.0, 0.0], [0.0, 1e-7]]\n[state]\nlower = [-2.6, -3e-7]\nupper = [2.6, 3e-7]\n\
         [input]\nlower = [-5.0, -5.0]\nupper = [5.0, 5.0]\n[lqr]\nq = [[1.0, 0.0], [0.0, 1.0]]\n\
         r = [[0.1, 0.0], [0.0, 0.1]]",
        "governor.q",
    ),
    (
        "max_facets zero",
        "steps = 10",
        "steps = 10\nmax_facets = 0",
        "outer.max_facets",
    ),
];

pub fn case_text(from: &str, to: &str) -> String {
    assert!(GOOD.contains(from), "case text not found: {from}");
    GOOD.replacen(from, to, 1)
}
