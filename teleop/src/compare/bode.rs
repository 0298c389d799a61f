//! bode.svg: impedances as a Bode figure (docs/model.md, "Transparency"): the magnitude
//! (dB) in the upper panel and the phase (degrees) in the lower, over one logarithmic
//! frequency axis, one colour per curve in the order given, a dashed curve where asked,
//! and the legend in a column of its own to the right, where it hides no data.
//!
//! It is made for one figure per experiment and condition: every scheme's `Zt` solid,
//! and the environment's `Ze`, which every `Zt` is measured against, dashed; a scheme is
//! transparent where its curve lies on the dashed one. Curves come from impedance
//! estimates or, to draw the figure again, from transparency.csv ([`BodeCurve::of_rows`]).

use anyhow::{anyhow, bail};
use common::output::TransparencyRow;
use plotters::coord::Shift;
use plotters::element::PathElement;
use plotters::prelude::*;
use std::path::Path;

/// The curves' colours, in the order given (compare.svg's schemes' colours).
const COLOURS: [RGBColor; 8] = crate::figure::legend::PALETTE;

/// One frequency of a curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodePoint {
    /// Frequency (Hz); a point at or below 0 is not drawn.
    pub freq_hz: f64,
    /// `20 log10 |Z|` (dB).
    pub magnitude_db: f64,
    /// `arg Z` (degrees).
    pub phase_deg: f64,
}

/// How a curve is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stroke {
    /// A solid line: a scheme's `Zt`.
    Solid,
    /// A dashed line: the `Ze` the others are measured against.
    Dashed,
}

/// One named curve of a Bode figure, its points in increasing frequency. A value that
/// is not finite breaks the curve, and so does a phase step of more than 180 degrees
/// (a wrap) in the phase panel.
#[derive(Debug, Clone, PartialEq)]
pub struct BodeCurve {
    /// Legend text.
    pub name: String,
    /// Solid or dashed.
    pub stroke: Stroke,
    /// The points, in increasing frequency.
    pub points: Vec<BodePoint>,
}

impl BodeCurve {
    /// The curve of the transparency.csv rows of one estimate (one experiment,
    /// condition, scheme and `which`), in file order.
    pub fn of_rows<'a>(name: &str, stroke: Stroke, rows: impl IntoIterator<Item = &'a TransparencyRow>) -> Self {
        let points = rows
            .into_iter()
            .map(|r| BodePoint { freq_hz: r.freq_hz, magnitude_db: r.magnitude_db, phase_deg: r.phase_deg })
            .collect();
        Self { name: name.to_string(), stroke, points }
    }
}

/// A drawing area of bode.svg.
type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// A drawing error of the SVG backend.
type DrawError = DrawingAreaErrorKind<std::io::Error>;

/// The plotting width and the legend column's (px).
const PLOT_W: u32 = 900;
const LEGEND_W: u32 = 260;

/// Writes the Bode figure of `curves` at `path`, titled `title`: the magnitude panel
/// above the phase panel, both over the frequencies of every curve's drawable points
/// (positive frequency, finite values). An error when no curve has a drawable point.
pub fn write(path: &Path, title: &str, curves: &[BodeCurve]) -> anyhow::Result<()> {
    let Some(axes) = Axes::of(curves) else {
        bail!("{}: no curve has a point to draw", path.display());
    };
    let mut svg = String::new();
    draw(&mut svg, title, curves, &axes).map_err(|x| anyhow!("drawing {}: {x}", path.display()))?;
    std::fs::write(path, svg).map_err(|x| anyhow!("cannot write {}: {x}", path.display()))
}

/// The ranges of the figure's axes.
#[derive(Debug)]
struct Axes {
    /// Every drawable frequency (Hz), out to whole decades.
    freq_hz: (f64, f64),
    /// Every finite magnitude (dB), padded by 5 % of its span (at least 1 dB).
    magnitude_db: (f64, f64),
    /// Every finite phase (degrees), out to multiples of 45.
    phase_deg: (f64, f64),
}

