//! `ibt demo`: the main job on a shipped example — the sets, the explicit
//! law and its table, the closed loop in both modes, a summary, the CSVs
//! and the pictures (the partition among them).

use crate::Failure;
use ibt::online::OnlineController;
use ibt::sim::plot::{self, Run};
use ibt::sim::scenario::Scenario;
use ibt::sim::simulate::{simulate, write_csv};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// System file (TOML).
    #[arg(default_value = "data/systems/double_integrator.toml")]
    system: PathBuf,
    /// Scenario file (TOML). Default: the paper's scenario for the double
    /// integrator, `data/scenarios/<system name>.toml` for another system.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// μ of the smoothed extended run (default: the system file's, else
    /// ibt's default).
    #[arg(long)]
    smoothing: Option<f64>,
    /// ν of the governor's rate term in every run (default: the system
    /// file's, else ibt's default; 0 is the paper's governor).
    #[arg(long)]
    rate: Option<f64>,
    /// Which optimal α the governor takes.
    #[arg(long, value_enum, default_value = "nearest-inner")]
    alpha_policy: crate::simulate::PolicyArg,
    /// What the governor aims at in every run. Default: `[governor]
    /// prefilter` of the system file, else none.
    #[arg(long, value_enum)]
    prefilter: Option<crate::simulate::PrefilterArg>,
    /// Output folder for the CSVs and pictures.
    #[arg(short = 'o', long, default_value = "out")]
    output: PathBuf,
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let sys = crate::load_system(&args.system)?;
    let scenario = match &args.scenario {
        Some(p) => p.clone(),
        None if sys.name == "double_integrator" => PathBuf::from("data/scenarios/paper.toml"),
        None => PathBuf::from(format!("data/scenarios/{}.toml", sys.name)),
    };
    if !scenario.exists() {
        return Err(Failure::Input(format!(
            "{}: no such scenario; give one with --scenario",
            scenario.display()
        )));
    }
    let sc = Scenario::from_file(&scenario, &sys.a, &sys.b)
        .map_err(|e| Failure::Input(format!("{}: {e}", scenario.display())))?;
    let mu = crate::simulate::smoothing(args.smoothing, &sys)?;
    let nu = crate::simulate::rate(args.rate, &sys)?;
    let pre = crate::simulate::prefilter(args.prefilter, &sys);
    let d = crate::design(&sys)?;
    println!(
        "system {} (n = {}, m = {}), scenario {}",
        sys.name,
        sys.n(),
        sys.m(),
        scenario.display()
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
    // The explicit law and its table, loaded back as the runtime loads it.
    let e = crate::explicit(&sys, &d, None)?;
    let table_path = args.output.join(format!("{}.ibt", sys.name));
    let body = ibt::explicit::table::body(&sys, &d, &e);
    let encoded =
        ibt_runtime::Table::encode(&body).map_err(|e| Failure::Internal(e.to_string()))?;
    let bytes = encoded.len();
    let table =
        ibt_runtime::Table::from_bytes(&encoded).map_err(|e| Failure::Internal(e.to_string()))?;
    let failed: Vec<&str> = e.checks.iter().filter(|c| !c.ok).map(|c| c.name).collect();
    println!(
        "explicit law: {} IBC cells, {} regions, {bytes} bytes ({}), checks {}  [{:.1} ms]",
        e.ibc.cells.len(),
        e.regions.len(),
        table_path.display(),
        if failed.is_empty() {
            "ok".to_string()
        } else {
            format!("FAILED: {}", failed.join("; "))
        },
        e.elapsed.as_secs_f64() * 1e3
    );
    let mut trajectories = Vec::new();
    println!(
        "{:<18} {:>14} {:>14} {:>10} {:>14} {:>12} {:>12} {:>12}",
        "run",
        "tracking cost",
        "virtual cost",
        "mean α",
        "max violation",
        "mean |Δu|/du",
        "alternation",
        "µs / step"
    );
    let runs = crate::simulate::governors(mu);
    for (name, mode, mu) in runs {
        let ctl = OnlineController::new(
            d.controller_data(&sys),
            mode,
            crate::simulate::policy(args.alpha_policy),
        )
        .with_smoothing(mu)
        .with_rate(nu);
        let ctl = crate::simulate::with_prefilter(ctl, pre, &args.system)?;
        let (rows, s) = simulate(&ctl, &sys.state, &sys.input, &sc)
            .map_err(|e| crate::simulate::failure(e, &scenario))?;
        summary_row(name, &s);
        trajectories.push((name.to_string(), rows, s));
    }
    // The deployed controller: the runtime's step on the table, each
    // governor, against the online run of the same governor.
    println!(
        "(rate term ν = {nu} in every run; prefilter {}; smoothed: extended IBT with μ = {mu}; |Δu|/du over the steps whose reference is outside X)",
        pre.name()
    );
    let gu = sys.input.g().amax();
    let mut explicit = Vec::new();
    for (i, (name, mode, mu)) in runs.into_iter().enumerate() {
        let settings = ibt_runtime::control::Settings {
            policy: crate::simulate::policy(args.alpha_policy),
            rate: nu,
            mode,
            smoothing: mu,
            prefilter: pre,
        };
        let (rows, s) =
            ibt::sim::simulate::simulate_runtime(&table, settings, &sys.state, &sys.input, &sc)
                .map_err(|e| crate::simulate::failure(e, &scenario))?;
        let (_, online_rows, online) = &trajectories[i];
        let (dx, du) = rows
            .iter()
            .zip(online_rows)
            .fold((0.0f64, 0.0f64), |(dx, du), (a, b)| {
                (
                    dx.max((&a.x - &b.x).amax()),
                    du.max((&a.u - &b.u).amax() / gu),
                )
            });
        let ratio = online.time_per_step.as_secs_f64() / s.time_per_step.as_secs_f64();
        explicit.push((name, rows, s, dx, du, ratio));
    }
    println!(
        "explicit: the runtime's step on the table, against the online run of the same governor:"
    );
    for (name, _, s, dx, du, ratio) in &explicit {
        summary_row(&format!("explicit {name}"), s);
        println!("    largest |Δx| {dx:.1e}, |Δu|/max|gu| {du:.1e}, {ratio:.1}× faster per step");
    }
    for (name, rows, s, ..) in explicit {
        let label = if name == "standard" {
            "explicit".to_string()
        } else {
            format!("explicit-{name}")
        };
        trajectories.push((label, rows, s));
    }
    // Files only once both runs have succeeded: a failed demo leaves no
    // CSV behind (each is written to a temporary name and renamed).
    for (name, rows, s) in &trajectories {
        let csv = args.output.join(format!("{name}.csv"));
        write_csv(
            &csv,
            rows,
            (&s.terminal_x, &s.terminal_xref),
            sys.n(),
            sys.m(),
        )
        .map_err(|e| Failure::Input(format!("cannot write {}: {e}", csv.display())))?;
    }
    ibt::explicit::table::write(&table_path, &body).map_err(Failure::Internal)?;
    // The partition picture is drawn in the plane of θ1, θ2.
    let partition = (sys.n() >= 2).then(|| args.output.join("partition.svg"));
    if let Some(path) = &partition {
        plot::partition(path, &e.slice(), &d.outer, &d.inner, sys.n())
            .map_err(Failure::Internal)?;
    }
    // The explicit run lies on the standard one: the pictures show the
    // three online runs.
    let runs: Vec<Run> = trajectories
        .iter()
        .filter(|(label, _, _)| !label.starts_with("explicit"))
        .map(|(label, rows, _)| Run { label, rows })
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
        "wrote {0}/standard.csv, {0}/extended.csv, {0}/smoothed.csv, {0}/explicit.csv, \
         {0}/explicit-extended.csv, {0}/explicit-smoothed.csv, {1} and",
        args.output.display(),
        table_path.display()
    );
    for p in paths.iter().chain(partition.as_ref()) {
        println!("  {}", p.display());
    }
    if !failed.is_empty() {
        return Err(Failure::Internal(format!(
            "explicit law: check failed: {}",
            failed[0]
        )));
    }
    Ok(())
}

/// One line of the demo's table of runs.
fn summary_row(name: &str, s: &ibt::sim::simulate::Summary) {
    println!(
        "{:<18} {:>14.4} {:>14.4} {:>10.4} {:>14.2e} {:>12.4} {:>12} {:>12.1}",
        name,
        s.cost,
        s.virtual_cost,
        s.mean_alpha,
        s.max_violation.max(0.0),
        s.chatter.mean_du_outside,
        s.chatter.longest_alternation,
        s.time_per_step.as_secs_f64() * 1e6
    );
}
