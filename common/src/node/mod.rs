//! The two side nodes, generic over a scheme's law ([`crate::law::Law`]). A
//! [`MasterNode`] holds the master plant with the operator and the master's law; a
//! [`SlaveNode`] the slave plant with the environment and the slave's law. Each is
//! stepped with an explicit time and the samples that have arrived, and returns the
//! sample to send: no clock, no socket. The plant's equations are the plant's
//! ([`crate::plant::Plant`]); a node supplies the control. The simulator and the
//! real-time binaries run this same code: a binary through the object-safe [`Node`]
//! that [`crate::scheme::Scheme::node`] builds, the simulator through a [`Pair`]
//! ([`crate::scheme::Scheme::pair`]), which steps both nodes at once, each stage of one
//! side's RK4 beside the other's; a [`TwinPair`] also computes the part of the law's
//! rates both sides compute alike ([`Twinned`]) once while the two copies start a step
//! alike. Either is bit for bit the two [`Node::step`]s.
//!
//! Within a step each node integrates its plant and its law's state together with RK4,
//! evaluating the control law at every stage from the local state; what comes from the
//! other side (the freshest received sample) and the history lookups are held over the
//! step (docs/model.md, Conventions). What every side shares lives in [`Link`]: the
//! freshest sample, the delays used, staleness.

mod master;
mod slave;

pub use master::MasterNode;
pub use slave::SlaveNode;

use crate::align::{Alignment, SyncInfo};
use crate::history::History;
use crate::law::{
    Energy, Law, Output, Port, Predicted, Predictions, SideLaw, Signals, Stage, StateVector, StepInputs, Twinned,
};
use crate::model::Models;
use crate::plant::{ExternalPlant, PlantState, Reading};
use crate::role::Role;
use crate::sample::Sample;
pub use crate::setup::{lookup_time, DelayEstimate, NodeSetup, UsedDelays};
use crate::trend::Trend;
use std::cell::Cell;

/// Per-step values of a side, for its trace. Predictions are NaN under a scheme
/// without them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Telemetry {
    pub t_ns: i64,
    /// Own position, velocity, the force on the plant from outside (Fh or Fe), control.
    pub x: f64,
    pub v: f64,
    pub force: f64,
    pub u: f64,
    pub xmhat: f64,
    pub vmhat: f64,
    pub xshat: f64,
    pub vshat: f64,
    /// Age of the freshest received sample.
    pub age_ns: Option<i64>,
    pub used: UsedDelays,
    /// In safe mode (stale, a peer fault, or latched until re-aligned, [`crate::align`]).
    pub safe: bool,
    /// The epoch of the alignment (see [`crate::align`]).
    pub epoch: u32,
    /// The port the law reported at the step's start (zero in safe mode, where the side
    /// is cut off from the channel), the power into the channel there (W: `f v` at the
    /// master, `-f v` at the slave) and the port's energy counters over `[0, t)`.
    pub port: Port,
    pub power: f64,
    pub energy: Energy,
    /// With an external plant: the age of the device's freshest measured state (`None`:
    /// none yet, or a simulated plant), and whether the device is at fault (no state,
    /// or one older than the plant's `state_timeout_s`: safe mode). `u` is then the
    /// command sent to the device, saturated.
    pub device_age_ns: Option<i64>,
    pub device_fault: bool,
}

