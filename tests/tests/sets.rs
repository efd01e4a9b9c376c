//! The inner and outer sets of every shipped system: certificates, and
//! comparisons with computations that share no set operation with ours.

#![allow(clippy::needless_range_loop)]

use ibt::geometry::polytope::Polytope;
use ibt::online::reference::{solve_lp, RefStatus};
use ibt::sets::design::Design;
use ibt::sets::invariant::pre;
use ibt::system::System;
use ibt_tests::{bounding_box, shipped_systems, Rng};
use nalgebra::{DMatrix, DVector};

/// Points within this gauge distance of a set's boundary are skipped in
/// membership comparisons: there, the answer depends on tolerances only.
const BOUNDARY_BAND: f64 = 1e-5;

fn designs() -> Vec<(String, System, Design)> {
    shipped_systems()
        .into_iter()
        .map(|(name, sys)| {
            let d = Design::compute(&sys).unwrap_or_else(|e| panic!("{name}: {e}"));
            (name, sys, d)
        })
        .collect()
}

fn gauge(p: &Polytope, x: &DVector<f64>) -> f64 {
    (p.f() * x).max().max(0.0)
}

#[test]
fn certificates_hold_on_every_shipped_system() {
    let all = designs();
    assert!(all.len() >= 5);
    for (name, sys, d) in &all {
        for c in &d.certificates {
            assert!(c.ok, "{name}: {} (excess {})", c.name, c.excess);
        }
        assert!(d.outer.contains(&d.inner).unwrap() && sys.state.contains(&d.outer).unwrap());
    }
    // The shipped set covers what the issue asks for.
    assert!(all.iter().any(|(_, s, _)| s.n() >= 3));
    assert!(all.iter().any(|(_, s, _)| s.n() >= 4));
    assert!(all.iter().any(|(_, s, _)| s.m() >= 2));
    assert!(all
        .iter()
        .any(|(_, s, _)| ibt::sets::lqr::spectral_radius(&s.a) > 1.0));
}

/// The paper's example: `C_10` has converged to the maximal controlled
/// invariant set (the recursion reached its fixed point).
#[test]
fn double_integrator_outer_set_has_converged() {
    let sys = shipped_systems()
        .into_iter()
        .find(|(n, _)| n == "double_integrator")
        .unwrap()
        .1;
    let d = Design::compute(&sys).unwrap();
    assert!(d.outer_report.converged);
}

/// Monte Carlo volume in the bounding box; the tolerance is 5 standard
/// errors of the estimate.
#[test]
fn volumes_match_monte_carlo() {
    let mut rng = Rng::new(7);
    for (name, _, d) in designs() {
        for (which, set) in [("inner", &d.inner), ("outer", &d.outer)] {
            let (lo, hi) = bounding_box(set);
            let box_vol: f64 = lo.iter().zip(&hi).map(|(l, h)| h - l).product();
            let samples = 200_000;
            let mut inside = 0usize;
            let mut x = DVector::zeros(set.dim());
            for _ in 0..samples {
                for i in 0..set.dim() {
                    x[i] = rng.range(lo[i], hi[i]);
                }
                if gauge(set, &x) <= 1.0 {
                    inside += 1;
                }
            }
            let frac = inside as f64 / samples as f64;
            let estimate = frac * box_vol;
            let sigma = box_vol * (frac * (1.0 - frac) / samples as f64).sqrt();
            let exact = set.volume().unwrap();
            assert!(
                (exact - estimate).abs() <= 5.0 * sigma,
                "{name} {which}: volume {exact} vs MC {estimate} ± {sigma}"
            );
        }
    }
}

