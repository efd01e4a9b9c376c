//! Scenario files (TOML, DESIGN.md §4): horizon, initial state, initial
//! virtual state (Lemma III.3: the origin or the state) and the reference
//! `xref_0..xref_steps`.
//!
//! ```toml
//! steps = 400
//! x0 = [2.6, 0.2]
//! virtual0 = "origin"          # or "state"
//! [reference]
//! kind = "model"               # "csv", "sinusoid", "steps", "model"
//! ```
//!
//! - `csv`: `file` (relative to the scenario file), row k holds `xref_k`;
//! - `sinusoid`: `offset`, `amplitude`, `period` (steps), `phase` (rad), each n values;
//! - `steps`: `at` (start steps, ascending, first 0) and `values` (one row each);
//! - `model`: the system itself from `x0` driven by `u_k = amplitude·sin(2πk/period + phase)`.

use nalgebra::{DMatrix, DVector};
use std::path::Path;
use toml::{Table, Value};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Virtual0 {
    Origin,
    State,
}

#[derive(Debug, Clone)]
pub struct Scenario {
    pub steps: usize,
    pub x0: DVector<f64>,
    pub virtual0: Virtual0,
    /// `xref_0..=xref_steps`.
    pub reference: Vec<DVector<f64>>,
}

/// Cap on a scenario's length: the run is held in memory (a few hundred
/// bytes per step), so a typo such as `steps = 1e9` would otherwise end in
/// an out-of-memory abort instead of a message.
pub const MAX_STEPS: usize = 1_000_000;

/// Refuses a key the format does not define, so that a typo does not fall
/// back to a default silently.
fn only_keys(t: &Table, prefix: &str, allowed: &[&str]) -> Result<(), String> {
    match crate::system::unknown_key(t, allowed) {
        Some(k) => Err(err(
            &format!("{prefix}{k}"),
            format!("unknown key (expected one of: {})", allowed.join(", ")),
        )),
        None => Ok(()),
    }
}

fn err(key: &str, msg: impl Into<String>) -> String {
    format!("{key}: {}", msg.into())
}

fn numbers(v: Option<&Value>, key: &str, len: usize) -> Result<Vec<f64>, String> {
    let Some(Value::Array(xs)) = v else {
        return Err(err(key, "missing or not an array of numbers"));
    };
    let xs: Vec<f64> = xs
        .iter()
        .map(|x| match x {
            Value::Float(f) if f.is_finite() => Ok(*f),
            Value::Integer(i) => Ok(*i as f64),
            _ => Err(err(key, "must hold finite numbers")),
        })
        .collect::<Result<_, _>>()?;
    if xs.len() != len {
        return Err(err(
            key,
            format!("must have {len} entries (got {})", xs.len()),
        ));
    }
    Ok(xs)
}

impl Scenario {
    /// Parses a scenario for a system with `a`, `b` (dimensions and, for
    /// `kind = "model"`, the dynamics).
    pub fn from_file(path: &Path, a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<Scenario, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Scenario::from_toml(&text, base, a, b)
    }

