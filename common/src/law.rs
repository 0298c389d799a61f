//! The scheme boundary: what a scheme's law on one side supplies to the side nodes of
//! [`crate::node`], and what it is given. See [`crate::scheme`] for how a scheme is
//! assembled and registered.

use crate::model::Models;
use crate::sample::PerJoint;
use crate::setup::{JointSetup, NodeSetup, UsedDelays};
use nalgebra::SVector;
use serde::de::DeserializeOwned;
use std::fmt::Debug;

/// What RK4 integrates: a side's states of every joint, and each joint's.
pub trait Integrable: Clone + Debug + Send + 'static {
    /// `self + k * s`, an intermediate RK4 stage.
    fn stage(&self, k: &Self, s: f64) -> Self;
    /// `self + (k1 + (k2 + k3) * 2 + k4) * h6`, the RK4 update.
    fn update(&self, k: [&Self; 4], h6: f64) -> Self;
}

/// One joint's state integrated by RK4: its plant's and its law's are each one.
pub trait StateVector: Integrable + Copy {
    fn zeros() -> Self;
    fn as_slice(&self) -> &[f64];
}

impl<const N: usize> Integrable for SVector<f64, N> {
    #[inline]
    fn stage(&self, k: &Self, s: f64) -> Self {
        self + k * s
    }
    #[inline]
    fn update(&self, [k1, k2, k3, k4]: [&Self; 4], h6: f64) -> Self {
        self + (k1 + (k2 + k3) * 2.0 + k4) * h6
    }
}

impl<const N: usize> StateVector for SVector<f64, N> {
    fn zeros() -> Self {
        SVector::zeros()
    }
    fn as_slice(&self) -> &[f64] {
        SVector::as_slice(self)
    }
}

/// Every joint's state, each integrated by its own arithmetic: element for element what
/// integrating each joint alone gives.
impl<S: StateVector> Integrable for PerJoint<S> {
    #[inline]
    fn stage(&self, k: &Self, s: f64) -> Self {
        self.iter().zip(k).map(|(x, k)| x.stage(k, s)).collect()
    }
    #[inline]
    fn update(&self, [k1, k2, k3, k4]: [&Self; 4], h6: f64) -> Self {
        (0..self.len()).map(|j| self[j].update([&k1[j], &k2[j], &k3[j], &k4[j]], h6)).collect()
    }
}

/// Position, velocity and force of one side.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Signals {
    pub x: f64,
    pub v: f64,
    pub force: f64,
}

/// What a law sees once per step, before RK4.
#[derive(Debug, Clone, Copy)]
pub struct StepInputs<'a> {
    pub models: &'a Models,
    pub t_ns: i64,
    /// The delays used for each direction's signals ([`crate::node::DelayEstimate`]).
    pub used: UsedDelays,
    /// The freshest received sample's `(x, v, force)`, or the peer's rest values
    /// before one has arrived.
    pub received: Signals,
    /// What this side sent, looked up at `t - That` of its own outgoing direction: the
    /// sample the peer has just received, as far as this side can tell.
    pub sent_delayed: Signals,
    /// The freshest received sample's six words ([`Law::sent_words`] of the peer), zero
    /// before one has arrived.
    pub received_words: [f64; 6],
    /// The freshest received sample's stamp (`None` before one has arrived).
    pub received_stamp_ns: Option<i64>,
    /// The freshest received sample's sender was in safe mode (its
    /// [`SyncInfo::safe`](crate::align::SyncInfo::safe)); false before one has arrived.
    /// Its words are then its re-alignment words ([`Law::words`], or a proposal).
    pub received_safe: bool,
    /// Whether a fresher sample than the step before's arrived in this step.
    pub fresh: bool,
    /// This side's port energy counters at `t` (over `[0, t)`), kept by the node.
    pub energy: Energy,
}

