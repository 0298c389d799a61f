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
//! rates both sides compute alike ([`crate::law::Twinned`]) once while the two copies start a step
//! alike. Either is bit for bit the two [`Node::step`]s.
//!
//! Within a step each node integrates its plant and its law's state together with RK4,
//! evaluating the control law at every stage from the local state; what comes from the
//! other side (the freshest received sample) and the history lookups are held over the
//! step (docs/model.md, Conventions). What every side shares lives in [`Link`]: the
//! freshest sample, the delays used, staleness.

mod master;
mod pair;
mod rk4;
mod slave;

pub use master::MasterNode;
pub use pair::{NodePair, Pair, TwinPair};
use rk4::{stage_times, Integrated, Rates, Rhs, StageRates};
pub use slave::SlaveNode;

use crate::align::{Alignment, SyncInfo};
use crate::history::History;
use crate::law::{Energy, Port, Predicted, Predictions, SideLaw, Signals, StepInputs};
use crate::plant::{ExternalPlant, Plant, PlantState, Reading};
use crate::role::Role;
use crate::sample::{JointSample, PerJoint, Sample};
pub use crate::setup::{lookup_time, DelayEstimate, JointSetup, NodeSetup, UsedDelays};
use crate::trend::Trend;

/// Per-step values of one joint of a side, for its trace (the side's values, alike in
/// every joint's, with the joint's own). Predictions are NaN under a scheme without
/// them.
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
    /// The port the joint's law reported at the step's start (zero in safe mode, where
    /// the side is cut off from the channel), the power into the channel there (W:
    /// `f v` at the master, `-f v` at the slave) and the port's energy counters over
    /// `[0, t)`.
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
    /// The values of the last step, for the trace: one per joint, in joint order.
    fn telemetry(&self) -> &[Telemetry];
    /// The plausibility gate says the peer is at fault ([`crate::gate`]): treated as a
    /// stale link until cleared. Held until the next call.
    fn set_peer_fault(&mut self, fault: bool);
    /// Sets the operator's external force on every joint whose force is `external`
    /// (one per joint, in joint order; missing ones keep theirs); held until the next
    /// call. Only the master has an operator.
    fn set_external_force(&mut self, _force_n: &[f64]) {}
    /// Takes in a measured state of this side's external plant ([`crate::plant`]); the
    /// freshest is held. Ignored by a simulated plant.
    fn set_plant_state(&mut self, state: PlantState);
    /// The law's own state of every joint at the next step's start, joint after joint
    /// (the predictor copies `zmhat1..4, zshat1..2` under the proposed scheme; empty
    /// without one).
    fn law_state(&self) -> Vec<f64>;
    fn boxed_clone(&self) -> Box<dyn Node>;
}

impl Clone for Box<dyn Node> {
    fn clone(&self) -> Self {
        self.boxed_clone()
    }
}

