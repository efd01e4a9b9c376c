//! SVG pictures of IBT runs, after the paper's figures 5–7:
//! - `sets.svg`: the state set, the outer and inner sets (projected on
//!   `x1, x2`) with the reference, the virtual reference and the state
//!   trajectory (fig. 6);
//! - `alpha_c.svg`: the scaling factor `α` and the interpolation factor `c`
//!   over time (fig. 5);
//! - `states_input.svg`: each state and input over time with its bounds
//!   (fig. 7).
//!
//! Every file is written to a temporary name and renamed. Legends sit in
//! their own column, right of the data; tick labels have no "-0" and the
//! step axis has integers.

use crate::geometry::polytope::Polytope;
use crate::sim::simulate::Row;
use nalgebra::DVector;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// One labelled run to draw.
pub struct Run<'a> {
    pub label: &'a str,
    pub rows: &'a [Row],
}

const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

type PlotResult = Result<(), String>;

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// How a line looks, in the plot and in its legend entry.
#[derive(Clone, Copy)]
enum Stroke {
    Solid(RGBColor, u32),
    /// Colour, dash and gap lengths in pixels.
    Dashed(RGBColor, u32, u32),
    /// A filled area.
    Fill(RGBAColor),
}

/// Width of the legend column, right of the data (never on top of it).
const LEGEND_WIDTH: u32 = 200;

/// The legend in its own column: each entry drawn with its line's own
/// stroke (dash pattern, width, fill).
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(String, Stroke)],
) -> PlotResult {
    for (i, (label, stroke)) in entries.iter().enumerate() {
        let y = 40 + 24 * i as i32;
        let (x0, x1) = (8, 44);
        match *stroke {
            Stroke::Solid(c, w) => {
                area.draw(&PathElement::new(vec![(x0, y), (x1, y)], c.stroke_width(w)))
                    .map_err(err)?;
            }
            Stroke::Dashed(c, dash, gap) => {
                let mut x = x0;
                while x < x1 {
                    let end = (x + dash as i32).min(x1);
                    area.draw(&PathElement::new(vec![(x, y), (end, y)], c.stroke_width(1)))
                        .map_err(err)?;
                    x = end + gap as i32;
                }
            }
            Stroke::Fill(c) => {
                area.draw(&Rectangle::new([(x0, y - 6), (x1, y + 6)], c.filled()))
                    .map_err(err)?;
            }
        }
        area.draw(&Text::new(
            label.clone(),
            (x1 + 8, y - 7),
            ("sans-serif", 14),
        ))
        .map_err(err)?;
    }
    Ok(())
}

/// A tick label: at most four decimals, no trailing zeros, and never
/// "-0".
fn tick(v: &f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    match s {
        "-0" | "" => "0".to_string(),
        s => s.to_string(),
    }
}

/// A tick label on the step axis: an integer.
fn step_tick(v: &f64) -> String {
    tick(&v.round())
}

/// The axes of a chart over the steps `k`: integer ticks on `k`.
fn step_axes<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
) -> PlotResult {
    chart
        .configure_mesh()
        .x_desc("k")
        .x_label_formatter(&step_tick)
        .y_label_formatter(&tick)
        .draw()
        .map_err(err)
}

/// The legend entries of the runs' lines.
fn run_entries(runs: &[Run]) -> Vec<(String, Stroke)> {
    runs.iter()
        .enumerate()
        .map(|(k, r)| {
            (
                r.label.to_string(),
                Stroke::Solid(COLOURS[k % COLOURS.len()], 2),
            )
        })
        .collect()
}

/// One line per run, `value` of each row against the step `k`, labelled
/// with the run's name, in the run's colour.
fn time_series<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    runs: &[Run],
    value: impl Fn(&Row) -> f64,
) -> PlotResult {
    for (k, r) in runs.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(
                r.rows.iter().map(|w| (w.k as f64, value(w))),
                c.stroke_width(2),
            ))
            .map_err(err)?;
    }
    Ok(())
}

/// Convex hull of points in the plane (monotone chain), counter-clockwise.
fn hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut lower: Vec<(f64, f64)> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<(f64, f64)> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// A polygon's vertices with the first repeated at the end.
fn closed(p: &[(f64, f64)]) -> Vec<(f64, f64)> {
    p.iter().copied().chain(p.first().copied()).collect()
}

/// The mesh of a chart in a plane, labelled `x` and `y`.
fn plane_axes<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    x: String,
    y: String,
) -> PlotResult {
    chart
        .configure_mesh()
        .x_desc(x)
        .y_desc(y)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()
        .map_err(err)
}

