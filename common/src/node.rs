//! The two side nodes. A [`MasterNode`] holds the master plant, the operator filter, the
//! master controller and its copy of the predictor pair; a [`SlaveNode`] the slave plant,
//! the environment, the slave controller and the other copy. Each is stepped with an
//! explicit time and the samples that have arrived, and returns the sample to send: no
//! clock, no socket. The simulator and the real-time binaries run this same code.
//!
//! Within a step each node integrates its plant, filter and predictors together with RK4,
//! evaluating its control law at every stage from the local state; what comes from the
//! other side (the freshest received sample) and the history lookups are held over the
//! step (docs/model.md, Conventions).

use crate::align::{Alignment, Proposal, SyncInfo};
use crate::delay::{ChannelDelay, DelayProfile};
use crate::history::History;
use crate::model::Models;
use crate::predictor::{predictor_rates, DelayedPredictions, DelayedSignals, PredictorInputs};
use crate::signal::Signal;
use crate::trend::Trend;
use nalgebra::{SVector, Vector2, Vector4};

/// Which controller a side runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Scheme {
    /// Eq. (5): predictors plus the delayed correction terms.
    Proposed,
    /// The paper's comparison: the delayed signals used as they arrive.
    NoPrediction,
}

impl Scheme {
    pub const ALL: [Scheme; 2] = [Scheme::Proposed, Scheme::NoPrediction];

    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Scheme::Proposed => "proposed",
            Scheme::NoPrediction => "no-prediction",
        }
    }
}

/// How a side obtains the `That` it uses for the artificial delays.
#[derive(Debug, Clone, PartialEq)]
pub enum DelayEstimate {
    /// From the clock stamps of its incoming samples: `That = t - stamp` of the freshest
    /// one, used for every artificial delay.
    Measured,
    /// Its incoming delay for the other side's signals, and the delay the other side
    /// measured (carried in each sample) for its own signals (case ii). That report is
    /// the other direction's delay as it was one incoming delay ago.
    PerDirection,
    /// As [`DelayEstimate::PerDirection`], with the peer's reports extrapolated to the
    /// current time by a least-squares line through the reports stamped within
    /// `window_ns` of the freshest one ([`Trend`]).
    PerDirectionTrend { window_ns: i64 },
    /// A given profile `That(t)` for every artificial delay, read at the side's current
    /// time (case i).
    Profile(DelayProfile),
    /// Each direction's true channel delay read at the side's current time
    /// ([`ChannelDelay::age_on_arrival_ns`]): what no real side can know, the reference
    /// the per-direction estimates are measured against.
    Oracle { m2s: ChannelDelay, s2m: ChannelDelay },
}

/// What the master sends every step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterSample {
    pub seq: u64,
    /// Time on the common clock at which the values were taken.
    pub stamp_ns: i64,
    pub xm: f64,
    pub vm: f64,
    pub fhext: f64,
    /// The master's measured incoming (slave-to-master) delay at the stamp.
    pub delay_in_ns: Option<i64>,
    /// The state of its predictor copies and any re-alignment it proposes.
    pub sync: SyncInfo,
}

/// What the slave sends every step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlaveSample {
    pub seq: u64,
    pub stamp_ns: i64,
    pub xs: f64,
    pub vs: f64,
    pub fe: f64,
    /// The slave's measured incoming (master-to-slave) delay at the stamp.
    pub delay_in_ns: Option<i64>,
    /// The state of its predictor copies and the re-alignment it has accepted.
    pub sync: SyncInfo,
}

