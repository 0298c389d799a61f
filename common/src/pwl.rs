//! Piecewise-linear time series read from CSV: the shared representation of the
//! operator-force trace and of the delay trace.

use std::path::Path;

/// A function of time given by samples `(t_s, value)` with strictly increasing times,
/// linearly interpolated between samples and held constant outside them.
#[derive(Debug, Clone, PartialEq)]
pub struct PiecewiseLinear {
    times_s: Vec<f64>,
    values: Vec<f64>,
}

/// Why a trace could not be built or read.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PwlError {
    #[error("the trace has no samples")]
    Empty,
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
    #[error("cannot read {path}: {message}")]
    Io { path: String, message: String },
}

impl PiecewiseLinear {
    /// Builds a trace from `(t_s, value)` points; times must be finite and strictly increasing.
    pub fn new(points: &[(f64, f64)]) -> Result<Self, PwlError> {
        if points.is_empty() {
            return Err(PwlError::Empty);
        }
        for (i, &(t, v)) in points.iter().enumerate() {
            let line = i + 1;
            if !t.is_finite() || !v.is_finite() {
                return Err(PwlError::Line { line, message: format!("non-finite sample ({t}, {v})") });
            }
            if i > 0 && t <= points[i - 1].0 {
                return Err(PwlError::Line {
                    line,
                    message: format!("time {t} is not after the previous time {}", points[i - 1].0),
                });
            }
        }
        Ok(Self { times_s: points.iter().map(|p| p.0).collect(), values: points.iter().map(|p| p.1).collect() })
    }

    /// Reads a two-column CSV `t_s,value`; a first row that is not numeric is a header.
    pub fn from_csv_path(path: &Path) -> Result<Self, PwlError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| PwlError::Io { path: path.display().to_string(), message: e.to_string() })?;
        Self::from_csv_str(&text)
    }

    /// Parses CSV text, see [`PiecewiseLinear::from_csv_path`].
    fn from_csv_str(text: &str) -> Result<Self, PwlError> {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut points = Vec::new();
        for (i, record) in reader.records().enumerate() {
            let line = i + 1;
            let record = record.map_err(|e| PwlError::Line { line, message: e.to_string() })?;
            if record.len() != 2 {
                return Err(PwlError::Line {
                    line,
                    message: format!("expected 2 columns (t_s,value), found {}", record.len()),
                });
            }
            let parsed = (record[0].parse::<f64>(), record[1].parse::<f64>());
            match parsed {
                (Ok(t), Ok(v)) => points.push((t, v)),
                _ if i == 0 => continue, // header row
                _ => {
                    return Err(PwlError::Line {
                        line,
                        message: format!("not a number pair: `{}`,`{}`", &record[0], &record[1]),
                    })
                }
            }
        }
        Self::new(&points)
    }

    /// The value at `t_s`: linear between samples, the end values outside.
    pub fn at(&self, t_s: f64) -> f64 {
        let n = self.times_s.len();
        if t_s <= self.times_s[0] {
            return self.values[0];
        }
        if t_s >= self.times_s[n - 1] {
            return self.values[n - 1];
        }
        let i = self.times_s.partition_point(|&t| t <= t_s); // 1 <= i <= n-1
        let (t0, t1) = (self.times_s[i - 1], self.times_s[i]);
        let (v0, v1) = (self.values[i - 1], self.values[i]);
        v0 + (v1 - v0) * ((t_s - t0) / (t1 - t0))
    }

    /// The slope at `t_s`: that of the segment holding it (right-continuous at sample
    /// times), 0 outside the samples, where the trace is held.
    pub fn slope_at(&self, t_s: f64) -> f64 {
        let n = self.times_s.len();
        if n < 2 || t_s < self.times_s[0] || t_s >= self.times_s[n - 1] {
            return 0.0;
        }
        let i = self.times_s.partition_point(|&t| t <= t_s); // 1 <= i <= n-1
        (self.values[i] - self.values[i - 1]) / (self.times_s[i] - self.times_s[i - 1])
    }

    /// The steepest rise and fall over all segments: `(min slope, max slope)`, both 0
    /// for a single sample.
    pub fn slope_range(&self) -> (f64, f64) {
        let slopes = self.times_s.windows(2).zip(self.values.windows(2)).map(|(t, v)| (v[1] - v[0]) / (t[1] - t[0]));
        slopes.fold((0.0f64, 0.0f64), |(lo, hi), k| (lo.min(k), hi.max(k)))
    }

    /// Smallest and largest sample value (the bounds of the interpolant).
    pub fn range(&self) -> (f64, f64) {
        self.values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn interpolates_and_holds_ends() {
        let p = PiecewiseLinear::new(&[(0.0, 1.0), (2.0, 3.0), (3.0, 0.0)]).unwrap();
        assert_eq!(p.at(-1.0), 1.0);
        assert_eq!(p.at(1.0), 2.0);
        assert_eq!(p.at(2.5), 1.5);
        assert_eq!(p.at(9.0), 0.0);
        assert_eq!(p.range(), (0.0, 3.0));
    }

    #[test]
    fn slopes_by_segment() {
        let p = PiecewiseLinear::new(&[(0.0, 1.0), (2.0, 3.0), (3.0, 0.0)]).unwrap();
        assert_eq!(p.slope_at(-1.0), 0.0);
        assert_eq!(p.slope_at(0.0), 1.0);
        assert_eq!(p.slope_at(1.9), 1.0);
        assert_eq!(p.slope_at(2.0), -3.0);
        assert_eq!(p.slope_at(3.0), 0.0);
        assert_eq!(p.slope_range(), (-3.0, 1.0));
    }

    #[test]
    fn csv_with_header_and_comments() {
        let p = PiecewiseLinear::from_csv_str("t_s,delay_s\n# a comment\n0, 0.1\n1,0.3\n").unwrap();
        assert!((p.at(0.5) - 0.2).abs() < 1e-15);
    }

    #[test]
    fn csv_errors_name_the_line() {
        let e = PiecewiseLinear::from_csv_str("0,1\n1,x\n").unwrap_err();
        assert_eq!(e.to_string(), "line 2: not a number pair: `1`,`x`");
        let e = PiecewiseLinear::from_csv_str("0,1\n0,2\n").unwrap_err();
        assert!(e.to_string().starts_with("line 2: time 0 is not after"), "{e}");
        assert_eq!(PiecewiseLinear::from_csv_str("t,v\n").unwrap_err(), PwlError::Empty);
    }

    proptest! {
        #[test]
        fn stays_within_sample_range(
            steps in proptest::collection::vec((0.001f64..10.0, -100.0f64..100.0), 1..40),
            t in -5.0f64..500.0,
        ) {
            let mut time = 0.0;
            let pts: Vec<(f64, f64)> = steps.iter().map(|&(dt, v)| { time += dt; (time, v) }).collect();
            let p = PiecewiseLinear::new(&pts).unwrap();
            let (lo, hi) = p.range();
            let v = p.at(t);
            prop_assert!(v >= lo - 1e-9 && v <= hi + 1e-9);
            for &(ti, vi) in &pts { prop_assert!((p.at(ti) - vi).abs() <= 1e-9 * (1.0 + vi.abs())); }
        }
    }
}
