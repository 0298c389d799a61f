//! Frequency-domain analysis for the bilateral teleoperation scheme of
//! Pan, Canudas-de-Wit & Sename, "Predictive Controller Design for Bilateral
//! Teleoperation Systems With Time Varying Delays".
//!
//! Three tools are provided:
//!
//! * [`eigenvalues`]: spectrum of a real square matrix (Schur based).
//! * [`hinf_norm`]: H-infinity norm of `G(s) = C (sI - A)^{-1} b` (single
//!   input, `D = 0`) computed two independent ways: Hamiltonian bisection and
//!   a dense frequency sweep.
//! * [`passivity`] / [`passivity_lambda_min`]: the passivity test
//!   `lambda_min(G(jw) + G(jw)^H) >= 0` of the target impedance two-port.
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

pub use nalgebra::Complex;
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

type C64 = Complex<f64>;

/// Number of log-spaced points of the H-infinity frequency sweep (plus `w = 0`).
const SWEEP_POINTS: usize = 20_001;
/// Sweep range of [`hinf_norm`], rad/s.
const SWEEP_W_MIN: f64 = 1e-4;
/// Sweep range of [`hinf_norm`], rad/s.
const SWEEP_W_MAX: f64 = 1e4;
/// Relative tolerance of the Hamiltonian bisection.
const HINF_RTOL: f64 = 1e-9;
/// Loose tolerance (relative to `||H||_F`) for an eigenvalue of the
/// Hamiltonian to count as a *candidate* imaginary-axis eigenvalue.
///
/// Why loose: a pair of imaginary eigenvalues about to coalesce (gamma close
/// to the norm) is ill conditioned and its computed real parts are of order
/// `sqrt(eps) ||H||`, so a tight test such as `1e-8 |lambda|` misses them and
/// makes bisection overestimate (measured: for `zeta = 1e-3, wn = 100` at
/// `gamma = (1 - 1e-10) ||G||` the computed `|Re|/|lambda|` is ~2e-8 while
/// `|Re|/||H||_F` stays ~1e-10 for `zeta` down to 1e-3).  False candidates are harmless because every
/// candidate is verified by evaluating `sigma_max(G(jw))` (see
/// `certify_below`), so only a missed eigenvalue could cause an error.
const IMAG_AXIS_RTOL: f64 = 1e-6;
/// Relative threshold under which a negative `lambda_min` is treated as rounding.
const PASSIVITY_NEG_RTOL: f64 = 1e-12;
/// Relative tolerance of band-edge bisection in [`passivity`].
const EDGE_RTOL: f64 = 1e-9;

/// Errors of the analysis functions.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AnalysisError {
    /// `A` is not square or is empty.
    #[error("A must be square and non-empty, got {rows}x{cols}")]
    NotSquare {
        /// Rows of `A`.
        rows: usize,
        /// Columns of `A`.
        cols: usize,
    },
    /// `b` or `C` do not conform with `A`.
    #[error("dimension mismatch: A is {n}x{n}, b has {b_len} entries, C is {c_rows}x{c_cols}")]
    DimensionMismatch {
        /// State dimension.
        n: usize,
        /// Length of `b`.
        b_len: usize,
        /// Rows of `C`.
        c_rows: usize,
        /// Columns of `C`.
        c_cols: usize,
    },
    /// Some entry of `A`, `b` or `C` is NaN or infinite.
    #[error("A, b and C must have finite entries")]
    NonFinite,
    /// `A` has an eigenvalue with non-negative real part; the H-infinity norm
    /// (and the Hamiltonian test) is only meaningful for Hurwitz `A`.
    #[error("A is not Hurwitz: eigenvalue {re}{im:+}i has non-negative real part")]
    Unstable {
        /// Real part of the offending eigenvalue.
        re: f64,
        /// Imaginary part of the offending eigenvalue.
        im: f64,
    },
    /// The Hamiltonian bisection could not bracket the norm.
    #[error("H-infinity bisection failed: {0}")]
    Bisection(&'static str),
}

/// Eigenvalues of the real square matrix `a`, sorted by real part
/// descending, ties broken by imaginary part descending (so the `+i` member
/// of a conjugate pair comes first).
///
/// # Panics
///
/// Panics if `a` is not square (nalgebra's Schur decomposition requires it).
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let mut v: Vec<C64> = a.complex_eigenvalues().iter().copied().collect();
    v.sort_by(|x, y| y.re.total_cmp(&x.re).then(y.im.total_cmp(&x.im)));
    v
}

