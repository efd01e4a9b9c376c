//! `ibt plot SYSTEM --csv RUN.csv [--csv RUN2.csv …] -o DIR`.

use crate::Failure;
use ibt::plot::{self, Run};
use ibt::simulate::read_csv;
use ibt::system::System;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// System file (TOML) the runs were simulated on.
    system: PathBuf,
    /// Trajectory CSV from `ibt simulate -o`; repeat to overlay runs.
    #[arg(long = "csv", required = true)]
    csvs: Vec<PathBuf>,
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
    let sys = System::from_file(&args.system)
        .map_err(|e| Failure::Input(format!("{}: {e}", args.system.display())))?;
    let design = crate::design(&sys)?;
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
