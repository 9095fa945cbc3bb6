//! SVG figures of a simulation, like the paper's Figs. 8-13 (the path against the reference,
//! the velocities against the reference's, and the posture errors over time, one row per case),
//! and of a specification's design frontier (decay rate against input limit).
//! Pure: the figures are returned as text; the CLI writes them and the service serves them.

use crate::simulation::cases::{Case, TracePoint};
use crate::simulation::{Simulation, Traces};
use crate::verification::Verification;
use plotters::coord::Shift;
use plotters::prelude::*;

const REFERENCE: RGBColor = RGBColor(40, 40, 40);
const ROBOT: RGBColor = RGBColor(214, 39, 40);
const SECOND: RGBColor = RGBColor(31, 119, 180);
const THIRD: RGBColor = RGBColor(44, 160, 44);

/// A named, coloured line.
type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);
type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad)..(hi + pad)
}

/// Draws named series `(label, color, points)` on one chart.
fn chart(area: &Area, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> Result<()> {
    let xs = range(series.iter().flat_map(|s| s.2.iter().map(|p| p.0)));
    let ys = range(series.iter().flat_map(|s| s.2.iter().map(|p| p.1)));
    let mut c = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(xs, ys)?;
    c.configure_mesh().x_desc(x_label).y_desc(y_label).light_line_style(WHITE.mix(0.0)).draw()?;
    for (label, color, points) in series {
        let color = *color;
        let points = distinct_pixels(points, |p| c.backend_coord(p));
        c.draw_series(LineSeries::new(points, color.stroke_width(2)))?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2)));
    }
    c.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    Ok(())
}

/// The points that land on a pixel other than the previous kept one's, plus the last: the same
/// picture at the rendered resolution, with a fraction of the vertices (a 4000-sample trace on a
/// 500-pixel-wide chart otherwise writes 4000 vertices per line; the report was 1.9 MB).
fn distinct_pixels(points: &[(f64, f64)], pixel: impl Fn(&(f64, f64)) -> (i32, i32)) -> Vec<(f64, f64)> {
    let mut kept: Vec<(f64, f64)> = Vec::with_capacity(points.len());
    let mut last = None;
    for p in points {
        let at = pixel(p);
        if last != Some(at) {
            kept.push(*p);
            last = Some(at);
        }
    }
    if let (Some(end), Some(kept_end)) = (points.last(), kept.last()) {
        if end != kept_end {
            kept.push(*end);
        }
    }
    kept
}

fn path(area: &Area, case: Case, trace: &[TracePoint]) -> Result<()> {
    chart(
        area,
        &format!("{}: path", case.name()),
        "x (m)",
        "y (m)",
        &[
            ("reference", REFERENCE, trace.iter().map(|p| (p.reference[0], p.reference[1])).collect()),
            ("robot", ROBOT, trace.iter().map(|p| (p.pose[0], p.pose[1])).collect()),
        ],
    )
}

fn velocities(area: &Area, case: Case, trace: &[TracePoint]) -> Result<()> {
    chart(
        area,
        &format!("{}: velocities", case.name()),
        "t (s)",
        "v (m/s), w (rad/s)",
        &[
            ("v_r", REFERENCE, trace.iter().map(|p| (p.t, p.u_reference[0])).collect()),
            ("v", ROBOT, trace.iter().map(|p| (p.t, p.u[0])).collect()),
            ("w_r", THIRD, trace.iter().map(|p| (p.t, p.u_reference[1])).collect()),
            ("w", SECOND, trace.iter().map(|p| (p.t, p.u[1])).collect()),
        ],
    )
}

fn errors(area: &Area, case: Case, trace: &[TracePoint]) -> Result<()> {
    chart(
        area,
        &format!("{}: posture error", case.name()),
        "t (s)",
        "e_x, e_y (m), e_theta (rad)",
        &[
            ("e_x", ROBOT, trace.iter().map(|p| (p.t, p.error[0])).collect()),
            ("e_y", SECOND, trace.iter().map(|p| (p.t, p.error[1])).collect()),
            ("e_theta", THIRD, trace.iter().map(|p| (p.t, p.error[2])).collect()),
        ],
    )
}

type Panel = fn(&Area, Case, &[TracePoint]) -> Result<()>;
const PANELS: [(&str, Panel); 3] = [("path", path), ("velocities", velocities), ("errors", errors)];

fn render(width: u32, height: u32, draw: impl FnOnce(&Area) -> Result<()>) -> Result<String> {
    let mut svg = String::new();
    {
        let area = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        area.fill(&WHITE)?;
        draw(&area)?;
        area.present()?;
    }
    Ok(svg)
}

/// One figure per case and panel (`path-predictor.svg`, ...).
pub fn figures(sim: &Simulation) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (case, trace) in &sim.traces {
        for (name, panel) in PANELS {
            if let Ok(svg) = render(640, 420, |a| panel(a, *case, trace)) {
                out.push((format!("{name}-{}.svg", case.name()), svg));
            }
        }
    }
    if let Some(report) = report(sim) {
        out.push(("report.svg".into(), report));
    }
    out
}

