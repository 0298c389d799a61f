//! The master side: every joint's master plant with the operator ([`MasterPlant`]) and
//! the master's law.

use super::{
    each_joint, node_from_core, stage_times, Core, Integrated, JointStepped, LinkReading, Node, NodeSetup, Rates, Rhs,
    StageRates, StageReport, Stepped, Telemetry,
};
use crate::law::{SideLaw, Signals, Stage, StateVector};
use crate::plant::{Coupling, MasterPlant, Motion, OperatorDrive, Plant, Reading};
use crate::role::Role;
use crate::sample::{PerJoint, Sample};
use crate::signal::Signal;

/// A master joint's integrated state.
type State = <MasterPlant as Plant>::State;

/// Held over one master step.
#[derive(Debug, Clone)]
struct Held<H> {
    safe: bool,
    law: PerJoint<H>,
    /// With an external plant, the measured operator force `Fh` (held over the step:
    /// the plant is measured, not integrated).
    measured_fh: Option<PerJoint<f64>>,
    /// What drives each joint's operator force at each of the step's [`stage_times`].
    drive: PerJoint<[OperatorDrive; 3]>,
}

/// What [`MasterNode::begin`] holds for the rest of a step.
#[derive(Debug, Clone)]
pub(super) struct Begun<H> {
    o: LinkReading,
    device: Option<Reading>,
    held: Held<H>,
    pub(super) t: f64,
    pub(super) h: f64,
}

/// `Fhext` at one stage time, kept by the time's bits.
#[derive(Debug, Clone, Copy)]
struct KeptForce {
    t_bits: u64,
    fhext: f64,
}

/// The master side: every joint's master plant with the operator, coupled as the side's
/// arm is, and the master's law `L` per joint.
#[derive(Debug, Clone)]
pub struct MasterNode<L: SideLaw> {
    pub(super) core: Core<L>,
    plants: PerJoint<MasterPlant>,
    coupling: Coupling,
    x: PerJoint<State>,
    external_force: PerJoint<f64>,
    /// Each joint's `Fhext` at the last stage time of the step before: usually this
    /// step's first (a known signal of time only; an external force is not kept).
    last_fhext: PerJoint<KeptForce>,
}

impl<L: SideLaw> MasterNode<L> {
    pub fn new(setup: NodeSetup, params: L::Params) -> Self {
        let plants: PerJoint<MasterPlant> = setup.joints.iter().map(|j| MasterPlant::new(&j.models)).collect();
        let x = plants.iter().zip(&setup.joints).map(|(p, j)| p.start(Motion { x: j.xm0, v: j.vm0 })).collect();
        let coupling = Coupling::new(setup.master_arm.as_ref());
        let unknown = KeptForce { t_bits: f64::NAN.to_bits(), fhext: 0.0 };
        Self {
            external_force: setup.joints.iter().map(|_| 0.0).collect(),
            last_fhext: setup.joints.iter().map(|_| unknown).collect(),
            core: Core::new(setup, params, |j| [j.xm0, 0.0, 0.0], Role::Master),
            plants,
            coupling,
            x,
        }
    }

    /// A master restarted mid-run: each joint's plant resumes at rest at its `xm` (the
    /// last recorded position), the operator filter at zero, and it stays in safe mode
    /// until the slave's copies have been transferred ([`crate::align`]). Its histories
    /// start at its first step; lookups before it answer that step's values.
    pub fn rejoin(mut setup: NodeSetup, params: L::Params, xm: &[f64]) -> Self {
        for (joint, &x) in setup.joints.iter_mut().zip(xm) {
            (joint.xm0, joint.vm0) = (x, 0.0);
        }
        let mut node = Self::new(setup, params);
        node.core.rejoined();
        node
    }

    #[inline(always)]
    fn fhext(&self, j: usize, t: f64) -> f64 {
        match self.core.setup.joints[j].operator_force {
            Signal::External => self.external_force[j],
            ref s => s.at(t),
        }
    }

    /// Safe mode from staleness and, when the law aligns, the re-alignment protocol.
    fn safe(&mut self, t_ns: i64, stale: bool) -> bool {
        if !L::ALIGNS {
            return stale;
        }
        let core = &mut self.core;
        let (step, bound) = (core.setup.step_ns, core.setup.delay_bound_ns);
        let proposal = {
            let (lanes, z) = (&core.lanes, &core.z);
            let own = || lanes.iter().zip(z).map(|(lane, z)| lane.law.words(z)).collect();
            core.align.master_step(t_ns, step, bound, stale, core.link.freshest.as_ref(), own)
        };
        core.settle(proposal, stale)
    }

