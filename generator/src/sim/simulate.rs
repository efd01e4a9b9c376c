//! Closed-loop simulation of IBT with the online controller, and the
//! checks of Propositions III.1–III.4 at every step: `u ∈ U`, `x ∈ X`,
//! `x − x̃ ∈ αΩv`, every problem feasible.

use crate::geometry::polytope::Polytope;
use crate::online::{OnlineController, StepError};
use crate::sim::scenario::{Scenario, Virtual0};
use nalgebra::DVector;
use std::time::{Duration, Instant};

/// One row of the trajectory (the CSV of `ibt simulate -o`).
#[derive(Debug, Clone)]
pub struct Row {
    pub k: usize,
    pub x: DVector<f64>,
    pub xt: DVector<f64>,
    pub xref: DVector<f64>,
    pub u: DVector<f64>,
    pub ut: DVector<f64>,
    pub alpha: f64,
    pub c: f64,
}

#[derive(Debug, Clone)]
pub struct Summary {
    /// `Σ_{k=1..steps} ‖x_k − xref_k‖²`.
    pub cost: f64,
    /// `Σ_{k=1..steps} ‖x̃_(k|k−1) − xref_k‖²`, the virtual state each
    /// governor predicted against the reference it aimed at: the sum of the
    /// governor objectives (7a)/(11a) with `Qg = I`. The paper's claim for
    /// extended IBT (section V-B) is about this one.
    pub virtual_cost: f64,
    /// Largest violation of `x ∈ X`, `u ∈ U` relative to each row's scale
    /// (≤ 0 when none).
    pub max_violation: f64,
    /// Largest `γ_Ωv(x − x̃) − α` (≤ 0 when (7c) holds).
    pub max_error_excess: f64,
    pub mean_alpha: f64,
    pub steps: usize,
    pub time_per_step: Duration,
    /// Steps in which a selection fell back to a non-exact path (only with
    /// `allow_fallback`; otherwise such a step is an error).
    pub fallback_steps: usize,
    pub chatter: Chatter,
    /// `x_steps` and `xref_steps`: the CSV's terminal row.
    pub terminal_x: DVector<f64>,
    pub terminal_xref: DVector<f64>,
}

/// A change of the input smaller than this fraction of `U`'s half extent
/// has no sign (round-off, or a saturated input at rest).
pub const CHATTER_TOL: f64 = 1e-3;

/// How much the input chatters, in units of `U`'s half extent per
/// component (so without units).
#[derive(Debug, Clone, Default)]
pub struct Chatter {
    /// Mean of `max_j |u_k,j − u_k−1,j| / du_j` over the steps `k ≥ 1`
    /// whose reference `xref_k` lies outside `X` (0 when there are none).
    pub mean_du_outside: f64,
    /// Steps at which the reference lies outside `X`.
    pub steps_outside: usize,
    /// The longest run of consecutive sign alternations of `Δu_j` (any
    /// component, changes below `CHATTER_TOL` ignored): a period-2
    /// oscillation over `2p` steps gives about `2p`.
    pub longest_alternation: usize,
}

impl Chatter {
    /// The figures of a trajectory; `du` the half extents of `U`.
    pub fn of(rows: &[Row], state: &Polytope, du: &DVector<f64>) -> Chatter {
        let mut sum = 0.0;
        let mut outside = 0;
        let m = du.len();
        let mut run = vec![0usize; m];
        let mut last_sign = vec![0.0f64; m];
        let mut longest = 0;
        for w in rows.windows(2) {
            let delta = (&w[1].u - &w[0].u).component_div(du);
            if !state.contains_point(&w[1].xref) {
                sum += delta.amax();
                outside += 1;
            }
            for j in 0..m {
                if delta[j].abs() <= CHATTER_TOL {
                    continue;
                }
                let sign = delta[j].signum();
                run[j] = if sign == -last_sign[j] { run[j] + 1 } else { 0 };
                last_sign[j] = sign;
                longest = longest.max(run[j]);
            }
        }
        Chatter {
            mean_du_outside: if outside > 0 {
                sum / outside as f64
            } else {
                0.0
            },
            steps_outside: outside,
            longest_alternation: longest,
        }
    }
}

#[derive(Debug)]
pub enum SimError {
    /// Bad start (state outside Ωv, governor infeasible at step 0).
    Start(StepError),
    /// A failure after the start: a violation of recursive feasibility.
    Step(usize, StepError),
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SimError::Start(e) => write!(f, "at the initial state: {e}"),
            SimError::Step(k, e) => write!(f, "at step {k}: {e}"),
        }
    }
}