/// A side node of any scheme, as the simulator, the real-time shell and the replayer
/// drive it.
pub trait Node: std::fmt::Debug + Send {
    /// Advances from `t_ns` to `t_ns + step` after taking in `arrived`; returns the
    /// sample of the state at `t_ns`.
    fn step(&mut self, t_ns: i64, arrived: &[Sample]) -> Sample;
    /// The values of the last step, for the trace.
    fn telemetry(&self) -> &Telemetry;
    /// The plausibility gate says the peer is at fault ([`crate::gate`]): treated as a
    /// stale link until cleared. Held until the next call.
    fn set_peer_fault(&mut self, fault: bool);
    /// Sets the operator's external force when the scenario's force is `external`; held
    /// until the next call. Only the master has an operator.
    fn set_external_force(&mut self, _force_n: f64) {}
    /// Takes in a measured state of this side's external plant ([`crate::plant`]); the
    /// freshest is held. Ignored by a simulated plant.
    fn set_plant_state(&mut self, state: PlantState);
    /// The law's own state at the next step's start (the predictor copies
    /// `zmhat1..4, zshat1..2` under the proposed scheme; empty without one).
    fn law_state(&self) -> &[f64];
    fn boxed_clone(&self) -> Box<dyn Node>;
}

impl Clone for Box<dyn Node> {
    fn clone(&self) -> Self {
        self.boxed_clone()
    }
}

/// The [`Node`] methods both node kinds answer alike: [`Node::step`] from their `begin`,
/// [`rk4`] and `end`, the rest from their [`Core`].
macro_rules! node_from_core {
    () => {
        fn step(&mut self, t_ns: i64, arrived: &[Sample]) -> Sample {
            let b = self.begin(t_ns, arrived);
            let next = super::rk4(&self.x, &self.core.z, b.t, b.h, &(&*self, &b, super::Alone));
            self.end(t_ns, &b, next)
        }

        fn telemetry(&self) -> &Telemetry {
            &self.core.last
        }

        fn set_peer_fault(&mut self, fault: bool) {
            self.core.link.peer_fault = fault;
        }

        fn set_plant_state(&mut self, state: crate::plant::PlantState) {
            if let Some(external) = &mut self.core.external {
                external.receive(state);
            }
        }

        fn law_state(&self) -> &[f64] {
            self.core.z.as_slice()
        }

        fn boxed_clone(&self) -> Box<dyn Node> {
            Box::new(self.clone())
        }
    };
}
use node_from_core;

/// What a side knows of the link: the freshest sample, the peer's delay reports, and
/// whether the gate says the peer is at fault.
#[derive(Debug, Clone, Default)]
struct Link {
    freshest: Option<Sample>,
    trend: Trend,
    peer_fault: bool,
}

/// What [`Link::observe`] tells a node at the start of a step.
#[derive(Debug, Clone, Copy)]
struct LinkReading {
    /// Age of the freshest sample.
    incoming: Option<i64>,
    used: UsedDelays,
    /// The freshest sample's `(x, v, force)`, or the peer's rest values.
    received: Signals,
    /// Too old, none in time, or a peer fault.
    stale: bool,
    /// A fresher sample arrived in this step.
    fresh: bool,
}

impl Link {
    /// Takes in one received sample: only a fresher stamp replaces the current one, so
    /// late, duplicated or reordered samples never move time backwards.
    fn receive(&mut self, s: &Sample, estimate: &DelayEstimate) -> bool {
        if self.freshest.is_some_and(|f| s.stamp_ns <= f.stamp_ns) {
            return false;
        }
        self.freshest = Some(*s);
        if let (DelayEstimate::PerDirectionTrend { window_ns }, Some(d)) = (estimate, s.delay_in()) {
            self.trend.report(s.stamp_ns, d, *window_ns);
        }
        true
    }