/// Largest `report.svg` kept: at most four cases (each once) of pixel-thinned lines stay far
/// below it (the paper's case: ~0.42 MB), so only a pathological trace reaches it, and then no
/// report is better than one that costs the store and every reader megabytes.
pub const MAX_REPORT_BYTES: usize = 4 * 1024 * 1024;

/// All panels in one figure: a row per case, columns path, velocities, errors; `None` when it
/// cannot be drawn or would exceed [`MAX_REPORT_BYTES`].
pub fn report(sim: &Simulation) -> Option<String> {
    figure(&sim.traces, &[])
}

/// A table's `report.svg`: [`report`] of the nominal scenario, then a row with the envelope of
/// every scenario (each run light, the nominal dark) for the envelope cases
/// ([`crate::verification::envelope_cases`]: the prescribed case and the TS observer).
pub(crate) fn verification_report(v: &Verification, prescribed: Case) -> Option<String> {
    let envelopes: Vec<(Case, Vec<&[TracePoint]>)> = crate::verification::envelope_cases(prescribed)
        .into_iter()
        .map(|case| (case, envelope_runs(v, case)))
        .collect();
    figure(&v.nominal.traces, &envelopes)
}

/// [`verification_report`] of the traces it draws alone (a table's report derived again).
pub(crate) fn report_of_traces(traces: &crate::verification::FigureTraces) -> Option<String> {
    let envelopes: Vec<(Case, Vec<&[TracePoint]>)> = traces
        .envelopes
        .iter()
        .map(|(case, runs)| (*case, runs.iter().map(Vec::as_slice).collect()))
        .collect();
    figure(&traces.nominal, &envelopes)
}

/// The traces of `case` in every scenario, the nominal first.
fn envelope_runs(v: &Verification, case: Case) -> Vec<&[TracePoint]> {
    std::iter::once(&v.nominal)
        .chain(&v.scenarios)
        .filter_map(|s| s.traces.iter().find(|(c, _)| *c == case).map(|(_, t)| t.as_slice()))
        .collect()
}

/// The case rows of [`report`], then one row of envelopes (when any are given).
fn figure(traces: &Traces, envelopes: &[(Case, Vec<&[TracePoint]>)]) -> Option<String> {
    let case_rows = traces.len().max(1);
    let rows = case_rows + usize::from(!envelopes.is_empty());
    render(1500, 380 * rows as u32, |area| {
        let (top, bottom) = area.split_vertically(380 * case_rows as u32);
        let cells = top.split_evenly((case_rows, PANELS.len()));
        for (r, (case, trace)) in traces.iter().enumerate() {
            for (c, (_, panel)) in PANELS.iter().enumerate() {
                panel(&cells[r * PANELS.len() + c], *case, trace)?;
            }
        }
        if !envelopes.is_empty() {
            let cells = bottom.split_evenly((1, envelopes.len()));
            for (cell, (case, runs)) in cells.iter().zip(envelopes) {
                envelope(cell, *case, runs)?;
            }
        }
        Ok(())
    })
    .ok()
    .filter(|svg| svg.len() <= MAX_REPORT_BYTES)
}

/// Most vertices of one light run in an envelope.
const ENVELOPE_POINTS: usize = crate::simulation::SCENARIO_TRACE_POINTS;

/// The position error over time in every scenario: each run light, the nominal (first) dark.
fn envelope(area: &Area, case: Case, runs: &[&[TracePoint]]) -> Result<()> {
    let error = |p: &TracePoint| (p.t, p.error[0].hypot(p.error[1]));
    let xs = range(runs.iter().flat_map(|r| r.iter().map(|p| p.t)));
    let ys = range(runs.iter().flat_map(|r| r.iter().map(|p| error(p).1)).chain([0.0]));
    let mut c = ChartBuilder::on(area)
        .caption(format!("{}: position error, {} scenarios", case.name(), runs.len()), ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(xs, ys)?;
    c.configure_mesh().x_desc("t (s)").y_desc("|e_xy| (m)").light_line_style(WHITE.mix(0.0)).draw()?;
    for (i, run) in runs.iter().enumerate().rev() {
        // The light runs at most ENVELOPE_POINTS vertices each: a band of 15 lines reads the
        // same, and the report stays small (each run at full resolution adds ~60 KB to it).
        let every = if i == 0 { 1 } else { run.len().div_ceil(ENVELOPE_POINTS).max(1) };
        let thinned: Vec<(f64, f64)> = run.iter().step_by(every).map(error).collect();
        let points = distinct_pixels(&thinned, |p| c.backend_coord(p));
        let style = if i == 0 { ROBOT.stroke_width(2) } else { SECOND.mix(0.35).stroke_width(1) };
        let series = c.draw_series(LineSeries::new(points, style))?;
        if i <= 1 {
            let (label, style) = if i == 0 {
                ("nominal", ROBOT.stroke_width(2))
            } else {
                ("scenarios", SECOND.mix(0.35).stroke_width(1))
            };
            series.label(label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], style));
        }
    }
    c.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    Ok(())
}

