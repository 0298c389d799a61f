//! What a long run reports about itself without reading its trace back: how long a side
//! was in safe mode and why ([`SafeLog`]), and the loop's lateness ([`Lateness`]), both
//! in constant memory however long the run. The emulator keeps its release errors in
//! the same histogram.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Why a side is in safe mode at a step. Other safety checks add their own reasons.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafeReason {
    /// Nothing received from the peer within the delay bound since the start.
    NoSample,
    /// The freshest sample is older than the delay bound.
    Stale,
    /// Samples are fresh, but the predictor copies are being re-aligned (`common::align`).
    Realignment,
    /// The peer's samples failed a plausibility check (forged or corrupted).
    Forgery,
    /// The side's own device (actuator, sensor) reported a fault.
    DeviceFault,
}

impl SafeReason {
    /// The reason of a safe step from the freshest sample's age (`None`: nothing yet).
    pub fn of_age(age_ns: Option<i64>, bound_ns: i64) -> SafeReason {
        match age_ns {
            None => SafeReason::NoSample,
            Some(a) if a > bound_ns => SafeReason::Stale,
            Some(_) => SafeReason::Realignment,
        }
    }

    pub fn describe(self) -> &'static str {
        match self {
            SafeReason::NoSample => "nothing received within the delay bound",
            SafeReason::Stale => "the freshest sample is older than the delay bound",
            SafeReason::Realignment => "re-aligning the predictor copies with the peer",
            SafeReason::Forgery => "implausible samples from the peer",
            SafeReason::DeviceFault => "a device fault",
        }
    }
}

/// One stretch of safe mode: from its first safe step to its first step out of it
/// (`None` if the run ended in safe mode), with the reason at its entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafeEpisode {
    pub from_s: f64,
    pub to_s: Option<f64>,
    pub reason: SafeReason,
}

/// The episodes kept in meta.json; later ones are counted in `total_s` and `by_reason`
/// but not listed, so that a flapping link cannot grow the file without bound.
pub const MAX_EPISODES: usize = 100;

/// Safe-mode time of one side, by reason, in meta.json.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SafeLog {
    /// Every step spent in safe mode times the step, s.
    pub total_s: f64,
    /// The same by the reason at each step.
    pub by_reason: BTreeMap<SafeReason, f64>,
    pub episodes: Vec<SafeEpisode>,
    /// Episodes beyond [`MAX_EPISODES`].
    pub episodes_not_listed: u64,
    #[serde(skip)]
    open: bool,
}

impl SafeLog {
    /// Takes one step of `step_s` at `t_s` in (`reason`: `None` when out of safe mode).
    pub fn step(&mut self, t_s: f64, step_s: f64, reason: Option<SafeReason>) {
        match reason {
            Some(r) => {
                self.total_s += step_s;
                *self.by_reason.entry(r).or_insert(0.0) += step_s;
                if !self.open {
                    self.open = true;
                    if self.episodes.len() < MAX_EPISODES {
                        self.episodes.push(SafeEpisode { from_s: t_s, to_s: None, reason: r });
                    } else {
                        self.episodes_not_listed += 1;
                    }
                }
            }
            None if self.open => {
                self.open = false;
                if self.episodes_not_listed == 0 {
                    if let Some(e) = self.episodes.last_mut() {
                        e.to_s = Some(t_s);
                    }
                }
            }
            None => {}
        }
    }
}

/// The loop's lateness (step start minus deadline) in bins of 1 µs up to 1 ms, 10 µs up
/// to 10 ms, 100 µs up to 100 ms and 1 ms up to 10 s (and one beyond): percentiles of
/// any length of run in 100 KB, to 1 % of the value above 1 ms.
#[derive(Debug, Clone)]
pub struct Lateness {
    bins: Vec<u64>,
    max_ns: i64,
    n: u64,
}

/// `(first bin, lower edge ns, bin width ns)` of each range.
const RANGES: [(usize, i64, i64); 4] =
    [(0, 0, 1_000), (1_000, 1_000_000, 10_000), (1_900, 10_000_000, 100_000), (2_800, 100_000_000, 1_000_000)];
/// The overflow bin: 10 s late or more.
const BINS: usize = 12_700;

fn bin_of(ns: i64) -> usize {
    let ns = ns.max(0);
    match RANGES.iter().rev().find(|r| ns >= r.1) {
        Some(&(first, edge, width)) => (first + ((ns - edge) / width) as usize).min(BINS),
        None => 0,
    }
}

fn edge_of(bin: usize) -> i64 {
    let &(first, edge, width) = RANGES.iter().rev().find(|r| bin >= r.0).unwrap_or(&RANGES[0]);
    edge + (bin - first) as i64 * width
}

impl Default for Lateness {
    fn default() -> Self {
        Self { bins: vec![0; BINS + 1], max_ns: 0, n: 0 }
    }
}

