//! The sweep's heat map: one panel per error (rms exm, rms exs) and per scheme, plus the
//! proposed / no-prediction ratio when both ran, over the first two grid axes; grey
//! cells are invalid points. A panel shows the whole side's error (a scenario of several
//! joints has its joints' errors in sweep.csv only). Colours run from dark (low) to
//! yellow (high), each panel on its own scale, shown by its colour bar; the axes' ticks
//! sit at the grid values. A panel ([`panel`]) and its colour scale ([`scale`]) are
//! drawn by functions of their own, for any heat map of cells over two axes.

pub mod panel;
pub mod scale;

use crate::grid::{Axis, PointResult, SchemeErrors};
use anyhow::anyhow;
use common::scheme::Scheme;
use common::sim::ErrorSummary;
use panel::{draw_panel, HeatCell};
use plotters::prelude::*;
use std::path::Path;

/// The value a panel shows at a valid point, from the point's errors (one per scheme).
type Getter = Box<dyn Fn(&[SchemeErrors]) -> f64>;

/// Writes the heat map; needs one or two axes (more: the first two, the rest at their first value).
pub fn write_heatmap(path: &Path, axes: &[Axis], schemes: &[Scheme], results: &[PointResult]) -> anyhow::Result<()> {
    let x_axis = &axes[0];
    // One axis: a single row, its tick unlabelled.
    let single = Axis { key: "(one row)".into(), values: vec![0.0], labels: vec![String::new()] };
    let y_axis = axes.get(1).unwrap_or(&single);
    let panels = panels(schemes);
    let ratio = schemes.contains(&Scheme::PROPOSED) && schemes.contains(&Scheme::NO_PREDICTION);
    let cols = schemes.len() + usize::from(ratio);
    let rows = panels.len().div_ceil(cols);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (510 * cols as u32, 380 * rows as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let areas = root.split_evenly((rows, cols));
        for ((title, get), area) in panels.iter().zip(areas) {
            draw_panel(&area, title, (x_axis, y_axis), &cells(get, results))?;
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

/// A panel's cells: one per point of the first two axes (the others at their first
/// value), its value `get` of the point's errors, NaN where the point is invalid.
fn cells(get: &Getter, results: &[PointResult]) -> Vec<HeatCell> {
    let cell = |r: &PointResult| {
        if r.idx.iter().skip(2).any(|&i| i != 0) {
            return None;
        }
        let value = r.errors.as_ref().ok().map(|e| get(e)).unwrap_or(f64::NAN);
        Some(HeatCell { x: r.idx[0], y: r.idx.get(1).copied().unwrap_or(0), value })
    };
    results.iter().filter_map(cell).collect()
}
