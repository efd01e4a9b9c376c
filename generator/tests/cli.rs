//! The `ibt` binary: exit statuses, `--help`, and machine output.

#![allow(clippy::needless_range_loop)]

use std::path::PathBuf;
use std::process::Command;

fn ibt() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ibt"))
}

/// Runs `cmd`, which must succeed, and parses its standard output as JSON.
fn succeeded_json(cmd: &mut Command) -> serde_json::Value {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("valid JSON")
}

fn data(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../data")
        .join(path)
}

#[test]
fn help_for_every_command() {
    for args in [
        vec!["--help"],
        vec!["sets", "--help"],
        vec!["simulate", "--help"],
        vec!["generate", "--help"],
        vec!["inspect", "--help"],
        vec!["eval", "--help"],
        vec!["bench", "--help"],
        vec!["export", "--help"],
        vec!["verify", "--help"],
    ] {
        let out = ibt().args(&args).output().unwrap();
        assert!(out.status.success(), "{args:?}");
        assert!(String::from_utf8_lossy(&out.stdout).contains("Usage"));
    }
}

#[test]
fn sets_json_has_the_documented_keys() {
    let out = ibt()
        .args(["sets"])
        .arg(data("systems/double_integrator.toml"))
        .arg("--json")
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    assert_eq!(v["K"].as_array().unwrap().len(), 1);
    for set in ["inner", "outer"] {
        let f = v[set]["F"].as_array().unwrap();
        let g = v[set]["g"].as_array().unwrap();
        assert_eq!(f.len(), g.len());
        assert!(f.iter().all(|r| r.as_array().unwrap().len() == 2));
    }
    assert!(v["certificates"]
        .as_array()
        .unwrap()
        .iter()
        .all(|c| c["ok"] == true));
}

