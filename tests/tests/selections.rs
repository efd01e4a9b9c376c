//! The selections of DESIGN.md §3 for the LPs (10) and (17): `c` and `κ`
//! against clarabel's two stages on hand-built problems, and the
//! least-norm second stages in closed form where the optimal face is a
//! segment.

use ibt::online::reference::{solve_lp, solve_qp, RefStatus};
use ibt::online::{AlphaPolicy, Mode, OnlineController};
use ibt::sets::design::Design;
use ibt::system::System;
use ibt_tests::{point_in_outer, shipped, Rng};
use nalgebra::{DMatrix, DVector};

/// The LP selections (DESIGN.md §3) against clarabel on problems built here
/// from §2: (10) for `c*`, then `min ½‖Fv ρ‖²` over the optimal face; (17)
/// for `λ*`, then `min ½‖diag(gu)⁻¹Fu w‖²` (norms that no change of
/// coordinates alters). The face gets the smallest relaxation in
/// `FACE_ROOMS` on which clarabel succeeds. `c` must agree to 1e-7 and `κ`
/// to 1e-6·max|gu| (the explicit-vs-online bar of DESIGN.md §4); `c = 0`
/// exactly inside Ωo.
#[test]
fn lp_selections_match_clarabel() {
    // Relaxations of the optimal face tried in turn, the smallest first: the
    // least-norm point moves by up to ~50× the room (seen on two_input),
    // and clarabel needs some interior on faces reduced to a point.
    const FACE_ROOMS: [f64; 4] = [1e-10, 1e-9, 1e-8, 1e-7];
    let systems: Vec<System> = ["double_integrator", "two_input", "triple_integrator"]
        .iter()
        .map(|name| shipped(name).0)
        .collect();
    for sys in systems {
        let d = Design::compute(&sys).unwrap();
        let name = sys.name.as_str();
        let data = d.controller_data(&sys);
        let ctl = OnlineController::new(data.clone(), Mode::Standard, AlphaPolicy::Smallest);
        let (n, m) = (sys.n(), sys.m());
        let normalized = |p: &ibt::geometry::polytope::Polytope| {
            DMatrix::from_fn(p.rows(), p.dim(), |i, j| p.f()[(i, j)] / p.g()[i])
        };
        let (fv, fo) = (normalized(&d.outer), normalized(&d.inner));
        let gu_max = sys.input.g().amax();
        let no_rhs = DVector::<f64>::zeros(0);
        // min t, then min ½ z'Wz at t ≤ t* + room, for `G (z, t) ≤ h`.
        let two_stage = |g: &DMatrix<f64>, h: &DVector<f64>, weight: &DMatrix<f64>| {
            let k = g.ncols() - 1;
            let mut lin = DVector::zeros(k + 1);
            lin[k] = 1.0;
            let e = DMatrix::zeros(0, k + 1);
            let first = solve_lp(&lin, g, h, &e, &no_rhs);
            assert_eq!(first.status, RefStatus::Optimal, "{name}");
            let t_star = first.x[k];
            let mut g2 = g.clone().insert_row(g.nrows(), 0.0);
            g2[(g.nrows(), k)] = 1.0;
            let mut hess = DMatrix::zeros(k + 1, k + 1);
            hess.view_mut((0, 0), (k, k)).copy_from(weight);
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
            let (c_ref, rho_ref) = two_stage(&g, &h, &(fv.transpose() * &fv));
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
                let fu_n = DMatrix::from_fn(ru, m, |i, j| fu[(i, j)] / gu[i]);
                let (_, w) = two_stage(&g, &h, &(fu_n.transpose() * &fu_n));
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

/// The standard online controller of `A = a·I`, `B = I`, `K = k·I` in
/// the plane, `Ωv = [−2, 2]²`, `Ωo = [−1, 1]²`, `U = [−1, 1]²`, `Qg = I`.
fn boxes(a: f64, k: f64) -> OnlineController {
    use ibt_runtime::{ControllerData, Matrix, NormalizedPolytope};
    let square = |half: f64| {
        let h = 1.0 / half;
        NormalizedPolytope::new(
            Matrix::from_row_major(4, 2, vec![h, 0.0, -h, 0.0, 0.0, h, 0.0, -h]).unwrap(),
        )
    };
    let diagonal = |d: f64| Matrix::from_row_major(2, 2, vec![d, 0.0, 0.0, d]).unwrap();
    let data = ControllerData {
        a: diagonal(a),
        b: diagonal(1.0),
        k: diagonal(k),
        outer: square(2.0),
        inner: square(1.0),
        fu: Matrix::from_row_major(4, 2, vec![1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0]).unwrap(),
        gu: vec![1.0; 4],
        qg: diagonal(1.0),
    };
    OnlineController::new(data, Mode::Standard, AlphaPolicy::Smallest)
}

/// The second stage of (17) in closed form. With `A = B = I`,
/// `Ωv = [−2, 2]²` and `U = [−1, 1]²`, at the vertex-LP point `y = (2, t)`
/// the first coordinate binds: `2 + w1 ≥ 1` gives `λ* = 1/2` at
/// `w1 = −1`, and leaves `w2` anywhere in `[max(−1, −1 − t), min(1, 1 − t)]`
/// (`|t + w2| ≤ 1`); the least-norm point is `w2 = 0` for `|t| ≤ 1` and the
/// end nearest 0 beyond. (The LP alone may return any point of it.)
/// This replaces a double integrator with two identical actuators, whose
/// `B` of rank 1 the system file now refuses (DESIGN.md §3: the governor's
/// `ũ` is unique only for `B` of full column rank).
#[test]
fn vertex_second_stage_takes_the_least_norm_input() {
    let ctl = boxes(1.0, 0.5);
    for t in [-1.8, -1.0, -0.4, 0.0, 0.7, 1.0, 1.5] {
        let w = ctl.vertex_input(&DVector::from_vec(vec![2.0, t])).unwrap();
        let w2 = if t.abs() <= 1.0 {
            0.0
        } else {
            -t.signum() * (t.abs() - 1.0)
        };
        assert!(
            (w[0] + 1.0).abs() <= 1e-9 && (w[1] - w2).abs() <= 1e-9,
            "t = {t}: w = {w}, expected (−1, {w2})"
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
    let ctl = boxes(0.5, 0.2);
    for t in [-0.5, -0.3, 0.0, 0.2, 0.5] {
        let (c, rho) = ctl.ibc(&DVector::from_vec(vec![1.5, t])).unwrap();
        assert!((c - 0.5).abs() <= 1e-12, "t = {t}: c = {c}");
        assert!(
            (rho[0] - 1.0).abs() <= 1e-9 && rho[1].abs() <= 1e-9,
            "t = {t}: ρ = {rho}, expected (1, 0)"
        );
    }
}
