//! The paper's predictive scheme ([`super::proposed`]) with a time-domain passivity
//! observer and controller at each of its channel's ports: both laws are the proposed
//! scheme's, wrapped ([`PassiveLaw`]). The master's port is the displayed force
//! `beta Fehat + beta (Fe(t-T) - Fehat(t-That))` at `vm`, with an impedance-type
//! controller (a damping term on the displayed force); the slave's is the predicted
//! velocity command `vmhat + vm(t-T) - vmhat(t-That)` against `Fe`, with an
//! admittance-type controller (a velocity correction, integrated into an offset of the
//! position command) and the energy-limited drift compensation of that offset.
//!
//! Outside safe mode a sample's words carry the sender's port energy counters since the
//! last re-alignment (`E_in, E_out`, then four zeros); in safe mode, its predictor copies
//! (the re-alignment words, which are read only then). A receiver tells them apart by
//! the sample's `sync.safe`. docs/model.md, "The predictive scheme with passivity
//! control", gives the equations and the guarantee.

use super::passivity::{DriftCompensation, DriftMode, PortObserver};
use super::proposed::{Controller, Copies, MasterController, PredictiveLaw, SlaveController};
use crate::law::{
    Aligning, Energy, Law, NoParams, Output, Port, Predicted, Predicting, Predictions, Stage, StepInputs, Twinned,
};
use crate::model::Models;
use crate::predictor::PredictorRates;
use crate::setup::{JointSetup, NodeSetup};
use nalgebra::SVector;
use serde::Deserialize;

/// `[schemes.proposed-passive]`, read by both sides; checked at load (the drift gain
/// finite and not negative, its bound positive).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default, try_from = "Unchecked")]
pub struct PassiveParams {
    /// The passivity controllers act; `false` leaves the observers watching only (the
    /// proposed scheme's motion, bit for bit).
    pub controller: bool,
    /// The slave's drift compensation of its command offset (`drift`, `drift_gain` in
    /// 1/s, `drift_limit` in rad/s).
    pub drift: DriftCompensation,
}

/// [`PassiveParams`] as written, before the check.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Unchecked {
    controller: bool,
    drift: DriftMode,
    drift_gain: f64,
    drift_limit: f64,
}

impl Default for Unchecked {
    fn default() -> Self {
        let PassiveParams { controller, drift } = PassiveParams::default();
        Self { controller, drift: drift.mode, drift_gain: drift.gain, drift_limit: drift.limit }
    }
}

impl TryFrom<Unchecked> for PassiveParams {
    type Error = crate::error::FieldError;
    fn try_from(u: Unchecked) -> Result<Self, Self::Error> {
        let drift = DriftCompensation::checked(u.drift, u.drift_gain, u.drift_limit)?;
        Ok(Self { controller: u.controller, drift })
    }
}

impl Default for PassiveParams {
    fn default() -> Self {
        Self { controller: true, drift: DriftCompensation { mode: DriftMode::Energy, gain: 0.2, limit: 0.5 } }
    }
}

/// A side's state: its predictor copies `[zmhat1..4, zshat1..2]` and the slave's offset
/// `delta` of its position command (zero at the master).
pub type State = SVector<f64, 7>;
const DELTA: usize = 6;

fn copies(z: &State) -> Copies {
    z.fixed_rows::<6>(0).into_owned()
}

/// Where the observer's count starts: at `since_ns` (the last re-alignment, or 0), this
/// side's counters then, and the peer's `E_in` since then as last received.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Count {
    since_ns: i64,
    base: Energy,
    peer_in: f64,
}

/// One side's law: the proposed law of that side and its port's observer.
#[derive(Debug, Clone)]
pub struct PassiveLaw<C> {
    inner: PredictiveLaw<C>,
    observer: PortObserver,
    drift: DriftCompensation,
    count: Count,
    /// Re-aligned at this step: the count starts again.
    recount: bool,
}

/// The master's law: the proposed `um` with the impedance-type controller.
pub type MasterLaw = PassiveLaw<MasterController>;
/// The slave's law: the proposed `us` with the admittance-type controller.
pub type SlaveLaw = PassiveLaw<SlaveController>;

/// Held over a step: the proposed law's, the energy the observer allows out at this
/// port before the step, this side's counters since the count's start (sent) and the
/// count.
#[derive(Debug, Clone, Copy)]
pub struct PassiveHeld<H> {
    inner: H,
    allowed: f64,
    own: Energy,
    count: Count,
}

/// What the passivity controller of a side changes in the proposed law's answer at a
/// stage.
pub trait PassivePort: Controller {
    /// The control force, the port and the offset's rate `delta'`, from the proposed
    /// law's control `u` and `port`, the offset `delta` and the energy `allowed` out.
    fn passive(law: &PassiveLaw<Self>, m: &Models, u: f64, port: Port, delta: f64, allowed: f64) -> (f64, Port, f64);
}

impl PassivePort for MasterController {
    /// `um` carries the displayed force with the paper's `+` (section 2), so the damping
    /// term `a vm` that the impedance-type controller adds to it is added to `um`.
    #[inline(always)]
    fn passive(law: &PassiveLaw<Self>, _: &Models, u: f64, port: Port, _: f64, allowed: f64) -> (f64, Port, f64) {
        let a = law.observer.impedance(allowed, port.v, port.f);
        (u + a, Port { v: port.v, f: port.f + a }, 0.0)
    }
}