impl Axes {
    /// The axes of `curves`, or `None` when no point is drawable.
    fn of(curves: &[BodeCurve]) -> Option<Self> {
        let drawable = |p: &&BodePoint| p.freq_hz > 0.0 && p.freq_hz.is_finite();
        let points = || curves.iter().flat_map(|c| c.points.iter().filter(drawable));
        let freq = range(points().map(|p| p.freq_hz))?;
        let magnitude = range(points().map(|p| p.magnitude_db))?;
        let phase = range(points().map(|p| p.phase_deg))?;
        let pad = 0.05 * (magnitude.1 - magnitude.0).max(1.0);
        let phase = ((phase.0 / 45.0).floor() * 45.0, (phase.1 / 45.0).ceil() * 45.0);
        Some(Self {
            // A hair beyond the decades, so that rounding keeps their ends among the ticks.
            freq_hz: (
                10f64.powf(freq.0.log10().floor()) * (1.0 - 1e-9),
                10f64.powf(freq.1.log10().ceil()) * (1.0 + 1e-9),
            ),
            magnitude_db: (magnitude.0 - pad, magnitude.1 + pad),
            phase_deg: if phase.0 < phase.1 { phase } else { (phase.0 - 45.0, phase.1 + 45.0) },
        })
    }
}

/// Draws the figure into `svg`: the title, the two panels, the legend.
fn draw(svg: &mut String, title: &str, curves: &[BodeCurve], axes: &Axes) -> Result<(), DrawError> {
    let root = SVGBackend::with_string(svg, (PLOT_W + LEGEND_W, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(40);
    head.draw_text(title, &("sans-serif", 20).into_text_style(&head), (10, 10))?;
    let (plots, legend) = body.split_horizontally(PLOT_W);
    let (upper, lower) = plots.split_vertically(380);
    draw_panel(&upper, Panel::Magnitude, curves, axes)?;
    draw_panel(&lower, Panel::Phase, curves, axes)?;
    draw_legend(&legend, curves)?;
    root.present()
}

/// The two panels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Panel {
    Magnitude,
    Phase,
}

/// Draws `panel` of every curve in `area`; the frequency axis is described on the
/// lower (phase) panel.
fn draw_panel(area: &Area<'_>, panel: Panel, curves: &[BodeCurve], axes: &Axes) -> Result<(), DrawError> {
    let (caption, y_desc, y) = match panel {
        Panel::Magnitude => ("magnitude", "|Z| (dB)", axes.magnitude_db),
        Panel::Phase => ("phase", "arg Z (degrees)", axes.phase_deg),
    };
    let freq = axes.freq_hz;
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(64)
        .build_cartesian_2d((freq.0..freq.1).log_scale(), y.0..y.1)?;
    let mut mesh = chart.configure_mesh();
    // Enough ticks for plotters to put one at every 1 to 9 times a power of ten, each a
    // grid line already: no lighter lines between them.
    mesh.y_desc(y_desc)
        .x_labels(30)
        .x_max_light_lines(0)
        .x_label_formatter(&frequency_label)
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 14));
    if panel == Panel::Phase {
        mesh.x_desc("frequency (Hz)");
    }
    mesh.draw()?;
    let value = |p: &BodePoint| if panel == Panel::Phase { p.phase_deg } else { p.magnitude_db };
    for (i, curve) in curves.iter().enumerate() {
        let style = COLOURS[i % COLOURS.len()].stroke_width(2);
        for run in runs(&curve.points, value, panel == Panel::Phase) {
            match curve.stroke {
                Stroke::Solid => chart.draw_series(LineSeries::new(run, style)).map(|_| ())?,
                Stroke::Dashed => chart.draw_series(DashedLineSeries::new(run, 9, 5, style)).map(|_| ())?,
            }
        }
    }
    Ok(())
}

/// The label of a frequency tick: the ticks at 1, 2 and 5 times a power of ten are
/// labelled, in as many decimals as they need; the others are not.
fn frequency_label(f: &f64) -> String {
    let decade = f.log10().floor();
    let mantissa = f / 10f64.powf(decade);
    if [1.0, 2.0, 5.0].iter().any(|m| (mantissa - m).abs() < 1e-6) {
        format!("{f:.*}", (-decade).max(0.0) as usize)
    } else {
        String::new()
    }
}

/// `(min, max)` of the finite values, or `None` without any.
fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |r, v| Some(r.map_or((v, v), |(lo, hi): (f64, f64)| (lo.min(v), hi.max(v)))))
}

/// The unbroken runs of `(frequency, value)` of `points`: broken at a point that is not
/// drawable and, for the phase, between two points more than 180 degrees apart.
fn runs(points: &[BodePoint], value: impl Fn(&BodePoint) -> f64, is_phase: bool) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for p in points {
        let y = value(p);
        if !(p.freq_hz > 0.0 && p.freq_hz.is_finite() && y.is_finite()) {
            out.push(Vec::new());
            continue;
        }
        let last = out.last_mut().expect("never empty");
        if is_phase && last.last().is_some_and(|&(_, prev)| (y - prev).abs() > 180.0) {
            out.push(Vec::new());
        }
        out.last_mut().expect("never empty").push((p.freq_hz, y));
    }
    out.retain(|r| !r.is_empty());
    out
}

