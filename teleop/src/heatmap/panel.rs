//! One panel of a heat map: a cell per point of two grid axes, each cell reaching
//! halfway to its neighbours' values, coloured on the panel's own [`ColourScale`] (grey
//! where its value is not finite); the axes' ticks sit at the cells' own grid values
//! (every k-th value when there are too many to label), and the scale's colour bar
//! stands on the right, as tall as the cells.

use super::scale::{Area, ColourScale};
use crate::grid::Axis;
use anyhow::anyhow;
use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::ops::Range;

/// The width (pixels) of the colour bar and its values, right of the cells.
const BAR_WIDTH: u32 = 90;

/// One cell of a panel: its index on the x axis and on the y axis, and its value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeatCell {
    pub x: usize,
    pub y: usize,
    pub value: f64,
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

/// A value as a tick's label: four significant digits at most, with no trailing zeros;
/// an exponent for the very large and the very small.
fn tick_label(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{}", if v == 0.0 { 0.0 } else { v });
    }
    let magnitude = v.abs().log10().floor() as i32;
    if !(-4..6).contains(&magnitude) {
        let text = format!("{v:.3e}");
        let (mantissa, exponent) = text.split_once('e').unwrap_or((&text, "0"));
        let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
        return format!("{mantissa}e{exponent}");
    }
    let decimals = (3 - magnitude).max(0) as usize;
    let text = format!("{v:.decimals$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// A grid axis as a plotters coordinate: it spans every cell, and its key points, where
/// the ticks go, are the grid values themselves, labelled as [`tick_label`] writes them
/// (the word of an axis of words).
#[derive(Clone)]
struct GridRange {
    span: RangedCoordf64,
    values: Vec<f64>,
    labels: Vec<String>,
}

impl GridRange {
    fn of(axis: &Axis) -> Self {
        let e = edges(&axis.values);
        let labels = match axis.labels.len() {
            0 => axis.values.iter().map(|&v| tick_label(v)).collect(),
            _ => axis.labels.clone(),
        };
        Self { span: (e[0]..e[e.len() - 1]).into(), values: axis.values.clone(), labels }
    }

    /// The left (or lower) and right (or upper) edges of cell `i`.
    fn cell(&self, i: usize) -> (f64, f64) {
        let e = edges(&self.values);
        (e[i], e[i + 1])
    }
}

impl Ranged for GridRange {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        self.span.map(v, limit)
    }

    /// Every grid value, or every k-th from the first when that would be more than the
    /// hint allows.
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        let most = hint.max_num_points();
        if most == 0 {
            return Vec::new();
        }
        self.values.iter().step_by(self.values.len().div_ceil(most).max(1)).copied().collect()
    }

    fn range(&self) -> Range<f64> {
        self.span.range()
    }
}

impl ValueFormatter<f64> for GridRange {
    fn format_ext(&self, v: &f64) -> String {
        let at = self.values.iter().position(|x| x == v);
        at.and_then(|i| self.labels.get(i)).cloned().unwrap_or_else(|| tick_label(*v))
    }
}

/// The width (pixels) the tick labels of `axis` need beside the panel, at least 60.
fn label_room(axis: &Axis) -> u32 {
    let longest = (0..axis.values.len()).map(|i| axis.label(i).chars().count()).max().unwrap_or(0);
    (longest as u32 * 7 + 24).max(60)
}

/// Draws a panel titled `title` in `area`: `cells` over `x_axis` and `y_axis` (a cell
/// per index pair, at most), coloured on the scale of their finite values, and the
/// colour bar of that scale on the right; the title says when no value is finite.
pub fn draw_panel(
    area: &Area<'_>,
    title: &str,
    (x_axis, y_axis): (&Axis, &Axis),
    cells: &[HeatCell],
) -> anyhow::Result<()> {
    let scale = ColourScale::of(cells.iter().map(|c| c.value));
    let caption = if scale.is_some() { title.to_string() } else { format!("{title} (no valid point)") };
    let width = area.dim_in_pixel().0;
    let (left, right) = area.split_horizontally(width.saturating_sub(BAR_WIDTH));
    let (xs, ys) = (GridRange::of(x_axis), GridRange::of(y_axis));
    let mut chart = ChartBuilder::on(&left)
        .caption(caption, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(label_room(y_axis))
        .build_cartesian_2d(xs.clone(), ys.clone())
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x_axis.key.as_str())
        .y_desc(y_axis.key.as_str())
        .x_labels(8)
        .y_labels(10)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let fallback = ColourScale { lo: 0.0, hi: 1.0 };
    chart
        .draw_series(cells.iter().map(|c| {
            let ((x0, x1), (y0, y1)) = (xs.cell(c.x), ys.cell(c.y));
            Rectangle::new([(x0, y0), (x1, y1)], scale.unwrap_or(fallback).colour(c.value).filled())
        }))
        .map_err(|e| anyhow!("{e}"))?;
    let Some(scale) = scale else {
        return Ok(());
    };
    // The bar from the cells' top to their bottom.
    let (_, cells_y) = chart.plotting_area().get_pixel_range();
    let (_, bar_y) = right.get_pixel_range();
    let bar = right.margin(cells_y.start - bar_y.start, bar_y.end - cells_y.end, 6, 0);
    scale.draw_bar(&bar)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_labelled_short() {
        assert_eq!(tick_label(0.30000000000000004), "0.3");
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(-0.0), "0");
        assert_eq!(tick_label(2.0), "2");
        assert_eq!(tick_label(12.5), "12.5");
        assert_eq!(tick_label(-0.000123456789), "-0.0001235");
        assert_eq!(tick_label(0.37272727), "0.3727");
        assert_eq!(tick_label(1.5e-7), "1.5e-7");
        assert_eq!(tick_label(2.5e6), "2.5e6");
        assert_eq!(tick_label(123456.0), "123456");
    }

    /// The ticks are the grid values, all of them or every k-th, at the cells' centres
    /// for evenly spaced values.
    #[test]
    fn ticks_sit_at_the_grid_values() {
        let axis = Axis::numeric("a", (0..50).map(|i| 0.3 + 0.4 * i as f64 / 49.0).collect());
        let range = GridRange::of(&axis);
        let ticks = range.key_points(8usize);
        assert_eq!(ticks.len(), 8);
        assert!(ticks.iter().zip(axis.values.iter().step_by(7)).all(|(a, b)| a == b), "{ticks:?}");
        let few = Axis::numeric("b", vec![1.0, 2.0, 4.0]);
        let range = GridRange::of(&few);
        assert_eq!(range.key_points(8usize), few.values);
        assert_eq!((range.cell(0), range.cell(2)), ((0.5, 1.5), (3.0, 5.0)));
        assert_eq!(range.format_ext(&4.0), "4");
        let words = GridRange::of(&crate::grid::parse_axis("delay.convention=arrival,departure").unwrap());
        assert_eq!(words.format_ext(&1.0), "departure");
    }
}