/// Everything both nodes are built from; both sides must agree on it.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSetup {
    pub models: Models,
    pub scheme: Scheme,
    pub estimate: DelayEstimate,
    pub step_ns: i64,
    /// How much history to keep: the delay bound plus a margin.
    pub horizon_ns: i64,
    /// The delay bound `T*` (Assumption 1): a side whose freshest sample is older than
    /// this (or that has none once `T*` has passed) is in safe mode.
    pub delay_bound_ns: i64,
    pub xm0: f64,
    pub vm0: f64,
    pub xs0: f64,
    pub vs0: f64,
    /// The operator's external force `Fhext(t)` (master side only).
    pub operator_force: Signal,
    /// Additive disturbance on the real operator force, unknown to the predictors.
    pub operator_disturbance: Signal,
    /// Additive disturbance on the real environment force, unknown to the predictors.
    pub environment_disturbance: Signal,
}

/// The delays a side uses for the signals of each direction, or `None` when nothing
/// has arrived yet (lookups then answer the rest values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UsedDelays {
    /// For `xm, vm, Fhext` and their predictions.
    pub m2s_ns: Option<i64>,
    /// For `xs, vs, Fe` and their predictions.
    pub s2m_ns: Option<i64>,
}

fn lookup_time(t_ns: i64, delay: Option<i64>) -> i64 {
    // No sample yet: look before t = 0, where everything is at rest.
    delay.map_or(-1, |d| t_ns - d)
}

/// The freshest sample is older than the delay bound, or nothing has come although the
/// bound has passed: safe mode. Under the proposed scheme a side stays in it until its
/// predictor copies are re-aligned ([`crate::align`]); without prediction it leaves at
/// the first fresh sample.
fn stale(t_ns: i64, age_ns: Option<i64>, bound_ns: i64) -> bool {
    match age_ns {
        Some(a) => a > bound_ns,
        None => t_ns > bound_ns,
    }
}

fn age(t_ns: i64, stamp_ns: Option<i64>) -> Option<i64> {
    stamp_ns.map(|s| (t_ns - s).max(0))
}

/// The peer's delay report as the estimate reads it: the freshest one, or its trend at
/// `t_ns`.
fn peer_report(estimate: &DelayEstimate, trend: &Trend, freshest: Option<i64>, t_ns: i64) -> Option<i64> {
    match estimate {
        DelayEstimate::PerDirectionTrend { .. } => trend.at(t_ns).or(freshest),
        _ => freshest,
    }
}

/// Feeds the trend with the report of a freshly accepted sample, when the estimate uses it.
fn take_report(estimate: &DelayEstimate, trend: &mut Trend, stamp_ns: i64, report: Option<i64>) {
    if let (DelayEstimate::PerDirectionTrend { window_ns }, Some(d)) = (estimate, report) {
        trend.report(stamp_ns, d, *window_ns);
    }
}

fn used_delays(
    estimate: &DelayEstimate,
    t_ns: i64,
    incoming: Option<i64>,
    peer_reported: Option<i64>,
    master_side: bool,
) -> UsedDelays {
    let per_direction = |other: Option<i64>| {
        if master_side {
            UsedDelays { m2s_ns: other, s2m_ns: incoming }
        } else {
            UsedDelays { m2s_ns: incoming, s2m_ns: other }
        }
    };
    match estimate {
        DelayEstimate::Measured => UsedDelays { m2s_ns: incoming, s2m_ns: incoming },
        DelayEstimate::PerDirection | DelayEstimate::PerDirectionTrend { .. } => {
            per_direction(peer_reported.or(incoming))
        }
        DelayEstimate::Profile(p) => {
            let d = Some(p.delay_ns(t_ns));
            UsedDelays { m2s_ns: d, s2m_ns: d }
        }
        DelayEstimate::Oracle { m2s, s2m } => {
            UsedDelays { m2s_ns: Some(m2s.age_on_arrival_ns(t_ns)), s2m_ns: Some(s2m.age_on_arrival_ns(t_ns)) }
        }
    }
}