/// `O∞` by simulation: a point is in `O∞` iff its closed-loop trajectory
/// stays admissible (checked over a horizon after which `(A−BK)^t` is
/// negligible).
#[test]
fn inner_set_matches_closed_loop_simulation() {
    let mut rng = Rng::new(11);
    for (name, sys, d) in designs() {
        let ak = &sys.a - &sys.b * &d.lqr.k;
        let horizon = (30.0_f64.ln() / (1.0 - d.lqr.closed_loop_radius)).ceil() as usize * 20;
        let (lo, hi) = bounding_box(&sys.state);
        let mut compared = 0;
        while compared < 1000 {
            let x0 = DVector::from_fn(sys.n(), |i, _| rng.range(lo[i], hi[i]));
            let g = gauge(&d.inner, &x0);
            if (g - 1.0).abs() < BOUNDARY_BAND || g > 3.0 {
                continue;
            }
            let mut x = x0.clone();
            let mut admissible = true;
            for _ in 0..horizon {
                let u = -(&d.lqr.k * &x);
                if sys.state.violation(&x) > 1e-12 || sys.input.violation(&u) > 1e-12 {
                    admissible = false;
                    break;
                }
                x = &ak * x;
            }
            assert_eq!(g <= 1.0, admissible, "{name}: x0 = {x0:?}, gauge {g}");
            compared += 1;
        }
    }
}

/// `C_N(Ωo)` membership by one LP in the input sequence (clarabel): `x0`
/// belongs iff some admissible inputs keep `x_1..x_N` in X and put `x_N`
/// in `Ωo`. No projection, no set recursion.
#[test]
fn outer_set_matches_direct_n_step_lp() {
    let mut rng = Rng::new(13);
    for (name, sys, d) in designs() {
        let (n, m, big_n) = (sys.n(), sys.m(), d.outer_report.steps);
        let (lo, hi) = bounding_box(&sys.state);
        let mut compared = 0;
        while compared < 200 {
            let x0 = DVector::from_fn(n, |i, _| rng.range(lo[i], hi[i]));
            let g = gauge(&d.outer, &x0);
            if (g - 1.0).abs() < BOUNDARY_BAND {
                continue;
            }
            // Stack: x_k = A^k x0 + Σ_j A^{k−1−j} B u_j.
            let (px, pu, po) = (sys.state.rows(), sys.input.rows(), d.inner.rows());
            let rows = big_n * pu + (big_n - 1) * px + po + px;
            let mut a = DMatrix::zeros(rows, big_n * m);
            let mut b = DVector::zeros(rows);
            let mut r = 0;
            for k in 0..big_n {
                a.view_mut((r, k * m), (pu, m)).copy_from(sys.input.f());
                b.rows_mut(r, pu).copy_from(sys.input.g());
                r += pu;
            }
            let mut ak_x0 = x0.clone();
            let mut blocks: Vec<DMatrix<f64>> = Vec::new(); // A^{k-1-j} B
            for k in 1..=big_n {
                ak_x0 = &sys.a * ak_x0;
                blocks.iter_mut().for_each(|blk| *blk = &sys.a * &*blk);
                blocks.push(sys.b.clone());
                let set = if k == big_n { &d.inner } else { &sys.state };
                let rows_k = set.rows();
                for (j, blk) in blocks.iter().enumerate() {
                    a.view_mut((r, j * m), (rows_k, m))
                        .copy_from(&(set.f() * blk));
                }
                b.rows_mut(r, rows_k)
                    .copy_from(&(set.g() - set.f() * &ak_x0));
                r += rows_k;
                if k == big_n {
                    // x_N ∈ X as well (implied by Ωo ⊂ X; kept for symmetry).
                    for (j, blk) in blocks.iter().enumerate() {
                        a.view_mut((r, j * m), (px, m))
                            .copy_from(&(sys.state.f() * blk));
                    }
                    b.rows_mut(r, px)
                        .copy_from(&(sys.state.g() - sys.state.f() * &ak_x0));
                    r += px;
                }
            }
            assert_eq!(r, rows);
            let in_x = sys.state.violation(&x0) <= 0.0;
            let s = solve_lp(
                &DVector::zeros(big_n * m),
                &a,
                &b,
                &DMatrix::zeros(0, big_n * m),
                &DVector::zeros(0),
            );
            let reachable = in_x && s.status == RefStatus::Optimal;
            assert!(
                matches!(s.status, RefStatus::Optimal | RefStatus::Infeasible),
                "{name}: clarabel {:?}",
                s.status
            );
            assert_eq!(g <= 1.0, reachable, "{name}: x0 = {x0:?}, gauge {g}");
            compared += 1;
        }
    }
}