    /// Takes in `arrived` and reads the link at `t_ns` for the side `role`; `peer_x0` is
    /// the peer's rest position.
    fn observe(&mut self, setup: &NodeSetup, t_ns: i64, arrived: &[Sample], role: Role, peer_x0: f64) -> LinkReading {
        let mut fresh = false;
        for s in arrived {
            fresh |= self.receive(s, &setup.estimate);
        }
        let incoming = self.freshest.map(|s| (t_ns - s.stamp_ns).max(0));
        let freshest_report = self.freshest.and_then(|s| s.delay_in());
        let report = match setup.estimate {
            DelayEstimate::PerDirectionTrend { .. } => self.trend.at(t_ns).or(freshest_report),
            _ => freshest_report,
        };
        let per_direction = |other: Option<i64>| match role {
            Role::Master => UsedDelays { m2s_ns: other, s2m_ns: incoming },
            _ => UsedDelays { m2s_ns: incoming, s2m_ns: other },
        };
        let used = match &setup.estimate {
            DelayEstimate::Measured => UsedDelays { m2s_ns: incoming, s2m_ns: incoming },
            DelayEstimate::PerDirection | DelayEstimate::PerDirectionTrend { .. } => per_direction(report.or(incoming)),
            DelayEstimate::Profile(p) => {
                let d = Some(p.delay_ns(t_ns));
                UsedDelays { m2s_ns: d, s2m_ns: d }
            }
            DelayEstimate::Oracle { m2s, s2m } => {
                UsedDelays { m2s_ns: Some(m2s.age_on_arrival_ns(t_ns)), s2m_ns: Some(s2m.age_on_arrival_ns(t_ns)) }
            }
        };
        let received = self.freshest.map_or(Signals { x: peer_x0, v: 0.0, force: 0.0 }, |s| Signals {
            x: s.x,
            v: s.v,
            force: s.force,
        });
        // Safe mode: the freshest sample is older than the delay bound, or nothing has
        // come although the bound has passed.
        let stale = match incoming {
            Some(a) => a > setup.delay_bound_ns,
            None => t_ns > setup.delay_bound_ns,
        } || self.peer_fault;
        LinkReading { incoming, used, received, stale, fresh }
    }
}

/// What both node kinds share besides the link: the law, its state, the history of
/// what the side sent, the sample count and the last telemetry.
#[derive(Debug, Clone)]
struct Core<L: SideLaw> {
    setup: NodeSetup,
    law: L,
    z: L::State,
    link: Link,
    /// What this side sent: `(x, v, force)` by stamp.
    sent: History<3>,
    seq: u64,
    last: Telemetry,
    /// Safe mode's latch and the re-alignment protocol (used when `L::ALIGNS`).
    align: Alignment,
    /// The port's energy counters at the next step's start.
    energy: Energy,
    /// Which side this is.
    role: Role,
    /// This side's device when its plant is external.
    external: Option<ExternalPlant>,
}

impl<L: SideLaw> Core<L> {
    /// A side restarted mid-run: latched in safe mode until re-aligned, when the law
    /// aligns ([`crate::align`]).
    fn rejoined(&mut self) {
        if L::ALIGNS {
            self.align = Alignment::rejoined();
        }
    }

    /// Applies the re-alignment the protocol returned for this step, if any, and says
    /// whether the side is in safe mode (latched until re-aligned, or stale).
    fn settle(&mut self, proposal: Option<crate::align::Proposal>, stale: bool) -> bool {
        if let Some(p) = proposal {
            self.law.realign(&mut self.z, &p.state);
        }
        self.align.latched || stale
    }

    fn new(setup: NodeSetup, params: L::Params, sent_rest: [f64; 3], role: Role) -> Self {
        let (law, z) = L::new(&setup, params);
        let plant = if role == Role::Master { setup.master_plant } else { setup.slave_plant };
        let sent = History::new(sent_rest, setup.horizon_ns);
        Self {
            setup,
            law,
            z,
            link: Link::default(),
            sent,
            seq: 0,
            last: Telemetry::default(),
            align: Alignment::default(),
            energy: Energy::default(),
            role,
            external: ExternalPlant::new(plant),
        }
    }

    /// With an external plant: the device as read at `t_ns`.
    fn measured(&self, t_ns: i64) -> Option<Reading> {
        self.external.map(|e| e.read(t_ns))
    }

