//! The forecast of [`crate::node::DelayEstimate::PerDirectionTrend`]: the peer's reports
//! of its incoming delay fitted by a least-squares line and read at the current time.

/// The peer's reports of its incoming delay, `(stamp of the carrying sample, delay)`,
/// fitted by a least-squares line over a window ending at the freshest report and read
/// at the current time: the forecast of [`DelayEstimate::PerDirectionTrend`].
#[derive(Debug, Clone, Default)]
pub struct Trend {
    reports: std::collections::VecDeque<(i64, i64)>,
    /// `(reference stamp, delay there, slope)` of the last fit, refitted when a report comes.
    fit: Option<(i64, f64, f64)>,
}

/// How far a trend may move a report: the slope is clamped to this (a delay cannot
/// grow as fast as time under either reading the runtime models).
const TREND_MAX_SLOPE: f64 = 0.99;

impl Trend {
    /// Takes the report carried by a freshly accepted sample.
    pub(crate) fn report(&mut self, stamp_ns: i64, delay_ns: i64, window_ns: i64) {
        self.reports.push_back((stamp_ns, delay_ns));
        while self.reports.front().is_some_and(|&(s, _)| s < stamp_ns - window_ns) {
            self.reports.pop_front();
        }
        // Centred on the freshest stamp, in seconds, for a well-conditioned fit.
        let n = self.reports.len() as f64;
        let (mut st, mut sd, mut stt, mut std) = (0.0, 0.0, 0.0, 0.0);
        for &(s, d) in &self.reports {
            let (t, d) = ((s - stamp_ns) as f64 * 1e-9, d as f64 * 1e-9);
            st += t;
            sd += d;
            stt += t * t;
            std += t * d;
        }
        let var = stt - st * st / n;
        let slope = if self.reports.len() < 2 || var <= 0.0 { 0.0 } else { (std - st * sd / n) / var };
        let slope = slope.clamp(-TREND_MAX_SLOPE, TREND_MAX_SLOPE);
        let at_freshest = sd / n - slope * st / n;
        self.fit = Some((stamp_ns, at_freshest, slope));
    }

    /// The forecast delay at `t_ns`, never negative; `None` before any report.
    pub(crate) fn at(&self, t_ns: i64) -> Option<i64> {
        self.fit.map(|(s, d, k)| ((d + k * (t_ns - s) as f64 * 1e-9).max(0.0) * 1e9).round() as i64)
    }
}
