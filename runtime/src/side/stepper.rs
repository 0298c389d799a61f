//! The body of a side's loop, without a socket or a clock of its own: [`Stepper::step`]
//! is told when the step woke and what has come in, gates it, steps the node and
//! returns the sample to publish; [`Stepper::sent`] is told when that was done and
//! keeps the books (overruns, safe mode, re-alignments, the trace). [`run`] drives it on
//! a [`Clock`]: the real one in the binaries, a manual one in the tests.
//!
//! Every time here is on the master's clock (`crate::clocksync`) except the receive
//! stamps of [`Inbound`], which are on this process's own clock and are converted with
//! the offset applied at the step that takes them.

use crate::clock::{Clock, WallSteps};
use crate::clocksync::view::to_reference;
use crate::clocksync::{DisciplinedClock, Estimate};
use crate::health::{Lateness, SafeLog, SafeReason};
use crate::record::tape::{Logged, Sink};
use common::gate::{judge_forces, Gate, Limits, Verdict};
use common::node::NodeSetup;
use common::output::{InboxRow, SideRow};
use common::plant::PlantState;
use common::role::Role;
use common::scheme::Scheme;
use common::side::Side;
use common::wire::{Force, PlantCommand};
use common::Sample;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;

/// Something from outside the loop, with its receive time on this process's clock.
#[derive(Debug, Clone, PartialEq)]
pub enum Inbound {
    /// A sample of the peer.
    Sample(i64, Sample),
    /// An external operator force (master only).
    Force(i64, Force),
    /// A measured state of this side's external plant (its stamp on this process's
    /// clock too, converted like the receive time).
    Plant(i64, PlantState),
}

impl Inbound {
    fn received_ns(&self) -> i64 {
        match self {
            Inbound::Sample(r, _) | Inbound::Force(r, _) | Inbound::Plant(r, _) => *r,
        }
    }
}

/// Where the loop's rows go: a [`Sink`] (CSV and MCAP writers) in a run, a `Vec` of
/// CSV lines in a test.
pub trait RowSink {
    fn row<T: Logged>(&mut self, row: &T);
}

impl RowSink for Sink {
    fn row<T: Logged>(&mut self, row: &T) {
        self.put(row);
    }
}

impl RowSink for Vec<String> {
    fn row<T: Logged>(&mut self, row: &T) {
        self.push(row.line());
    }
}

/// The node of one side, new or (with `resume_x`) restarted mid-run with its plant at
/// rest there: the one place the loop builds a node.
pub fn node(scheme: Scheme, role: Role, setup: NodeSetup, resume_x: Option<Vec<f64>>) -> Side {
    match resume_x {
        Some(x) => Side::rejoin(scheme, role, setup, &x),
        None => Side::new(scheme, role, setup),
    }
}

/// The first step of a side that rejoins at `now_ns`: the next one with room to spare.
pub fn rejoin_step(now_ns: i64, start_ns: i64, step_ns: i64) -> i64 {
    (now_ns - start_ns).div_euclid(step_ns) + 2
}

/// What a loop is built from, fixed for the run.
#[derive(Debug, Clone)]
pub struct LoopPlan {
    pub role: Role,
    pub run_id: u64,
    /// The run's start, on the master's clock.
    pub start_ns: i64,
    pub step_ns: i64,
    /// The first step to run (0, or later for a side that rejoins) and the last.
    pub first_step: i64,
    pub last_step: i64,
    /// Every this many steps a trace row (and the first and the last).
    pub trace_every: i64,
    pub limits: Limits,
    /// How old a sample may be (the gate) and the delay bound (safe mode's reason).
    pub horizon_ns: i64,
    pub delay_bound_ns: i64,
    /// The side's plant is external: it takes the device's states and commands it.
    pub external_plant: bool,
}

/// When a step woke, on the master's clock, and the clock offset applied for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Woke {
    pub woke_ns: i64,
    pub applied: Option<Estimate>,
}

/// What the gate and the node made of a run, counted.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct LoopCounts {
    pub implausible: u64,
    pub jump: u64,
    pub bad_stamp: u64,
    pub stale: u64,
    pub peer_faults: u64,
    pub safe_entries: u64,
    pub safe_steps: u64,
    pub realignments: u64,
    pub epoch: u32,
    pub overruns: u64,
    /// External plant: measured states taken in (the freshest due at a step), states
    /// superseded by a fresher one due at the same step, and the times the device was
    /// found at fault (no state, or one older than its timeout).
    pub plant_states: u64,
    pub plant_superseded: u64,
    pub device_faults: u64,
}

/// What the loop learns about its own health, in constant memory.
#[derive(Debug, Default)]
pub struct Health {
    pub safe: SafeLog,
    pub lateness: Lateness,
}

