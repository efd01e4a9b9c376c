//! The online IBT controller: the reduced governor against the full QP (7),
//! the closed-form α interval against clarabel, and closed-loop properties
//! (Propositions III.1–III.4) on random scenarios.

use ibt::design::Design;
use ibt::online::{AlphaPolicy, Mode, OnlineController};
use ibt::reference::{solve_lp, solve_qp, RefStatus};
use ibt::scenario::Scenario;
use ibt::simulate::simulate;
use ibt::system::System;
use ibt_runtime::problem::{self, QpBuffers};
use ibt_tests::{closed_loop, point_in_outer, shipped_systems, Rng};
use nalgebra::{DMatrix, DVector};

fn setup(name: &str) -> (System, Design) {
    let sys = shipped_systems()
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap()
        .1;
    let d = Design::compute(&sys).unwrap();
    (sys, d)
}

/// Feasible governor data: x̃ ∈ (1 − α)Ωv and x − x̃ ∈ αΩv.
fn governor_data(rng: &mut Rng, d: &Design) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
    let alpha = rng.uniform();
    let (t1, t2) = (rng.uniform(), rng.uniform());
    let xt = point_in_outer(rng, d, (1.0 - alpha) * t1);
    let x = &xt + point_in_outer(rng, d, alpha * t2);
    let r = rng.vector(d.outer.dim()) * 4.0;
    (x, xt, r)
}

/// The full governor (7) in (ũ, α) as dense matrices (H, q, G, h).
fn full_governor(
    data: &ibt_runtime::ControllerData,
    x: &DVector<f64>,
    xt: &DVector<f64>,
    r: &DVector<f64>,
) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>, DVector<f64>) {
    let dims = problem::governor_full_dims(data);
    let (mut hess, mut lin) = (vec![0.0; dims.vars * dims.vars], vec![0.0; dims.vars]);
    let (mut g, mut h) = (vec![0.0; dims.rows * dims.vars], vec![0.0; dims.rows]);
    let mut buffers = QpBuffers {
        hess: &mut hess,
        lin: &mut lin,
        g: &mut g,
        h: &mut h,
    };
    problem::governor_full(
        data,
        x.as_slice(),
        xt.as_slice(),
        r.as_slice(),
        &mut buffers,
    );
    (
        DMatrix::from_row_slice(dims.vars, dims.vars, &hess),
        DVector::from_vec(lin),
        DMatrix::from_row_slice(dims.rows, dims.vars, &g),
        DVector::from_vec(h),
    )
}

/// DESIGN.md §3: (7) is the strictly convex QP in ũ at α = γ_Ωv(x − x̃).
/// The full problem in (ũ, α), singular Hessian, solved by clarabel, has
/// the same optimal value and the same ũ.
#[test]
fn reduced_governor_equals_full_qp() {
    for name in ["double_integrator", "two_input", "triple_integrator"] {
        let (sys, d) = setup(name);
        let data = d.controller_data(&sys);
        let ctl = OnlineController::new(data.clone(), Mode::Standard, AlphaPolicy::Smallest);
        let mut rng = Rng::new(3);
        let dims = problem::governor_full_dims(&data);
        for _ in 0..40 {
            let (x, xt, r) = governor_data(&mut rng, &d);
            let ut = ctl.governor_standard(&x, &xt, &r).unwrap();
            let (p, lin, gm, h) = full_governor(&data, &x, &xt, &r);
            let full = solve_qp(
                Some(&p),
                &lin,
                &gm,
                &h,
                &DMatrix::zeros(0, dims.vars),
                &DVector::zeros(0),
            );
            assert_eq!(full.status, RefStatus::Optimal, "{name}");
            let cost = |u: &DVector<f64>| {
                (&r - &sys.a * &xt - &sys.b * u).transpose()
                    * &sys.q_gov
                    * (&r - &sys.a * &xt - &sys.b * u)
            };
            let (j_red, j_full) = (
                cost(&ut)[(0, 0)],
                cost(&full.x.rows(0, sys.m()).into_owned())[(0, 0)],
            );
            assert!(
                (j_red - j_full).abs() <= 1e-6 * (1.0 + j_full),
                "{name}: {j_red} vs {j_full}"
            );
            assert!(
                (&ut - full.x.rows(0, sys.m())).amax() <= 1e-4,
                "{name}: ũ differs"
            );
        }
    }
}