/// One RK4 step of `x' = f(t, x)`, returning the new state and what `f` reported at the
/// first stage (the values at the step's start time).
#[inline]
fn rk4<const N: usize, A>(
    x: &SVector<f64, N>,
    t: f64,
    h: f64,
    mut f: impl FnMut(f64, &SVector<f64, N>) -> (SVector<f64, N>, A),
) -> (SVector<f64, N>, A) {
    let (k1, aux) = f(t, x);
    let (k2, _) = f(t + 0.5 * h, &(x + k1 * (0.5 * h)));
    let (k3, _) = f(t + 0.5 * h, &(x + k2 * (0.5 * h)));
    let (k4, _) = f(t + h, &(x + k3 * h));
    (x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0), aux)
}

/// Per-step values of a side, for its trace. Predictions are NaN under no prediction.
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
    /// In safe mode (see [`stale`] and [`crate::align`]).
    pub safe: bool,
    /// The epoch of the predictor copies (see [`crate::align`]).
    pub epoch: u32,
}

const NAN: f64 = f64::NAN;

// Master state: [xm, vm, w1, w2, zmhat1..4, zshat1..2].
type MasterState = SVector<f64, 10>;
// Master history: [xm, Fhext, xmhat] at the m2s delay, [xshat, vshat] at the s2m delay.
const M_XM: usize = 0;
const M_FHEXT: usize = 1;
const M_XMHAT: usize = 2;
const M_XSHAT: usize = 3;
const M_VSHAT: usize = 4;

/// Held over one master step.
#[derive(Debug, Clone, Copy)]
struct MasterHeld {
    safe: bool,
    fe_r: f64,
    fehat_h: f64,
    predictor: PredictorInputs,
}

/// The master side: plant (1), operator (2), controller um (5), predictor pair copy.
#[derive(Debug, Clone)]
pub struct MasterNode {
    setup: NodeSetup,
    x: MasterState,
    freshest: Option<SlaveSample>,
    trend: Trend,
    history: History<5>,
    seq: u64,
    last: Telemetry,
    external_force: f64,
    align: Alignment,
    peer_fault: bool,
}

impl MasterNode {
    pub fn new(setup: NodeSetup) -> Self {
        let mut x = MasterState::zeros();
        x[0] = setup.xm0;
        x[1] = setup.vm0;
        x[7] = setup.xm0; // zmhat(0) = [0, 0, 0, xm(0)]
        x[9] = setup.xs0; // zshat(0) = [0, xs(0)]
        let rest = [setup.xm0, 0.0, setup.xm0, setup.xs0, 0.0];
        let history = History::new(rest, setup.horizon_ns);
        Self {
            setup,
            x,
            freshest: None,
            trend: Trend::default(),
            history,
            seq: 0,
            last: Telemetry::default(),
            external_force: 0.0,
            align: Alignment::default(),
            peer_fault: false,
        }
    }

    /// A master restarted mid-run: its plant resumes at rest at `xm` (the last recorded
    /// position), the operator filter at zero, and it stays in safe mode until the
    /// slave's copies have been transferred ([`crate::align`]). Its history starts at
    /// its first step; lookups before it answer that step's values.
    pub fn rejoin(setup: NodeSetup, xm: f64) -> Self {
        let mut node = Self::new(NodeSetup { xm0: xm, vm0: 0.0, ..setup });
        node.align = Alignment::rejoined();
        node
    }

    /// Sets both predictor copies' states and every stored prediction to the standing
    /// values of `p.state`: the re-alignment of [`crate::align`].
    fn realign(&mut self, p: &Proposal) {
        self.x.fixed_rows_mut::<6>(4).copy_from_slice(&p.state);
        self.history.fill(M_XMHAT, p.state[3]);
        self.history.fill(M_XSHAT, p.state[5]);
        self.history.fill(M_VSHAT, 0.0);
    }

    /// The plausibility gate says the peer is at fault ([`crate::gate`]): treated as a
    /// stale link until cleared. Held until the next call.
    pub fn set_peer_fault(&mut self, fault: bool) {
        self.peer_fault = fault;
    }

