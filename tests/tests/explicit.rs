//! The explicit IBC LP (10) against independent computations: the online
//! controller's own LP and least-norm second stage at sample points, the
//! multi-parametric LP of lexicographically optimal bases (a second
//! construction of the cells), the volume of `Ωv` from its vertex list, and
//! a case solved by hand.

use ibt::explicit::check::{c_star, partition_checks, CheckData};
use ibt::explicit::ibc::{ibc_partition, IbcPartition, IbcPiece};
use ibt::explicit::mplp::{self, CriticalRegion};
use ibt::explicit::Explicit;
use ibt::online::{AlphaPolicy, Mode, OnlineController};
use ibt::sets::design::Design;
use ibt::system::System;
use ibt_tests::{
    bounding_box, in_other_units, point_in_outer, random_system_toml, shipped, shipped_systems, Rng,
};
use nalgebra::{DMatrix, DVector};

/// A point belongs to a piece when it violates no row by more than this
/// (the rows have unit norm; the systems are O(1) in size).
const ON_PIECE: f64 = 1e-9;
/// The deployed `c` against the envelope of the cells' laws (the exact
/// `c*` from the same cells, evaluated near each point), beyond the
/// round-off of the point itself times the steepest law there: both are
/// the cells' laws, so only round-off separates them.
const ENVELOPE_TOL: f64 = 1e-9;
/// DESIGN.md §4: `|c_exp − c_onl| ≤ 1e-7`.
const C_TOL: f64 = 1e-7;
/// `ρ` relative to the size of `Ωv`: the online end rule (`ρ = θ` at
/// `c* ≥ 1 − 1e-12`) and the explicit law differ there by the law's
/// round-off, amplified by at most the conditioning of a cell's faces.
const RHO_TOL: f64 = 1e-7;
/// The pieces' volumes add up to `vol(Ωv)` to this (issue 9).
const VOLUME_TOL: f64 = 1e-9;

fn partition(d: &Design) -> IbcPartition {
    ibc_partition(
        d.inner.f(),
        d.outer.f(),
        &d.inner_vertices.vertices,
        &d.outer_vertices.vertices,
    )
    .expect("the IBC partition")
}

/// Every piece containing `theta` (to `ON_PIECE`).
fn pieces_at<'a>(p: &'a IbcPartition, theta: &DVector<f64>) -> Vec<&'a IbcPiece> {
    p.pieces
        .iter()
        .filter(|q| q.region.violation(theta) <= ON_PIECE)
        .collect()
}

/// Sample points of Ωv: uniform in gauge, on ∂Ωv, within 1e-6 of it and
/// inside Ωo's scale.
fn samples(d: &Design, rng: &mut Rng, count: usize) -> Vec<DVector<f64>> {
    (0..count)
        .map(|k| {
            let t = match k % 4 {
                0 => rng.uniform(),
                1 => 1.0,
                2 => 1.0 - 1e-6 * rng.uniform(),
                _ => 0.3 * rng.uniform(),
            };
            point_in_outer(rng, d, t)
        })
        .collect()
}

/// The IBC partition of `d` (system `sys`, named `what` in messages)
/// against the online LP and second stage at `count` sample points: the
/// pieces cover Ωv, Ωo is one cell, and every piece holding a point (more
/// than one on a shared facet: c and ρ are continuous) gives the online
/// `c` and `ρ`.
fn assert_partition_is_online(what: &str, sys: &System, d: &Design, rng: &mut Rng, count: usize) {
    let p = partition(d);
    let total: f64 = p.pieces.iter().map(|q| q.volume).sum();
    assert!(
        (total / d.outer_volume - 1.0).abs() <= VOLUME_TOL,
        "{what}: the pieces cover {total} of vol(Ωv) = {}",
        d.outer_volume
    );
    assert_eq!(
        p.cells.iter().filter(|c| c.outer.is_empty()).count(),
        1,
        "{what}: one bottom cell"
    );
    let online = OnlineController::new(
        d.controller_data(sys),
        Mode::Standard,
        AlphaPolicy::Smallest,
    );
    let size = d
        .outer_vertices
        .vertices
        .iter()
        .map(|v| v.amax())
        .fold(0.0, f64::max);
    for theta in samples(d, rng, count) {
        let here = pieces_at(&p, &theta);
        assert!(!here.is_empty(), "{what}: θ = {theta} is in no piece");
        let (c, rho) = online.ibc(&theta).expect("online IBC LP");
        for q in here {
            assert!(
                (q.c(&theta) - c).abs() <= C_TOL,
                "{what}: c at {theta}: explicit {} online {c}",
                q.c(&theta)
            );
            let e = (q.rho(&theta) - &rho).amax();
            assert!(e <= RHO_TOL * size, "{what}: ρ at {theta} off by {e:.2e}");
        }
    }
}

#[test]
fn ibc_partition_is_the_online_lp_on_every_shipped_system() {
    let mut rng = Rng::new(9);
    for (name, sys) in shipped_systems() {
        let d = Design::compute(&sys).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_partition_is_online(&name, &sys, &d, &mut rng, 2000);
    }
}

/// A dense 4-state 2-input system nobody shipped, whose inputs differ by
/// 2·10⁴ in size (`data/bench/vehicle_lateral.toml`, 1,638 cells, 5,716
/// regions): it builds, every check of the partition passes, and its
/// cells' `c*` and `ρ` are the online LP's. Six generator defects, each
/// fixed on it, had stopped it loudly.
#[test]
fn a_vehicle_model_builds_and_passes_every_check() {
    let path = ibt_tests::data_dir()
        .join("bench")
        .join("vehicle_lateral.toml");
    let sys = System::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let d = Design::compute(&sys).expect("vehicle_lateral: sets");
    let e = Explicit::build(&sys, &d).unwrap_or_else(|err| panic!("vehicle_lateral: {err}"));
    for c in &e.checks {
        assert!(c.ok, "vehicle_lateral: {} fails ({:.2e})", c.name, c.excess);
    }
    let mut rng = Rng::new(17);
    assert_partition_is_online("vehicle_lateral", &sys, &d, &mut rng, 500);
}

