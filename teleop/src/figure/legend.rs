//! How a series looks (its role, read from its label) and where a panel's legend goes:
//! the plot corner where it hides no data, or else the one needing the least extra
//! y-headroom, with the y-range stretched so that the data clear it.

use plotters::element::MultiLineText;
use plotters::prelude::{Color, RGBColor, SeriesLabelPosition, ShapeStyle, TextStyle, BLACK};

/// Visual role of a series, chosen from its label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Role {
    Desired,
    Proposed,
    NoPrediction,
    Other(usize),
}

/// Distinct colours, the schemes' beyond the paper's two.
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 150, 0),
    RGBColor(230, 120, 0),
    RGBColor(130, 0, 170),
    RGBColor(0, 150, 150),
    RGBColor(140, 80, 20),
    RGBColor(200, 0, 160),
    RGBColor(120, 120, 0),
    RGBColor(100, 100, 100),
];

impl Role {
    /// The role of `label` (case-insensitive, `-` and `_` read as spaces); labels of no
    /// known role take the next palette colour (`next_other`).
    pub(super) fn of(label: &str, next_other: &mut usize) -> Role {
        let norm = label.to_lowercase().replace(['-', '_'], " ").split_whitespace().collect::<Vec<_>>().join(" ");
        if norm.contains("no prediction") || norm.contains("without prediction") {
            Role::NoPrediction
        } else if norm.contains("desired") || norm.contains("reference") {
            Role::Desired
        } else if norm.contains("proposed") && !norm.contains("proposed passive") {
            Role::Proposed
        } else {
            *next_other += 1;
            Role::Other((*next_other - 1) % PALETTE.len())
        }
    }

    pub(super) fn style(self, width: u32) -> ShapeStyle {
        match self {
            Role::Desired => BLACK.stroke_width(width),
            Role::Proposed => RGBColor(0, 60, 220).stroke_width(width),
            Role::NoPrediction => RGBColor(220, 20, 20).stroke_width(width),
            Role::Other(i) => PALETTE[i].stroke_width(width),
        }
    }

    /// Desired curves are dashed (and painted over the others).
    pub(super) fn dashed(self) -> bool {
        self == Role::Desired
    }
}

/// The legend's text could not be measured (plotters' font error, as it reports it).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub(super) struct MeasureError(String);

/// The legend box's size in pixels for `labels`, computed the way plotters lays it out
/// (`glyph` pixels for the line sample, `margin` around).
pub(super) fn size(labels: &[&str], font: &TextStyle, glyph: u32, margin: u32) -> Result<(u32, u32), MeasureError> {
    let mut text = MultiLineText::<_, &str>::new((0, 0), font);
    for l in labels {
        text.push_line(*l);
    }
    let (w, h) = text.estimate_dimension().map_err(|e| MeasureError(format!("{e:?}")))?;
    Ok((w.max(0) as u32 + glyph + 2 * margin, h.max(0) as u32 + 2 * margin))
}

/// `(min, max)` of the normalised y of `curves` (normalised points) inside the
/// normalised x-span `span`, segments clipped to it.
fn extent(curves: &[Vec<(f64, f64)>], span: (f64, f64)) -> Option<(f64, f64)> {
    let mut acc: Option<(f64, f64)> = None;
    let mut add = |v: f64| acc = Some(acc.map_or((v, v), |(a, b)| (a.min(v), b.max(v))));
    for pts in curves {
        if let [(u, v)] = pts[..] {
            if (span.0..=span.1).contains(&u) {
                add(v);
            }
        }
        for w in pts.windows(2) {
            let ((u0, v0), (u1, v1)) = (w[0], w[1]);
            let (ua, ub) = (u0.min(u1), u0.max(u1));
            if ub < span.0 || ua > span.1 {
                continue;
            }
            if (u1 - u0).abs() < f64::EPSILON {
                add(v0);
                add(v1);
            } else {
                // Linear in between: the extremes are at the clipped ends.
                let at = |u: f64| v0 + (v1 - v0) * (u - u0) / (u1 - u0);
                add(at(ua.max(span.0)));
                add(at(ub.min(span.1)));
            }
        }
    }
    acc
}

