//! Frequency-domain analysis for the bilateral teleoperation scheme of
//! Pan, Canudas-de-Wit & Sename, "Predictive Controller Design for Bilateral
//! Teleoperation Systems With Time Varying Delays", one file per concern:
//!
//! * [`eigenvalues`] (here): spectrum of a real square matrix (Schur based).
//! * [`hinf_norm`] (`hinf.rs`): H-infinity norm of `G(s) = C (sI - A)^{-1} b` (single
//!   input, `D = 0`) computed two independent ways: Hamiltonian bisection and
//!   a dense frequency sweep; gamma_min of LMIs (10) and (12).
//! * [`passivity`] / [`passivity_lambda_min`] (`passivity.rs`): the passivity test
//!   `lambda_min(G(jw) + G(jw)^H) >= 0` of the target impedance two-port.
//! * [`report`] (`report.rs`): everything `teleop analyze` prints for one scenario.
//! * [`transparency`] (`transparency.rs`): impedances estimated from a recorded run
//!   (Welch spectra, H1, coherence) and the transparency errors between two of them.

mod hinf;
mod passivity;
mod report;
pub mod transparency;

pub use hinf::{hinf_norm, HinfNorm};
pub use nalgebra::Complex;
pub use passivity::{passivity, passivity_lambda_min, FrequencyGrid, Passivity};
pub use report::{report, Report};

use nalgebra::DMatrix;
use thiserror::Error;

type C64 = Complex<f64>;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
