//! `ibt verify SYSTEM TABLE`: the table against the fully online
//! controller, on what the deployed controller does —
//!
//! 1. the law at points of `Ωv` (uniform, within 1e-6 of `∂Ωv`, inside
//!    `Ωo`): the table's `c`, `κ` (tree location, stored law) against the
//!    online LPs (10), (17) and their second stages;
//! 2. the control step along scenarios (with none found, along a built-in
//!    regulation to the origin): from the same state at every step,
//!    the runtime's step (its own governor QP) against the online step, for
//!    each governor — standard IBT, extended IBT (11) with its tie-break,
//!    and smoothed extended IBT at the system's `μ`: `u`, `ũ`, `x̃` (in
//!    units of `Ωv`: `maxᵢ |Fv,ᵢ Δx̃|`, the same in any units), `α`,
//!    `αc` (not `c` alone: where `α` is at round-off, `θ = ε/α` is noise
//!    and so is `c`, but the input sees only `αc`).
//!
//! The bars are DESIGN.md §4's: `|Δc| ≤ 1e-7`, `‖Δκ‖∞ ≤ 1e-6·max|gu|`, and
//! the same for `u`, `ũ`, `α`, `αc` and `x̃`. A difference above them, a point the
//! table cannot locate, or a step either controller refuses is a failure
//! (exit 1): a check that cannot complete does not pass.

use crate::bench::{amax_diff, law_difference, sample};
use crate::simulate::{law_for, policy, rate, smoothing, PolicyArg};
use crate::Failure;
use ibt::online::{Mode, OnlineController};
use ibt::sim::scenario::{Scenario, Virtual0};
use ibt::system::System;
use ibt_runtime::control::{Controller, Settings};
use nalgebra::DVector;
use serde_json::json;
use std::path::{Path, PathBuf};

/// `|Δc|` allowed (DESIGN.md §4).
pub const C_BAR: f64 = 1e-7;
/// `‖Δκ‖∞`, `‖Δu‖∞`, `‖Δũ‖∞` allowed, relative to `max|gu|`, and `|Δα|`.
pub const KAPPA_BAR: f64 = 1e-6;

#[derive(clap::Args)]
pub struct Args {
    /// A system file (TOML).
    system: PathBuf,
    /// Its table, from `ibt generate`.
    table: PathBuf,
    /// Points of Ωv for the law (a third uniform, a third within 1e-6 of
    /// ∂Ωv, a third in Ωo).
    #[arg(long, default_value_t = 3000)]
    points: usize,
    /// Scenarios to run step by step (repeatable). Default: the shipped
    /// scenarios of this system, beside its file (../scenarios/<name>.toml
    /// from the system file's folder; for the paper's double integrator
    /// paper, model_inside, steps and sinusoid), those that exist; with
    /// none, a built-in regulation to the origin from near a vertex of Ωv.
    #[arg(long)]
    scenario: Vec<PathBuf>,
    /// Print one JSON object: points, steps, the largest differences
    /// (law_c, law_kappa, step_u, step_ut, step_xt, step_alpha,
    /// step_alpha_c), the governors compared, the bars, and ok.
    #[arg(long)]
    json: bool,
}

#[derive(Default)]
struct Worst {
    law_c: f64,
    law_kappa: f64,
    step_u: f64,
    step_ut: f64,
    step_xt: f64,
    step_alpha: f64,
    step_alpha_c: f64,
}

