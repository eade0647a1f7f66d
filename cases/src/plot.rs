//! SVG plots of runs, laid out like the paper's figures: one panel per state
//! (angles wrapped), the applied control with the committed action windows,
//! and the nominal cost J₁,init of every step.

use std::path::Path;

use plotters::prelude::*;
/// Angles are drawn wrapped to (-π, π]; other plotters of states use the same.
pub use sac_core::wrap_angle;

use crate::trace::Trace;

const WIDTH: u32 = 1000;
const PANEL: u32 = 190;
const MAX_POINTS: usize = 4000;

/// A series: name and (t, y) points.
pub type Series = (String, Vec<(f64, f64)>);

/// Keeps at most `MAX_POINTS` evenly spaced points (plots, not data).
fn thin(points: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    if points.len() <= MAX_POINTS {
        return points;
    }
    let step = points.len().div_ceil(MAX_POINTS);
    // Keep the NaN line breaks.
    points
        .into_iter()
        .enumerate()
        .filter(|(i, p)| i % step == 0 || p.0.is_nan() || p.1.is_nan())
        .map(|(_, p)| p)
        .collect()
}

fn bounds(series: &[Series]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (_, pts) in series {
        for &(x, y) in pts {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if !x0.is_finite() {
        return (0.0, 1.0, -1.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-9);
    (x0, x1.max(x0 + 1e-9), y0 - pad, y1 + pad)
}

/// Draws stacked panels of series sharing the time axis into an SVG file.
pub fn panels(path: &Path, title: &str, panels: &[(String, Vec<Series>)]) -> Result<(), String> {
    panels_over(path, title, "t [s]", panels)
}

/// Draws stacked panels of series sharing an abscissa called `xlabel`.
pub fn panels_over(path: &Path, title: &str, xlabel: &str, panels: &[(String, Vec<Series>)]) -> Result<(), String> {
    let height = PANEL * panels.len() as u32 + 40;
    let root = SVGBackend::new(path, (WIDTH, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((panels.len(), 1));
    let palette = [
        BLUE,
        RED,
        RGBColor(0, 150, 0),
        RGBColor(160, 0, 160),
        RGBColor(230, 120, 0),
        BLACK,
    ];
    for ((ylabel, series), area) in panels.iter().zip(areas) {
        let series: Vec<Series> = series.iter().map(|(n, p)| (n.clone(), thin(p.clone()))).collect();
        let (x0, x1, y0, y1) = bounds(&series);
        let mut chart = ChartBuilder::on(&area)
            .margin(6)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel.as_str())
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(|e| e.to_string())?;
        for (k, (name, pts)) in series.iter().enumerate() {
            let color = palette[k % palette.len()];
            // A NaN point breaks the line (e.g. the toe between flights).
            let mut segments = pts.split(|p| p.0.is_nan() || p.1.is_nan()).filter(|s| !s.is_empty());
            let first = segments.next().unwrap_or(&[]);
            chart
                .draw_series(LineSeries::new(first.iter().copied(), color.stroke_width(1)))
                .map_err(|e| e.to_string())?
                .label(name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
            for seg in segments {
                chart
                    .draw_series(LineSeries::new(seg.iter().copied(), color.stroke_width(1)))
                    .map_err(|e| e.to_string())?;
            }
        }
        if series.len() > 1 || !series.is_empty() && !series[0].0.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())
}

/// The standard plot of a run: states, controls with action windows, J₁,init.
pub fn trace(path: &Path, title: &str, trace: &Trace) -> Result<(), String> {
    let mut out: Vec<(String, Vec<Series>)> = Vec::new();
    for (i, name) in trace.state_names.iter().enumerate() {
        let angle = trace.angles.get(i).copied().unwrap_or(false);
        let pts = trace
            .plant
            .iter()
            .map(|s| (s.t, if angle { wrap_angle(s.x[i]) } else { s.x[i] }))
            .collect();
        out.push((name.clone(), vec![(String::new(), pts)]));
    }
    for (k, name) in trace.control_names.iter().enumerate() {
        // The applied control as a staircase, and each committed action's value
        // over its window (the blue bars of the paper's Fig. 1).
        let mut applied = Vec::with_capacity(2 * trace.plant.len());
        for w in trace.plant.windows(2) {
            applied.push((w[0].t, w[0].u[k]));
            applied.push((w[1].t, w[0].u[k]));
        }
        let mut actions = Vec::new();
        for s in &trace.steps {
            if let Some((u, tau, lambda)) = &s.action {
                let (a, b) = (tau - 0.5 * lambda, tau + 0.5 * lambda);
                actions.extend([(a, 0.0), (a, u[k]), (b, u[k]), (b, 0.0)]);
            }
        }
        out.push((
            name.clone(),
            vec![("applied".into(), applied), ("actions".into(), actions)],
        ));
    }
    let costs: Vec<(f64, f64)> = trace
        .steps
        .iter()
        .filter(|s| s.j_init.is_finite())
        .map(|s| (s.t0, s.j_init))
        .collect();
    if !costs.is_empty() {
        out.push(("J1,init".into(), vec![(String::new(), costs)]));
    }
    panels(path, title, &out)
}

/// The SLIP's path over its terrain (Fig. 15): the side view (body, terrain,
/// the toe in flight) and the top view, both over x.
pub fn slip_path(path: &Path, title: &str, trace: &Trace, slip: &sac_models::slip::Slip) -> Result<(), String> {
    use sac_models::slip::FLIGHT;
    let (lo, hi) = trace
        .plant
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| {
            (a.min(s.x[0].min(s.x[6])), b.max(s.x[0].max(s.x[6])))
        });
    let terrain: Vec<(f64, f64)> = (0..=800)
        .map(|i| lo + (hi - lo) * i as f64 / 800.0)
        .map(|x| (x, slip.terrain.height(x).0))
        .collect();
    let body_z = trace.plant.iter().map(|s| (s.x[0], s.x[4])).collect();
    // The toe as a broken line: NaN separates the flights.
    let mut toe = Vec::new();
    for s in &trace.plant {
        if s.q == FLIGHT {
            let x = sac_core::Vector::<8>::from_column_slice(&s.x);
            let p = slip.toe(&x);
            toe.push((p[0], p[2]));
        } else if toe.last().is_some_and(|p: &(f64, f64)| p.0.is_finite()) {
            toe.push((f64::NAN, f64::NAN));
        }
    }
    let body_y = trace.plant.iter().map(|s| (s.x[0], s.x[2])).collect();
    let toe_y = trace
        .plant
        .iter()
        .filter(|s| s.q != FLIGHT)
        .map(|s| (s.x[6], s.x[7]))
        .collect();
    panels_over(
        path,
        title,
        "x [m]",
        &[
            (
                "z [m]".into(),
                vec![
                    ("terrain".into(), terrain),
                    ("body".into(), body_z),
                    ("toe in flight".into(), toe),
                ],
            ),
            (
                "y [m]".into(),
                vec![("body".into(), body_y), ("toe on the ground".into(), toe_y)],
            ),
        ],
    )
}
