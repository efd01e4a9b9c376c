//! Helpers for the cross-crate tests: a small deterministic PRNG (no extra
//! dependency), the shipped systems, and sampling.

#![allow(clippy::needless_range_loop)]

pub mod bad_systems;

use ibt::online::{AlphaPolicy, Mode, OnlineController, Prefilter};
use ibt::sets::design::Design;
use ibt::sim::scenario::{Scenario, Virtual0};
use ibt::sim::simulate::simulate;
use ibt::system::System;
use nalgebra::{DMatrix, DVector};
use std::path::PathBuf;

/// xorshift64*: deterministic, good enough for test data.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
    pub fn matrix(&mut self, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| self.normal())
    }
    pub fn vector(&mut self, n: usize) -> DVector<f64> {
        DVector::from_fn(n, |_, _| self.normal())
    }
}

pub fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data")
}

/// Every system file shipped under data/systems, by name.
pub fn shipped_systems() -> Vec<(String, System)> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(data_dir().join("systems"))
        .expect("data/systems exists")
        .map(|e| e.expect("readable").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            let sys = System::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (sys.name.clone(), sys)
        })
        .collect()
}

/// A shipped system by name, with its sets.
pub fn shipped(name: &str) -> (System, Design) {
    let sys = shipped_systems()
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("no shipped system {name}"))
        .1;
    let d = Design::compute(&sys).unwrap_or_else(|e| panic!("{name}: {e}"));
    (sys, d)
}

/// The same system in other units, `x = Dx x'`, `u = Du u'` (`dx`, `du`
/// the diagonals): `A' = Dx⁻¹ A Dx`, `B' = Dx⁻¹ B Du`, `X' = {Fx Dx x' ≤ gx}`,
/// `U'` likewise, every weight transformed to match.
pub fn in_other_units(sys: &System, dx: &DVector<f64>, du: &DVector<f64>) -> System {
    let (dxm, dum) = (DMatrix::from_diagonal(dx), DMatrix::from_diagonal(du));
    let dxi = DMatrix::from_diagonal(&dx.map(|v| 1.0 / v));
    System {
        a: &dxi * &sys.a * &dxm,
        b: &dxi * &sys.b * &dum,
        state: ibt::geometry::polytope::Polytope::new(sys.state.f() * &dxm, sys.state.g().clone())
            .expect("sizes agree"),
        input: ibt::geometry::polytope::Polytope::new(sys.input.f() * &dum, sys.input.g().clone())
            .expect("sizes agree"),
        q_lqr: &dxm * &sys.q_lqr * &dxm,
        r_lqr: &dum * &sys.r_lqr * &dum,
        q_gov: &dxm * &sys.q_gov * &dxm,
        ..sys.clone()
    }
}

/// Axis-aligned bounding box of a bounded polytope, by 2n support LPs.
pub fn bounding_box(p: &ibt::geometry::polytope::Polytope) -> (Vec<f64>, Vec<f64>) {
    use ibt::geometry::polytope::Support;
    let n = p.dim();
    let (mut lo, mut hi) = (vec![0.0; n], vec![0.0; n]);
    for i in 0..n {
        let mut d = DVector::zeros(n);
        d[i] = 1.0;
        let Support::Finite(h) = p.support(&d).unwrap() else {
            panic!("unbounded")
        };
        hi[i] = h;
        d[i] = -1.0;
        let Support::Finite(h) = p.support(&d).unwrap() else {
            panic!("unbounded")
        };
        lo[i] = -h;
    }
    (lo, hi)
}

/// A random point of Ωv: a random direction scaled to gauge `t ∈ [0, 1]`.
pub fn point_in_outer(rng: &mut Rng, d: &Design, t: f64) -> DVector<f64> {
    let v = rng.vector(d.outer.dim());
    let g = (d.outer.f() * &v).max().max(1e-12);
    v * (t / g)
}

/// Random scenarios: random initial states in Ωv, both initial virtual
/// states, all three α policies, references that jump far outside X. At
/// every step: u ∈ U, x ∈ X, x − x̃ ∈ αΩv, every problem feasible —
/// Propositions III.1–III.4, to `tol` relative to each row's scale.
/// Returns the worst violation and error excess over all runs. Runs are
/// spread over the machine's cores (each draws from its own generator, so
/// the result does not depend on the split); a failure panics with the
/// system `name`, the mode and the run.
pub fn closed_loop(
    name: &str,
    sys: &System,
    d: &Design,
    mode: Mode,
    runs: usize,
    steps: usize,
    tol: f64,
) -> (f64, f64) {
    let workers = std::thread::available_parallelism()
        .map_or(1, |p| p.get())
        .min(runs.max(1));
    let worst = |a: (f64, f64), b: (f64, f64)| (a.0.max(b.0), a.1.max(b.1));
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                scope.spawn(move || {
                    (w..runs)
                        .step_by(workers)
                        .map(|run| closed_loop_run(name, sys, d, mode, run, steps, tol))
                        .fold((f64::NEG_INFINITY, f64::NEG_INFINITY), worst)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| panic!("{name} {mode:?}: a run failed (above)"))
            })
            .fold((f64::NEG_INFINITY, f64::NEG_INFINITY), worst)
    })
}

