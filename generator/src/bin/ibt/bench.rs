//! `ibt bench SYSTEM TABLE [--json]`: explicit and online, side by side in
//! one run, on the same sampled points: the control step (the runtime's
//! against the fully online one, for standard, extended and smoothed
//! extended IBT), the governor alone (the runtime's QP against the online
//! one), the law alone (`c`, `κ` at `θ`), and point location (tree and
//! sequential); then the step along scenarios, in closed loop, where the
//! governor's QPs meet their harder cases.

use crate::simulate::{law_for, policy, rate, smoothing, PolicyArg};
use crate::Failure;
use ibt::online::{Mode, OnlineController};
use ibt::sim::scenario::{Scenario, Virtual0};
use nalgebra::DVector;
use serde_json::json;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// A system file (TOML).
    system: PathBuf,
    /// Its table, from `ibt generate`.
    table: PathBuf,
    /// How many points of Ωv to time at (uniform, from a fixed seed).
    #[arg(long, default_value_t = 500)]
    points: usize,
    /// Print one JSON object: explicit_step_ns, online_step_ns (each
    /// {median, p99}, standard IBT), ratio_median, the same for the
    /// extended and smoothed governors under "governors" (with the
    /// governor alone: explicit_qp_ns, online_qp_ns, qp_ratio_median), and
    /// law_*, locate_* alike.
    #[arg(long)]
    json: bool,
    /// Scenarios along which to time the step in closed loop as well
    /// (repeatable): the runtime's own loop `x⁺ = Ax + Bu`, each step timed
    /// once as deployed (its QP warm from the step before), and the online
    /// step at the same states. Default: the system's shipped scenarios,
    /// as `ibt verify` finds them (none found: the section is left out).
    #[arg(long)]
    scenario: Vec<PathBuf>,
}

/// A fast call is repeated this many times per point, so that one timing
/// spans well over the clock's resolution.
const REPEATS: usize = 64;

/// Median and 99th percentile of `ns` (sorted in place).
fn quantiles(ns: &mut [f64]) -> (f64, f64) {
    ns.sort_by(f64::total_cmp);
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

/// Nanoseconds per call of `f`, repeated `times` times.
fn time(times: usize, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    for _ in 0..times {
        f();
    }
    start.elapsed().as_secs_f64() * 1e9 / times as f64
}

/// Points of Ωv: uniform in its bounding box, kept when inside (a fixed
/// linear congruential sequence: the same points every run).
pub fn sample(table: &ibt_runtime::Table, outer: &[DVector<f64>], count: usize) -> Vec<Vec<f64>> {
    let n = table.n();
    let (lo, hi): (Vec<f64>, Vec<f64>) = (0..n)
        .map(|i| {
            outer
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
                    (l.min(v[i]), h.max(v[i]))
                })
        })
        .unzip();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        let p: Vec<f64> = (0..n)
            .map(|i| lo[i] + (hi[i] - lo[i]) * uniform())
            .collect();
        if table.data.outer.gauge(&p) <= 1.0 {
            out.push(p);
        }
    }
    out
}

