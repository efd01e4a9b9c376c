//! `ibt generate SYSTEM -o TABLE [--threads N] [--json] [--cross-check]`.

use crate::Failure;
use ibt::explicit::table;
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// System file (TOML), e.g. data/systems/double_integrator.toml
    system: PathBuf,
    /// The table file to write (DESIGN.md §4; written to a temporary name,
    /// then renamed).
    #[arg(short, long, value_name = "TABLE")]
    output: PathBuf,
    /// Worker threads (default: one per core). The table's bytes do not
    /// depend on it.
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Print one JSON object: system, table, cells, ibc_pieces, regions,
    /// regions_merged, facets_per_region {min, mean, max}, bytes,
    /// generation_ms, checks.
    #[arg(long)]
    json: bool,
    /// Also build the IBC LP's critical regions a second way — a
    /// multi-parametric LP stepping between lexicographically optimal
    /// bases, independent of the Cayley polytope — and check the cells
    /// against it (regions, union, c*); a failure is exit status 1. Takes
    /// a few times the generation time.
    #[arg(long)]
    cross_check: bool,
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let sys = crate::load_system(&args.system)?;
    if args.threads == Some(0) {
        return Err(Failure::Input("--threads must be at least 1".into()));
    }
    let d = crate::design(&sys)?;
    if let Some(c) = d.certificates.iter().find(|c| !c.ok) {
        return Err(Failure::Internal(format!("certificate failed: {}", c.name)));
    }
    let mut e = crate::explicit(&sys, &d, args.threads)?;
    if args.cross_check {
        let outer = &d.outer_vertices.vertices;
        let cross = ibt::explicit::mplp::cross_check_cells(
            &e.ibc,
            d.inner.f(),
            d.outer.f(),
            outer,
            d.outer_volume,
        );
        e.checks.extend(cross);
    }
    let facets: Vec<usize> = e.regions.iter().map(|r| r.region.rows()).collect();
    let body = table::body(&sys, &d, &e);
    // The table is written even when a check fails, so that it can be
    // inspected; the exit status says it is not certified.
    // A table that cannot be written is the output path's fault: bad input.
    let bytes = table::write(&args.output, &body).map_err(Failure::Input)?;
    let (min, mean, max) = crate::facet_stats(&facets);
    // The regions whose κ the runtime evaluates as one affine map.
    let affine = e.regions.iter().filter(|r| r.affine).count();
    if args.json {
        let out = json!({
            "system": sys.name,
            "table": args.output.display().to_string(),
            "cells": e.ibc.cells.len(),
            "ibc_pieces": e.ibc.pieces.len(),
            "regions": e.regions.len(),
            "regions_merged": e.merged,
            "regions_affine": affine,
            "facets_per_region": {"min": min, "mean": mean, "max": max},
            "bytes": bytes,
            "generation_ms": e.elapsed.as_secs_f64() * 1e3,
            "checks": e.checks.iter().map(|c| json!({"name": c.name, "ok": c.ok, "excess": c.excess, "detail": c.detail})).collect::<Vec<_>>(),
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&out).expect("serializable")
        );
    } else {
        println!(
            "{}: {} IBC cells, {} pieces, {} regions ({affine} evaluated by an affine κ, {} after merging neighbours with the same law; facets per region {min}–{max}, mean {mean:.1}), {bytes} bytes in {} [{:.1} ms]",
            sys.name,
            e.ibc.cells.len(),
            e.ibc.pieces.len(),
            e.regions.len(),
            e.merged,
            args.output.display(),
            e.elapsed.as_secs_f64() * 1e3
        );
        crate::sets::print_checks(&e.checks);
    }
    if let Some(c) = e.checks.iter().find(|c| !c.ok) {
        return Err(Failure::Internal(format!("check failed: {}", c.name)));
    }
    Ok(())
}
