//! The passivity test of the target impedance two-port.
//!
//! # Behaviour of the passivity test at the ends of the frequency axis
//!
//! `G(0) = 0`, so `lambda_min -> 0` as `w -> 0` and as `w -> inf`, but it
//! does so *from below* whenever the two-port is not reciprocal:
//!
//! * `w -> 0`: `G(jw) = jw K + O(w^2)` with the real matrix
//!   `K = [[(1-alpha)/Km, -beta/Km], [(1-alpha) Kw/(Km Ks), kf/Ks - beta Kw/(Km Ks)]]`.
//!   The diagonal of `G + G^H` is `O(w^2)` while the off-diagonal entry is
//!   `jw (K12 - K21)`, hence `lambda_min = -|K12 - K21| w + O(w^2)`.
//! * `w -> inf`: the `(1,2)` entry `-beta Ym s ~ -beta / (Mm s)` dominates
//!   the off-diagonal while the diagonal decays like `1/w^2`, hence
//!   `lambda_min = -beta / (Mm w) + O(1/w^2)`.
//!
//! For the paper's gains (Section V) both asymptotes are strictly negative,
//! so the negative band reported by [`passivity`] touches both ends of the
//! grid; that is a property of the model, not rounding noise.  Rounding noise
//! is suppressed by declaring a grid point negative only when
//! `lambda_min < -1e-12 * max(1, ||G(jw)||_F)`.

use super::{argmax, golden_max, log_grid, C64};
use crate::model::Params;

/// Relative threshold under which a negative `lambda_min` is treated as rounding.
const PASSIVITY_NEG_RTOL: f64 = 1e-12;
/// Relative tolerance of band-edge bisection in [`passivity`].
const EDGE_RTOL: f64 = 1e-9;

/// Log-spaced frequency grid (rad/s), endpoints included.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrequencyGrid {
    /// Lowest frequency, rad/s (> 0).
    pub w_min_rad_s: f64,
    /// Highest frequency, rad/s (> `w_min_rad_s`).
    pub w_max_rad_s: f64,
    /// Number of points (>= 2).
    pub points: usize,
}

impl Default for FrequencyGrid {
    /// `1e-4 ..= 1e4` rad/s with 200 001 points (25 000 per decade).
    fn default() -> Self {
        Self { w_min_rad_s: 1e-4, w_max_rad_s: 1e4, points: 200_001 }
    }
}

impl FrequencyGrid {
    fn frequencies(&self) -> Vec<f64> {
        assert!(
            self.points >= 2
                && self.w_min_rad_s > 0.0
                && self.w_max_rad_s > self.w_min_rad_s
                && self.w_max_rad_s.is_finite(),
            "FrequencyGrid needs 0 < w_min < w_max < inf and points >= 2, got {self:?}"
        );
        log_grid(self.w_min_rad_s, self.w_max_rad_s, self.points)
    }
}

/// Result of the passivity test of the target two-port.
#[derive(Debug, Clone, PartialEq)]
pub struct Passivity {
    /// Minimum of `lambda_min(G(jw) + G(jw)^H)` over the grid (polished by
    /// golden-section search between the neighbours of the grid minimum).
    pub min: f64,
    /// Frequency (rad/s) of `min`.
    pub min_w_rad_s: f64,
    /// Maximal frequency intervals `(lo, hi)` (rad/s) where
    /// `lambda_min < -1e-12 max(1, ||G(jw)||_F)`.  Interior edges are
    /// refined by bisection to 1e-9 relative; an edge equal to a grid end
    /// means the band continues beyond the grid.
    pub negative_bands_rad_s: Vec<(f64, f64)>,
    /// Grid that was used.
    pub grid: FrequencyGrid,
}

/// Entries of `G(jw)` of the target two-port `[vm; vs] = G [Fh; -Fe]`.
fn target_g(g: &Params, w: f64) -> [[C64; 2]; 2] {
    let s = C64::new(0.0, w);
    let ym = 1.0 / (s * s * g.mm + s * g.bm + g.km);
    let ys = 1.0 / (s * s * g.ms + s * g.bs + g.ks);
    let ww = s * g.bw + g.kw;
    let n = g.beta;
    [
        [ym * s * (1.0 - g.alpha), -ym * s * n],
        [ym * ys * ww * s * (1.0 - g.alpha), ys * s * g.kf - ys * ww * n * ym * s],
    ]
}