    /// Sets the operator's external force when the scenario's force is `external`; held
    /// until the next call.
    pub fn set_external_force(&mut self, force_n: f64) {
        self.external_force = force_n;
    }

    #[inline]
    fn fhext(&self, t: f64) -> f64 {
        match self.setup.operator_force {
            Signal::External => self.external_force,
            ref s => s.at(t),
        }
    }

    /// Takes in one received sample: only a fresher stamp replaces the current one, so
    /// late, duplicated or reordered samples never move time backwards. Returns whether
    /// it was used.
    pub fn receive(&mut self, s: &SlaveSample) -> bool {
        if self.freshest.is_some_and(|f| s.stamp_ns <= f.stamp_ns) {
            return false;
        }
        self.freshest = Some(*s);
        take_report(&self.setup.estimate, &mut self.trend, s.stamp_ns, s.delay_in_ns);
        true
    }

    /// Advances from `t_ns` to `t_ns + step` after taking in `arrived`; returns the
    /// sample of the state at `t_ns`.
    pub fn step(&mut self, t_ns: i64, arrived: &[SlaveSample]) -> MasterSample {
        for s in arrived {
            self.receive(s);
        }
        let incoming = age(t_ns, self.freshest.map(|s| s.stamp_ns));
        let report = peer_report(&self.setup.estimate, &self.trend, self.freshest.and_then(|s| s.delay_in_ns), t_ns);
        let used = used_delays(&self.setup.estimate, t_ns, incoming, report, true);
        let (xs_r, vs_r, fe_r) = self.freshest.map_or((self.setup.xs0, 0.0, 0.0), |s| (s.xs, s.vs, s.fe));
        let stale = stale(t_ns, incoming, self.setup.delay_bound_ns) || self.peer_fault;
        let safe = if self.setup.scheme == Scheme::Proposed {
            let own = self.predictor_state();
            let peer = self.freshest.map(|s| (s.stamp_ns, s.sync));
            let b = self.setup.delay_bound_ns;
            if let Some(p) = self.align.master_step(t_ns, self.setup.step_ns, b, stale, peer, own) {
                self.realign(&p);
            }
            self.align.latched || stale
        } else {
            stale
        };
        let hm = self.history.at(lookup_time(t_ns, used.m2s_ns));
        let hs = if used.m2s_ns == used.s2m_ns { hm } else { self.history.at(lookup_time(t_ns, used.s2m_ns)) };
        let m = &self.setup.models;
        let p = &m.params;
        let held = MasterHeld {
            safe,
            fe_r,
            fehat_h: p.friction(hs[M_VSHAT]),
            predictor: PredictorInputs::new(
                m,
                DelayedSignals { xs: xs_r, vs: vs_r, xm: hm[M_XM], fhext: hm[M_FHEXT] },
                DelayedPredictions { xshat: hs[M_XSHAT], vshat: hs[M_VSHAT], xmhat: hm[M_XMHAT] },
            ),
        };
        let t = t_ns as f64 * 1e-9;
        let h = self.setup.step_ns as f64 * 1e-9;
        let (next, aux) = rk4(&self.x, t, h, |t, x| self.rates(t, x, &held));
        let fhext = self.fhext(t);
        if self.setup.scheme == Scheme::Proposed {
            self.history.push(t_ns, [self.x[0], fhext, self.x[7], self.x[9], aux.vshat]);
        } else {
            self.history.push(t_ns, [self.x[0], fhext, NAN, NAN, NAN]);
        }
        let predicted = self.setup.scheme == Scheme::Proposed;
        self.last = Telemetry {
            t_ns,
            x: self.x[0],
            v: self.x[1],
            force: aux.fh,
            u: aux.um,
            xmhat: if predicted { self.x[7] } else { NAN },
            vmhat: aux.vmhat,
            xshat: if predicted { self.x[9] } else { NAN },
            vshat: aux.vshat,
            age_ns: incoming,
            used,
            safe,
            epoch: self.align.epoch,
        };
        // With a proposal open, the state carried is the proposed one.
        let state = self.align.proposal().map_or(self.predictor_state(), |p| p.state);
        let sync = self.align.info(safe, state);
        let sample = MasterSample {
            seq: self.seq,
            stamp_ns: t_ns,
            xm: self.x[0],
            vm: self.x[1],
            fhext,
            delay_in_ns: incoming,
            sync,
        };
        self.seq += 1;
        self.x = next;
        sample
    }