#[test]
fn ibc_pieces_have_disjoint_interiors() {
    let (_, d) = shipped("triple_integrator");
    let p = partition(&d);
    let mut rng = Rng::new(4);
    for theta in samples(&d, &mut rng, 3000) {
        let inside = p
            .pieces
            .iter()
            .filter(|q| q.region.violation(&theta) < -ON_PIECE)
            .count();
        assert!(inside <= 1, "θ = {theta} is interior to {inside} pieces");
    }
}

#[test]
fn ibc_cells_do_not_depend_on_units() {
    let (sys, d) = shipped("double_integrator");
    let dx = DVector::from_vec(vec![1e-3, 1e4]);
    let du = DVector::from_vec(vec![1e2]);
    let other = in_other_units(&sys, &dx, &du);
    let d2 = Design::compute(&other).expect("design in other units");
    let (p, p2) = (partition(&d), partition(&d2));
    assert_eq!(p.cells.len(), p2.cells.len());
    let mut rng = Rng::new(2);
    for theta in samples(&d, &mut rng, 500) {
        // θ = Dx θ'.
        let theta2 = theta.component_div(&dx);
        let c = pieces_at(&p, &theta)[0].c(&theta);
        let q2 = pieces_at(&p2, &theta2);
        assert!(!q2.is_empty(), "θ' = {theta2} in no piece");
        let rho2 = q2[0].rho(&theta2).component_mul(&dx);
        assert!((q2[0].c(&theta2) - c).abs() <= 1e-9);
        assert!((rho2 - pieces_at(&p, &theta)[0].rho(&theta)).amax() <= 1e-9 * 2.6);
    }
}

/// The whole explicit law in other units (states ×1000 and ×0.01, inputs
/// ×0.001, the weights transformed to match): the same regions, and at the
/// same points `c` equal and `κ = Du κ'`, to 1e-9 relative.
#[test]
fn explicit_law_does_not_depend_on_units() {
    for name in ["double_integrator", "two_input"] {
        let (sys, d) = shipped(name);
        let dx = DVector::from_fn(sys.n(), |i, _| if i == 0 { 1e-3 } else { 1e2 });
        let du = DVector::from_element(sys.m(), 1e3);
        let other = in_other_units(&sys, &dx, &du);
        let d2 = Design::compute(&other).expect("design in other units");
        let (e, e2) = (
            Explicit::build(&sys, &d).expect("law"),
            Explicit::build(&other, &d2).expect("law in other units"),
        );
        assert_eq!(e.regions.len(), e2.regions.len(), "{name}");
        let gu = sys.input.g().amax();
        let mut rng = Rng::new(8);
        for theta in samples(&d, &mut rng, 1000) {
            let theta2 = theta.component_div(&dx);
            let (k, k2) = (e.locate(&theta, ON_PIECE)[0], e2.locate(&theta2, ON_PIECE));
            assert!(!k2.is_empty(), "{name}: θ' = {theta2} in no region");
            let (c, c2) = (e.regions[k].c(&theta), e2.regions[k2[0]].c(&theta2));
            assert!((c - c2).abs() <= 1e-9, "{name}: c {c} vs {c2}");
            let kappa = e.kappa(k, &theta, &d);
            let kappa2 = e2.kappa(k2[0], &theta2, &d2).component_mul(&du);
            assert!((kappa - kappa2).amax() <= 1e-9 * gu, "{name}: κ at {theta}");
        }
    }
}

/// The mpLP's critical regions over `Ωv`, seeded at the cells' centres
/// (where stepping might jump over a sliver), and the cross-check of the
/// cells against them, every certificate passing.
fn mplp_regions(
    what: &str,
    p: &IbcPartition,
    fo: &DMatrix<f64>,
    fv: &DMatrix<f64>,
    outer: &[DVector<f64>],
    outer_volume: f64,
) -> Vec<CriticalRegion> {
    let seeds = mplp::cell_centres(p);
    assert_eq!(
        seeds.len(),
        p.cells.len(),
        "{what}: a cell without a centre"
    );
    let regions = mplp::critical_regions(fo, fv, outer, &seeds)
        .unwrap_or_else(|e| panic!("{what}: the mpLP failed: {e}"));
    let sigma = ibt::geometry::hull::extent(outer);
    for c in mplp::cross_check(p, &regions, &sigma, outer_volume) {
        println!("{what}: {} {:.1e} {:?}", c.name, c.excess, c.detail);
        assert!(
            c.ok,
            "{what}: `{}` failed: {:.2e} {:?}",
            c.name, c.excess, c.detail
        );
    }
    regions
}