pub fn run(args: &Args) -> Result<(), Failure> {
    let sys = crate::load_system(&args.system)?;
    let design = crate::design(&sys)?;
    let nu = rate(None, &sys)?;
    let mu = smoothing(None, &sys)?;
    let pre = crate::simulate::prefilter(None, &sys);
    let online = OnlineController::new(
        design.controller_data(&sys),
        Mode::Standard,
        policy(PolicyArg::NearestInner),
    )
    .with_rate(nu);
    let table = law_for(&args.table, &online.data)?;
    let scenarios = if args.scenario.is_empty() {
        shipped_scenarios(&sys, &args.system)
    } else {
        args.scenario.clone()
    };
    let gu = table.data.gu.iter().fold(0.0f64, |a, &g| a.max(g.abs()));
    let (n, m) = (table.n(), table.m());
    let mut worst = Worst::default();
    // 1. The law at points of Ωv.
    let uniform = sample(&table, &design.outer_vertices.vertices, args.points);
    let points = uniform.iter().enumerate().map(|(i, p)| {
        let outer = table.data.outer.gauge(p).max(f64::MIN_POSITIVE);
        let inner = table.data.inner.gauge(p).max(f64::MIN_POSITIVE);
        let scale = match i % 3 {
            0 => 1.0,
            1 => (1.0 - 1e-6) / outer,
            // Inner gauge 0.1, 0.2, …, 1.0 in turn: inside Ωo ⊂ Ωv.
            _ => ((i / 3) % 10 + 1) as f64 / 10.0 / inner,
        };
        p.iter().map(|v| v * scale).collect::<Vec<f64>>()
    });
    let (mut kappa, mut scratch) = (vec![0.0; m], vec![0.0; 2 * n]);
    let mut count = 0;
    for p in points {
        count += 1;
        let (dc, dk) = law_difference(&online, &table, &p, &mut kappa, &mut scratch)?;
        worst.law_c = worst.law_c.max(dc);
        worst.law_kappa = worst.law_kappa.max(dk / gu);
    }
    // 2. The step along each scenario, from the same state; each run as
    // written and again from near a vertex of Ωv with x̃ = 0 (a start at
    // x̃ = x keeps the error, and so the law, at zero in standard IBT).
    let near_vertex = design.outer_vertices.vertices.first().map(|v| v * 0.9);
    let mut steps = 0;
    let governors = crate::simulate::governors(mu);
    let has_vertex = near_vertex.is_some();
    // Without a scenario the step is still checked — a check that does
    // not run must not read "ok" — along a regulation to the origin (run
    // from near a vertex of Ωv below).
    let mut loaded = Vec::new();
    for path in &scenarios {
        let sc = Scenario::from_file(path, &sys.a, &sys.b)
            .map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
        loaded.push((path.display().to_string(), sc));
    }
    let regulation = loaded.is_empty();
    if regulation {
        loaded.push((
            REGULATION.to_string(),
            Scenario {
                steps: REGULATION_STEPS,
                x0: DVector::zeros(n),
                virtual0: Virtual0::Origin,
                reference: vec![DVector::zeros(n); REGULATION_STEPS + 1],
            },
        ));
    }
    let runs = governors.iter().flat_map(|&(_, mode, mu)| {
        let g = (mode, mu);
        loaded.iter().flat_map(move |(name, sc)| {
            [false, true]
                .into_iter()
                .filter(move |&v| !v || has_vertex)
                .map(move |v| (g, name, sc, v))
        })
    });
    for ((mode, mu), path, sc, from_vertex) in runs {
        let mut sc = sc.clone();
        if let (true, Some(v)) = (from_vertex, &near_vertex) {
            sc.x0 = v.clone();
            sc.virtual0 = Virtual0::Origin;
        }
        let xt0 = match sc.virtual0 {
            Virtual0::Origin => DVector::zeros(n),
            Virtual0::State => sc.x0.clone(),
        };
        let online = OnlineController::new(online.data.clone(), mode, online.policy)
            .with_rate(nu)
            .with_smoothing(mu);
        let online = crate::simulate::with_prefilter(online, pre, &args.system)?;
        let settings = Settings {
            policy: online.policy,
            rate: nu,
            mode,
            smoothing: mu,
            prefilter: pre,
        };
        let mut runtime = Controller::new(&table, settings, xt0.as_slice())
            .map_err(|e| Failure::Internal(format!("runtime controller: {e}")))?;
        let (mut x, mut xt, mut prev) = (sc.x0.clone(), xt0, None::<DVector<f64>>);
        for k in 0..sc.steps {
            let r = &sc.reference[k + 1];
            let at = |e: &dyn std::fmt::Display| {
                Failure::Internal(format!("{path} ({} μ = {mu}) step {k}: {e}", mode.name()))
            };
            let so = online
                .step_after(&x, &xt, r, prev.as_ref())
                .map_err(|e| at(&e))?;
            runtime
                .set_virtual_state(xt.as_slice(), prev.as_ref().map(|p| p.as_slice()))
                .map_err(|e| at(&e))?;
            let sr = runtime
                .step(x.as_slice(), r.as_slice())
                .map_err(|e| at(&e))?;

            worst.step_u = worst.step_u.max(amax_diff(so.u.as_slice(), sr.u) / gu);
            worst.step_ut = worst.step_ut.max(amax_diff(so.ut.as_slice(), sr.ut) / gu);
            worst.step_xt = worst
                .step_xt
                .max(table.data.outer.distance(so.xt.as_slice(), sr.xt));
            worst.step_alpha = worst.step_alpha.max((so.alpha - sr.alpha).abs());
            worst.step_alpha_c = worst
                .step_alpha_c
                .max((so.alpha * so.c - sr.alpha * sr.c).abs());
            x = &sys.a * &x + &sys.b * &so.u;
            xt = so.xt_next;
            prev = Some(so.ut);
            steps += 1;
        }
    }
    let checks = [
        ("law: |Δc|", worst.law_c, C_BAR),
        ("law: ‖Δκ‖∞/max|gu|", worst.law_kappa, KAPPA_BAR),
        ("step: ‖Δu‖∞/max|gu|", worst.step_u, KAPPA_BAR),
        ("step: ‖Δũ‖∞/max|gu|", worst.step_ut, KAPPA_BAR),
        ("step: max|Fv Δx̃|", worst.step_xt, KAPPA_BAR),
        ("step: |Δα|", worst.step_alpha, KAPPA_BAR),
        ("step: |Δ(αc)|", worst.step_alpha_c, KAPPA_BAR),
    ];
    // No step compared is a check that did not run.
    let ok = steps > 0 && checks.iter().all(|(_, v, bar)| v <= bar);
    if args.json {
        let out = json!({
            "system": sys.name, "points": count, "steps": steps,
            "scenarios": loaded.iter().map(|(name, _)| name.clone()).collect::<Vec<_>>(),
            "law_c": worst.law_c, "law_kappa": worst.law_kappa,
            "step_u": worst.step_u, "step_ut": worst.step_ut,
            "step_xt": worst.step_xt, "step_alpha": worst.step_alpha,
            "step_alpha_c": worst.step_alpha_c,
            "governors": ["standard", "extended", format!("smoothed extended (μ = {mu})")],
            "c_bar": C_BAR, "kappa_bar": KAPPA_BAR, "ok": ok,
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&out).expect("serializable")
        );
    } else {
        println!(
            "{}: {count} points of Ωv; {steps} steps of {} scenario(s), each as written and from near a vertex of Ωv, \
             with each governor (standard, extended, smoothed extended μ = {mu})",
            sys.name,
            loaded.len()
        );
        if regulation {
            println!(
                "  (no scenario beside the system file, ../scenarios/{}.toml, nor --scenario: the step along {REGULATION})",
                sys.name
            );
        }
        for (name, v, bar) in checks {
            println!(
                "  {:4} {name:<24} {v:.2e}  (bar {bar:.0e})",
                if v <= bar { "ok" } else { "FAIL" }
            );
        }
    }
    if ok {
        Ok(())
    } else {
        Err(Failure::Internal(
            "the table and the online controller differ beyond the bars".into(),
        ))
    }
}

/// The step's run when no scenario is found: from near a vertex of `Ωv`,
/// `x̃ = 0`, toward the origin.
const REGULATION: &str = "a regulation to the origin (built in)";
const REGULATION_STEPS: usize = 100;

/// The shipped scenarios of `sys`, beside its file `system`:
/// `../scenarios/<name>.toml` from the file's folder (for the paper's double
/// integrator its four), those that exist.
pub fn shipped_scenarios(sys: &System, system: &Path) -> Vec<PathBuf> {
    let names: Vec<String> = if sys.name == "double_integrator" {
        ["paper", "model_inside", "steps", "sinusoid"]
            .map(String::from)
            .to_vec()
    } else {
        vec![sys.name.clone()]
    };
    let dir = system
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join("../scenarios");
    names
        .iter()
        .map(|n| dir.join(format!("{n}.toml")))
        .filter(|p| p.exists())
        .collect()
}