/// A step between [`Stepper::step`] and [`Stepper::sent`].
#[derive(Debug, Clone, Copy)]
struct Open {
    woke: Woke,
    deadline_ns: i64,
}

/// The loop of one side (see the module doc).
#[derive(Debug)]
pub struct Stepper<R> {
    plan: LoopPlan,
    node: Side,
    /// Every sample of the run passes the plausibility gate before the node.
    gate: Gate,
    /// In receive order. A loop that has fallen behind real time holds here the samples
    /// received after its step's time; each step costs O(1) per sample however long
    /// that backlog (no sort, no shifting).
    pending: VecDeque<Inbound>,
    arrived: Vec<Sample>,
    /// The step's inbox rows, written once its sample is out ([`Self::sent`]): nothing
    /// but the gate and the node stands between a step's deadline and its publication.
    inbox_rows: Vec<InboxRow>,
    /// (stamp, recv) of the freshest accepted sample, in run time.
    freshest: Option<(i64, i64)>,
    was_safe: bool,
    was_device_fault: bool,
    peer_fault: bool,
    epoch: u32,
    k: i64,
    open: Option<Open>,
    counts: LoopCounts,
    health: Health,
    trace: R,
    inbox: R,
}

/// What a loop leaves behind.
#[derive(Debug)]
pub struct Stepped<R> {
    /// The first step run and the one after the last.
    pub first: i64,
    pub end: i64,
    pub counts: LoopCounts,
    pub health: Health,
    pub trace: R,
    pub inbox: R,
}

impl<R: RowSink> Stepper<R> {
    pub fn new(plan: LoopPlan, node: Side, trace: R, inbox: R) -> Self {
        Self {
            gate: Gate::new(&plan.limits, plan.role.peer(), plan.horizon_ns),
            k: plan.first_step,
            plan,
            node,
            pending: VecDeque::new(),
            arrived: Vec::new(),
            inbox_rows: Vec::new(),
            freshest: None,
            was_safe: false,
            was_device_fault: false,
            peer_fault: false,
            epoch: 0,
            open: None,
            counts: LoopCounts::default(),
            health: Health::default(),
            trace,
            inbox,
        }
    }

    /// The next step's run time, ns; `None` once the last step is done.
    pub fn t_ns(&self) -> Option<i64> {
        (self.k <= self.plan.last_step).then_some(self.k * self.plan.step_ns)
    }

    /// The next step's deadline on the master's clock; `None` once the last is done.
    pub fn deadline_ns(&self) -> Option<i64> {
        self.t_ns().map(|t| self.plan.start_ns + t)
    }

    /// Runs the next step: takes in `inbound` (what has arrived since the last step),
    /// gives the node what arrived by the step's own time, in arrival order (later
    /// arrivals wait for the next step, as in the simulator), steps it and returns its
    /// sample. Call [`Self::sent`] once it is published.
    ///
    /// # Panics
    /// After the last step, or twice without [`Self::sent`]: a bug in the driver.
    pub fn step(&mut self, now: Woke, inbound: impl IntoIterator<Item = Inbound>) -> Sample {
        assert!(self.open.is_none(), "step called twice without sent");
        let deadline_ns = self.deadline_ns().expect("step after the last step");
        let t_ns = deadline_ns - self.plan.start_ns;
        self.queue(inbound);
        let due = self.pending.iter().take_while(|i| to_reference(now.applied, i.received_ns()) <= deadline_ns).count();
        self.arrived.clear();
        let mut plant: Option<(i64, PlantState)> = None;
        // Taken out for the loop (and put back, its allocation kept) so that the items
        // can be handed to `self`.
        let mut pending = std::mem::take(&mut self.pending);
        for item in pending.drain(..due) {
            match item {
                Inbound::Sample(recv, s) => self.take_sample(now.applied, recv, s),
                Inbound::Force(recv, f) => self.take_force(now.applied, recv, f),
                // Only the freshest of a step's states is used; the others are counted.
                Inbound::Plant(recv, p) => {
                    let fresher = plant.as_ref().is_none_or(|(_, held)| held.stamp_ns <= p.stamp_ns);
                    if plant.is_some() {
                        self.counts.plant_superseded += 1;
                    }
                    if fresher {
                        plant = Some((recv, p));
                    }
                }
            }
        }
        self.pending = pending;
        if let Some((recv, p)) = plant {
            self.take_plant_state(now.applied, recv, p);
        }
        self.follow_peer_fault(t_ns);
        self.node.set_peer_fault(self.peer_fault);
        self.open = Some(Open { woke: now, deadline_ns });
        self.node.step(self.plan.run_id, t_ns, &self.arrived)
    }

