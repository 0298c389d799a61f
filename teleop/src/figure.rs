//! Multi-panel time-series figures written as SVG (e.g. "Fig. 3" of a
//! teleoperation/control paper: (a) `xm(t)`, (b) `exm(t)`, (c) `xs(t)`,
//! (d) `exs(t)`), drawn with `plotters`' SVG backend.
//!
//! Panels are stacked vertically and share the time axis. Every panel gets
//! its own y-range (non-finite samples are skipped), a light grid, a frame and
//! a legend placed where it hides the least data. Series whose label names a
//! role of the paper get a fixed style: `desired` / `reference` is black and
//! dashed, `proposed` is solid blue, `no prediction` / `no-prediction` is red;
//! any other label takes the next colour of a palette.
//!
//! Long series are decimated (min/max per bucket, so spikes survive) to at most
//! [`MAX_POINTS_PER_SERIES`] points each, which keeps e.g. 10 series of 20 001
//! samples well under 1 MB. Text is written as SVG `<text>` elements with
//! `font-family="sans-serif"`; no font file is read when the figure is made.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::element::{DashedPathElement, MultiLineText, PathElement, Text};
use plotters::prelude::{
    ChartBuilder, Color, DashedLineSeries, DrawingArea, IntoDrawingArea, IntoFont, LineSeries, RGBColor, SVGBackend,
    SeriesLabelPosition, ShapeStyle, TextStyle, BLACK, TRANSPARENT, WHITE,
};
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Upper bound on the number of points drawn per series after decimation.
pub const MAX_POINTS_PER_SERIES: usize = 2000;

/// One curve of a panel: a legend label and one value per entry of
/// [`Figure::time_s`]. Non-finite values (NaN, ±inf) and values beyond
/// ±1e300 are left out of the curve, which is broken at them.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// Legend text; also picks the line style (`desired`, `proposed`,
    /// `no prediction`, matched case-insensitively, `-`/`_` read as spaces).
    pub label: &'a str,
    /// Samples, exactly as many as [`Figure::time_s`] has.
    pub values: &'a [f64],
}

/// One axes box of the figure.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// Caption drawn above the panel as given, e.g. `"(a) xm(t)"`.
    pub title: &'a str,
    /// Text of the (rotated) y-axis label, e.g. `"xm (m)"`.
    pub y_label: &'a str,
    /// The curves of this panel, drawn and listed in the legend in this order
    /// (except that dashed "desired" curves are painted on top of the others).
    pub series: Vec<Series<'a>>,
}

/// A whole figure: panels stacked top to bottom over a shared time axis.
#[derive(Debug, Clone)]
pub struct Figure<'a> {
    /// Title drawn at the top of the figure; an empty string draws none.
    pub title: &'a str,
    /// Sample times in seconds, shared by every series of every panel.
    pub time_s: &'a [f64],
    /// The panels, top to bottom; at least one.
    pub panels: Vec<Panel<'a>>,
}

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// A series does not have one value per time sample.
    #[error("series `{series}` of panel `{panel}` has {actual} values, but time_s has {expected}")]
    LengthMismatch {
        /// Title of the panel holding the series.
        panel: String,
        /// Label of the offending series.
        series: String,
        /// `time_s.len()`.
        expected: usize,
        /// `values.len()` of the series.
        actual: usize,
    },
    /// [`Figure::panels`] is empty.
    #[error("figure has no panels")]
    NoPanels,
    /// `plotters` reported an error while drawing.
    #[error("drawing the figure failed: {0}")]
    Draw(String),
    /// The SVG file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// Path given to [`write_svg`].
        path: PathBuf,
        /// Underlying I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// Draws `fig` and writes it as an SVG file at `path` (overwriting it).
///
/// Returns [`FigureError::LengthMismatch`] if any series length differs from
/// `fig.time_s.len()` and [`FigureError::NoPanels`] for a figure without
/// panels; empty, all-NaN or constant series are drawn without error.
pub fn write_svg(path: &Path, fig: &Figure) -> Result<(), FigureError> {
    let svg = render_svg(fig)?;
    std::fs::write(path, svg).map_err(|source| FigureError::Io { path: path.to_path_buf(), source })
}

// ---------------------------------------------------------------------------
// Layout constants. The SVG canvas is drawn at `S` times the displayed size
// (plotters rounds coordinates to whole canvas pixels; this halves the
// staircase) and the root `width`/`height` are set to the displayed size.
// Plotters writes font-size = size / 1.24.