    /// The law's inputs of a step: `sent_delay` is this side's outgoing delay.
    fn inputs(&self, t_ns: i64, o: &LinkReading, sent_delay: Option<i64>) -> StepInputs<'_> {
        let [x, v, force] = self.sent.at(lookup_time(t_ns, sent_delay));
        StepInputs {
            models: &self.setup.models,
            t_ns,
            used: o.used,
            received: o.received,
            sent_delayed: Signals { x, v, force },
            received_words: self.link.freshest.map_or([0.0; 6], |s| s.sync.state),
            received_stamp_ns: self.link.freshest.map(|s| s.stamp_ns),
            fresh: o.fresh,
            energy: self.energy,
        }
    }

    /// The power into the channel at this side's port (`f v` at the master, `-f v` at
    /// the slave), and the counters advanced over the step.
    fn account(&mut self, port: Port) -> f64 {
        let power = if self.role == Role::Master { port.f * port.v } else { -port.f * port.v };
        self.energy = self.energy.after(power, self.setup.step_ns as f64 * 1e-9);
        power
    }

    /// After RK4 from the state at `t_ns`: records the sent values and the law's, fills
    /// the telemetry, and returns the sample.
    fn finish(&mut self, t_ns: i64, o: &LinkReading, s: Stepped) -> Sample {
        let sent = s.sent;
        let energy = self.energy;
        let power = self.account(s.port);
        self.sent.push(t_ns, [sent.x, sent.v, sent.force]);
        self.law.record(t_ns, &self.z, s.predicted);
        let Predictions { xmhat, vmhat, xshat, vshat } = self.law.predictions(&self.z, s.predicted);
        self.last = Telemetry {
            t_ns,
            x: sent.x,
            v: sent.v,
            force: s.plant_force,
            u: s.u,
            xmhat,
            vmhat,
            xshat,
            vshat,
            age_ns: o.incoming,
            used: o.used,
            safe: s.safe,
            epoch: s.sync.epoch,
            port: s.port,
            power,
            energy,
            device_age_ns: s.device.and_then(|m| m.age_ns),
            device_fault: s.device.is_some_and(|m| m.fault),
        };
        let sample = Sample {
            run_id: 0,
            seq: self.seq,
            stamp_ns: t_ns,
            x: sent.x,
            v: sent.v,
            force: sent.force,
            delay_in_ns: o.incoming.unwrap_or(-1),
            sync: s.sync,
        };
        self.seq += 1;
        sample
    }
}

/// What a side's rates report at a stage besides the derivatives.
#[derive(Debug, Clone, Copy)]
struct StageReport {
    /// The control force.
    u: f64,
    predicted: Predicted,
    /// The force on the plant from outside: `Fh` at the master, `Fe` at the slave.
    force: f64,
    /// The law's port (`None` in safe mode).
    port: Option<Port>,
}

/// A side's rates at a stage: the plant's and the law's derivatives, and the report.
#[derive(Debug, Clone, Copy)]
struct Rates<X, Z> {
    dx: X,
    dz: Z,
    report: StageReport,
}

/// What one RK4 step of a side gives: the plant's and the law's next states and what the
/// rates reported at the first stage.
#[derive(Debug, Clone, Copy)]
struct Integrated<X, Z> {
    x: X,
    z: Z,
    first: StageReport,
}

/// What a node's step produced, for [`Core::finish`].
#[derive(Debug, Clone, Copy)]
struct Stepped {
    /// What the sample carries: `(xm, vm, Fhext)` or `(xs, vs, Fe)` at the step's start.
    sent: Signals,
    /// The force on the plant from outside: `Fh` at the master, `Fe` at the slave.
    plant_force: f64,
    u: f64,
    predicted: Predicted,
    safe: bool,
    sync: SyncInfo,
    /// The first stage's port (zero in safe mode).
    port: Port,
    device: Option<Reading>,
}

/// The three times an RK4 step from `t` evaluates its rates at: `t`, `t + h/2`, `t + h`.
/// Signals of time are computed once per time ([`rk4`]'s stages 2 and 3 share one).
#[inline(always)]
fn stage_times(t: f64, h: f64) -> [f64; 3] {
    [t, t + 0.5 * h, t + h]
}