    /// The derivative of the master state at time `t` (s) with the held inputs.
    #[inline]
    fn rates(&self, t: f64, x: &MasterState, held: &MasterHeld) -> (MasterState, MasterAux) {
        let m = &self.setup.models;
        let p = &m.params;
        let (xm, vm, w) = (x[0], x[1], [x[2], x[3]]);
        let fh = m.operator.output(w, xm) + self.fhext(t) + self.setup.operator_disturbance.at(t);
        let dw = m.operator.derivative(w, xm);
        let mut dx = MasterState::zeros();
        let um;
        let (mut vmhat, mut vshat) = (NAN, NAN);
        match self.setup.scheme {
            Scheme::Proposed => {
                let zm = Vector4::new(x[4], x[5], x[6], x[7]);
                let zs = Vector2::new(x[8], x[9]);
                let r = predictor_rates(m, &zm, &zs, &held.predictor);
                let fehat = p.friction(r.vshat);
                um = -p.alpha * fh - p.bm * vm - p.km * xm + p.beta * fehat + p.beta * (held.fe_r - held.fehat_h);
                dx.fixed_rows_mut::<4>(4).copy_from(&r.dzm);
                dx.fixed_rows_mut::<2>(8).copy_from(&r.dzs);
                (vmhat, vshat) = (r.vmhat, r.vshat);
            }
            Scheme::NoPrediction => {
                um = -p.alpha * fh - p.bm * vm - p.km * xm + p.beta * held.fe_r;
            }
        }
        // Safe mode: the master stops reflecting force and keeps its own impedance only;
        // the predictors stand still (their inputs are stale), on both sides alike.
        let um = if held.safe {
            dx.fixed_rows_mut::<6>(4).fill(0.0);
            // Standing still, the predictions have zero velocity, whatever the stale
            // inputs say: both sides record the same history.
            if self.setup.scheme == Scheme::Proposed {
                (vmhat, vshat) = (0.0, 0.0);
            }
            -p.alpha * fh - p.bm * vm - p.km * xm
        } else {
            um
        };
        dx[0] = vm;
        dx[1] = (um + fh) / p.mm;
        dx[2] = dw[0];
        dx[3] = dw[1];
        (dx, MasterAux { fh, um, vmhat, vshat })
    }

    /// The values of the last step, for the trace.
    pub fn telemetry(&self) -> &Telemetry {
        &self.last
    }

    /// The full state `[xm, vm, w1, w2, zmhat1..4, zshat1..2]` at the next step's start.
    pub fn state(&self) -> &[f64] {
        self.x.as_slice()
    }

    /// The master-side predictor copies `(zmhat, zshat)` at the next step's start.
    pub fn predictors(&self) -> ([f64; 4], [f64; 2]) {
        ([self.x[4], self.x[5], self.x[6], self.x[7]], [self.x[8], self.x[9]])
    }

    fn predictor_state(&self) -> [f64; 6] {
        [self.x[4], self.x[5], self.x[6], self.x[7], self.x[8], self.x[9]]
    }
}

#[derive(Debug, Clone, Copy)]
struct MasterAux {
    fh: f64,
    um: f64,
    vmhat: f64,
    vshat: f64,
}