const S: u32 = 2;
const SF: f64 = S as f64;
const WIDTH: u32 = 1000 * S;
const FIG_TITLE_H: u32 = 44 * S;
const CAPTION_H: u32 = 28 * S;
const PANEL_H: u32 = 250 * S;
const X_TICKS_H: u32 = 30 * S;
const X_DESC_EXTRA_H: u32 = 26 * S;
const MARGIN_TOP: u32 = 6 * S;
const MARGIN_RIGHT: u32 = 24 * S;
const MARGIN_LEFT: u32 = 8 * S;
const MARGIN_BOTTOM: u32 = 4 * S;
const FIG_TITLE_FONT: f64 = 24.0 * SF;
const CAPTION_FONT: f64 = 19.0 * SF;
const TICK_FONT: f64 = 16.0 * SF;
const DESC_FONT: f64 = 17.0 * SF;
const LEGEND_FONT: f64 = 16.0 * SF;
const LEGEND_MARGIN: u32 = 8 * S;
const LEGEND_GLYPH: u32 = 34 * S;
/// Inset plotters itself uses for a legend in a corner (not scaled).
const LEGEND_INSET: i32 = 5;
const GLYPH_LEN: i32 = (LEGEND_GLYPH - 8 * S) as i32;
const LINE_W: u32 = 2 * S;
const THIN_W: u32 = S;
const DASH: i32 = 9 * S as i32;
const GAP: i32 = 5 * S as i32;
const X_LABELS: usize = 11;
const Y_LABELS: usize = 6;
const GRID: RGBColor = RGBColor(215, 215, 215);

type Backend<'b> = SVGBackend<'b>;

fn draw_err<E: std::fmt::Debug>(e: E) -> FigureError {
    FigureError::Draw(format!("{e:?}"))
}

/// Renders the figure to an SVG document in memory.
fn render_svg(fig: &Figure) -> Result<String, FigureError> {
    if fig.panels.is_empty() {
        return Err(FigureError::NoPanels);
    }
    let n = fig.time_s.len();
    for p in &fig.panels {
        for s in &p.series {
            if s.values.len() != n {
                return Err(FigureError::LengthMismatch {
                    panel: p.title.to_owned(),
                    series: s.label.to_owned(),
                    expected: n,
                    actual: s.values.len(),
                });
            }
        }
    }

    let x_range = padded_range(finite(fig.time_s), 0.0);
    let x_fmt = TickFormat::new(x_range, X_LABELS);

    // Decimated curves and y-ranges, per panel.
    let prepared: Vec<PreparedPanel> = fig
        .panels
        .iter()
        .map(|p| {
            let curves: Vec<Vec<Vec<(f64, f64)>>> =
                p.series.iter().map(|s| decimate(fig.time_s, s.values, MAX_POINTS_PER_SERIES)).collect();
            let y_range = padded_range(p.series.iter().flat_map(|s| finite(s.values)), 0.06);
            PreparedPanel { curves, y_range }
        })
        .collect();

    // One y-label area width for all panels, so the plot boxes line up.
    let max_tick_chars =
        prepared.iter().map(|pp| TickFormat::new(pp.y_range, Y_LABELS).max_label_chars(pp.y_range)).max().unwrap_or(4);
    let y_area = (max_tick_chars as f64 * char_px(TICK_FONT)).ceil() as u32 + (14 + 30) * S;

    let n_panels = fig.panels.len() as u32;
    let title_h = if fig.title.is_empty() { 0 } else { FIG_TITLE_H };
    let height = title_h + n_panels * PANEL_H + X_DESC_EXTRA_H;

    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (WIDTH, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let body = if fig.title.is_empty() {
            root.clone()
        } else {
            let (top, rest) = root.split_vertically(title_h);
            let style =
                TextStyle::from(("sans-serif", FIG_TITLE_FONT).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
            top.draw(&Text::new(fig.title.to_owned(), ((WIDTH / 2) as i32, (title_h / 2) as i32), style))
                .map_err(draw_err)?;
            rest
        };

        let mut breaks: Vec<u32> = (1..n_panels).map(|i| i * PANEL_H).collect();
        breaks.dedup();
        let areas = body.split_by_breakpoints(Vec::<u32>::new(), breaks);
        for (i, ((panel, pp), area)) in fig.panels.iter().zip(&prepared).zip(areas).enumerate() {
            let bottom = i + 1 == fig.panels.len();
            draw_panel(&area, panel, pp, x_range, &x_fmt, y_area, bottom)?;
        }
        root.present().map_err(draw_err)?;
    }
    Ok(polish_svg(&buf, WIDTH / S, height / S))
}

/// Post-processes plotters' output: sets the displayed size on the root
/// element (the `viewBox` keeps the canvas size), drops repeated consecutive
/// points of polylines (zero-length segments render as spurs with miter
/// joins) and gives polylines round joins.
fn polish_svg(svg: &str, width: u32, height: u32) -> String {
    let mut out = String::with_capacity(svg.len());
    let mut rest = svg;
    let root = rest.find("<svg ").and_then(|i| rest[i..].find(" viewBox=").map(|j| (i, i + j)));
    if let Some((i, k)) = root {
        out.push_str(&rest[..i]);
        let _ = write!(out, "<svg width=\"{width}\" height=\"{height}\"");
        rest = &rest[k..];
    }
    while let Some(i) = rest.find("<polyline ") {
        let (head, tail) = rest.split_at(i + "<polyline ".len());
        out.push_str(head);
        out.push_str("stroke-linejoin=\"round\" ");
        rest = tail;
        let Some(p) = rest.find("points=\"") else { break };
        let Some(q) = rest[p + 8..].find('"') else { break };
        out.push_str(&rest[..p + 8]);
        let mut last = "";
        let mut first = true;
        for pt in rest[p + 8..p + 8 + q].split_whitespace() {
            if pt != last {
                if !first {
                    out.push(' ');
                }
                out.push_str(pt);
                last = pt;
                first = false;
            }
        }
        rest = &rest[p + 8 + q..];
    }
    out.push_str(rest);
    out
}

struct PreparedPanel {
    /// Per series: finite runs of decimated `(t, y)` points.
    curves: Vec<Vec<Vec<(f64, f64)>>>,
    y_range: (f64, f64),
}

/// Visual role of a series, chosen from its label.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    Desired,
    Proposed,
    NoPrediction,
    Other(usize),
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 150, 0),
    RGBColor(230, 120, 0),
    RGBColor(130, 0, 170),
    RGBColor(0, 150, 150),
    RGBColor(140, 80, 20),
    RGBColor(200, 0, 160),
    RGBColor(120, 120, 0),
    RGBColor(100, 100, 100),
];