/// H-infinity norm of `G(s) = C (sI - A)^{-1} b` computed two ways.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinfNorm {
    /// Hamiltonian bisection value (relative tolerance 1e-9).
    pub bisection: f64,
    /// Largest `sigma_max(G(jw))` found by the frequency sweep.
    pub sweep: f64,
    /// Frequency (rad/s) at which the sweep maximum was found (`0` for DC).
    pub peak_w_rad_s: f64,
}

/// H-infinity norm of `G(s) = C (sI - A)^{-1} b` (single input, `D = 0`).
///
/// * `sweep`: maximum of `||C (jwI - A)^{-1} b||_2` (the only non-zero
///   singular value for one input) over `w = 0` and 20 001 log-spaced points
///   in `[1e-4, 1e4]` rad/s, each obtained by a complex LU solve.  The grid
///   maximum is then polished by a golden-section search between its two
///   neighbouring grid points, because a grid alone gives a lightly damped
///   peak only to about 1e-5 relative.
/// * `bisection`: Hamiltonian bisection.  For Hurwitz `A`, `gamma` is below
///   the norm iff `H(gamma) = [[A, b b^T/gamma^2], [-C^T C, -A^T]]` has an
///   imaginary eigenvalue.  The bracket starts at
///   `max(sigma_max(G(0)), sweep) (1 - 1e-9)` (a certified lower bound, as
///   both are attained gains) with the upper bound found by doubling.  Each
///   "below" verdict is certified by an actual gain evaluation exceeding
///   `gamma` at a candidate frequency or at a midpoint between two candidate
///   frequencies (Bruinsma–Steinbuch), so the result is robust to the
///   tolerance of the imaginary-axis test.  A peak missed by the sweep (e.g.
///   outside the grid) is still found by the bisection.
///
/// # Errors
///
/// [`AnalysisError::NotSquare`], [`AnalysisError::DimensionMismatch`],
/// [`AnalysisError::NonFinite`] for malformed input,
/// [`AnalysisError::Unstable`] if some eigenvalue of `A` has `Re >= 0`.
pub fn hinf_norm(a: &DMatrix<f64>, b: &DVector<f64>, c: &DMatrix<f64>) -> Result<HinfNorm, AnalysisError> {
    let fr = FreqResp::new(a, b, c)?;
    let (sweep, peak_w_rad_s) = fr.sweep(SWEEP_POINTS);
    let lower = fr.gain(0.0).max(sweep);
    if lower == 0.0 {
        // A rational G vanishing on a whole interval is identically zero.
        return Ok(HinfNorm { bisection: 0.0, sweep, peak_w_rad_s });
    }
    let bisection = fr.bisect(lower * (1.0 - HINF_RTOL))?;
    Ok(HinfNorm { bisection, sweep, peak_w_rad_s })
}

/// Validated real realization plus its complex copy for frequency response.
struct FreqResp<'a> {
    a: &'a DMatrix<f64>,
    b: &'a DVector<f64>,
    c: &'a DMatrix<f64>,
    ac: DMatrix<C64>,
    bc: DVector<C64>,
    cc: DMatrix<C64>,
}

impl<'a> FreqResp<'a> {
    fn new(a: &'a DMatrix<f64>, b: &'a DVector<f64>, c: &'a DMatrix<f64>) -> Result<Self, AnalysisError> {
        let n = a.nrows();
        if n == 0 || a.ncols() != n {
            return Err(AnalysisError::NotSquare { rows: a.nrows(), cols: a.ncols() });
        }
        if b.len() != n || c.ncols() != n || c.nrows() == 0 {
            return Err(AnalysisError::DimensionMismatch { n, b_len: b.len(), c_rows: c.nrows(), c_cols: c.ncols() });
        }
        let finite = |x: &f64| x.is_finite();
        if !(a.iter().all(finite) && b.iter().all(finite) && c.iter().all(finite)) {
            return Err(AnalysisError::NonFinite);
        }
        // Sorted by real part descending: the first one decides stability.
        if let Some(l) = eigenvalues(a).first() {
            if l.re >= 0.0 {
                return Err(AnalysisError::Unstable { re: l.re, im: l.im });
            }
        }
        let to_c = |x: &f64| C64::new(*x, 0.0);
        Ok(Self { a, b, c, ac: a.map(|x| to_c(&x)), bc: b.map(|x| to_c(&x)), cc: c.map(|x| to_c(&x)) })
    }

