//! The C export, compiled by the system C compiler and run against the
//! Rust runtime on 10,000 points of `Ωv` per system and one inside every
//! region (both forms of `κ`): the same region, and
//! `c` and `κ` to the last bit (the C adds in the runtime's order and is
//! compiled without floating-point contraction).

use ibt::explicit::export;
use ibt_tests::{loaded_table, point_in_outer, shipped, Rng};
use std::process::{Command, Stdio};

/// Reads points (IBT_N numbers a line) on stdin; prints
/// `region c kappa1 .. kappam` for each, `%.17g` (round-trip exact).
const DRIVER: &str = r#"
#include <stdio.h>
#include "ibt_table.h"
int main(void) {
    double theta[IBT_N], kappa[IBT_M];
    for (;;) {
        int i, j, r;
        double c = 0.0;
        for (i = 0; i < IBT_N; i++)
            if (scanf("%lf", &theta[i]) != 1) return 0;
        r = ibt_locate(theta);
        for (j = 0; j < IBT_M; j++) kappa[j] = 0.0;
        if (r >= 0) c = ibt_eval(r, theta, kappa);
        printf("%d %.17g", r, c);
        for (j = 0; j < IBT_M; j++) printf(" %.17g", kappa[j]);
        printf("\n");
    }
}
"#;

#[test]
fn c_export_is_the_runtime_law() {
    let base = std::env::temp_dir().join(format!("ibt-export-{}", std::process::id()));
    for name in ["double_integrator", "two_input", "triple_integrator"] {
        let (sys, d) = shipped(name);
        let (e, _, t) = loaded_table(&sys, &d);
        let dir = base.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let (h, c) = export::c_files(&t);
        std::fs::write(dir.join("ibt_table.h"), h).unwrap();
        std::fs::write(dir.join("ibt_table.c"), c).unwrap();
        std::fs::write(dir.join("driver.c"), DRIVER).unwrap();
        let exe = dir.join("driver");
        let cc = Command::new("cc")
            .args([
                "-std=c99",
                "-O2",
                "-Wall",
                "-Wextra",
                "-pedantic",
                "-Werror",
                "-ffp-contract=off",
                "-o",
            ])
            .arg(&exe)
            .arg(dir.join("driver.c"))
            .arg(dir.join("ibt_table.c"))
            .output()
            .expect("the system C compiler (cc) runs");
        assert!(
            cc.status.success(),
            "{name}: cc failed:\n{}",
            String::from_utf8_lossy(&cc.stderr)
        );
        let mut rng = Rng::new(17);
        let mut points: Vec<Vec<f64>> = (0..10_000)
            .map(|_| {
                let g = rng.uniform();
                point_in_outer(&mut rng, &d, g).as_slice().to_vec()
            })
            .collect();
        // And a point inside every region (the mean of its vertices), so
        // that both forms of κ are evaluated: the triple integrator has
        // regions of each.
        points.extend(e.regions.iter().map(|r| {
            let mean = r.vertices.iter().sum::<nalgebra::DVector<f64>>() / r.vertices.len() as f64;
            mean.as_slice().to_vec()
        }));
        if name == "triple_integrator" {
            let affine = t.regions.iter().filter(|r| r.affine).count();
            assert!(
                affine > 0 && affine < t.regions.len(),
                "{name}: {affine} of {} regions affine: one form of κ goes untested",
                t.regions.len()
            );
        }
        let input: String = points
            .iter()
            .map(|p| {
                p.iter()
                    .map(|v| format!("{v:?}"))
                    .collect::<Vec<_>>()
                    .join(" ")
                    + "\n"
            })
            .collect();
        // From a file: a pipe both ways would fill up and deadlock.
        let points_file = dir.join("points.txt");
        std::fs::write(&points_file, input).unwrap();
        let out = Command::new(&exe)
            .stdin(Stdio::from(std::fs::File::open(&points_file).unwrap()))
            .output()
            .unwrap();
        assert!(out.status.success());
        let text = String::from_utf8(out.stdout).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), points.len(), "{name}: one line per point");
        let (mut kappa, mut scratch) = (vec![0.0; t.m()], vec![0.0; 2 * t.n()]);
        for (p, line) in points.iter().zip(&lines) {
            let f: Vec<&str> = line.split(' ').collect();
            let region: i64 = f[0].parse().unwrap();
            let k = t.locate(p).expect("every point of Ωv is located");
            assert_eq!(region, k as i64, "{name}: region at {p:?}");
            let c = t.eval(k, p, &mut kappa, &mut scratch);
            let c_c: f64 = f[1].parse().unwrap();
            assert_eq!(
                c_c.to_bits(),
                c.to_bits(),
                "{name}: c at {p:?}: {c_c} vs {c}"
            );
            for j in 0..t.m() {
                let k_c: f64 = f[2 + j].parse().unwrap();
                assert!(
                    k_c == kappa[j],
                    "{name}: κ{j} at {p:?}: {k_c} (C) vs {} (Rust)",
                    kappa[j]
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&base);
}