fn role_of(label: &str, next_other: &mut usize) -> Role {
    let norm: String = label.to_lowercase().replace(['-', '_'], " ").split_whitespace().collect::<Vec<_>>().join(" ");
    if norm.contains("no prediction") || norm.contains("without prediction") {
        Role::NoPrediction
    } else if norm.contains("desired") || norm.contains("reference") {
        Role::Desired
    } else if norm.contains("proposed") {
        Role::Proposed
    } else {
        let r = Role::Other(*next_other % PALETTE.len());
        *next_other += 1;
        r
    }
}

impl Role {
    fn style(self) -> ShapeStyle {
        match self {
            Role::Desired => BLACK.stroke_width(LINE_W),
            Role::Proposed => RGBColor(0, 60, 220).stroke_width(LINE_W),
            Role::NoPrediction => RGBColor(220, 20, 20).stroke_width(LINE_W),
            Role::Other(i) => PALETTE[i].stroke_width(LINE_W),
        }
    }
    fn dashed(self) -> bool {
        self == Role::Desired
    }
}

fn draw_panel(
    area: &DrawingArea<Backend<'_>, plotters::coord::Shift>,
    panel: &Panel,
    pp: &PreparedPanel,
    x_range: (f64, f64),
    x_fmt: &TickFormat,
    y_area: u32,
    bottom: bool,
) -> Result<(), FigureError> {
    let (area_w, area_h) = area.dim_in_pixel();
    let x_area = if bottom { X_TICKS_H + X_DESC_EXTRA_H } else { X_TICKS_H };
    let plot_w = area_w.saturating_sub(y_area + MARGIN_LEFT + MARGIN_RIGHT).max(1);
    let plot_h = area_h.saturating_sub(CAPTION_H + MARGIN_TOP + x_area + MARGIN_BOTTOM).max(1);

    // Caption, centred over the plot box.
    let (cap, rest) = area.split_vertically(CAPTION_H);
    let cap_style = TextStyle::from(("sans-serif", CAPTION_FONT).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    let cap_x = (MARGIN_LEFT + y_area + plot_w / 2) as i32;
    cap.draw(&Text::new(panel.title.to_owned(), (cap_x, (CAPTION_H / 2 + 2) as i32), cap_style)).map_err(draw_err)?;

    // Styles and legend placement (which may stretch the y-range).
    let mut next_other = 0;
    let roles: Vec<Role> = panel.series.iter().map(|s| role_of(s.label, &mut next_other)).collect();
    let legend_font = TextStyle::from(("sans-serif", LEGEND_FONT).into_font());
    let labels: Vec<&str> = panel.series.iter().map(|s| s.label).collect();
    let (legend_pos, y_range) = if labels.is_empty() {
        (None, pp.y_range)
    } else {
        let (lw, lh) = legend_size(&labels, &legend_font)?;
        let (pos, y) = place_legend(&pp.curves, x_range, pp.y_range, (plot_w, plot_h), (lw, lh));
        (Some(pos), y)
    };
    let y_fmt = TickFormat::new(y_range, Y_LABELS);

    let mut chart = ChartBuilder::on(&rest)
        .margin_top(MARGIN_TOP)
        .margin_right(MARGIN_RIGHT)
        .margin_left(MARGIN_LEFT)
        .margin_bottom(MARGIN_BOTTOM)
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
        .map_err(draw_err)?;

    let tick_style = TextStyle::from(("sans-serif", TICK_FONT).into_font());
    let desc_style = TextStyle::from(("sans-serif", DESC_FONT).into_font());
    let xf = |v: &f64| x_fmt.format(*v);
    let yf = |v: &f64| y_fmt.format(*v);
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(X_LABELS)
        .y_labels(Y_LABELS)
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .bold_line_style(GRID.stroke_width(THIN_W))
        .light_line_style(TRANSPARENT)
        .axis_style(BLACK.stroke_width(THIN_W))
        .set_all_tick_mark_size(5 * S)
        .label_style(tick_style)
        .axis_desc_style(desc_style)
        .y_desc(panel.y_label);
    if bottom {
        mesh.x_desc("t (s)");
    }
    mesh.draw().map_err(draw_err)?;

    // Close the box: plotters draws the left and bottom axes; add top and right.
    chart
        .plotting_area()
        .draw(&PathElement::new(
            vec![(x_range.0, y_range.1), (x_range.1, y_range.1), (x_range.1, y_range.0)],
            BLACK.stroke_width(THIN_W),
        ))
        .map_err(draw_err)?;

    // Curves in caller order; dashed ("desired") curves are painted last so
    // they stay visible when another curve tracks them exactly. Their legend
    // entry is still registered in caller order (with an empty series).
    for ((s, role), runs) in panel.series.iter().zip(&roles).zip(&pp.curves) {
        let style = role.style();
        if role.dashed() {
            chart
                .draw_series(LineSeries::new(std::iter::empty::<(f64, f64)>(), style))
                .map_err(draw_err)?
                .label(s.label)
                .legend(move |(x, y)| DashedPathElement::new(vec![(x, y), (x + GLYPH_LEN, y)], 6 * S, 4 * S, style));
            continue;
        }
        for (k, run) in runs.iter().enumerate() {
            let anno = chart.draw_series(LineSeries::new(run.iter().copied(), style)).map_err(draw_err)?;
            if k == 0 {
                anno.label(s.label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + GLYPH_LEN, y)], style));
            }
        }
        if runs.is_empty() {
            chart
                .draw_series(LineSeries::new(std::iter::empty::<(f64, f64)>(), style))
                .map_err(draw_err)?
                .label(s.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + GLYPH_LEN, y)], style));
        }
    }
    for (role, runs) in roles.iter().zip(&pp.curves) {
        if role.dashed() {
            for run in runs {
                chart
                    .draw_series(DashedLineSeries::new(run.iter().copied(), DASH, GAP, role.style()))
                    .map_err(draw_err)?;
            }
        }
    }

    if let Some(pos) = legend_pos {
        chart
            .configure_series_labels()
            .position(pos)
            .margin(LEGEND_MARGIN)
            .legend_area_size(LEGEND_GLYPH)
            .label_font(legend_font)
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(120, 120, 120))
            .draw()
            .map_err(draw_err)?;
    }
    Ok(())
}

