//! The slave side: plant (1), environment (3) and the slave's law.

use super::{
    law_rates, node_from_core, stage_times, Aux, Core, Integrated, Measured, Node, NodeSetup, Observed, Rhs, Stepped,
    Telemetry, Twinning,
};
use crate::law::{Law, Signals, Stage, StateVector};
use crate::sample::Sample;
use nalgebra::SVector;

/// The slave's own state: plant position and velocity.
type Plant = SVector<f64, 2>;
const XS: usize = 0;
const VS: usize = 1;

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
    o: Observed,
    device: Option<Measured>,
    held: Held<H>,
    safe: bool,
    pub(super) t: f64,
    pub(super) h: f64,
}

/// The slave side: plant (1), environment (3), the slave's law `L`.
#[derive(Debug, Clone)]
pub struct SlaveNode<L: Law> {
    pub(super) core: Core<L>,
    x: Plant,
    hold: Option<f64>,
}

impl<L: Law> SlaveNode<L> {
    pub fn new(setup: NodeSetup, params: L::Params) -> Self {
        let x = Plant::new(setup.xs0, setup.vs0);
        let rest = [setup.xs0, 0.0, 0.0];
        Self { core: Core::new(setup, params, rest, false), x, hold: None }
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

    /// The derivative of the slave state at time `t` (s) with the held inputs, the
    /// control, the predictions and the environment force `Fe`.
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
        let (xs, vs) = (x[XS], x[VS]);
        let fe = held.measured_fe.unwrap_or_else(|| p.friction(vs) + held.disturbance[i]);
        // Safe mode: the slave stops tracking and holds where it was, with damping,
        // compensating the environment's force; the law's state stands still.
        let (us, dz, predicted, port) = match held.hold {
            Some(h) if held.fault => (-p.bs * vs - p.ks * (xs - h), L::State::zeros(), self.core.law.standing(), None),
            Some(h) => (fe - p.bs * vs - p.ks * (xs - h), L::State::zeros(), self.core.law.standing(), None),
            None => {
                let out = law_rates(
                    &self.core.law,
                    m,
                    &Stage { t, own: Signals { x: xs, v: vs, force: fe } },
                    z,
                    &held.law,
                    twin,
                );
                (out.u, out.dz, out.predicted, Some(out.port))
            }
        };
        let dx = if held.measured_fe.is_some() { Plant::zeros() } else { Plant::new(vs, (us - fe) / p.ms) };
        (dx, dz, (us, predicted, fe, port))
    }

    /// The law's [`Law::twin_key`] for the step `b` began, `None` in safe mode (where the
    /// law's rates are not used).
    pub(super) fn twin_key(&self, b: &Begun<L::Held>) -> Option<L::TwinKey> {
        if b.held.hold.is_some() {
            return None;
        }
        self.core.law.twin_key(&self.core.z, &b.held.law)
    }

    /// The plant's and the law's states at the step's start, as RK4 starts from them.
    pub(super) fn state(&self) -> (&Plant, &L::State) {
        (&self.x, &self.core.z)
    }

    /// A step's start: takes in `arrived`, reads the device, settles safe mode and holds
    /// the law's inputs; RK4 ([`SlaveNode::rates`]) and [`SlaveNode::end`] follow.
    pub(super) fn begin(&mut self, t_ns: i64, arrived: &[Sample]) -> Begun<L::Held> {
        let setup = &self.core.setup;
        let o: Observed = self.core.link.observe(setup, t_ns, arrived, false, setup.xm0);
        // An external plant is measured: its freshest state replaces the integrated one.
        let device = self.core.measured(t_ns);
        let mut measured_fe = device.map(|_| 0.0);
        if let Some((s, d)) = device.and_then(|d| Some((d.state?, d))) {
            // Measured `age` before the step: the position carried forward to the step,
            // the force to while the command acts.
            self.x = Plant::new(s.x + s.v * d.forward_s, s.v);
            measured_fe = Some(d.force);
        }
        let fault = device.is_some_and(|d| d.fault);
        let safe = self.safe(t_ns, o.stale || fault);
        self.hold = match (safe, self.hold) {
            (false, _) => None,
            (true, Some(h)) => Some(h),
            (true, None) => Some(self.x[XS]),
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
    pub(super) fn end(&mut self, t_ns: i64, b: &Begun<L::Held>, next: Integrated<Plant, L::State>) -> Sample {
        let (next, next_z, (u, predicted, fe, port)) = next;
        let Begun { o, device, held, safe, .. } = *b;
        let words = self.core.law.sent_words(&self.core.z, &held.law, port);
        self.core.law.after(&held.law);
        let sync = self.core.align.info(safe, words);
        let sent = Signals { x: self.x[XS], v: self.x[VS], force: fe };
        let u = if device.is_some() { self.core.plant.saturate(u) } else { u };
        let stepped =
            Stepped { sent, plant_force: fe, u, predicted, safe, sync, port: port.unwrap_or_default(), device };
        let sample = self.core.finish(t_ns, &o, stepped, false);
        self.x = next;
        self.core.z = next_z;
        sample
    }
}

/// A begun step's right-hand side: [`SlaveNode::rates`] with what it holds.
impl<L: Law> Rhs<Plant, L::State> for (&SlaveNode<L>, &Begun<L::Held>, Twinning<'_, L::Twin>) {
    #[inline(always)]
    fn at(&self, i: usize, t: f64, x: &Plant, z: &L::State) -> Integrated<Plant, L::State> {
        self.0.rates(i, t, x, z, &self.1.held, self.2)
    }
}

impl<L: Law> Node for SlaveNode<L> {
    node_from_core!();
}
