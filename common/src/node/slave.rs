//! The slave side: the slave plant with the environment ([`SlavePlant`]) and the slave's
//! law.

use super::{
    node_from_core, stage_times, Core, Integrated, LinkReading, Node, NodeSetup, Rates, Rhs, StageRates, StageReport,
    Stepped, Telemetry,
};
use crate::law::{SideLaw, Signals, Stage, StateVector};
use crate::plant::{Motion, Plant, Reading, SlavePlant};
use crate::role::Role;
use crate::sample::Sample;

/// The slave plant's integrated state.
type State = <SlavePlant as Plant>::State;

/// Held over one slave step.
#[derive(Debug, Clone, Copy)]
struct Held<H> {
    /// In safe mode, the position the slave holds.
    hold: Option<f64>,
    law: H,
    /// With an external plant, the measured environment force `Fe` (held over the step).
    measured_fe: Option<f64>,
    /// The device is at fault: hold with damping alone (its force is not known).
    fault: bool,
    /// The environment's disturbance at each of the step's [`stage_times`].
    disturbance: [f64; 3],
}

/// What [`SlaveNode::begin`] holds for the rest of a step.
#[derive(Debug, Clone, Copy)]
pub(super) struct Begun<H> {
    o: LinkReading,
    device: Option<Reading>,
    held: Held<H>,
    safe: bool,
    pub(super) t: f64,
    pub(super) h: f64,
}

/// The slave side: the slave plant with the environment, and the slave's law `L`.
#[derive(Debug, Clone)]
pub struct SlaveNode<L: SideLaw> {
    pub(super) core: Core<L>,
    plant: SlavePlant,
    x: State,
    hold: Option<f64>,
}

impl<L: SideLaw> SlaveNode<L> {
    pub fn new(setup: NodeSetup, params: L::Params) -> Self {
        let plant = SlavePlant::new(&setup.models);
        let x = plant.start(Motion { x: setup.xs0, v: setup.vs0 });
        let rest = [setup.xs0, 0.0, 0.0];
        Self { core: Core::new(setup, params, rest, Role::Slave), plant, x, hold: None }
    }

    /// A slave restarted mid-run: its plant resumes at rest at `xs` (the last recorded
    /// position), in safe mode until the master re-aligns the copies.
    pub fn rejoin(setup: NodeSetup, params: L::Params, xs: f64) -> Self {
        let mut node = Self::new(NodeSetup { xs0: xs, vs0: 0.0, ..setup }, params);
        node.core.rejoined();
        node
    }

    /// See [`super::MasterNode`]'s: the slave follows the master's proposals.
    fn safe(&mut self, t_ns: i64, stale: bool) -> bool {
        if !L::ALIGNS {
            return stale;
        }
        let core = &mut self.core;
        let bound = core.setup.delay_bound_ns;
        let proposal = core.align.slave_step(t_ns, bound, stale, core.link.freshest.map(|s| s.sync));
        core.settle(proposal, stale)
    }

    /// The derivative of the slave state at time `t` (s), the `i`-th of the step's
    /// [`stage_times`], with the held inputs; the law's rates computed as `r` says.
    #[inline(always)]
    fn rates(
        &self,
        i: usize,
        t: f64,
        x: &State,
        z: &L::State,
        held: &Held<L::Held>,
        r: impl StageRates<L>,
    ) -> Rates<State, L::State> {
        let p = &self.core.setup.models.params;
        let Motion { x: xs, v: vs } = self.plant.motion(x);
        let fe = held.measured_fe.unwrap_or_else(|| self.plant.outside(x, held.disturbance[i]));
        // Safe mode: the slave stops tracking and holds where it was, with damping,
        // compensating the environment's force; the law's state stands still.
        let (u, dz, predicted, port) = match held.hold {
            Some(h) if held.fault => (-p.bs * vs - p.ks * (xs - h), L::State::zeros(), self.core.law.standing(), None),
            Some(h) => (fe - p.bs * vs - p.ks * (xs - h), L::State::zeros(), self.core.law.standing(), None),
            None => {
                let stage = Stage { t, own: Signals { x: xs, v: vs, force: fe } };
                let out = r.rates(&self.core.law, &self.core.setup.models, &stage, z, &held.law);
                (out.u, out.dz, out.predicted, Some(out.port))
            }
        };
        let dx = self.plant.rates(x, u, fe, held.measured_fe.is_some());
        Rates { dx, dz, report: StageReport { u, predicted, force: fe, port } }
    }