/// The extended governor (11) with its split tie-break, built here from
/// DESIGN.md §2 independently of `ibt_runtime::problem` and solved by
/// clarabel, has the optimum the online controller finds; and because the
/// standard solution is feasible for (11), the extended governor's (11a)
/// never exceeds the standard one's at the same data (up to the tie-break
/// weight `μ‖ũ_std‖²`).
#[test]
fn extended_governor_matches_clarabel_and_never_loses_to_standard() {
    for name in ["double_integrator", "two_input", "triple_integrator"] {
        let (sys, d) = setup(name);
        let data = d.controller_data(&sys);
        let standard = OnlineController::new(data.clone(), Mode::Standard, AlphaPolicy::Smallest);
        let extended = OnlineController::new(data.clone(), Mode::Extended, AlphaPolicy::Smallest);
        let (n, m) = (sys.n(), sys.m());
        let mu = ibt::online::SPLIT_WEIGHT;
        let fv = d
            .outer
            .f()
            .component_div(&DMatrix::from_fn(d.outer.rows(), n, |i, _| d.outer.g()[i]));
        let (fu, gu) = (sys.input.f(), sys.input.g());
        let ab = {
            let mut ab = DMatrix::zeros(n, n + m);
            ab.columns_mut(0, n).copy_from(&sys.a);
            ab.columns_mut(n, m).copy_from(&sys.b);
            ab
        };
        let governor_cost = |xp: &DVector<f64>, r: &DVector<f64>| {
            ((r - xp).transpose() * &sys.q_gov * (r - xp))[(0, 0)]
        };
        let mut rng = Rng::new(29);
        for _ in 0..30 {
            let (x, xt, r) = governor_data(&mut rng, &d);
            // (11) in z = (x̃, ũ, α).
            let v = n + m + 1;
            let mut hess = DMatrix::zeros(v, v);
            let quad = ab.transpose() * &sys.q_gov * &ab + DMatrix::identity(n + m, n + m) * mu;
            hess.view_mut((0, 0), (n + m, n + m))
                .copy_from(&(quad * 2.0));
            let mut lin = DVector::zeros(v);
            lin.rows_mut(0, n + m)
                .copy_from(&(ab.transpose() * &sys.q_gov * &r * -2.0));
            lin.rows_mut(0, n).axpy(-2.0 * mu, &xt, 1.0);
            let (rv, ru) = (fv.nrows(), fu.nrows());
            let rows = 3 * rv + ru + 2;
            let mut g = DMatrix::zeros(rows, v);
            let mut h = DVector::zeros(rows);
            let fva = &fv * &sys.a;
            let fvb = &fv * &sys.b;
            for i in 0..rv {
                // (11c) Fv(x − x̃) ≤ α, (11d) Fv x̃ ≤ 1 − α, (11f) Fv x̃+ ≤ 1 − α.
                for j in 0..n {
                    g[(i, j)] = -fv[(i, j)];
                    g[(rv + i, j)] = fv[(i, j)];
                    g[(2 * rv + i, j)] = fva[(i, j)];
                }
                for j in 0..m {
                    g[(2 * rv + i, n + j)] = fvb[(i, j)];
                }
                g[(i, n + m)] = -1.0;
                g[(rv + i, n + m)] = 1.0;
                g[(2 * rv + i, n + m)] = 1.0;
                h[i] = -(fv.row(i) * &x)[0];
                h[rv + i] = 1.0;
                h[2 * rv + i] = 1.0;
            }
            for i in 0..ru {
                // (11e) Fu ũ ≤ (1 − α) gu.
                for j in 0..m {
                    g[(3 * rv + i, n + j)] = fu[(i, j)];
                }
                g[(3 * rv + i, n + m)] = gu[i];
                h[3 * rv + i] = gu[i];
            }
            g[(rows - 2, n + m)] = -1.0;
            g[(rows - 1, n + m)] = 1.0;
            h[rows - 1] = 1.0;
            let reference = solve_qp(
                Some(&hess),
                &lin,
                &g,
                &h,
                &DMatrix::zeros(0, v),
                &DVector::zeros(0),
            );
            assert_eq!(reference.status, RefStatus::Optimal, "{name}");
            let ours = extended.step(&x, &xt, &r).unwrap();
            let mut z = DVector::zeros(v);
            z.rows_mut(0, n).copy_from(&ours.xt);
            z.rows_mut(n, m).copy_from(&ours.ut);
            let objective = |z: &DVector<f64>| lin.dot(z) + 0.5 * z.dot(&(&hess * z));
            let (j_ours, j_ref) = (objective(&z), reference.objective);
            assert!(
                (j_ours - j_ref).abs() <= 1e-7 * (1.0 + j_ref.abs()),
                "{name}: extended objective {j_ours} vs clarabel {j_ref}"
            );
            // Against the standard governor at the same (x, x̃, r).
            let ut = standard.governor_standard(&x, &xt, &r).unwrap();
            let j_std = governor_cost(&(&sys.a * &xt + &sys.b * &ut), &r);
            let j_ext = governor_cost(&ours.xt_next, &r);
            assert!(
                j_ext <= j_std + mu * ut.norm_squared() + 1e-9 * (1.0 + j_std),
                "{name}: extended {j_ext} above standard {j_std}"
            );
        }
    }
}