    pub fn from_toml(
        text: &str,
        base: &Path,
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
    ) -> Result<Scenario, String> {
        let (n, m) = (a.nrows(), b.ncols());
        let root: Table = text
            .parse()
            .map_err(|e: toml::de::Error| format!("not valid TOML: {e}"))?;
        only_keys(&root, "", &["steps", "x0", "virtual0", "reference"])?;
        let steps = match root.get("steps") {
            Some(Value::Integer(s)) if *s >= 1 && *s as u64 <= MAX_STEPS as u64 => *s as usize,
            Some(Value::Integer(s)) if *s >= 1 => {
                return Err(err(
                    "steps",
                    format!("{s} is over the limit of {MAX_STEPS} steps per run"),
                ))
            }
            _ => return Err(err("steps", "missing or not an integer ≥ 1")),
        };
        let x0 = DVector::from_vec(numbers(root.get("x0"), "x0", n)?);
        let virtual0 = match root.get("virtual0") {
            None => Virtual0::Origin,
            Some(Value::String(s)) if s == "origin" => Virtual0::Origin,
            Some(Value::String(s)) if s == "state" => Virtual0::State,
            _ => return Err(err("virtual0", "must be \"origin\" or \"state\"")),
        };
        let Some(Value::Table(r)) = root.get("reference") else {
            return Err(err("reference", "missing table"));
        };
        let kind = match r.get("kind") {
            Some(Value::String(s)) => {
                let allowed: &[&str] = match s.as_str() {
                    "csv" => &["kind", "file"],
                    "sinusoid" => &["kind", "offset", "amplitude", "period", "phase"],
                    "steps" => &["kind", "at", "values"],
                    _ => &["kind", "x0", "amplitude", "period", "phase"],
                };
                only_keys(r, "reference.", allowed)?;
                s.as_str()
            }
            _ => {
                return Err(err(
                    "reference.kind",
                    "missing (csv, sinusoid, steps or model)",
                ))
            }
        };
        let reference: Vec<DVector<f64>> = match kind {
            "csv" => {
                let Some(Value::String(file)) = r.get("file") else {
                    return Err(err("reference.file", "missing"));
                };
                let p = base.join(file);
                let text = std::fs::read_to_string(&p).map_err(|e| {
                    err(
                        "reference.file",
                        format!("cannot read {}: {e}", p.display()),
                    )
                })?;
                let rows: Vec<DVector<f64>> = text
                    .lines()
                    .filter(|l| !l.trim().is_empty())
                    .enumerate()
                    .map(|(i, l)| {
                        let v: Vec<f64> = l
                            .split(',')
                            .map(|s| {
                                s.trim().parse::<f64>().map_err(|_| {
                                    err(
                                        "reference.file",
                                        format!("row {}: not a number: {s}", i + 1),
                                    )
                                })
                            })
                            .collect::<Result<_, _>>()?;
                        if v.len() != n {
                            return Err(err(
                                "reference.file",
                                format!(
                                    "row {} has {} values, the system has n = {n}",
                                    i + 1,
                                    v.len()
                                ),
                            ));
                        }
                        if !v.iter().all(|x| x.is_finite()) {
                            return Err(err(
                                "reference.file",
                                format!("row {} holds a non-finite sample", i + 1),
                            ));
                        }
                        Ok(DVector::from_vec(v))
                    })
                    .collect::<Result<_, _>>()?;
                if rows.len() < steps + 1 {
                    return Err(err(
                        "reference.file",
                        format!("has {} rows, needs steps + 1 = {}", rows.len(), steps + 1),
                    ));
                }
                rows.into_iter().take(steps + 1).collect()
            }
            "sinusoid" => {
                let off = numbers(r.get("offset"), "reference.offset", n)?;
                let amp = numbers(r.get("amplitude"), "reference.amplitude", n)?;
                let per = numbers(r.get("period"), "reference.period", n)?;
                let ph = numbers(r.get("phase"), "reference.phase", n)?;
                if per.iter().any(|p| *p <= 0.0) {
                    return Err(err("reference.period", "must be positive"));
                }
                (0..=steps)
                    .map(|k| {
                        DVector::from_fn(n, |i, _| {
                            off[i]
                                + amp[i]
                                    * (2.0 * std::f64::consts::PI * k as f64 / per[i] + ph[i]).sin()
                        })
                    })
                    .collect()
            }
            "steps" => {
                let Some(Value::Array(at)) = r.get("at") else {
                    return Err(err("reference.at", "missing"));
                };
                let at: Vec<usize> = at
                    .iter()
                    .map(|v| match v {
                        Value::Integer(i) if *i >= 0 => Ok(*i as usize),
                        _ => Err(err("reference.at", "must hold integers ≥ 0")),
                    })
                    .collect::<Result<_, _>>()?;
                if at.first() != Some(&0) || at.windows(2).any(|w| w[0] >= w[1]) {
                    return Err(err("reference.at", "must start at 0 and increase"));
                }
                let Some(Value::Array(vals)) = r.get("values") else {
                    return Err(err("reference.values", "missing"));
                };
                if vals.len() != at.len() {
                    return Err(err("reference.values", "needs one row per entry of `at`"));
                }
                let vals: Vec<Vec<f64>> = vals
                    .iter()
                    .map(|v| numbers(Some(v), "reference.values", n))
                    .collect::<Result<_, _>>()?;
                (0..=steps)
                    .map(|k| {
                        let j = at.iter().rposition(|&s| s <= k).unwrap_or(0);
                        DVector::from_vec(vals[j].clone())
                    })
                    .collect()
            }
            "model" => {
                let mut x = DVector::from_vec(numbers(r.get("x0"), "reference.x0", n)?);
                let amp = numbers(r.get("amplitude"), "reference.amplitude", m)?;
                let per = numbers(r.get("period"), "reference.period", m)?;
                let ph = numbers(r.get("phase"), "reference.phase", m)?;
                if per.iter().any(|p| *p <= 0.0) {
                    return Err(err("reference.period", "must be positive"));
                }
                let mut out = Vec::with_capacity(steps + 1);
                for k in 0..=steps {
                    out.push(x.clone());
                    let u = DVector::from_fn(m, |i, _| {
                        amp[i] * (2.0 * std::f64::consts::PI * k as f64 / per[i] + ph[i]).sin()
                    });
                    x = a * x + b * u;
                }
                out
            }
            other => {
                return Err(err(
                    "reference.kind",
                    format!("unknown kind `{other}` (csv, sinusoid, steps or model)"),
                ))
            }
        };
        if let Some(k) = reference
            .iter()
            .position(|v| !v.iter().all(|x| x.is_finite()))
        {
            return Err(err("reference", format!("sample {k} is not finite")));
        }
        Ok(Scenario {
            steps,
            x0,
            virtual0,
            reference,
        })
    }
}
