//! The time-domain passivity approach (Hannaford and Ryu; Ryu, Artigas, Preusche et al.,
//! the time-delay power network) on a position-force architecture. The master sends its
//! position and velocity (the sample's `x`, `v`) and its port's energy counters
//! `(E_in, E_out)` in words 0-1; the slave tracks the received position with a PD and
//! sends its coupling force in word 0 and its counters in words 1-2. A passivity
//! observer at each port compares the energy that has left the channel there with the
//! energy that entered at the other port (the received counter, monotone, so late, lost
//! or reordered samples only make it conservative); a passivity controller dissipates
//! exactly the excess: impedance type at the master (a damping force), admittance type
//! at the slave (a velocity correction, integrated into its reference position), which
//! an optional drift compensation pulls back with the energy the slave's observer has in
//! hand ([`super::passivity`]). docs/model.md, "Time-domain passivity", gives the
//! discrete-time equations.

use super::passivity::{DriftMode, DriftCompensation, PortObserver};
use crate::law::{Aligning, Energy, Law, Output, Port, Predicted, Predicting, Stage, StepInputs};
use crate::model::Models;
use crate::setup::{JointSetup, NodeSetup};
use nalgebra::SVector;
use serde::Deserialize;

/// `[schemes.tdpa]`, read by both sides; checked at load (gains finite, not negative;
/// the drift bound positive).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default, try_from = "Unchecked")]
pub struct TdpaParams {
    /// The slave's coupling `Fs = kp (xd - xs) - kd vs` (N m/rad, N m s/rad).
    pub kp: f64,
    pub kd: f64,
    /// The passivity controllers act; `false` leaves the observers watching only.
    pub controller: bool,
    /// The slave's drift compensation (`drift`, `drift_gain` in 1/s, `drift_limit` in
    /// rad/s); none by default.
    pub drift: DriftCompensation,
}

/// [`TdpaParams`] as written, before the check.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Unchecked {
    kp: f64,
    kd: f64,
    controller: bool,
    drift: DriftMode,
    drift_gain: f64,
    drift_limit: f64,
}

impl Default for Unchecked {
    fn default() -> Self {
        let TdpaParams { kp, kd, controller, drift } = TdpaParams::default();
        Self { kp, kd, controller, drift: drift.mode, drift_gain: drift.gain, drift_limit: drift.limit }
    }
}

impl TryFrom<Unchecked> for TdpaParams {
    type Error = crate::error::FieldError;
    fn try_from(u: Unchecked) -> Result<Self, Self::Error> {
        for (name, v) in [("kp", u.kp), ("kd", u.kd)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Self::Error::new(name, format!("must be a finite number, not negative, got {v}")));
            }
        }
        let drift = DriftCompensation::checked(u.drift, u.drift_gain, u.drift_limit)?;
        Ok(Self { kp: u.kp, kd: u.kd, controller: u.controller, drift })
    }
}

impl Default for TdpaParams {
    fn default() -> Self {
        let drift = DriftCompensation { mode: DriftMode::None, gain: 2.0, limit: 0.5 };
        Self { kp: 4.0, kd: 0.5, controller: true, drift }
    }
}

type Nothing = SVector<f64, 0>;
/// The slave's reference offset `delta`: `xd = xm(t-T) - delta`.
type Offset = SVector<f64, 1>;

/// Held over a step: the received signal the port uses, the energy the observer allows
/// out at this port before the step (the peer's `E_in` received minus own `E_out`),
/// the own counters (sent) and the received master position (slave).
#[derive(Debug, Clone, Copy)]
pub struct Held {
    received: f64,
    xm_r: f64,
    allowed: f64,
    energy: Energy,
}

/// The master: displays the slave's coupling force `Fs(t-T)`, plus the impedance
/// controller's damping `a vm` with `a = -W / (h vm^2)` when the observed `W < 0`;
/// `um = -alpha Fh - Bm vm - Km xm - F`.
#[derive(Debug, Clone)]
pub struct MasterLaw(PortObserver);

/// The slave: `Fs = kp (xm(t-T) - delta - xs) - kd vs`, `us = Fs`; its port velocity
/// is `vm(t-T) + v_dc - c Fs` with the drift compensation's `v_dc` and the admittance
/// controller's `c = -W / (h Fs^2)` when the observed `W < 0`, and
/// `delta' = c Fs - v_dc`.
#[derive(Debug, Clone)]
pub struct SlaveLaw {
    observer: PortObserver,
    p: TdpaParams,
}

impl Law for MasterLaw {
    type Params = TdpaParams;
    type State = Nothing;
    type Held = Held;

    fn new(setup: &NodeSetup, _: &JointSetup, p: TdpaParams) -> (Self, Nothing) {
        (Self(PortObserver::new(setup.step_ns, p.controller)), Nothing::zeros())
    }

    fn hold(&self, _: &Nothing, i: &StepInputs) -> Held {
        let w = &i.received_words;
        Held { received: w[0], xm_r: 0.0, allowed: w[1] - i.energy.e_out, energy: i.energy }
    }

    #[inline]
    fn rates(&self, m: &Models, s: &Stage, _: &Nothing, held: &Held) -> Output<Nothing> {
        let p = &m.params;
        let (xm, vm, fh) = (s.own.x, s.own.v, s.own.force);
        let mut f = held.received;
        f += self.0.impedance(held.allowed, vm, f);
        let u = -p.alpha * fh - p.bm * vm - p.km * xm - f;
        Output { u, dz: Nothing::zeros(), predicted: Predicted::NONE, port: Port { v: vm, f } }
    }

    fn sent_words(&self, _: &Nothing, held: &Held, _: Option<Port>) -> [f64; 6] {
        [held.energy.e_in, held.energy.e_out, 0.0, 0.0, 0.0, 0.0]
    }
}

impl Law for SlaveLaw {
    type Params = TdpaParams;
    type State = Offset;
    type Held = Held;

    fn new(setup: &NodeSetup, _: &JointSetup, p: TdpaParams) -> (Self, Offset) {
        (Self { observer: PortObserver::new(setup.step_ns, p.controller), p }, Offset::zeros())
    }

    fn hold(&self, _: &Offset, i: &StepInputs) -> Held {
        let w = &i.received_words;
        Held { received: i.received.v, xm_r: i.received.x, allowed: w[0] - i.energy.e_out, energy: i.energy }
    }

    #[inline]
    fn rates(&self, _: &Models, s: &Stage, z: &Offset, held: &Held) -> Output<Offset> {
        let TdpaParams { kp, kd, drift, .. } = self.p;
        let (xs, vs) = (s.own.x, s.own.v);
        let f = kp * (held.xm_r - z[0] - xs) - kd * vs;
        let mut v = held.received;
        v += self.observer.drift(&drift, held.allowed, f, v, z[0]);
        v += self.observer.admittance(held.allowed, f, v);
        Output { u: f, dz: Offset::new(held.received - v), predicted: Predicted::NONE, port: Port { v, f } }
    }

    fn sent_words(&self, _: &Offset, held: &Held, port: Option<Port>) -> [f64; 6] {
        [port.map_or(0.0, |p| p.f), held.energy.e_in, held.energy.e_out, 0.0, 0.0, 0.0]
    }
}

// Nothing predicted, recorded or re-aligned: a side cut off from the channel (safe
// mode) sends zero words.
impl Predicting for MasterLaw {}
impl Aligning for MasterLaw {}
impl Predicting for SlaveLaw {}
impl Aligning for SlaveLaw {}