    /// The law's [`crate::law::Twinned::twin_key`] for the step `b` began, `None` in
    /// safe mode (where the law's rates are not used).
    pub(super) fn twin_key(&self, b: &Begun<L::Held>) -> Option<L::Key>
    where
        L: crate::law::Twinned,
    {
        b.held.hold.is_none().then(|| self.core.law.twin_key(&self.core.z, &b.held.law))
    }

    /// The plant's and the law's states at the step's start, as RK4 starts from them.
    pub(super) fn state(&self) -> (&State, &L::State) {
        (&self.x, &self.core.z)
    }

    /// A step's start: takes in `arrived`, reads the device, settles safe mode and holds
    /// the law's inputs; RK4 ([`SlaveNode::rates`]) and [`SlaveNode::end`] follow.
    pub(super) fn begin(&mut self, t_ns: i64, arrived: &[Sample]) -> Begun<L::Held> {
        let setup = &self.core.setup;
        let o = self.core.link.observe(setup, t_ns, arrived, Role::Slave, setup.xm0);
        // An external plant is measured: its freshest state replaces the integrated one
        // (carried forward to the step).
        let device = self.core.measured(t_ns);
        if let Some(motion) = device.and_then(|d| d.motion()) {
            self.plant.place(&mut self.x, motion);
        }
        let measured_fe = device.map(|d| d.force);
        let fault = device.is_some_and(|d| d.fault);
        let safe = self.safe(t_ns, o.stale || fault);
        self.hold = match (safe, self.hold) {
            (false, _) => None,
            (true, Some(h)) => Some(h),
            (true, None) => Some(self.plant.motion(&self.x).x),
        };
        let inputs = self.core.inputs(t_ns, &o, o.used.s2m_ns);
        let t = t_ns as f64 * 1e-9;
        let h = self.core.setup.step_ns as f64 * 1e-9;
        let disturbance = stage_times(t, h).map(|t| self.core.setup.environment_disturbance.at(t));
        let law = self.core.law.hold(&self.core.z, &inputs);
        let held = Held { hold: self.hold, law, measured_fe, fault, disturbance };
        Begun { o, device, held, safe, t, h }
    }

    /// A step's end, after RK4 gave `next`: the words, the sample and the telemetry.
    pub(super) fn end(&mut self, t_ns: i64, b: &Begun<L::Held>, next: Integrated<State, L::State>) -> Sample {
        let StageReport { u, predicted, force: fe, port } = next.first;
        let Begun { o, device, held, safe, .. } = *b;
        let words = self.core.law.sent_words(&self.core.z, &held.law, port);
        self.core.law.after(&held.law);
        let sync = self.core.align.info(safe, words);
        let Motion { x, v } = self.plant.motion(&self.x);
        let sent = Signals { x, v, force: fe };
        let u = self.core.external.map_or(u, |e| e.saturate(u));
        let stepped =
            Stepped { sent, plant_force: fe, u, predicted, safe, sync, port: port.unwrap_or_default(), device };
        let sample = self.core.finish(t_ns, &o, stepped);
        self.x = next.x;
        self.core.z = next.z;
        sample
    }
}

/// A begun step's right-hand side: [`SlaveNode::rates`] with what it holds.
impl<L: SideLaw, R: StageRates<L>> Rhs<State, L::State> for (&SlaveNode<L>, &Begun<L::Held>, R) {
    #[inline(always)]
    fn at(&self, i: usize, t: f64, x: &State, z: &L::State) -> Rates<State, L::State> {
        self.0.rates(i, t, x, z, &self.1.held, self.2)
    }
}

impl<L: SideLaw> Node for SlaveNode<L> {
    node_from_core!();
}