// Slave state: [xs, vs, zmhat1..4, zshat1..2].
type SlaveState = SVector<f64, 8>;
// Slave history: [xmhat, vmhat] at the m2s delay, [xs, vs, xshat, vshat] at the s2m delay.
const S_XMHAT: usize = 0;
const S_VMHAT: usize = 1;
const S_XS: usize = 2;
const S_VS: usize = 3;
const S_XSHAT: usize = 4;
const S_VSHAT: usize = 5;

#[derive(Debug, Clone, Copy)]
struct SlaveHeld {
    /// In safe mode, the position the slave holds.
    hold: Option<f64>,
    xm_r: f64,
    vm_r: f64,
    xmhat_h: f64,
    vmhat_h: f64,
    predictor: PredictorInputs,
}

/// The slave side: plant (1), environment (3), controller us (5), predictor pair copy.
#[derive(Debug, Clone)]
pub struct SlaveNode {
    setup: NodeSetup,
    x: SlaveState,
    freshest: Option<MasterSample>,
    trend: Trend,
    history: History<6>,
    seq: u64,
    last: Telemetry,
    hold: Option<f64>,
    align: Alignment,
    peer_fault: bool,
}

impl SlaveNode {
    pub fn new(setup: NodeSetup) -> Self {
        let mut x = SlaveState::zeros();
        x[0] = setup.xs0;
        x[1] = setup.vs0;
        x[5] = setup.xm0;
        x[7] = setup.xs0;
        let rest = [setup.xm0, 0.0, setup.xs0, 0.0, setup.xs0, 0.0];
        let history = History::new(rest, setup.horizon_ns);
        Self {
            setup,
            x,
            freshest: None,
            trend: Trend::default(),
            history,
            seq: 0,
            last: Telemetry::default(),
            hold: None,
            align: Alignment::default(),
            peer_fault: false,
        }
    }

    /// A slave restarted mid-run: its plant resumes at rest at `xs` (the last recorded
    /// position), in safe mode until the master re-aligns the copies.
    pub fn rejoin(setup: NodeSetup, xs: f64) -> Self {
        let mut node = Self::new(NodeSetup { xs0: xs, vs0: 0.0, ..setup });
        node.align = Alignment::rejoined();
        node
    }

    /// See [`MasterNode::realign`].
    fn realign(&mut self, p: &Proposal) {
        self.x.fixed_rows_mut::<6>(2).copy_from_slice(&p.state);
        self.history.fill(S_XMHAT, p.state[3]);
        self.history.fill(S_VMHAT, 0.0);
        self.history.fill(S_XSHAT, p.state[5]);
        self.history.fill(S_VSHAT, 0.0);
    }

    fn predictor_state(&self) -> [f64; 6] {
        [self.x[2], self.x[3], self.x[4], self.x[5], self.x[6], self.x[7]]
    }

    /// See [`MasterNode::set_peer_fault`].
    pub fn set_peer_fault(&mut self, fault: bool) {
        self.peer_fault = fault;
    }

    /// See [`MasterNode::receive`].
    pub fn receive(&mut self, s: &MasterSample) -> bool {
        if self.freshest.is_some_and(|f| s.stamp_ns <= f.stamp_ns) {
            return false;
        }
        self.freshest = Some(*s);
        take_report(&self.setup.estimate, &mut self.trend, s.stamp_ns, s.delay_in_ns);
        true
    }