/// The second construction of the cells (issue 9): a multi-parametric LP
/// that steps between lexicographically optimal bases — no Cayley
/// polytope, no vertex lists of Ωo — gives regions that fill `Ωv`, each
/// inside one Cayley cell with that cell's `c*`, and fill every cell; and
/// at sample points its `c*` is the cells' (their upper envelope).
#[test]
fn mplp_regions_are_the_cayley_cells_on_every_shipped_system() {
    let mut rng = Rng::new(31);
    for (name, sys) in shipped_systems() {
        let d = Design::compute(&sys).unwrap();
        let p = partition(&d);
        let outer = &d.outer_vertices.vertices;
        let regions = mplp_regions(&name, &p, d.inner.f(), d.outer.f(), outer, d.outer_volume);
        println!(
            "{name}: {} cells, {} mpLP regions",
            p.cells.len(),
            regions.len()
        );
        let sigma = ibt::geometry::hull::extent(outer);
        let mut worst = 0.0f64;
        for theta in samples(&d, &mut rng, 2000) {
            let here = regions
                .iter()
                .min_by(|a, b| {
                    let (a, b) = (
                        a.region.scaled_violation(&theta, &sigma),
                        b.region.scaled_violation(&theta, &sigma),
                    );
                    a.total_cmp(&b)
                })
                .unwrap();
            assert!(
                here.region.scaled_violation(&theta, &sigma) <= ON_PIECE,
                "{name}: θ = {theta} in no mpLP region"
            );
            // Beyond the round-off of the law's terms at θ.
            let terms = here.c_law.component_mul(&theta).abs().sum() + here.c_offset.abs();
            let gap =
                (here.c(&theta) - c_star(&p, &theta, &sigma)).abs() - 8.0 * f64::EPSILON * terms;
            worst = worst.max(gap);
        }
        assert!(
            worst <= ENVELOPE_TOL,
            "{name}: mpLP c* against the cells' {worst:.2e}"
        );
    }
}

/// `Ωo = [−1, 1]²`, `Ωv = [−2, 2]²`: four trapezoid cells whose optimal
/// face is a segment, so the least-`‖Fv ρ‖` selection splits each into
/// pieces. On the cell `θ1 ≥ 1 + |θ2| − …` to the right, by hand:
/// `c = θ1 − 1`, `ρ1 = 2c`, and `ρ2` is the point of
/// `[θ2 − (1 − c), θ2 + (1 − c)] ∩ [−2c, 2c]` nearest 0.
#[test]
fn least_norm_selection_on_nested_squares_is_the_hand_solution() {
    let square = |r: f64| {
        let f = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0]) / r;
        let v = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
            .iter()
            .map(|&(a, b)| DVector::from_vec(vec![a * r, b * r]))
            .collect::<Vec<_>>();
        (f, v)
    };
    let (fo, vo) = square(1.0);
    let (fv, vv) = square(2.0);
    let p = ibc_partition(&fo, &fv, &vo, &vv).expect("nested squares");
    assert_eq!(p.cells.len(), 5, "Ωo and four trapezoids");
    assert!(
        p.pieces.len() > 5,
        "the trapezoids split: {} pieces",
        p.pieces.len()
    );
    let total: f64 = p.pieces.iter().map(|q| q.volume).sum();
    assert!((total - 16.0).abs() <= 1e-12 * 16.0, "volume {total}");
    // The mpLP: its lexicographic rule takes the least ρ2 on the right
    // trapezoid's optimal segment, max(θ2 − (1 − c), −2c) — two affine
    // pieces — and likewise on the others: 1 + 4·2 regions of single
    // bases, with disjoint interiors; on the right one c = θ1 − 1.
    let regions = mplp_regions("nested squares", &p, &fo, &fv, &vv, 16.0);
    assert_eq!(regions.len(), 9, "mpLP regions");
    for r in &regions {
        let centre =
            r.vertices.iter().fold(DVector::zeros(2), |s, v| s + v) / r.vertices.len() as f64;
        if centre[0] > 1.0 && centre[1].abs() < centre[0] {
            for v in &r.vertices {
                assert!((r.c(v) - (v[0] - 1.0)).abs() <= 1e-12, "mpLP c at {v}");
            }
        }
    }
    let mut rng = Rng::new(7);
    let mut checked = 0;
    while checked < 2000 {
        let theta = DVector::from_vec(vec![rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)]);
        let here = pieces_at(&p, &theta);
        assert!(!here.is_empty(), "θ = {theta} in no piece");
        // The right trapezoid: θ1 ≥ 1 and |θ2| ≤ θ1.
        if theta[0] < 1.0 || theta[1].abs() > theta[0] {
            continue;
        }
        checked += 1;
        let c = theta[0] - 1.0;
        let (lo, hi) = (
            (theta[1] - (1.0 - c)).max(-2.0 * c),
            (theta[1] + (1.0 - c)).min(2.0 * c),
        );
        let rho2 = 0.0f64.clamp(lo, hi);
        for q in here {
            assert!((q.c(&theta) - c).abs() <= 1e-12, "c at {theta}");
            let rho = q.rho(&theta);
            assert!(
                (rho[0] - 2.0 * c).abs() <= 1e-12 && (rho[1] - rho2).abs() <= 1e-12,
                "ρ at {theta}: {rho} against ({}, {rho2})",
                2.0 * c
            );
        }
    }
}

