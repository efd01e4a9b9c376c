//! Point location: the table's hyperplane tree against sequential search,
//! the obviously correct location, on every region of every shipped
//! system and of random ones; and trees that lie about themselves are
//! refused at loading.

use ibt::explicit::{table, Explicit};
use ibt::sets::design::Design;
use ibt::system::System;
use ibt_runtime::locate::{Node, LOCATE_TOL};
use ibt_runtime::table::{Body, Table, TableError};
use ibt_tests::{loaded_table, point_in_outer, random_system_toml, shipped_systems, Rng};
use nalgebra::DVector;

/// Points of every region — its vertices (where fans of regions meet),
/// midpoints of its vertex pairs (on its facets and inside), random convex
/// combinations — and random points of `Ωv`: wherever sequential search
/// finds a region, so does the tree; where only one region holds the point
/// its leaf holds it, and it is that region. The leaf may miss only a point
/// where regions meet (then sequential search answers), at most once in a
/// thousand points.
fn assert_tree_is_sequential(name: &str, d: &Design, e: &Explicit, t: &Table, rng: &mut Rng) {
    let mut points: Vec<DVector<f64>> = Vec::new();
    for r in &e.regions {
        let v = r.vertices.clone();
        for (i, a) in v.iter().enumerate() {
            points.push(a.clone());
            for b in &v[i + 1..] {
                points.push((a + b) * 0.5);
            }
        }
        for _ in 0..20 {
            let w: Vec<f64> = v.iter().map(|_| rng.uniform()).collect();
            let s: f64 = w.iter().sum();
            let p = v
                .iter()
                .zip(&w)
                .fold(DVector::zeros(d.outer.dim()), |p, (a, wi)| p + a * *wi);
            points.push(p / s);
        }
    }
    for _ in 0..5000 {
        let g = rng.uniform();
        points.push(point_in_outer(rng, d, g));
    }
    let (mut unique, mut shared, mut fallbacks) = (0, 0, 0);
    for theta in &points {
        let theta = theta.as_slice();
        let Some(first) = t.locate_sequential(theta, LOCATE_TOL) else {
            continue;
        };
        let holders = t
            .regions
            .iter()
            .filter(|r| r.violation(theta) <= LOCATE_TOL)
            .count();
        let located = t.locate(theta).expect("a point of a region is never lost");
        assert!(t.regions[located].violation(theta) <= LOCATE_TOL);
        match t.locate_in_leaf(theta) {
            Some(leaf) => assert_eq!(leaf, located),
            None => {
                // Only where regions meet (an apex several splits pass
                // through, each read with round-off): then the runtime's
                // sequential fallback answers.
                assert!(
                    holders > 1,
                    "{name}: the tree's leaf {:?} misses {theta:?}, inside region {first} alone",
                    t.tree.leaf(theta)
                );
                assert_eq!(located, first);
                fallbacks += 1;
            }
        }
        if holders == 1 {
            assert_eq!(located, first, "{name}: at {theta:?}");
            unique += 1;
        } else {
            shared += 1;
        }
    }
    assert!(
        fallbacks * 1000 <= points.len(),
        "{name}: the sequential fallback answered {fallbacks} of {} points",
        points.len()
    );
    println!(
        "{name}: {} regions, tree depth {}, widest leaf {}; {unique} points in one region, {shared} shared, {fallbacks} answered by the fallback",
        t.regions.len(),
        t.tree.depth,
        t.tree.widest_leaf
    );
    assert!(
        unique > 0 && shared > 0,
        "{name}: the samples reach both cases"
    );
}

#[test]
fn tree_locates_as_sequential_search_on_every_shipped_system() {
    let mut rng = Rng::new(21);
    for (name, sys) in shipped_systems() {
        let d = Design::compute(&sys).unwrap_or_else(|e| panic!("{name}: {e}"));
        let (e, _, t) = loaded_table(&sys, &d);
        assert_tree_is_sequential(&name, &d, &e, &t, &mut rng);
    }
}