#[test]
fn sets_text_reports_ok_certificates() {
    let out = ibt()
        .args(["sets"])
        .arg(data("systems/double_integrator.toml"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.matches("  ok ").count(), 8, "{text}");
    assert!(!text.contains("FAIL"));
}

#[test]
fn bad_input_exits_2_without_panicking() {
    let dir = std::env::temp_dir().join(format!("ibt-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = ibt_cases();
    let mut files = vec![(dir.join("missing.toml"), None)];
    for (i, (what, from, to, key)) in cases.iter().enumerate() {
        let p = dir.join(format!("bad{i}.toml"));
        std::fs::write(&p, good().replacen(from, to, 1)).unwrap();
        files.push((p, Some((what, key))));
    }
    for (p, case) in files {
        let out = ibt().arg("sets").arg(&p).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{case:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        if let Some((_, key)) = case {
            assert!(err.contains(&format!("{key}:")), "{case:?}: {err}");
        }
    }
    // Unknown command or flag: clap's usage error, also status 2.
    assert_eq!(
        ibt().arg("frobnicate").output().unwrap().status.code(),
        Some(2)
    );
    std::fs::remove_dir_all(&dir).ok();
}

// A few cases, kept local so this package does not depend on the tests crate.
fn good() -> String {
    std::fs::read_to_string(data("systems/double_integrator.toml")).unwrap()
}
/// The shipped double integrator with its `[governor] q = I` line replaced
/// by `governor` (checked to have been there).
fn with_governor(governor: &str) -> String {
    let shipped = "[governor]\nq = [[1.0, 0.0], [0.0, 1.0]]";
    let text = good();
    assert!(text.contains(shipped), "the shipped governor weight");
    text.replace(shipped, governor)
}
fn ibt_cases() -> Vec<(&'static str, &'static str, &'static str, &'static str)> {
    vec![
        (
            "ragged a",
            "a = [[1.0, 0.08], [0.0, 1.0]]",
            "a = [[1.0, 0.08], [0.0]]",
            "a",
        ),
        ("nan", "b = [[0.0032], [0.08]]", "b = [[nan], [0.08]]", "b"),
        (
            "empty input",
            "upper = [5.0]",
            "upper = [-6.0]",
            "input.lower",
        ),
        (
            "unstabilizable",
            "b = [[0.0032], [0.08]]",
            "b = [[0.0], [0.0]]",
            "a, b",
        ),
        ("steps 0", "steps = 10 ", "steps = 0 ", "outer.steps"),
        (
            "negative smoothing",
            "[governor]",
            "[governor]\nsmoothing = -1.0",
            "governor.smoothing",
        ),
        (
            "negative rate",
            "[governor]",
            "[governor]\nrate = -0.5",
            "governor.rate",
        ),
        (
            "Qg with B'QgB singular",
            "[governor]\nq = [[1.0, 0.0], [0.0, 1.0]]",
            "[governor]\nq = [[0.0, 0.0], [0.0, 0.0]]",
            "governor.q",
        ),
        (
            "Qg indefinite",
            "[governor]\nq = [[1.0, 0.0], [0.0, 1.0]]",
            "[governor]\nq = [[1.0, 0.0], [0.0, -1.0]]",
            "governor.q",
        ),
        ("not toml", "[state]", "[state", "not valid TOML"),
    ]
}

#[test]
fn simulate_writes_the_documented_csv() {
    let out_csv = std::env::temp_dir().join(format!("ibt-sim-{}.csv", std::process::id()));
    let out = ibt()
        .arg("simulate")
        .arg(data("systems/double_integrator.toml"))
        .arg("--scenario")
        .arg(data("scenarios/steps.toml"))
        .args(["--mode", "standard", "--solver", "online", "--json", "-o"])
        .arg(&out_csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["max_violation"].as_f64().unwrap() <= 1e-9);
    for key in [
        "tracking_cost",
        "virtual_cost",
        "mean_alpha",
        "step_time_us",
    ] {
        assert!(v[key].as_f64().is_some_and(|c| c >= 0.0), "{key}");
    }
    let text = std::fs::read_to_string(&out_csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "k,x1,x2,xt1,xt2,xref1,xref2,u1,ut1,alpha,c"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 301, "300 steps and the terminal row");
    // The terminal row k = 300 holds x and xref only.
    let last = &rows[300];
    assert_eq!(last[0], "300");
    assert!(last[3].is_empty() && last[4].is_empty() && last[7].is_empty() && last[10].is_empty());
    // The printed tracking cost, recomputed from the file: Σ_{k=1..300} ‖x_k − xref_k‖².
    let num = |s: &str| s.parse::<f64>().unwrap();
    let cost: f64 = rows[1..]
        .iter()
        .map(|r| (num(r[1]) - num(r[5])).powi(2) + (num(r[2]) - num(r[6])).powi(2))
        .sum();
    let printed = v["tracking_cost"].as_f64().unwrap();
    assert!(
        (cost - printed).abs() <= 1e-9 * printed,
        "cost from the CSV {cost} vs printed {printed}"
    );
    std::fs::remove_file(&out_csv).ok();
}

#[test]
fn simulate_bad_input_exits_2() {
    let dir = std::env::temp_dir().join(format!("ibt-sim-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("outside", "steps = 10\nx0 = [2.6, 3.0]\n[reference]\nkind = \"steps\"\nat = [0]\nvalues = [[0.0, 0.0]]\n", "outer set"),
        ("dims", "steps = 10\nx0 = [0.0, 0.0, 0.0]\n[reference]\nkind = \"steps\"\nat = [0]\nvalues = [[0.0, 0.0]]\n", "x0"),
        ("nan", "steps = 10\nx0 = [0.0, 0.0]\n[reference]\nkind = \"steps\"\nat = [0]\nvalues = [[nan, 0.0]]\n", "reference.values"),
        ("kind", "steps = 10\nx0 = [0.0, 0.0]\n[reference]\nkind = \"spline\"\n", "reference.kind"),
        ("csv", "steps = 3\nx0 = [0.0, 0.0]\n[reference]\nkind = \"csv\"\nfile = \"r.csv\"\n", "non-finite"),
    ];
    std::fs::write(dir.join("r.csv"), "0,0\n1,inf\n0,0\n0,0\n").unwrap();
    for (name, text, needle) in cases {
        let p = dir.join(format!("{name}.toml"));
        std::fs::write(&p, text).unwrap();
        let out = ibt()
            .arg("simulate")
            .arg(data("systems/double_integrator.toml"))
            .arg("--scenario")
            .arg(&p)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(
            err.contains(needle) && !err.contains("panicked"),
            "{name}: {err}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Bad governor flags are bad input (exit 2, the flag named); a
/// semi-definite Qg with B'QgB ≻ 0 is accepted.
#[test]
fn governor_flags_and_semidefinite_weight() {
    let run = |extra: &[&str]| {
        ibt()
            .arg("simulate")
            .arg(data("systems/double_integrator.toml"))
            .arg("--scenario")
            .arg(data("scenarios/steps.toml"))
            .args(extra)
            .output()
            .unwrap()
    };
    for (flags, needle) in [
        (
            &["--mode", "standard", "--smoothing", "1"][..],
            "--smoothing",
        ),
        (&["--mode", "extended", "--smoothing=-1"][..], "smoothing"),
        (&["--rate=-2"][..], "rate"),
    ] {
        let out = run(flags);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flags:?}: {err}");
        assert!(
            err.contains(needle) && !err.contains("panicked"),
            "{flags:?}: {err}"
        );
    }
    // Position only: B'QgB = 0.0032² > 0.
    let dir = std::env::temp_dir().join(format!("ibt-qg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let sys = dir.join("di.toml");
    std::fs::write(
        &sys,
        with_governor("[governor]\nq = [[1.0, 0.0], [0.0, 0.0]]"),
    )
    .unwrap();
    let out = ibt()
        .arg("simulate")
        .arg(&sys)
        .arg("--scenario")
        .arg(data("scenarios/steps.toml"))
        .args(["--mode", "standard", "--json"])
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["fallback_steps"].as_u64(), Some(0));
}

/// The steady-state pre-filter: on, it is named in the summary and every
/// step is exact; with a `Qg` that does not see the steady states
/// (`diag(0, 1)` on the double integrator, whose steady states are
/// `(x1, 0)`) the projection is not unique: bad input, exit 2, the keys
/// named, with the flag as with the file's `[governor] prefilter`; an
/// unknown value of the flag is refused too.
#[test]
fn the_prefilter_flag_and_a_weight_blind_to_the_steady_states() {
    let dir = std::env::temp_dir().join(format!("ibt-prefilter-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let blind = dir.join("blind.toml");
    std::fs::write(
        &blind,
        with_governor("[governor]\nq = [[0.0, 0.0], [0.0, 1.0]]"),
    )
    .unwrap();
    let in_file = dir.join("in_file.toml");
    std::fs::write(
        &in_file,
        with_governor("[governor]\nq = [[0.0, 0.0], [0.0, 1.0]]\nprefilter = \"steady-state\""),
    )
    .unwrap();
    let run = |sys: &std::path::Path, extra: &[&str]| {
        ibt()
            .arg("simulate")
            .arg(sys)
            .arg("--scenario")
            .arg(data("scenarios/steps.toml"))
            .args(extra)
            .output()
            .unwrap()
    };
    let cases: [(&std::path::Path, &[&str], &str); 3] = [
        (
            &blind,
            &["--prefilter", "steady-state"],
            "governor.prefilter",
        ),
        (&in_file, &[], "governor.prefilter"),
        (&blind, &["--prefilter", "steady"], "--prefilter"),
    ];
    for (sys, flags, needle) in cases {
        let out = run(sys, flags);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flags:?}: {err}");
        assert!(
            err.contains(needle) && !err.contains("panicked"),
            "{flags:?}: {err}"
        );
    }
    let out = run(
        &data("systems/double_integrator.toml"),
        &["--prefilter", "steady-state", "--json"],
    );
    std::fs::remove_dir_all(&dir).ok();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["prefilter"], "steady-state");
    assert_eq!(v["fallback_steps"].as_u64(), Some(0));
}

#[test]
fn plot_draws_three_svg_pictures() {
    let dir = std::env::temp_dir().join(format!("ibt-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("run.csv");
    let sim = ibt()
        .arg("simulate")
        .arg(data("systems/double_integrator.toml"))
        .arg("--scenario")
        .arg(data("scenarios/steps.toml"))
        .arg("-o")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(sim.status.success());
    let out = ibt()
        .arg("plot")
        .arg(data("systems/double_integrator.toml"))
        .arg("--csv")
        .arg(&csv)
        .arg("-o")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in ["sets.svg", "alpha_c.svg", "states_input.svg"] {
        let text = std::fs::read_to_string(dir.join(name)).unwrap();
        assert!(text.contains("<svg") && text.contains("polyline"), "{name}");
    }
    // A CSV of another system's shape is refused as bad input.
    let bad = ibt()
        .arg("plot")
        .arg(data("systems/two_input.toml"))
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn simulate_refuses_a_table_without_the_explicit_solver() {
    let out = ibt()
        .arg("simulate")
        .arg(data("systems/double_integrator.toml"))
        .arg("--scenario")
        .arg(data("scenarios/steps.toml"))
        .args(["--table", "t.ibt"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--solver explicit"));
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ibt-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn facet_limit_is_bad_input_with_a_message() {
    let out = ibt()
        .args(["sets", "--max-facets", "50"])
        .arg(data("systems/triple_integrator.toml"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("over the limit of 50"), "{err}");
}

#[test]
fn scenario_typos_and_runaway_lengths_are_refused() {
    let dir = temp_dir("scenario");
    for (text, key) in [
        ("steps = 10\nx0 = [0.0, 0.0]\nvirtual = \"state\"\n[reference]\nkind = \"csv\"\nfile = \"r.csv\"\n", "virtual"),
        ("steps = 1000000000\nx0 = [0.0, 0.0]\n[reference]\nkind = \"steps\"\nat = [0]\nvalues = [[1.0, 0.0]]\n", "steps"),
        ("steps = 10\nx0 = [0.0, 0.0]\n[reference]\nkind = \"steps\"\nat = [0]\nvalues = [[1.0, 0.0]]\nperiod = [3]\n", "reference.period"),
    ] {
        let p = dir.join("s.toml");
        std::fs::write(&p, text).unwrap();
        let out = ibt()
            .args(["simulate"])
            .arg(data("systems/double_integrator.toml"))
            .arg("--scenario")
            .arg(&p)
            .args(["--mode", "standard", "--solver", "online"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{text}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(key) && !err.contains("panicked"), "{err}");
    }
}

/// A one-state system runs through sets, the simulator and the pictures
/// (the plane picture is skipped), and a demo that cannot start exits 2
/// like `simulate` and leaves no file behind.
#[test]
fn one_state_demo_and_a_bad_start() {
    let dir = temp_dir("one");
    let sys = dir.join("one.toml");
    std::fs::write(
        &sys,
        "a = [[1.1]]\nb = [[0.5]]\n[state]\nlower = [-3.0]\nupper = [3.0]\n[input]\nlower = [-1.0]\nupper = [1.0]\n[lqr]\nq = [[1.0]]\nr = [[1.0]]\n[outer]\nsteps = 5\n",
    )
    .unwrap();
    // The demo from x0 into the folder `out`.
    let demo = |x0: f64, out: &str| {
        let sc = dir.join(format!("{out}.toml"));
        std::fs::write(
            &sc,
            format!("steps = 30\nx0 = [{x0}]\n[reference]\nkind = \"steps\"\nat = [0]\nvalues = [[2.0]]\n"),
        )
        .unwrap();
        let out_dir = dir.join(out);
        let run = ibt()
            .arg("demo")
            .arg(&sys)
            .arg("--scenario")
            .arg(&sc)
            .arg("-o")
            .arg(&out_dir)
            .output()
            .unwrap();
        (run, out_dir)
    };
    let (run, out_dir) = demo(0.5, "out");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    for f in [
        "standard.csv",
        "extended.csv",
        "alpha_c.svg",
        "states_input.svg",
    ] {
        assert!(out_dir.join(f).exists(), "{f}");
    }
    assert!(!out_dir.join("sets.svg").exists());
    // x0 = 2.9 is inside X but outside Ωv (half-width about 2.54).
    let (run, bad_dir) = demo(2.9, "bad");
    assert_eq!(
        run.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let left = std::fs::read_dir(&bad_dir).map_or(0, |d| d.count());
    assert_eq!(left, 0, "files left behind");
}

/// `ibt generate` on a shipped system into `table`.
fn generate(system: &str, table: &std::path::Path, extra: &[&str]) -> std::process::Output {
    ibt()
        .arg("generate")
        .arg(data(system))
        .arg("-o")
        .arg(table)
        .args(extra)
        .output()
        .unwrap()
}

/// generate → inspect → eval on the double integrator: the table is
/// certified, inspect reads back what generate reported, and eval gives,
/// for points inside Ωv, `c` in [0, 1] and `κ ∈ U` (|κ| ≤ 5), `c = 0` at
/// the origin (in Ωo) and `c = 1` at a vertex of Ωv, `outside` beyond it.
#[test]
fn generate_inspect_eval_round_trip() {
    let dir = temp_dir("round-trip");
    let table = dir.join("di.ibt");
    let out = generate("systems/double_integrator.toml", &table, &["--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let g: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    assert!(g["checks"]
        .as_array()
        .unwrap()
        .iter()
        .all(|c| c["ok"] == true));
    let out = ibt()
        .arg("inspect")
        .arg(&table)
        .arg("--json")
        .output()
        .unwrap();
    assert!(out.status.success());
    let i: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    assert_eq!(i["regions"], g["regions"]);
    assert_eq!(i["bytes"], g["bytes"]);
    assert_eq!(i["n"], 2);
    // The tree's stated worst case: at least one split, every leaf testing
    // fewer regions than sequential search would.
    let depth = i["point_location"]["depth"].as_u64().expect("depth");
    let widest = i["point_location"]["widest_leaf"]
        .as_u64()
        .expect("widest leaf");
    assert!(depth >= 1 && widest >= 1, "{}", i["point_location"]);
    assert!(widest < i["regions"].as_u64().unwrap());
    let points = dir.join("points.csv");
    std::fs::write(
        &points,
        "theta1,theta2\n0,0\n1.0,0.5\n-2.0,1.0\n2.6,0.2\n50,0\n",
    )
    .unwrap();
    let out = ibt()
        .arg("eval")
        .arg(&table)
        .arg("--points")
        .arg(&points)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<Vec<&str>> = text.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows[0], ["status", "region", "c", "kappa1"]);
    assert_eq!(rows.len(), 6);
    for r in &rows[1..5] {
        assert_eq!(r[0], "ok", "{r:?}");
        let c: f64 = r[2].parse().unwrap();
        let k: f64 = r[3].parse().unwrap();
        assert!((0.0..=1.0).contains(&c) && k.abs() <= 5.0 + 1e-9, "{r:?}");
    }
    assert_eq!(
        rows[1][2].parse::<f64>().unwrap(),
        0.0,
        "c = 0 at the origin"
    );
    // (2.6, 0.2), the paper's start, is a vertex of Ωv: c = 1 there.
    let c_vertex: f64 = rows[4][2].parse().unwrap();
    assert!(
        (c_vertex - 1.0).abs() <= 1e-12,
        "c = {c_vertex} at a vertex of Ωv"
    );
    assert_eq!(rows[5], ["outside", "", "", ""]);
}

/// `generate --cross-check` adds the mpLP's four named checks to the
/// JSON, all passing on the double integrator: one mpLP region per cell
/// (no optimal face there is more than a point).
#[test]
fn generate_cross_check_reports_the_mplp() {
    let dir = temp_dir("cross-check");
    let table = dir.join("di.ibt");
    let out = generate(
        "systems/double_integrator.toml",
        &table,
        &["--json", "--cross-check"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let g: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    let checks = g["checks"].as_array().unwrap();
    let mplp: Vec<&serde_json::Value> = checks
        .iter()
        .filter(|c| c["name"].as_str().unwrap().starts_with("mpLP"))
        .collect();
    assert_eq!(mplp.len(), 4, "{checks:?}");
    assert!(mplp.iter().all(|c| c["ok"] == true), "{mplp:?}");
    let cover = mplp[0]["detail"].as_str().unwrap();
    assert_eq!(cover, format!("{} regions", g["cells"]), "{cover}");
}

/// A fresh directory `name` holding the double integrator's table.
fn double_integrator_table(name: &str) -> (PathBuf, PathBuf) {
    let dir = temp_dir(name);
    let table = dir.join("di.ibt");
    assert!(generate("systems/double_integrator.toml", &table, &[])
        .status
        .success());
    (dir, table)
}

/// A table holds the governor weight the runtime uses: a system file with
/// another `[governor] q` (the same A, B and sets) is refused with it by
/// `simulate --solver explicit`, `verify` and `bench` (exit 2, the weight
/// named), and accepted with its own.
#[test]
fn a_table_built_with_another_governor_weight_is_refused() {
    let (dir, table) = double_integrator_table("qg-mismatch");
    let other = dir.join("other_qg.toml");
    std::fs::write(
        &other,
        with_governor("[governor]\nq = [[2.0, 0.0], [0.0, 1.0]]"),
    )
    .unwrap();
    let scenario = data("scenarios/steps.toml");
    let runs: [Vec<std::ffi::OsString>; 3] = [
        vec![
            "simulate".into(),
            other.clone().into(),
            "--scenario".into(),
            scenario.clone().into(),
            "--solver".into(),
            "explicit".into(),
            "--table".into(),
            table.clone().into(),
        ],
        vec![
            "verify".into(),
            other.clone().into(),
            table.clone().into(),
            "--points".into(),
            "10".into(),
        ],
        vec![
            "bench".into(),
            other.clone().into(),
            table.clone().into(),
            "--points".into(),
            "10".into(),
        ],
    ];
    for args in &runs {
        let out = ibt().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("governor weight") && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
    let own = ibt()
        .arg("simulate")
        .arg(data("systems/double_integrator.toml"))
        .arg("--scenario")
        .arg(&scenario)
        .args(["--solver", "explicit", "--table"])
        .arg(&table)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert!(
        own.status.success(),
        "{}",
        String::from_utf8_lossy(&own.stderr)
    );
}

/// `ibt verify`: the double integrator's own table passes (exit 0, every
/// difference within its bar); the same table with the vertex inputs of
/// its law moved by 1 % of `max|gu|` fails (exit 1) on the law and on the
/// steps.
#[test]
fn verify_passes_the_table_and_catches_a_wrong_law() {
    use ibt::explicit::{table, Explicit};
    let (dir, good) = double_integrator_table("verify");
    let system = data("systems/double_integrator.toml");
    let verify = |t: &PathBuf| {
        ibt()
            .current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."))
            .arg("verify")
            .arg(&system)
            .arg(t)
            .args(["--points", "300", "--json"])
            .output()
            .unwrap()
    };
    let out = verify(&good);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    assert_eq!(v["ok"], true);
    assert_eq!(v["scenarios"].as_array().unwrap().len(), 4);
    assert_eq!(v["governors"].as_array().unwrap().len(), 3);
    assert!(v["steps"].as_u64().unwrap() > 1000);
    // A wrong law for the same system.
    let sys = ibt::system::System::from_file(&system).unwrap();
    let d = ibt::sets::design::Design::compute(&sys).unwrap();
    let e = Explicit::build(&sys, &d).unwrap();
    let mut body = table::body(&sys, &d, &e);
    for r in &mut body.regions {
        r.w_offset[0] += 0.05; // max|gu| = 5
    }
    let bad = dir.join("bad.ibt");
    table::write(&bad, &body).unwrap();
    let out = verify(&bad);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    assert_eq!(v["ok"], false);
    assert!(v["law_kappa"].as_f64().unwrap() > 1e-3);
}

/// `ibt verify` of a system file with no scenario beside it: the step is
/// still checked — along its built-in regulation to the origin, named in
/// the output — not reported "ok" over no steps at all.
#[test]
fn verify_checks_the_step_without_a_scenario() {
    let (dir, table) = double_integrator_table("verify-alone");
    let system = dir.join("double_integrator.toml");
    std::fs::copy(data("systems/double_integrator.toml"), &system).unwrap();
    let v = succeeded_json(
        ibt()
            .current_dir(&dir)
            .arg("verify")
            .arg(&system)
            .arg(&table)
            .args(["--points", "100", "--json"]),
    );
    assert_eq!(v["ok"], true);
    let scenarios = v["scenarios"].as_array().unwrap();
    assert_eq!(scenarios.len(), 1);
    assert!(scenarios[0].as_str().unwrap().contains("regulation"));
    // Three governors, each as written and from near a vertex of Ωv.
    assert_eq!(v["steps"].as_u64().unwrap(), 3 * 2 * 100);
}

/// Output into a pipe that is closed early (`ibt sets … | head`): the
/// process ends without a panic (killed by SIGPIPE, as Unix filters are,
/// or done before the pipe closed).
#[test]
fn a_closed_pipe_is_not_a_panic() {
    // `sets` prints with println! once the sets are computed, long after
    // the reader below has gone.
    let mut child = ibt()
        .arg("sets")
        .arg(data("systems/double_integrator.toml"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        assert!(
            out.status.success() || out.status.signal() == Some(13),
            "{:?}",
            out.status
        );
    }
}

/// `ibt export`: the header and the source, nothing else; a file that is
/// not a table is bad input (exit 2) and writes nothing.
#[test]
fn export_writes_c_or_refuses() {
    let (dir, table) = double_integrator_table("export");
    let out_dir = dir.join("c");
    let out = ibt()
        .arg("export")
        .arg(&table)
        .args(["--format", "c", "-o"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut files: Vec<String> = std::fs::read_dir(&out_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files, ["ibt_table.c", "ibt_table.h"]);
    let header = std::fs::read_to_string(out_dir.join("ibt_table.h")).unwrap();
    assert!(header.contains("#define IBT_N 2") && header.contains("int ibt_locate"));
    let junk = dir.join("junk.ibt");
    std::fs::write(&junk, b"not a table").unwrap();
    let other = dir.join("c2");
    let out = ibt()
        .arg("export")
        .arg(&junk)
        .arg("-o")
        .arg(&other)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(!other.exists());
}

/// `ibt bench --json`: the documented keys, explicit and online timed on
/// the same points, agreeing on `u` and `κ`, and along every step of the
/// system's shipped scenarios (or the one given); a table of another
/// system, a missing scenario and `--points 0` are bad input.
#[test]
fn bench_times_both_side_by_side() {
    let (dir, table) = double_integrator_table("bench");
    let system = data("systems/double_integrator.toml");
    let b = succeeded_json(
        ibt()
            .arg("bench")
            .arg(&system)
            .arg(&table)
            .args(["--points", "20", "--json"]),
    );
    for key in [
        "explicit_step_ns",
        "online_step_ns",
        "explicit_law_ns",
        "online_law_ns",
    ] {
        let (median, p99) = (b[key]["median"].as_f64(), b[key]["p99"].as_f64());
        assert!(
            matches!((median, p99), (Some(m), Some(p)) if m > 0.0 && p >= m),
            "{key}: {}",
            b[key]
        );
    }
    assert!(b["ratio_median"].as_f64().is_some_and(|r| r > 0.0));
    assert_eq!(b["points"], 20);
    // Each governor timed, the runtime's step agreeing with the online one.
    let governors = b["governors"].as_array().expect("governors");
    let names: Vec<&str> = governors
        .iter()
        .map(|g| g["governor"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["standard", "extended", "smoothed"]);
    for g in governors {
        for key in ["explicit_step_ns", "explicit_qp_ns", "online_qp_ns"] {
            assert!(
                g[key]["median"].as_f64().is_some_and(|m| m > 0.0),
                "{key}: {g}"
            );
        }
        assert!(
            g["qp_ratio_median"].as_f64().is_some_and(|r| r > 0.0),
            "{g}"
        );
        assert!(
            g["max_u_difference"].as_f64().is_some_and(|d| d <= 1e-6),
            "{g}"
        );
    }
    assert!(b["max_u_difference"].as_f64().unwrap() <= 1e-6);
    assert!(b["max_kappa_difference"].as_f64().unwrap() <= 1e-6);
    // Along the shipped scenarios beside the system file (the paper's
    // four), every step of each timed, by both.
    let shipped = ["paper", "model_inside", "steps", "sinusoid"];
    let plant = ibt::system::System::from_file(&system).expect("shipped system");
    let steps_of = |name: &str| {
        let path = data(&format!("scenarios/{name}.toml"));
        ibt::sim::scenario::Scenario::from_file(&path, &plant.a, &plant.b)
            .expect("shipped scenario")
            .steps
    };
    let listed: Vec<String> = b["scenarios"]
        .as_array()
        .expect("scenarios")
        .iter()
        .map(|p| p.as_str().unwrap().to_string())
        .collect();
    assert_eq!(listed.len(), shipped.len(), "{listed:?}");
    for (path, name) in listed.iter().zip(shipped) {
        assert!(path.ends_with(&format!("{name}.toml")), "{path}");
    }
    let total: usize = shipped.iter().map(|n| steps_of(n)).sum();
    assert_eq!(b["scenario_steps"].as_u64(), Some(total as u64));
    let along = b["along_scenarios"].as_array().expect("along_scenarios");
    assert_eq!(along.len(), 3);
    for g in along {
        for key in ["explicit_step_ns", "online_step_ns"] {
            let (median, p99) = (g[key]["median"].as_f64(), g[key]["p99"].as_f64());
            assert!(
                matches!((median, p99), (Some(m), Some(p)) if m > 0.0 && p >= m),
                "{key}: {g}"
            );
        }
        // The extended governors take their free optimum at some steps of
        // the paper's scenarios (where the prediction may be kept) and not
        // at all (a reference far outside X); standard IBT has none.
        let free = g["free_optimum_steps"].as_u64();
        match g["governor"].as_str() {
            Some("standard") => assert!(g["free_optimum_steps"].is_null(), "{g}"),
            _ => assert!(free.is_some_and(|f| f > 0 && f < total as u64), "{g}"),
        }
    }
    // One scenario given: that one alone; a missing one is bad input.
    let one = data("scenarios/steps.toml");
    let out = ibt()
        .arg("bench")
        .arg(&system)
        .arg(&table)
        .args(["--points", "5", "--json", "--scenario"])
        .arg(&one)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let b: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    assert_eq!(b["scenario_steps"].as_u64(), Some(steps_of("steps") as u64));
    let out = ibt()
        .arg("bench")
        .arg(&system)
        .arg(&table)
        .args(["--points", "5", "--scenario", "no/such/scenario.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let other = dir.join("unstable.ibt");
    assert!(generate("systems/unstable.toml", &other, &[])
        .status
        .success());
    let out = ibt()
        .arg("bench")
        .arg(&system)
        .arg(&other)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = ibt()
        .arg("bench")
        .arg(&system)
        .arg(&table)
        .args(["--points", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// A truncated, corrupted or foreign file is refused with exit status 2
/// and a message, by inspect and by eval.
#[test]
fn damaged_tables_are_refused() {
    let dir = temp_dir("damaged");
    let table = dir.join("good.ibt");
    let out = generate("systems/unstable.toml", &table, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&table).unwrap();
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x10;
    let mut version = bytes.clone();
    version[8] = 99;
    let cases: [(&str, Vec<u8>, &str); 5] = [
        ("truncated", bytes[..bytes.len() - 7].to_vec(), "truncated"),
        ("header only", bytes[..20].to_vec(), "truncated"),
        ("flipped", flipped, "corrupted"),
        ("version", version, "version"),
        ("foreign", b"a = 1\nb = 2\n".repeat(10), "not an ibt table"),
    ];
    let points = dir.join("one.csv");
    std::fs::write(&points, "0,0\n").unwrap();
    for (name, content, message) in cases {
        let path = dir.join(format!("{}.ibt", name.replace(' ', "_")));
        std::fs::write(&path, content).unwrap();
        for args in [vec!["inspect"], vec!["eval"]] {
            let mut cmd = ibt();
            cmd.args(&args).arg(&path);
            if args[0] == "eval" {
                cmd.arg("--points").arg(&points);
            }
            let out = cmd.output().unwrap();
            assert_eq!(out.status.code(), Some(2), "{name} {args:?}");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(err.contains(message), "{name} {args:?}: {err}");
        }
    }
}

/// `simulate --solver explicit --table`: the runtime's step in closed loop
/// (the summary says so, and the tracking cost is the online one to the
/// drift the README explains); a table built for another system, or no
/// table, is refused with exit 2.
#[test]
fn simulate_with_the_table() {
    let dir = temp_dir("simulate-table");
    let (di, other) = (dir.join("di.ibt"), dir.join("unstable.ibt"));
    for (sys, out) in [
        ("systems/double_integrator.toml", &di),
        ("systems/unstable.toml", &other),
    ] {
        let run = ibt()
            .arg("generate")
            .arg(data(sys))
            .arg("-o")
            .arg(out)
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let simulate = |extra: &[&std::ffi::OsStr]| {
        ibt()
            .arg("simulate")
            .arg(data("systems/double_integrator.toml"))
            .arg("--scenario")
            .arg(data("scenarios/paper.toml"))
            .arg("--json")
            .args(extra)
            .output()
            .unwrap()
    };
    let cost = |out: &std::process::Output| {
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        (
            format!(
                "{} ({})",
                v["solver"].as_str().unwrap(),
                v["step"].as_str().unwrap()
            ),
            v["tracking_cost"].as_f64().unwrap(),
        )
    };
    let (s_on, c_on) = cost(&simulate(&[]));
    let (s_ex, c_ex) = cost(&simulate(&[
        "--solver".as_ref(),
        "explicit".as_ref(),
        "--table".as_ref(),
        di.as_os_str(),
    ]));
    // With a table it is the runtime's whole step, in either mode, and the
    // same trajectory (README: within 1e-7 on this scenario).
    assert_eq!(
        (s_on.as_str(), s_ex.as_str()),
        ("online (online)", "explicit (runtime)")
    );
    assert!((c_on - c_ex).abs() <= 1e-6 * c_on, "{c_on} vs {c_ex}");
    let extended = ["--mode".as_ref(), "extended".as_ref()];
    let (_, e_on) = cost(&simulate(&extended));
    let (s_ex, e_ex) = cost(&simulate(&[
        extended[0],
        extended[1],
        "--solver".as_ref(),
        "explicit".as_ref(),
        "--table".as_ref(),
        di.as_os_str(),
    ]));
    assert_eq!(s_ex, "explicit (runtime)");
    assert!((e_on - e_ex).abs() <= 1e-6 * e_on, "{e_on} vs {e_ex}");
    for extra in [
        vec![
            "--solver".as_ref(),
            "explicit".as_ref(),
            "--table".as_ref(),
            other.as_os_str(),
        ],
        vec!["--solver".as_ref(), "explicit".as_ref()],
        vec!["--table".as_ref(), di.as_os_str()],
    ] {
        let out = simulate(&extra);
        assert_eq!(out.status.code(), Some(2), "{extra:?}");
    }
}

/// Bad points for `eval` and an unwritable output for `generate` are bad
/// input (exit 2), each with its reason.
#[test]
fn eval_and_generate_refuse_bad_input() {
    let (dir, table) = double_integrator_table("eval-bad");
    for (content, message) in [
        ("1,2,3\n", "expected 2 numbers, found 3"),
        ("0,0\nfoo,1\n", "not a list of numbers"),
        ("nan,0\n", "not finite"),
    ] {
        let points = dir.join("points.csv");
        std::fs::write(&points, content).unwrap();
        let out = ibt()
            .arg("eval")
            .arg(&table)
            .arg("--points")
            .arg(&points)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{content:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(message),
            "{content:?}"
        );
    }
    let out = generate(
        "systems/double_integrator.toml",
        &dir.join("no-such-folder").join("t.ibt"),
        &[],
    );
    assert_eq!(out.status.code(), Some(2));
}

/// A governor weight that weighs the states 1e10 apart relative to `X`
/// (`diag(1, 1e-10)` on the double integrator): the command still runs
/// (exit 0) and says so on stderr, naming the key and the unit-free
/// alternative; the shipped file, spread 4, gets no warning.
#[test]
fn a_governor_weight_far_apart_is_warned_about() {
    let dir = std::env::temp_dir().join(format!("ibt-qg-spread-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let sys = dir.join("di.toml");
    std::fs::write(
        &sys,
        with_governor("[governor]\nq = [[1.0, 0.0], [0.0, 1e-10]]"),
    )
    .unwrap();
    let far = ibt().arg("sets").arg(&sys).output().unwrap();
    std::fs::remove_dir_all(&dir).ok();
    let err = String::from_utf8_lossy(&far.stderr);
    assert!(far.status.success(), "{err}");
    assert!(
        err.contains("warning:") && err.contains("governor.q") && err.contains("7.5e9"),
        "{err}"
    );
    let shipped = ibt()
        .arg("sets")
        .arg(data("systems/double_integrator.toml"))
        .output()
        .unwrap();
    assert!(shipped.status.success());
    assert!(
        !String::from_utf8_lossy(&shipped.stderr).contains("warning"),
        "{}",
        String::from_utf8_lossy(&shipped.stderr)
    );
}

/// A table one of whose generator checks failed (`ibt generate` writes it,
/// for inspection, and exits 1) is not certified: every command that runs,
/// verifies, times, evaluates or exports its law refuses it (exit 1, the
/// check named) — the law of the same body with its checks passing is
/// accepted by each — and `ibt inspect` still reads it and shows the
/// failed check.
#[test]
fn a_table_whose_check_failed_is_refused() {
    use ibt::explicit::{table, Explicit};
    let dir = temp_dir("uncertified");
    let system = data("systems/double_integrator.toml");
    let sys = ibt::system::System::from_file(&system).unwrap();
    let d = ibt::sets::design::Design::compute(&sys).unwrap();
    let e = Explicit::build(&sys, &d).unwrap();
    let mut body = table::body(&sys, &d, &e);
    let good = dir.join("good.ibt");
    table::write(&good, &body).unwrap();
    let failed = body.checks[3].name.clone();
    body.checks[3].ok = false;
    let bad = dir.join("bad.ibt");
    table::write(&bad, &body).unwrap();
    let points = dir.join("points.csv");
    std::fs::write(&points, "0,0\n1.0,0.5\n").unwrap();
    let scenario = data("scenarios/steps.toml");
    let runs = |t: &std::path::Path| -> Vec<Vec<std::ffi::OsString>> {
        vec![
            vec![
                "simulate".into(),
                system.clone().into(),
                "--scenario".into(),
                scenario.clone().into(),
                "--solver".into(),
                "explicit".into(),
                "--table".into(),
                t.into(),
            ],
            vec![
                "verify".into(),
                system.clone().into(),
                t.into(),
                "--points".into(),
                "10".into(),
            ],
            vec![
                "bench".into(),
                system.clone().into(),
                t.into(),
                "--points".into(),
                "5".into(),
            ],
            vec![
                "eval".into(),
                t.into(),
                "--points".into(),
                points.clone().into(),
            ],
            vec![
                "export".into(),
                t.into(),
                "--format".into(),
                "c".into(),
                "-o".into(),
                dir.join("c").into(),
            ],
        ]
    };
    for args in runs(&bad) {
        let out = ibt().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("not certified") && err.contains(&failed) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
    for args in runs(&good) {
        let out = ibt().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {err}");
    }
    let out = ibt().arg("inspect").arg(&bad).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    std::fs::remove_dir_all(&dir).ok();
    assert!(out.status.success(), "{text}");
    assert!(text.contains(&failed), "{text}");
}