    /// `||C (jwI - A)^{-1} b||_2`, via a complex LU solve (no inverse).
    fn gain(&self, w: f64) -> f64 {
        let n = self.ac.nrows();
        let m = DMatrix::from_fn(n, n, |i, j| {
            let d = if i == j { C64::new(0.0, w) } else { C64::new(0.0, 0.0) };
            d - self.ac[(i, j)]
        });
        match m.lu().solve(&self.bc) {
            Some(x) => (&self.cc * x).norm(),
            // Only possible if jw is an eigenvalue of A, excluded for Hurwitz A.
            None => f64::INFINITY,
        }
    }

    /// Grid maximum of the gain, polished between the neighbouring grid points.
    fn sweep(&self, points: usize) -> (f64, f64) {
        let mut ws = Vec::with_capacity(points + 1);
        ws.push(0.0);
        ws.extend(log_grid(SWEEP_W_MIN, SWEEP_W_MAX, points));
        let gains: Vec<f64> = ws.iter().map(|&w| self.gain(w)).collect();
        let k = argmax(&gains);
        let (mut best, mut best_w) = (gains[k], ws[k]);
        if k > 0 && k + 1 < ws.len() {
            let (w, g) = golden_max(|w| self.gain(w), ws[k - 1], ws[k + 1]);
            if g > best {
                best = g;
                best_w = w;
            }
        }
        (best, best_w)
    }

    fn hamiltonian(&self, gamma: f64) -> DMatrix<f64> {
        let n = self.a.nrows();
        let mut h = DMatrix::zeros(2 * n, 2 * n);
        h.view_mut((0, 0), (n, n)).copy_from(self.a);
        h.view_mut((0, n), (n, n)).copy_from(&(self.b * self.b.transpose() / (gamma * gamma)));
        h.view_mut((n, 0), (n, n)).copy_from(&(-(self.c.transpose() * self.c)));
        h.view_mut((n, n), (n, n)).copy_from(&(-self.a.transpose()));
        h
    }

    /// `Some(sigma)` with `sigma > gamma` an attained gain if `gamma` is
    /// certified to be below the norm, `None` otherwise.
    ///
    /// Between two consecutive imaginary-axis eigenvalues `j w_i` of
    /// `H(gamma)` the sign of `sigma_max(G(jw)) - gamma` is constant, so
    /// evaluating at the candidates and at the midpoints of consecutive
    /// (signed, sorted) candidates finds every interval where the gain
    /// exceeds `gamma`; the pair `+-w` gives the midpoint `0` for a DC peak.
    fn certify_below(&self, gamma: f64) -> Option<f64> {
        let h = self.hamiltonian(gamma);
        let tol = IMAG_AXIS_RTOL * h.norm().max(f64::MIN_POSITIVE);
        let mut ws: Vec<f64> = h.complex_eigenvalues().iter().filter(|l| l.re.abs() <= tol).map(|l| l.im).collect();
        if ws.is_empty() {
            return None;
        }
        ws.sort_by(f64::total_cmp);
        let mids: Vec<f64> = ws.windows(2).map(|p| 0.5 * (p[0] + p[1])).collect();
        let best = ws.iter().chain(mids.iter()).map(|w| self.gain(w.abs())).fold(f64::NEG_INFINITY, f64::max);
        (best > gamma).then_some(best)
    }

