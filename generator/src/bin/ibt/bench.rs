//! `ibt bench SYSTEM TABLE [--json]`: explicit and online, side by side in
//! one run, on the same sampled points: the control step (the runtime's,
//! standard IBT, against the fully online one), the law alone (`c`, `κ` at
//! `θ`), and point location (tree and sequential).

use crate::simulate::{law_for, policy, rate, PolicyArg};
use crate::Failure;
use ibt::online::{Mode, OnlineController};
use ibt::system::System;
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
    /// {median, p99}), ratio_median, and law_*, locate_* alike.
    #[arg(long)]
    json: bool,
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
    let sys = System::from_file(&args.system)
        .map_err(|e| Failure::Input(format!("{}: {e}", args.system.display())))?;
    let design = crate::design(&sys)?;
    let nu = rate(None, &sys)?;
    let controller = || {
        OnlineController::new(
            design.controller_data(&sys),
            Mode::Standard,
            policy(PolicyArg::NearestInner),
        )
        .with_rate(nu)
    };
    let online = controller();
    let table = law_for(&args.table, &online.data)?;
    let settings = ibt_runtime::control::Settings {
        policy: online.policy,
        rate: nu,
        ..Default::default()
    };
    let mut explicit =
        ibt_runtime::control::Controller::new(&table, settings, &vec![0.0; table.n()])
            .map_err(|e| Failure::Internal(format!("runtime controller: {e}")))?;
    let points = sample(&table, &design.outer_vertices.vertices, args.points);
    let (n, m) = (table.n(), table.m());
    let (mut kappa, mut scratch) = (vec![0.0; m], vec![0.0; 2 * n]);
    let gu = table.data.gu.iter().fold(0.0f64, |a, &g| a.max(g.abs()));
    let zero = DVector::zeros(n);
    let mut t = Timings::default();
    let (mut worst_u, mut worst_kappa) = (0.0f64, 0.0f64);
    for p in &points {
        let theta = DVector::from_column_slice(p);
        // The step at x = θ with x̃ = 0 and a reference at the origin: the
        // governor is feasible with α = 1 there, whatever the point.
        let on = online
            .step(&theta, &zero, &zero)
            .map_err(|e| Failure::Internal(format!("online step at {theta:?}: {e}")))?;
        let origin = vec![0.0; n];
        let fresh = |c: &mut ibt_runtime::control::Controller<'_>| {
            // The virtual state back at the origin, no previous input: the
            // same step every time.
            c.set_virtual_state(&origin, None).map(|_| ())
        };
        fresh(&mut explicit).map_err(|e| Failure::Internal(e.to_string()))?;
        let ex = explicit
            .step(p, &origin)
            .map_err(|e| Failure::Internal(format!("runtime step at {theta:?}: {e}")))?;
        worst_u = worst_u.max(amax_diff(on.u.as_slice(), ex.u) / gu);
        t.online_step.push(time(1, || {
            black_box(online.step(&theta, &zero, &zero).ok());
        }));
        t.explicit_step.push(time(REPEATS, || {
            let _ = fresh(&mut explicit);
            black_box(explicit.step(black_box(p), &origin).ok());
        }));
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
    let step = (q(&mut t.explicit_step), q(&mut t.online_step));
    let law = (q(&mut t.explicit_law), q(&mut t.online_law));
    let locate = (q(&mut t.locate_tree), q(&mut t.locate_sequential));
    let ratio = |p: &(serde_json::Value, serde_json::Value)| {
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
        for (what, (e, o), r) in [
            ("control step", &step, step_ratio),
            ("law c, κ at θ", &law, law_ratio),
            ("point location", &locate, locate_ratio),
        ] {
            println!(
                "  {what:<22} {:>10.0} / {:>8.0} ns  {:>10.0} / {:>8.0} ns  {r:>8.1}×",
                ns(e, "median"),
                ns(e, "p99"),
                ns(o, "median"),
                ns(o, "p99"),
            );
        }
        println!("  (point location: online = sequential search over all regions)");
        println!(
            "  largest differences: u {worst_u:.1e}, κ {worst_kappa:.1e} (relative to max|gu|)"
        );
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

#[derive(Default)]
struct Timings {
    explicit_step: Vec<f64>,
    online_step: Vec<f64>,
    explicit_law: Vec<f64>,
    online_law: Vec<f64>,
    locate_tree: Vec<f64>,
    locate_sequential: Vec<f64>,
}
