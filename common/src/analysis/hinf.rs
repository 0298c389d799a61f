//! The H-infinity norm of a single-input realization, two independent ways (Hamiltonian
//! bisection and a polished frequency sweep): gamma_min of LMIs (10) and (12).

use super::{argmax, eigenvalues, golden_max, log_grid, AnalysisError, C64};
use nalgebra::{DMatrix, DVector};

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
/// Loose because a pair of imaginary eigenvalues about to coalesce (gamma close
/// to the norm) is ill conditioned, its computed real parts of order
/// `sqrt(eps) ||H||`: a test relative to `|lambda|` would miss them and make
/// bisection overestimate. False candidates are harmless because every
/// candidate is verified by evaluating `sigma_max(G(jw))` (see
/// `certify_below`), so only a missed eigenvalue could cause an error.
const IMAG_AXIS_RTOL: f64 = 1e-6;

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

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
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
}