    /// The peer's kind, as the inbox and the log name it.
    fn peer_kind(&self) -> &'static str {
        self.plan.role.peer().name()
    }

    /// Queues `inbound` in the order of its receive stamps.
    fn queue(&mut self, inbound: impl IntoIterator<Item = Inbound>) {
        for item in inbound {
            // Receive stamps come from several callback threads: nearly ordered, so an
            // insertion lands at or near the back.
            let mut i = self.pending.len();
            while i > 0 && self.pending[i - 1].received_ns() > item.received_ns() {
                i -= 1;
            }
            self.pending.insert(i, item);
        }
    }

    /// Judges a peer's sample received at `recv` (this process's clock, converted with
    /// `applied`), records it in the inbox and, if accepted, gives it to this step;
    /// a rejected one is counted by its verdict.
    fn take_sample(&mut self, applied: Option<Estimate>, recv: i64, s: Sample) {
        let recv_run = to_reference(applied, recv) - self.plan.start_ns;
        // The bound of the offset applied now (none known: no future check).
        let err_ns = applied.map_or(i64::MAX / 4, |e| e.err_ns);
        let verdict = self.gate.judge(&s, recv_run, err_ns);
        self.inbox_rows.extend(InboxRow::of_sample(self.k, recv_run, self.peer_kind(), &s, verdict, err_ns));
        match verdict {
            Verdict::Accepted => {
                self.freshest = Some((s.stamp_ns, recv_run));
                self.arrived.push(s);
            }
            Verdict::Implausible => self.counts.implausible += 1,
            Verdict::Jump => self.counts.jump += 1,
            Verdict::Future | Verdict::Old => self.counts.bad_stamp += 1,
            Verdict::Stale => self.counts.stale += 1,
        }
    }

    /// Judges an external operator force, records it in the inbox and gives it to the
    /// node if plausible; an implausible one is counted.
    fn take_force(&mut self, applied: Option<Estimate>, recv: i64, f: Force) {
        let verdict = judge_forces(&self.plan.limits, &f.force_n);
        let recv_run = to_reference(applied, recv) - self.plan.start_ns;
        self.inbox_rows.extend(InboxRow::of_force(self.k, recv_run, f.seq, &f.force_n, verdict));
        if verdict == Verdict::Accepted {
            self.node.set_external_force(&f.force_n);
        } else {
            self.counts.implausible += 1;
        }
    }

    /// Gives the node the step's freshest device state, its stamp converted to run time,
    /// and records it in the inbox.
    fn take_plant_state(&mut self, applied: Option<Estimate>, recv: i64, p: PlantState) {
        let start = self.plan.start_ns;
        let recv_run = to_reference(applied, recv) - start;
        let stamp_ns = to_reference(applied, p.stamp_ns) - start;
        let state = PlantState { stamp_ns, ..p };
        self.inbox_rows.extend(InboxRow::of_plant_state(self.k, recv_run, &state));
        self.counts.plant_states += 1;
        self.node.set_plant_state(state);
    }

    /// Follows the gate's peer fault: counts each one that begins and says in one line
    /// when it begins or ends (at run time `t_ns`).
    fn follow_peer_fault(&mut self, t_ns: i64) {
        if self.gate.peer_fault() == self.peer_fault {
            return;
        }
        self.peer_fault = self.gate.peer_fault();
        let t_s = t_ns as f64 * 1e-9;
        let (after, kind) = (self.plan.limits.fault_after, self.peer_kind());
        if self.peer_fault {
            self.counts.peer_faults += 1;
            tracing::warn!(
                "peer fault at t = {t_s:.3} s: {after} implausible {kind} samples in a row (forged, or a faulty peer); safe mode until genuine samples return"
            );
        } else {
            tracing::info!("peer fault over at t = {t_s:.3} s: {after} plausible samples in a row");
        }
    }

    /// The step's sample went out; `done_ns` is the time then (master's clock): counts
    /// an overrun (done more than a step after its deadline), safe mode and
    /// re-alignments, and writes the trace row when one is due.
    ///
    /// # Panics
    /// Without a [`Self::step`] before it: a bug in the driver.
    pub fn sent(&mut self, done_ns: i64) {
        let Open { woke, deadline_ns } = self.open.take().expect("sent without step");
        self.write_inbox_rows();
        let (step_ns, k) = (self.plan.step_ns, self.k);
        let t_ns = k * step_ns;
        if done_ns > deadline_ns + step_ns {
            self.counts.overruns += 1;
        }
        let measured = self.freshest.map(|(stamp, recv)| recv - stamp);
        let tel = self.node.telemetry()[0];
        if tel.safe {
            self.counts.safe_steps += 1;
        }
        let t_s = t_ns as f64 * 1e-9;
        let reason = tel.safe.then(|| {
            if tel.device_fault {
                SafeReason::DeviceFault
            } else if self.peer_fault {
                SafeReason::Forgery
            } else {
                SafeReason::of_age(tel.age_ns, self.plan.delay_bound_ns)
            }
        });
        self.health.safe.step(t_s, step_ns as f64 * 1e-9, reason);
        self.health.lateness.add(woke.woke_ns - deadline_ns);
        if let (Some(r), false) = (reason, self.was_safe) {
            self.counts.safe_entries += 1;
            match tel.age_ns {
                Some(a) if r == SafeReason::Stale => tracing::warn!(
                    "safe mode at t = {t_s:.3} s: the freshest sample is {:.3} s old, over the delay bound",
                    a as f64 * 1e-9
                ),
                _ => tracing::warn!("safe mode at t = {t_s:.3} s: {}", r.describe()),
            }
        } else if !tel.safe && self.was_safe {
            tracing::info!("safe mode left at t = {t_s:.3} s");
        }
        self.was_safe = tel.safe;
        if tel.device_fault && !self.was_device_fault {
            self.counts.device_faults += 1;
            match tel.device_age_ns {
                Some(a) => tracing::warn!(
                    "device fault at t = {t_s:.3} s: its freshest state is {:.3} s old, over its timeout; safe mode",
                    a as f64 * 1e-9
                ),
                None => tracing::warn!("device fault at t = {t_s:.3} s: no state from the device yet; safe mode"),
            }
        } else if !tel.device_fault && self.was_device_fault {
            tracing::info!("device fault over at t = {t_s:.3} s: fresh states again");
        }
        self.was_device_fault = tel.device_fault;
        if tel.epoch != self.epoch {
            self.counts.realignments += 1;
            self.epoch = tel.epoch;
            self.counts.epoch = self.epoch;
            tracing::info!("predictor copies re-aligned at t = {t_s:.3} s (epoch {})", self.epoch);
        }
        let (offset_ns, err_ns) = (woke.applied.map(|e| e.offset_ns), woke.applied.map(|e| e.err_ns));
        if k % self.plan.trace_every == 0 || k == self.plan.first_step || k == self.plan.last_step {
            for (j, t) in self.node.telemetry().iter().enumerate() {
                let (late, compute) = (woke.woke_ns - deadline_ns, done_ns - woke.woke_ns);
                let row = SideRow::new(t, measured, late, compute, offset_ns, err_ns).of_joint(j);
                self.trace.row(&row);
            }
        }
        self.k += 1;
    }

    /// The command of the step just run for an external plant: the node's `u` (already
    /// saturated), stamped with the step's instant on this process's clock.
    pub fn command(&self, woke: &Woke) -> Option<PlantCommand> {
        let open = self.open.as_ref()?;
        let tel = self.node.telemetry();
        self.plan.external_plant.then(|| PlantCommand {
            run_id: self.plan.run_id,
            step: self.k as u64,
            stamp_ns: open.deadline_ns + woke.applied.map_or(0, |e| e.offset_ns),
            t_ns: tel[0].t_ns,
            force_n: tel.iter().map(|t| t.u).collect(),
        })
    }

    /// Hands the step's inbox rows to the inbox sink.
    fn write_inbox_rows(&mut self) {
        for row in self.inbox_rows.drain(..) {
            self.inbox.row(&row);
        }
    }

    /// The counts so far.
    pub fn counts(&self) -> LoopCounts {
        self.counts
    }

    /// Ends the loop: what it counted and recorded.
    pub fn finish(mut self) -> Stepped<R> {
        // A step that never went out still leaves its inbox rows.
        self.write_inbox_rows();
        Stepped {
            first: self.plan.first_step,
            end: self.k,
            counts: self.counts,
            health: self.health,
            trace: self.trace,
            inbox: self.inbox,
        }
    }
}

/// Steps `stepper` to its last step, or until `stop` is set, on `clock` (the master's
/// clock as this process disciplines it): applies the scheduled wall-clock steps, takes
/// the clock offset in, sleeps until the step's deadline, steps with what `inbound` has
/// brought, and `publish`es the sample (and the command, for an external plant).
pub fn run<C: Clock + Clone, R: RowSink>(
    stepper: &mut Stepper<R>,
    clock: &mut DisciplinedClock<C>,
    inbound: &Receiver<Inbound>,
    wall: &mut WallSteps,
    stop: &AtomicBool,
    mut publish: impl FnMut(&Sample, Option<&PlantCommand>, &[common::node::Telemetry]),
) {
    while let (Some(t_ns), Some(deadline_ns)) = (stepper.t_ns(), stepper.deadline_ns()) {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        wall.poll(t_ns);
        let applied = clock.update();
        let woke_ns = clock.sleep_until(deadline_ns);
        let woke = Woke { woke_ns, applied };
        let sample = stepper.step(woke, inbound.try_iter());
        publish(&sample, stepper.command(&woke).as_ref(), stepper.node.telemetry());
        stepper.sent(clock.now_ns());
    }
}

#[cfg(test)]
mod tests;