#[test]
fn tree_locates_as_sequential_search_on_random_systems() {
    let shapes = [(2, 1), (2, 2), (3, 1), (3, 2)];
    let mut rng = Rng::new(31);
    let mut tested = 0;
    for i in 0..6 {
        let (n, m) = shapes[i % shapes.len()];
        let text = random_system_toml(&mut rng, n, m);
        let Ok(sys) = System::from_toml(&text, "random") else {
            continue;
        };
        let Ok(d) = Design::compute(&sys) else {
            continue;
        };
        // A law that cannot be built is refused with its reason (the
        // explicit tests hold the generator to that); here only the tree
        // of a law that was built is under test.
        let Ok(e) = Explicit::build(&sys, &d) else {
            continue;
        };
        let body = table::body(&sys, &d, &e);
        let t = Table::from_bytes(&Table::encode(&body).expect("encodes")).expect("loads");
        assert_tree_is_sequential(&format!("random n={n} m={m}"), &d, &e, &t, &mut rng);
        tested += 1;
    }
    assert!(tested >= 4, "only {tested} random systems were usable");
}

/// A tree that would make a query index out of bounds, loop, or miss a
/// region, or that misstates its worst case, is refused with the table
/// (its checksum is valid: the loader's checks, not the checksum, catch
/// it).
#[test]
fn lying_trees_are_refused() {
    let (_, sys) = shipped_systems()
        .into_iter()
        .find(|(n, _)| n == "two_input")
        .expect("shipped");
    let d = Design::compute(&sys).expect("design");
    let (_, body, _) = loaded_table(&sys, &d);
    let split = body
        .tree
        .nodes
        .iter()
        .position(|n| matches!(n, Node::Split { .. }))
        .expect("a split");
    let leaf = body
        .tree
        .nodes
        .iter()
        .position(|n| matches!(n, Node::Leaf { .. }))
        .expect("a leaf");
    let regions = body.regions.len() as u32;
    type Lie = Box<dyn Fn(&mut Body)>;
    let lies: Vec<(&str, Lie)> = vec![
        (
            "a child before its parent",
            Box::new(move |b| {
                if let Node::Split { below, .. } = &mut b.tree.nodes[split] {
                    *below = split as u32;
                }
            }),
        ),
        (
            "a child beyond the nodes",
            Box::new(move |b| {
                let count = b.tree.nodes.len() as u32;
                if let Node::Split { above, .. } = &mut b.tree.nodes[split] {
                    *above = count;
                }
            }),
        ),
        (
            "a hyperplane that does not exist",
            Box::new(move |b| {
                if let Node::Split { plane, .. } = &mut b.tree.nodes[split] {
                    *plane = u32::MAX;
                }
            }),
        ),
        (
            "a leaf beyond the candidates",
            Box::new(move |b| {
                if let Node::Leaf { first, .. } = &mut b.tree.nodes[leaf] {
                    *first = u32::MAX;
                }
            }),
        ),
        (
            "a candidate that is not a region",
            Box::new(move |b| b.tree.candidates[0] = regions),
        ),
        (
            "a region in no leaf",
            Box::new(move |b| {
                let k = b.tree.candidates[0];
                for c in b.tree.candidates.iter_mut() {
                    if *c == k {
                        *c = (k + 1) % regions;
                    }
                }
            }),
        ),
        ("a false depth", Box::new(|b| b.tree.depth += 1)),
        ("a false widest leaf", Box::new(|b| b.tree.widest_leaf -= 1)),
        ("a NaN hyperplane", Box::new(|b| b.planes[0] = f64::NAN)),
        (
            "a split on a plane past the plane list",
            Box::new(|b| b.tree_planes[0] = i32::MAX),
        ),
        (
            "a region row on plane 0 (none: planes count from 1)",
            Box::new(|b| b.regions[0].rows[0] = 0),
        ),
        (
            "a negative tolerance",
            Box::new(|b| b.tree.tolerance = -1.0),
        ),
    ];
    for (what, lie) in lies {
        let mut b = body.clone();
        lie(&mut b);
        assert_ne!(b, body, "{what}: the lie changes the body");
        let bytes = Table::encode(&b).expect("encodes");
        match Table::from_bytes(&bytes) {
            // Refused for the tree, or for the plane list it shares with
            // the regions.
            Err(TableError::Inconsistent(field)) | Err(TableError::NonFinite(field)) => assert!(
                field.starts_with("tree") || field.contains("plane"),
                "{what}: refused for `{field}`"
            ),
            other => panic!("{what}: {other:?}"),
        }
    }
}
