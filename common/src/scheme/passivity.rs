//! The time-domain passivity observer and controllers of one port, and the energy-limited
//! drift compensation of a slave's reference offset, shared by [`super::tdpa`] and
//! [`super::proposed_passive`]. docs/model.md, "Time-domain passivity", gives the
//! equations.

use crate::error::FieldError;
use serde::Deserialize;

/// How a slave whose passivity controller shifts its reference brings it back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriftMode {
    /// The offset the admittance controller accumulates stays.
    None,
    /// A velocity `v_dc = drift_gain delta`, at most `drift_limit` in magnitude, pulls the
    /// offset `delta` back towards zero, spending only the energy the port's observer
    /// has in hand (Artigas, Ryu, Preusche, Hirzinger 2010).
    Energy,
}

/// The drift compensation of a slave port: its kind, gain `k_dc` (1/s) and bound
/// (rad/s) on the compensating velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriftCompensation {
    pub mode: DriftMode,
    pub gain: f64,
    pub limit: f64,
}

impl DriftCompensation {
    /// The compensation as written, checked: the gain finite and not negative, the bound
    /// finite and positive; the error names `drift_gain` or `drift_limit`.
    pub fn checked(mode: DriftMode, gain: f64, limit: f64) -> Result<Self, FieldError> {
        if !(gain.is_finite() && gain >= 0.0) {
            return Err(FieldError::new("drift_gain", format!("must be a finite number, not negative, got {gain}")));
        }
        if !(limit.is_finite() && limit > 0.0) {
            return Err(FieldError::new("drift_limit", format!("must be a finite positive number, got {limit}")));
        }
        Ok(Self { mode, gain, limit })
    }
}

/// One port's passivity observer and, when `controller`, its controller. The observer
/// is given, before each step, the energy it `allowed` to let out of the channel at this
/// port: the energy the peer reports having let in minus what has left here.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PortObserver {
    /// The step (s).
    pub h: f64,
    pub controller: bool,
}

impl PortObserver {
    /// The observer of a side stepping every `step_ns`.
    pub fn new(step_ns: i64, controller: bool) -> Self {
        Self { h: step_ns as f64 * 1e-9, controller }
    }

    /// The observed energy after a step whose power out of the channel here is `out_w`.
    #[inline]
    pub fn observed(&self, allowed: f64, out_w: f64) -> f64 {
        allowed - self.h * out_w.max(0.0)
    }

    /// The impedance-type controller: the damping force `a v` to add to the force `f`
    /// displayed at velocity `v` (power out `-f v`), with `a = -W / (h v^2)` when the
    /// observed `W < 0`, so that the energy let out in the step is exactly `allowed`;
    /// zero otherwise or without the controller.
    #[inline]
    pub fn impedance(&self, allowed: f64, v: f64, f: f64) -> f64 {
        let w = self.observed(allowed, -f * v);
        if self.controller && w < 0.0 && v != 0.0 {
            -w / (self.h * v * v) * v
        } else {
            0.0
        }
    }

    /// The admittance-type controller: the velocity `-c f` to add to the velocity `v`
    /// commanded against the returned force `f` (power out `f v`), with
    /// `c = -W / (h f^2)` when the observed `W < 0`; zero otherwise or without the
    /// controller.
    #[inline]
    pub fn admittance(&self, allowed: f64, f: f64, v: f64) -> f64 {
        let w = self.observed(allowed, f * v);
        if self.controller && w < 0.0 && f != 0.0 {
            -(-w / (self.h * f * f) * f)
        } else {
            0.0
        }
    }

