//! compare.svg: one panel per metric, the conditions along the horizontal axis and the
//! schemes side by side as bars within each condition (a hatched grey bar where a value
//! is not finite; a red cross under a scheme that did not stay bounded). The bars are
//! compare.csv's rows: the whole side's metrics, for any number of joints.

use anyhow::anyhow;
use common::output::CompareRow;
use plotters::prelude::*;
use std::path::Path;

/// The schemes' colours, in the order they first appear.
const COLOURS: [RGBColor; 8] = crate::figure::legend::PALETTE;

type Metric = (&'static str, fn(&CompareRow) -> f64);

const METRICS: [Metric; 7] = [
    ("rms exm (rad)", |r| r.rms_exm),
    ("max exm (rad)", |r| r.max_exm),
    ("rms exs (rad)", |r| r.rms_exs),
    ("max exs (rad)", |r| r.max_exs),
    ("rms xm - xs (rad)", |r| r.rms_xm_xs),
    ("rms force error (N m)", |r| r.rms_force_error),
    ("min channel energy (J)", |r| r.channel_energy_min),
];

/// The distinct names, in the order they first appear.
fn unique<'a>(names: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut out: Vec<&str> = Vec::new();
    for n in names {
        if !out.contains(&n) {
            out.push(n);
        }
    }
    out
}

/// A drawing area of compare.svg.
type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// Writes compare.svg of `rows` at `path`: a title, a panel per metric in two columns,
/// and a last panel for the legend.
pub fn write(path: &Path, rows: &[CompareRow], title: &str) -> anyhow::Result<()> {
    let conditions = unique(rows.iter().map(|r| r.condition.as_str()));
    let schemes = unique(rows.iter().map(|r| r.scheme.as_str()));
    let e = |x: &dyn std::fmt::Display| drawing(path, x);
    let (cols, panels) = (2usize, METRICS.len() + 1);
    let height = 340 * panels.div_ceil(cols) as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1200, height + 40)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let (head, body) = root.split_vertically(40);
        head.draw_text(
            &format!("{title}: schemes under each condition"),
            &("sans-serif", 20).into_text_style(&head),
            (10, 10),
        )
        .map_err(|x| e(&x))?;
        let areas = body.split_evenly((panels.div_ceil(cols), cols));
        let bars = Bars { rows, conditions: &conditions, schemes: &schemes, path };
        for (metric, area) in METRICS.iter().zip(&areas) {
            bars.draw(area, metric)?;
        }
        // The last panel: the legend.
        if let Some(area) = areas.get(METRICS.len()) {
            draw_legend(area, &schemes, path)?;
        }
        root.present().map_err(|x| e(&x))?;
    }
    std::fs::write(path, svg).map_err(|x| anyhow!("cannot write {}: {x}", path.display()))
}

/// A drawing error of the figure at `path`.
fn drawing(path: &Path, e: &dyn std::fmt::Display) -> anyhow::Error {
    anyhow!("drawing {}: {e}", path.display())
}

/// The rows drawn as bars: each condition a group along the horizontal axis, each
/// scheme a bar of its colour within the group.
struct Bars<'a> {
    rows: &'a [CompareRow],
    conditions: &'a [&'a str],
    schemes: &'a [&'a str],
    /// The figure's path, for the errors.
    path: &'a Path,
}

impl Bars<'_> {
    /// Draws the panel of `metric` in `area`: its y-range covers every finite value and
    /// zero; a value that is not finite is a grey bar over the whole range, and a scheme
    /// that did not stay bounded gets a red cross at the bottom.
    fn draw(&self, area: &Area<'_>, (name, get): &Metric) -> anyhow::Result<()> {
        let Bars { rows, conditions, schemes, path } = *self;
        let e = |x: &dyn std::fmt::Display| drawing(path, x);
        let width = 0.8 / schemes.len() as f64;
        let slot = |c: usize, s: usize| c as f64 + 0.1 + s as f64 * width;
        let values: Vec<f64> = rows.iter().map(get).filter(|v| v.is_finite()).collect();
        let lo = values.iter().copied().fold(0.0f64, f64::min);
        let hi = values.iter().copied().fold(0.0f64, f64::max);
        let pad = 0.05 * (hi - lo).max(1e-12);
        let mut chart = ChartBuilder::on(area)
            .caption(*name, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..conditions.len() as f64, (lo - pad)..(hi + pad))
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(conditions.len() * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - i as f64 - 0.5).abs() < 1e-6 {
                    conditions.get(i).map_or(String::new(), |c| c.to_string())
                } else {
                    String::new()
                }
            })
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(|x| e(&x))?;
        for r in rows {
            let (Some(c), Some(s)) =
                (conditions.iter().position(|&c| c == r.condition), schemes.iter().position(|&s| s == r.scheme))
            else {
                continue;
            };
            let v = get(r);
            let (x0, x1) = (slot(c, s), slot(c, s) + width * 0.9);
            let bar = if v.is_finite() {
                Rectangle::new([(x0, 0.0), (x1, v)], COLOURS[s % COLOURS.len()].filled())
            } else {
                Rectangle::new([(x0, lo - pad), (x1, hi + pad)], RGBColor(200, 200, 200).filled())
            };
            chart.draw_series(std::iter::once(bar)).map_err(|x| e(&x))?;
            if !r.bounded {
                let mid = (x0 + x1) / 2.0;
                chart.draw_series(std::iter::once(Cross::new((mid, lo), 5, RED.stroke_width(2)))).map_err(|x| e(&x))?;
            }
        }
        Ok(())
    }
}

/// Draws the legend in `area`: a swatch and the name of each scheme, then the red
/// cross of a scheme that did not stay bounded.
fn draw_legend(area: &Area<'_>, schemes: &[&str], path: &Path) -> anyhow::Result<()> {
    let e = |x: &dyn std::fmt::Display| drawing(path, x);
    for (s, name) in schemes.iter().enumerate() {
        let y = 40 + 28 * s as i32;
        area.draw(&Rectangle::new([(40, y), (64, y + 16)], COLOURS[s % COLOURS.len()].filled())).map_err(|x| e(&x))?;
        area.draw_text(name, &("sans-serif", 16).into_text_style(area), (74, y)).map_err(|x| e(&x))?;
    }
    let y = 40 + 28 * schemes.len() as i32;
    area.draw(&Cross::new((52, y + 8), 5, RED.stroke_width(2))).map_err(|x| e(&x))?;
    area.draw_text("not bounded", &("sans-serif", 16).into_text_style(area), (74, y)).map_err(|x| e(&x))?;
    Ok(())
}
