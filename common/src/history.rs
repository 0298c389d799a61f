//! Histories of a side's own signals, looked up at `t - That` with linear interpolation
//! (docs/model.md, sections 5 and 7). Before t = 0 the system is at rest: a lookup there returns the
//! rest values (positions at their t = 0 value, velocities and forces zero).

use std::cell::Cell;
use std::collections::VecDeque;

/// `N` signals sampled at increasing times (ns), kept for a bounded horizon.
#[derive(Debug, Clone)]
pub struct History<const N: usize> {
    samples: VecDeque<(i64, [f64; N])>,
    rest: [f64; N],
    horizon_ns: i64,
    /// The index the last lookup found: a side looks up `t - That` once a step, so the
    /// next answer is usually this one or the one after (a cache; answers do not depend on it).
    hint: Cell<usize>,
}

impl<const N: usize> History<N> {
    /// An empty history that answers `rest` before t = 0 and keeps `horizon_ns` of past.
    pub fn new(rest: [f64; N], horizon_ns: i64) -> Self {
        Self { samples: VecDeque::new(), rest, horizon_ns, hint: Cell::new(1) }
    }

    /// Appends the values at `t_ns`. Times must increase; an older or equal time is
    /// refused (returns false) so that time never moves backwards.
    pub fn push(&mut self, t_ns: i64, values: [f64; N]) -> bool {
        if let Some(&(last, _)) = self.samples.back() {
            if t_ns <= last {
                return false;
            }
        }
        self.samples.push_back((t_ns, values));
        // Keep one sample at or before the horizon so lookups there still interpolate.
        let oldest_needed = t_ns - self.horizon_ns;
        while self.samples.len() > 2 && self.samples[1].0 <= oldest_needed {
            self.samples.pop_front();
            self.hint.set(self.hint.get().saturating_sub(1));
        }
        true
    }

    /// Sets signal `column` to `value` at every stored time and at rest.
    pub fn fill(&mut self, column: usize, value: f64) {
        self.rest[column] = value;
        for (_, v) in self.samples.iter_mut() {
            v[column] = value;
        }
    }

    /// The values at `t_ns`: rest before 0, linear between samples, the newest sample
    /// after it, the oldest kept sample before it.
    pub fn at(&self, t_ns: i64) -> [f64; N] {
        if t_ns < 0 || self.samples.is_empty() {
            return self.rest;
        }
        let (first_t, first) = self.samples[0];
        if t_ns <= first_t {
            return first;
        }
        let (last_t, last) = self.samples[self.samples.len() - 1];
        if t_ns >= last_t {
            return last;
        }
        let i = self.index_after(t_ns);
        let (t0, v0) = self.samples[i - 1];
        if t0 == t_ns {
            return v0;
        }
        let (t1, v1) = self.samples[i];
        let frac = (t_ns - t0) as f64 / (t1 - t0) as f64;
        let mut out = [0.0; N];
        for k in 0..N {
            out[k] = v0[k] + (v1[k] - v0[k]) * frac;
        }
        out
    }

    /// The index of the first sample later than `t_ns`, for `first < t_ns < last`,
    /// remembered as the next lookup's first try.
    fn index_after(&self, t_ns: i64) -> usize {
        let i = self.search(t_ns);
        self.hint.set(i);
        i
    }

    /// [`Self::index_after`] without remembering: the last answer and the one after it
    /// first, then the proportional guess (samples are usually on a uniform grid) and a
    /// short walk, a binary search bounding the worst case.
    fn search(&self, t_ns: i64) -> usize {
        let n = self.samples.len();
        let after = |i: usize| self.samples[i - 1].0 <= t_ns && t_ns < self.samples[i].0;
        let hint = self.hint.get().clamp(1, n - 1);
        if after(hint) {
            return hint;
        }
        if hint + 1 < n && after(hint + 1) {
            return hint + 1;
        }
        let (first, last) = (self.samples[0].0, self.samples[n - 1].0);
        let guess = (((t_ns - first) as f64 / (last - first) as f64) * (n - 1) as f64) as usize;
        let mut i = guess.clamp(1, n - 1);
        for _ in 0..4 {
            if self.samples[i - 1].0 > t_ns {
                i -= 1;
            } else if self.samples[i].0 <= t_ns {
                i += 1;
            } else {
                return i;
            }
            if i == 0 || i >= n {
                break;
            }
        }
        self.samples.partition_point(|&(t, _)| t <= t_ns)
    }