impl Lateness {
    pub fn add(&mut self, late_ns: i64) {
        self.bins[bin_of(late_ns)] += 1;
        self.max_ns = self.max_ns.max(late_ns);
        self.n += 1;
    }

    /// The `q` quantile, s (the lower edge of its bin); NaN before any step.
    pub fn quantile_s(&self, q: f64) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let want = crate::stats::rank(self.n, q);
        let mut seen = 0u64;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += c;
            if seen > want {
                return if i == BINS { self.max_ns as f64 * 1e-9 } else { edge_of(i) as f64 * 1e-9 };
            }
        }
        self.max_ns as f64 * 1e-9
    }

    /// Adds another histogram's counts in.
    pub fn merge(&mut self, other: &Lateness) {
        for (a, b) in self.bins.iter_mut().zip(&other.bins) {
            *a += b;
        }
        self.max_ns = self.max_ns.max(other.max_ns);
        self.n += other.n;
    }

    pub fn max_s(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.max_ns as f64 * 1e-9
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn safe_time_is_summed_by_reason_and_episodes_closed() {
        let mut log = SafeLog::default();
        let h = 0.001;
        log.step(0.0, h, None);
        for k in 1..=3 {
            log.step(k as f64 * h, h, Some(SafeReason::Stale));
        }
        log.step(0.004, h, Some(SafeReason::Realignment));
        log.step(0.005, h, None);
        log.step(0.006, h, Some(SafeReason::NoSample));
        assert!((log.total_s - 0.005).abs() < 1e-12);
        assert!((log.by_reason[&SafeReason::Stale] - 0.003).abs() < 1e-12);
        assert!((log.by_reason[&SafeReason::Realignment] - 0.001).abs() < 1e-12);
        assert_eq!(log.episodes.len(), 2);
        assert_eq!(log.episodes[0], SafeEpisode { from_s: 0.001, to_s: Some(0.005), reason: SafeReason::Stale });
        assert_eq!(log.episodes[1].to_s, None);
        let json = serde_json::to_value(&log).unwrap();
        assert_eq!(json["episodes"][0]["reason"], "stale");
        assert!(json["by_reason"]["no_sample"].as_f64().unwrap() > 0.0);
        assert_eq!(serde_json::to_value(SafeReason::DeviceFault).unwrap(), "device_fault");
        assert_eq!(SafeReason::of_age(None, 5), SafeReason::NoSample);
        assert_eq!(SafeReason::of_age(Some(6), 5), SafeReason::Stale);
        assert_eq!(SafeReason::of_age(Some(5), 5), SafeReason::Realignment);
    }

    #[test]
    fn episodes_beyond_the_limit_are_counted_not_listed() {
        let mut log = SafeLog::default();
        for k in 0..(2 * MAX_EPISODES) {
            log.step(k as f64, 1.0, if k % 2 == 0 { Some(SafeReason::Stale) } else { None });
        }
        log.step(1e6, 1.0, Some(SafeReason::Stale));
        assert_eq!(log.episodes.len(), MAX_EPISODES);
        assert_eq!(log.episodes_not_listed, 1);
        assert_eq!(log.total_s, (MAX_EPISODES + 1) as f64);
    }

    #[test]
    fn lateness_quantiles_by_hand() {
        let mut l = Lateness::default();
        assert!(l.quantile_s(0.5).is_nan());
        // 98 steps on time, one 5 µs late, one 250 ms late (beyond the bins).
        for _ in 0..98 {
            l.add(0);
        }
        l.add(5_400);
        l.add(250_000_000);
        assert_eq!(l.quantile_s(0.5), 0.0);
        assert!((l.quantile_s(0.99) - 5e-6).abs() < 1e-12, "{}", l.quantile_s(0.99));
        assert_eq!(l.quantile_s(1.0), 0.25);
        assert_eq!(l.max_s(), 0.25);
        // The bins by hand: 1 µs to 1 ms, 10 µs to 10 ms, 100 µs to 100 ms, 1 ms to 10 s.
        assert_eq!((bin_of(-5), bin_of(999), bin_of(999_999), bin_of(1_000_000)), (0, 0, 999, 1_000));
        assert_eq!((bin_of(9_999_999), bin_of(10_000_000), bin_of(250_000_000)), (1_899, 1_900, 2_950));
        assert_eq!((bin_of(9_999_999_999), bin_of(10_000_000_000), bin_of(i64::MAX)), (12_699, BINS, BINS));
        for b in [0, 999, 1_000, 1_899, 1_900, 2_800, 12_699] {
            assert_eq!(bin_of(edge_of(b)), b, "bin {b}");
        }
        let mut m = Lateness::default();
        m.merge(&l);
        m.merge(&l);
        assert_eq!((m.quantile_s(0.5), m.max_s()), (0.0, 0.25));
    }
}