    /// See [`MasterNode::step`].
    pub fn step(&mut self, t_ns: i64, arrived: &[MasterSample]) -> SlaveSample {
        for s in arrived {
            self.receive(s);
        }
        let incoming = age(t_ns, self.freshest.map(|s| s.stamp_ns));
        let report = peer_report(&self.setup.estimate, &self.trend, self.freshest.and_then(|s| s.delay_in_ns), t_ns);
        let used = used_delays(&self.setup.estimate, t_ns, incoming, report, false);
        let (xm_r, vm_r, fhext_r) = self.freshest.map_or((self.setup.xm0, 0.0, 0.0), |s| (s.xm, s.vm, s.fhext));
        let stale = stale(t_ns, incoming, self.setup.delay_bound_ns) || self.peer_fault;
        let safe = if self.setup.scheme == Scheme::Proposed {
            let b = self.setup.delay_bound_ns;
            if let Some(p) = self.align.slave_step(t_ns, b, stale, self.freshest.map(|s| s.sync)) {
                self.realign(&p);
            }
            self.align.latched || stale
        } else {
            stale
        };
        let hm = self.history.at(lookup_time(t_ns, used.m2s_ns));
        let hs = if used.m2s_ns == used.s2m_ns { hm } else { self.history.at(lookup_time(t_ns, used.s2m_ns)) };
        let m = &self.setup.models;
        self.hold = match (safe, self.hold) {
            (false, _) => None,
            (true, Some(h)) => Some(h),
            (true, None) => Some(self.x[0]),
        };
        let held = SlaveHeld {
            hold: self.hold,
            xm_r,
            vm_r,
            xmhat_h: hm[S_XMHAT],
            vmhat_h: hm[S_VMHAT],
            predictor: PredictorInputs::new(
                m,
                DelayedSignals { xs: hs[S_XS], vs: hs[S_VS], xm: xm_r, fhext: fhext_r },
                DelayedPredictions { xshat: hs[S_XSHAT], vshat: hs[S_VSHAT], xmhat: hm[S_XMHAT] },
            ),
        };
        let t = t_ns as f64 * 1e-9;
        let h = self.setup.step_ns as f64 * 1e-9;
        let (next, aux) = rk4(&self.x, t, h, |t, x| self.rates(t, x, &held));
        let (xs, vs) = (self.x[0], self.x[1]);
        let predicted = self.setup.scheme == Scheme::Proposed;
        if predicted {
            self.history.push(t_ns, [self.x[5], aux.vmhat, xs, vs, self.x[7], aux.vshat]);
        } else {
            self.history.push(t_ns, [NAN, NAN, xs, vs, NAN, NAN]);
        }
        self.last = Telemetry {
            t_ns,
            x: xs,
            v: vs,
            force: aux.fe,
            u: aux.us,
            xmhat: if predicted { self.x[5] } else { NAN },
            vmhat: aux.vmhat,
            xshat: if predicted { self.x[7] } else { NAN },
            vshat: aux.vshat,
            age_ns: incoming,
            used,
            safe,
            epoch: self.align.epoch,
        };
        let sync = self.align.info(safe, self.predictor_state());
        let sample = SlaveSample { seq: self.seq, stamp_ns: t_ns, xs, vs, fe: aux.fe, delay_in_ns: incoming, sync };
        self.seq += 1;
        self.x = next;
        sample
    }

    #[inline]
    fn rates(&self, t: f64, x: &SlaveState, held: &SlaveHeld) -> (SlaveState, SlaveAux) {
        let m = &self.setup.models;
        let p = &m.params;
        let (xs, vs) = (x[0], x[1]);
        let fe = p.friction(vs) + self.setup.environment_disturbance.at(t);
        let mut dx = SlaveState::zeros();
        let us;
        let (mut vmhat, mut vshat) = (NAN, NAN);
        match self.setup.scheme {
            Scheme::Proposed => {
                let zm = Vector4::new(x[2], x[3], x[4], x[5]);
                let zs = Vector2::new(x[6], x[7]);
                let r = predictor_rates(m, &zm, &zs, &held.predictor);
                let xmhat = zm[3];
                us = (1.0 - p.kf) * fe - p.bs * vs - p.ks * xs
                    + p.bw * r.vmhat
                    + p.kw * xmhat
                    + p.bw * (held.vm_r - held.vmhat_h)
                    + p.kw * (held.xm_r - held.xmhat_h);
                dx.fixed_rows_mut::<4>(2).copy_from(&r.dzm);
                dx.fixed_rows_mut::<2>(6).copy_from(&r.dzs);
                (vmhat, vshat) = (r.vmhat, r.vshat);
            }
            Scheme::NoPrediction => {
                us = (1.0 - p.kf) * fe - p.bs * vs - p.ks * xs + p.bw * held.vm_r + p.kw * held.xm_r;
            }
        }
        // Safe mode: the slave stops tracking and holds where it was, with damping,
        // compensating the environment's force.
        let us = match held.hold {
            Some(h) => {
                dx.fixed_rows_mut::<6>(2).fill(0.0);
                if self.setup.scheme == Scheme::Proposed {
                    (vmhat, vshat) = (0.0, 0.0);
                }
                fe - p.bs * vs - p.ks * (xs - h)
            }
            None => us,
        };
        dx[0] = vs;
        dx[1] = (us - fe) / p.ms;
        (dx, SlaveAux { fe, us, vmhat, vshat })
    }