    /// Hamiltonian bisection starting from the certified lower bound `lower`.
    fn bisect(&self, lower: f64) -> Result<f64, AnalysisError> {
        let mut lo = lower.max(0.0);
        let mut hi = if lo > 0.0 { 2.0 * lo } else { 1.0 };
        let mut doublings = 0;
        while let Some(s) = self.certify_below(hi) {
            lo = lo.max(s);
            hi = 2.0 * hi.max(s);
            doublings += 1;
            if doublings > 200 || !hi.is_finite() {
                return Err(AnalysisError::Bisection("no finite upper bound found"));
            }
        }
        for _ in 0..500 {
            if hi - lo <= HINF_RTOL * hi {
                break;
            }
            let mid = 0.5 * (lo + hi);
            match self.certify_below(mid) {
                Some(s) => {
                    lo = s.max(mid);
                    // A certified gain above `hi` means an eigenvalue was
                    // missed at `hi`; re-open the bracket instead of
                    // returning a wrong upper bound.
                    if lo >= hi {
                        hi = 2.0 * lo;
                    }
                }
                None => hi = mid,
            }
        }
        Ok(0.5 * (lo + hi))
    }
}

/// `n` log-spaced points from `w_min` to `w_max` inclusive.
fn log_grid(w_min: f64, w_max: f64, n: usize) -> Vec<f64> {
    let (l0, l1) = (w_min.ln(), w_max.ln());
    let step = (l1 - l0) / (n - 1) as f64;
    (0..n)
        .map(|i| match i {
            0 => w_min,
            i if i == n - 1 => w_max,
            i => (l0 + step * i as f64).exp(),
        })
        .collect()
}

fn argmax(v: &[f64]) -> usize {
    v.iter().enumerate().fold((0, f64::NEG_INFINITY), |(k, m), (i, &x)| if x > m { (i, x) } else { (k, m) }).0
}

/// Golden-section search for the maximum of `f` on `[lo, hi]`; returns the
/// best point seen.  Used only on a bracket of two grid cells, where `f` is
/// unimodal to grid resolution.
fn golden_max(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> (f64, f64) {
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let mut x1 = hi - r * (hi - lo);
    let mut x2 = lo + r * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..200 {
        if hi - lo <= 1e-13 * hi.abs().max(f64::MIN_POSITIVE) {
            break;
        }
        if f1 >= f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - r * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + r * (hi - lo);
            f2 = f(x2);
        }
    }
    if f1 >= f2 {
        (x1, f1)
    } else {
        (x2, f2)
    }
}