/// The set's shadow on the first two coordinates.
fn shadow(p: &Polytope) -> Result<Vec<(f64, f64)>, String> {
    let v = p.vertices().map_err(err)?;
    Ok(hull(v.iter().map(|x| (x[0], x[1])).collect()))
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad, hi + pad)
}

fn write_atomically(path: &Path, draw: impl FnOnce(&Path) -> PlotResult) -> PlotResult {
    let tmp = path.with_extension("svg.tmp");
    if let Err(e) = draw(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(err)
}

/// Figure 6: the state constraint set, the sets, reference, virtual
/// reference and state in the plane of `x1, x2` (a projection when
/// `n > 2`, and the axes say so).
pub fn sets(
    path: &Path,
    outer: &Polytope,
    inner: &Polytope,
    state: &Polytope,
    runs: &[Run],
) -> PlotResult {
    let (o, i, x) = (shadow(outer)?, shadow(inner)?, shadow(state)?);
    let pts = x.iter().copied().chain(runs.iter().flat_map(|r| {
        r.rows
            .iter()
            .flat_map(|w| [(w.x[0], w.x[1]), (w.xref[0], w.xref[1]), (w.xt[0], w.xt[1])])
    }));
    let pts: Vec<(f64, f64)> = pts.collect();
    let (x0, x1) = range(pts.iter().map(|p| p.0));
    let (y0, y1) = range(pts.iter().map(|p| p.1));
    let projected = outer.dim() > 2;
    let axis = |i: usize| {
        if projected {
            format!("x{i} (projection onto x1, x2)")
        } else {
            format!("x{i}")
        }
    };
    let grey = RGBColor(120, 120, 120);
    let outer_fill = RGBColor(200, 200, 200).mix(0.35);
    let inner_fill = RGBColor(120, 170, 220).mix(0.35);
    write_atomically(path, |tmp| {
        let root = SVGBackend::new(tmp, (1000, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (plot, side) = root.split_horizontally(1000 - LEGEND_WIDTH);
        let mut chart = ChartBuilder::on(&plot)
            .caption(
                "state set X, outer set Ωv, inner set Ωo, reference, virtual reference, state",
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        plane_axes(&mut chart, axis(1), axis(2))?;
        chart
            .draw_series(DashedLineSeries::new(
                closed(&x),
                8,
                4,
                grey.stroke_width(1),
            ))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Polygon::new(o.clone(), outer_fill)))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(closed(&o), BLACK.stroke_width(2)))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Polygon::new(i.clone(), inner_fill)))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(closed(&i), grey.stroke_width(1)))
            .map_err(err)?;
        let mut entries = vec![
            ("X".to_string(), Stroke::Dashed(grey, 8, 4)),
            ("Ωv".to_string(), Stroke::Fill(outer_fill)),
            ("Ωo".to_string(), Stroke::Fill(inner_fill)),
        ];
        if let Some(r) = runs.first() {
            chart
                .draw_series(DashedLineSeries::new(
                    r.rows.iter().map(|w| (w.xref[0], w.xref[1])),
                    6,
                    4,
                    BLACK.into(),
                ))
                .map_err(err)?;
            entries.push(("xref".to_string(), Stroke::Dashed(BLACK, 6, 4)));
        }
        for (k, r) in runs.iter().enumerate() {
            let c = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(DashedLineSeries::new(
                    r.rows.iter().map(|w| (w.xt[0], w.xt[1])),
                    3,
                    3,
                    c.into(),
                ))
                .map_err(err)?;
            chart
                .draw_series(LineSeries::new(
                    r.rows.iter().map(|w| (w.x[0], w.x[1])),
                    c.stroke_width(2),
                ))
                .map_err(err)?;
            entries.push((format!("x̃ ({})", r.label), Stroke::Dashed(c, 3, 3)));
            entries.push((format!("x ({})", r.label), Stroke::Solid(c, 2)));
        }
        legend(&side, &entries)?;
        root.present().map_err(err)
    })
}