/// Legend box size in pixels, computed the way plotters lays it out.
fn legend_size(labels: &[&str], font: &TextStyle) -> Result<(u32, u32), FigureError> {
    let mut text = MultiLineText::<_, &str>::new((0, 0), font);
    for l in labels {
        text.push_line(*l);
    }
    let (w, h) = text.estimate_dimension().map_err(draw_err)?;
    let w = w.max(0) as u32 + LEGEND_GLYPH + 2 * LEGEND_MARGIN;
    let h = h.max(0) as u32 + 2 * LEGEND_MARGIN;
    Ok((w, h))
}

/// Picks the plot corner whose legend box covers no data, or, failing that,
/// the corner needing the least extra y-headroom, and returns the y-range
/// stretched so the data clear the legend there.
fn place_legend(
    curves: &[Vec<Vec<(f64, f64)>>],
    x_range: (f64, f64),
    y_range: (f64, f64),
    plot: (u32, u32),
    legend: (u32, u32),
) -> (SeriesLabelPosition, (f64, f64)) {
    let (pw, ph) = (plot.0 as f64, plot.1 as f64);
    let (lw, lh) = (legend.0 as f64, legend.1 as f64);
    let inset = LEGEND_INSET as f64;
    // Fraction of the plot height taken by the legend plus a little air.
    let f = ((lh + inset + 6.0) / ph).min(0.8);
    let span_x = x_range.1 - x_range.0;
    let span_y = y_range.1 - y_range.0;
    let norm = |(t, y): (f64, f64)| ((t - x_range.0) / span_x, (y - y_range.0) / span_y);

    // Normalised x-spans of a left and a right legend.
    let left = (inset / pw, (inset + lw + 4.0) / pw);
    let right = (1.0 - (inset + lw + 4.0) / pw, 1.0 - inset / pw);
    // (min, max) of normalised y over the curves inside an x-span.
    let extent = |span: (f64, f64)| -> Option<(f64, f64)> {
        let mut acc: Option<(f64, f64)> = None;
        let mut add = |v: f64| {
            acc = Some(match acc {
                None => (v, v),
                Some((a, b)) => (a.min(v), b.max(v)),
            });
        };
        for run in curves.iter().flatten() {
            let pts: Vec<(f64, f64)> = run.iter().map(|&p| norm(p)).collect();
            if pts.len() == 1 && pts[0].0 >= span.0 && pts[0].0 <= span.1 {
                add(pts[0].1);
            }
            for w in pts.windows(2) {
                let ((u0, v0), (u1, v1)) = (w[0], w[1]);
                let (ua, ub) = (u0.min(u1), u0.max(u1));
                if ub < span.0 || ua > span.1 {
                    continue;
                }
                let at = |u: f64| {
                    if (u1 - u0).abs() < f64::EPSILON {
                        v0.max(v1)
                    } else {
                        v0 + (v1 - v0) * (u - u0) / (u1 - u0)
                    }
                };
                let ca = ua.max(span.0);
                let cb = ub.min(span.1);
                if (u1 - u0).abs() < f64::EPSILON {
                    add(v0);
                    add(v1);
                } else {
                    add(at(ca));
                    add(at(cb));
                }
            }
        }
        acc
    };
    let (el, er) = (extent(left), extent(right));

    // Stretch factor k >= 1 of the y-span needed for each corner.
    let upper = |e: Option<(f64, f64)>| e.map_or(1.0, |(_, hi)| (hi / (1.0 - f)).max(1.0));
    let lower = |e: Option<(f64, f64)>| e.map_or(1.0, |(lo, _)| ((1.0 - lo) / (1.0 - f)).max(1.0));
    let candidates = [
        (SeriesLabelPosition::UpperRight, upper(er), true),
        (SeriesLabelPosition::UpperLeft, upper(el), true),
        (SeriesLabelPosition::LowerRight, lower(er), false),
        (SeriesLabelPosition::LowerLeft, lower(el), false),
    ];
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate() {
        if c.1 < candidates[best].1 - 1e-9 {
            best = i;
        }
    }
    let (pos, k, up) = candidates[best].clone();
    let new_range = if k <= 1.0 {
        y_range
    } else if up {
        (y_range.0, y_range.0 + span_y * k)
    } else {
        (y_range.1 - span_y * k, y_range.1)
    };
    (pos, new_range)
}