/// The LP selections (DESIGN.md §3) against clarabel on problems built here
/// from §2: (10) for `c*`, then `min ½‖ρ‖²` over the optimal face; (17) for
/// `λ*`, then `min ½‖w‖²`. The face gets the smallest relaxation in
/// `FACE_ROOMS` on which clarabel succeeds. `c` must agree to 1e-7 and `κ` to 1e-6·max|gu| (the
/// explicit-vs-online bar of DESIGN.md §4); `c = 0` exactly inside Ωo.
#[test]
fn lp_selections_match_clarabel() {
    // Relaxations of the optimal face tried in turn, the smallest first: the
    // least-norm point moves by up to ~50× the room (seen on two_input),
    // and clarabel needs some interior on faces reduced to a point.
    const FACE_ROOMS: [f64; 4] = [1e-10, 1e-9, 1e-8, 1e-7];
    let systems: Vec<System> = ["double_integrator", "two_input", "triple_integrator"]
        .iter()
        .map(|name| setup(name).0)
        .collect();
    for sys in systems {
        let d = Design::compute(&sys).unwrap();
        let name = sys.name.as_str();
        let data = d.controller_data(&sys);
        let ctl = OnlineController::new(data.clone(), Mode::Standard, AlphaPolicy::Smallest);
        let (n, m) = (sys.n(), sys.m());
        let normalized = |p: &ibt::polytope::Polytope| {
            DMatrix::from_fn(p.rows(), p.dim(), |i, j| p.f()[(i, j)] / p.g()[i])
        };
        let (fv, fo) = (normalized(&d.outer), normalized(&d.inner));
        let gu_max = sys.input.g().amax();
        let no_rhs = DVector::<f64>::zeros(0);
        // min t, then min ½‖z‖² at t ≤ t* + 1e-9, for `G (z, t) ≤ h`.
        let two_stage = |g: &DMatrix<f64>, h: &DVector<f64>| {
            let k = g.ncols() - 1;
            let mut lin = DVector::zeros(k + 1);
            lin[k] = 1.0;
            let e = DMatrix::zeros(0, k + 1);
            let first = solve_lp(&lin, g, h, &e, &no_rhs);
            assert_eq!(first.status, RefStatus::Optimal, "{name}");
            let t_star = first.x[k];
            let mut g2 = g.clone().insert_row(g.nrows(), 0.0);
            g2[(g.nrows(), k)] = 1.0;
            let mut hess = DMatrix::identity(k + 1, k + 1);
            hess[(k, k)] = 0.0;
            let second = FACE_ROOMS
                .iter()
                .map(|room| {
                    let h2 = h.clone().push(t_star + room);
                    solve_qp(Some(&hess), &DVector::zeros(k + 1), &g2, &h2, &e, &no_rhs)
                })
                .find(|s| s.status == RefStatus::Optimal)
                .unwrap_or_else(|| panic!("{name}: clarabel failed on every second stage"));
            (t_star, second.x.rows(0, k).into_owned())
        };
        let mut rng = Rng::new(41);
        for i in 0..60 {
            // A third near ∂Ωv, where (17) has optimal faces wider than a
            // point and the second stage decides w.
            let t = if i % 3 == 0 {
                0.9999
            } else {
                0.98 * rng.uniform()
            };
            let theta = point_in_outer(&mut rng, &d, t);
            // (10): Fv ρ − c ≤ 0, −Fo ρ + c ≤ 1 − Fo θ, 0 ≤ c ≤ 1.
            let (rv, ro) = (fv.nrows(), fo.nrows());
            let mut g = DMatrix::zeros(rv + ro + 2, n + 1);
            let mut h = DVector::zeros(rv + ro + 2);
            g.view_mut((0, 0), (rv, n)).copy_from(&fv);
            g.view_mut((rv, 0), (ro, n)).copy_from(&(-&fo));
            for i in 0..rv {
                g[(i, n)] = -1.0;
            }
            for i in 0..ro {
                g[(rv + i, n)] = 1.0;
                h[rv + i] = 1.0 - (fo.row(i) * &theta)[0];
            }
            g[(rv + ro, n)] = -1.0;
            g[(rv + ro + 1, n)] = 1.0;
            h[rv + ro + 1] = 1.0;
            let (c_ref, rho_ref) = two_stage(&g, &h);
            let (c, rho) = ctl.ibc(&theta).unwrap();
            assert!((c - c_ref).abs() <= 1e-7, "{name}: c {c} vs {c_ref}");
            let inside = (&fo * &theta).max() <= 1.0;
            assert!(!inside || c == 0.0, "{name}: θ ∈ Ωo but c = {c}");
            // (17) at θv = ρ/c: Fv B w − λ ≤ −Fv A θv, Fu w ≤ gu, λ ≥ 0.
            let kappa = ctl.kappa(&theta, c, &rho).unwrap();
            let kappa_ref = if c_ref > 1e-9 {
                // θv pulled back onto Ωv (the relaxed face lets it overshoot
                // by about the room); λ ≤ 1 is left out, which changes nothing
                // for θv ∈ Ωv but gives clarabel an interior.
                let y = &rho_ref / c_ref;
                let y = &y / (&fv * &y).max().max(1.0);
                let (fu, gu) = (sys.input.f(), sys.input.g());
                let ru = fu.nrows();
                let mut g = DMatrix::zeros(rv + ru + 1, m + 1);
                let mut h = DVector::zeros(rv + ru + 1);
                g.view_mut((0, 0), (rv, m)).copy_from(&(&fv * &sys.b));
                for i in 0..rv {
                    g[(i, m)] = -1.0;
                }
                h.rows_mut(0, rv).copy_from(&(-(&fv * &sys.a * &y)));
                g.view_mut((rv, 0), (ru, m)).copy_from(fu);
                h.rows_mut(rv, ru).copy_from(gu);
                g[(rv + ru, m)] = -1.0;
                let (_, w) = two_stage(&g, &h);
                w * c_ref - &d.lqr.k * (&theta - &rho_ref)
            } else {
                -(&d.lqr.k * &theta)
            };
            assert!(
                (&kappa - &kappa_ref).amax() <= 1e-6 * gu_max,
                "{name}: κ {kappa} vs {kappa_ref}"
            );
        }
    }
}