/// Gains of the target master/slave impedances and coordination filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetGains {
    /// Master target mass `Mm`.
    pub mm: f64,
    /// Master target damping `Bm`.
    pub bm: f64,
    /// Master target stiffness `Km`.
    pub km: f64,
    /// Force-sharing factor `alpha`.
    pub alpha: f64,
    /// Force-scaling factor `beta` (`N = beta`).
    pub beta: f64,
    /// Slave target mass `Ms`.
    pub ms: f64,
    /// Slave target damping `Bs`.
    pub bs: f64,
    /// Slave target stiffness `Ks`.
    pub ks: f64,
    /// Slave force gain `kf`.
    pub kf: f64,
    /// Coordination damping `Bw` of `W = Bw s + Kw`.
    pub bw: f64,
    /// Coordination stiffness `Kw` of `W = Bw s + Kw`.
    pub kw: f64,
}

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
fn target_g(g: &TargetGains, w: f64) -> [[C64; 2]; 2] {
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
fn lambda_and_threshold(g: &TargetGains, w: f64) -> (f64, f64) {
    let m = target_g(g, w);
    let lam = hermitian_lambda_min(2.0 * m[0][0].re, 2.0 * m[1][1].re, m[0][1] + m[1][0].conj());
    let norm_f = m.iter().flatten().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
    (lam, PASSIVITY_NEG_RTOL * norm_f.max(1.0))
}

/// `lambda_min(G(jw) + G(jw)^H)` of the target two-port, in closed form for
/// the 2x2 Hermitian matrix.  Non-negative for all `w` iff the two-port is
/// passive.
pub fn passivity_lambda_min(g: &TargetGains, w_rad_s: f64) -> f64 {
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
pub fn passivity(g: &TargetGains, grid: &FrequencyGrid) -> Passivity {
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

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    fn paper_gains() -> TargetGains {
        TargetGains {
            mm: 0.03,
            bm: 0.5,
            km: 2.0,
            alpha: 0.5,
            beta: 1.0,
            ms: 0.04,
            bs: 0.5,
            ks: 4.0,
            kf: 2.0,
            bw: 0.2,
            kw: 0.5,
        }
    }

    fn slave() -> (DMatrix<f64>, DVector<f64>) {
        (DMatrix::from_row_slice(2, 2, &[0.0, -100.0, 1.0, -22.5]), DVector::from_vec(vec![-5.0, 0.0]))
    }

    fn master() -> (DMatrix<f64>, DVector<f64>) {
        let d = 0.03;
        let (a0, a1, a2, a3) = (1.5 / d, 6.25 / d, 3.28 / d, 0.59 / d);
        #[rustfmt::skip]
        let a = DMatrix::from_row_slice(4, 4, &[
            0.0, 0.0, 0.0, -a0,
            1.0, 0.0, 0.0, -a1,
            0.0, 1.0, 0.0, -a2,
            0.0, 0.0, 1.0, -a3,
        ]);
        (a, DVector::from_vec(vec![0.5 / d, 1.5 / d, 0.5 / d, 0.0]))
    }

    fn last_row(n: usize) -> DMatrix<f64> {
        DMatrix::from_fn(1, n, |_, j| if j == n - 1 { 1.0 } else { 0.0 })
    }

    #[test]
    fn eigenvalues_sorted() {
        // Block diag(-1, [[-2, 3], [-3, -2]]): eigenvalues -1, -2 +- 3i.
        #[rustfmt::skip]
        let a = DMatrix::from_row_slice(3, 3, &[
            -2.0, 3.0, 0.0,
            -3.0, -2.0, 0.0,
            0.0, 0.0, -1.0,
        ]);
        let e = eigenvalues(&a);
        let want = [C64::new(-1.0, 0.0), C64::new(-2.0, 3.0), C64::new(-2.0, -3.0)];
        for (x, y) in e.iter().zip(want.iter()) {
            assert!((x - y).norm() < 1e-12, "{e:?}");
        }
    }

    #[test]
    fn first_order() {
        // G = 1/(s+2): |G(jw)| = 1/sqrt(w^2+4), max 0.5 at w = 0.
        let a = DMatrix::from_element(1, 1, -2.0);
        let b = DVector::from_element(1, 1.0);
        let c = DMatrix::from_element(1, 1, 1.0);
        let h = hinf_norm(&a, &b, &c).unwrap();
        assert!(rel(h.bisection, 0.5) < 1e-8, "{h:?}");
        assert!(rel(h.sweep, 0.5) < 1e-14, "{h:?}");
        assert_eq!(h.peak_w_rad_s, 0.0);
    }

    fn resonant(zeta: f64, wn: f64) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>) {
        // Controllable canonical form of wn^2 / (s^2 + 2 zeta wn s + wn^2).
        (
            DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -wn * wn, -2.0 * zeta * wn]),
            DVector::from_vec(vec![0.0, wn * wn]),
            DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        )
    }

    #[test]
    fn second_order_resonance() {
        let (zeta, wn) = (0.1, 10.0);
        let (a, b, c) = resonant(zeta, wn);
        let peak = 1.0 / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
        let w_peak = wn * (1.0 - 2.0 * zeta * zeta).sqrt();
        let h = hinf_norm(&a, &b, &c).unwrap();
        assert!(rel(h.bisection, peak) < 1e-6, "{h:?} vs {peak}");
        assert!(rel(h.sweep, peak) < 1e-6, "{h:?} vs {peak}");
        assert!(rel(h.peak_w_rad_s, w_peak) < 1e-5, "{h:?} vs {w_peak}");
    }

    #[test]
    fn bisection_alone_finds_peak_from_dc_bound() {
        // Start from the DC gain 1 only, so the sweep cannot help: the
        // Hamiltonian test must climb to the resonant peak by itself.
        for &(zeta, wn) in &[(0.1, 10.0), (0.01, 3.0), (0.3, 1000.0), (0.001, 100.0)] {
            let (a, b, c) = resonant(zeta, wn);
            let fr = FreqResp::new(&a, &b, &c).unwrap();
            let peak = 1.0 / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
            let g = fr.bisect(fr.gain(0.0)).unwrap();
            assert!(rel(g, peak) < 2e-9, "zeta {zeta} wn {wn}: {g} vs {peak}");
        }
    }

    #[test]
    fn imaginary_axis_test_near_the_norm() {
        let (zeta, wn) = (0.1, 10.0);
        let (a, b, c) = resonant(zeta, wn);
        let fr = FreqResp::new(&a, &b, &c).unwrap();
        let peak = 1.0 / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
        assert!(fr.certify_below(peak * (1.0 - 1e-8)).is_some());
        assert!(fr.certify_below(peak * (1.0 + 1e-8)).is_none());
        assert!(fr.certify_below(peak * 0.5).is_some());
        assert!(fr.certify_below(peak * 2.0).is_none());
        // Sharp resonance very close to the norm: the coalescing imaginary
        // pair has |Re| ~ 2e-8 |lambda|, which a 1e-8 |lambda| test misses.
        let (zeta, wn) = (0.001, 100.0);
        let (a, b, c) = resonant(zeta, wn);
        let fr = FreqResp::new(&a, &b, &c).unwrap();
        let peak = 1.0 / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
        assert!(fr.certify_below(peak * (1.0 - 1e-10)).is_some());
        assert!(fr.certify_below(peak * (1.0 + 1e-8)).is_none());
    }

    #[test]
    fn slave_model() {
        let (a, b) = slave();
        // DC state -A^{-1} b: A^{-1} = [[-22.5, 100], [-1, 0]] / 100, so
        // -A^{-1} b = -[112.5, 5]/100 = [-1.125, -0.05].
        let dc_full = (1.125f64.powi(2) + 0.05f64.powi(2)).sqrt();
        let h = hinf_norm(&a, &b, &DMatrix::identity(2, 2)).unwrap();
        // |G|^2 = 25 (w^2 + 507.25) / (w^4 + 306.25 w^2 + 1e4): with x = w^2
        // the derivative numerator is -x^2 - 1014.5 x + (1e4 - 507.25*306.25),
        // negative for x >= 0, so the peak is at w = 0.
        assert!(rel(h.sweep, dc_full) < 1e-14, "{h:?}");
        assert!(rel(h.bisection, dc_full) < 2e-9, "{h:?}");
        assert_eq!(h.peak_w_rad_s, 0.0);

        // x2 = -5 / (s^2 + 22.5 s + 100): overdamped (zeta = 1.125), so the
        // peak is the DC value 0.05.
        let h = hinf_norm(&a, &b, &last_row(2)).unwrap();
        assert!(rel(h.sweep, 0.05) < 1e-14, "{h:?}");
        assert!(rel(h.bisection, 0.05) < 2e-9, "{h:?}");
        assert_eq!(h.peak_w_rad_s, 0.0);

        // Frequency response against the hand-derived magnitude.
        let c = last_row(2);
        let fr = FreqResp::new(&a, &b, &c).unwrap();
        let w: f64 = 7.0;
        let want = 5.0 / ((100.0 - w * w).powi(2) + (22.5 * w).powi(2)).sqrt();
        assert!(rel(fr.gain(w), want) < 1e-13);
    }

    #[test]
    fn master_model() {
        let (a, b) = master();
        assert!(eigenvalues(&a).iter().all(|l| l.re < 0.0));
        // DC state from A x = -b row by row (observable canonical form):
        // x4 = c0/a0 = 1/3, x1 = a1/3 - c1 = 175/9, x2 = a2/3 - c2 = 178/9,
        // x3 = a3/3 - c3 = 59/9, so ||x|| = sqrt(65799)/9 ~ 28.5015.
        let dc_full = 65799f64.sqrt() / 9.0;
        let fr_c = DMatrix::identity(4, 4);
        let fr = FreqResp::new(&a, &b, &fr_c).unwrap();
        assert!(rel(fr.gain(0.0), dc_full) < 1e-12);
        let h = hinf_norm(&a, &b, &fr_c).unwrap();
        assert!(h.sweep >= dc_full * (1.0 - 1e-12));
        assert!(rel(h.bisection, h.sweep) < 1e-6, "{h:?}");

        let h1 = hinf_norm(&a, &b, &last_row(4)).unwrap();
        assert!(h1.sweep >= (1.0 / 3.0) * (1.0 - 1e-12), "{h1:?}");
        assert!(rel(h1.bisection, h1.sweep) < 1e-6, "{h1:?}");
        // The Hamiltonian alone, from the DC bound, agrees too.
        let c1 = last_row(4);
        let fr1 = FreqResp::new(&a, &b, &c1).unwrap();
        assert!(rel(fr1.bisect(fr1.gain(0.0)).unwrap(), h1.sweep) < 1e-6);
        assert!(rel(fr.bisect(fr.gain(0.0)).unwrap(), h.sweep) < 1e-6);
    }

    #[test]
    fn unstable_rejected() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 2.0, -1.0]); // eigenvalues 1, -2
        let b = DVector::from_vec(vec![0.0, 1.0]);
        let c = DMatrix::identity(2, 2);
        let e = hinf_norm(&a, &b, &c).unwrap_err();
        match e {
            AnalysisError::Unstable { re, im } => {
                assert!((re - 1.0).abs() < 1e-12 && im == 0.0);
            }
            other => panic!("unexpected {other:?}"),
        }
        let msg = e.to_string();
        assert!(msg.contains("not Hurwitz") && msg.contains("eigenvalue 0.99"), "{msg}");
        assert!(!msg.contains('\n'));
        // Marginal (Re = 0) is rejected as well.
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        assert!(matches!(hinf_norm(&a, &b, &c), Err(AnalysisError::Unstable { .. })));
        // Malformed input.
        let b3 = DVector::from_vec(vec![0.0, 1.0, 0.0]);
        assert!(matches!(hinf_norm(&DMatrix::identity(2, 2), &b3, &c), Err(AnalysisError::DimensionMismatch { .. })));
    }

    /// Eigenvalues of a 2x2 Hermitian matrix via the real symmetric 4x4
    /// embedding [[Re, -Im], [Im, Re]] (each eigenvalue appears twice).
    fn lambda_min_direct(g: &TargetGains, w: f64) -> f64 {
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
        let g = TargetGains { alpha: 1.0, beta: 0.0, ..paper_gains() };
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

// ---------------------------------------------------------------------------
// The paper's analysis of one scenario's models.
// ---------------------------------------------------------------------------

use crate::model::{Models, Params};

impl From<&Params> for TargetGains {
    fn from(p: &Params) -> Self {
        Self {
            mm: p.mm,
            bm: p.bm,
            km: p.km,
            alpha: p.alpha,
            beta: p.beta,
            ms: p.ms,
            bs: p.bs,
            ks: p.ks,
            kf: p.kf,
            bw: p.bw,
            kw: p.kw,
        }
    }
}

/// Everything `teleop analyze` reports for one set of models.
#[derive(Debug, Clone)]
pub struct Report {
    pub eig_am: Vec<Complex<f64>>,
    pub eig_as: Vec<Complex<f64>>,
    /// gamma_min of LMI (10): `||(sI - Am)^-1 bf||inf`, full state out (Theorem 1).
    pub gamma_master: HinfNorm,
    /// gamma_min of LMI (12): `||(sI - As)^-1 bns||inf`, full state out (Theorem 2).
    pub gamma_slave: HinfNorm,
    /// The same norms with only the position `c z` as output, for comparison.
    pub gamma_master_position: HinfNorm,
    pub gamma_slave_position: HinfNorm,
    pub passivity: Passivity,
}

fn dynamic<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_iterator(R, C, m.iter().copied())
}

fn last_row(n: usize) -> DMatrix<f64> {
    DMatrix::from_fn(1, n, |_, j| if j + 1 == n { 1.0 } else { 0.0 })
}

/// Eigenvalues, gamma_min of (10) and (12), and the passivity test on `grid`.
pub fn report(m: &Models, grid: &FrequencyGrid) -> Result<Report, AnalysisError> {
    let (am, a_s) = (dynamic(&m.am), dynamic(&m.a_s));
    let bf = DVector::from_column_slice(m.bf.as_slice());
    let bns = DVector::from_column_slice(m.bns.as_slice());
    Ok(Report {
        eig_am: eigenvalues(&am),
        eig_as: eigenvalues(&a_s),
        gamma_master: hinf_norm(&am, &bf, &DMatrix::identity(4, 4))?,
        gamma_slave: hinf_norm(&a_s, &bns, &DMatrix::identity(2, 2))?,
        gamma_master_position: hinf_norm(&am, &bf, &last_row(4))?,
        gamma_slave_position: hinf_norm(&a_s, &bns, &last_row(2))?,
        passivity: passivity(&TargetGains::from(&m.params), grid),
    })
}