/// The explicit partition in the plane of `θ1, θ2` (the slice
/// `θ3 = … = θn = 0` when `n > 2`, and the title says so): every region
/// filled by its `c` (0 in Ωo, 1 on ∂Ωv), edges drawn, `Ωo` and `Ωv` (the
/// same slice) outlined.
pub fn partition(
    path: &Path,
    cells: &[crate::explicit::SliceCell],
    outer: &Polytope,
    inner: &Polytope,
    n: usize,
) -> PlotResult {
    let cut = |p: &Polytope| -> Result<Vec<(f64, f64)>, String> {
        let f = p.f().columns(0, 2).into_owned();
        let v = Polytope::new(f, p.g().clone())
            .map_err(err)?
            .vertices()
            .map_err(err)?;
        Ok(hull(v.iter().map(|x| (x[0], x[1])).collect()))
    };
    let (o, i) = (cut(outer)?, cut(inner)?);
    let (x0, x1) = range(o.iter().map(|p| p.0));
    let (y0, y1) = range(o.iter().map(|p| p.1));
    let plane = match n {
        2 => String::new(),
        3 => " in the slice θ3 = 0".to_string(),
        _ => format!(" in the slice θ3 = … = θ{n} = 0"),
    };
    let title = format!(
        "{} regions of the explicit law{plane}, coloured by c at their centres",
        cells.len()
    );
    write_atomically(path, |tmp| {
        let root = SVGBackend::new(tmp, (1000, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (plot, side) = root.split_horizontally(1000 - LEGEND_WIDTH);
        let mut chart = ChartBuilder::on(&plot)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        plane_axes(&mut chart, "θ1".into(), "θ2".into())?;
        for cell in cells {
            let polygon = hull(cell.polygon.clone());
            chart
                .draw_series(std::iter::once(Polygon::new(
                    polygon.clone(),
                    shade(cell.c).filled(),
                )))
                .map_err(err)?;
            chart
                .draw_series(LineSeries::new(closed(&polygon), WHITE.stroke_width(1)))
                .map_err(err)?;
        }
        chart
            .draw_series(LineSeries::new(closed(&o), BLACK.stroke_width(2)))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(closed(&i), BLACK.stroke_width(1)))
            .map_err(err)?;
        let mut entries: Vec<(String, Stroke)> = (0..=4)
            .map(|k| {
                let c = k as f64 / 4.0;
                (
                    format!("c = {}", tick(&c)),
                    Stroke::Fill(shade(c).to_rgba()),
                )
            })
            .collect();
        entries.push(("∂Ωv".to_string(), Stroke::Solid(BLACK, 2)));
        entries.push(("∂Ωo".to_string(), Stroke::Solid(BLACK, 1)));
        legend(&side, &entries)?;
        root.present().map_err(err)
    })
}

/// A colour for `c ∈ [0, 1]`: dark blue (0, inside Ωo) through teal and
/// green to yellow (1, on ∂Ωv), linear between five anchors (viridis-like,
/// readable in grey).
fn shade(c: f64) -> RGBColor {
    const ANCHORS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = c.clamp(0.0, 1.0) * 4.0;
    let k = (t.floor() as usize).min(3);
    let f = t - k as f64;
    let (a, b) = (ANCHORS[k], ANCHORS[k + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Figure 5: α and c over time, one panel each.
pub fn alpha_c(path: &Path, runs: &[Run]) -> PlotResult {
    let kmax = runs.iter().map(|r| r.rows.len()).max().unwrap_or(1) as f64;
    write_atomically(path, |tmp| {
        let root = SVGBackend::new(tmp, (1000, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (plots, side) = root.split_horizontally(1000 - LEGEND_WIDTH);
        let panels = plots.split_evenly((2, 1));
        for (panel, (name, get)) in panels
            .iter()
            .zip([("scaling factor α", 0usize), ("interpolation factor c", 1)])
        {
            let mut chart = ChartBuilder::on(panel)
                .caption(name, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(45)
                .build_cartesian_2d(0.0..kmax, -0.02..1.02)
                .map_err(err)?;
            step_axes(&mut chart)?;
            time_series(&mut chart, runs, |w| if get == 0 { w.alpha } else { w.c })?;
        }
        legend(&side, &run_entries(runs))?;
        root.present().map_err(err)
    })
}

/// Figure 7: every state and input over time, with its box bounds.
pub fn states_input(path: &Path, state: &Polytope, input: &Polytope, runs: &[Run]) -> PlotResult {
    let Some(first) = runs.first().and_then(|r| r.rows.first()) else {
        return Err("no rows to plot".into());
    };
    let (n, m) = (first.x.len(), first.u.len());
    let kmax = runs.iter().map(|r| r.rows.len()).max().unwrap_or(1) as f64;
    let bounds = |p: &Polytope, i: usize| -> (Option<f64>, Option<f64>) {
        let mut d = DVector::zeros(p.dim());
        d[i] = 1.0;
        let hi = match p.support(&d) {
            Ok(crate::geometry::polytope::Support::Finite(h)) => Some(h),
            _ => None,
        };
        d[i] = -1.0;
        let lo = match p.support(&d) {
            Ok(crate::geometry::polytope::Support::Finite(h)) => Some(-h),
            _ => None,
        };
        (lo, hi)
    };
    let grey = RGBColor(150, 150, 150);
    write_atomically(path, |tmp| {
        let root = SVGBackend::new(tmp, (1000, 250 * (n + m) as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (plots, side) = root.split_horizontally(1000 - LEGEND_WIDTH);
        let panels = plots.split_evenly((n + m, 1));
        for (j, panel) in panels.iter().enumerate() {
            let (is_state, i) = if j < n { (true, j) } else { (false, j - n) };
            let get = |w: &Row| if is_state { w.x[i] } else { w.u[i] };
            let (lo, hi) = bounds(if is_state { state } else { input }, i);
            let vals: Vec<f64> = runs
                .iter()
                .flat_map(|r| r.rows.iter().map(get))
                .chain(lo)
                .chain(hi)
                .chain(if is_state {
                    runs[0].rows.iter().map(|w| w.xref[i]).collect::<Vec<_>>()
                } else {
                    vec![]
                })
                .collect();
            let (y0, y1) = range(vals.into_iter());
            let name = if is_state {
                format!("x{}", i + 1)
            } else {
                format!("u{}", i + 1)
            };
            let mut chart = ChartBuilder::on(panel)
                .caption(&name, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(55)
                .build_cartesian_2d(0.0..kmax, y0..y1)
                .map_err(err)?;
            step_axes(&mut chart)?;
            for b in [lo, hi].into_iter().flatten() {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(0.0, b), (kmax, b)],
                        5,
                        5,
                        grey.into(),
                    ))
                    .map_err(err)?;
            }
            if is_state {
                chart
                    .draw_series(DashedLineSeries::new(
                        runs[0].rows.iter().map(|w| (w.k as f64, w.xref[i])),
                        6,
                        4,
                        BLACK.into(),
                    ))
                    .map_err(err)?;
            }
            time_series(&mut chart, runs, get)?;
        }
        let mut entries = vec![
            ("xref".to_string(), Stroke::Dashed(BLACK, 6, 4)),
            ("bounds of X, U".to_string(), Stroke::Dashed(grey, 5, 5)),
        ];
        entries.extend(run_entries(runs));
        legend(&side, &entries)?;
        root.present().map_err(err)
    })
}

/// The pictures into `dir`, named `{prefix}sets.svg` etc.: all three, or
/// the two over time when the state has one coordinate (the sets picture
/// is a plane). All or nothing: each is drawn to a temporary name, and
/// renamed only when every one has been drawn; on a failure the temporary
/// files are removed and the error names the file.
pub fn all(
    dir: &Path,
    prefix: &str,
    outer: &Polytope,
    inner: &Polytope,
    state: &Polytope,
    input: &Polytope,
    runs: &[Run],
) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    type Draw<'a> = Box<dyn Fn(&Path) -> PlotResult + 'a>;
    let mut pictures: Vec<(PathBuf, Draw)> = Vec::new();
    if outer.dim() >= 2 {
        pictures.push((
            dir.join(format!("{prefix}sets.svg")),
            Box::new(|p: &Path| sets(p, outer, inner, state, runs)),
        ));
    }
    pictures.push((
        dir.join(format!("{prefix}alpha_c.svg")),
        Box::new(|p: &Path| alpha_c(p, runs)),
    ));
    pictures.push((
        dir.join(format!("{prefix}states_input.svg")),
        Box::new(|p: &Path| states_input(p, state, input, runs)),
    ));
    let temporary = |p: &Path| p.with_extension("svg.tmp");
    let mut drawn = Vec::new();
    for (path, draw) in &pictures {
        let tmp = temporary(path);
        let result = draw(&tmp);
        drawn.push(tmp);
        if let Err(e) = result {
            for t in &drawn {
                let _ = std::fs::remove_file(t);
            }
            return Err(format!("{}: {e}", path.display()));
        }
    }
    for (path, _) in &pictures {
        std::fs::rename(temporary(path), path).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(pictures.into_iter().map(|(p, _)| p).collect())
}

#[cfg(test)]
mod tests {
    use super::hull;

    #[test]
    fn hull_of_a_square_with_interior_points() {
        let pts = vec![
            (0.0, 0.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (0.5, 0.5),
            (0.2, 0.7),
        ];
        let h = hull(pts);
        assert_eq!(h.len(), 4);
        assert!(!h.contains(&(0.5, 0.5)));
    }
}
