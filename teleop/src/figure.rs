//! Multi-panel time-series figures written as SVG (e.g. "Fig. 3" of a
//! teleoperation/control paper: (a) `xm(t)`, (b) `exm(t)`, (c) `xs(t)`,
//! (d) `exs(t)`), drawn with `plotters`' SVG backend, which lays out the title,
//! the captions, the mesh, the tick labels and the legend box.
//!
//! Panels are stacked vertically and share the time axis. Every panel gets
//! its own y-range (non-finite samples are skipped), a light grid, a frame and
//! a legend placed where it hides the least data ([`legend`]). Series whose label names a
//! role of the paper get a fixed style: `desired` / `reference` is black and
//! dashed, `proposed` (not `proposed-passive`) is solid blue, `no prediction` /
//! `no-prediction` is red;
//! any other label takes the next colour of a palette.
//!
//! Long series are decimated (min/max per bucket, so spikes survive; [`data`]) to at most
//! [`MAX_POINTS_PER_SERIES`] points each, so a file's size does not grow with the run's
//! length. Text is written as SVG `<text>` elements with
//! `font-family="sans-serif"`; no font file is read when the figure is made.

mod data;
pub(crate) mod legend;
mod paper;
mod svg;

pub use paper::{write_runs, write_simulation};

use std::path::{Path, PathBuf};

use data::{decimate, finite, padded_range};
use legend::Role;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::element::{DashedPathElement, IntoDynElement, PathElement};
use plotters::prelude::{
    Cartesian2d, ChartBuilder, ChartContext, Color, DashedLineSeries, DrawingArea, IntoDrawingArea, IntoFont,
    LineSeries, RGBColor, SVGBackend, SeriesLabelPosition, TextStyle, BLACK, TRANSPARENT, WHITE,
};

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

// Layout. The SVG canvas is drawn at `S` times the displayed size (plotters rounds
// coordinates to whole canvas pixels; this halves the staircase) and the root
// `width`/`height` are set to the displayed size. Plotters writes font-size = size / 1.24.
const S: u32 = 2;
const WIDTH: u32 = 1000 * S;
const FIG_TITLE_FONT: u32 = 24;
const CAPTION_H: u32 = 28 * S;
const PANEL_H: u32 = 250 * S;
const X_TICKS_H: u32 = 30 * S;
const X_DESC_EXTRA_H: u32 = 26 * S;
/// Room for the y tick labels (plotters' own format) and the axis description.
const Y_AREA: u32 = 96 * S;
const MARGIN: u32 = 6 * S;
const MARGIN_RIGHT: u32 = 24 * S;
const LEGEND_MARGIN: u32 = 8 * S;
const LEGEND_GLYPH: u32 = 34 * S;
/// Inset plotters itself uses for a legend in a corner (not scaled).
const LEGEND_INSET: f64 = 5.0;
const GLYPH_LEN: i32 = (LEGEND_GLYPH - 8 * S) as i32;
const LINE_W: u32 = 2 * S;
const THIN_W: u32 = S;

/// A sans-serif text style of `size` displayed pixels.
fn font(size: u32) -> TextStyle<'static> {
    TextStyle::from(("sans-serif", (size * S) as f64).into_font())
}

/// A plotters error as a [`FigureError::Draw`].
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
        if let Some(s) = p.series.iter().find(|s| s.values.len() != n) {
            return Err(FigureError::LengthMismatch {
                panel: p.title.to_owned(),
                series: s.label.to_owned(),
                expected: n,
                actual: s.values.len(),
            });
        }
    }
    let x_range = padded_range(finite(fig.time_s), 0.0);
    let title_h = if fig.title.is_empty() { 0 } else { (FIG_TITLE_FONT + 20) * S };
    let n_panels = fig.panels.len() as u32;
    let height = title_h + n_panels * PANEL_H + X_DESC_EXTRA_H;
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (WIDTH, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let body = if fig.title.is_empty() {
            root.clone()
        } else {
            root.titled(fig.title, font(FIG_TITLE_FONT)).map_err(draw_err)?
        };
        let breaks: Vec<u32> = (1..n_panels).map(|i| i * PANEL_H).collect();
        let areas = body.split_by_breakpoints(Vec::<u32>::new(), breaks);
        for (i, (panel, area)) in fig.panels.iter().zip(areas).enumerate() {
            draw_panel(&area, panel, fig.time_s, x_range, i + 1 == fig.panels.len())?;
        }
        root.present().map_err(draw_err)?;
    }
    Ok(svg::polish(&buf, WIDTH / S, height / S))
}

/// The chart of one panel: its drawing area with linear time and value axes.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws one panel in `area`: caption, mesh, frame, curves and legend; the time axis
/// is described only on the `bottom` panel.
fn draw_panel(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    panel: &Panel,
    time_s: &[f64],
    x_range: (f64, f64),
    bottom: bool,
) -> Result<(), FigureError> {
    let layout = PanelLayout::new(area, panel, time_s, x_range, bottom)?;
    let y_range = layout.y_range;
    let mut chart = ChartBuilder::on(area)
        .caption(panel.title, font(19))
        .margin(MARGIN)
        .margin_right(MARGIN_RIGHT)
        .x_label_area_size(layout.x_area)
        .y_label_area_size(Y_AREA)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
        .map_err(draw_err)?;
    draw_mesh(&mut chart, panel.y_label, x_range, y_range, bottom)?;
    draw_curves(&mut chart, panel, &layout)?;
    if let Some(pos) = layout.legend_pos {
        chart
            .configure_series_labels()
            .position(pos)
            .margin(LEGEND_MARGIN)
            .legend_area_size(LEGEND_GLYPH)
            .label_font(font(16))
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(120, 120, 120))
            .draw()
            .map_err(draw_err)?;
    }
    Ok(())
}

