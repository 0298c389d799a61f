//! Wave variables (Niemeyer and Slotine; Anderson and Spong's scattering view): the
//! master sends `u = (b vm + Fm)/sqrt(2b)`, the slave sends `w = (b vsd - Fs)/sqrt(2b)`,
//! each in the first of its sample's six words. The master displays the force `Fm`
//! decoded from its velocity and the received `w`; the slave tracks the velocity `vsd`
//! decoded from the received `u` and its own coupling force `Fs` with a local PD. The
//! options of `[schemes.wave]`: the time-varying delay correction, position drift
//! correction and what a step without a new sample uses. docs/model.md, "Wave
//! variables", gives the discrete-time equations.

use crate::law::{Aligning, Law, Output, Port, Predicted, Predicting, Stage, StateVector, StepInputs};
use crate::model::Models;
use crate::setup::{JointSetup, NodeSetup};
use nalgebra::SVector;
use serde::Deserialize;

/// What a step without a new sample uses as the received wave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Gap {
    /// The last received wave again (the plain scheme).
    Hold,
    /// A zero wave: nothing received carries no energy.
    Zero,
}

/// Position drift correction at the slave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Drift {
    /// The slave's reference is the integral of the decoded velocity alone.
    None,
    /// The reference is also pulled towards the received master position,
    /// `xsd' = vsd + drift_gain (xm(t-T) - xsd)`.
    Position,
}

/// `[schemes.wave]`, read by both sides; checked at load (`b > 0`, gains finite and
/// not negative).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default, try_from = "Unchecked")]
pub struct WaveParams {
    /// The wave impedance `b` (N m s/rad).
    pub b: f64,
    /// The slave's coupling `Fs = kd (vsd - vs) + kp (xsd - xs)` (N m s/rad, N m/rad).
    pub kd: f64,
    pub kp: f64,
    /// Scale each received wave so that the squared gains over the steps a sample is
    /// used sum to at most its stamp advance in steps: the discrete form of
    /// `sqrt(1 - T')` (Lozano, Chopra and Spong), which keeps the channel passive when
    /// the delay varies.
    pub delay_correction: bool,
    pub drift: Drift,
    /// The gain of [`Drift::Position`] (1/s).
    pub drift_gain: f64,
    /// What a step without a new sample uses.
    pub on_gap: Gap,
}

/// [`WaveParams`] as written, before the check.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Unchecked {
    b: f64,
    kd: f64,
    kp: f64,
    delay_correction: bool,
    drift: Drift,
    drift_gain: f64,
    on_gap: Gap,
}

impl Default for Unchecked {
    fn default() -> Self {
        let WaveParams { b, kd, kp, delay_correction, drift, drift_gain, on_gap } = WaveParams::default();
        Self { b, kd, kp, delay_correction, drift, drift_gain, on_gap }
    }
}

impl TryFrom<Unchecked> for WaveParams {
    type Error = crate::error::FieldError;
    fn try_from(u: Unchecked) -> Result<Self, Self::Error> {
        if !(u.b.is_finite() && u.b > 0.0) {
            return Err(Self::Error::new("b", format!("the wave impedance must be positive, got {}", u.b)));
        }
        for (name, v) in [("kd", u.kd), ("kp", u.kp), ("drift_gain", u.drift_gain)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Self::Error::new(name, format!("must be a finite number, not negative, got {v}")));
            }
        }
        let Unchecked { b, kd, kp, delay_correction, drift, drift_gain, on_gap } = u;
        Ok(Self { b, kd, kp, delay_correction, drift, drift_gain, on_gap })
    }
}

impl Default for WaveParams {
    fn default() -> Self {
        Self {
            b: 1.0,
            kd: 1.0,
            kp: 4.0,
            delay_correction: false,
            drift: Drift::None,
            drift_gain: 1.0,
            on_gap: Gap::Hold,
        }
    }
}

/// The received wave's gain: which sample it is and how much of its budget is left.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Budget {
    stamp_ns: Option<i64>,
    /// What is left of the sum of squared gains the current sample may still use.
    left: f64,
}

/// The gain of the received wave in a step and the budget after it (docs/model.md,
/// "Wave variables"): a new sample brings its stamp advance over the one before in
/// steps (1 for the first); the step uses `g^2 = min(1, left)` of it.
fn gain(p: &WaveParams, budget: Budget, inputs: &StepInputs, step_ns: i64) -> (f64, Budget) {
    let fresh = inputs.fresh;
    let stamp = inputs.received_stamp_ns;
    if stamp.is_none() {
        return (0.0, budget);
    }
    if !p.delay_correction {
        let g = if fresh || p.on_gap == Gap::Hold { 1.0 } else { 0.0 };
        return (g, Budget { stamp_ns: stamp, left: 0.0 });
    }
    let left = match (fresh, budget.stamp_ns, stamp) {
        (true, Some(before), Some(now)) => (now - before) as f64 / step_ns as f64,
        (true, None, _) => 1.0,
        _ if p.on_gap == Gap::Zero => 0.0,
        _ => budget.left,
    };
    let g2 = left.min(1.0);
    (g2.sqrt(), Budget { stamp_ns: stamp, left: left - g2 })
}