pub fn run(args: &Args) -> Result<(), Failure> {
    if args.points == 0 {
        return Err(Failure::Input("--points must be at least 1".into()));
    }
    let sys = crate::load_system(&args.system)?;
    let design = crate::design(&sys)?;
    let nu = rate(None, &sys)?;
    let mu = smoothing(None, &sys)?;
    let pre = crate::simulate::prefilter(None, &sys);
    let controller = |mode, mu| {
        let c = OnlineController::new(
            design.controller_data(&sys),
            mode,
            policy(PolicyArg::NearestInner),
        )
        .with_rate(nu)
        .with_smoothing(mu);
        crate::simulate::with_prefilter(c, pre, &args.system)
    };
    let online = controller(Mode::Standard, 0.0)?;
    let table = law_for(&args.table, &online.data)?;
    // Each governor: the online controller and the runtime's, side by side.
    let settings = |mode, mu| ibt_runtime::control::Settings {
        policy: online.policy,
        rate: nu,
        mode,
        smoothing: mu,
        prefilter: pre,
    };
    let runtime_at = |mode, mu, xt0: &[f64]| {
        ibt_runtime::control::Controller::new(&table, settings(mode, mu), xt0)
            .map_err(|e| Failure::Internal(format!("runtime controller: {e}")))
    };
    let mut governors = Vec::new();
    for (name, mode, mu) in crate::simulate::governors(mu) {
        let runtime = runtime_at(mode, mu, &vec![0.0; table.n()])?;
        governors.push(Governor {
            name,
            online: controller(mode, mu)?,
            runtime,
            explicit_ns: Vec::new(),
            online_ns: Vec::new(),
            explicit_qp_ns: Vec::new(),
            online_qp_ns: Vec::new(),
            worst_u: 0.0,
        });
    }
    let points = sample(&table, &design.outer_vertices.vertices, args.points);
    let (n, m) = (table.n(), table.m());
    let (mut kappa, mut scratch) = (vec![0.0; m], vec![0.0; 2 * n]);
    let gu = table.data.gu.iter().fold(0.0f64, |a, &g| a.max(g.abs()));
    let zero = DVector::zeros(n);
    let mut t = Timings::default();
    let mut worst_kappa = 0.0f64;
    let origin = vec![0.0; n];
    for p in &points {
        let theta = DVector::from_column_slice(p);
        for g in governors.iter_mut() {
            // The step at x = θ with x̃ (or its prediction) = 0 and a
            // reference at the origin: the governor is feasible with α = 1
            // there, whatever the point.
            let on = g.online.step(&theta, &zero, &zero).map_err(|e| {
                Failure::Internal(format!("online {} step at {theta:?}: {e}", g.name))
            })?;
            // The virtual state back at the origin, no previous input: the
            // same step every time.
            let fresh = |c: &mut ibt_runtime::control::Controller<'_>| {
                c.set_virtual_state(&origin, None).map(|_| ())
            };
            fresh(&mut g.runtime).map_err(|e| Failure::Internal(e.to_string()))?;
            let ex = g.runtime.step(p, &origin).map_err(|e| {
                Failure::Internal(format!("runtime {} step at {theta:?}: {e}", g.name))
            })?;
            g.worst_u = g.worst_u.max(amax_diff(on.u.as_slice(), ex.u) / gu);
            let online = &g.online;
            g.online_ns.push(time(1, || {
                black_box(online.step(&theta, &zero, &zero).ok());
            }));
            let runtime = &mut g.runtime;
            g.explicit_ns.push(time(REPEATS, || {
                let _ = fresh(runtime);
                black_box(runtime.step(black_box(p), &origin).ok());
            }));
            // The governor alone, at the same data.
            let standard = g.name == "standard";
            g.online_qp_ns.push(time(1, || {
                if standard {
                    black_box(online.governor_standard(&theta, &zero, &zero).ok());
                } else {
                    black_box(online.governor_extended(&theta, &zero, &zero).ok());
                }
            }));
            g.explicit_qp_ns.push(time(REPEATS, || {
                let _ = fresh(runtime);
                black_box(runtime.governor_input(black_box(p), &origin).ok());
            }));
        }
        // The law alone at θ: two LPs and their second stages online, point
        // location and two affine maps explicit.
        let (_, dk) = law_difference(&online, &table, p, &mut kappa, &mut scratch)?;
        worst_kappa = worst_kappa.max(dk / gu);
        t.online_law.push(time(1, || {
            if let Ok((c, rho)) = online.ibc(&theta) {
                black_box(online.kappa(&theta, c, &rho).ok());
            }
        }));
        t.explicit_law.push(time(REPEATS, || {
            if let Some(k) = table.locate(black_box(p)) {
                black_box(table.eval(k, p, &mut kappa, &mut scratch));
            }
        }));
        t.locate_tree.push(time(REPEATS, || {
            black_box(table.locate(black_box(p)));
        }));
        t.locate_sequential.push(time(REPEATS, || {
            black_box(table.locate_sequential(black_box(p), table.tree.tolerance));
        }));
    }
    let q = |v: &mut Vec<f64>| {
        let (median, p99) = quantiles(v);
        json!({"median": median, "p99": p99})
    };
    // Along the scenarios, in closed loop.
    let scenarios = if args.scenario.is_empty() {
        crate::verify::shipped_scenarios(&sys, &args.system)
    } else {
        args.scenario.clone()
    };
    let mut along = Vec::new();
    let mut scenario_steps = 0;
    for (name, mode, mu) in crate::simulate::governors(mu) {
        let online = controller(mode, mu)?;
        let (mut explicit_ns, mut online_ns) = (Vec::new(), Vec::new());
        // Steps whose extended governor took its free optimum (no QP).
        let mut free_steps = 0;
        scenario_steps = 0;
        for path in &scenarios {
            let sc = Scenario::from_file(path, &sys.a, &sys.b)
                .map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
            let at = |k: usize, e: &dyn std::fmt::Display| {
                Failure::Internal(format!("{} ({name}) step {k}: {e}", path.display()))
            };
            let xt0 = match sc.virtual0 {
                Virtual0::Origin => DVector::zeros(n),
                Virtual0::State => sc.x0.clone(),
            };
            let mut runtime = runtime_at(mode, mu, xt0.as_slice())?;
            let mut states = Vec::with_capacity(sc.steps);
            let (mut x, mut prev) = (sc.x0.clone(), None::<DVector<f64>>);
            for k in 0..sc.steps {
                let r = &sc.reference[k + 1];
                let xt = DVector::from_column_slice(runtime.virtual_state());
                let start = Instant::now();
                let step = runtime.step(black_box(x.as_slice()), r.as_slice());
                let ns = start.elapsed().as_nanos() as f64;
                let step = step.map_err(|e| at(k, &e))?;
                explicit_ns.push(ns);
                let (u, ut) = (
                    DVector::from_column_slice(step.u),
                    DVector::from_column_slice(step.ut),
                );
                states.push((x.clone(), xt, prev.replace(ut)));
                x = &sys.a * &x + &sys.b * &u;
                free_steps += usize::from(runtime.took_free_optimum() == Some(true));
            }
            // The online step at the runtime's states, after its loop (the
            // runtime's caches as a deployed loop keeps them).
            for (k, (x, xt, prev)) in states.iter().enumerate() {
                let mut done = None;
                online_ns.push(time(1, || {
                    done = Some(online.step_after(x, xt, &sc.reference[k + 1], prev.as_ref()));
                }));
                if let Some(Err(e)) = done {
                    return Err(at(k, &e));
                }
            }
            scenario_steps += sc.steps;
        }
        if scenario_steps > 0 {
            let free = (mode == Mode::Extended).then_some(free_steps);
            along.push((name, (q(&mut explicit_ns), q(&mut online_ns)), free));
        }
    }
    type Pair = (serde_json::Value, serde_json::Value);
    let steps: Vec<(&str, Pair, f64, Pair)> = governors
        .iter_mut()
        .map(|g| {
            (
                g.name,
                (q(&mut g.explicit_ns), q(&mut g.online_ns)),
                g.worst_u,
                (q(&mut g.explicit_qp_ns), q(&mut g.online_qp_ns)),
            )
        })
        .collect();
    let step = steps[0].1.clone();
    let worst_u = steps.iter().map(|s| s.2).fold(0.0, f64::max);
    let law = (q(&mut t.explicit_law), q(&mut t.online_law));
    let locate = (q(&mut t.locate_tree), q(&mut t.locate_sequential));
    let ratio = |p: &Pair| {
        p.1["median"].as_f64().unwrap_or(f64::NAN) / p.0["median"].as_f64().unwrap_or(f64::NAN)
    };
    let (step_ratio, law_ratio, locate_ratio) = (ratio(&step), ratio(&law), ratio(&locate));
    if args.json {
        let out = json!({
            "system": sys.name, "points": points.len(), "regions": table.regions.len(),
            "explicit_step_ns": step.0, "online_step_ns": step.1, "ratio_median": step_ratio,
            "explicit_law_ns": law.0, "online_law_ns": law.1, "law_ratio_median": law_ratio,
            "locate_tree_ns": locate.0, "locate_sequential_ns": locate.1,
            "locate_ratio_median": locate_ratio,
            "tree_depth": table.tree.depth, "tree_widest_leaf": table.tree.widest_leaf,
            "max_u_difference": worst_u, "max_kappa_difference": worst_kappa,
            "explicit_step": "the runtime's control step: its own governor QP, the tree, the stored law",
            "governors": steps.iter().map(|(name, step, du, qp)| json!({
                "governor": name, "explicit_step_ns": step.0, "online_step_ns": step.1,
                "ratio_median": ratio(step), "max_u_difference": du,
                "explicit_qp_ns": qp.0, "online_qp_ns": qp.1, "qp_ratio_median": ratio(qp),
            })).collect::<Vec<_>>(),
            "smoothing": mu,
            "scenarios": scenarios.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "scenario_steps": scenario_steps,
            "along_scenarios": along.iter().map(|(name, step, free)| json!({
                "governor": name, "explicit_step_ns": step.0, "online_step_ns": step.1,
                "ratio_median": ratio(step), "free_optimum_steps": free,
            })).collect::<Vec<_>>(),
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&out).expect("serializable")
        );
    } else {
        let ns = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
        println!(
            "{}: {} points of Ωv, {} regions (tree depth {}, widest leaf {})",
            sys.name,
            points.len(),
            table.regions.len(),
            table.tree.depth,
            table.tree.widest_leaf
        );
        println!("                      explicit median / p99      online median / p99    online/explicit");
        let labels = ["step: standard", "step: extended", "step: smoothed"];
        let qp_labels = [
            "governor: standard",
            "governor: extended",
            "governor: smoothed",
        ];
        let rows = steps
            .iter()
            .zip(labels)
            .map(|((_, p, _, _), label)| (label, p, ratio(p)))
            .chain(
                steps
                    .iter()
                    .zip(qp_labels)
                    .map(|((_, _, _, qp), label)| (label, qp, ratio(qp))),
            )
            .chain([
                ("law c, κ at θ", &law, law_ratio),
                ("point location", &locate, locate_ratio),
            ]);
        let line = |what: &str, (e, o): &Pair, r: f64| {
            println!(
                "  {what:<22} {:>10.0} / {:>8.0} ns  {:>10.0} / {:>8.0} ns  {r:>8.1}×",
                ns(e, "median"),
                ns(e, "p99"),
                ns(o, "median"),
                ns(o, "p99"),
            );
        };
        for (what, pair, r) in rows {
            line(what, pair, r);
        }
        println!(
            "  (smoothed: μ = {mu}; point location: online = sequential search over all regions)"
        );
        println!(
            "  largest differences: u {worst_u:.1e}, κ {worst_kappa:.1e} (relative to max|gu|)"
        );
        if along.is_empty() {
            println!(
                "  (no scenario beside the system file: --scenario FILE times the step along one)"
            );
        } else {
            println!(
                "  along {} scenario(s), {scenario_steps} steps in closed loop, each step timed once:",
                scenarios.len()
            );
            let labels = ["step: standard", "step: extended", "step: smoothed"];
            for ((_, pair, free), label) in along.iter().zip(labels) {
                line(label, pair, ratio(pair));
                if let Some(free) = free {
                    println!("    free optimum (no QP) at {free} of {scenario_steps} steps");
                }
            }
        }
    }
    Ok(())
}

