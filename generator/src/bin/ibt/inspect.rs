//! `ibt inspect TABLE [--json]`.

use crate::Failure;
use ibt_runtime::Table;
use serde_json::json;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// A table file written by `ibt generate`.
    table: PathBuf,
    /// Print one JSON object: system, n, m, regions, facets_per_region
    /// {min, mean, max}, outer_facets, inner_facets, bytes, point_location
    /// {structure, depth, widest_leaf, nodes, worst_case_region_tests,
    /// worst_case_rows}, checks. (The generation time is not in the table, whose bytes depend
    /// on the system alone; `ibt generate` prints it.)
    #[arg(long)]
    json: bool,
}

/// Reads and validates a table; a missing, truncated, corrupted or foreign
/// file is bad input (exit 2).
pub fn load(path: &Path) -> Result<(Table, usize), Failure> {
    let bytes =
        std::fs::read(path).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
    let table = Table::from_bytes(&bytes)
        .map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
    Ok((table, bytes.len()))
}

/// [`load`], refusing a table that is not certified (one of the
/// generator's checks failed when it was written): for the commands that
/// run, verify, time or export its law. An internal failure (exit 1), as
/// the failed check was; `ibt inspect` still reads the table.
pub fn load_certified(path: &Path) -> Result<(Table, usize), Failure> {
    let (table, bytes) = load(path)?;
    if let Some(check) = table.failed_check() {
        let what = if table.checks.is_empty() {
            "it records no generator check".to_string()
        } else {
            format!("the generator's check \"{check}\" failed when it was written")
        };
        return Err(Failure::Internal(format!(
            "{}: not certified: {what} (`ibt inspect` lists the checks); its law is not used",
            path.display()
        )));
    }
    Ok((table, bytes))
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let (t, bytes) = load(&args.table)?;
    let facets: Vec<usize> = t.regions.iter().map(|r| r.h.rows()).collect();
    let (min, mean, max) = crate::facet_stats(&facets);
    let tree = &t.tree;
    // The worst query: `depth` comparisons, then the widest leaf's regions
    // tested row by row (bounded by the widest leaf times the most rows).
    let worst_rows = tree.widest_leaf as usize * max;
    if args.json {
        let out = json!({
            "system": t.system,
            "n": t.n(),
            "m": t.m(),
            "regions": t.regions.len(),
            "facets_per_region": {"min": min, "mean": mean, "max": max},
            "outer_facets": t.data.outer.facets(),
            "inner_facets": t.data.inner.facets(),
            "bytes": bytes,
            "point_location": {
                "structure": "binary tree over hyperplanes",
                "depth": tree.depth,
                "widest_leaf": tree.widest_leaf,
                "nodes": tree.nodes.len(),
                "worst_case_region_tests": tree.widest_leaf,
                "worst_case_rows": worst_rows,
            },
            "checks": t.checks.iter().map(|c| json!({"name": c.name, "ok": c.ok, "excess": c.excess})).collect::<Vec<_>>(),
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&out).expect("serializable")
        );
    } else {
        println!(
            "table {} for system {}: n = {}, m = {}",
            args.table.display(),
            t.system,
            t.n(),
            t.m()
        );
        println!(
            "{} regions, facets per region {min}–{max} (mean {mean:.1}); Ωv {} facets, Ωo {} facets",
            t.regions.len(),
            t.data.outer.facets(),
            t.data.inner.facets()
        );
        println!(
            "{bytes} bytes; point location: hyperplane tree of {} nodes, depth {}, at most {} regions ({} rows) tested per query",
            tree.nodes.len(),
            tree.depth,
            tree.widest_leaf,
            worst_rows
        );
        println!("checks at generation:");
        for c in &t.checks {
            println!(
                "  {:4} {}  (worst excess {:.2e})",
                if c.ok { "ok" } else { "FAIL" },
                c.name,
                c.excess
            );
        }
    }
    Ok(())
}
