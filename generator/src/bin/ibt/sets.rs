//! `ibt sets SYSTEM [--json]`.

use crate::Failure;
use ibt::geometry::polytope::Polytope;
use nalgebra::DMatrix;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args)]
pub struct Args {
    /// System file (TOML), e.g. data/systems/double_integrator.toml
    system: PathBuf,
    /// Print one JSON object: keys K, inner and outer (each {"F", "g", …}),
    /// certificates, timings_ms.
    #[arg(long)]
    json: bool,
    /// Stop with exit status 2 when an outer-set iterate has more facets
    /// than this (overrides the system file's outer.max_facets; default
    /// 20000).
    #[arg(long, value_name = "N")]
    max_facets: Option<usize>,
}

fn rows(m: &DMatrix<f64>) -> Value {
    json!((0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect::<Vec<f64>>())
        .collect::<Vec<_>>())
}

fn set_json(p: &Polytope, vertices: &[nalgebra::DVector<f64>], volume: f64) -> Value {
    let mut v = json!({
        "F": rows(p.f()),
        "g": p.g().iter().copied().collect::<Vec<f64>>(),
        "facets": p.rows(),
        "vertices": vertices.len(),
        "volume": volume,
    });
    // Vertex coordinates for pictures and checks (DESIGN.md §4: 2-D/3-D).
    if p.dim() <= 3 {
        v["V"] = json!(vertices
            .iter()
            .map(|x| x.iter().copied().collect::<Vec<f64>>())
            .collect::<Vec<_>>());
    }
    v
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let mut sys = crate::load_system(&args.system)?;
    if let Some(limit) = args.max_facets {
        sys.max_facets = limit;
    }
    let d = crate::design(&sys)?;
    if args.json {
        let out = json!({
            "system": sys.name,
            "n": sys.n(),
            "m": sys.m(),
            "K": rows(&d.lqr.k),
            "lqr": {"residual": d.lqr.residual, "closed_loop_radius": d.lqr.closed_loop_radius},
            "inner": set_json(&d.inner, &d.inner_vertices.vertices, d.inner_volume),
            "outer": set_json(&d.outer, &d.outer_vertices.vertices, d.outer_volume),
            "inner_steps": d.inner_steps,
            "outer_steps": d.outer_report.steps,
            "outer_converged": d.outer_report.converged,
            "certificates": d.certificates.iter().map(|c| json!({"name": c.name, "ok": c.ok, "excess": c.excess, "detail": c.detail})).collect::<Vec<_>>(),
            "timings_ms": {
                "lqr": ms(d.timings.lqr), "inner": ms(d.timings.inner),
                "outer": ms(d.timings.outer), "vertices": ms(d.timings.vertices),
                "certificates": ms(d.timings.certificates),
            },
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&out).expect("serializable")
        );
    } else {
        println!("system {}: n = {}, m = {}", sys.name, sys.n(), sys.m());
        println!(
            "LQR gain K = {:?}  (DARE residual {:.1e}, closed-loop spectral radius {:.4})  [{:.2} ms]",
            (0..d.lqr.k.nrows()).map(|i| d.lqr.k.row(i).iter().copied().collect::<Vec<_>>()).collect::<Vec<_>>(),
            d.lqr.residual,
            d.lqr.closed_loop_radius,
            ms(d.timings.lqr)
        );
        println!(
            "inner set Ωo = O∞:     {:4} facets, {:4} vertices, volume {:.6}  (determined after {} steps)  [{:.2} ms]",
            d.inner.rows(),
            d.inner_vertices.vertices.len(),
            d.inner_volume,
            d.inner_steps,
            ms(d.timings.inner)
        );
        println!(
            "outer set Ωv = C_{}(Ωo): {:4} facets, {:4} vertices, volume {:.6}  ({})  [{:.2} ms]",
            sys.steps,
            d.outer.rows(),
            d.outer_vertices.vertices.len(),
            d.outer_volume,
            if d.outer_report.converged {
                format!(
                    "converged after {} steps: maximal controlled invariant set",
                    d.outer_report.steps
                )
            } else {
                format!("{} steps, not yet converged", d.outer_report.steps)
            },
            ms(d.timings.outer)
        );
        println!("vertices and volumes  [{:.2} ms]", ms(d.timings.vertices));
        println!("certificates  [{:.2} ms]:", ms(d.timings.certificates));
        print_checks(&d.certificates);
    }
    if let Some(c) = d.certificates.iter().find(|c| !c.ok) {
        return Err(Failure::Internal(format!("certificate failed: {}", c.name)));
    }
    Ok(())
}

/// One line per certificate or check.
pub fn print_checks(checks: &[ibt::sets::certificate::Certificate]) {
    for c in checks {
        println!(
            "  {:4} {}  (worst excess {:.2e}){}",
            if c.ok { "ok" } else { "FAIL" },
            c.name,
            c.excess,
            c.detail
                .as_ref()
                .map(|d| format!(": {d}"))
                .unwrap_or_default()
        );
    }
}