/// All vertices of `{x : F x ≤ g}` by brute force over n-subsets of rows.
fn brute_force_vertices(p: &Polytope) -> Vec<DVector<f64>> {
    let (rows, n) = (p.rows(), p.dim());
    let mut out: Vec<DVector<f64>> = Vec::new();
    let mut idx: Vec<usize> = (0..n).collect();
    loop {
        let a = DMatrix::from_fn(n, n, |r, c| p.f()[(idx[r], c)]);
        let b = DVector::from_fn(n, |r, _| p.g()[idx[r]]);
        if let Some(x) = a.lu().solve(&b) {
            if p.violation(&x) <= 1e-9 && !out.iter().any(|v| (v - &x).amax() < 1e-7) {
                out.push(x);
            }
        }
        // Next combination.
        let mut i = n;
        while i > 0 && idx[i - 1] == rows - n + i - 1 {
            i -= 1;
        }
        if i == 0 {
            return out;
        }
        idx[i - 1] += 1;
        for j in i..n {
            idx[j] = idx[j - 1] + 1;
        }
    }
}

/// `Pre(Ωo) ∩ X` against the projection of the lifted polytope's vertices
/// (found by brute force): the vertices of a projection are projections of
/// vertices, so our vertices must be among them and all of them inside.
#[test]
fn pre_matches_projection_of_lifted_vertices() {
    for (name, sys0, d) in designs().into_iter().filter(|(_, s, _)| s.n() + s.m() <= 4) {
        // The system's box U (the zonotope path of `pre`) and, with two or
        // more inputs, U cut by a diagonal row (the lifted projection path).
        let mut inputs = vec![sys0.input.clone()];
        if sys0.m() >= 2 {
            let mut row = DMatrix::zeros(1, sys0.m());
            row.fill(1.0);
            let bound = 0.5 * sys0.input.g().iter().take(2).sum::<f64>();
            let cut = Polytope::new(row, DVector::from_element(1, bound)).unwrap();
            let u = sys0.input.intersect(&cut).unwrap();
            assert!(u.as_box().is_none());
            inputs.push(u);
        }
        for input in inputs {
            let sys = System {
                input,
                ..sys0.clone()
            };
            let ours = pre(&d.inner, &sys.a, &sys.b, &sys.input)
                .unwrap()
                .intersect(&sys.state)
                .unwrap();
            let ours_v = ours.vertices().unwrap();
            let (n, m) = (sys.n(), sys.m());
            // Lifted: F_S(Ax + Bu) ≤ g_S, F_u u ≤ g_u, F_x x ≤ g_x.
            let (ps, pu, px) = (d.inner.rows(), sys.input.rows(), sys.state.rows());
            let mut f = DMatrix::zeros(ps + pu + px, n + m);
            f.view_mut((0, 0), (ps, n))
                .copy_from(&(d.inner.f() * &sys.a));
            f.view_mut((0, n), (ps, m))
                .copy_from(&(d.inner.f() * &sys.b));
            f.view_mut((ps, n), (pu, m)).copy_from(sys.input.f());
            f.view_mut((ps + pu, 0), (px, n)).copy_from(sys.state.f());
            let g = DVector::from_iterator(
                ps + pu + px,
                d.inner
                    .g()
                    .iter()
                    .chain(sys.input.g().iter())
                    .chain(sys.state.g().iter())
                    .copied(),
            );
            let lifted = Polytope::new(f, g).unwrap();
            let projected: Vec<DVector<f64>> = brute_force_vertices(&lifted)
                .iter()
                .map(|v| v.rows(0, n).into_owned())
                .collect();
            for v in &ours_v {
                assert!(
                    projected.iter().any(|w| (w - v).amax() < 1e-6),
                    "{name}: vertex {v:?} is not a projected vertex"
                );
            }
            for w in &projected {
                assert!(
                    ours.violation(w) <= 1e-7,
                    "{name}: projected vertex {w:?} outside Pre ∩ X"
                );
            }
        }
    }
}