pub fn simulate(
    ctl: &OnlineController,
    state: &Polytope,
    input: &Polytope,
    sc: &Scenario,
) -> Result<(Vec<Row>, Summary), SimError> {
    run(&ctl.data, state, input, sc, |x, xt, r, prev| {
        let s = ctl.step_after(x, xt, r, prev)?;
        Ok(Decision {
            fallback: !s.fallbacks.is_empty(),
            xt: s.xt,
            ut: s.ut,
            u: s.u,
            alpha: s.alpha,
            c: s.c,
            xt_next: s.xt_next,
        })
    })
}

/// [`simulate`] with the runtime's control step (standard IBT: its own
/// governor QP, the table's point location and law), the deployed
/// controller. The loop hands the runtime the virtual state it keeps (the
/// same numbers the runtime computed the step before).
pub fn simulate_runtime(
    table: &ibt_runtime::Table,
    settings: ibt_runtime::control::Settings,
    state: &Polytope,
    input: &Polytope,
    sc: &Scenario,
) -> Result<(Vec<Row>, Summary), SimError> {
    let n = table.n();
    let mut ctl = ibt_runtime::control::Controller::new(table, settings, &vec![0.0; n])
        .map_err(|e| SimError::Start(StepError::Runtime(e)))?;
    run(&table.data, state, input, sc, |x, xt, r, prev| {
        ctl.set_virtual_state(xt.as_slice(), prev.map(|p| p.as_slice()))
            .map_err(StepError::Runtime)?;
        let s = ctl
            .step(x.as_slice(), r.as_slice())
            .map_err(StepError::Runtime)?;
        Ok(Decision {
            fallback: false,
            xt: DVector::from_column_slice(s.xt),
            ut: DVector::from_column_slice(s.ut),
            u: DVector::from_column_slice(s.u),
            alpha: s.alpha,
            c: s.c,
            xt_next: DVector::from_column_slice(s.xt_next),
        })
    })
}

/// What the closed loop needs from one step.
struct Decision {
    xt: DVector<f64>,
    ut: DVector<f64>,
    u: DVector<f64>,
    alpha: f64,
    c: f64,
    xt_next: DVector<f64>,
    /// A selection was not made exactly (online, with fallbacks allowed).
    fallback: bool,
}

/// The closed loop of scenario `sc` with `step` deciding at each step.
fn run(
    d: &ibt_runtime::ControllerData,
    state: &Polytope,
    input: &Polytope,
    sc: &Scenario,
    mut step: impl FnMut(
        &DVector<f64>,
        &DVector<f64>,
        &DVector<f64>,
        Option<&DVector<f64>>,
    ) -> Result<Decision, StepError>,
) -> Result<(Vec<Row>, Summary), SimError> {
    let (n, m) = (d.n(), d.m());
    let a = nalgebra::DMatrix::from_row_slice(n, n, d.a.data());
    let b = nalgebra::DMatrix::from_row_slice(n, m, d.b.data());
    let mut x = sc.x0.clone();
    let mut xt = match sc.virtual0 {
        Virtual0::Origin => DVector::zeros(n),
        Virtual0::State => sc.x0.clone(),
    };
    let mut rows = Vec::with_capacity(sc.steps + 1);
    let mut fallback_steps = 0;
    let mut prev_ut: Option<DVector<f64>> = None;
    let (mut cost, mut virtual_cost, mut viol, mut err_excess, mut alpha_sum) =
        (0.0, 0.0, f64::NEG_INFINITY, f64::NEG_INFINITY, 0.0);
    // The controller's time alone, not the loop's bookkeeping.
    let mut elapsed = Duration::ZERO;
    for k in 0..sc.steps {
        let start = Instant::now();
        let s = step(&x, &xt, &sc.reference[k + 1], prev_ut.as_ref());
        elapsed += start.elapsed();
        let s = s.map_err(|e| {
            if k == 0 {
                SimError::Start(e)
            } else {
                SimError::Step(k, e)
            }
        })?;
        viol = viol
            .max(state.relative_violation(&x))
            .max(input.relative_violation(&s.u));
        err_excess = err_excess.max(d.outer.gauge((&x - &s.xt).as_slice()) - s.alpha);
        fallback_steps += usize::from(s.fallback);
        alpha_sum += s.alpha;
        rows.push(Row {
            k,
            x: x.clone(),
            xt: s.xt.clone(),
            xref: sc.reference[k].clone(),
            u: s.u.clone(),
            ut: s.ut.clone(),
            alpha: s.alpha,
            c: s.c,
        });
        x = &a * &x + &b * &s.u;
        virtual_cost += (&s.xt_next - &sc.reference[k + 1]).norm_squared();
        xt = s.xt_next;
        prev_ut = Some(s.ut);
        cost += (&x - &sc.reference[k + 1]).norm_squared();
    }
    viol = viol.max(state.relative_violation(&x));
    let chatter = Chatter::of(&rows, state, &half_extents(input));
    Ok((
        rows,
        Summary {
            cost,
            virtual_cost,
            max_violation: viol,
            max_error_excess: err_excess,
            mean_alpha: alpha_sum / sc.steps as f64,
            steps: sc.steps,
            time_per_step: elapsed / sc.steps as u32,
            fallback_steps,
            chatter,
            terminal_x: x,
            terminal_xref: sc.reference[sc.steps].clone(),
        },
    ))
}

