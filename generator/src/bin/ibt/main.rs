//! The `ibt` command line. Exit status: 0 on success, 2 on bad input
//! (files, arguments), 1 on an internal failure (a computation or a
//! certificate that failed).

mod bench;
mod demo;
mod eval;
mod export;
mod generate;
mod inspect;
mod plot;
mod sets;
mod simulate;
mod verify;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "ibt",
    version,
    about = "Explicit Interpolation-Based Tracking controllers for constrained linear systems",
    long_about = "Explicit Interpolation-Based Tracking (Soyer, Olaru, Fang, ECC 2020).\n\
                  From a system file (TOML) ibt computes the LQR gain K, the inner set \
                  Ωo = O∞ and the outer set Ωv = C_N(Ωo), each checked by LP certificates, \
                  generates the explicit law (the regions of Ωv with their affine laws, \
                  checked) into a table file, and runs IBT in closed loop on a scenario \
                  file, fully online or with the table's law.\n\n\
                  Exit status: 0 success, 2 bad input, 1 internal failure."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Compute and certify K, the inner set Ωo and the outer set Ωv.
    Sets(sets::Args),
    /// Simulate IBT in closed loop on a scenario (summary on stdout, CSV with -o).
    ///
    /// The summary (text, or one JSON object with --json): the tracking cost
    /// Σ‖x_k − xref_k‖², the virtual cost Σ‖x̃_(k|k−1) − xref_k‖² (what the
    /// governors minimize), the largest constraint violation relative to each
    /// row's scale, the largest γ_Ωv(x − x̃) − α, the mean α, the chattering
    /// figures, the steps that needed a fallback and the time per step. Exit
    /// status 2 on bad input (a state outside Ωv, a governor infeasible at
    /// the start, mismatched dimensions, a non-finite reference, a bad
    /// flag), 1 when a step fails after the start or could not be solved
    /// exactly (without --allow-fallback). docs/formats.md has the formats.
    Simulate(simulate::Args),
    /// Generate the explicit table: the regions of Ωv with their affine laws, checked.
    ///
    /// Builds the sets, the critical regions of the IBC LP (the lower facets of
    /// the Cayley polytope), the vertex LP on the faces of Ωv and the composed
    /// law κ, runs the checks (coverage of Ωv, κ ∈ U, Aθ + Bκ ∈ Ωv, c not
    /// increasing, at every region vertex) and writes the table. Exit status
    /// 1 when a check fails (the table is still written, for inspection).
    Generate(generate::Args),
    /// Describe a table file: system, regions, facets, bytes, the generator's checks.
    Inspect(inspect::Args),
    /// Evaluate a table at points θ: status,region,c,kappa1..kappam per line.
    ///
    /// `outside` for a point outside Ωv (the numbers left empty); exit
    /// status 1 if a point inside Ωv is in no region (`unlocated`).
    Eval(eval::Args),
    /// Check a table against the fully online controller: the law at points of Ωv, the step along scenarios.
    ///
    /// The law (c, κ from the table's tree and stored law against the
    /// online LPs and their second stages) at points uniform in Ωv, within
    /// 1e-6 of its boundary and inside Ωo; and, along the system's shipped
    /// scenarios (or --scenario), the runtime's standard-IBT step against
    /// the online one from the same state at every step (u, ũ, α, c). Exit
    /// status 1 if a difference exceeds DESIGN.md's bars (|Δc| ≤ 1e-7,
    /// ‖Δκ‖∞, ‖Δu‖∞ ≤ 1e-6·max|gu|), a point is in no region, or a step is
    /// refused; 2 on bad input.
    Verify(verify::Args),
    /// Time explicit and online side by side in one run: the control step, the governor, the law, point location.
    ///
    /// At sampled points θ of Ωv, for the standard, extended and smoothed
    /// governors: the step at x = θ, x̃ = 0 (the runtime's: its own governor
    /// QP, the tree, the stored law; against the fully online step), the
    /// governor alone (the runtime's QP against clarabel's with the exact
    /// second stages), the law alone (c and κ: two LPs with their second stages online;
    /// point location and the stored affine maps explicit), and point
    /// location (the table's tree against sequential search). Median and
    /// 99th percentile per call, and their ratio; the largest differences of
    /// u and κ between the two. A benchmark: on a shared machine, compare
    /// ratios, not absolute times.
    Bench(bench::Args),
    /// Write the explicit law as C source: a header and a source file (C99, static arrays, no allocation).
    ///
    /// `ibt_locate(theta)` finds the region by the table's tree,
    /// `ibt_eval(region, theta, kappa)` evaluates κ and returns c, both as
    /// the runtime does (bit for bit when compiled without floating-point
    /// contraction, e.g. `-ffp-contract=off`).
    Export(export::Args),
    /// SVG pictures of simulated runs (sets and trajectories, α and c, states and inputs).
    Plot(plot::Args),
    /// The main job on a shipped example: sets, standard, extended and smoothed extended IBT simulated, summary, CSVs, pictures.
    Demo(demo::Args),
}