/// A side's port to the communication channel, as its law reports it at a stage: at the
/// master, `v` is the master's velocity and `f` the force it displays from the channel,
/// and the channel takes in the power `f v`; at the slave, `v` is the velocity command
/// the channel delivers and `f` the force the slave returns, and the channel gives out
/// the power `f v` (docs/model.md, "Energy").
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Port {
    pub v: f64,
    pub f: f64,
}

/// A side's cumulative port energy (J): what flowed into the channel at its port and
/// what flowed out of it, each non-decreasing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Energy {
    pub e_in: f64,
    pub e_out: f64,
}

impl Energy {
    /// The counters after a step of `h` s with `power` (W) into the channel.
    pub fn after(self, power: f64, h: f64) -> Energy {
        Energy { e_in: self.e_in + h * power.max(0.0), e_out: self.e_out + h * (-power).max(0.0) }
    }
}

/// What a law sees at each RK4 stage: the stage time (s) and this side's plant, with
/// the force on it from outside (the operator's `Fh` at the master, `Fe` at the slave).
#[derive(Debug, Clone, Copy)]
pub struct Stage {
    pub t: f64,
    pub own: Signals,
}

/// The predicted velocities a law reports at a stage (NaN when it predicts nothing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Predicted {
    pub vmhat: f64,
    pub vshat: f64,
}

impl Predicted {
    pub const NONE: Predicted = Predicted { vmhat: f64::NAN, vshat: f64::NAN };
}

/// A law's answer at one stage: the control force, its state's derivative, its
/// predicted velocities and its port.
#[derive(Debug, Clone, Copy)]
pub struct Output<Z> {
    pub u: f64,
    pub dz: Z,
    pub predicted: Predicted,
    pub port: Port,
}

/// The trace's prediction columns `(xmhat, vmhat, xshat, vshat)` (NaN when none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Predictions {
    pub xmhat: f64,
    pub vmhat: f64,
    pub xshat: f64,
    pub vshat: f64,
}

impl Predictions {
    pub const NONE: Predictions = Predictions { xmhat: f64::NAN, vmhat: f64::NAN, xshat: f64::NAN, vshat: f64::NAN };
}

/// One side's control law within a scheme: what every scheme has. The node calls, every
/// step: [`Law::hold`] once, [`Law::rates`] at each of the four RK4 stages (unless in safe
/// mode, where the node applies its own safe law and the law's state stands still), then
/// [`Predicting::record`] with the state at the step's start and [`Law::after`].
/// What only some schemes have is in the traits beside it: [`Predicting`] (predictions
/// for the trace and the law's own history), [`Aligning`] (re-alignment after an outage)
/// and [`Twinned`] (the part of the rates both sides compute alike).
pub trait Law: Clone + Debug + Send + 'static {
    /// What it reads from the scenario's `[schemes.<name>]` table.
    type Params: DeserializeOwned + Default + Debug + Clone;
    /// Its own state, integrated with the plant in the same RK4 step.
    type State: StateVector;
    /// What it computes once per step and holds over the stages.
    type Held: Copy;

    /// The law of one joint and its initial state, for the side's `setup` and the
    /// joint's `joint` (with its rejoin values, if any).
    fn new(setup: &NodeSetup, joint: &JointSetup, params: Self::Params) -> (Self, Self::State);
    /// Once per step, before RK4.
    fn hold(&self, z: &Self::State, inputs: &StepInputs) -> Self::Held;
    /// The control, the state's derivative and the predictions at one stage.
    fn rates(&self, models: &Models, stage: &Stage, z: &Self::State, held: &Self::Held) -> Output<Self::State>;
    /// The six words every sample carries (`SyncInfo::state`), and what re-alignment
    /// proposes: zero for a law with nothing to carry.
    fn words(&self, _z: &Self::State) -> [f64; 6] {
        [0.0; 6]
    }
    /// The six words the sample of a step carries, given what [`Law::hold`] returned and
    /// the port of the first stage (`None` in safe mode); [`Law::words`] unless the law
    /// sends what it computed in the step (a wave, energy counters).
    fn sent_words(&self, z: &Self::State, _held: &Self::Held, _port: Option<Port>) -> [f64; 6] {
        self.words(z)
    }
    /// Once per step, after RK4, with what [`Law::hold`] returned: for a law that
    /// carries something from step to step outside its integrated state.
    fn after(&mut self, _held: &Self::Held) {}
}