    pub fn telemetry(&self) -> &Telemetry {
        &self.last
    }

    /// The full state `[xs, vs, zmhat1..4, zshat1..2]` at the next step's start.
    pub fn state(&self) -> &[f64] {
        self.x.as_slice()
    }

    /// The slave-side predictor copies `(zmhat, zshat)` at the next step's start.
    pub fn predictors(&self) -> ([f64; 4], [f64; 2]) {
        ([self.x[2], self.x[3], self.x[4], self.x[5]], [self.x[6], self.x[7]])
    }
}

#[derive(Debug, Clone, Copy)]
struct SlaveAux {
    fe: f64,
    us: f64,
    vmhat: f64,
    vshat: f64,
}

/// Either node, driven with wire samples: what the real-time shell and the replayer hold.
#[derive(Debug, Clone)]
pub enum Side {
    Master(MasterNode, Vec<SlaveSample>),
    Slave(SlaveNode, Vec<MasterSample>),
}

impl Side {
    /// The node of `role` (`true` for the master) built from `setup`.
    pub fn new(master: bool, setup: NodeSetup) -> Self {
        if master {
            Side::Master(MasterNode::new(setup), Vec::new())
        } else {
            Side::Slave(SlaveNode::new(setup), Vec::new())
        }
    }

    /// The node of `role` restarted mid-run, its plant at rest at `x` (see
    /// [`MasterNode::rejoin`]).
    pub fn rejoin(master: bool, setup: NodeSetup, x: f64) -> Self {
        if master {
            Side::Master(MasterNode::rejoin(setup, x), Vec::new())
        } else {
            Side::Slave(SlaveNode::rejoin(setup, x), Vec::new())
        }
    }

    /// Steps with the other side's samples that have arrived; returns this side's sample.
    pub fn step(&mut self, run_id: u64, t_ns: i64, arrived: &[crate::wire::WireSample]) -> crate::wire::WireSample {
        match self {
            Side::Master(node, buf) => {
                buf.clear();
                buf.extend(arrived.iter().map(|w| w.to_slave()));
                crate::wire::WireSample::from_master(run_id, &node.step(t_ns, buf))
            }
            Side::Slave(node, buf) => {
                buf.clear();
                buf.extend(arrived.iter().map(|w| w.to_master()));
                crate::wire::WireSample::from_slave(run_id, &node.step(t_ns, buf))
            }
        }
    }

    /// Sets the operator's external force (master only; ignored on the slave).
    pub fn set_external_force(&mut self, force_n: f64) {
        if let Side::Master(node, _) = self {
            node.set_external_force(force_n);
        }
    }

    /// See [`MasterNode::set_peer_fault`].
    pub fn set_peer_fault(&mut self, fault: bool) {
        match self {
            Side::Master(node, _) => node.set_peer_fault(fault),
            Side::Slave(node, _) => node.set_peer_fault(fault),
        }
    }

    pub fn telemetry(&self) -> &Telemetry {
        match self {
            Side::Master(node, _) => node.telemetry(),
            Side::Slave(node, _) => node.telemetry(),
        }
    }
}