/// The law at `p` online (the LPs (10), (17) and their second stages) and
/// from the table (its tree and stored maps): `(|Δc|, ‖Δκ‖∞)`. `kappa`
/// (m) and `scratch` (2n) are the table's work space. A point in no region
/// or an LP that fails is an internal failure.
pub fn law_difference(
    online: &OnlineController,
    table: &ibt_runtime::Table,
    p: &[f64],
    kappa: &mut [f64],
    scratch: &mut [f64],
) -> Result<(f64, f64), Failure> {
    let theta = DVector::from_column_slice(p);
    let (c, rho) = online
        .ibc(&theta)
        .map_err(|e| Failure::Internal(format!("online IBC LP at {p:?}: {e}")))?;
    let k_online = online
        .kappa(&theta, c, &rho)
        .map_err(|e| Failure::Internal(format!("online vertex LP at {p:?}: {e}")))?;
    let k = table.locate(p).ok_or_else(|| {
        Failure::Internal(format!("{p:?} is inside Ωv but in no region of the table"))
    })?;
    let c_table = table.eval(k, p, kappa, scratch);
    Ok(((c - c_table).abs(), amax_diff(k_online.as_slice(), kappa)))
}

/// `‖a − b‖∞`.
pub fn amax_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
}

/// One governor's two controllers and their timings.
struct Governor<'t> {
    name: &'static str,
    online: OnlineController,
    runtime: ibt_runtime::control::Controller<'t>,
    explicit_ns: Vec<f64>,
    online_ns: Vec<f64>,
    /// The governor alone: the runtime's QP (`Controller::governor_input`)
    /// and the online one (clarabel and the exact second stages).
    explicit_qp_ns: Vec<f64>,
    online_qp_ns: Vec<f64>,
    worst_u: f64,
}

#[derive(Default)]
struct Timings {
    explicit_law: Vec<f64>,
    online_law: Vec<f64>,
    locate_tree: Vec<f64>,
    locate_sequential: Vec<f64>,
}