/// The second stage of (17) in closed form. The paper's double integrator
/// driven by two identical actuators (`B = [b b]`, each `|w_i| ≤ 2.5`): at
/// `y = s·A⁻¹b`, `A y + B w = b(s + w1 + w2)`, so `λ* = 0` on the whole
/// segment `w1 + w2 = −s`, and the least-norm point splits it evenly,
/// `w1 = w2 = −s/2`. (The LP alone returns an end of the segment.)
#[test]
fn vertex_second_stage_takes_the_least_norm_input() {
    let sys = System::from_toml(
        "a = [[1.0, 0.08], [0.0, 1.0]]\nb = [[0.0032, 0.0032], [0.08, 0.08]]\n\
         [state]\nlower = [-2.6, -3.0]\nupper = [2.6, 3.0]\n\
         [input]\nlower = [-2.5, -2.5]\nupper = [2.5, 2.5]\n\
         [lqr]\nq = [[1.0, 0.0], [0.0, 1.0]]\nr = [[0.1, 0.0], [0.0, 0.1]]\n[outer]\nsteps = 10\n",
        "twin_actuators",
    )
    .unwrap();
    let d = Design::compute(&sys).unwrap();
    let ctl = OnlineController::new(
        d.controller_data(&sys),
        Mode::Standard,
        AlphaPolicy::Smallest,
    );
    let a_inv = sys.a.clone().try_inverse().unwrap();
    let b = sys.b.column(0).into_owned();
    for s in [-4.0, -2.5, -1.0, -0.3, 0.2, 1.5, 3.0, 4.5] {
        let y = &a_inv * &b * s;
        assert!(d.outer.contains_point(&y), "y = {y} outside Ωv");
        let w = ctl.vertex_input(&y).unwrap();
        assert!(
            (w[0] + s / 2.0).abs() <= 1e-9 && (w[1] + s / 2.0).abs() <= 1e-9,
            "s = {s}: w = {w}, expected both −s/2"
        );
    }
}