impl PassivePort for SlaveController {
    /// `us` is affine in the velocity command (gain `Bw`) and in the position command
    /// (gain `Kw`): the corrected command `v0 + dv`, with `dv = v_dc - c Fe`, and the
    /// position command less `delta`, whose rate is `-dv`, add `Bw dv - Kw delta`.
    #[inline(always)]
    fn passive(law: &PassiveLaw<Self>, m: &Models, u: f64, port: Port, delta: f64, allowed: f64) -> (f64, Port, f64) {
        let (v0, fe) = (port.v, port.f);
        let mut v = v0;
        v += law.observer.drift(&law.drift, allowed, fe, v, delta);
        v += law.observer.admittance(allowed, fe, v);
        let dv = v - v0;
        let p = &m.params;
        (u + p.bw * dv - p.kw * delta, Port { v, f: fe }, -dv)
    }
}

impl<C: PassivePort> Law for PassiveLaw<C> {
    type Params = PassiveParams;
    type State = State;
    type Held = PassiveHeld<<PredictiveLaw<C> as Law>::Held>;

    fn new(setup: &NodeSetup, joint: &JointSetup, p: PassiveParams) -> (Self, State) {
        let (inner, c) = PredictiveLaw::<C>::new(setup, joint, NoParams::default());
        let mut z = State::zeros();
        z.fixed_rows_mut::<6>(0).copy_from(&c);
        let observer = PortObserver::new(setup.step_ns, p.controller);
        (Self { inner, observer, drift: p.drift, count: Count::default(), recount: false }, z)
    }

    fn hold(&self, z: &State, i: &StepInputs) -> Self::Held {
        let inner = self.inner.hold(&copies(z), i);
        let count = if self.recount { Count { since_ns: i.t_ns, base: i.energy, peer_in: 0.0 } } else { self.count };
        // The words are the peer's counters since the count's start when it sent them
        // outside safe mode, at or after that start; else the last ones received stand
        // (the peer's counters only grow, and stand still in its safe mode).
        let counters = !i.received_safe && i.received_stamp_ns.is_some_and(|s| s >= count.since_ns);
        let count = Count { peer_in: if counters { i.received_words[0] } else { count.peer_in }, ..count };
        let own = Energy { e_in: i.energy.e_in - count.base.e_in, e_out: i.energy.e_out - count.base.e_out };
        PassiveHeld { inner, allowed: count.peer_in - own.e_out, own, count }
    }

    #[inline(always)]
    fn rates(&self, m: &Models, s: &Stage, z: &State, held: &Self::Held) -> Output<State> {
        self.rates_twin(m, s, z, held, None).0
    }

    fn words(&self, z: &State) -> [f64; 6] {
        copies(z).into()
    }

    fn sent_words(&self, z: &State, held: &Self::Held, port: Option<Port>) -> [f64; 6] {
        match port {
            Some(_) => [held.own.e_in, held.own.e_out, 0.0, 0.0, 0.0, 0.0],
            None => self.words(z),
        }
    }

    fn after(&mut self, held: &Self::Held) {
        self.inner.after(&held.inner);
        self.count = held.count;
        self.recount = false;
    }
}

impl<C: PassivePort> Predicting for PassiveLaw<C> {
    fn record(&mut self, t_ns: i64, z: &State, predicted: Predicted) {
        self.inner.record(t_ns, &copies(z), predicted);
    }

    fn standing(&self) -> Predicted {
        self.inner.standing()
    }

    fn predictions(&self, z: &State, predicted: Predicted) -> Predictions {
        self.inner.predictions(&copies(z), predicted)
    }
}

impl<C: PassivePort> Aligning for PassiveLaw<C> {
    const ALIGNS: bool = true;
    const COPIES_OUTSIDE_SAFE_MODE: bool = false;

    /// The copies as the proposed law re-aligns them; the offset stays; the observer's
    /// count starts again at this step, on both sides.
    fn realign(&mut self, z: &mut State, words: &[f64; 6]) {
        let mut c = copies(z);
        self.inner.realign(&mut c, words);
        z.fixed_rows_mut::<6>(0).copy_from(&c);
        self.recount = true;
    }
}

impl<C: PassivePort> Twinned for PassiveLaw<C> {
    /// The proposed scheme's predictor pair, alike on both sides.
    type Part = PredictorRates;
    type Key = <PredictiveLaw<C> as Twinned>::Key;

    fn twin_key(&self, z: &State, held: &Self::Held) -> Self::Key {
        self.inner.twin_key(&copies(z), &held.inner)
    }

    #[inline(always)]
    fn rates_twin(
        &self,
        m: &Models,
        s: &Stage,
        z: &State,
        held: &Self::Held,
        part: Option<&PredictorRates>,
    ) -> (Output<State>, PredictorRates) {
        let (out, r) = self.inner.rates_twin(m, s, &copies(z), &held.inner, part);
        let (u, port, d_delta) = C::passive(self, m, out.u, out.port, z[DELTA], held.allowed);
        let mut dz = State::zeros();
        dz.fixed_rows_mut::<6>(0).copy_from(&out.dz);
        dz[DELTA] = d_delta;
        (Output { u, dz, predicted: out.predicted, port }, r)
    }
}
