//! The master side: plant (1), operator (2) and the master's law.

use super::{
    law_rates, node_from_core, stage_times, Aux, Core, Integrated, Measured, Node, NodeSetup, Observed, Rhs, Stepped,
    Telemetry, Twinning,
};
use crate::law::{Law, Signals, Stage, StateVector};
use crate::sample::Sample;
use crate::signal::Signal;
use nalgebra::SVector;

/// The master's own state: plant position and velocity, operator filter.
type Plant = SVector<f64, 4>;
const XM: usize = 0;
const VM: usize = 1;
const W1: usize = 2;
const W2: usize = 3;

/// Held over one master step.
#[derive(Debug, Clone, Copy)]
struct Held<H> {
    safe: bool,
    law: H,
    /// With an external plant, the measured operator force `Fh` (held over the step:
    /// the plant is measured, not integrated).
    measured_fh: Option<f64>,
    /// `Fhext` and the disturbance at each of the step's [`stage_times`].
    fhext: [f64; 3],
    disturbance: [f64; 3],
}

/// What [`MasterNode::begin`] holds for the rest of a step.
#[derive(Debug, Clone, Copy)]
pub(super) struct Begun<H> {
    o: Observed,
    device: Option<Measured>,
    held: Held<H>,
    pub(super) t: f64,
    pub(super) h: f64,
}

/// The master side: plant (1), operator (2), the master's law `L`.
#[derive(Debug, Clone)]
pub struct MasterNode<L: Law> {
    pub(super) core: Core<L>,
    x: Plant,
    external_force: f64,
    /// `Fhext` at the last stage time of the step before, by the time's bits: usually
    /// this step's first (a known signal of time only; an external force is not kept).
    last_fhext: (u64, f64),
}