/// The second stage of (10) in closed form. With `Ωv = [−2, 2]²` and
/// `Ωo = [−1, 1]²` (parallel facets), at `θ = (1.5, t)`, `|t| ≤ 0.5`, the
/// IBC LP gives `c* = 1/2`, forces `ρ1 = 1` and leaves `ρ2` anywhere in
/// `[t − 1/2, t + 1/2]`; the least-norm point is `ρ2 = 0`. (The LP alone
/// returns an end of that segment.)
#[test]
fn ibc_second_stage_takes_the_least_norm_split() {
    use ibt_runtime::{ControllerData, Matrix, NormalizedPolytope};
    let square = |half: f64| {
        let h = 1.0 / half;
        NormalizedPolytope::new(
            Matrix::from_row_major(4, 2, vec![h, 0.0, -h, 0.0, 0.0, h, 0.0, -h]).unwrap(),
        )
    };
    let identity = Matrix::from_row_major(2, 2, vec![1.0, 0.0, 0.0, 1.0]).unwrap();
    let data = ControllerData {
        a: Matrix::from_row_major(2, 2, vec![0.5, 0.0, 0.0, 0.5]).unwrap(),
        b: identity.clone(),
        k: Matrix::from_row_major(2, 2, vec![0.2, 0.0, 0.0, 0.2]).unwrap(),
        outer: square(2.0),
        inner: square(1.0),
        fu: Matrix::from_row_major(4, 2, vec![1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0]).unwrap(),
        gu: vec![1.0; 4],
        qg: identity,
    };
    let ctl = OnlineController::new(data, Mode::Standard, AlphaPolicy::Smallest);
    for t in [-0.5, -0.3, 0.0, 0.2, 0.5] {
        let (c, rho) = ctl.ibc(&DVector::from_vec(vec![1.5, t])).unwrap();
        assert!((c - 0.5).abs() <= 1e-12, "t = {t}: c = {c}");
        assert!(
            (rho[0] - 1.0).abs() <= 1e-9 && rho[1].abs() <= 1e-9,
            "t = {t}: ρ = {rho}, expected (1, 0)"
        );
    }
}

/// The α interval in closed form equals "min α" and "max α" over (7c)–(7f)
/// at fixed ũ*, solved by clarabel.
#[test]
fn alpha_interval_matches_min_and_max_alpha() {
    for name in ["double_integrator", "two_input", "unstable"] {
        let (sys, d) = setup(name);
        let data = d.controller_data(&sys);
        let ctl = OnlineController::new(data.clone(), Mode::Standard, AlphaPolicy::Smallest);
        let dims = problem::governor_full_dims(&data);
        let m = sys.m();
        let mut rng = Rng::new(17);
        for _ in 0..40 {
            let (x, xt, r) = governor_data(&mut rng, &d);
            let ut = ctl.governor_standard(&x, &xt, &r).unwrap();
            let mut scratch = vec![0.0; sys.n()];
            let (lo, hi) = problem::alpha_interval(
                &data,
                x.as_slice(),
                xt.as_slice(),
                ut.as_slice(),
                &mut scratch,
            );
            let (_, _, gm, h) = full_governor(&data, &x, &xt, &r);
            let col = gm.column(m).into_owned();
            let rhs = h - gm.columns(0, m) * &ut;
            let a = DMatrix::from_column_slice(dims.rows, 1, col.as_slice());
            for (sign, expect) in [(1.0, lo), (-1.0, hi)] {
                let s = solve_lp(
                    &DVector::from_element(1, sign),
                    &a,
                    &rhs,
                    &DMatrix::zeros(0, 1),
                    &DVector::zeros(0),
                );
                assert_eq!(s.status, RefStatus::Optimal, "{name}");
                assert!(
                    (s.x[0] - expect).abs() <= 1e-7,
                    "{name}: {} vs {expect}",
                    s.x[0]
                );
            }
        }
    }
}