/// What a panel draws and where: its decimated curves, each series' role, the y-range
/// (stretched to make room for the legend) and the legend's corner (none without
/// series).
struct PanelLayout {
    curves: Vec<Vec<Vec<(f64, f64)>>>,
    roles: Vec<Role>,
    y_range: (f64, f64),
    legend_pos: Option<SeriesLabelPosition>,
    /// Height of the x label area: tick labels, and the description on the bottom panel.
    x_area: u32,
}

impl PanelLayout {
    /// Decimates the series, picks their styles and places the legend in `area`.
    fn new(
        area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
        panel: &Panel,
        time_s: &[f64],
        x_range: (f64, f64),
        bottom: bool,
    ) -> Result<Self, FigureError> {
        let curves: Vec<Vec<Vec<(f64, f64)>>> =
            panel.series.iter().map(|s| decimate(time_s, s.values, MAX_POINTS_PER_SERIES)).collect();
        let y_range = padded_range(panel.series.iter().flat_map(|s| finite(s.values)), 0.06);
        let (area_w, area_h) = area.dim_in_pixel();
        let x_area = if bottom { X_TICKS_H + X_DESC_EXTRA_H } else { X_TICKS_H };
        let plot_w = area_w.saturating_sub(Y_AREA + MARGIN + MARGIN_RIGHT).max(1);
        let plot_h = area_h.saturating_sub(CAPTION_H + 2 * MARGIN + x_area).max(1);
        let mut next_other = 0;
        let roles: Vec<Role> = panel.series.iter().map(|s| Role::of(s.label, &mut next_other)).collect();
        let labels: Vec<&str> = panel.series.iter().map(|s| s.label).collect();
        let (legend_pos, y_range) = if labels.is_empty() {
            (None, y_range)
        } else {
            let size = legend::size(&labels, &font(16), LEGEND_GLYPH, LEGEND_MARGIN)
                .map_err(|e| FigureError::Draw(e.to_string()))?;
            let (pos, y) = legend::place(&curves, x_range, y_range, (plot_w, plot_h), size, LEGEND_INSET);
            (Some(pos), y)
        };
        Ok(Self { curves, roles, y_range, legend_pos, x_area })
    }
}

/// Draws the mesh (a light grid, the tick labels, the y description and, on the
/// `bottom` panel, the time axis's) and closes the frame on the top and right.
fn draw_mesh(
    chart: &mut Chart<'_, '_>,
    y_label: &str,
    x_range: (f64, f64),
    y_range: (f64, f64),
    bottom: bool,
) -> Result<(), FigureError> {
    // Plotters' own tick format, without the rounding residue of a tick at zero ("-0.0").
    let span = y_range.1 - y_range.0;
    let y_fmt = |v: &f64| RangedCoordf64::format(if v.abs() < 1e-9 * span { &0.0 } else { v });
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(11)
        .y_labels(6)
        .y_label_formatter(&y_fmt)
        .bold_line_style(RGBColor(215, 215, 215).stroke_width(THIN_W))
        .light_line_style(TRANSPARENT)
        .axis_style(BLACK.stroke_width(THIN_W))
        .set_all_tick_mark_size(5 * S)
        .label_style(font(16))
        .axis_desc_style(font(17))
        .y_desc(y_label);
    if bottom {
        mesh.x_desc("t (s)");
    }
    mesh.draw().map_err(draw_err)?;
    // Plotters draws the left and bottom axes; the top and right close the box.
    let frame = vec![(x_range.0, y_range.1), (x_range.1, y_range.1), (x_range.1, y_range.0)];
    chart.plotting_area().draw(&PathElement::new(frame, BLACK.stroke_width(THIN_W))).map_err(draw_err)?;
    Ok(())
}

/// Draws the curves in the panel's order, each registering its legend entry with its
/// first run; dashed ("desired") curves are painted last so they stay visible when
/// another curve tracks them exactly.
fn draw_curves<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>, panel: &Panel, layout: &PanelLayout) -> Result<(), FigureError> {
    for ((s, role), runs) in panel.series.iter().zip(&layout.roles).zip(&layout.curves) {
        let (style, dashed) = (role.style(LINE_W), role.dashed());
        let mut runs = runs.iter().filter(|_| !dashed);
        let first = runs.next().cloned().unwrap_or_default();
        chart.draw_series(LineSeries::new(first, style)).map_err(draw_err)?.label(s.label).legend(move |(x, y)| {
            let glyph = vec![(x, y), (x + GLYPH_LEN, y)];
            if dashed {
                DashedPathElement::new(glyph, 6 * S, 4 * S, style).into_dyn()
            } else {
                PathElement::new(glyph, style).into_dyn()
            }
        });
        for run in runs {
            chart.draw_series(LineSeries::new(run.iter().copied(), style)).map_err(draw_err)?;
        }
    }
    for (role, runs) in layout.roles.iter().zip(&layout.curves).filter(|(r, _)| r.dashed()) {
        for run in runs {
            let series = DashedLineSeries::new(run.iter().copied(), (9 * S) as i32, (5 * S) as i32, role.style(LINE_W));
            chart.draw_series(series).map_err(draw_err)?;
        }
    }
    Ok(())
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
    pub(super) fn text_contents(svg: &str) -> Vec<String> {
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
}
