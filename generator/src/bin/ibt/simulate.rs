//! `ibt simulate SYSTEM --scenario S --mode standard|extended --solver online [-o CSV]`.

use crate::Failure;
use ibt::online::{AlphaPolicy, Mode, OnlineController, Prefilter};
use ibt::sim::scenario::Scenario;
use ibt::sim::simulate::{simulate, write_csv, SimError};
use ibt::system::System;
use serde_json::json;
use std::path::PathBuf;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum ModeArg {
    /// IBT (7): the virtual state follows x̃+ = A x̃ + B ũ.
    Standard,
    /// Extended IBT (11): the virtual state is re-optimized at every step.
    Extended,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum SolverArg {
    /// Every problem solved at every step (our verified simplex and exact
    /// QP, clarabel where the feasible set has an interior).
    Online,
    /// The explicit table (--table): the runtime's whole control step (its
    /// own governor QP — standard, extended or smoothed — the table's tree
    /// and law), as deployed.
    Explicit,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum PolicyArg {
    /// α = γ_Ωv(x − x̃), the smallest optimal α.
    Smallest,
    /// The largest optimal α.
    Largest,
    /// The optimal α nearest γ_Ωo(x − x̃) (error kept in αΩo when affordable).
    NearestInner,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum PrefilterArg {
    /// The reference as it comes (the paper's governor).
    None,
    /// The admissible steady state nearest the reference in the Qg norm:
    /// for set-points, which the state then reaches and holds even when
    /// the set-point itself cannot be held (docs/method.md, set-points).
    SteadyState,
}

#[derive(clap::Args)]
pub struct Args {
    /// System file (TOML).
    system: PathBuf,
    /// Scenario file (TOML), e.g. data/scenarios/paper.toml.
    #[arg(long)]
    scenario: PathBuf,
    #[arg(long, value_enum, default_value = "standard")]
    mode: ModeArg,
    #[arg(long, value_enum, default_value = "online")]
    solver: SolverArg,
    /// Table file, for --solver explicit.
    #[arg(long)]
    table: Option<PathBuf>,
    /// Which optimal α the governor takes.
    #[arg(long, value_enum, default_value = "nearest-inner")]
    alpha_policy: PolicyArg,
    /// Smoothed extended IBT: weight μ ≥ 0 of ‖x̃ − x̃_pred‖²_Qg in the
    /// extended governor's objective (extended mode only; 0 is the paper's
    /// (11)). Default: `[governor] smoothing` of the system file, else 1
    /// (chosen by the README's sweep).
    #[arg(long)]
    smoothing: Option<f64>,
    /// Weight ν ≥ 0 of the governor's rate term ν‖B(ũ − ũ_prev)‖²_Qg (both
    /// modes; damps chattering of the virtual input; 0 is the paper's
    /// governor). Default: `[governor] rate` of the system file, else 2.
    #[arg(long)]
    rate: Option<f64>,
    /// What the governor aims at. Default: `[governor] prefilter` of the
    /// system file, else none.
    #[arg(long, value_enum)]
    prefilter: Option<PrefilterArg>,
    /// Accept a step whose selection could not be made exactly (a
    /// tie-break or second stage that no solver could finish) instead of
    /// stopping with exit status 1; such steps are counted in the summary.
    #[arg(long)]
    allow_fallback: bool,
    /// Write the trajectory as CSV: k,x1..xn,xt1..xtn,xref1..xrefn,u1..um,ut1..utm,alpha,c
    /// (and a last row k = steps holding x and xref only).
    #[arg(short = 'o', long)]
    output: Option<PathBuf>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn policy(p: PolicyArg) -> AlphaPolicy {
    match p {
        PolicyArg::Smallest => AlphaPolicy::Smallest,
        PolicyArg::Largest => AlphaPolicy::Largest,
        PolicyArg::NearestInner => AlphaPolicy::NearestInner,
    }
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let sys = crate::load_system(&args.system)?;
    let table = match (&args.solver, &args.table) {
        (SolverArg::Explicit, Some(path)) => Some(path),
        (SolverArg::Explicit, None) => {
            return Err(Failure::Input(
                "--solver explicit needs --table TABLE (from ibt generate)".into(),
            ))
        }
        (SolverArg::Online, Some(_)) => {
            return Err(Failure::Input(
                "--table is only used with --solver explicit".into(),
            ))
        }
        (SolverArg::Online, None) => None,
    };
    let sc = Scenario::from_file(&args.scenario, &sys.a, &sys.b)
        .map_err(|e| Failure::Input(format!("{}: {e}", args.scenario.display())))?;
    let design = crate::design(&sys)?;
    let mode = match args.mode {
        ModeArg::Standard => Mode::Standard,
        ModeArg::Extended => Mode::Extended,
    };
    if args.smoothing.is_some() && mode == Mode::Standard {
        return Err(Failure::Input(
            "--smoothing applies to --mode extended only".into(),
        ));
    }
    let mu = smoothing(args.smoothing, &sys)?;
    let nu = rate(args.rate, &sys)?;
    let pre = prefilter(args.prefilter, &sys);
    let ctl = OnlineController::new(
        design.controller_data(&sys),
        mode,
        policy(args.alpha_policy),
    )
    .with_smoothing(if mode == Mode::Extended { mu } else { 0.0 })
    .with_rate(nu)
    .with_fallback(args.allow_fallback);
    let ctl = with_prefilter(ctl, pre, &args.system)?;
    let law = table.map(|path| law_for(path, &ctl.data)).transpose()?;
    // Who decides each step: the runtime's whole step, or everything online.
    let (solver, stepper) = match &law {
        Some(_) => ("explicit", "runtime"),
        None => ("online", "online"),
    };
    let run = match law {
        Some(t) => {
            let settings = ibt_runtime::control::Settings {
                policy: ctl.policy,
                rate: nu,
                mode,
                smoothing: ctl.smoothing,
                prefilter: pre,
            };
            ibt::sim::simulate::simulate_runtime(&t, settings, &sys.state, &sys.input, &sc)
        }
        None => simulate(&ctl, &sys.state, &sys.input, &sc),
    };
    let (rows, s) = run.map_err(|e| failure(e, &args.scenario))?;
    if let Some(out) = &args.output {
        write_csv(
            out,
            &rows,
            (&s.terminal_x, &s.terminal_xref),
            sys.n(),
            sys.m(),
        )
        .map_err(|e| Failure::Input(format!("cannot write {}: {e}", out.display())))?;
    }
    let violation = s.max_violation.max(0.0);
    if args.json {
        let v = json!({
            "system": sys.name, "mode": mode.name(), "alpha_policy": ctl.policy.name(), "solver": solver, "step": stepper,
            "smoothing": ctl.smoothing, "rate": ctl.rate, "prefilter": pre.name(),
            "steps": s.steps, "tracking_cost": s.cost, "virtual_cost": s.virtual_cost,
            "max_violation": violation,
            "max_error_excess": s.max_error_excess.max(0.0), "mean_alpha": s.mean_alpha,
            "step_time_us": s.time_per_step.as_secs_f64() * 1e6,
            "fallback_steps": s.fallback_steps,
            "chatter_mean_du_outside": s.chatter.mean_du_outside,
            "chatter_steps_outside": s.chatter.steps_outside,
            "chatter_longest_alternation": s.chatter.longest_alternation,
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&v).expect("serializable")
        );
    } else {
        println!(
            "system {}, scenario {}, mode {}, α policy {}, smoothing {}, prefilter {}, solver {solver} ({stepper})",
            sys.name,
            args.scenario.display(),
            mode.name(),
            ctl.policy.name(),
            ctl.smoothing,
            pre.name()
        );
        println!("steps                      {}", s.steps);
        println!("tracking cost Σ‖x_k−xref_k‖² {:.6}", s.cost);
        println!("virtual cost Σ‖x̃_k−xref_k‖²  {:.6}", s.virtual_cost);
        println!("max constraint violation   {violation:.3e}");
        println!(
            "max γ_Ωv(x−x̃) − α          {:.3e}",
            s.max_error_excess.max(0.0)
        );
        println!("mean α                     {:.6}", s.mean_alpha);
        println!(
            "chattering                 mean |Δu|/du {:.4} over {} steps with xref ∉ X, longest sign alternation {}",
            s.chatter.mean_du_outside, s.chatter.steps_outside, s.chatter.longest_alternation
        );
        println!("steps with a fallback      {}", s.fallback_steps);
        println!(
            "time per step              {:.1} µs",
            s.time_per_step.as_secs_f64() * 1e6
        );
    }
    Ok(())
}

/// The three governors that demo, bench and verify run side by side:
/// standard IBT, extended IBT (11) with its tie-break, and smoothed
/// extended IBT at `mu` — each with its name.
pub fn governors(mu: f64) -> [(&'static str, Mode, f64); 3] {
    [
        ("standard", Mode::Standard, 0.0),
        ("extended", Mode::Extended, 0.0),
        ("smoothed", Mode::Extended, mu),
    ]
}

/// The smoothing `μ`: the flag, else the system file's, else the default;
/// refused unless finite and ≥ 0.
pub fn smoothing(flag: Option<f64>, sys: &System) -> Result<f64, Failure> {
    let mu = flag
        .or(sys.smoothing)
        .unwrap_or(ibt::online::DEFAULT_SMOOTHING);
    if !(mu.is_finite() && mu >= 0.0) {
        return Err(Failure::Input(format!(
            "smoothing must be a finite number ≥ 0 (got {mu})"
        )));
    }
    Ok(mu)
}

/// The reference pre-filter: the flag, else the system file's, else none.
pub fn prefilter(flag: Option<PrefilterArg>, sys: &System) -> Prefilter {
    match flag {
        Some(PrefilterArg::None) => Prefilter::None,
        Some(PrefilterArg::SteadyState) => Prefilter::SteadyState,
        None => sys.prefilter.unwrap_or(Prefilter::None),
    }
}

/// `ctl` with the pre-filter `pre`; a weight under which the projection is
/// not unique is bad input in the system file.
pub fn with_prefilter(
    ctl: OnlineController,
    pre: Prefilter,
    system: &std::path::Path,
) -> Result<OnlineController, Failure> {
    ctl.with_prefilter(pre).map_err(|e| {
        Failure::Input(format!(
            "{}: governor.q, governor.prefilter: {e}",
            system.display()
        ))
    })
}

/// The rate weight `ν`: the flag, else the system file's, else the default.
pub fn rate(flag: Option<f64>, sys: &System) -> Result<f64, Failure> {
    let nu = flag.or(sys.rate).unwrap_or(ibt::online::DEFAULT_RATE);
    if !(nu.is_finite() && nu >= 0.0) {
        return Err(Failure::Input(format!(
            "rate must be a finite number ≥ 0 (got {nu})"
        )));
    }
    Ok(nu)
}

/// A bad start is bad input (exit 2), a step that fails after it an
/// internal failure (exit 1): the same for `simulate` and `demo`.
pub fn failure(e: SimError, scenario: &std::path::Path) -> Failure {
    match e {
        SimError::Start(_) => Failure::Input(format!("{}: {e}", scenario.display())),
        SimError::Step(..) => Failure::Internal(e.to_string()),
    }
}

/// The table at `path`, refused unless it is certified
/// ([`crate::inspect::load_certified`]) and was built for this system: the
/// same A, B, K and sets, and the same governor weight `Qg` (the runtime's
/// governor reads the table's, so a system file with another `[governor]
/// q` would run, or be verified against, a governor it does not describe).
pub fn law_for(
    path: &std::path::Path,
    data: &ibt_runtime::ControllerData,
) -> Result<std::sync::Arc<ibt_runtime::Table>, Failure> {
    let (t, _) = crate::inspect::load_certified(path)?;
    let d = &t.data;
    let same = d.a == data.a
        && d.b == data.b
        && d.k == data.k
        && d.outer == data.outer
        && d.inner == data.inner
        && d.fu == data.fu
        && d.gu == data.gu;
    if !same {
        return Err(Failure::Input(format!(
            "{}: the table was built for another system (or other sets) than this one",
            path.display()
        )));
    }
    if d.qg != data.qg {
        return Err(Failure::Input(format!(
            "{}: the table was built with another governor weight Qg than the system file's \
             ([governor] q); generate it again from this system file",
            path.display()
        )));
    }
    Ok(std::sync::Arc::new(t))
}