/// What a law that predicts the other side's signals adds: the trace's prediction
/// columns, and the history of its predictions that later steps look up. A law that
/// predicts nothing implements it empty (every column NaN, nothing recorded).
pub trait Predicting: Law {
    /// After RK4: records what later steps look up, `z` being the state at `t_ns` and
    /// `predicted` what [`Law::rates`] reported at the first stage.
    fn record(&mut self, _t_ns: i64, _z: &Self::State, _predicted: Predicted) {}
    /// What the predictions are in safe mode, standing still.
    fn standing(&self) -> Predicted {
        Predicted::NONE
    }
    /// The trace's prediction columns for state `z`.
    fn predictions(&self, _z: &Self::State, _predicted: Predicted) -> Predictions {
        Predictions::NONE
    }
}

/// Whether a law's state is re-aligned with the peer's after an outage or a restart
/// ([`crate::align`]). A law that does not align implements it empty: safe mode then
/// ends at the first fresh sample.
pub trait Aligning: Law {
    /// Whether safe mode latches until the re-alignment protocol has run.
    const ALIGNS: bool = false;
    /// Whether every sample's words are [`Law::words`] (the copies re-alignment
    /// proposes); `false` for a law that sends them in safe mode only and other words
    /// outside it, so that a restarted master adopts the slave's copies only from a
    /// sample the slave sent in safe mode ([`crate::align`]).
    const COPIES_OUTSIDE_SAFE_MODE: bool = true;
    /// Re-alignment (only when [`Aligning::ALIGNS`]): the state becomes `words` and every
    /// stored value of it its standing value.
    fn realign(&mut self, _z: &mut Self::State, _words: &[f64; 6]) {}
}

/// A side's law as a node runs it: the law, its predictions and its alignment.
pub trait SideLaw: Law + Predicting + Aligning {}

impl<L: Law + Predicting + Aligning> SideLaw for L {}

/// A law whose rates contain a part that the other side's law of the scheme computes bit
/// for bit alike from the same state and held inputs (the proposed scheme's predictor
/// pair, duplicated on both sides by design). The simulator's pair of nodes
/// ([`crate::node::TwinPair`]) computes that part once for both sides while their keys
/// are equal; a networked side never uses it.
pub trait Twinned: Law {
    /// The shared part of a stage's rates.
    type Part: Copy;
    /// What [`Twinned::Part`] is a function of, as bits: two sides whose keys are equal
    /// (and whose models are) compute the same part at every stage of a step.
    type Key: Copy + Eq;
    /// The key of the step that `held` holds, from the state `z` at its start.
    fn twin_key(&self, z: &Self::State, held: &Self::Held) -> Self::Key;
    /// [`Law::rates`] with the shared part taken from `part` when given (the other side
    /// computed it), and the part used, for the other side to take.
    fn rates_twin(
        &self,
        models: &Models,
        stage: &Stage,
        z: &Self::State,
        held: &Self::Held,
        part: Option<&Self::Part>,
    ) -> (Output<Self::State>, Self::Part);
}

/// The parameters of a law that has none: an empty `[schemes.<name>]` table, or none.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

#[cfg(test)]
mod tests {
    use super::Energy;

    #[test]
    fn energy_counters_split_the_power_by_its_sign() {
        let e = Energy::default().after(2.0, 0.001).after(-3.0, 0.001).after(0.5, 0.002);
        assert_eq!(e, Energy { e_in: 0.002 + 0.001, e_out: 0.003 });
    }
}