/// Random polytopes in 2–4 dimensions: double-description vertices equal
/// the brute-force ones.
#[test]
fn vertex_enumeration_matches_brute_force() {
    let mut rng = Rng::new(5);
    for t in 0..60 {
        let n = 2 + t % 3;
        let rows = n + 2 + rng.below(10);
        // Rows around the origin with g > 0: bounded once normals surround 0.
        let mut f = rng.matrix(rows, n);
        let mut g = DVector::from_fn(rows, |_, _| 0.5 + rng.uniform());
        // Guarantee boundedness with a box.
        let b = Polytope::from_box(&vec![-2.0; n], &vec![2.0; n]);
        f = f.insert_rows(rows, 2 * n, 0.0);
        f.view_mut((rows, 0), (2 * n, n)).copy_from(b.f());
        g = g.insert_rows(rows, 2 * n, 0.0);
        g.rows_mut(rows, 2 * n).copy_from(b.g());
        let p = Polytope::new(f, g).unwrap();
        let ours = p.vertices().unwrap();
        let brute = brute_force_vertices(&p);
        assert_eq!(ours.len(), brute.len(), "polytope {t}");
        for v in &ours {
            assert!(brute.iter().any(|w| (w - v).amax() < 1e-7), "polytope {t}");
        }
    }
}

/// Degenerate polytopes, where a vertex walk through tolerance-defined
/// tight sets can go wrong: vertices where many facets meet, weakly
/// redundant rows through vertices, duplicated and rescaled rows, nearly
/// parallel facets (a sliver). The walk's vertices equal the brute-force
/// ones, and the vertex-list certificate accepts them.
#[test]
fn vertex_walk_is_right_on_degenerate_polytopes() {
    let mut cases: Vec<(&str, Polytope)> = Vec::new();
    // A pyramid over a 12-gon: 12 facets through the apex.
    let k = 12;
    let mut f = DMatrix::zeros(k + 1, 3);
    let mut g = DVector::zeros(k + 1);
    for i in 0..k {
        let t = 2.0 * std::f64::consts::PI * i as f64 / k as f64;
        f[(i, 0)] = t.cos();
        f[(i, 1)] = t.sin();
        f[(i, 2)] = 1.0;
        g[i] = 1.0;
    }
    f[(k, 2)] = -1.0;
    g[k] = 1.0;
    cases.push(("pyramid", Polytope::new(f, g).unwrap()));
    // The cube with rows through its corners and edges, and repeats.
    let cube = Polytope::from_box(&[-1.0; 3], &[1.0; 3]);
    let extra = Polytope::new(
        DMatrix::from_row_slice(
            5,
            3,
            &[
                1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 2.0, 0.0, 0.0, -1.0, -1.0, 1.0, 0.0, 3.0, 3.0,
            ],
        ),
        DVector::from_vec(vec![3.0, 2.0, 2.0, 3.0, 6.0]),
    )
    .unwrap();
    cases.push((
        "cube with weakly redundant rows",
        cube.intersect(&extra).unwrap(),
    ));
    // A sliver: the square cut by two nearly parallel lines 1e-5 apart in
    // angle, meeting inside it.
    let e = 1e-5;
    let sliver = Polytope::new(
        DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0 + e]),
        DVector::from_vec(vec![1.0, 1.0]),
    )
    .unwrap();
    let square = Polytope::from_box(&[-1.0; 2], &[1.0; 2]);
    cases.push(("sliver", square.intersect(&sliver).unwrap()));
    // A 4-D cross-polytope (16 facets, each vertex on 8 of them).
    let mut rows = Vec::new();
    for s in 0..16u32 {
        rows.extend((0..4).map(|j| if s >> j & 1 == 1 { 1.0 } else { -1.0 }));
    }
    let cross = Polytope::new(
        DMatrix::from_row_slice(16, 4, &rows),
        DVector::from_element(16, 1.0),
    )
    .unwrap();
    cases.push(("cross-polytope", cross));
    for (name, p) in &cases {
        let vrep = ibt::geometry::hull::vertices(p).unwrap();
        let brute = brute_force_vertices(p);
        assert_eq!(vrep.vertices.len(), brute.len(), "{name}");
        for v in &vrep.vertices {
            assert!(brute.iter().any(|w| (w - v).amax() < 1e-9), "{name}: {v}");
        }
        let minimal = p.minimal().unwrap();
        let vrep = ibt::geometry::hull::vertices(&minimal).unwrap();
        let c = ibt::sets::certificate::vertex_list("test", &minimal, &vrep);
        assert!(c.ok, "{name}: {:?}", c.detail);
    }
}