    /// The derivative of every joint's master state at time `t` (s), the `i`-th of the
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
            let Motion { x: xm, v: vm } = plant.motion(x);
            let fh = held.measured_fh.as_ref().map_or_else(|| plant.outside(x, held.drive[j][i]), |f| f[j]);
            // Safe mode: the master stops reflecting force and keeps its own impedance
            // only; the law's state stands still (its inputs are stale), on both sides
            // alike.
            let (u, dzj, predicted, port) = if held.safe {
                (-p.alpha * fh - p.bm * vm - p.km * xm, L::State::zeros(), self.core.lanes[j].law.standing(), None)
            } else {
                let stage = Stage { t, own: Signals { x: xm, v: vm, force: fh } };
                let out = r.rates(j, &self.core.lanes[j].law, m, &stage, &z[j], &held.law[j]);
                (out.u, out.dz, out.predicted, Some(out.port))
            };
            (plant.rates(x, u, fh, held.measured_fh.is_some()), dzj, StageReport { u, predicted, force: fh, port })
        });
        let report = &rates.report;
        self.coupling.couple(&self.plants, x, &mut rates.dx, |j| report[j].force);
        rates
    }

    /// How many joints the side has.
    pub(super) fn joints(&self) -> usize {
        self.x.len()
    }

    /// The plants' and the laws' states at the step's start, as RK4 starts from them.
    pub(super) fn state(&self) -> (&PerJoint<State>, &PerJoint<L::State>) {
        (&self.x, &self.core.z)
    }

    /// A step's start: takes in `arrived`, reads the device, settles safe mode and holds
    /// the law's inputs; RK4 ([`MasterNode::rates`]) and [`MasterNode::end`] follow.
    pub(super) fn begin(&mut self, t_ns: i64, arrived: &[Sample]) -> Begun<L::Held> {
        let o = self.core.link.observe(&self.core.setup, t_ns, arrived, Role::Master);
        // An external plant is measured: its freshest state replaces the integrated one
        // (carried forward to the step), and the operator filter (the operator's model)
        // runs on the measured position.
        let (device, measured_fh) = self.core.measure(t_ns, &self.plants, &mut self.x);
        let fault = device.is_some_and(|d| d.fault);
        let safe = self.safe(t_ns, o.stale || fault);
        let t = t_ns as f64 * 1e-9;
        let h = self.core.setup.step_ns as f64 * 1e-9;
        let times = stage_times(t, h);
        let drive = (0..self.x.len()).map(|j| self.drive(j, times)).collect();
        let law = self.core.hold(t_ns, &o, o.used.m2s_ns, |j| j.xs0);
        let held = Held { safe, law, measured_fh, drive };
        Begun { o, device, held, t, h }
    }

    /// What drives joint `j`'s operator force at the step's stage times: `Fhext` (kept
    /// from the step before where its last stage time is this step's first) and the
    /// disturbance.
    fn drive(&mut self, j: usize, times: [f64; 3]) -> [OperatorDrive; 3] {
        let joint = &self.core.setup.joints[j];
        let known = !matches!(joint.operator_force, Signal::External);
        let fhext = times.map(|t| match self.last_fhext[j] {
            KeptForce { t_bits, fhext } if known && t_bits == t.to_bits() => fhext,
            _ => self.fhext(j, t),
        });
        self.last_fhext[j] = KeptForce { t_bits: times[2].to_bits(), fhext: fhext[2] };
        let disturbance = times.map(|t| self.core.setup.joints[j].operator_disturbance.at(t));
        [0, 1, 2].map(|i| OperatorDrive { fhext: fhext[i], disturbance: disturbance[i] })
    }

    /// Every joint's law's [`crate::law::Twinned::twin_key`] for the step `b` began,
    /// `None` in safe mode (where the law's rates are not used).
    pub(super) fn twin_key(&self, b: &Begun<L::Held>) -> Option<PerJoint<L::Key>>
    where
        L: crate::law::Twinned,
    {
        let lanes = self.core.lanes.iter().zip(&self.core.z).zip(&b.held.law);
        (!b.held.safe).then(|| lanes.map(|((lane, z), held)| lane.law.twin_key(z, held)).collect())
    }

    /// A step's end, after RK4 gave `next`: the words, the sample and the telemetry.
    pub(super) fn end(
        &mut self,
        t_ns: i64,
        b: &Begun<L::Held>,
        next: Integrated<PerJoint<State>, PerJoint<L::State>>,
    ) -> Sample {
        let Begun { o, device, held, .. } = b;
        let mut joints = PerJoint::<JointStepped>::with_capacity(self.x.len());
        for (j, first) in next.first.iter().enumerate() {
            let StageReport { u, predicted, force: fh, port } = *first;
            let lane = &mut self.core.lanes[j];
            // With a proposal open, the words carried are the proposed state.
            let words = match self.core.align.proposal() {
                Some(p) => p.state[j],
                None => lane.law.sent_words(&self.core.z[j], &held.law[j], port),
            };
            lane.law.after(&held.law[j]);
            // Measured, Fhext is what the operator adds to the impedance the model has of
            // them.
            let fhext = match &held.measured_fh {
                Some(fh) => fh[j] - self.plants[j].modelled(&self.x[j]),
                None => held.drive[j][0].fhext,
            };
            // A device at fault is commanded no force at all.
            let u = match (device, &self.core.external) {
                (Some(d), _) if d.fault => 0.0,
                (Some(_), Some(e)) => e.saturate(u),
                _ => u,
            };
            let Motion { x, v } = self.plants[j].motion(&self.x[j]);
            let sent = Signals { x, v, force: fhext };
            joints.push(JointStepped { sent, plant_force: fh, u, predicted, port: port.unwrap_or_default(), words });
        }
        let sync = self.core.align.info(held.safe);
        let stepped = Stepped { safe: held.safe, sync, device: *device };
        let sample = self.core.finish(t_ns, o, stepped, &joints);
        self.x = next.x;
        self.core.z = next.z;
        sample
    }
}

/// A begun step's right-hand side: [`MasterNode::rates`] with what it holds.
impl<L: SideLaw, R: StageRates<L>> Rhs<PerJoint<State>, PerJoint<L::State>> for (&MasterNode<L>, &Begun<L::Held>, R) {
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

impl<L: SideLaw> Node for MasterNode<L> {
    node_from_core!();

    fn set_external_force(&mut self, force_n: &[f64]) {
        for (mine, &f) in self.external_force.iter_mut().zip(force_n) {
            *mine = f;
        }
    }
}
