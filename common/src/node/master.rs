//! The master side: the master plant with the operator ([`MasterPlant`]) and the
//! master's law.

use super::{
    node_from_core, stage_times, Core, Integrated, LinkReading, Node, NodeSetup, Rates, Rhs, StageRates, StageReport,
    Stepped, Telemetry,
};
use crate::law::{SideLaw, Signals, Stage, StateVector};
use crate::plant::{MasterPlant, Motion, OperatorDrive, Plant, Reading};
use crate::role::Role;
use crate::sample::Sample;
use crate::signal::Signal;

/// The master plant's integrated state.
type State = <MasterPlant as Plant>::State;

/// Held over one master step.
#[derive(Debug, Clone, Copy)]
struct Held<H> {
    safe: bool,
    law: H,
    /// With an external plant, the measured operator force `Fh` (held over the step:
    /// the plant is measured, not integrated).
    measured_fh: Option<f64>,
    /// What drives the operator's force at each of the step's [`stage_times`].
    drive: [OperatorDrive; 3],
}

/// What [`MasterNode::begin`] holds for the rest of a step.
#[derive(Debug, Clone, Copy)]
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

/// The master side: the master plant with the operator, and the master's law `L`.
#[derive(Debug, Clone)]
pub struct MasterNode<L: SideLaw> {
    pub(super) core: Core<L>,
    plant: MasterPlant,
    x: State,
    external_force: f64,
    /// `Fhext` at the last stage time of the step before: usually this step's first (a
    /// known signal of time only; an external force is not kept).
    last_fhext: KeptForce,
}

impl<L: SideLaw> MasterNode<L> {
    pub fn new(setup: NodeSetup, params: L::Params) -> Self {
        let plant = MasterPlant::new(&setup.models);
        let x = plant.start(Motion { x: setup.xm0, v: setup.vm0 });
        let rest = [setup.xm0, 0.0, 0.0];
        Self {
            core: Core::new(setup, params, rest, Role::Master),
            plant,
            x,
            external_force: 0.0,
            last_fhext: KeptForce { t_bits: f64::NAN.to_bits(), fhext: 0.0 },
        }
    }

    /// A master restarted mid-run: its plant resumes at rest at `xm` (the last recorded
    /// position), the operator filter at zero, and it stays in safe mode until the
    /// slave's copies have been transferred ([`crate::align`]). Its histories start at
    /// its first step; lookups before it answer that step's values.
    pub fn rejoin(setup: NodeSetup, params: L::Params, xm: f64) -> Self {
        let mut node = Self::new(NodeSetup { xm0: xm, vm0: 0.0, ..setup }, params);
        node.core.rejoined();
        node
    }

    #[inline(always)]
    fn fhext(&self, t: f64) -> f64 {
        match self.core.setup.operator_force {
            Signal::External => self.external_force,
            ref s => s.at(t),
        }
    }

    /// Safe mode from staleness and, when the law aligns, the re-alignment protocol.
    fn safe(&mut self, t_ns: i64, stale: bool) -> bool {
        if !L::ALIGNS {
            return stale;
        }
        let core = &mut self.core;
        let own = core.law.words(&core.z);
        let peer = core.link.freshest.map(|s| (s.stamp_ns, s.sync));
        let (step, bound) = (core.setup.step_ns, core.setup.delay_bound_ns);
        let proposal = core.align.master_step(t_ns, step, bound, stale, peer, own);
        core.settle(proposal, stale)
    }