/// Draws the legend in `area`: for each curve a line sample of its colour and stroke,
/// then its name.
fn draw_legend(area: &Area<'_>, curves: &[BodeCurve]) -> Result<(), DrawError> {
    for (i, curve) in curves.iter().enumerate() {
        let y = 60 + 28 * i as i32;
        let style = COLOURS[i % COLOURS.len()].stroke_width(2);
        let sample = vec![(16, y), (56, y)];
        match curve.stroke {
            Stroke::Solid => area.draw(&PathElement::new(sample, style))?,
            Stroke::Dashed => {
                area.draw(&PathElement::new(vec![(16, y), (30, y)], style))?;
                area.draw(&PathElement::new(vec![(38, y), (52, y)], style))?;
            }
        }
        area.draw_text(&curve.name, &("sans-serif", 15).into_text_style(area), (64, y - 8))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::output::ImpedanceKind;

    /// The impedance of `m s + b + k/s` at `f` Hz, as a point.
    fn point(f: f64, (m, b, k): (f64, f64, f64)) -> BodePoint {
        let w = 2.0 * std::f64::consts::PI * f;
        let (re, im) = (b, m * w - k / w);
        BodePoint { freq_hz: f, magnitude_db: 10.0 * (re * re + im * im).log10(), phase_deg: im.atan2(re).to_degrees() }
    }

    #[test]
    fn a_bode_figure_is_an_svg_with_every_curve_in_its_legend() {
        let freqs: Vec<f64> = (1..=40).map(|k| k as f64 / 8.192).collect();
        let curve = |name: &str, stroke, z| BodeCurve {
            name: name.to_string(),
            stroke,
            points: freqs.iter().map(|&f| point(f, z)).collect(),
        };
        let mut proposed = curve("proposed Zt", Stroke::Solid, (0.03, 0.5, 2.0));
        proposed.points[5].magnitude_db = f64::NAN;
        let curves = [
            proposed,
            curve("no-prediction Zt", Stroke::Solid, (0.05, 0.8, 2.0)),
            curve("Ze (environment)", Stroke::Dashed, (0.0, 0.2, 0.0)),
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bode.svg");
        write(&path, "chirp, nominal: Zt against Ze", &curves).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{}", &svg[..80.min(svg.len())]);
        for name in
            ["proposed Zt", "no-prediction Zt", "Ze (environment)", "chirp, nominal: Zt against Ze", "frequency (Hz)"]
        {
            assert!(svg.contains(name), "the figure lacks {name}");
        }
        // A solid curve is a line per unbroken run; the dashed one a line per dash.
        let lines = |i: usize| {
            let RGBColor(r, g, b) = COLOURS[i];
            svg.matches(&format!("stroke=\"#{r:02X}{g:02X}{b:02X}\"")).count()
        };
        assert_eq!(lines(0), 3 + 1, "two runs of magnitude, one of phase, the legend's sample");
        assert!(lines(2) > 40, "{} dashes", lines(2));
    }

    #[test]
    fn a_figure_is_drawn_again_from_the_rows_of_transparency_csv() {
        let row = |f: f64, phase_deg: f64| TransparencyRow {
            experiment: "chirp".into(),
            condition: "nominal".into(),
            scheme: "proposed".into(),
            which: ImpedanceKind::Zt,
            freq_hz: f,
            magnitude_db: 3.0,
            phase_deg,
            coherence: 0.9,
        };
        let rows = [row(0.5, 170.0), row(1.0, -170.0), row(2.0, -160.0)];
        let curve = BodeCurve::of_rows("proposed Zt", Stroke::Solid, &rows);
        assert_eq!(curve.points[1], BodePoint { freq_hz: 1.0, magnitude_db: 3.0, phase_deg: -170.0 });
        // The wrap from 170 to -170 degrees breaks the phase curve, not the magnitude.
        assert_eq!(runs(&curve.points, |p| p.phase_deg, true).len(), 2);
        assert_eq!(runs(&curve.points, |p| p.magnitude_db, false).len(), 1);
        let dir = tempfile::tempdir().unwrap();
        write(&dir.path().join("bode.svg"), "again", &[curve]).unwrap();
        let nothing = BodeCurve::of_rows("empty", Stroke::Dashed, &[]);
        let err = write(&dir.path().join("none.svg"), "none", &[nothing]).unwrap_err().to_string();
        assert!(err.ends_with("none.svg: no curve has a point to draw"), "{err}");
    }
}