// ---------------------------------------------------------------------------
// Data helpers.

/// Largest magnitude plotted; larger values are skipped like NaN so that axis
/// spans stay finite.
const LIMIT: f64 = 1e300;

/// Whether a sample is drawn (finite and within [`LIMIT`]).
fn usable(x: f64) -> bool {
    x.abs() <= LIMIT
}

fn finite(v: &[f64]) -> impl Iterator<Item = f64> + '_ {
    v.iter().copied().filter(|&x| usable(x))
}

/// `(min, max)` of the values widened by `margin` of the span on each side;
/// an empty input gives `(0, 1)` and a constant one a band around the value.
fn padded_range(values: impl Iterator<Item = f64>, margin: f64) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    let scale = lo.abs().max(hi.abs());
    if span <= scale * 1e-9 {
        let half = if scale > 0.0 { scale * 0.1 } else { 1.0 };
        return (lo - half, hi + half);
    }
    let (a, b) = (lo - span * margin, hi + span * margin);
    if a.is_finite() && b.is_finite() {
        (a, b)
    } else {
        (lo, hi)
    }
}

/// Splits `(t[i], y[i])` into runs of finite points and decimates each run by
/// keeping the first and last point and, per bucket of consecutive samples,
/// the minimum and maximum (in index order), so that at most about
/// `max_points` points remain in total and narrow spikes are kept.
fn decimate(t: &[f64], y: &[f64], max_points: usize) -> Vec<Vec<(f64, f64)>> {
    let n = t.len().min(y.len());
    let buckets = (max_points / 2).max(1);
    let bucket_len = if n > max_points { n.div_ceil(buckets) } else { 1 };
    let ok = |i: usize| usable(t[i]) && usable(y[i]);

    let mut runs = Vec::new();
    let mut i = 0;
    while i < n {
        if !ok(i) {
            i += 1;
            continue;
        }
        let start = i;
        while i < n && ok(i) {
            i += 1;
        }
        let end = i; // run is start..end
        let mut run: Vec<(f64, f64)> = Vec::new();
        if bucket_len == 1 {
            run.extend((start..end).map(|k| (t[k], y[k])));
        } else {
            let mut idx: Vec<usize> = vec![start];
            let mut b = start;
            while b < end {
                let e = (b + bucket_len).min(end);
                let (mut imin, mut imax) = (b, b);
                for k in b..e {
                    if y[k] < y[imin] {
                        imin = k;
                    }
                    if y[k] > y[imax] {
                        imax = k;
                    }
                }
                let (a, c) = (imin.min(imax), imin.max(imax));
                idx.push(a);
                idx.push(c);
                b = e;
            }
            idx.push(end - 1);
            idx.dedup();
            run.extend(idx.into_iter().map(|k| (t[k], y[k])));
        }
        runs.push(run);
    }
    runs
}

// ---------------------------------------------------------------------------
// Tick labels.

