//! The slave side: every joint's slave plant with the environment ([`SlavePlant`]) and
//! the slave's law.

use super::{
    each_joint, node_from_core, stage_times, Core, Integrated, JointStepped, LinkReading, Node, NodeSetup, Rates, Rhs,
    StageRates, StageReport, Stepped, Telemetry,
};
use crate::law::{SideLaw, Signals, Stage, StateVector};
use crate::plant::{Coupling, Motion, Plant, Reading, SlavePlant};
use crate::role::Role;
use crate::sample::{PerJoint, Sample};

/// A slave joint's integrated state.
type State = <SlavePlant as Plant>::State;

/// Held over one slave step.
#[derive(Debug, Clone)]
struct Held<H> {
    /// In safe mode, the positions the joints hold.
    hold: Option<PerJoint<f64>>,
    law: PerJoint<H>,
    /// With an external plant, the measured environment force `Fe` (held over the step).
    measured_fe: Option<PerJoint<f64>>,
    /// The device is at fault: hold with damping alone (its force is not known).
    fault: bool,
    /// Each joint's environment disturbance at each of the step's [`stage_times`].
    disturbance: PerJoint<[f64; 3]>,
}

/// What [`SlaveNode::begin`] holds for the rest of a step.
#[derive(Debug, Clone)]
pub(super) struct Begun<H> {
    o: LinkReading,
    device: Option<Reading>,
    held: Held<H>,
    safe: bool,
    pub(super) t: f64,
    pub(super) h: f64,
}

/// The slave side: every joint's slave plant with the environment, coupled as the
/// side's arm is, and the slave's law `L` per joint.
#[derive(Debug, Clone)]
pub struct SlaveNode<L: SideLaw> {
    pub(super) core: Core<L>,
    plants: PerJoint<SlavePlant>,
    coupling: Coupling,
    x: PerJoint<State>,
    hold: Option<PerJoint<f64>>,
}

impl<L: SideLaw> SlaveNode<L> {
    pub fn new(setup: NodeSetup, params: L::Params) -> Self {
        let plants: PerJoint<SlavePlant> =
            setup.joints.iter().map(|j| SlavePlant::new(&j.models, j.environment)).collect();
        let x = plants.iter().zip(&setup.joints).map(|(p, j)| p.start(Motion { x: j.xs0, v: j.vs0 })).collect();
        let coupling = Coupling::new(setup.slave_arm.as_ref());
        Self { core: Core::new(setup, params, |j| [j.xs0, 0.0, 0.0], Role::Slave), plants, coupling, x, hold: None }
    }

    /// A slave restarted mid-run: each joint's plant resumes at rest at its `xs` (the
    /// last recorded position), in safe mode until the master re-aligns the copies.
    pub fn rejoin(mut setup: NodeSetup, params: L::Params, xs: &[f64]) -> Self {
        for (joint, &x) in setup.joints.iter_mut().zip(xs) {
            (joint.xs0, joint.vs0) = (x, 0.0);
        }
        let mut node = Self::new(setup, params);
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
        let proposal = core.align.slave_step(t_ns, bound, stale, core.link.freshest.as_ref());
        core.settle(proposal, stale)
    }

    /// The derivative of every joint's slave state at time `t` (s), the `i`-th of the
    /// step's [`stage_times`], with the held inputs; the law's rates computed as `r`
    /// says, the plants coupled as the side's arm is.
    #[inline(always)]
    fn rates(
        &self,
        i: usize,
        t: f64,
        x: &PerJoint<State>,
        z: &PerJoint<L::State>,
        held: &Held<L::Held>,
        r: impl StageRates<L>,
    ) -> Rates<PerJoint<State>, PerJoint<L::State>> {
        let mut rates = each_joint(x.len(), |j| {
            let (plant, x, m) = (&self.plants[j], &x[j], &self.core.setup.joints[j].models);
            let p = &m.params;
            let Motion { x: xs, v: vs } = plant.motion(x);
            let fe = held.measured_fe.as_ref().map_or_else(|| plant.outside(x, held.disturbance[j][i]), |f| f[j]);
            // Safe mode: the slave stops tracking and holds where it was, with damping,
            // compensating the environment's force; the law's state stands still.
            let standing = || self.core.lanes[j].law.standing();
            let (u, dzj, predicted, port) = match &held.hold {
                Some(h) if held.fault => (-p.bs * vs - p.ks * (xs - h[j]), L::State::zeros(), standing(), None),
                Some(h) => (fe - p.bs * vs - p.ks * (xs - h[j]), L::State::zeros(), standing(), None),
                None => {
                    let stage = Stage { t, own: Signals { x: xs, v: vs, force: fe } };
                    let out = r.rates(j, &self.core.lanes[j].law, m, &stage, &z[j], &held.law[j]);
                    (out.u, out.dz, out.predicted, Some(out.port))
                }
            };
            (plant.rates(x, u, fe, held.measured_fe.is_some()), dzj, StageReport { u, predicted, force: fe, port })
        });
        let report = &rates.report;
        self.coupling.couple(&self.plants, x, &mut rates.dx, |j| -report[j].force);
        rates
    }

