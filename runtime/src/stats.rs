//! The one percentile rule of the workspace: the nearest rank `round((n - 1) q)` of the
//! sorted values. [`percentile`] reads it off a sorted slice; the lateness histogram
//! ([`crate::health::Lateness`]) uses [`rank`] to read it off its bins.

/// The 0-based rank of the `q` quantile among `n` sorted values (`n >= 1`, `q` in
/// [0, 1]): `round((n - 1) q)`, so 0 is the minimum and 1 the maximum.
pub fn rank(n: u64, q: f64) -> u64 {
    ((n.saturating_sub(1)) as f64 * q.clamp(0.0, 1.0)).round() as u64
}

/// The `q` quantile of `sorted` (ascending); NaN for no values.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[rank(sorted.len() as u64, q) as usize]
}

/// The finite values of `v`, sorted ascending: what [`percentile`] takes.
pub fn sorted_finite(mut v: Vec<f64>) -> Vec<f64> {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_by_hand() {
        // Ten values 1..=10: the median rank is round(4.5) = 5 (half away from zero),
        // the value 6; p90 is round(8.1) = 8, the value 9.
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), 6.0);
        assert_eq!(percentile(&v, 0.9), 9.0);
        assert_eq!((percentile(&v, 0.0), percentile(&v, 1.0)), (1.0, 10.0));
        assert_eq!(percentile(&[7.0], 0.99), 7.0);
        assert!(percentile(&[], 0.5).is_nan());
        assert_eq!(rank(101, 0.99), 99);
    }

    #[test]
    fn sorted_finite_drops_nan_and_infinities() {
        let v = sorted_finite(vec![3.0, f64::NAN, -1.0, f64::INFINITY, 2.0, f64::NEG_INFINITY]);
        assert_eq!(v, vec![-1.0, 2.0, 3.0]);
    }
}
