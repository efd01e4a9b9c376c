//! `ibt eval TABLE --points CSV`: `status,region,c,kappa1..kappam` per point.

use crate::Failure;
use std::io::Write;
use std::path::PathBuf;

/// A point belongs to `Ωv` when its gauge is at most `1 + LOCATE_TOL`,
/// the runtime's tolerance for a region.
use ibt_runtime::locate::LOCATE_TOL;

#[derive(clap::Args)]
pub struct Args {
    /// A table file written by `ibt generate`.
    table: PathBuf,
    /// Points θ in normalized error coordinates, one per line,
    /// comma-separated; an optional header line (any line that does not
    /// parse as numbers is taken for it, if it is the first).
    #[arg(long, value_name = "CSV")]
    points: PathBuf,
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let (t, _) = crate::inspect::load_certified(&args.table)?;
    let text = std::fs::read_to_string(&args.points)
        .map_err(|e| Failure::Input(format!("{}: {e}", args.points.display())))?;
    let (n, m) = (t.n(), t.m());
    let mut out = String::from("status,region,c");
    for j in 1..=m {
        out.push_str(&format!(",kappa{j}"));
    }
    out.push('\n');
    let mut kappa = vec![0.0; m];
    let mut scratch = vec![0.0; 2 * n];
    let mut unlocated = 0;
    for (line_no, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let parsed: Result<Vec<f64>, _> =
            line.split(',').map(|v| v.trim().parse::<f64>()).collect();
        let theta = match parsed {
            Ok(v) => v,
            Err(_) if line_no == 0 => continue, // the header
            Err(_) => {
                return Err(Failure::Input(format!(
                    "{}:{}: not a list of numbers",
                    args.points.display(),
                    line_no + 1
                )))
            }
        };
        if theta.len() != n {
            return Err(Failure::Input(format!(
                "{}:{}: expected {n} numbers, found {}",
                args.points.display(),
                line_no + 1,
                theta.len()
            )));
        }
        if !theta.iter().all(|v| v.is_finite()) {
            return Err(Failure::Input(format!(
                "{}:{}: a number is not finite",
                args.points.display(),
                line_no + 1
            )));
        }
        if t.data.outer.gauge(&theta) > 1.0 + LOCATE_TOL {
            out.push_str("outside,,");
            out.push_str(&",".repeat(m));
            out.push('\n');
            continue;
        }
        match t.locate(&theta) {
            Some(k) => {
                // + 0.0: no "-0" in the output.
                let c = t.eval(k, &theta, &mut kappa, &mut scratch) + 0.0;
                out.push_str(&format!("ok,{k},{c:.17e}"));
                for v in &kappa {
                    out.push_str(&format!(",{:.17e}", v + 0.0));
                }
                out.push('\n');
            }
            None => {
                // Inside Ωv but in no region: a hole in the partition. Said,
                // never guessed.
                unlocated += 1;
                out.push_str("unlocated,,");
                out.push_str(&",".repeat(m));
                out.push('\n');
            }
        }
    }
    std::io::stdout()
        .write_all(out.as_bytes())
        .map_err(|e| Failure::Internal(format!("stdout: {e}")))?;
    if unlocated > 0 {
        return Err(Failure::Internal(format!(
            "{unlocated} points inside Ωv are in no region of the table"
        )));
    }
    Ok(())
}