/// A failure with its exit status.
pub enum Failure {
    /// Bad input (exit 2).
    Input(String),
    /// Internal failure (exit 1).
    Internal(String),
}

/// The system file at `path` (bad input when it cannot be read or is
/// refused), with its warnings on stderr.
pub fn load_system(path: &std::path::Path) -> Result<ibt::system::System, Failure> {
    let sys = ibt::system::System::from_file(path)
        .map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
    if let Some(w) = sys.governor_weight_warning() {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok(sys)
}

/// The offline design of `sys`, with its progress on stderr when that is a
/// terminal and the outer set takes over a second; a facet limit reached
/// is bad input (exit 2: the system asks for more than the limit allows),
/// anything else an internal failure.
pub fn design(sys: &ibt::system::System) -> Result<ibt::sets::design::Design, Failure> {
    use std::io::{IsTerminal, Write};
    let start = std::time::Instant::now();
    let terminal = std::io::stderr().is_terminal();
    let mut shown = false;
    let mut progress = |p: ibt::sets::design::Progress| {
        if terminal && start.elapsed().as_secs_f64() > 1.0 {
            let what = match p {
                ibt::sets::design::Progress::OuterStep { step, facets } => {
                    format!("outer set: step {step} of {}, {facets} facets", sys.steps)
                }
                ibt::sets::design::Progress::Vertices => "vertices and volumes".into(),
                ibt::sets::design::Progress::Certificates => "certificates".into(),
            };
            let line = format!("{what}, {:.1} s", start.elapsed().as_secs_f64());
            eprint!("\r  {line:<64}");
            let _ = std::io::stderr().flush();
            shown = true;
        }
    };
    let d = ibt::sets::design::Design::compute_with(sys, &mut progress);
    if shown {
        eprintln!();
    }
    d.map_err(|e| match e {
        ibt::sets::design::DesignError::Outer(ibt::sets::invariant::SetError::FacetLimit {
            ..
        }) => Failure::Input(format!("{}: {e}", sys.name)),
        e => Failure::Internal(e.to_string()),
    })
}

/// The explicit law of `sys` on `threads` workers, with a progress bar
/// (stage, items done, elapsed) on stderr when that is a terminal.
pub fn explicit(
    sys: &ibt::system::System,
    d: &ibt::sets::design::Design,
    threads: Option<usize>,
) -> Result<ibt::explicit::Explicit, Failure> {
    use std::io::IsTerminal;
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template("  {msg}: {pos}/{len} [{elapsed_precise}]")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let progress = |p: ibt::explicit::Progress| {
        if let Some(bar) = &bar {
            match p {
                ibt::explicit::Progress::Stage { name, items } => {
                    bar.set_message(name);
                    bar.set_length(items as u64);
                    bar.set_position(0);
                }
                ibt::explicit::Progress::Done => bar.inc(1),
            }
        }
    };
    let e = with_threads(threads, || {
        ibt::explicit::Explicit::build_with(sys, d, &progress)
    });
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    e.map_err(|e| Failure::Internal(format!("{}: explicit law: {e}", sys.name)))
}

/// `(min, mean, max)` of the facet counts of a table's regions.
pub fn facet_stats(facets: &[usize]) -> (usize, f64, usize) {
    let min = facets.iter().copied().min().unwrap_or(0);
    let max = facets.iter().copied().max().unwrap_or(0);
    let mean = facets.iter().sum::<usize>() as f64 / facets.len().max(1) as f64;
    (min, mean, max)
}

/// `f` on a pool of `threads` workers (the default pool when `None`).
pub fn with_threads<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> R {
    match threads {
        None => f(),
        Some(n) => match rayon::ThreadPoolBuilder::new().num_threads(n).build() {
            Ok(pool) => pool.install(f),
            Err(_) => f(),
        },
    }
}

fn main() -> ExitCode {
    // A closed pipe (`ibt eval … | head`) ends the process as it ends any
    // Unix filter, instead of a panic from `println!`: Rust starts with
    // SIGPIPE ignored.
    #[cfg(unix)]
    // SAFETY: `signal` with SIG_DFL, before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sets(args) => sets::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Generate(args) => generate::run(&args),
        Command::Inspect(args) => inspect::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Verify(args) => verify::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Plot(args) => plot::run(&args),
        Command::Demo(args) => demo::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
        Err(Failure::Internal(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(1)
        }
    }
}
