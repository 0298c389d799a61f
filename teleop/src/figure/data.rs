//! The data side of a figure: which samples are drawn, the axis ranges around them, and
//! the decimation that keeps a long series small while keeping its spikes.

/// Largest magnitude plotted; larger values are skipped like NaN so that axis
/// spans stay finite.
const LIMIT: f64 = 1e300;

/// Whether a sample is drawn (finite and within [`LIMIT`]).
fn usable(x: f64) -> bool {
    x.abs() <= LIMIT
}

pub(super) fn finite(v: &[f64]) -> impl Iterator<Item = f64> + '_ {
    v.iter().copied().filter(|&x| usable(x))
}

/// `(min, max)` of the values widened by `margin` of the span on each side;
/// an empty input gives `(0, 1)` and a constant one a band around the value.
pub(super) fn padded_range(values: impl Iterator<Item = f64>, margin: f64) -> (f64, f64) {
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
pub(super) fn decimate(t: &[f64], y: &[f64], max_points: usize) -> Vec<Vec<(f64, f64)>> {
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

#[cfg(test)]
mod tests {
    use super::*;

    const MAX_POINTS_PER_SERIES: usize = super::super::MAX_POINTS_PER_SERIES;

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
    fn ranges() {
        assert_eq!(padded_range([].into_iter(), 0.05), (0.0, 1.0));
        let (a, b) = padded_range([2.0, 2.0].into_iter(), 0.05);
        assert!(a < 2.0 && b > 2.0);
        let (a, b) = padded_range([0.0].into_iter(), 0.05);
        assert!(a < 0.0 && b > 0.0);
        assert_eq!(padded_range([1.0, 3.0, f64::NAN, 1e301].into_iter().filter(|&x| usable(x)), 0.5), (0.0, 4.0));
    }
}