/// The independent volume check holds for the reported volumes and fails
/// for volumes 5% off on every shipped set, and for the volume the old
/// vertex enumeration reported on the triple integrator at N = 10 (21.76
/// for 75.39, with its certificates "ok"); on a box, which the estimate's
/// points all fall in (until its deviation had a floor, a random 2-state
/// system whose `Ωo` is all of `X` failed with the right volume).
#[test]
fn volume_certificate_rejects_wrong_volumes() {
    use ibt::sets::certificate::volume;
    for (name, sys) in ibt_tests::shipped_systems() {
        let d = Design::compute(&sys).unwrap();
        for (p, v) in [(&d.inner, d.inner_volume), (&d.outer, d.outer_volume)] {
            assert!(volume("v", p, v).unwrap().ok, "{name}: the right volume");
            for wrong in [0.95 * v, 1.05 * v] {
                assert!(
                    !volume("v", p, wrong).unwrap().ok,
                    "{name}: volume {wrong} for {v}"
                );
            }
        }
    }
    // A set that fills its box: every point of the estimate inside.
    let b = Polytope::new(
        DMatrix::from_row_slice(4, 2, &[1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0]),
        DVector::from_row_slice(&[3.0, 1.0, 2.0, 2.0]),
    )
    .unwrap();
    assert!(volume("box", &b, 16.0).unwrap().ok, "a box: 4 × 4");
    for wrong in [0.95 * 16.0, 1.05 * 16.0] {
        assert!(!volume("box", &b, wrong).unwrap().ok, "a box: {wrong}");
    }
    let (mut sys, _) = ibt_tests::shipped("triple_integrator");
    sys.steps = 10;
    let d = Design::compute(&sys).unwrap();
    assert!((d.outer_volume - 75.389).abs() < 1e-3);
    assert!(!volume("v", &d.outer, 21.76).unwrap().ok);
}

/// The vertex-list certificate fails on what it exists to catch: a vertex
/// missing, a point that is not a vertex, a vertex moved off its facets,
/// and a row moved so that it is no longer a facet of the listed vertices.
#[test]
fn vertex_list_certificate_rejects_wrong_lists() {
    use ibt::sets::certificate::vertex_list;
    for name in ["triple_integrator", "two_input", "four_state"] {
        let (_, d) = ibt_tests::shipped(name);
        let (p, v) = (&d.outer, &d.outer_vertices);
        assert!(vertex_list("x", p, v).ok, "{name}: the complete list");
        // One vertex missing (each of several).
        for k in (0..v.vertices.len()).step_by(v.vertices.len() / 5 + 1) {
            let mut w = v.clone();
            w.vertices.remove(k);
            w.incidence.remove(k);
            assert!(!vertex_list("x", p, &w).ok, "{name}: vertex {k} missing");
        }
        // An interior point listed as a vertex.
        let mut w = v.clone();
        let centre = v
            .vertices
            .iter()
            .fold(DVector::zeros(p.dim()), |s, x| s + x)
            / v.vertices.len() as f64;
        w.vertices.push(centre);
        w.incidence.push(Vec::new());
        assert!(!vertex_list("x", p, &w).ok, "{name}: interior point");
        // A vertex moved outward by 1e-6 of the set's size.
        let mut w = v.clone();
        w.vertices[0] *= 1.0 + 1e-6;
        assert!(!vertex_list("x", p, &w).ok, "{name}: moved vertex");
        // A facet moved outward: the listed vertices no longer lie on it.
        let mut g = p.g().clone();
        g[0] *= 1.0 + 1e-6;
        let q = Polytope::new(p.f().clone(), g).unwrap();
        assert!(!vertex_list("x", &q, v).ok, "{name}: moved facet");
    }
}