/// Picks the legend's corner for `curves` (runs of `(t, y)` points) drawn over
/// `x_range` x `y_range` in a plot box of `plot` pixels, for a legend box of `legend`
/// pixels `inset` from the corner; returns it and the y-range to draw.
pub(super) fn place(
    curves: &[Vec<Vec<(f64, f64)>>],
    x_range: (f64, f64),
    y_range: (f64, f64),
    plot: (u32, u32),
    legend: (u32, u32),
    inset: f64,
) -> (SeriesLabelPosition, (f64, f64)) {
    let (pw, ph) = (plot.0 as f64, plot.1 as f64);
    let (lw, lh) = (legend.0 as f64, legend.1 as f64);
    // Fraction of the plot height taken by the legend plus a little air.
    let f = ((lh + inset + 6.0) / ph).min(0.8);
    let span_y = y_range.1 - y_range.0;
    let norm = |(t, y): (f64, f64)| ((t - x_range.0) / (x_range.1 - x_range.0), (y - y_range.0) / span_y);
    let normalised: Vec<Vec<(f64, f64)>> =
        curves.iter().flatten().map(|r| r.iter().map(|&p| norm(p)).collect()).collect();
    // Normalised x-spans of a left and a right legend.
    let left = extent(&normalised, (inset / pw, (inset + lw + 4.0) / pw));
    let right = extent(&normalised, (1.0 - (inset + lw + 4.0) / pw, 1.0 - inset / pw));
    // Stretch factor k >= 1 of the y-span needed for each corner.
    let upper = |e: Option<(f64, f64)>| e.map_or(1.0, |(_, hi)| (hi / (1.0 - f)).max(1.0));
    let lower = |e: Option<(f64, f64)>| e.map_or(1.0, |(lo, _)| ((1.0 - lo) / (1.0 - f)).max(1.0));
    let candidates = [
        (SeriesLabelPosition::UpperRight, upper(right), true),
        (SeriesLabelPosition::UpperLeft, upper(left), true),
        (SeriesLabelPosition::LowerRight, lower(right), false),
        (SeriesLabelPosition::LowerLeft, lower(left), false),
    ];
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate() {
        if c.1 < candidates[best].1 - 1e-9 {
            best = i;
        }
    }
    let (pos, k, up) = candidates[best].clone();
    let stretched = match (k <= 1.0, up) {
        (true, _) => y_range,
        (false, true) => (y_range.0, y_range.0 + span_y * k),
        (false, false) => (y_range.1 - span_y * k, y_range.1),
    };
    (pos, stretched)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_from_labels() {
        let mut next = 0;
        let labels = ["Desired", "proposed", "no-prediction", "No_Prediction", "x", "proposed-passive"];
        let roles: Vec<Role> = labels.iter().map(|l| Role::of(l, &mut next)).collect();
        let want =
            [Role::Desired, Role::Proposed, Role::NoPrediction, Role::NoPrediction, Role::Other(0), Role::Other(1)];
        assert_eq!(roles, want);
        assert!(Role::Desired.dashed() && !Role::Proposed.dashed());
    }

    #[test]
    fn the_legend_goes_where_no_data_is() {
        // A 1000 x 500 plot, a 200 x 100 legend 5 px from the corner.
        let place =
            |curves: &[Vec<Vec<(f64, f64)>>]| place(curves, (0.0, 10.0), (0.0, 1.0), (1000, 500), (200, 100), 5.0);
        // A line along the top: the upper corners cost headroom, the lower right is free.
        let top = [vec![vec![(0.0, 0.95), (10.0, 0.95)]]];
        assert_eq!(place(&top), (SeriesLabelPosition::LowerRight, (0.0, 1.0)));
        // A line rising to the right: the upper left is free.
        let rising = [vec![vec![(0.0, 0.0), (10.0, 1.0)]]];
        assert_eq!(place(&rising).0, SeriesLabelPosition::UpperLeft);
        // Data at mid height only: the upper right is free.
        let flat = [vec![vec![(0.0, 0.5), (10.0, 0.5)]]];
        assert_eq!(place(&flat), (SeriesLabelPosition::UpperRight, (0.0, 1.0)));
        // Data along the top and the bottom: no corner is free; the y-range is stretched up
        // so that the legend (f = 111/500 of the height) clears the top: k = 1 / (1 - f).
        let both = [vec![vec![(0.0, 0.0), (10.0, 0.0)], vec![(0.0, 1.0), (10.0, 1.0)]]];
        let (pos, y) = place(&both);
        assert_eq!(pos, SeriesLabelPosition::UpperRight);
        assert!(y.0 == 0.0 && (y.1 - 1.0 / (1.0 - 111.0 / 500.0)).abs() < 1e-12, "{y:?}");
    }
}
