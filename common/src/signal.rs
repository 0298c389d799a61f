//! Exogenous force signals of time: the operator's external force `Fhext` and the
//! additive disturbances of case (iii).

use crate::pwl::PiecewiseLinear;

/// A force (N) as a known function of time.
#[derive(Debug, Clone, PartialEq)]
pub enum Signal {
    /// Identically zero.
    Zero,
    /// `offset + amplitude sin(omega t + phase)`.
    Sine { amplitude: f64, omega_rad_s: f64, phase_rad: f64, offset: f64 },
    /// Piecewise-linear samples, held at the ends.
    Trace(PiecewiseLinear),
    /// A logarithmic chirp ([`Chirp`]).
    Chirp(Chirp),
    /// Set from outside the node (a haptic device or joystick publishing on a key); the
    /// node holds the latest value. Evaluates to 0 where no such input exists.
    External,
}

impl Signal {
    /// The value at time `t_s` (s).
    #[inline]
    pub fn at(&self, t_s: f64) -> f64 {
        match self {
            Signal::Zero => 0.0,
            Signal::Sine { amplitude, omega_rad_s, phase_rad, offset } => {
                offset + amplitude * (omega_rad_s * t_s + phase_rad).sin()
            }
            Signal::Trace(p) => p.at(t_s),
            Signal::Chirp(c) => c.at(t_s),
            Signal::External => 0.0,
        }
    }
}

/// `offset + amplitude sin(phi(t - start_s))` for `t` in `[start_s, start_s + sweep_s]`,
/// with the instantaneous frequency `f0 k^(tau / sweep_s)`, `k = f1 / f0`, so that
/// `phi(tau) = 2 pi f0 sweep_s (k^(tau / sweep_s) - 1) / ln k` (linear when `k = 1`);
/// zero before the sweep and `offset` after it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chirp {
    pub amplitude: f64,
    pub f0_hz: f64,
    pub f1_hz: f64,
    pub start_s: f64,
    pub sweep_s: f64,
    pub offset: f64,
}

impl Chirp {
    /// The value at time `t_s` (s).
    pub fn at(&self, t_s: f64) -> f64 {
        let tau = t_s - self.start_s;
        if tau < 0.0 {
            return 0.0;
        }
        if tau > self.sweep_s {
            return self.offset;
        }
        let k = self.f1_hz / self.f0_hz;
        let phi = if (k - 1.0).abs() < 1e-12 {
            std::f64::consts::TAU * self.f0_hz * tau
        } else {
            std::f64::consts::TAU * self.f0_hz * self.sweep_s * (k.powf(tau / self.sweep_s) - 1.0) / k.ln()
        };
        self.offset + self.amplitude * phi.sin()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The chirp's phase advances at its instantaneous frequency: `f0` at the start,
    /// `f1` at the end, their geometric mean half way.
    #[test]
    fn a_chirp_sweeps_from_f0_to_f1() {
        let c = Chirp { amplitude: 1.0, f0_hz: 0.1, f1_hz: 10.0, start_s: 2.0, sweep_s: 40.0, offset: 0.5 };
        let phase = |tau: f64| {
            let k: f64 = 100.0;
            std::f64::consts::TAU * 0.1 * 40.0 * (k.powf(tau / 40.0) - 1.0) / k.ln()
        };
        let freq = |tau: f64| (phase(tau + 1e-6) - phase(tau - 1e-6)) / 2e-6 / std::f64::consts::TAU;
        assert!((freq(1e-5) - 0.1).abs() < 1e-4 && (freq(40.0 - 1e-5) - 10.0).abs() < 1e-3);
        assert!((freq(20.0) - 1.0).abs() < 1e-4);
        assert_eq!(c.at(1.0), 0.0);
        assert_eq!(c.at(2.0), 0.5);
        assert_eq!(c.at(50.0), 0.5);
        assert!((c.at(2.0 + 7.3) - (0.5 + phase(7.3).sin())).abs() < 1e-12);
    }
}
