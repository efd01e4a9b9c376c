//! The reference governor, standard (7) and extended (11), against
//! independent computations: the full singular QP (7) and a hand-built (11)
//! in clarabel, and the closed-form α interval against clarabel's "min α"
//! and "max α".

use ibt::online::reference::{solve_lp, solve_qp, RefStatus};
use ibt::online::{AlphaPolicy, Mode, OnlineController};
use ibt::sets::design::Design;
use ibt_runtime::problem::{self, QpBuffers};
use ibt_tests::{point_in_outer, shipped, Rng};
use nalgebra::{DMatrix, DVector};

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
        &problem::GovernorWeights::new(data),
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
        let (sys, d) = shipped(name);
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

/// The extended governor (11) and its tie-break, built here from DESIGN.md
/// §2–3 independently of `ibt_runtime::problem` and solved by clarabel in
/// two stages — (11) itself, then the `x̃` nearest the previous prediction
/// in the `Qg` norm among its optimizers (`A x̃ + B ũ` fixed at clarabel's
/// optimum) — has the optimum the online controller selects, also with the
/// state on the boundary of `Ωv` (α = 1 forced). Because the standard
/// solution is feasible for (11), the extended objective never exceeds
/// the standard one at the same data.
#[test]
fn extended_governor_is_the_optimum_nearest_the_prediction() {
    for name in ["double_integrator", "two_input", "triple_integrator"] {
        let (sys, d) = shipped(name);
        let data = d.controller_data(&sys);
        let standard = OnlineController::new(data.clone(), Mode::Standard, AlphaPolicy::Smallest);
        let extended = OnlineController::new(data.clone(), Mode::Extended, AlphaPolicy::Smallest);
        let (n, m) = (sys.n(), sys.m());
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
        let qg = &sys.q_gov;
        let governor_cost =
            |xp: &DVector<f64>, r: &DVector<f64>| ((r - xp).transpose() * qg * (r - xp))[(0, 0)];
        let mut rng = Rng::new(29);
        for trial in 0..30 {
            let (mut x, xt, r) = governor_data(&mut rng, &d);
            // On ∂Ωv: the only feasible α is 1 and x̃ = 0 is forced.
            if trial % 3 == 0 {
                x = point_in_outer(&mut rng, &d, 1.0);
            }
            let v = n + m + 1;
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
            // Stage 1: (11a) = ‖r − [A B] z‖²_Qg.
            let mut hess = DMatrix::zeros(v, v);
            hess.view_mut((0, 0), (n + m, n + m))
                .copy_from(&(ab.transpose() * qg * &ab * 2.0));
            let mut lin = DVector::zeros(v);
            lin.rows_mut(0, n + m)
                .copy_from(&(ab.transpose() * qg * &r * -2.0));
            let none = (DMatrix::zeros(0, v), DVector::zeros(0));
            let first = solve_qp(Some(&hess), &lin, &g, &h, &none.0, &none.1);
            assert_eq!(first.status, RefStatus::Optimal, "{name}");
            let z1 = first.x.rows(0, n + m).into_owned();
            // Stage 2: ‖x̃ − x̃_pred‖²_Qg with [A B 0] z = [A B] z1.
            let mut hess2 = DMatrix::zeros(v, v);
            hess2.view_mut((0, 0), (n, n)).copy_from(&(qg * 2.0));
            let mut lin2 = DVector::zeros(v);
            lin2.rows_mut(0, n).copy_from(&(qg * &xt * -2.0));
            let mut e = DMatrix::zeros(n, v);
            e.columns_mut(0, n + m).copy_from(&ab);
            let second = solve_qp(Some(&hess2), &lin2, &g, &h, &e, &(&ab * &z1));
            assert_eq!(second.status, RefStatus::Optimal, "{name} trial {trial}");

            let ours = extended
                .step(&x, &xt, &r)
                .unwrap_or_else(|e| panic!("{name} trial {trial}: {e}"));
            assert!(ours.fallbacks.is_empty(), "{name}: {:?}", ours.fallbacks);
            let scale = 1.0 + xt.amax() + second.x.amax();
            let gap = (&ours.xt - second.x.rows(0, n)).amax();
            assert!(
                gap <= 1e-6 * scale,
                "{name} trial {trial}: x̃ {} vs two-stage clarabel {} (gap {gap:.2e})",
                ours.xt,
                second.x.rows(0, n)
            );
            let gap_u = (&ours.ut - second.x.rows(n, m)).amax();
            assert!(
                gap_u <= 1e-5 * (1.0 + gu.amax()),
                "{name}: ũ gap {gap_u:.2e}"
            );
            let j_ext = governor_cost(&ours.xt_next, &r);
            assert!(
                (j_ext - first.objective - r.dot(&(qg * &r))).abs() <= 1e-7 * (1.0 + j_ext),
                "{name}: extended objective {j_ext} vs clarabel {}",
                first.objective + r.dot(&(qg * &r))
            );
            // Against the standard governor at the same (x, x̃, r).
            if let Ok(ut) = standard.governor_standard(&x, &xt, &r) {
                let j_std = governor_cost(&(&sys.a * &xt + &sys.b * &ut), &r);
                assert!(
                    j_ext <= j_std + 1e-9 * (1.0 + j_std),
                    "{name}: extended {j_ext} above standard {j_std}"
                );
            }
        }
    }
}

/// The α interval in closed form equals "min α" and "max α" over (7c)–(7f)
/// at fixed ũ*, solved by clarabel.
#[test]
fn alpha_interval_matches_min_and_max_alpha() {
    for name in ["double_integrator", "two_input", "unstable"] {
        let (sys, d) = shipped(name);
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