/// The shipped triple integrator at every horizon up to 15: every
/// certificate holds, and at N = 9 and 10 the sizes and volumes are those
/// of an independent computation (qhull on Fourier–Motzkin projections, in
/// the issue that asked for this check).
#[test]
fn triple_integrator_at_every_horizon() {
    let (base, _) = ibt_tests::shipped("triple_integrator");
    for steps in 1..=15 {
        let sys = System {
            steps,
            ..base.clone()
        };
        let d = Design::compute(&sys).unwrap_or_else(|e| panic!("N = {steps}: {e}"));
        for c in &d.certificates {
            assert!(c.ok, "N = {steps}: {} ({:?})", c.name, c.detail);
        }
        let expected = match steps {
            9 => Some((306, 378, 73.234)),
            10 => Some((344, 420, 75.389)),
            _ => None,
        };
        if let Some((facets, vertices, volume)) = expected {
            assert_eq!(d.outer.rows(), facets, "N = {steps}");
            assert_eq!(d.outer_vertices.vertices.len(), vertices, "N = {steps}");
            assert!(
                (d.outer_volume - volume).abs() < 1e-3,
                "N = {steps}: {}",
                d.outer_volume
            );
        }
    }
}

/// The same system in other units gives the same sets, transformed: `X`
/// and `U` scaled together by 1e-9 … 1e9, and a diagonal change of state
/// and input coordinates (`x = D x'`, `u = E u'`, with `A`, `B`, the sets
/// and the weights transformed). Facet and vertex counts are equal, `K`,
/// the support functions and the volume agree to 1e-9 relative.
#[test]
fn units_do_not_matter() {
    let mut rng = Rng::new(77);
    for (name, sys) in shipped_systems() {
        let d = Design::compute(&sys).unwrap();
        let (n, m) = (sys.n(), sys.m());
        let mut changes: Vec<(DVector<f64>, DVector<f64>)> = [1e-9, 3.7e-5, 1e9]
            .iter()
            .map(|&s| (DVector::from_element(n, s), DVector::from_element(m, s)))
            .collect();
        changes.push((
            DVector::from_fn(n, |i, _| [1000.0, 0.01, 7.0, 0.3][i % 4]),
            DVector::from_fn(m, |i, _| [0.001, 50.0][i % 2]),
        ));
        for (dx, du) in &changes {
            let (dxm, dui) = (
                DMatrix::from_diagonal(dx),
                DMatrix::from_diagonal(&du.map(|v| 1.0 / v)),
            );
            let other = ibt_tests::in_other_units(&sys, dx, du);
            let e = Design::compute(&other).unwrap_or_else(|e| panic!("{name} {dx}: {e}"));
            let what = format!("{name}, x = diag({:?}) x'", dx.as_slice());
            assert!(e.certified(), "{what}");
            assert_eq!(e.inner.rows(), d.inner.rows(), "{what}");
            assert_eq!(e.outer.rows(), d.outer.rows(), "{what}");
            assert_eq!(
                e.outer_vertices.vertices.len(),
                d.outer_vertices.vertices.len(),
                "{what}"
            );
            let det: f64 = dx.iter().product();
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(f64::MIN_POSITIVE);
            assert!(
                rel(e.outer_volume * det, d.outer_volume) < 1e-9,
                "{what}: volume"
            );
            assert!(
                rel(e.inner_volume * det, d.inner_volume) < 1e-9,
                "{what}: volume"
            );
            // K' = Du⁻¹ K Dx.
            let k = &dui * &d.lqr.k * &dxm;
            assert!((&e.lqr.k - &k).amax() <= 1e-9 * k.amax(), "{what}: K");
            // h_{Ω'}(Dx c) = h_Ω(c) for random directions c.
            for _ in 0..10 {
                let c = rng.vector(n);
                for (p, q) in [(&d.outer, &e.outer), (&d.inner, &e.inner)] {
                    let (h, h2) = (support(p, &c), support(q, &(&dxm * &c)));
                    assert!(rel(h2, h) < 1e-9, "{what}: support {h} vs {h2}");
                }
            }
        }
    }
}

fn support(p: &Polytope, c: &DVector<f64>) -> f64 {
    match p.support(c).unwrap() {
        ibt::geometry::polytope::Support::Finite(h) => h,
        other => panic!("support {other:?}"),
    }
}