/// How a stage's law rates are computed: by the law alone ([`Alone`]), or, in a
/// [`TwinPair`], with the part both sides compute alike ([`Twinned::Part`]) passed from
/// the master's stage ([`Give`]) to the slave's same stage ([`Take`]); [`rk4_pair`]
/// evaluates the master's stage first.
trait StageRates<L: Law>: Copy {
    fn rates(self, law: &L, m: &Models, stage: &Stage, z: &L::State, held: &L::Held) -> Output<L::State>;
}

/// The law computes its rates itself.
#[derive(Debug, Clone, Copy)]
struct Alone;

impl<L: Law> StageRates<L> for Alone {
    #[inline(always)]
    fn rates(self, law: &L, m: &Models, stage: &Stage, z: &L::State, held: &L::Held) -> Output<L::State> {
        law.rates(m, stage, z, held)
    }
}

/// The law computes its rates and leaves the shared part for the other side.
struct Give<'a, P>(&'a Cell<Option<P>>);

impl<P> Clone for Give<'_, P> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<P> Copy for Give<'_, P> {}

impl<L: Twinned> StageRates<L> for Give<'_, L::Part> {
    #[inline(always)]
    fn rates(self, law: &L, m: &Models, stage: &Stage, z: &L::State, held: &L::Held) -> Output<L::State> {
        let (out, part) = law.rates_twin(m, stage, z, held, None);
        self.0.set(Some(part));
        out
    }
}

/// The law takes the shared part the other side left.
struct Take<'a, P>(&'a Cell<Option<P>>);

impl<P> Clone for Take<'_, P> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<P> Copy for Take<'_, P> {}

impl<L: Twinned> StageRates<L> for Take<'_, L::Part> {
    #[inline(always)]
    fn rates(self, law: &L, m: &Models, stage: &Stage, z: &L::State, held: &L::Held) -> Output<L::State> {
        law.rates_twin(m, stage, z, held, self.0.get().as_ref()).0
    }
}

/// The right-hand side `(x, z)' = f(i, t, x, z)` of a side's step, with what it
/// reports besides the derivatives; `i` is the index of the stage's time in
/// [`stage_times`], `t` that time. A trait rather than a closure, so that its stages
/// are inlined into [`rk4`] and [`rk4_pair`].
trait Rhs<X, Z> {
    fn at(&self, i: usize, t: f64, x: &X, z: &Z) -> Rates<X, Z>;
}

/// One RK4 step of `f` from `(x, z)` at `t`, returning the new states and what `f`
/// reported at the first stage (the values at the step's start time).
#[inline(always)]
fn rk4<X: StateVector, Z: StateVector>(x: &X, z: &Z, t: f64, h: f64, f: &impl Rhs<X, Z>) -> Integrated<X, Z> {
    let half = 0.5 * h;
    let [t0, t1, t2] = stage_times(t, h);
    let Rates { dx: k1, dz: l1, report } = f.at(0, t0, x, z);
    let Rates { dx: k2, dz: l2, .. } = f.at(1, t1, &x.stage(&k1, half), &z.stage(&l1, half));
    let Rates { dx: k3, dz: l3, .. } = f.at(1, t1, &x.stage(&k2, half), &z.stage(&l2, half));
    let Rates { dx: k4, dz: l4, .. } = f.at(2, t2, &x.stage(&k3, h), &z.stage(&l3, h));
    let h6 = h / 6.0;
    Integrated { x: x.update([&k1, &k2, &k3, &k4], h6), z: z.update([&l1, &l2, &l3, &l4], h6), first: report }
}

/// One side of an [`rk4_pair`] step: its plant's and its law's states at the step's
/// start, its step (s) and its right-hand side.
struct Leg<'a, X, Z, F> {
    x: &'a X,
    z: &'a Z,
    h: f64,
    f: &'a F,
}