/// Smallest eigenvalue of the Hermitian `[[p, m], [conj(m), q]]`.
///
/// When the mean is positive `lambda_min = det / lambda_max` is used, which
/// avoids the cancellation of `mean - radius` for `lambda_min` near zero
/// (exactly the regime of the `w -> 0` and `w -> inf` asymptotes).
fn hermitian_lambda_min(p: f64, q: f64, m: C64) -> f64 {
    let mean = 0.5 * (p + q);
    let radius = (0.5 * (p - q)).hypot(m.norm());
    if mean > 0.0 {
        (p * q - m.norm_sqr()) / (mean + radius)
    } else {
        mean - radius
    }
}

/// `(lambda_min, negativity threshold)` at `w`.
fn lambda_and_threshold(g: &Params, w: f64) -> (f64, f64) {
    let m = target_g(g, w);
    let lam = hermitian_lambda_min(2.0 * m[0][0].re, 2.0 * m[1][1].re, m[0][1] + m[1][0].conj());
    let norm_f = m.iter().flatten().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
    (lam, PASSIVITY_NEG_RTOL * norm_f.max(1.0))
}

/// `lambda_min(G(jw) + G(jw)^H)` of the target two-port, in closed form for
/// the 2x2 Hermitian matrix.  Non-negative for all `w` iff the two-port is
/// passive.
pub fn passivity_lambda_min(g: &Params, w_rad_s: f64) -> f64 {
    lambda_and_threshold(g, w_rad_s).0
}

/// Passivity test of the target two-port over a log-spaced grid.
///
/// See the module documentation for the asymptotic behaviour at the grid
/// ends and the rounding threshold.
///
/// # Panics
///
/// Panics unless `0 < grid.w_min_rad_s < grid.w_max_rad_s < inf` and
/// `grid.points >= 2`.
pub fn passivity(g: &Params, grid: &FrequencyGrid) -> Passivity {
    let ws = grid.frequencies();
    let vals: Vec<(f64, f64)> = ws.iter().map(|&w| lambda_and_threshold(g, w)).collect();
    let is_neg = |w: f64| {
        let (l, t) = lambda_and_threshold(g, w);
        l < -t
    };

    let lams: Vec<f64> = vals.iter().map(|v| -v.0).collect();
    let k = argmax(&lams);
    let (mut min, mut min_w) = (vals[k].0, ws[k]);
    if k > 0 && k + 1 < ws.len() {
        let (w, neg_l) = golden_max(|w| -passivity_lambda_min(g, w), ws[k - 1], ws[k + 1]);
        if -neg_l < min {
            min = -neg_l;
            min_w = w;
        }
    }

    let neg: Vec<bool> = vals.iter().map(|&(l, t)| l < -t).collect();
    let last = ws.len() - 1;
    let mut bands = Vec::new();
    let mut i = 0;
    while i <= last {
        if !neg[i] {
            i += 1;
            continue;
        }
        let start = i;
        while i < last && neg[i + 1] {
            i += 1;
        }
        let end = i;
        let lo = if start == 0 { ws[0] } else { refine_edge(&is_neg, ws[start - 1], ws[start]) };
        let hi = if end == last { ws[last] } else { refine_edge(&is_neg, ws[end + 1], ws[end]) };
        bands.push((lo, hi));
        i += 1;
    }

    Passivity { min, min_w_rad_s: min_w, negative_bands_rad_s: bands, grid: *grid }
}

