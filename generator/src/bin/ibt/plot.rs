//! `ibt plot SYSTEM [--csv RUN.csv …] [--partition] -o DIR`.

use crate::Failure;
use ibt::sim::plot::{self, Run};
use ibt::sim::simulate::read_csv;
use ibt::system::System;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// System file (TOML) the runs were simulated on.
    system: PathBuf,
    /// Trajectory CSV from `ibt simulate -o`; repeat to overlay runs.
    #[arg(long = "csv", required_unless_present = "partition")]
    csvs: Vec<PathBuf>,
    /// Also draw partition.svg: the regions of the explicit law coloured by
    /// c, with Ωo and Ωv (for n > 2, the slice θ3 = … = θn = 0).
    #[arg(long)]
    partition: bool,
    /// Legend label per CSV (default: the file stem).
    #[arg(long = "label")]
    labels: Vec<String>,
    /// Output folder for sets.svg, alpha_c.svg, states_input.svg.
    #[arg(short = 'o', long, default_value = "out")]
    output: PathBuf,
    /// File name prefix, e.g. "paper_".
    #[arg(long, default_value = "")]
    prefix: String,
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let sys = crate::load_system(&args.system)?;
    let design = crate::design(&sys)?;
    if args.partition && sys.n() < 2 {
        return Err(Failure::Input(
            "--partition draws the plane of θ1, θ2: the system needs n ≥ 2".into(),
        ));
    }
    if args.partition {
        let path = partition(&sys, &design, &args.output, &args.prefix)?;
        println!("{}", path.display());
        if args.csvs.is_empty() {
            return Ok(());
        }
    }
    let trajectories: Vec<_> = args
        .csvs
        .iter()
        .map(|p| read_csv(p, sys.n(), sys.m()))
        .collect::<Result<_, _>>()
        .map_err(Failure::Input)?;
    let labels: Vec<String> = args
        .csvs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            args.labels.get(i).cloned().unwrap_or_else(|| {
                p.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            })
        })
        .collect();
    let runs: Vec<Run> = trajectories
        .iter()
        .zip(&labels)
        .map(|(rows, label)| Run { label, rows })
        .collect();
    let paths = plot::all(
        &args.output,
        &args.prefix,
        &design.outer,
        &design.inner,
        &sys.state,
        &sys.input,
        &runs,
    )
    .map_err(Failure::Internal)?;
    for p in paths {
        println!("{}", p.display());
    }
    Ok(())
}

/// Builds the explicit law and draws `<prefix>partition.svg` in `dir`.
pub fn partition(
    sys: &System,
    d: &ibt::sets::design::Design,
    dir: &std::path::Path,
    prefix: &str,
) -> Result<PathBuf, Failure> {
    let e = crate::explicit(sys, d, None)?;
    std::fs::create_dir_all(dir).map_err(|e| Failure::Input(format!("{}: {e}", dir.display())))?;
    let path = dir.join(format!("{prefix}partition.svg"));
    plot::partition(&path, &e.slice(), &d.outer, &d.inner, sys.n()).map_err(Failure::Internal)?;
    Ok(path)
}
