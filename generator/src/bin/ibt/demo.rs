//! `ibt demo`: the main job on a shipped example — the sets, the closed
//! loop in both modes, a summary, the CSVs and the pictures.

use crate::Failure;
use ibt::online::{Mode, OnlineController};
use ibt::plot::{self, Run};
use ibt::scenario::Scenario;
use ibt::simulate::{simulate, write_csv};
use ibt::system::System;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// System file (TOML).
    #[arg(default_value = "data/systems/double_integrator.toml")]
    system: PathBuf,
    /// Scenario file (TOML).
    #[arg(long, default_value = "data/scenarios/paper.toml")]
    scenario: PathBuf,
    /// Which optimal α the governor takes.
    #[arg(long, value_enum, default_value = "nearest-inner")]
    alpha_policy: crate::simulate::PolicyArg,
    /// Output folder for the CSVs and pictures.
    #[arg(short = 'o', long, default_value = "out")]
    output: PathBuf,
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let sys = System::from_file(&args.system)
        .map_err(|e| Failure::Input(format!("{}: {e}", args.system.display())))?;
    let sc = Scenario::from_file(&args.scenario, &sys.a, &sys.b)
        .map_err(|e| Failure::Input(format!("{}: {e}", args.scenario.display())))?;
    let d = crate::design(&sys)?;
    println!(
        "system {} (n = {}, m = {}), scenario {}",
        sys.name,
        sys.n(),
        sys.m(),
        args.scenario.display()
    );
    println!(
        "sets: Ωo {} facets, Ωv {} facets, certificates {}  [{:.1} ms]",
        d.inner.rows(),
        d.outer.rows(),
        if d.certified() { "ok" } else { "FAILED" },
        (d.timings.lqr
            + d.timings.inner
            + d.timings.outer
            + d.timings.vertices
            + d.timings.certificates)
            .as_secs_f64()
            * 1e3
    );
    std::fs::create_dir_all(&args.output)
        .map_err(|e| Failure::Input(format!("cannot create {}: {e}", args.output.display())))?;
    let mut trajectories = Vec::new();
    println!(
        "{:<10} {:>14} {:>14} {:>10} {:>14} {:>12}",
        "mode", "tracking cost", "virtual cost", "mean α", "max violation", "µs / step"
    );
    for mode in [Mode::Standard, Mode::Extended] {
        let ctl = OnlineController::new(
            d.controller_data(&sys),
            mode,
            crate::simulate::policy(args.alpha_policy),
        );
        let (rows, s) = simulate(&ctl, &sys.state, &sys.input, &sc)
            .map_err(|e| crate::simulate::failure(e, &args.scenario))?;
        println!(
            "{:<10} {:>14.4} {:>14.4} {:>10.4} {:>14.2e} {:>12.1}",
            mode.name(),
            s.cost,
            s.virtual_cost,
            s.mean_alpha,
            s.max_violation.max(0.0),
            s.time_per_step.as_secs_f64() * 1e6
        );
        trajectories.push((mode.name(), rows));
    }
    // Files only once both runs have succeeded: a failed demo leaves no
    // CSV behind (each is written to a temporary name and renamed).
    for (name, rows) in &trajectories {
        let csv = args.output.join(format!("{name}.csv"));
        write_csv(&csv, rows, sys.n(), sys.m())
            .map_err(|e| Failure::Input(format!("cannot write {}: {e}", csv.display())))?;
    }
    let runs: Vec<Run> = trajectories
        .iter()
        .map(|(label, rows)| Run { label, rows })
        .collect();
    let paths = plot::all(
        &args.output,
        "",
        &d.outer,
        &d.inner,
        &sys.state,
        &sys.input,
        &runs,
    )
    .map_err(Failure::Internal)?;
    println!(
        "wrote {}/standard.csv, {}/extended.csv and",
        args.output.display(),
        args.output.display()
    );
    for p in paths {
        println!("  {}", p.display());
    }
    Ok(())
}