/// [`rk4`] of two independent systems `(x, z)` and `(y, w)` from the same `t` (each with
/// its own step), stage by stage: the same arithmetic as two calls, each stage of one
/// beside the other's, so that the processor overlaps their dependency chains.
#[inline(always)]
fn rk4_pair<X: StateVector, Z: StateVector, Y: StateVector, W: StateVector>(
    Leg { x, z, h: hx, f }: Leg<X, Z, impl Rhs<X, Z>>,
    Leg { x: y, z: w, h: hy, f: g }: Leg<Y, W, impl Rhs<Y, W>>,
    t: f64,
) -> (Integrated<X, Z>, Integrated<Y, W>) {
    let (fx, gx) = (0.5 * hx, 0.5 * hy);
    let ([t0, t1, t2], [u0, u1, u2]) = (stage_times(t, hx), stage_times(t, hy));
    let Rates { dx: k1, dz: l1, report: first_x } = f.at(0, t0, x, z);
    let Rates { dx: m1, dz: n1, report: first_y } = g.at(0, u0, y, w);
    let Rates { dx: k2, dz: l2, .. } = f.at(1, t1, &x.stage(&k1, fx), &z.stage(&l1, fx));
    let Rates { dx: m2, dz: n2, .. } = g.at(1, u1, &y.stage(&m1, gx), &w.stage(&n1, gx));
    let Rates { dx: k3, dz: l3, .. } = f.at(1, t1, &x.stage(&k2, fx), &z.stage(&l2, fx));
    let Rates { dx: m3, dz: n3, .. } = g.at(1, u1, &y.stage(&m2, gx), &w.stage(&n2, gx));
    let Rates { dx: k4, dz: l4, .. } = f.at(2, t2, &x.stage(&k3, hx), &z.stage(&l3, hx));
    let Rates { dx: m4, dz: n4, .. } = g.at(2, u2, &y.stage(&m3, hy), &w.stage(&n3, hy));
    let (hx6, hy6) = (hx / 6.0, hy / 6.0);
    (
        Integrated { x: x.update([&k1, &k2, &k3, &k4], hx6), z: z.update([&l1, &l2, &l3, &l4], hx6), first: first_x },
        Integrated { x: y.update([&m1, &m2, &m3, &m4], hy6), z: w.update([&n1, &n2, &n3, &n4], hy6), first: first_y },
    )
}

/// Both sides of one scheme in one process, as the simulator steps them: the same steps
/// as each side's [`Node::step`] (bit for bit), with the two RK4 integrations
/// interleaved ([`rk4_pair`]). The sides share nothing within a step; what one sends
/// reaches the other through the caller's channel.
pub trait Pair: std::fmt::Debug + Send {
    fn master(&self) -> &dyn Node;
    fn slave(&self) -> &dyn Node;
    /// [`Node::set_peer_fault`] of each side.
    fn set_peer_faults(&mut self, master: bool, slave: bool);
    /// How many steps computed the law's shared part ([`Twinned`]) once for both sides
    /// (zero but for a [`TwinPair`]).
    fn twinned_steps(&self) -> u64 {
        0
    }
    /// Steps both sides from `t_ns`, each after taking in what arrived for it; returns
    /// their samples, the master's first.
    fn step(&mut self, t_ns: i64, to_master: &[Sample], to_slave: &[Sample]) -> (Sample, Sample);
}

/// A [`Pair`] of a master law `M` and a slave law `S` of one scheme.
#[derive(Debug, Clone)]
pub struct NodePair<M: SideLaw, S: SideLaw> {
    master: MasterNode<M>,
    slave: SlaveNode<S>,
}

impl<M: SideLaw, S: SideLaw> NodePair<M, S> {
    pub fn new(master: MasterNode<M>, slave: SlaveNode<S>) -> Self {
        Self { master, slave }
    }