    /// How many samples are kept.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn rest_before_zero_and_interpolation() {
        let mut h = History::<2>::new([0.1, 0.0], 10_000);
        assert_eq!(h.at(5), [0.1, 0.0]);
        h.push(0, [0.1, 0.0]);
        h.push(1000, [0.3, 2.0]);
        assert_eq!(h.at(-1), [0.1, 0.0]);
        assert_eq!(h.at(0), [0.1, 0.0]);
        let mid = h.at(250);
        assert!((mid[0] - 0.15).abs() < 1e-15 && (mid[1] - 0.5).abs() < 1e-15);
        assert_eq!(h.at(5000), [0.3, 2.0]);
        assert!(!h.push(1000, [9.0, 9.0]), "equal time refused");
        assert!(!h.push(10, [9.0, 9.0]), "older time refused");
        assert_eq!(h.at(1000), [0.3, 2.0]);
    }

    #[test]
    fn horizon_bounds_memory_but_keeps_interpolation_at_the_edge() {
        let mut h = History::<1>::new([0.0], 5_000);
        for k in 0..100 {
            h.push(k * 1000, [k as f64]);
        }
        assert!(h.len() <= 7, "kept {}", h.len());
        assert_eq!(h.at(99_000 - 5_000), [94.0]);
        assert_eq!(h.at(94_500), [94.5]);
        // Beyond the horizon a lookup clamps to the oldest kept sample.
        assert_eq!(h.at(90_000), [94.0]);
    }

    proptest! {
        /// Against a naive scan over every pushed sample.
        #[test]
        fn matches_naive_interpolation(
            gaps in proptest::collection::vec(1i64..5_000, 1..200),
            vals in proptest::collection::vec(-1e3f64..1e3, 200),
            probe in -10_000i64..1_000_000,
        ) {
            let mut h = History::<1>::new([42.0], i64::MAX / 4);
            let mut pts = Vec::new();
            let mut t = 0;
            for (g, v) in gaps.iter().zip(&vals) {
                h.push(t, [*v]);
                pts.push((t, *v));
                t += g;
            }
            let naive = if probe < 0 { 42.0 } else if probe <= pts[0].0 { pts[0].1 }
                else if probe >= pts[pts.len() - 1].0 { pts[pts.len() - 1].1 }
                else {
                    let j = pts.iter().position(|p| p.0 > probe).unwrap();
                    let (t0, v0) = pts[j - 1];
                    let (t1, v1) = pts[j];
                    v0 + (v1 - v0) * ((probe - t0) as f64 / (t1 - t0) as f64)
                };
            prop_assert!((h.at(probe)[0] - naive).abs() <= 1e-9 * (1.0 + naive.abs()));
            for &(ti, vi) in &pts { prop_assert_eq!(h.at(ti)[0], vi); }
        }

        /// Lookups between pushes, at lags that jump about and past the horizon (which
        /// pops samples under the remembered index): the index is always the first later
        /// sample, whatever the last lookup found.
        #[test]
        fn remembered_index_never_changes_an_answer(
            steps in proptest::collection::vec((1i64..3_000, 0i64..40_000), 1..300),
        ) {
            let mut h = History::<1>::new([0.0], 20_000);
            let mut t = 0;
            for (k, &(gap, lag)) in steps.iter().enumerate() {
                h.push(t, [k as f64]);
                let probe = t - lag;
                let n = h.samples.len();
                if n >= 2 && h.samples[0].0 < probe && probe < h.samples[n - 1].0 {
                    let expected = h.samples.partition_point(|&(s, _)| s <= probe);
                    prop_assert_eq!(h.index_after(probe), expected);
                }
                t += gap;
            }
        }
    }
}