/// The design frontier (`POST /v1/frontiers`): decay rate against the smallest certified
/// sigma^2, the certified-feasible region (on or above the curve, up to the largest decay rate)
/// shaded, the request marked, the observer's largest decay rate in the caption. `None` when
/// there is nothing to draw (Lemma 1 fails even at decay rate 0).
pub fn frontier_figure(f: &crate::synthesis::frontier::Frontier) -> Option<String> {
    let curve: Vec<(f64, f64)> = f
        .points
        .iter()
        .filter_map(|p| p.smallest_sigma_squared.filter(|s| *s > 0.0).map(|s| (p.decay_rate, s)))
        .collect();
    if curve.is_empty() {
        return None;
    }
    let requested = (f.requested.decay_rate, f.requested.sigma_squared);
    let x_top = curve.iter().map(|p| p.0).chain(f.largest_decay_rate).fold(requested.0, f64::max) * 1.08;
    // sigma^2 spans decades (it grows without bound towards the largest decay rate): log scale.
    let positive = || curve.iter().map(|p| p.1).chain([requested.1]).filter(|v| *v > 0.0);
    let y_top = positive().fold(f64::MIN_POSITIVE, f64::max) * 2.0;
    let y_bottom = positive().fold(f64::INFINITY, f64::min) / 2.0;
    if !(x_top.is_finite() && y_top.is_finite() && y_bottom.is_finite() && x_top > 0.0) {
        return None;
    }
    render(640, 420, |area| frontier_chart(area, f, &curve, requested, (x_top, y_bottom, y_top))).ok()
}

fn frontier_chart(
    area: &Area,
    f: &crate::synthesis::frontier::Frontier,
    curve: &[(f64, f64)],
    requested: (f64, f64),
    (x_top, y_bottom, y_top): (f64, f64, f64),
) -> Result<()> {
    let observer = match (f.observer_largest_decay_rate, f.observer_decay_rate_unbounded) {
        (Some(a), true) => format!("observer (Lemma 3): decay rate {a:.0} and beyond"),
        (Some(a), false) => format!("observer (Lemma 3): decay rate up to {a:.4}"),
        (None, _) => "observer (Lemma 3): infeasible at every decay rate".to_string(),
    };
    let observer = format!("{observer} (requested {})", f.requested.observer_decay_rate);
    let mut c = ChartBuilder::on(area)
        .caption(format!("Lemma 1 + 2 frontier; {observer}"), ("sans-serif", 13))
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..x_top, (y_bottom..y_top).log_scale())?;
    c.configure_mesh()
        .x_desc("decay rate (1/s)")
        .y_desc("smallest sigma^2 (input limit, log scale)")
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    let last = curve[curve.len() - 1];
    let mut region = curve.to_vec();
    region.extend([(last.0, y_top), (curve[0].0, y_top)]);
    c.draw_series(std::iter::once(Polygon::new(region, THIRD.mix(0.18).filled())))?
        .label("certified feasible")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], THIRD.mix(0.18).filled()));
    c.draw_series(LineSeries::new(curve.to_vec(), THIRD.stroke_width(2)))?
        .label("smallest sigma^2")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], THIRD.stroke_width(2)));
    c.draw_series(curve.iter().map(|p| Circle::new(*p, 3, THIRD.filled())))?;
    if let (Some(top), false) = (f.largest_decay_rate, f.decay_rate_unbounded) {
        let limit = vec![(top, y_bottom), (top, y_top)];
        c.draw_series(LineSeries::new(limit, REFERENCE.stroke_width(1)))?
            .label(format!("Lemma 1 limit {top:.4}"))
            .legend(|(x, y)| {
                PathElement::new(vec![(x + 8, y - 6), (x + 8, y + 6)], REFERENCE.stroke_width(1))
            });
    }
    c.draw_series(std::iter::once(Circle::new(requested, 6, ROBOT.stroke_width(2))))?
        .label(format!("request ({:.3}, {:.3})", requested.0, requested.1))
        .legend(|(x, y)| Circle::new((x + 8, y), 5, ROBOT.stroke_width(2)));
    c.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::distinct_pixels;

    /// Pixels of a 100-pixel-wide chart over x in [0, 1) and y in [0, 1).
    fn pixel(p: &(f64, f64)) -> (i32, i32) {
        ((p.0 * 100.0) as i32, (p.1 * 100.0) as i32)
    }

    #[test]
    fn every_pixel_of_the_line_survives_and_vertices_shrink() {
        let points: Vec<(f64, f64)> = (0..4000).map(|i| i as f64 / 4000.0).map(|x| (x, x * x)).collect();
        let kept = distinct_pixels(&points, pixel);
        let pixels = |v: &[(f64, f64)]| v.iter().map(pixel).collect::<std::collections::BTreeSet<_>>();
        assert_eq!(pixels(&kept), pixels(&points), "the same pixels are visited");
        assert!(kept.len() < points.len() / 10, "{} vertices", kept.len());
        assert_eq!((kept[0], kept.last()), (points[0], points.last()), "end points kept");
        assert!(kept.windows(2).all(|w| w[0].0 < w[1].0), "order kept");
    }
}