    /// The derivative of the master state at time `t` (s), the `i`-th of the step's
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
        let m = &self.core.setup.models;
        let p = &m.params;
        let Motion { x: xm, v: vm } = self.plant.motion(x);
        let fh = held.measured_fh.unwrap_or_else(|| self.plant.outside(x, held.drive[i]));
        // Safe mode: the master stops reflecting force and keeps its own impedance only;
        // the law's state stands still (its inputs are stale), on both sides alike.
        let (u, dz, predicted, port) = if held.safe {
            (-p.alpha * fh - p.bm * vm - p.km * xm, L::State::zeros(), self.core.law.standing(), None)
        } else {
            let stage = Stage { t, own: Signals { x: xm, v: vm, force: fh } };
            let out = r.rates(&self.core.law, m, &stage, z, &held.law);
            (out.u, out.dz, out.predicted, Some(out.port))
        };
        let dx = self.plant.rates(x, u, fh, held.measured_fh.is_some());
        Rates { dx, dz, report: StageReport { u, predicted, force: fh, port } }
    }

    /// The plant's and the law's states at the step's start, as RK4 starts from them.
    pub(super) fn state(&self) -> (&State, &L::State) {
        (&self.x, &self.core.z)
    }

    /// A step's start: takes in `arrived`, reads the device, settles safe mode and holds
    /// the law's inputs; RK4 ([`MasterNode::rates`]) and [`MasterNode::end`] follow.
    pub(super) fn begin(&mut self, t_ns: i64, arrived: &[Sample]) -> Begun<L::Held> {
        let setup = &self.core.setup;
        let o = self.core.link.observe(setup, t_ns, arrived, Role::Master, setup.xs0);
        // An external plant is measured: its freshest state replaces the integrated one
        // (carried forward to the step), and the operator filter (the operator's model)
        // runs on the measured position.
        let device = self.core.measured(t_ns);
        if let Some(motion) = device.and_then(|d| d.motion()) {
            self.plant.place(&mut self.x, motion);
        }
        let measured_fh = device.map(|d| d.force);
        let fault = device.is_some_and(|d| d.fault);
        let safe = self.safe(t_ns, o.stale || fault);
        let t = t_ns as f64 * 1e-9;
        let h = self.core.setup.step_ns as f64 * 1e-9;
        let drive = self.drive(stage_times(t, h));
        let inputs = self.core.inputs(t_ns, &o, o.used.m2s_ns);
        let held = Held { safe, law: self.core.law.hold(&self.core.z, &inputs), measured_fh, drive };
        Begun { o, device, held, t, h }
    }

    /// What drives the operator's force at the step's stage times: `Fhext` (kept from
    /// the step before where its last stage time is this step's first) and the
    /// disturbance.
    fn drive(&mut self, times: [f64; 3]) -> [OperatorDrive; 3] {
        let known = !matches!(self.core.setup.operator_force, Signal::External);
        let fhext = times.map(|t| match self.last_fhext {
            KeptForce { t_bits, fhext } if known && t_bits == t.to_bits() => fhext,
            _ => self.fhext(t),
        });
        self.last_fhext = KeptForce { t_bits: times[2].to_bits(), fhext: fhext[2] };
        let disturbance = times.map(|t| self.core.setup.operator_disturbance.at(t));
        [0, 1, 2].map(|i| OperatorDrive { fhext: fhext[i], disturbance: disturbance[i] })
    }

    /// The law's [`crate::law::Twinned::twin_key`] for the step `b` began, `None` in
    /// safe mode (where the law's rates are not used).
    pub(super) fn twin_key(&self, b: &Begun<L::Held>) -> Option<L::Key>
    where
        L: crate::law::Twinned,
    {
        (!b.held.safe).then(|| self.core.law.twin_key(&self.core.z, &b.held.law))
    }

    /// A step's end, after RK4 gave `next`: the words, the sample and the telemetry.
    pub(super) fn end(&mut self, t_ns: i64, b: &Begun<L::Held>, next: Integrated<State, L::State>) -> Sample {
        let StageReport { u, predicted, force: fh, port } = next.first;
        let Begun { o, device, held, .. } = *b;
        // With a proposal open, the words carried are the proposed state.
        let words = match self.core.align.proposal() {
            Some(p) => p.state,
            None => self.core.law.sent_words(&self.core.z, &held.law, port),
        };
        self.core.law.after(&held.law);
        let sync = self.core.align.info(held.safe, words);
        // Measured, Fhext is what the operator adds to the impedance the model has of them.
        let fhext = match held.measured_fh {
            Some(fh) => fh - self.plant.modelled(&self.x),
            None => held.drive[0].fhext,
        };
        // A device at fault is commanded no force at all.
        let u = match (device, self.core.external) {
            (Some(d), _) if d.fault => 0.0,
            (Some(_), Some(e)) => e.saturate(u),
            _ => u,
        };
        let Motion { x, v } = self.plant.motion(&self.x);
        let sent = Signals { x, v, force: fhext };
        let safe = held.safe;
        let stepped =
            Stepped { sent, plant_force: fh, u, predicted, safe, sync, port: port.unwrap_or_default(), device };
        let sample = self.core.finish(t_ns, &o, stepped);
        self.x = next.x;
        self.core.z = next.z;
        sample
    }
}

/// A begun step's right-hand side: [`MasterNode::rates`] with what it holds.
impl<L: SideLaw, R: StageRates<L>> Rhs<State, L::State> for (&MasterNode<L>, &Begun<L::Held>, R) {
    #[inline(always)]
    fn at(&self, i: usize, t: f64, x: &State, z: &L::State) -> Rates<State, L::State> {
        self.0.rates(i, t, x, z, &self.1.held, self.2)
    }
}

impl<L: SideLaw> Node for MasterNode<L> {
    node_from_core!();

    fn set_external_force(&mut self, force_n: f64) {
        self.external_force = force_n;
    }
}