    /// One step of both sides, each stage's law rates computed as `tm` and `ts` say.
    #[inline(always)]
    fn step_with(
        &mut self,
        t_ns: i64,
        (bm, bs): (master::Begun<M::Held>, slave::Begun<S::Held>),
        tm: impl StageRates<M>,
        ts: impl StageRates<S>,
    ) -> (Sample, Sample) {
        let (m, s) = (&mut self.master, &mut self.slave);
        let ((xm, zm), (xs, zs)) = (m.state(), s.state());
        let (fm, fs) = ((&*m, &bm, tm), (&*s, &bs, ts));
        let (next_m, next_s) =
            rk4_pair(Leg { x: xm, z: zm, h: bm.h, f: &fm }, Leg { x: xs, z: zs, h: bs.h, f: &fs }, bm.t);
        (m.end(t_ns, &bm, next_m), s.end(t_ns, &bs, next_s))
    }
}

impl<M: SideLaw, S: SideLaw> Pair for NodePair<M, S> {
    fn master(&self) -> &dyn Node {
        &self.master
    }

    fn slave(&self) -> &dyn Node {
        &self.slave
    }

    fn set_peer_faults(&mut self, master: bool, slave: bool) {
        self.master.set_peer_fault(master);
        self.slave.set_peer_fault(slave);
    }

    fn step(&mut self, t_ns: i64, to_master: &[Sample], to_slave: &[Sample]) -> (Sample, Sample) {
        let begun = (self.master.begin(t_ns, to_master), self.slave.begin(t_ns, to_slave));
        self.step_with(t_ns, begun, Alone, Alone)
    }
}

/// A [`NodePair`] of [`Twinned`] laws: while both laws start a step with equal keys (and
/// the sides hold the same models and step), the master computes the shared part of
/// each stage's rates and the slave takes it at the same stage.
#[derive(Debug, Clone)]
pub struct TwinPair<M: SideLaw + Twinned, S: SideLaw + Twinned<Part = M::Part, Key = M::Key>> {
    pair: NodePair<M, S>,
    /// Whether both sides hold the same models, so that equal keys mean equal parts.
    same_models: bool,
    twinned: u64,
}

impl<M: SideLaw + Twinned, S: SideLaw + Twinned<Part = M::Part, Key = M::Key>> TwinPair<M, S> {
    pub fn new(master: MasterNode<M>, slave: SlaveNode<S>) -> Self {
        let same_models = master.core.setup.models == slave.core.setup.models;
        Self { pair: NodePair::new(master, slave), same_models, twinned: 0 }
    }
}

impl<M: SideLaw + Twinned, S: SideLaw + Twinned<Part = M::Part, Key = M::Key>> Pair for TwinPair<M, S> {
    fn master(&self) -> &dyn Node {
        self.pair.master()
    }

    fn slave(&self) -> &dyn Node {
        self.pair.slave()
    }

    fn set_peer_faults(&mut self, master: bool, slave: bool) {
        self.pair.set_peer_faults(master, slave);
    }

    fn twinned_steps(&self) -> u64 {
        self.twinned
    }

    fn step(&mut self, t_ns: i64, to_master: &[Sample], to_slave: &[Sample]) -> (Sample, Sample) {
        let p = &mut self.pair;
        let (bm, bs) = (p.master.begin(t_ns, to_master), p.slave.begin(t_ns, to_slave));
        // When the two copies of the law start the step alike, the slave takes the
        // master's shared part at each stage: the same state plus the same increments,
        // stage after stage, so the same part.
        let key = p.master.twin_key(&bm);
        let shared = self.same_models && bm.h == bs.h && key.is_some() && key == p.slave.twin_key(&bs);
        self.twinned += u64::from(shared);
        if shared {
            let part = Cell::new(None);
            p.step_with(t_ns, (bm, bs), Give(&part), Take(&part))
        } else {
            p.step_with(t_ns, (bm, bs), Alone, Alone)
        }
    }
}