/// Bisection (geometric, since the grid is logarithmic) between a
/// non-negative point `w_pos` and a negative point `w_neg`.
fn refine_edge(is_neg: &impl Fn(f64) -> bool, mut w_pos: f64, mut w_neg: f64) -> f64 {
    for _ in 0..200 {
        let (lo, hi) = if w_pos < w_neg { (w_pos, w_neg) } else { (w_neg, w_pos) };
        if hi - lo <= EDGE_RTOL * lo {
            break;
        }
        let mid = (lo * hi).sqrt();
        if is_neg(mid) {
            w_neg = mid;
        } else {
            w_pos = mid;
        }
    }
    (w_pos * w_neg).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    fn paper_gains() -> Params {
        Params::default()
    }

    /// Eigenvalues of a 2x2 Hermitian matrix via the real symmetric 4x4
    /// embedding [[Re, -Im], [Im, Re]] (each eigenvalue appears twice).
    fn lambda_min_direct(g: &Params, w: f64) -> f64 {
        let m = target_g(g, w);
        let h = DMatrix::from_fn(2, 2, |i, j| m[i][j] + m[j][i].conj());
        let r = DMatrix::from_fn(4, 4, |i, j| {
            let z = h[(i % 2, j % 2)];
            match (i < 2, j < 2) {
                (true, true) | (false, false) => z.re,
                (true, false) => -z.im,
                (false, true) => z.im,
            }
        });
        r.symmetric_eigenvalues().min()
    }

    #[test]
    fn lambda_min_closed_form_matches_eigensolver() {
        let g = paper_gains();
        for &w in &[1e-2, 0.3, 1.0, 3.7, 10.0, 42.0, 300.0] {
            let a = passivity_lambda_min(&g, w);
            let b = lambda_min_direct(&g, w);
            assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "w {w}: {a} vs {b}");
        }
    }

    #[test]
    fn lambda_min_asymptotes() {
        let g = paper_gains();
        // w -> 0: lambda_min ~ -|K12 - K21| w, K12 = -beta/Km,
        // K21 = (1-alpha) Kw / (Km Ks); here |-0.5 - 0.03125| = 0.53125.
        let d = (-g.beta / g.km - (1.0 - g.alpha) * g.kw / (g.km * g.ks)).abs();
        assert!((d - 0.53125).abs() < 1e-15);
        let w = 1e-6;
        assert!(rel(passivity_lambda_min(&g, w), -d * w) < 1e-4);
        // w -> inf: lambda_min ~ -beta / (Mm w).
        let w = 1e6;
        assert!(rel(passivity_lambda_min(&g, w), -g.beta / (g.mm * w)) < 1e-3);
    }

    #[test]
    fn passive_case_has_no_bands() {
        // alpha = 1, beta = 0 leaves only G22 = kf Ys s, whose real part
        // kf Bs w^2 / |Ks - Ms w^2 + j Bs w|^2 is >= 0: lambda_min = 0.
        let g = Params { alpha: 1.0, beta: 0.0, ..paper_gains() };
        let p = passivity(&g, &FrequencyGrid::default());
        assert!(p.negative_bands_rad_s.is_empty(), "{p:?}");
        assert!(p.min.abs() < 1e-15, "{p:?}");
    }

    #[test]
    fn paper_passivity() {
        let g = paper_gains();
        let grid = FrequencyGrid::default();
        let p = passivity(&g, &grid);
        // Both asymptotes are negative (see module docs), so the first band
        // starts at the grid minimum and the last ends at the grid maximum.
        let bands = &p.negative_bands_rad_s;
        assert!(!bands.is_empty());
        assert_eq!(bands[0].0, grid.w_min_rad_s);
        assert_eq!(bands[bands.len() - 1].1, grid.w_max_rad_s);
        assert!(p.min < 0.0);
        assert!(rel(passivity_lambda_min(&g, p.min_w_rad_s), p.min) < 1e-12);
        // Edges of interior bands are zero crossings of lambda_min.
        for w in bands.iter().flat_map(|&(lo, hi)| [lo, hi]) {
            if w != grid.w_min_rad_s && w != grid.w_max_rad_s {
                let below = passivity_lambda_min(&g, w * (1.0 - 1e-8));
                let above = passivity_lambda_min(&g, w * (1.0 + 1e-8));
                assert!(below * above <= 0.0 || below.abs().min(above.abs()) < 1e-10);
            }
        }
    }
}