/// Tick-label formatting with one number of decimals for a whole axis,
/// derived from the 1-2-5 tick step plotters uses for the same range.
struct TickFormat {
    decimals: usize,
    scientific: bool,
}

impl TickFormat {
    fn new(range: (f64, f64), max_ticks: usize) -> Self {
        let step = tick_step(range, max_ticks);
        let mag = range.0.abs().max(range.1.abs());
        let decimals = (-(step.log10() + 1e-9).floor()).max(0.0) as usize;
        let scientific = mag >= 1e5 || decimals > 5;
        Self { decimals, scientific }
    }

    fn format(&self, v: f64) -> String {
        if self.scientific {
            let mut s = String::new();
            let _ = write!(s, "{v:.2e}");
            return s;
        }
        let s = format!("{:.*}", self.decimals, v);
        // Avoid "-0.0".
        if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
            s[1..].to_owned()
        } else {
            s
        }
    }

    fn max_label_chars(&self, range: (f64, f64)) -> usize {
        self.format(range.0)
            .len()
            .max(self.format(range.1).len())
            .max(self.format(-range.0.abs().max(range.1.abs())).len())
    }
}

/// Smallest step of the form {1, 2, 5} x 10^k giving at most `max_ticks`
/// ticks in `range`.
fn tick_step(range: (f64, f64), max_ticks: usize) -> f64 {
    let span = (range.1 - range.0).abs();
    if span.is_nan() || span <= 0.0 || span.is_infinite() {
        return 1.0;
    }
    let max_ticks = max_ticks.max(2) as f64;
    let mut p = 10f64.powf((span / max_ticks).log10().floor() - 1.0);
    loop {
        for m in [1.0, 2.0, 5.0] {
            let step = m * p;
            let count = (range.1 / step).floor() - (range.0 / step).ceil() + 1.0;
            if count <= max_ticks {
                return step;
            }
        }
        p *= 10.0;
    }
}

/// Approximate advance of one character of the naive font estimate, in px.
fn char_px(size: f64) -> f64 {
    size / 1.24 / 1.24 * 0.7
}

fn with_desired<'a>(labels: &[&'a str], desired: Option<&'a [f64]>, data: &'a [Vec<f64>]) -> Vec<Series<'a>> {
    let mut series: Vec<Series> = desired.map(|d| Series { label: "desired", values: d }).into_iter().collect();
    series.extend(labels.iter().zip(data).map(|(label, values)| Series { label, values }));
    series
}

