//! The table file: what the generator writes loads back unchanged and
//! evaluates as the generator's law; damaged bytes are always an error,
//! never a panic.

use ibt::explicit::{table, Explicit};
use ibt::sets::design::Design;
use ibt_runtime::table::{Table, TableError};
use ibt_tests::{point_in_outer, shipped, Rng};

fn table_bytes(name: &str) -> (Vec<u8>, Explicit, Design) {
    let (sys, d) = shipped(name);
    let e = Explicit::build(&sys, &d).expect("explicit law");
    let body = table::body(&sys, &d, &e);
    (Table::encode(&body).expect("encodes"), e, d)
}

/// The loaded table locates and evaluates points as the generator's own
/// regions do (sequential search in both; the same region, `c` and `κ` to
/// round-off).
#[test]
fn loaded_table_is_the_generated_law() {
    let (bytes, e, d) = table_bytes("two_input");
    let t = Table::from_bytes(&bytes).expect("loads");
    assert_eq!(t.regions.len(), e.regions.len());
    let mut rng = Rng::new(5);
    let (mut kappa, mut scratch) = (vec![0.0; t.m()], vec![0.0; 2 * t.n()]);
    for _ in 0..2000 {
        let t_gauge = rng.uniform();
        let theta = point_in_outer(&mut rng, &d, t_gauge);
        let k = t
            .locate_sequential(theta.as_slice(), 1e-9)
            .expect("located");
        assert!(e.regions[k].region.violation(&theta) <= 1e-9);
        let c = t.eval(k, theta.as_slice(), &mut kappa, &mut scratch);
        assert!((c - e.regions[k].c(&theta).clamp(0.0, 1.0)).abs() <= 1e-12);
        let want = e.kappa(k, &theta, &d);
        for j in 0..t.m() {
            assert!((kappa[j] - want[j]).abs() <= 1e-12, "κ at {theta}");
        }
    }
}

/// Each hyperplane once, and rightly so: the loaded regions' rows are the
/// generator's, bit for bit; and in 2-D a plane that only one side uses is
/// a supporting plane of `Ωv` (a facet on `∂Ωv`) — every interior facet is
/// one plane seen from both sides (`explicit::planes::share`). Not so on
/// the triple integrator: there 79 of 2,478 planes face a sliver dropped
/// as a shared boundary, or a vertex-LP split whose two sides were fitted
/// apart and agree to 1e-10 only, beyond the sharing's 1e-12.
#[test]
fn shared_planes_are_the_regions_rows() {
    for name in ["double_integrator", "two_input", "triple_integrator"] {
        let (sys, d) = shipped(name);
        let e = Explicit::build(&sys, &d).expect("explicit law");
        let body = table::body(&sys, &d, &e);
        let t = Table::from_bytes(&Table::encode(&body).expect("encodes")).expect("loads");
        let n = t.n();
        for (r, q) in t.regions.iter().zip(&e.regions) {
            for i in 0..q.region.rows() {
                for j in 0..n {
                    assert_eq!(r.h.row(i)[j].to_bits(), q.region.f()[(i, j)].to_bits());
                }
                assert_eq!(r.g[i].to_bits(), q.region.g()[i].to_bits());
            }
        }
        let planes = body.planes.len() / (n + 1);
        let mut sides = vec![(false, false); planes];
        for r in &body.regions {
            for &id in &r.rows {
                let k = id.unsigned_abs() as usize - 1;
                if id > 0 {
                    sides[k].0 = true;
                } else {
                    sides[k].1 = true;
                }
            }
        }
        let rows: usize = body.regions.iter().map(|r| r.rows.len()).sum();
        let mut boundary = 0;
        for (k, &(pos, neg)) in sides.iter().enumerate() {
            if pos && neg || n > 2 {
                continue;
            }
            boundary += 1;
            let p = &body.planes[k * (n + 1)..(k + 1) * (n + 1)];
            let sign = if pos { 1.0 } else { -1.0 };
            let slack = |v: &nalgebra::DVector<f64>| {
                sign * (p[..n].iter().zip(v.iter()).map(|(a, x)| a * x).sum::<f64>() - p[n])
            };
            let worst = d
                .outer_vertices
                .vertices
                .iter()
                .map(slack)
                .fold(f64::NEG_INFINITY, f64::max);
            let size = d
                .outer_vertices
                .vertices
                .iter()
                .map(|v| v.amax())
                .fold(0.0, f64::max);
            assert!(
                worst.abs() <= 1e-9 * size,
                "{name}: plane {k}, used from one side only, is not on ∂Ωv ({worst:.2e})"
            );
        }
        println!("{name}: {rows} rows, {planes} planes, {boundary} used from one side");
        assert!(planes < rows, "{name}: no plane is shared");
    }
}

