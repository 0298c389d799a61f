//! A heat map's colour scale: values from their lowest to their highest mapped onto a
//! viridis-like map (dark low, yellow high), and its colour bar, a vertical strip of the
//! map with ticks and their values beside it.

use anyhow::anyhow;
use plotters::prelude::*;

/// The colour of a cell whose value is not finite (an invalid point).
pub const MISSING: RGBColor = RGBColor(200, 200, 200);

/// A drawing area of an SVG figure.
pub type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// The colour map at `u` in [0, 1] (clamped).
fn colour_map(u: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 5] = [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)];
    let u = u.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (u.floor() as usize).min(STOPS.len() - 2);
    let f = u - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |x: u8, y: u8| (x as f64 + (y as f64 - x as f64) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The scale of one panel: the map's ends at `lo` and `hi`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColourScale {
    pub lo: f64,
    pub hi: f64,
}

impl ColourScale {
    /// The scale of the finite `values`, lowest to highest; None when none is finite.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let finite = values.into_iter().filter(|v| v.is_finite());
        let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        (lo <= hi).then_some(Self { lo, hi })
    }

    /// The range the bar shows: `lo..hi`, or around the one value when they are equal
    /// (which is then the map's middle).
    fn span(&self) -> (f64, f64) {
        if self.hi > self.lo {
            (self.lo, self.hi)
        } else {
            let pad = (self.lo.abs() * 0.05).max(1e-12);
            (self.lo - pad, self.hi + pad)
        }
    }

    /// The colour of `v`: its place in the bar's range; [`MISSING`] when not finite.
    pub fn colour(&self, v: f64) -> RGBColor {
        if !v.is_finite() {
            return MISSING;
        }
        let (a, b) = self.span();
        colour_map((v - a) / (b - a))
    }

    /// Draws the colour bar in `area`: the map from the bar's lowest value (bottom) to
    /// its highest (top), as tall as the area, with ticks and values on its right.
    pub fn draw_bar(&self, area: &Area<'_>) -> anyhow::Result<()> {
        const SLICES: usize = 64;
        let (a, b) = self.span();
        let mut bar = ChartBuilder::on(area)
            .margin_right(4)
            .right_y_label_area_size(56)
            .build_cartesian_2d(0.0..1.0, a..b)
            .map_err(|e| anyhow!("{e}"))?;
        bar.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_labels(6)
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        let slice = |k: usize| a + (b - a) * k as f64 / SLICES as f64;
        bar.draw_series((0..SLICES).map(|k| {
            let fill = colour_map((k as f64 + 0.5) / SLICES as f64);
            Rectangle::new([(0.0, slice(k)), (1.0, slice(k + 1))], fill.filled())
        }))
        .map_err(|e| anyhow!("{e}"))?;
        bar.draw_series(std::iter::once(Rectangle::new([(0.0, a), (1.0, b)], BLACK.stroke_width(1))))
            .map_err(|e| anyhow!("{e}"))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scale_spans_the_finite_values() {
        let s = ColourScale::of([2.0, f64::NAN, -1.0, f64::INFINITY, 0.5]).unwrap();
        assert_eq!(s, ColourScale { lo: -1.0, hi: 2.0 });
        assert_eq!(s.colour(-1.0), RGBColor(68, 1, 84));
        assert_eq!(s.colour(2.0), RGBColor(253, 231, 37));
        // The middle of the range is the middle stop.
        assert_eq!(s.colour(0.5), RGBColor(33, 145, 140));
        assert_eq!(s.colour(f64::NAN), MISSING);
        assert_eq!(ColourScale::of([f64::NAN]), None);
        let one = ColourScale::of([3.0]).unwrap();
        assert_eq!(one.colour(3.0), RGBColor(33, 145, 140));
    }
}