/// Systems nobody shipped (random `(A, B)`, boxes, weights; `n ∈ {2, 3}`,
/// `m ∈ {1, 2}`): the partition covers `Ωv` and is the online LP, the
/// composed law passes its checks and is the online controller.
#[test]
fn ibc_partition_on_random_systems() {
    let shapes = [(2, 1), (2, 2), (3, 1), (3, 2)];
    let mut rng = Rng::new(77);
    let (mut tested, mut built) = (0, 0);
    for i in 0..8 {
        let (n, m) = shapes[i % shapes.len()];
        let text = random_system_toml(&mut rng, n, m);
        let Ok(sys) = System::from_toml(&text, "random") else {
            continue;
        };
        let d = Design::compute(&sys).unwrap_or_else(|e| panic!("{text}\n{e}"));
        assert_partition_is_online(&text, &sys, &d, &mut rng, 400);
        mplp_regions(
            &text,
            &partition(&d),
            d.inner.f(),
            d.outer.f(),
            &d.outer_vertices.vertices,
            d.outer_volume,
        );
        // The whole law: its checks, and c, κ against the online controller
        // — or a failure that says what failed, never a wrong law.
        match Explicit::build(&sys, &d) {
            Ok(e) => {
                let regions = assert_law_is_online(&text, &sys, &d, &e, 2000);
                println!("random n={n} m={m}: {regions}");
                built += 1;
            }
            Err(err) => println!("random n={n} m={m}: the explicit law failed loudly: {err}"),
        }
        tested += 1;
    }
    assert!(
        tested >= 5,
        "only {tested} of 8 random systems were stabilizable"
    );
    // Every draw must build. (Two did not until the LP engine stopped
    // letting round-off entries set its column scales: one failed loudly
    // on a Chebyshev LP, one on a facet that `minimal` dropped.)
    assert_eq!(
        built, tested,
        "the explicit law built for only {built} of {tested}"
    );
}

/// The law `e` passes its own checks, and its `c`, `κ` are the online
/// controller's at `count` points of the four kinds (within the
/// tolerances of DESIGN.md §4). Returns a line of figures.
fn assert_law_is_online(
    text: &str,
    sys: &System,
    d: &Design,
    e: &Explicit,
    count: usize,
) -> String {
    for c in &e.checks {
        assert!(c.ok, "{text}\ncheck `{}` failed: {:.2e}", c.name, c.excess);
    }
    let points = equivalence_samples(d, e, count);
    let (worst_c, worst_k, raw_c, raw_k, refused, (deployed_c, deployed_k, envelope_c)) =
        law_differences(sys, d, e, &points);
    assert!(
        refused * 1_000 <= points.len(),
        "{text}\nthe online controller refused {refused} points"
    );
    assert!(
        worst_c <= C_TOL && worst_k <= KAPPA_TOL,
        "{text}\n|Δc| {worst_c:.2e}, |Δκ| {worst_k:.2e}"
    );
    assert!(
        deployed_c <= C_TOL && deployed_k <= KAPPA_TOL && envelope_c <= ENVELOPE_TOL,
        "{text}\ndeployed |Δc| {deployed_c:.2e}, |Δκ| {deployed_k:.2e}, c − c* {envelope_c:.2e}"
    );
    format!(
        "{} regions; |Δc| {raw_c:.1e}, |Δκ|/max|gu| {raw_k:.1e}",
        e.regions.len()
    )
}