impl<L: Law> MasterNode<L> {
    pub fn new(setup: NodeSetup, params: L::Params) -> Self {
        let mut x = Plant::zeros();
        x[XM] = setup.xm0;
        x[VM] = setup.vm0;
        let rest = [setup.xm0, 0.0, 0.0];
        Self {
            core: Core::new(setup, params, rest, true),
            x,
            external_force: 0.0,
            last_fhext: (f64::NAN.to_bits(), 0.0),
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

    /// The derivative of the master state at time `t` (s) with the held inputs, the
    /// control, the predictions and the operator force `Fh`.
    #[inline(always)]
    fn rates(
        &self,
        i: usize,
        t: f64,
        x: &Plant,
        z: &L::State,
        held: &Held<L::Held>,
        twin: Twinning<L::Twin>,
    ) -> (Plant, L::State, Aux) {
        let m = &self.core.setup.models;
        let p = &m.params;
        let (xm, vm, w) = (x[XM], x[VM], [x[W1], x[W2]]);
        let fh = held.measured_fh.unwrap_or_else(|| m.operator.output(w, xm) + held.fhext[i] + held.disturbance[i]);
        let dw = m.operator.derivative(w, xm);
        // Safe mode: the master stops reflecting force and keeps its own impedance only;
        // the law's state stands still (its inputs are stale), on both sides alike.
        let (um, dz, predicted, port) = if held.safe {
            (-p.alpha * fh - p.bm * vm - p.km * xm, L::State::zeros(), self.core.law.standing(), None)
        } else {
            let out = law_rates(
                &self.core.law,
                m,
                &Stage { t, own: Signals { x: xm, v: vm, force: fh } },
                z,
                &held.law,
                twin,
            );
            (out.u, out.dz, out.predicted, Some(out.port))
        };
        let mut dx = Plant::zeros();
        if held.measured_fh.is_none() {
            dx[XM] = vm;
            dx[VM] = (um + fh) / p.mm;
        }
        dx[W1] = dw[0];
        dx[W2] = dw[1];
        (dx, dz, (um, predicted, fh, port))
    }

    /// The law's [`Law::twin_key`] for the step `b` began, `None` in safe mode (where the
    /// law's rates are not used).
    pub(super) fn twin_key(&self, b: &Begun<L::Held>) -> Option<L::TwinKey> {
        if b.held.safe {
            return None;
        }
        self.core.law.twin_key(&self.core.z, &b.held.law)
    }

    /// The plant's and the law's states at the step's start, as RK4 starts from them.
    pub(super) fn state(&self) -> (&Plant, &L::State) {
        (&self.x, &self.core.z)
    }

    /// A step's start: takes in `arrived`, reads the device, settles safe mode and holds
    /// the law's inputs; RK4 ([`MasterNode::rates`]) and [`MasterNode::end`] follow.
    pub(super) fn begin(&mut self, t_ns: i64, arrived: &[Sample]) -> Begun<L::Held> {
        let setup = &self.core.setup;
        let o: Observed = self.core.link.observe(setup, t_ns, arrived, true, setup.xs0);
        // An external plant is measured: its freshest state replaces the integrated one,
        // and the operator filter (the operator's model) runs on the measured position.
        let device = self.core.measured(t_ns);
        let mut measured_fh = device.map(|_| 0.0);
        if let Some((s, d)) = device.and_then(|d| Some((d.state?, d))) {
            // Measured `age` before the step: the position carried forward to the step,
            // the force to while the command acts.
            self.x[XM] = s.x + s.v * d.forward_s;
            self.x[VM] = s.v;
            measured_fh = Some(d.force);
        }
        let fault = device.is_some_and(|d| d.fault);
        let safe = self.safe(t_ns, o.stale || fault);
        let inputs = self.core.inputs(t_ns, &o, o.used.m2s_ns);
        let t = t_ns as f64 * 1e-9;
        let h = self.core.setup.step_ns as f64 * 1e-9;
        let times = stage_times(t, h);
        let known = !matches!(self.core.setup.operator_force, Signal::External);
        let fhext = times.map(|t| match self.last_fhext {
            (bits, f) if known && bits == t.to_bits() => f,
            _ => self.fhext(t),
        });
        self.last_fhext = (times[2].to_bits(), fhext[2]);
        let disturbance = times.map(|t| self.core.setup.operator_disturbance.at(t));
        let held = Held { safe, law: self.core.law.hold(&self.core.z, &inputs), measured_fh, fhext, disturbance };
        Begun { o, device, held, t, h }
    }

    /// A step's end, after RK4 gave `next`: the words, the sample and the telemetry.
    pub(super) fn end(&mut self, t_ns: i64, b: &Begun<L::Held>, next: Integrated<Plant, L::State>) -> Sample {
        let (next, next_z, (u, predicted, fh, port)) = next;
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
            Some(fh) => fh - self.core.setup.models.operator.output([self.x[W1], self.x[W2]], self.x[XM]),
            None => held.fhext[0],
        };
        // A device at fault is commanded no force at all.
        let u = match device {
            Some(d) if d.fault => 0.0,
            Some(_) => self.core.plant.saturate(u),
            None => u,
        };
        let sent = Signals { x: self.x[XM], v: self.x[VM], force: fhext };
        let safe = held.safe;
        let stepped =
            Stepped { sent, plant_force: fh, u, predicted, safe, sync, port: port.unwrap_or_default(), device };
        let sample = self.core.finish(t_ns, &o, stepped, true);
        self.x = next;
        self.core.z = next_z;
        sample
    }
}

/// A begun step's right-hand side: [`MasterNode::rates`] with what it holds.
impl<L: Law> Rhs<Plant, L::State> for (&MasterNode<L>, &Begun<L::Held>, Twinning<'_, L::Twin>) {
    #[inline(always)]
    fn at(&self, i: usize, t: f64, x: &Plant, z: &L::State) -> Integrated<Plant, L::State> {
        self.0.rates(i, t, x, z, &self.1.held, self.2)
    }
}

impl<L: Law> Node for MasterNode<L> {
    node_from_core!();

    fn set_external_force(&mut self, force_n: f64) {
        self.external_force = force_n;
    }
}