/// The closed-loop check on a shipped system (`ibt_tests::closed_loop`).
fn closed_loop_properties(
    name: &str,
    mode: Mode,
    runs: usize,
    steps: usize,
    tol: f64,
) -> (f64, f64) {
    let (sys, d) = setup(name);
    closed_loop(name, &sys, &d, mode, runs, steps, tol)
}

/// The bar of DESIGN.md §4.
const TOL: f64 = 1e-9;
const STEPS: usize = 200;

/// Scenarios per mode and shipped system (the bar for CI).
const RUNS: usize = 200;

#[test]
fn closed_loop_double_integrator_standard() {
    closed_loop_properties("double_integrator", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_double_integrator_extended() {
    closed_loop_properties("double_integrator", Mode::Extended, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_two_input_standard() {
    closed_loop_properties("two_input", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_two_input_extended() {
    closed_loop_properties("two_input", Mode::Extended, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_unstable_standard() {
    closed_loop_properties("unstable", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_unstable_extended() {
    closed_loop_properties("unstable", Mode::Extended, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_triple_integrator_standard() {
    closed_loop_properties("triple_integrator", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_triple_integrator_extended() {
    closed_loop_properties("triple_integrator", Mode::Extended, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_four_state_standard() {
    closed_loop_properties("four_state", Mode::Standard, RUNS, STEPS, TOL);
}
#[test]
fn closed_loop_four_state_extended() {
    closed_loop_properties("four_state", Mode::Extended, RUNS, STEPS, TOL);
}

/// The paper's section V-B claim, on every shipped double-integrator
/// scenario: extended IBT, free to reset x̃, tracks the *virtual* reference
/// at least as well as standard IBT (the sum of the governors' objectives).
/// On the state it wins only where the reference stays inside Ωv
/// (model_inside); README, "Standard or extended".
#[test]
fn extended_tracks_the_virtual_reference_better_on_shipped_scenarios() {
    let (sys, d) = setup("double_integrator");
    for name in ["paper", "model_inside", "steps", "sinusoid"] {
        let path = ibt_tests::data_dir().join(format!("scenarios/{name}.toml"));
        let sc = Scenario::from_file(&path, &sys.a, &sys.b).unwrap();
        let run = |mode| {
            let ctl =
                OnlineController::new(d.controller_data(&sys), mode, AlphaPolicy::NearestInner);
            simulate(&ctl, &sys.state, &sys.input, &sc).unwrap().1
        };
        let (std, ext) = (run(Mode::Standard), run(Mode::Extended));
        assert!(
            ext.virtual_cost <= std.virtual_cost,
            "{name}: virtual cost extended {} vs standard {}",
            ext.virtual_cost,
            std.virtual_cost
        );
        if name == "model_inside" {
            assert!(ext.cost <= std.cost, "{name}: {} vs {}", ext.cost, std.cost);
        }
    }
}

/// The soak: 10,000 random scenarios per mode on the paper's system
/// (`IBT_SOAK_RUNS` overrides the count), the two modes in parallel:
/// `cargo test --release -p ibt-tests --test online soak -- --ignored --nocapture`
fn soak(mode: Mode) {
    let runs = std::env::var("IBT_SOAK_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let (violation, excess) = closed_loop_properties("double_integrator", mode, runs, STEPS, TOL);
    println!("soak {mode:?}: {runs} scenarios × {STEPS} steps, worst violation {violation:.3e}, worst error excess {excess:.3e}");
}
#[test]
#[ignore = "soak run (long): cargo test --release -p ibt-tests --test online soak -- --ignored"]
fn soak_standard() {
    soak(Mode::Standard);
}
#[test]
#[ignore = "soak run (long): cargo test --release -p ibt-tests --test online soak -- --ignored"]
fn soak_extended() {
    soak(Mode::Extended);
}