/// Systems whose input reaches some states only through `A` (`B`'s first
/// rows zero: the Euler double integrator, a chain of three, random ones),
/// so that `Fv B` has zero rows, facets of `Ωv` that bound `θ` alone in
/// the vertex LP's selection. Every one must build and be the online
/// controller. (Until the selection's size of `z` left those rows out, a
/// `|h|/0` made every row of a law look negligible, and the Euler double
/// integrator failed: "1 pieces cover 1.86 of a domain of volume 2".)
#[test]
fn explicit_law_where_the_input_does_not_reach_every_state() {
    // Symmetric boxes `|x| ≤ x`, `|u| ≤ u`.
    let box_system = |a: &str, b: &str, x: &str, u: &str, q: &str, r: &str| {
        let neg = |v: &str| {
            v.split(", ")
                .map(|e| format!("-{e}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "a = {a}\nb = {b}\n[state]\nlower = [{}]\nupper = [{x}]\n[input]\nlower = [{}]\n\
             upper = [{u}]\n[lqr]\nq = {q}\nr = {r}\n[outer]\nsteps = 6\n",
            neg(x),
            neg(u)
        )
    };
    let mut systems = vec![
        box_system(
            "[[1.0, 0.1], [0.0, 1.0]]",
            "[[0.0], [0.1]]",
            "5.0, 2.0",
            "1.0",
            "[[1.0, 0.0], [0.0, 1.0]]",
            "[[1.0]]",
        ),
        box_system(
            "[[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 0.8]]",
            "[[0.0], [0.0], [0.2]]",
            "4.0, 1.5, 1.0",
            "1.0",
            "[[1.0, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.1]]",
            "[[0.5]]",
        ),
    ];
    let mut rng = Rng::new(31);
    for (n, m) in [(2, 1), (3, 1), (3, 2), (3, 1)] {
        systems.push(ibt_tests::random_system_toml_reaching(&mut rng, n, m, m));
    }
    let (mut built, mut unreached) = (0, 0);
    for text in &systems {
        let Ok(sys) = System::from_toml(text, "reaching") else {
            continue;
        };
        let d = Design::compute(&sys).unwrap_or_else(|e| panic!("{text}\n{e}"));
        // (A random `A` can turn every facet of `Ωv` off the state axes.)
        if (0..d.outer.rows()).any(|i| (d.outer.f().row(i) * &sys.b).amax() == 0.0) {
            unreached += 1;
        }
        let e = Explicit::build(&sys, &d).unwrap_or_else(|e| panic!("{text}\n{e}"));
        println!("{}", assert_law_is_online(text, &sys, &d, &e, 2000));
        built += 1;
    }
    assert!(
        built >= 5,
        "only {built} of {} systems were stabilizable",
        systems.len()
    );
    assert!(
        unreached >= 2,
        "only {unreached} systems have a facet of Ωv the input does not reach: \
         not the case under test"
    );
}

/// The largest slack, relative to `Ωv`'s extent, of a cell's row at the
/// cell's points on it, over the rows whose points all lie on a facet of
/// `Ωv` or `Ωo` (to `FACE_TOL`) or are exactly `n` (which fix a plane),
/// and how many such rows there are.
fn exact_row_misfit(d: &Design, p: &IbcPartition) -> (f64, usize) {
    use ibt::explicit::ibc::FACE_TOL;
    let sigma = ibt::geometry::hull::extent(&d.outer_vertices.vertices);
    let (mut worst, mut rows) = (0.0f64, 0);
    for cell in &p.cells {
        let slacks = cell.region.scaled_slacks(&cell.vertices, &sigma);
        for (r, on) in cell.on_row.iter().enumerate() {
            let on_facet = |f: &DMatrix<f64>| {
                (0..f.nrows()).any(|i| {
                    on.iter().all(|&k| {
                        (f.row(i).dot(&cell.vertices[k].transpose()) - 1.0).abs() <= FACE_TOL
                    })
                })
            };
            if on_facet(d.outer.f()) || on_facet(d.inner.f()) || on.len() == cell.region.dim() {
                rows += 1;
                worst = on
                    .iter()
                    .map(|&k| slacks[(r, k)].abs())
                    .fold(worst, f64::max);
            }
        }
    }
    (worst, rows)
}

/// A cell's face on a facet of `Ωv` through nearly collinear points (three
/// 4e-3 apart on a face 6 long, on a random 3-state system whose input
/// reaches one state): the cell's row there is the facet's own, holding
/// its points to round-off, on it and on every shipped system; so does a
/// row through exactly `n` points. (The hull's row came out tilted by
/// 3e-5, two points 9e-10 off it, and the law failed to build: "the
/// vertex-LP pieces cover 0 of 7.27e-7".) The law built is the online
/// controller.
#[test]
fn cell_faces_on_facets_of_the_sets_hold_their_points() {
    let text = ibt_tests::random_system_toml_reaching(&mut Rng::new(1), 3, 1, 1);
    let sys = System::from_toml(&text, "needle").expect("a valid system");
    let d = Design::compute(&sys).expect("the sets");
    let mut systems = vec![("needle".to_string(), sys, d)];
    for (name, sys) in shipped_systems() {
        let d = Design::compute(&sys).expect("the sets");
        systems.push((name, sys, d));
    }
    for (name, _, d) in &systems {
        let (worst, rows) = exact_row_misfit(d, &partition(d));
        assert!(
            rows > 0,
            "{name}: no cell face on a facet of the sets or of n points"
        );
        assert!(
            worst <= 1e-12,
            "{name}: a cell's row on a facet of the sets or through n points misses them by {worst:.2e}"
        );
    }
    let (_, sys, d) = &systems[0];
    let e = Explicit::build(sys, d).unwrap_or_else(|e| panic!("{text}\n{e}"));
    println!("{}", assert_law_is_online(&text, sys, d, &e, 2000));
}

/// On the regions marked affine (`law::choose_forms`) the composed law the
/// controller evaluates is the convex combination, which the other
/// regions keep, at random points inside each region: on every shipped
/// system and on the needle above, where the steep laws of thin cells miss
/// the IBC rows and the affine form alone differs by 1e-9 (and left `U`
/// by 1.05e-9 when every region took it). The bound, 1e-11·max|gu|, is ten
/// times what `AFFINE_TOL` lets through at a vertex times `|K θo|`.
#[test]
fn affine_regions_are_the_convex_combination() {
    let text = ibt_tests::random_system_toml_reaching(&mut Rng::new(1), 3, 1, 1);
    let needle = System::from_toml(&text, "needle").expect("a valid system");
    let mut systems = vec![("needle".to_string(), needle)];
    systems.extend(shipped_systems());
    let mut rng = Rng::new(41);
    for (name, sys) in &systems {
        let d = Design::compute(sys).expect("the sets");
        let e = Explicit::build(sys, &d).expect("explicit law");
        let sets = ibt::explicit::law::Sets::of(&d);
        let gu = sys.input.g().amax();
        let (mut affine, mut worst) = (0, 0.0f64);
        for r in e.regions.iter().filter(|r| r.affine) {
            affine += 1;
            let convex = ibt::explicit::law::Region {
                affine: false,
                ..r.clone()
            };
            for _ in 0..8 {
                let weights: Vec<f64> = r.vertices.iter().map(|_| rng.uniform()).collect();
                let total: f64 = weights.iter().sum();
                let p = r
                    .vertices
                    .iter()
                    .zip(&weights)
                    .fold(DVector::zeros(sys.n()), |s, (v, w)| s + v * (w / total));
                let dk = (r.kappa(&p, sets) - convex.kappa(&p, sets)).amax() / gu;
                worst = worst.max(dk);
            }
        }
        println!(
            "{name}: {affine} of {} regions affine, worst |Δκ|/max|gu| {worst:.2e}",
            e.regions.len()
        );
        assert!(affine > 0, "{name}: no region is affine");
        assert!(
            worst <= 1e-11,
            "{name}: an affine region's κ is {worst:.2e}·max|gu| off the convex combination"
        );
    }
}

/// The worst differences between the explicit law `e` and the online
/// controller at `points`, from every region holding each point: raw
/// (`|Δc|`, `‖Δκ‖∞/max|gu|`) and beyond the slope allowance (see
/// `THETA_ACCURACY`), how many points the online controller refused, and
/// the worst differences beyond the allowance as deployed (the runtime's
/// one region a point).
/// Spread over the cores, one online controller per worker.
fn law_differences(
    sys: &System,
    d: &Design,
    e: &Explicit,
    points: &[DVector<f64>],
) -> (f64, f64, f64, f64, usize, (f64, f64, f64)) {
    let gu = sys.input.g().amax();
    // The law as deployed: the table's bytes, loaded by the runtime, which
    // locates each point in one region and evaluates it there.
    let table = ibt_runtime::Table::from_bytes(
        &ibt_runtime::Table::encode(&ibt::explicit::table::body(sys, d, e)).expect("encodes"),
    )
    .expect("loads");
    let table = &table;
    let sigma = &ibt::geometry::hull::extent(&d.outer_vertices.vertices);
    let workers = std::thread::available_parallelism().map_or(1, |p| p.get());
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                scope.spawn(move || {
                    let online = OnlineController::new(
                        d.controller_data(sys),
                        Mode::Standard,
                        AlphaPolicy::Smallest,
                    );
                    let (mut worst_c, mut worst_k) = (0.0f64, 0.0f64);
                    let (mut raw_c, mut raw_k) = (0.0f64, 0.0f64);
                    let mut refused = 0usize;
                    let (mut deployed_c, mut deployed_k) = (0.0f64, 0.0f64);
                    let mut envelope_c = 0.0f64;
                    let (mut kappa_rt, mut scratch) =
                        (vec![0.0; table.m()], vec![0.0; 2 * table.n()]);
                    for theta in points.iter().skip(w).step_by(workers) {
                        let here = e.locate(theta, ON_PIECE);
                        assert!(
                            !here.is_empty(),
                            "{}: θ = {theta} is in no region",
                            sys.name
                        );
                        // Where the online controller refuses a point (a
                        // second stage it cannot solve exactly: loud, never
                        // wrong) there is nothing to compare; counted.
                        let Ok((c, rho)) = online.ibc(theta) else {
                            refused += 1;
                            continue;
                        };
                        let Ok(kappa) = online.kappa(theta, c, &rho) else {
                            refused += 1;
                            continue;
                        };
                        let k = table.locate(theta.as_slice()).expect("located");
                        let c_rt = table.eval(k, theta.as_slice(), &mut kappa_rt, &mut scratch);
                        // The online answer's own accuracy times the
                        // located region's slope (as below, with the point
                        // inside): on ∂Ωv in the cells of slope 1e6 the
                        // online c* read 0.9999977 where the envelope of
                        // the cells' laws — and the table — give 1.
                        let r = &e.regions[k];
                        let size = theta.amax().max(1.0);
                        let c_room = r.c_law.amax() * theta.len() as f64 * THETA_ACCURACY * size;
                        let k_room = r.kappa_law.amax() * theta.len() as f64 * RHO_ACCURACY * size;
                        let dk = kappa_rt
                            .iter()
                            .zip(kappa.iter())
                            .map(|(a, b)| (a - b).abs())
                            .fold(0.0, f64::max);
                        deployed_c = deployed_c.max((c_rt - c).abs() - c_room);
                        // And against the exact c*, the upper envelope of
                        // the IBC cells' laws: no point location, no
                        // composed regions, no allowance.
                        // Less the round-off of θ itself (ε·|θ|) times
                        // the steepest law there: on a facet between a cell
                        // of slope 1e6 and a shallow one, a point 1e-15 off
                        // the facet has laws 1e-9 apart.
                        let steepest = e
                            .ibc
                            .pieces
                            .iter()
                            .filter(|p| p.region.violation(theta) <= ON_PIECE)
                            .map(|p| p.c_law.amax())
                            .fold(0.0, f64::max);
                        let theta_room = steepest * theta.len() as f64 * f64::EPSILON * size;
                        envelope_c = envelope_c
                            .max((c_rt - c_star(&e.ibc, theta, sigma)).abs() - theta_room);
                        deployed_k = deployed_k.max((dk - k_room) / gu);
                        for k in here {
                            // The excess over what the point's own
                            // uncertainty allows: its distance outside
                            // the region (up to ON_PIECE) and the
                            // online LP's accuracy in θ (THETA_ACCURACY),
                            // times the law's slope — 1e4 on the cells
                            // where Ωo touches ∂Ωv, 1 to 10 elsewhere.
                            let r = &e.regions[k];
                            let outside = r.region.violation(theta).max(0.0);
                            let size = theta.amax().max(1.0);
                            let c_slope = r.c_law.amax() * theta.len() as f64;
                            let k_slope = r.kappa_law.amax() * theta.len() as f64;
                            let c_room = c_slope * (outside + THETA_ACCURACY * size);
                            let k_room = k_slope * (outside + RHO_ACCURACY * size);
                            let dc = (r.c(theta) - c).abs();
                            let dk = (e.kappa(k, theta, d) - &kappa).amax();
                            raw_c = raw_c.max(dc);
                            raw_k = raw_k.max(dk / gu);
                            worst_c = worst_c.max(dc - c_room);
                            worst_k = worst_k.max((dk - k_room) / gu);
                        }
                    }
                    (
                        worst_c,
                        worst_k,
                        raw_c,
                        raw_k,
                        refused,
                        (deployed_c, deployed_k, envelope_c),
                    )
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("worker")).fold(
            (
                0.0f64,
                0.0f64,
                0.0f64,
                0.0f64,
                0usize,
                (0.0f64, 0.0f64, 0.0f64),
            ),
            |a, b| {
                (
                    a.0.max(b.0),
                    a.1.max(b.1),
                    a.2.max(b.2),
                    a.3.max(b.3),
                    a.4 + b.4,
                    (a.5 .0.max(b.5 .0), a.5 .1.max(b.5 .1), a.5 .2.max(b.5 .2)),
                )
            },
        )
    })
}

/// DESIGN.md §4: `‖κ_exp − κ_onl‖∞ ≤ 1e-6·max|gu|`.
const KAPPA_TOL: f64 = 1e-6;
/// How precisely the online controller's answers pin the point down
/// (relative to `|θ|`): `c*` from the exact simplex to ~1e-11, `ρ` from a
/// second stage on the optimal face relaxed by the LP answer's own
/// residual (~1e-9) to ~1e-8.
/// `c` and `κ` carry the law's slope times that. It matters only on the
/// triple integrator's thin cells, where `c` climbs from 0 to 1 across
/// 3e-6 (slopes of 1e4, and 1e3 for `κ`): there the online `ρ` was 5e-9
/// off the exact one (the cell's vertex data) and `κ` 5e-6 off with it.
const THETA_ACCURACY: f64 = 1e-11;
const RHO_ACCURACY: f64 = 1e-8;

/// Points per shipped system (issue 9: at least 100,000);
/// `IBT_EQUIVALENCE_POINTS` changes it.
fn equivalence_points() -> usize {
    std::env::var("IBT_EQUIVALENCE_POINTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000)
}

/// The four kinds of points, a quarter each: uniform in `Ωv`
/// (rejection from its bounding box), on facets shared by two regions (a
/// random convex combination of a region facet's vertices, the facets on
/// `∂Ωv` left out), within 1e-6 of `∂Ωv` (and on it), and inside `Ωo`.
fn equivalence_samples(d: &Design, e: &Explicit, count: usize) -> Vec<DVector<f64>> {
    let mut rng = Rng::new(31);
    let n = d.outer.dim();
    let (lo, hi) = bounding_box(&d.outer);
    let (ilo, ihi) = bounding_box(&d.inner);
    let in_box =
        |rng: &mut Rng, lo: &[f64], hi: &[f64]| DVector::from_fn(n, |i, _| rng.range(lo[i], hi[i]));
    // The interior facets of every region, as vertex lists.
    let mut facets: Vec<Vec<DVector<f64>>> = Vec::new();
    for r in &e.regions {
        // The region's vertices on each of its rows (they are fitted
        // through them: `ibt::explicit::check`'s representation check).
        let size = r.vertices.iter().map(|v| v.amax()).fold(0.0, f64::max);
        for i in 0..r.region.rows() {
            let row = r.region.f().row(i).transpose();
            let pts: Vec<DVector<f64>> = r
                .vertices
                .iter()
                .filter(|v| (row.dot(v) - r.region.g()[i]).abs() <= 1e-10 * size)
                .cloned()
                .collect();
            let mid = pts.iter().fold(DVector::zeros(n), |s, p| s + p) / pts.len().max(1) as f64;
            if pts.len() >= n && (d.outer.f() * &mid).max() < 1.0 - 1e-9 {
                facets.push(pts);
            }
        }
    }
    (0..count)
        .map(|k| match k % 4 {
            0 => loop {
                let p = in_box(&mut rng, &lo, &hi);
                if (d.outer.f() * &p).max() <= 1.0 {
                    break p;
                }
            },
            1 if !facets.is_empty() => {
                let f = &facets[rng.below(facets.len())];
                let w: Vec<f64> = f.iter().map(|_| rng.uniform() + 1e-3).collect();
                let total: f64 = w.iter().sum();
                f.iter()
                    .zip(&w)
                    .fold(DVector::zeros(n), |s, (p, wi)| s + p * (wi / total))
            }
            2 | 1 => {
                let t = if k % 8 == 2 {
                    1.0
                } else {
                    1.0 - 1e-6 * rng.uniform()
                };
                point_in_outer(&mut rng, d, t)
            }
            _ => loop {
                let p = in_box(&mut rng, &ilo, &ihi);
                if (d.inner.f() * &p).max() <= 1.0 {
                    break p;
                }
            },
        })
        .collect()
}

/// The explicit law against the online controller (its own LPs and
/// second stages, solved afresh at each point): `c` and `κ` at points
/// uniform in gauge, on ∂Ωv, within 1e-6 of it and in Ωo's scale, from
/// every region that holds the point (so across shared facets too).
#[test]
fn explicit_law_is_the_online_controller_on_every_shipped_system() {
    for (name, sys) in shipped_systems() {
        let d = Design::compute(&sys).unwrap_or_else(|e| panic!("{name}: {e}"));
        let e = Explicit::build(&sys, &d).unwrap_or_else(|e| panic!("{name}: {e}"));
        for c in &e.checks {
            println!(
                "{name}: {} {} ({:.1e})",
                c.name,
                if c.ok { "ok" } else { "FAILED" },
                c.excess
            );
            assert!(
                c.ok,
                "{name}: check `{}` failed: {:.2e} {:?}",
                c.name, c.excess, c.detail
            );
        }
        let points = equivalence_samples(&d, &e, equivalence_points());
        let (worst_c, worst_k, raw_c, raw_k, refused, (deployed_c, deployed_k, envelope_c)) =
            law_differences(&sys, &d, &e, &points);
        // The reference must answer almost everywhere (seen: 1 refusal in
        // 100,000 points on the triple integrator).
        assert!(
            refused * 10_000 <= points.len(),
            "{name}: the online controller refused {refused} points"
        );
        println!(
            "{name}: {} regions, {} points ({refused} refused online); worst |Δc| {raw_c:.1e}, \
             |Δκ|/max|gu| {raw_k:.1e} (beyond the slope allowance: {worst_c:.1e}, {worst_k:.1e}); \
             as deployed (the runtime's region, beyond the allowance): {deployed_c:.1e}, {deployed_k:.1e}; \
             deployed c against the envelope of the cells' laws: {envelope_c:.1e}",
            e.regions.len(),
            points.len()
        );
        assert!(worst_c <= C_TOL, "{name}: |Δc| = {worst_c:.2e}");
        assert!(worst_k <= KAPPA_TOL, "{name}: |Δκ|/max|gu| = {worst_k:.2e}");
        // What a user gets: the table as the runtime loads, locates and
        // evaluates it.
        assert!(
            deployed_c <= C_TOL,
            "{name}: deployed |Δc| = {deployed_c:.2e}"
        );
        assert!(
            deployed_k <= KAPPA_TOL,
            "{name}: deployed |Δκ|/max|gu| = {deployed_k:.2e}"
        );
        assert!(
            envelope_c <= ENVELOPE_TOL,
            "{name}: deployed c − c* = {envelope_c:.2e}"
        );
    }
}

/// The checks fail on a law that is wrong: κ pushed out of U on one
/// region (and so apart from its neighbours'), and a region dropped.
#[test]
fn partition_checks_refuse_a_wrong_law() {
    let (sys, d) = shipped("double_integrator");
    let e = Explicit::build(&sys, &d).expect("explicit law");
    assert!(e.certified());
    let data = CheckData::of(&sys, &d);
    let failed = |regions: &[ibt::explicit::law::Region]| -> Vec<&'static str> {
        partition_checks(&e.ibc, regions, &data)
            .into_iter()
            .filter(|c| !c.ok)
            .map(|c| c.name)
            .collect()
    };
    let mut pushed = e.regions.clone();
    // A region away from Ωo, where w enters κ.
    let outer = pushed
        .iter()
        .position(|r| !e.ibc.cells[e.ibc.pieces[r.ibc_piece].cell].outer.is_empty())
        .expect("a region outside Ωo");
    // w₀ enters κ as w₀·c: the composed law moves with it.
    let push = 2.0 * sys.input.g().amax();
    let r = &mut pushed[outer];
    r.w_offset[0] += push;
    r.kappa_offset[0] += push * r.c_offset;
    for i in 0..r.c_law.len() {
        r.kappa_law[(0, i)] += push * r.c_law[i];
    }
    assert!(failed(&pushed).contains(&"κ ∈ U at every region vertex"));
    // And its neighbours see the jump at their shared vertices.
    assert!(failed(&pushed).contains(&"κ continuous across shared facets"));
    let dropped = &e.regions[1..];
    assert!(failed(dropped).contains(&"regions cover Ωv (volumes)"));
}

/// The table's law on the states the closed loop visits: along the online
/// trajectory of every shipped scenario (standard, extended with the
/// default smoothing), the controller with `c` and `κ` from the loaded
/// table gives, from the same state, virtual state and previous `ũ`, the
/// same `u` to 1e-6·max|gu| at every step. (Run apart, the two
/// trajectories drift: 1e-10 at a vertex of Ωv, amplified by the governor
/// where α ≈ 1e-12, reaches 3e-4 on `paper.toml` after 350 steps — the
/// governor is the same online QP in both, so this is the closed loop's
/// sensitivity, not the law's.)
#[test]
fn table_law_matches_online_step_by_step_in_closed_loop() {
    use ibt::sim::scenario::Scenario;
    use std::sync::Arc;
    for (name, sys) in shipped_systems() {
        let d = Design::compute(&sys).unwrap_or_else(|e| panic!("{name}: {e}"));
        let e = Explicit::build(&sys, &d).unwrap_or_else(|e| panic!("{name}: {e}"));
        let bytes = ibt_runtime::Table::encode(&ibt::explicit::table::body(&sys, &d, &e)).unwrap();
        let table = Arc::new(ibt_runtime::Table::from_bytes(&bytes).unwrap());
        let file = if name == "double_integrator" {
            "paper".to_string()
        } else {
            name.clone()
        };
        let path = ibt_tests::data_dir().join(format!("scenarios/{file}.toml"));
        let sc = Scenario::from_file(&path, &sys.a, &sys.b).unwrap();
        let gu = sys.input.g().amax();
        for (mode, mu) in [(Mode::Standard, 0.0), (Mode::Extended, 1.0)] {
            let make = || {
                OnlineController::new(d.controller_data(&sys), mode, AlphaPolicy::NearestInner)
                    .with_smoothing(mu)
                    .with_rate(2.0)
            };
            let (online, explicit) = (make(), make().with_law(table.clone()));
            let mut x = sc.x0.clone();
            let mut xt = match sc.virtual0 {
                ibt::sim::scenario::Virtual0::Origin => DVector::zeros(sys.n()),
                ibt::sim::scenario::Virtual0::State => sc.x0.clone(),
            };
            let mut prev: Option<DVector<f64>> = None;
            let mut worst = 0.0f64;
            for k in 0..sc.steps {
                let r = &sc.reference[k + 1];
                let so = online.step_after(&x, &xt, r, prev.as_ref()).unwrap();
                let se = explicit.step_after(&x, &xt, r, prev.as_ref()).unwrap();
                let du = (&so.u - &se.u).amax() / gu;
                worst = worst.max(du);
                assert!(
                    du <= KAPPA_TOL,
                    "{name} {mode:?} step {k}: u {} (online) vs {} (table)",
                    so.u,
                    se.u
                );
                x = &sys.a * &x + &sys.b * &so.u;
                xt = so.xt_next;
                prev = Some(so.ut);
            }
            println!(
                "{name} {mode:?}: {} steps, worst |Δu|/max|gu| {worst:.1e}",
                sc.steps
            );
        }
    }
}