/// The reference pre-filter of random run `k`: every third aims at the
/// steady-state projection of its reference (which the governor then sees
/// move only where the projection does). Callers pass `run` divided so
/// that the pre-filtered runs take every `α` policy (`run % 3`): `run / 3`
/// gives runs 6–8, 15–17, …
pub fn random_prefilter(k: usize) -> Prefilter {
    if k % 3 == 2 {
        Prefilter::SteadyState
    } else {
        Prefilter::None
    }
}

/// The pre-filter a system file asks for (none when it does not say).
pub fn prefilter_of(sys: &System) -> Prefilter {
    sys.prefilter.unwrap_or(Prefilter::None)
}

/// Propositions III.1–III.4 on a run's summary: no constraint violated and
/// the error never outside `αΩv`, each beyond `tol`.
pub fn assert_within(what: &str, s: &ibt::sim::simulate::Summary, tol: f64) {
    assert!(
        s.max_violation <= tol,
        "{what}: violation {}",
        s.max_violation
    );
    assert!(
        s.max_error_excess <= tol,
        "{what}: error excess {}",
        s.max_error_excess
    );
}

/// Scenario `run` of [`closed_loop`]: `(max violation, max error excess)`.
fn closed_loop_run(
    name: &str,
    sys: &System,
    d: &Design,
    mode: Mode,
    run: usize,
    steps: usize,
    tol: f64,
) -> (f64, f64) {
    let n = sys.n();
    let mut rng = Rng::new(((n as u64) << 32) + run as u64);
    let policy = AlphaPolicy::ALL[run % 3];
    // Extended runs alternate between (11) and smoothed extended IBT.
    let mu = if mode == Mode::Extended && (run / 2) % 2 == 1 {
        ibt::online::DEFAULT_SMOOTHING
    } else {
        0.0
    };
    // Every other pair of runs has the governor's rate term.
    let nu = if (run / 4) % 2 == 1 {
        ibt::online::DEFAULT_RATE
    } else {
        0.0
    };
    // run / 3, so that the pre-filtered runs take every policy.
    let pre = random_prefilter(run / 3);
    let ctl = OnlineController::new(d.controller_data(sys), mode, policy)
        .with_smoothing(mu)
        .with_rate(nu)
        .with_prefilter(pre)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let sc = random_scenario(&mut rng, d, run, steps);
    let (_, s) = simulate(&ctl, &sys.state, &sys.input, &sc).unwrap_or_else(|e| {
        panic!(
            "{name} {mode:?} μ = {mu} ν = {nu} {} run {run}: {e}",
            pre.name()
        )
    });
    // Without allow_fallback a fallback is an error above; the counter
    // says the same.
    assert_eq!(s.fallback_steps, 0, "{name} {mode:?} run {run}");
    assert_within(&format!("{name} {mode:?} run {run}"), &s, tol);
    (s.max_violation, s.max_error_excess)
}

/// The explicit law of `sys` (with its sets `d`), its table body, and the
/// table as the runtime loads it: encoded and decoded, what a file holds.
pub fn loaded_table(
    sys: &System,
    d: &Design,
) -> (
    ibt::explicit::Explicit,
    ibt_runtime::table::Body,
    ibt_runtime::Table,
) {
    let e = ibt::explicit::Explicit::build(sys, d)
        .unwrap_or_else(|e| panic!("{}: explicit law: {e}", sys.name));
    let body = ibt::explicit::table::body(sys, d, &e);
    let bytes = ibt_runtime::Table::encode(&body).expect("encodes");
    let t = ibt_runtime::Table::from_bytes(&bytes).expect("loads");
    (e, body, t)
}

/// The shipped system `name`, its sets and its loaded table.
pub fn shipped_table(name: &str) -> (System, Design, ibt_runtime::Table) {
    let (sys, d) = shipped(name);
    let (_, _, t) = loaded_table(&sys, &d);
    (sys, d, t)
}

/// Scenario `run` of the random closed-loop tests: a random start in Ωv
/// (virtual state at the origin for even runs, at the state for odd ones)
/// and a reference that wanders and jumps, often outside X.
pub fn random_scenario(rng: &mut Rng, d: &Design, run: usize, steps: usize) -> Scenario {
    let n = d.outer.dim();
    let t = rng.uniform();
    let x0 = point_in_outer(rng, d, t);
    let mut reference = Vec::new();
    let mut level = rng.vector(n) * 3.0;
    for k in 0..=steps {
        if rng.below(25) == 0 {
            level = rng.vector(n) * 3.0; // a jump, often outside X
        }
        reference.push(&level + DVector::from_element(n, (k as f64 / 9.0).sin()));
    }
    let virtual0 = if run.is_multiple_of(2) {
        Virtual0::Origin
    } else {
        Virtual0::State
    };
    Scenario {
        steps,
        x0,
        virtual0,
        reference,
    }
}