/// The paper's Fig. 3 layout for a simulation: (a) xm, (b) exm, (c) xs, (d) exs, with the
/// desired (target) trajectory and every scheme that ran, and (e) the channel's delay
/// profile per direction, titled with the time it is read at.
pub fn write_simulation(
    path: &Path,
    sim: &common::sim::Simulation,
    title: &str,
    convention: common::delay::DelayConvention,
) -> Result<(), FigureError> {
    let Some(first) = sim.runs.first() else { return Err(FigureError::NoPanels) };
    let time_s: Vec<f64> = first.rows.iter().map(|r| r.t_ns as f64 * 1e-9).collect();
    let desired_xm: Vec<f64> = sim.target.iter().map(|p| p.xm).collect();
    let desired_xs: Vec<f64> = sim.target.iter().map(|p| p.xs).collect();
    let column = |f: fn(&common::sim::Row) -> f64| -> Vec<Vec<f64>> {
        sim.runs.iter().map(|r| r.rows.iter().map(f).collect()).collect()
    };
    let (xm, exm, xs, exs) = (column(|r| r.master.x), column(|r| r.exm()), column(|r| r.slave.x), column(|r| r.exs()));
    let labels: Vec<&str> = sim.runs.iter().map(|r| r.scheme.name()).collect();
    let delays = [
        first.rows.iter().map(|r| r.delay_m2s_s).collect::<Vec<f64>>(),
        first.rows.iter().map(|r| r.delay_s2m_s).collect(),
    ];
    let delay_title = match convention {
        common::delay::DelayConvention::Arrival => {
            "(e) channel delay T(t), t the arrival time: what arrives at t left at t - T(t)"
        }
        common::delay::DelayConvention::Departure => {
            "(e) channel delay T(t), t the departure time: what leaves at t arrives at t + T(t)"
        }
    };
    let fig = Figure {
        title,
        time_s: &time_s,
        panels: vec![
            Panel { title: "(a) xm(t)", y_label: "xm (rad)", series: with_desired(&labels, Some(&desired_xm), &xm) },
            Panel { title: "(b) exm(t) = xm - xm_r", y_label: "exm (rad)", series: with_desired(&labels, None, &exm) },
            Panel { title: "(c) xs(t)", y_label: "xs (rad)", series: with_desired(&labels, Some(&desired_xs), &xs) },
            Panel { title: "(d) exs(t) = xs - xs_r", y_label: "exs (rad)", series: with_desired(&labels, None, &exs) },
            Panel {
                title: delay_title,
                y_label: "T (s)",
                series: vec![
                    Series { label: "master to slave", values: &delays[0] },
                    Series { label: "slave to master", values: &delays[1] },
                ],
            },
        ],
    };
    write_svg(path, &fig)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("figure_test_{}_{name}.svg", std::process::id()))
    }

    /// Removes a test output unless `FIGURE_KEEP` is set (to look at it).
    fn cleanup(path: &Path) {
        if std::env::var_os("FIGURE_KEEP").is_none() {
            let _ = std::fs::remove_file(path);
        }
    }

    /// The trimmed contents of all `<text>` elements.
    fn text_contents(svg: &str) -> Vec<String> {
        let mut out = Vec::new();
        let mut rest = svg;
        while let Some(i) = rest.find("<text") {
            let after = &rest[i..];
            let open_end = after.find('>').expect("unterminated <text");
            let close = after.find("</text>").expect("unclosed <text>");
            out.push(after[open_end + 1..close].trim().to_owned());
            rest = &after[close..];
        }
        out
    }

    fn synthetic(n: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        let desired: Vec<f64> = t.iter().map(|&t| 0.1 * (2.0 * t).sin()).collect();
        let proposed: Vec<f64> = t.iter().map(|&t| 0.1 * (2.0 * t - 0.05).sin()).collect();
        let mut nopred: Vec<f64> = t.iter().map(|&t| 0.11 * (2.0 * t - 0.4).sin()).collect();
        nopred[12_345] = 0.3; // a one-sample spike that decimation must keep
        let e_prop: Vec<f64> = desired.iter().zip(&proposed).map(|(a, b)| a - b).collect();
        let e_nop: Vec<f64> = desired.iter().zip(&nopred).map(|(a, b)| a - b).collect();
        (t, vec![desired, proposed, nopred, e_prop, e_nop])
    }

    fn fig3<'a>(t: &'a [f64], s: &'a [Vec<f64>]) -> Figure<'a> {
        let ser = |label, i: usize| Series { label, values: &s[i] };
        Figure {
            title: "Fig. 3: Tracking with 200 ms delay",
            time_s: t,
            panels: vec![
                Panel {
                    title: "(a) xm(t)",
                    y_label: "xm (m)",
                    series: vec![ser("desired", 0), ser("proposed", 1), ser("no prediction", 2)],
                },
                Panel {
                    title: "(b) exm(t)",
                    y_label: "exm (m)",
                    series: vec![ser("proposed", 3), ser("no-prediction", 4)],
                },
                Panel {
                    title: "(c) xs(t)",
                    y_label: "xs (m)",
                    series: vec![ser("desired", 0), ser("proposed", 1), ser("no prediction", 2)],
                },
                Panel {
                    title: "(d) exs(t)",
                    y_label: "exs (m)",
                    series: vec![ser("proposed", 3), ser("no-prediction", 4)],
                },
            ],
        }
    }

    #[test]
    fn writes_valid_small_svg() {
        let (t, s) = synthetic(20_001);
        let fig = fig3(&t, &s);
        let path = tmp("fig3");
        write_svg(&path, &fig).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        let size = svg.len();
        assert!(size < 1_500_000, "SVG is {size} bytes");
        let head = svg.trim_start();
        assert!(head.starts_with("<svg") || head.starts_with("<?xml"));
        assert!(head.contains("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("xmlns=\"http://www.w3.org/2000/svg\""));
        let texts = text_contents(&svg);
        for text in [
            "Fig. 3: Tracking with 200 ms delay",
            "(a) xm(t)",
            "(b) exm(t)",
            "(c) xs(t)",
            "(d) exs(t)",
            "xm (m)",
            "exs (m)",
            "t (s)",
            "desired",
            "proposed",
            "no prediction",
            "no-prediction",
        ] {
            assert!(texts.iter().any(|t| t == text), "missing {text:?}");
        }
        // Panel (a) lists three legend entries, (b) two.
        assert_eq!(texts.iter().filter(|t| *t == "desired").count(), 2);
        assert_eq!(texts.iter().filter(|t| *t == "no-prediction").count(), 2);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        // Styles by label: black, blue and red strokes are present.
        assert!(svg.contains("stroke=\"#000000\""));
        assert!(svg.contains("stroke=\"#003CDC\""));
        assert!(svg.contains("stroke=\"#DC1414\""));
        // Opening and closing tags balance for the elements we emit.
        assert_eq!(svg.matches("<text").count(), svg.matches("</text>").count());
        cleanup(&path);
    }

    #[test]
    fn mismatched_length_is_error() {
        let t = [0.0, 1.0, 2.0];
        let v = [1.0, 2.0];
        let fig = Figure {
            title: "bad",
            time_s: &t,
            panels: vec![Panel { title: "(a)", y_label: "y", series: vec![Series { label: "proposed", values: &v }] }],
        };
        let path = tmp("mismatch");
        let err = write_svg(&path, &fig).unwrap_err();
        assert!(matches!(err, FigureError::LengthMismatch { expected: 3, actual: 2, .. }));
        assert!(!path.exists());
    }

    #[test]
    fn no_panels_is_error() {
        let fig = Figure { title: "", time_s: &[], panels: vec![] };
        assert!(matches!(render_svg(&fig), Err(FigureError::NoPanels)));
    }

    #[test]
    fn nan_constant_and_empty_do_not_panic() {
        let t: Vec<f64> = (0..5000).map(|i| i as f64 * 0.01).collect();
        let nan = vec![f64::NAN; t.len()];
        let flat = vec![2.5; t.len()];
        let zero = vec![0.0; t.len()];
        let mut gappy: Vec<f64> = t.iter().map(|x| x.cos()).collect();
        for v in gappy.iter_mut().skip(1000).take(500) {
            *v = f64::NAN;
        }
        gappy[3000] = f64::INFINITY;
        let fig = Figure {
            title: "edge cases",
            time_s: &t,
            panels: vec![
                Panel {
                    title: "(a) all missing",
                    y_label: "y",
                    series: vec![Series { label: "desired", values: &nan }],
                },
                Panel {
                    title: "(b) constant",
                    y_label: "y",
                    series: vec![Series { label: "proposed", values: &flat }, Series { label: "zero", values: &zero }],
                },
                Panel {
                    title: "(c) gaps",
                    y_label: "y",
                    series: vec![Series { label: "no prediction", values: &gappy }],
                },
                Panel { title: "(d) no series", y_label: "y", series: vec![] },
            ],
        };
        let path = tmp("edge");
        write_svg(&path, &fig).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.contains("(b) constant") && !svg.contains("NaN"));
        cleanup(&path);

        // Empty time axis and a constant time axis.
        for time in [vec![], vec![3.0; 4]] {
            let v = vec![1.0; time.len()];
            let fig = Figure {
                title: "",
                time_s: &time,
                panels: vec![Panel {
                    title: "(a)",
                    y_label: "y",
                    series: vec![Series { label: "desired", values: &v }],
                }],
            };
            let svg = render_svg(&fig).unwrap();
            assert!(svg.contains("</svg>") && !svg.contains("NaN"));
        }
    }

    #[test]
    fn extreme_magnitudes_do_not_panic() {
        let t = [0.0, 1.0, 2.0, 3.0];
        for v in [
            [1e308, -1e308, 0.0, 1.0],
            [1e-300, 2e-300, 3e-300, 1e-300],
            [f64::MAX, f64::MAX, f64::MAX, f64::MAX],
            [1e9, 1e9 + 1e-6, 1e9, 1e9],
        ] {
            let fig = Figure {
                title: "extreme",
                time_s: &t,
                panels: vec![Panel {
                    title: "(a)",
                    y_label: "y",
                    series: vec![Series { label: "proposed", values: &v }],
                }],
            };
            let svg = render_svg(&fig).unwrap();
            assert!(svg.ends_with("</svg>\n") || svg.ends_with("</svg>"));
        }
    }

    #[test]
    fn decimation_bounds_points_and_keeps_spikes() {
        let n = 20_001;
        let t: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let mut y: Vec<f64> = t.iter().map(|x| (x * 0.01).sin()).collect();
        y[7777] = 50.0;
        y[15_000] = -50.0;
        let runs = decimate(&t, &y, MAX_POINTS_PER_SERIES);
        assert_eq!(runs.len(), 1);
        let run = &runs[0];
        assert!(run.len() <= MAX_POINTS_PER_SERIES + 2, "{}", run.len());
        assert!(run.contains(&(7777.0, 50.0)) && run.contains(&(15_000.0, -50.0)));
        assert_eq!(run.first(), Some(&(0.0, y[0])));
        assert_eq!(run.last(), Some(&(20_000.0, y[20_000])));
        assert!(run.windows(2).all(|w| w[0].0 < w[1].0));
        // Short series are kept whole; NaN splits runs.
        let short = decimate(&[0.0, 1.0, 2.0, 3.0], &[1.0, f64::NAN, 2.0, 3.0], 2000);
        assert_eq!(short, vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]);
    }

    #[test]
    fn ranges_and_ticks() {
        assert_eq!(padded_range([].into_iter(), 0.05), (0.0, 1.0));
        let (a, b) = padded_range([2.0, 2.0].into_iter(), 0.05);
        assert!(a < 2.0 && b > 2.0);
        let (a, b) = padded_range([0.0].into_iter(), 0.05);
        assert!(a < 0.0 && b > 0.0);
        assert_eq!(tick_step((0.0, 20.0), 11), 2.0);
        assert_eq!(tick_step((-1.0, 1.0), 6), 0.5);
        let f = TickFormat::new((-0.012, 0.012), 6);
        assert_eq!(f.format(0.005), "0.005");
        assert_eq!(f.format(-0.0), "0.000");
        assert_eq!(TickFormat::new((0.0, 20.0), 11).format(4.0), "4");
    }
}