/// Every truncation, every single-bit flip of the header and of a sample
/// of the body, and random byte strings: an error, never a panic or a
/// table. `IBT_DECODER_INPUTS` sets how many random inputs (10⁴ by
/// default; the 10⁶ in a release run).
#[test]
fn damaged_tables_are_always_refused() {
    let (bytes, _, _) = table_bytes("unstable");
    assert!(Table::from_bytes(&bytes).is_ok());
    for len in 0..bytes.len() {
        assert!(
            Table::from_bytes(&bytes[..len]).is_err(),
            "truncated to {len}"
        );
    }
    let mut rng = Rng::new(11);
    let flips: Vec<usize> = (0..40 * 8)
        .chain((0..2000).map(|_| rng.below(bytes.len() * 8)))
        .collect();
    for bit in flips {
        let mut b = bytes.clone();
        b[bit / 8] ^= 1 << (bit % 8);
        match Table::from_bytes(&b) {
            Err(_) => {}
            Ok(_) => panic!("a flip of bit {bit} went unnoticed"),
        }
    }
    let inputs: usize = std::env::var("IBT_DECODER_INPUTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    for k in 0..inputs {
        let len = rng.below(200);
        let mut b: Vec<u8> = (0..len).map(|_| rng.below(256) as u8).collect();
        // Half with a valid header prefix, so that the checks behind the
        // magic number are exercised too.
        if k % 2 == 0 && b.len() >= 12 {
            b[..8].copy_from_slice(b"IBTTABLE");
            b[8..12].copy_from_slice(&ibt_runtime::table::FORMAT_VERSION.to_le_bytes());
        }
        assert!(Table::from_bytes(&b).is_err());
    }
    // A body that is not a table but carries a valid checksum: the decoder,
    // not the checksum, refuses it.
    let mut forged = bytes[..40].to_vec();
    let junk = vec![0xffu8; 64];
    forged[24..32].copy_from_slice(&(junk.len() as u64).to_le_bytes());
    forged[32..40].copy_from_slice(&ibt_runtime::table::checksum(&junk).to_le_bytes());
    forged.extend_from_slice(&junk);
    assert_eq!(Table::from_bytes(&forged), Err(TableError::Decode));
}

/// Damaged bodies behind a valid header and checksum, so that the decoder
/// and the loader's checks — not the checksum — meet them: one to four
/// bit flips, byte overwrites, cuts or insertions. Each is refused, or
/// loads into a table that then locates and evaluates points without a
/// panic (a flipped digit of a coefficient is still a table).
fn mutated_bodies(count: usize) {
    let (bytes, _, _) = table_bytes("double_integrator");
    let body = &bytes[ibt_runtime::table::HEADER_LEN..];
    let mut rng = Rng::new(23);
    let (mut refused, mut loaded) = (0usize, 0usize);
    let (mut kappa, mut scratch) = (vec![0.0; 1], vec![0.0; 4]);
    for _ in 0..count {
        let mut b = body.to_vec();
        for _ in 0..1 + rng.below(4) {
            let at = rng.below(b.len().max(1));
            match rng.below(4) {
                0 => b[at] ^= 1 << rng.below(8),
                1 => b[at] = rng.below(256) as u8,
                2 => b.truncate(at),
                _ => b.insert(at, rng.below(256) as u8),
            }
            if b.is_empty() {
                b.push(0);
            }
        }
        let mut file = bytes[..ibt_runtime::table::HEADER_LEN].to_vec();
        file[24..32].copy_from_slice(&(b.len() as u64).to_le_bytes());
        file[32..40].copy_from_slice(&ibt_runtime::table::checksum(&b).to_le_bytes());
        file.extend_from_slice(&b);
        match Table::from_bytes(&file) {
            Err(_) => refused += 1,
            Ok(t) => {
                loaded += 1;
                for _ in 0..4 {
                    let p: Vec<f64> = (0..t.n()).map(|_| rng.range(-3.0, 3.0)).collect();
                    if let Some(k) = t.locate(&p) {
                        kappa.resize(t.m(), 0.0);
                        scratch.resize(2 * t.n(), 0.0);
                        t.eval(k, &p, &mut kappa, &mut scratch);
                    }
                }
            }
        }
    }
    println!("{count} damaged bodies: {refused} refused, {loaded} loaded and evaluated");
    assert!(
        refused > count / 2,
        "most damage is caught ({refused} of {count})"
    );
}

#[test]
fn damaged_bodies_are_refused_or_harmless() {
    mutated_bodies(10_000);
}

/// The million (release: about 15 s).
#[test]
#[ignore]
fn a_million_damaged_bodies() {
    mutated_bodies(1_000_000);
}