    /// The drift compensation's velocity `v_dc` to add to the velocity `v` commanded
    /// against the force `f`, for the reference offset `delta`: `drift_gain delta`
    /// bounded by `drift_limit`; where it makes the port let out more power it is
    /// scaled down so that the observed energy after the step stays at or above zero
    /// (zero when the observer has nothing in hand). It never makes the passivity
    /// controller act.
    #[inline]
    pub fn drift(&self, d: &DriftCompensation, allowed: f64, f: f64, v: f64, delta: f64) -> f64 {
        if d.mode == DriftMode::None {
            return 0.0;
        }
        let want = (d.gain * delta).clamp(-d.limit, d.limit);
        let cost = f * want;
        if cost <= 0.0 {
            // It lets less out: it costs the observer nothing.
            return want;
        }
        // The power out the observer still allows over the step.
        let room = allowed / self.h - f * v;
        if room <= 0.0 {
            0.0
        } else {
            want * (room / cost).min(1.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OBS: PortObserver = PortObserver { h: 0.001, controller: true };
    const DC: DriftCompensation = DriftCompensation { mode: DriftMode::Energy, gain: 2.0, limit: 0.5 };

    #[test]
    fn the_controllers_let_out_exactly_what_is_allowed() {
        // 1 mJ allowed, 3 W out at the master (f = -3, v = 1): a = 2 N m s, so the force
        // becomes -1 and 1 W, 1 mJ in the step, leaves.
        let a = OBS.impedance(1e-3, 1.0, -3.0);
        assert!((a - 2.0).abs() < 1e-12, "{a}");
        assert!(OBS.observed(1e-3, -(-3.0 + a) * 1.0).abs() < 1e-15);
        // At the slave, f = 2, v = 1.5 (3 W) and 1 mJ allowed: the velocity drops by 1.
        let dv = OBS.admittance(1e-3, 2.0, 1.5);
        assert!((dv + 1.0).abs() < 1e-12, "{dv}");
        // With enough allowed, or power flowing in, neither acts.
        assert_eq!(OBS.impedance(1e-2, 1.0, -3.0), 0.0);
        assert_eq!(OBS.admittance(0.0, 2.0, -1.5), 0.0);
        let off = PortObserver { controller: false, ..OBS };
        assert_eq!(off.impedance(-1.0, 1.0, -3.0), 0.0);
    }

    #[test]
    fn the_drift_compensation_spends_only_the_energy_in_hand() {
        // delta = 0.1: 0.2 rad/s wanted. Against f = -1 it lets less out: all of it.
        assert_eq!(OBS.drift(&DC, 0.0, -1.0, 0.3, 0.1), 0.2);
        // Bounded by the limit.
        assert_eq!(OBS.drift(&DC, 1.0, -1.0, 0.3, 1.0), 0.5);
        // With f = 1 and v = 0.3, 0.3 mJ of 0.4 mJ allowed is spent already: 0.1 W more
        // is allowed, half of the 0.2 W the compensation would cost.
        let v = OBS.drift(&DC, 4e-4, 1.0, 0.3, 0.1);
        assert!((v - 0.1).abs() < 1e-12, "{v}");
        assert!(OBS.observed(4e-4, 1.0 * (0.3 + v)).abs() < 1e-15);
        assert!(OBS.admittance(4e-4, 1.0, 0.3 + v).abs() < 1e-12);
        // Nothing in hand: nothing spent.
        assert_eq!(OBS.drift(&DC, 2e-4, 1.0, 0.3, 0.1), 0.0);
        let none = DriftCompensation { mode: DriftMode::None, ..DC };
        assert_eq!(OBS.drift(&none, 1.0, -1.0, 0.3, 0.1), 0.0);
    }

    #[test]
    fn the_compensation_is_checked_naming_its_field() {
        assert_eq!(DriftCompensation::checked(DriftMode::Energy, -1.0, 1.0).unwrap_err().field, "drift_gain");
        assert_eq!(DriftCompensation::checked(DriftMode::Energy, 1.0, 0.0).unwrap_err().field, "drift_limit");
        assert_eq!(
            DriftCompensation::checked(DriftMode::None, 1.0, 0.5),
            Ok(DriftCompensation { mode: DriftMode::None, gain: 1.0, limit: 0.5 })
        );
    }
}