    /// Every joint's law's [`crate::law::Twinned::twin_key`] for the step `b` began,
    /// `None` in safe mode (where the law's rates are not used).
    pub(super) fn twin_key(&self, b: &Begun<L::Held>) -> Option<PerJoint<L::Key>>
    where
        L: crate::law::Twinned,
    {
        let lanes = self.core.lanes.iter().zip(&self.core.z).zip(&b.held.law);
        b.held.hold.is_none().then(|| lanes.map(|((lane, z), held)| lane.law.twin_key(z, held)).collect())
    }

    /// The plants' and the laws' states at the step's start, as RK4 starts from them.
    pub(super) fn state(&self) -> (&PerJoint<State>, &PerJoint<L::State>) {
        (&self.x, &self.core.z)
    }

    /// A step's start: takes in `arrived`, reads the device, settles safe mode and holds
    /// the law's inputs; RK4 ([`SlaveNode::rates`]) and [`SlaveNode::end`] follow.
    pub(super) fn begin(&mut self, t_ns: i64, arrived: &[Sample]) -> Begun<L::Held> {
        let o = self.core.link.observe(&self.core.setup, t_ns, arrived, Role::Slave);
        // An external plant is measured: its freshest state replaces the integrated one
        // (carried forward to the step).
        let (device, measured_fe) = self.core.measure(t_ns, &self.plants, &mut self.x);
        let fault = device.is_some_and(|d| d.fault);
        let safe = self.safe(t_ns, o.stale || fault);
        self.hold = match (safe, self.hold.take()) {
            (false, _) => None,
            (true, Some(h)) => Some(h),
            (true, None) => Some(self.plants.iter().zip(&self.x).map(|(p, x)| p.motion(x).x).collect()),
        };
        let law = self.core.hold(t_ns, &o, o.used.s2m_ns, |j| j.xm0);
        let t = t_ns as f64 * 1e-9;
        let h = self.core.setup.step_ns as f64 * 1e-9;
        let times = stage_times(t, h);
        let disturbance =
            self.core.setup.joints.iter().map(|j| times.map(|t| j.environment_disturbance.at(t))).collect();
        let held = Held { hold: self.hold.clone(), law, measured_fe, fault, disturbance };
        Begun { o, device, held, safe, t, h }
    }

    /// A step's end, after RK4 gave `next`: the words, the sample and the telemetry.
    pub(super) fn end(
        &mut self,
        t_ns: i64,
        b: &Begun<L::Held>,
        next: Integrated<PerJoint<State>, PerJoint<L::State>>,
    ) -> Sample {
        let Begun { o, device, held, safe, .. } = b;
        let mut joints = PerJoint::<JointStepped>::with_capacity(self.x.len());
        for (j, first) in next.first.iter().enumerate() {
            let StageReport { u, predicted, force: fe, port } = *first;
            let lane = &mut self.core.lanes[j];
            let words = lane.law.sent_words(&self.core.z[j], &held.law[j], port);
            lane.law.after(&held.law[j]);
            let Motion { x, v } = self.plants[j].motion(&self.x[j]);
            let sent = Signals { x, v, force: fe };
            let u = self.core.external.as_ref().map_or(u, |e| e.saturate(u));
            joints.push(JointStepped { sent, plant_force: fe, u, predicted, port: port.unwrap_or_default(), words });
        }
        let sync = self.core.align.info(*safe);
        let stepped = Stepped { safe: *safe, sync, device: *device };
        let sample = self.core.finish(t_ns, o, stepped, &joints);
        self.x = next.x;
        self.core.z = next.z;
        sample
    }
}

/// A begun step's right-hand side: [`SlaveNode::rates`] with what it holds.
impl<L: SideLaw, R: StageRates<L>> Rhs<PerJoint<State>, PerJoint<L::State>> for (&SlaveNode<L>, &Begun<L::Held>, R) {
    #[inline(always)]
    fn at(
        &self,
        i: usize,
        t: f64,
        x: &PerJoint<State>,
        z: &PerJoint<L::State>,
    ) -> Rates<PerJoint<State>, PerJoint<L::State>> {
        self.0.rates(i, t, x, z, &self.1.held, self.2)
    }
}

impl<L: SideLaw> Node for SlaveNode<L> {
    node_from_core!();
}