type Nothing = SVector<f64, 0>;
type Reference = SVector<f64, 1>;

/// Held over a step: the received wave, scaled, the received master position, and
/// the budget after the step.
#[derive(Debug, Clone, Copy)]
pub struct Held {
    wave: f64,
    xm_r: f64,
    budget: Budget,
}

/// A side's wave port: the parameters, the received wave's budget and the step, alike on
/// both sides.
#[derive(Debug, Clone)]
pub struct WavePort {
    p: WaveParams,
    budget: Budget,
    step_ns: i64,
}

impl WavePort {
    fn new(setup: &NodeSetup, p: WaveParams) -> Self {
        Self { p, budget: Budget::default(), step_ns: setup.step_ns }
    }

    fn hold(&self, i: &StepInputs) -> Held {
        let (g, budget) = gain(&self.p, self.budget, i, self.step_ns);
        Held { wave: g * i.received_words[0], xm_r: i.received.x, budget }
    }
}

/// What differs between the two ends of the wave channel: the state, its start, the
/// control law and the wave sent.
pub trait WaveEnd: Clone + std::fmt::Debug + Send + 'static {
    type State: StateVector;
    /// The end's state at the start of the run.
    fn start(joint: &JointSetup) -> Self::State;
    /// The control, the state's derivative and the port at a stage.
    fn rates(port: &WavePort, m: &Models, s: &Stage, z: &Self::State, held: &Held) -> Output<Self::State>;
    /// The wave this end sends, from the port of the step's first stage (zero in safe
    /// mode).
    fn wave_out(b: f64, port: Port) -> f64;
}

/// One end's law: its wave port and the end's law `E`.
#[derive(Debug, Clone)]
pub struct WaveLaw<E> {
    port: WavePort,
    end: std::marker::PhantomData<E>,
}

/// The master: `Fm = b vm - sqrt(2b) w`, `um = -alpha Fh - Bm vm - Km xm - Fm`, sends
/// `u = sqrt(2b) vm - w`.
pub type MasterLaw = WaveLaw<MasterEnd>;
/// The slave: `Fs = (kd (sqrt(2/b) u - vs) + kp (xsd - xs)) / (1 + kd/b)`, `us = Fs`,
/// `vsd = (sqrt(2b) u - Fs)/b`, sends `w = u - sqrt(2/b) Fs`.
pub type SlaveLaw = WaveLaw<SlaveEnd>;

/// The master's end.
#[derive(Debug, Clone)]
pub struct MasterEnd;

/// The slave's end.
#[derive(Debug, Clone)]
pub struct SlaveEnd;

impl WaveEnd for MasterEnd {
    type State = Nothing;

    fn start(_: &JointSetup) -> Nothing {
        Nothing::zeros()
    }

    #[inline]
    fn rates(port: &WavePort, m: &Models, s: &Stage, _: &Nothing, held: &Held) -> Output<Nothing> {
        let (p, b) = (&m.params, port.p.b);
        let (xm, vm, fh) = (s.own.x, s.own.v, s.own.force);
        let f_m = b * vm - (2.0 * b).sqrt() * held.wave;
        let u = -p.alpha * fh - p.bm * vm - p.km * xm - f_m;
        Output { u, dz: Nothing::zeros(), predicted: Predicted::NONE, port: Port { v: vm, f: f_m } }
    }

    fn wave_out(b: f64, p: Port) -> f64 {
        (b * p.v + p.f) / (2.0 * b).sqrt()
    }
}

impl WaveEnd for SlaveEnd {
    type State = Reference;

    fn start(joint: &JointSetup) -> Reference {
        Reference::new(joint.xs0)
    }

    #[inline]
    fn rates(port: &WavePort, _: &Models, s: &Stage, z: &Reference, held: &Held) -> Output<Reference> {
        let WaveParams { b, kd, kp, drift, drift_gain, .. } = port.p;
        let (xs, vs) = (s.own.x, s.own.v);
        let u = held.wave;
        let f_s = (kd * ((2.0 / b).sqrt() * u - vs) + kp * (z[0] - xs)) / (1.0 + kd / b);
        let vsd = ((2.0 * b).sqrt() * u - f_s) / b;
        let pull = if drift == Drift::Position { drift_gain * (held.xm_r - z[0]) } else { 0.0 };
        Output { u: f_s, dz: Reference::new(vsd + pull), predicted: Predicted::NONE, port: Port { v: vsd, f: f_s } }
    }

    fn wave_out(b: f64, p: Port) -> f64 {
        (b * p.v - p.f) / (2.0 * b).sqrt()
    }
}

impl<E: WaveEnd> Law for WaveLaw<E> {
    type Params = WaveParams;
    type State = E::State;
    type Held = Held;