/// Half the extent of `U` along each input axis (from its bounding box).
pub fn half_extents(input: &Polytope) -> DVector<f64> {
    let m = input.dim();
    DVector::from_fn(m, |j, _| {
        let e = DVector::from_fn(m, |i, _| if i == j { 1.0 } else { 0.0 });
        // U is validated bounded with the origin inside: both supports are
        // finite and positive.
        let side = |d: &DVector<f64>| match input.support(d) {
            Ok(crate::geometry::polytope::Support::Finite(v)) => v,
            _ => 1.0,
        };
        (0.5 * (side(&e) + side(&-e))).max(f64::MIN_POSITIVE)
    })
}

/// The CSV header of DESIGN.md §4 for dimensions `n`, `m`.
pub fn csv_header(n: usize, m: usize) -> String {
    let mut head = vec!["k".to_string()];
    for p in ["x", "xt", "xref"] {
        head.extend((1..=n).map(|i| format!("{p}{i}")));
    }
    for p in ["u", "ut"] {
        head.extend((1..=m).map(|i| format!("{p}{i}")));
    }
    head.extend(["alpha".into(), "c".into()]);
    head.join(",")
}

/// Writes the trajectory as CSV (to a temporary name, then renamed): one
/// row per step and the terminal row `k = steps` with `x` and `xref` only
/// (the other cells empty), so that every cost in the summary can be
/// recomputed from the file.
pub fn write_csv(
    path: &std::path::Path,
    rows: &[Row],
    terminal: (&DVector<f64>, &DVector<f64>),
    n: usize,
    m: usize,
) -> std::io::Result<()> {
    use std::io::Write;
    let tmp = path.with_extension("csv.tmp");
    {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        writeln!(f, "{}", csv_header(n, m))?;
        for r in rows {
            let mut line = vec![r.k.to_string()];
            for v in [&r.x, &r.xt, &r.xref, &r.u, &r.ut] {
                line.extend(v.iter().map(|x| format!("{x:.12e}")));
            }
            line.push(format!("{:.12e}", r.alpha));
            line.push(format!("{:.12e}", r.c));
            writeln!(f, "{}", line.join(","))?;
        }
        let (x, xref) = terminal;
        let mut line = vec![rows.len().to_string()];
        line.extend(x.iter().map(|v| format!("{v:.12e}")));
        line.extend(std::iter::repeat_n(String::new(), n));
        line.extend(xref.iter().map(|v| format!("{v:.12e}")));
        line.extend(std::iter::repeat_n(String::new(), 2 * m + 2));
        writeln!(f, "{}", line.join(","))?;
        f.flush()?;
    }
    std::fs::rename(&tmp, path)
}

/// Reads a trajectory written by [`write_csv`] for a system with `n`, `m`:
/// the step rows (the terminal row, with its empty cells, is skipped).
pub fn read_csv(path: &std::path::Path, n: usize, m: usize) -> Result<Vec<Row>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let mut lines = text.lines();
    let head = lines
        .next()
        .ok_or_else(|| format!("{}: empty file", path.display()))?;
    if head.trim() != csv_header(n, m) {
        return Err(format!(
            "{}: header does not match a system with n = {n}, m = {m}",
            path.display()
        ));
    }
    let width = 1 + 3 * n + 2 * m + 2;
    lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !is_terminal(l, n))
        .map(|(i, l)| {
            let v: Vec<f64> = l
                .split(',')
                .map(|s| s.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| format!("{}: line {}: not a number", path.display(), i + 2))?;
            if v.len() != width || !v.iter().all(|x| x.is_finite()) {
                return Err(format!(
                    "{}: line {}: expected {width} finite values",
                    path.display(),
                    i + 2
                ));
            }
            let seg = |a: usize, len: usize| DVector::from_column_slice(&v[a..a + len]);
            Ok(Row {
                k: v[0] as usize,
                x: seg(1, n),
                xt: seg(1 + n, n),
                xref: seg(1 + 2 * n, n),
                u: seg(1 + 3 * n, m),
                ut: seg(1 + 3 * n + m, m),
                alpha: v[width - 2],
                c: v[width - 1],
            })
        })
        .collect()
}

/// The terminal row: its virtual-state cells are empty.
fn is_terminal(line: &str, n: usize) -> bool {
    line.split(',')
        .nth(1 + n)
        .is_some_and(|c| c.trim().is_empty())
}
