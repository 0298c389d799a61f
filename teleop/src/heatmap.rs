//! The sweep's heat map: one panel per error (rms exm, rms exs) and per scheme, plus the
//! proposed / no-prediction ratio when both ran, over the first two grid axes; grey cells are invalid
//! points. A panel shows the whole side's error (a scenario of several joints has its
//! joints' errors in sweep.csv only). Colours run from dark (low) to yellow (high), each panel on its own scale,
//! printed in its caption.

use crate::grid::{Axis, PointResult, SchemeErrors};
use anyhow::anyhow;
use common::scheme::Scheme;
use common::sim::ErrorSummary;
use plotters::prelude::*;
use std::path::Path;

/// A viridis-like map of `u` in [0, 1].
fn colour(u: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 5] = [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)];
    let u = u.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (u.floor() as usize).min(STOPS.len() - 2);
    let f = u - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |x: u8, y: u8| (x as f64 + (y as f64 - x as f64) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Cell edges around grid values (midpoints, extended at the ends).
fn edges(values: &[f64]) -> Vec<f64> {
    if values.len() == 1 {
        return vec![values[0] - 0.5, values[0] + 0.5];
    }
    let mut e = vec![values[0] - (values[1] - values[0]) / 2.0];
    e.extend(values.windows(2).map(|w| (w[0] + w[1]) / 2.0));
    e.push(values[values.len() - 1] + (values[values.len() - 1] - values[values.len() - 2]) / 2.0);
    e
}

/// The value a panel shows at a valid point, from the point's errors (one per scheme).
type Getter = Box<dyn Fn(&[SchemeErrors]) -> f64>;

/// Writes the heat map; needs one or two axes (more: the first two, the rest at their first value).
pub fn write_heatmap(path: &Path, axes: &[Axis], schemes: &[Scheme], results: &[PointResult]) -> anyhow::Result<()> {
    let x_axis = &axes[0];
    let single = Axis::numeric("(one row)", vec![0.0]);
    let y_axis = axes.get(1).unwrap_or(&single);
    let panels = panels(schemes);
    let ratio = schemes.contains(&Scheme::PROPOSED) && schemes.contains(&Scheme::NO_PREDICTION);
    let cols = schemes.len() + usize::from(ratio);
    let rows = panels.len().div_ceil(cols);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (420 * cols as u32, 380 * rows as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let areas = root.split_evenly((rows, cols));
        for ((title, get), area) in panels.iter().zip(areas) {
            draw_panel(&area, title, get, (x_axis, y_axis), results)?;
        }
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    std::fs::write(path, svg).map_err(|e| anyhow!("cannot write {}: {e}", path.display()))
}

/// The panels, (title, value of a point), row by row: for rms exm then rms exs, one
/// per scheme, then the proposed / no-prediction ratio when both ran.
fn panels(schemes: &[Scheme]) -> Vec<(String, Getter)> {
    let mut panels: Vec<(String, Getter)> = Vec::new();
    for (field, pick) in [("rms exm", 0usize), ("rms exs", 1)] {
        let get = move |e: &ErrorSummary| if pick == 0 { e.rms_exm } else { e.rms_exs };
        for (k, s) in schemes.iter().enumerate() {
            panels.push((format!("{} {field}", s.name()), Box::new(move |errs: &[SchemeErrors]| get(&errs[k].side))));
        }
        let at = |s: Scheme| schemes.iter().position(|&x| x == s);
        if let (Some(p), Some(n)) = (at(Scheme::PROPOSED), at(Scheme::NO_PREDICTION)) {
            panels.push((
                format!("ratio {field}, proposed / no-prediction"),
                Box::new(move |errs: &[SchemeErrors]| get(&errs[p].side) / get(&errs[n].side)),
            ));
        }
    }
    panels
}

/// Draws one panel in `area`: a cell per point of the first two axes (the others at
/// their first value), coloured on the panel's own scale, grey where the point is
/// invalid or its value not finite; the caption gives the scale.
fn draw_panel(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    title: &str,
    get: &Getter,
    (x_axis, y_axis): (&Axis, &Axis),
    results: &[PointResult],
) -> anyhow::Result<()> {
    let (xe, ye) = (edges(&x_axis.values), edges(&y_axis.values));
    let cell = |r: &PointResult| -> Option<(usize, usize, f64)> {
        if r.idx.iter().skip(2).any(|&i| i != 0) {
            return None;
        }
        let v = r.errors.as_ref().ok().map(|e| get(e)).unwrap_or(f64::NAN);
        Some((r.idx[0], r.idx.get(1).copied().unwrap_or(0), v))
    };
    let cells: Vec<(usize, usize, f64)> = results.iter().filter_map(cell).collect();
    let finite: Vec<f64> = cells.iter().map(|c| c.2).filter(|v| v.is_finite()).collect();
    let (lo, hi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let caption =
        if finite.is_empty() { format!("{title} (no valid point)") } else { format!("{title}: {lo:.4} .. {hi:.4}") };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(52)
        .build_cartesian_2d(xe[0]..xe[xe.len() - 1], ye[0]..ye[ye.len() - 1])
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x_axis.key.as_str())
        .y_desc(y_axis.key.as_str())
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .draw_series(cells.iter().map(|&(i, j, v)| {
            let fill = if v.is_finite() {
                colour(if hi > lo { (v - lo) / (hi - lo) } else { 0.5 })
            } else {
                RGBColor(200, 200, 200)
            };
            Rectangle::new([(xe[i], ye[j]), (xe[i + 1], ye[j + 1])], fill.filled())
        }))
        .map_err(|e| anyhow!("{e}"))?;
    Ok(())
}