    fn new(setup: &NodeSetup, joint: &JointSetup, p: WaveParams) -> (Self, E::State) {
        (Self { port: WavePort::new(setup, p), end: std::marker::PhantomData }, E::start(joint))
    }

    fn hold(&self, _: &E::State, i: &StepInputs) -> Held {
        self.port.hold(i)
    }

    #[inline]
    fn rates(&self, m: &Models, s: &Stage, z: &E::State, held: &Held) -> Output<E::State> {
        E::rates(&self.port, m, s, z, held)
    }

    fn sent_words(&self, _: &E::State, _: &Held, port: Option<Port>) -> [f64; 6] {
        [port.map_or(0.0, |p| E::wave_out(self.port.p.b, p)), 0.0, 0.0, 0.0, 0.0, 0.0]
    }

    fn after(&mut self, held: &Held) {
        self.port.budget = held.budget;
    }
}

// Nothing predicted, recorded or re-aligned: a side cut off from the channel (safe
// mode) sends zero words.
impl<E: WaveEnd> Predicting for WaveLaw<E> {}
impl<E: WaveEnd> Aligning for WaveLaw<E> {}

#[cfg(test)]
mod tests {
    use super::{gain, Budget, Gap, WaveParams};
    use crate::law::{Energy, Signals, StepInputs};
    use crate::model::{Models, Params};
    use crate::setup::UsedDelays;

    fn inputs(models: &Models, stamp_ms: Option<i64>, fresh: bool) -> StepInputs<'_> {
        StepInputs {
            models,
            t_ns: 0,
            used: UsedDelays { m2s_ns: None, s2m_ns: None },
            received: Signals::default(),
            sent_delayed: Signals::default(),
            received_words: [0.0; 6],
            received_stamp_ns: stamp_ms.map(|ms| ms * 1_000_000),
            received_safe: false,
            fresh,
            energy: Energy::default(),
        }
    }

    /// The correction's budget by hand: a sample 3 steps after the previous one may be
    /// used for three full steps, then nothing; without the correction a held wave has
    /// gain 1 and a zero one 0.
    #[test]
    fn the_delay_correction_spends_each_samples_stamp_advance() {
        let m = Models::new(&Params::default());
        let corrected = WaveParams { delay_correction: true, ..WaveParams::default() };
        let step = 1_000_000;
        let (g, b) = gain(&corrected, Budget::default(), &inputs(&m, Some(10), true), step);
        assert_eq!((g, b.left), (1.0, 0.0));
        let (g, b) = gain(&corrected, b, &inputs(&m, Some(10), false), step);
        assert_eq!((g, b.left), (0.0, 0.0));
        let (g, b) = gain(&corrected, b, &inputs(&m, Some(13), true), step);
        assert_eq!((g, b.left), (1.0, 2.0));
        let (_, b) = gain(&corrected, b, &inputs(&m, Some(13), false), step);
        let (g, b) = gain(&corrected, b, &inputs(&m, Some(13), false), step);
        assert_eq!((g, b.left), (1.0, 0.0));
        let (g, _) = gain(&corrected, b, &inputs(&m, Some(13), false), step);
        assert_eq!(g, 0.0);
        // Half a step of budget: g^2 = 0.5.
        let (g, _) =
            gain(&corrected, Budget { stamp_ns: Some(13_000_000), left: 0.5 }, &inputs(&m, Some(13), false), step);
        assert!((g * g - 0.5).abs() < 1e-15);
        let held = WaveParams::default();
        assert_eq!(gain(&held, Budget::default(), &inputs(&m, Some(13), false), step).0, 1.0);
        let zero = WaveParams { on_gap: Gap::Zero, ..held };
        assert_eq!(gain(&zero, Budget::default(), &inputs(&m, Some(13), false), step).0, 0.0);
        // Nothing received yet: no wave.
        assert_eq!(gain(&held, Budget::default(), &inputs(&m, None, false), step).0, 0.0);
    }
    /// The port power is the wave power balance, `F v = (u^2 - w^2)/2` at the master
    /// and `Fs vsd = (u^2 - w^2)/2` at the slave, by hand from the definitions.
    #[test]
    fn port_power_is_the_wave_power_balance() {
        let b = 2.5_f64;
        let (vm, w_in) = (0.7, -0.3);
        let f_m = b * vm - (2.0 * b).sqrt() * w_in;
        let u = (b * vm + f_m) / (2.0 * b).sqrt();
        assert!((f_m * vm - 0.5 * (u * u - w_in * w_in)).abs() < 1e-14);
        let (u_in, f_s) = (0.4, 0.9);
        let vsd = ((2.0 * b).sqrt() * u_in - f_s) / b;
        let w = (b * vsd - f_s) / (2.0 * b).sqrt();
        assert!((f_s * vsd - 0.5 * (u_in * u_in - w * w)).abs() < 1e-14);
        assert!((w - (u_in - (2.0 / b).sqrt() * f_s)).abs() < 1e-15);
    }
}