/// [`closed_loop`] with the runtime's control step on `table`, the same
/// scenarios, policies and rate terms, each governor (standard, extended,
/// smoothed extended) in turn, and the same checks at every step. Returns
/// the worst violation and error excess.
pub fn runtime_closed_loop(
    name: &str,
    sys: &System,
    d: &Design,
    table: &ibt_runtime::Table,
    runs: usize,
    steps: usize,
    tol: f64,
) -> (f64, f64) {
    let n = sys.n();
    let (mut viol, mut excess) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for run in 0..runs {
        let mut rng = Rng::new(((n as u64) << 32) + run as u64);
        let settings = ibt_runtime::control::Settings {
            policy: AlphaPolicy::ALL[run % 3],
            rate: if (run / 4) % 2 == 1 {
                ibt::online::DEFAULT_RATE
            } else {
                0.0
            },
            mode: if (run / 8) % 3 == 0 {
                Mode::Standard
            } else {
                Mode::Extended
            },
            smoothing: if (run / 8) % 3 == 2 {
                ibt::online::DEFAULT_SMOOTHING
            } else {
                0.0
            },
            prefilter: random_prefilter(run / 3),
        };
        let sc = random_scenario(&mut rng, d, run, steps);
        let (_, s) =
            ibt::sim::simulate::simulate_runtime(table, settings, &sys.state, &sys.input, &sc)
                .unwrap_or_else(|e| panic!("{name} runtime run {run} ({settings:?}): {e}"));
        assert_within(&format!("{name} runtime run {run}"), &s, tol);
        viol = viol.max(s.max_violation);
        excess = excess.max(s.max_error_excess);
    }
    (viol, excess)
}

/// A random system file: `A = I + 0.15·N(0, 1)`, `B = 0.2·N(0, 1)`, state
/// bounds in [1, 4], input bounds in [0.5, 2], `N = 4`.
pub fn random_system_toml(rng: &mut Rng, n: usize, m: usize) -> String {
    random_system_toml_reaching(rng, n, m, n)
}

/// As [`random_system_toml`] (the same draws), with the first
/// `n − reached` rows of `B` zero: the input reaches the last `reached`
/// states directly and the others through `A`, as in a chain of
/// integrators. The facets of `X` on the first states then have
/// `Fv B = 0` rows.
pub fn random_system_toml_reaching(rng: &mut Rng, n: usize, m: usize, reached: usize) -> String {
    let mat = |rng: &mut Rng, r: usize, c: usize, scale: f64, eye: bool, zero: usize| {
        let rows: Vec<String> = (0..r)
            .map(|i| {
                let row: Vec<String> = (0..c)
                    .map(|j| {
                        let v = scale * rng.normal() + if eye && i == j { 1.0 } else { 0.0 };
                        let v = if i < zero { 0.0 } else { v };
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
    let a = mat(rng, n, n, 0.15, true, 0);
    let b = mat(rng, n, m, 0.2, false, n.saturating_sub(reached));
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

/// The admissible steady state nearest `r` in the `Qg` norm, computed
/// independently of `ibt_runtime::steady_state` (no basis, no reduction):
/// clarabel on the problem as stated, in `(xs, us)` with its equality,
/// `min ‖xs − r‖²_Qg s.t. (I − A) xs = B us, xs ∈ Ωv, us ∈ U`. Returns
/// `(xs, us)`.
pub fn steady_state_by_clarabel(
    sys: &System,
    d: &Design,
    r: &DVector<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let (n, m) = (sys.n(), sys.m());
    let w = n + m;
    let mut p = DMatrix::zeros(w, w);
    p.view_mut((0, 0), (n, n)).copy_from(&(&sys.q_gov * 2.0));
    let mut q = DVector::zeros(w);
    q.rows_mut(0, n).copy_from(&(&sys.q_gov * r * -2.0));
    let (fv, fu) = (d.outer.f(), sys.input.f());
    let mut a = DMatrix::zeros(fv.nrows() + fu.nrows(), w);
    a.view_mut((0, 0), (fv.nrows(), n)).copy_from(fv);
    a.view_mut((fv.nrows(), n), (fu.nrows(), m)).copy_from(fu);
    let mut b = DVector::zeros(fv.nrows() + fu.nrows());
    b.rows_mut(0, fv.nrows()).copy_from(d.outer.g());
    b.rows_mut(fv.nrows(), fu.nrows()).copy_from(sys.input.g());
    let mut e = DMatrix::zeros(n, w);
    e.view_mut((0, 0), (n, n))
        .copy_from(&(DMatrix::identity(n, n) - &sys.a));
    e.view_mut((0, n), (n, m)).copy_from(&-&sys.b);
    let s = ibt::online::reference::solve_qp(Some(&p), &q, &a, &b, &e, &DVector::zeros(n));
    assert_eq!(
        s.status,
        ibt::online::reference::RefStatus::Optimal,
        "{}: the steady-state projection",
        sys.name
    );
    (s.x.rows(0, n).into_owned(), s.x.rows(n, m).into_owned())
}