/// The [`Node`] methods both node kinds answer alike: [`Node::step`] from their `begin`,
/// [`rk4::rk4`] and `end`, the rest from their [`Core`].
macro_rules! node_from_core {
    () => {
        fn step(&mut self, t_ns: i64, arrived: &[Sample]) -> Sample {
            let b = self.begin(t_ns, arrived);
            let next = super::rk4::rk4(&self.x, &self.core.z, b.t, b.h, &(&*self, &b, super::rk4::Alone));
            self.end(t_ns, &b, next)
        }

        fn telemetry(&self) -> &[Telemetry] {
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

        fn law_state(&self) -> Vec<f64> {
            self.core.z.iter().flat_map(|z| z.as_slice().iter().copied()).collect()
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
    /// Too old, none in time, or a peer fault.
    stale: bool,
    /// A fresher sample arrived in this step.
    fresh: bool,
}

impl Link {
    /// Takes in one received sample: only a fresher stamp replaces the current one, so
    /// late, duplicated or reordered samples never move time backwards.
    fn receive(&mut self, s: &Sample, estimate: &DelayEstimate) -> bool {
        if self.freshest.as_ref().is_some_and(|f| s.stamp_ns <= f.stamp_ns) {
            return false;
        }
        self.freshest = Some(s.clone());
        if let (DelayEstimate::PerDirectionTrend { window_ns }, Some(d)) = (estimate, s.delay_in()) {
            self.trend.report(s.stamp_ns, d, *window_ns);
        }
        true
    }

    /// Takes in `arrived` and reads the link at `t_ns` for the side `role`.
    fn observe(&mut self, setup: &NodeSetup, t_ns: i64, arrived: &[Sample], role: Role) -> LinkReading {
        let mut fresh = false;
        for s in arrived {
            fresh |= self.receive(s, &setup.estimate);
        }
        let incoming = self.freshest.as_ref().map(|s| (t_ns - s.stamp_ns).max(0));
        let freshest_report = self.freshest.as_ref().and_then(|s| s.delay_in());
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
        // Safe mode: the freshest sample is older than the delay bound, or nothing has
        // come although the bound has passed.
        let stale = match incoming {
            Some(a) => a > setup.delay_bound_ns,
            None => t_ns > setup.delay_bound_ns,
        } || self.peer_fault;
        LinkReading { incoming, used, stale, fresh }
    }

    /// Joint `j` of the freshest sample as `(x, v, force)` and its words, or the
    /// peer's rest values `(peer_x0, 0, 0)` and zero words before one has arrived.
    fn received(&self, j: usize, peer_x0: f64) -> (Signals, [f64; 6]) {
        match self.freshest.as_ref().and_then(|s| s.joints.get(j)) {
            Some(s) => (Signals { x: s.x, v: s.v, force: s.force }, s.words),
            None => (Signals { x: peer_x0, v: 0.0, force: 0.0 }, [0.0; 6]),
        }
    }
}

/// One joint's part of a side: its law, what it sent, and its port's energy.
#[derive(Debug, Clone)]
struct Lane<L> {
    law: L,
    /// What this joint sent: `(x, v, force)` by stamp.
    sent: History<3>,
    /// The port's energy counters at the next step's start.
    energy: Energy,
}

/// What both node kinds share besides the link: every joint's law, state, history of
/// what it sent and energy, the sample count and the last telemetry.
#[derive(Debug, Clone)]
struct Core<L: SideLaw> {
    setup: NodeSetup,
    lanes: PerJoint<Lane<L>>,
    /// Every joint's law state, integrated together by RK4.
    z: PerJoint<L::State>,
    link: Link,
    seq: u64,
    last: PerJoint<Telemetry>,
    /// Safe mode's latch and the re-alignment protocol (used when `L::ALIGNS`), for
    /// the whole side.
    align: Alignment,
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
            self.align = Alignment::rejoined(L::COPIES_OUTSIDE_SAFE_MODE);
        }
    }

    /// Applies the re-alignment the protocol returned for this step, if any, to every
    /// joint, and says whether the side is in safe mode (latched until re-aligned, or
    /// stale).
    fn settle(&mut self, proposal: Option<crate::align::Proposal>, stale: bool) -> bool {
        if let Some(p) = proposal {
            for ((lane, z), words) in self.lanes.iter_mut().zip(self.z.iter_mut()).zip(&p.state) {
                lane.law.realign(z, words);
            }
        }
        self.align.latched || stale
    }

    /// The side's core, each joint's history starting at rest at `sent_rest(joint)`.
    fn new(setup: NodeSetup, params: L::Params, sent_rest: impl Fn(&JointSetup) -> [f64; 3], role: Role) -> Self {
        let (lanes, z) = setup
            .joints
            .iter()
            .map(|joint| {
                let (law, z) = L::new(&setup, joint, params.clone());
                let sent = History::new(sent_rest(joint), setup.horizon_ns);
                (Lane { law, sent, energy: Energy::default() }, z)
            })
            .unzip();
        let plant = if role == Role::Master { setup.master_plant } else { setup.slave_plant };
        let last = setup.joints.iter().map(|_| Telemetry::default()).collect();
        let joints = setup.joints.len();
        Self {
            setup,
            lanes,
            z,
            link: Link::default(),
            seq: 0,
            last,
            align: Alignment::new(L::COPIES_OUTSIDE_SAFE_MODE),
            role,
            external: ExternalPlant::new(plant, joints),
        }
    }

    /// With an external plant: reads the device at `t_ns`, puts every joint's measured
    /// motion (carried forward to the step) in place of its integrated one in `x`, and
    /// returns the reading and every joint's measured force from outside.
    fn measure<P: Plant>(
        &self,
        t_ns: i64,
        plants: &[P],
        x: &mut [P::State],
    ) -> (Option<Reading>, Option<PerJoint<f64>>) {
        let Some(e) = self.external.as_ref() else { return (None, None) };
        let reading = e.read(t_ns);
        for (j, (plant, x)) in plants.iter().zip(x.iter_mut()).enumerate() {
            if let Some(m) = e.motion(&reading, j) {
                plant.place(x, m);
            }
        }
        (Some(reading), Some((0..plants.len()).map(|j| e.force(&reading, j)).collect()))
    }

    /// Every joint's law's held inputs of a step: `sent_delay` is this side's outgoing
    /// delay, `peer_x0(joint)` the peer's rest position of a joint.
    fn hold(
        &self,
        t_ns: i64,
        o: &LinkReading,
        sent_delay: Option<i64>,
        peer_x0: impl Fn(&JointSetup) -> f64,
    ) -> PerJoint<L::Held> {
        let at = lookup_time(t_ns, sent_delay);
        let received_stamp_ns = self.link.freshest.as_ref().map(|s| s.stamp_ns);
        let received_safe = self.link.freshest.as_ref().is_some_and(|s| s.sync.safe);
        (0..self.lanes.len())
            .map(|j| {
                let (lane, joint) = (&self.lanes[j], &self.setup.joints[j]);
                let [x, v, force] = lane.sent.at(at);
                let (received, received_words) = self.link.received(j, peer_x0(joint));
                let inputs = StepInputs {
                    models: &joint.models,
                    t_ns,
                    used: o.used,
                    received,
                    sent_delayed: Signals { x, v, force },
                    received_words,
                    received_stamp_ns,
                    received_safe,
                    fresh: o.fresh,
                    energy: lane.energy,
                };
                lane.law.hold(&self.z[j], &inputs)
            })
            .collect()
    }

    /// After RK4 from the state at `t_ns`: records each joint's sent values and its
    /// law's, fills the telemetry, and returns the sample.
    fn finish(&mut self, t_ns: i64, o: &LinkReading, s: Stepped, joints: &[JointStepped]) -> Sample {
        let step_s = self.setup.step_ns as f64 * 1e-9;
        let master = self.role == Role::Master;
        let mut sent = PerJoint::with_capacity(joints.len());
        for (j, js) in joints.iter().enumerate() {
            let (lane, z) = (&mut self.lanes[j], &self.z[j]);
            let energy = lane.energy;
            let port = js.port;
            let power = if master { port.f * port.v } else { -port.f * port.v };
            lane.energy = energy.after(power, step_s);
            let Signals { x, v, force } = js.sent;
            lane.sent.push(t_ns, [x, v, force]);
            lane.law.record(t_ns, z, js.predicted);
            let Predictions { xmhat, vmhat, xshat, vshat } = lane.law.predictions(z, js.predicted);
            self.last[j] = Telemetry {
                t_ns,
                x,
                v,
                force: js.plant_force,
                u: js.u,
                xmhat,
                vmhat,
                xshat,
                vshat,
                age_ns: o.incoming,
                used: o.used,
                safe: s.safe,
                epoch: s.sync.epoch,
                port,
                power,
                energy,
                device_age_ns: s.device.and_then(|m| m.age_ns),
                device_fault: s.device.is_some_and(|m| m.fault),
            };
            sent.push(JointSample { x, v, force, words: js.words });
        }
        let sample = Sample {
            run_id: 0,
            seq: self.seq,
            stamp_ns: t_ns,
            delay_in_ns: o.incoming.unwrap_or(-1),
            sync: s.sync,
            joints: sent,
        };
        self.seq += 1;
        sample
    }
}

/// Every joint's rates at a stage, joint `j`'s derivatives and report from `f(j)`, in
/// joint order.
#[inline(always)]
fn each_joint<X, Z>(n: usize, mut f: impl FnMut(usize) -> (X, Z, StageReport)) -> Rates<PerJoint<X>, PerJoint<Z>> {
    let (mut dx, mut dz, mut report) =
        (PerJoint::with_capacity(n), PerJoint::with_capacity(n), PerJoint::with_capacity(n));
    for j in 0..n {
        let (x, z, r) = f(j);
        dx.push(x);
        dz.push(z);
        report.push(r);
    }
    Rates { dx, dz, report }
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

/// What a node's step produced for the whole side, for [`Core::finish`].
#[derive(Debug, Clone, Copy)]
struct Stepped {
    safe: bool,
    sync: SyncInfo,
    device: Option<Reading>,
}

/// What a node's step produced for one joint, for [`Core::finish`].
#[derive(Debug, Clone, Copy)]
struct JointStepped {
    /// What the sample carries: `(xm, vm, Fhext)` or `(xs, vs, Fe)` at the step's start.
    sent: Signals,
    /// The force on the plant from outside: `Fh` at the master, `Fe` at the slave.
    plant_force: f64,
    u: f64,
    predicted: Predicted,
    /// The first stage's port (zero in safe mode).
    port: Port,
    words: [f64; 6],
}
