//! Fault injection for the simulator: forged samples put into the virtual channel, to
//! exercise the plausibility gate ([`crate::gate`]) as a forger on the network would.
//! A [`Forgery`] is either an extra sample, delivered at a given step after that step's
//! genuine ones (a stranger publishing on a receive key), or the replacement of every
//! genuine sample delivered at that step (a faulty peer, or a man in the middle).

use crate::gate::{Gate, Verdict};
use crate::sample::Sample;

/// Which receiver a forgery is aimed at: the slave (`M2s`, forged master samples) or
/// the master (`S2m`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    M2s,
    S2m,
}

/// What a forged sample says, starting from a genuine one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Forged {
    /// The position set to this value (rad).
    Position(f64),
    /// This offset added to the position (rad).
    Jump(f64),
    /// The velocity set to this value (rad/s).
    Velocity(f64),
    /// The force set to this value (N m).
    Force(f64),
    /// Stamped this far ahead of the receiver's clock at its arrival (ns).
    Ahead(i64),
}

impl Forged {
    /// `s` forged in its joint `joint` (the stamp is the whole sample's), for a sample
    /// that arrives at `recv_ns`; a joint the sample does not have is left alone.
    pub fn apply(self, s: &mut Sample, joint: usize, recv_ns: i64) {
        if let Forged::Ahead(ns) = self {
            s.stamp_ns = recv_ns.saturating_add(ns);
            return;
        }
        let Some(q) = s.joints.get_mut(joint) else { return };
        match self {
            Forged::Position(x) => q.x = x,
            Forged::Jump(dx) => q.x += dx,
            Forged::Velocity(v) => q.v = v,
            Forged::Force(force) => q.force = force,
            Forged::Ahead(_) => {}
        }
    }
}

/// How a forged sample enters the channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// An extra sample after the step's genuine ones: a copy of the freshest genuine
    /// sample delivered to the receiver so far (the sender's initial state at stamp 0
    /// before any), stamped `after_ns` later, then forged.
    Extra { after_ns: i64 },
    /// Every genuine sample delivered at the step is forged in its place.
    Replace,
}

/// One forgery: at the step of time `t_ns`, towards `direction`'s receiver, in joint
/// `joint` (from 0) of the sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Forgery {
    pub t_ns: i64,
    pub direction: Direction,
    pub forged: Forged,
    pub mode: Mode,
    pub joint: usize,
}

impl Forgery {
    /// The forged copy of `base`, arriving at `recv_ns`.
    pub fn make(&self, base: &Sample, recv_ns: i64) -> Sample {
        let mut s = base.clone();
        if let Mode::Extra { after_ns } = self.mode {
            s.stamp_ns = s.stamp_ns.saturating_add(after_ns);
        }
        self.forged.apply(&mut s, self.joint, recv_ns);
        s
    }
}

/// One direction's forgeries, injected step by step, and the verdicts of the gate on
/// what it delivers (see [`crate::sim::Simulator::with_forgeries`]).
#[derive(Debug, Clone)]
pub struct Injector {
    direction: Direction,
    /// `(index in the list given, forgery)`, sorted by step.
    forgeries: Vec<(usize, Forgery)>,
    next: usize,
    freshest: Option<Sample>,
    initial: Sample,
    /// The verdict on every forged sample, with its forgery's index, in delivery order.
    pub forged: Vec<(usize, Verdict)>,
    /// Genuine samples the gate dropped for anything but staleness: none, for a gate
    /// whose limits fit the run.
    pub genuine_dropped: u64,
}

impl Injector {
    /// The forgeries of `all` towards `direction`; `initial` is the sender's state at
    /// stamp 0 (the base of an extra forgery before anything has arrived).
    pub fn new(direction: Direction, all: &[Forgery], initial: Sample) -> Self {
        let mut forgeries: Vec<(usize, Forgery)> =
            all.iter().copied().enumerate().filter(|(_, f)| f.direction == direction).collect();
        forgeries.sort_by_key(|(_, f)| f.t_ns);
        Self { direction, forgeries, next: 0, freshest: None, initial, forged: Vec::new(), genuine_dropped: 0 }
    }

    /// The samples of the step at `t_ns`: the `genuine` ones delivered (with their
    /// arrival times, in arrival order), forged or joined by this step's forgeries, each
    /// judged by `gate` (on the simulator's exact clock); the accepted ones go to `out`.
    pub fn admit(&mut self, t_ns: i64, genuine: &[(i64, Sample)], gate: &mut Gate, out: &mut Vec<Sample>) {
        out.clear();
        while self.forgeries.get(self.next).is_some_and(|(_, f)| f.t_ns < t_ns) {
            self.next += 1;
        }
        let end = self.next + self.forgeries[self.next..].iter().take_while(|(_, f)| f.t_ns == t_ns).count();
        let here = &self.forgeries[self.next..end];
        // The freshest genuine sample is the base of a forgery still to come.
        let needs_freshest = self.next < self.forgeries.len();
        let replace = here.iter().find(|(_, f)| f.mode == Mode::Replace);
        let (forged, dropped) = (&mut self.forged, &mut self.genuine_dropped);
        for (arrival, s) in genuine {
            let arrival = *arrival;
            if needs_freshest && self.freshest.as_ref().is_none_or(|f| s.stamp_ns > f.stamp_ns) {
                self.freshest = Some(s.clone());
            }
            match replace {
                Some(&(i, f)) => judge(gate, arrival, f.make(s, arrival), Some(i), forged, dropped, out),
                None => judge(gate, arrival, s.clone(), None, forged, dropped, out),
            }
        }
        for &(i, f) in here.iter().filter(|(_, f)| f.mode != Mode::Replace) {
            let s = f.make(self.freshest.as_ref().unwrap_or(&self.initial), t_ns);
            judge(gate, t_ns, s, Some(i), forged, dropped, out);
        }
        self.next = end;
    }

    pub fn direction(&self) -> Direction {
        self.direction
    }
}

/// Judges one sample arrived at `arrival` (`forgery`: which forgery made it, if one
/// did), counts the verdict, and passes it to `out` if accepted.
fn judge(
    gate: &mut Gate,
    arrival: i64,
    s: Sample,
    forgery: Option<usize>,
    forged: &mut Vec<(usize, Verdict)>,
    genuine_dropped: &mut u64,
    out: &mut Vec<Sample>,
) {
    let verdict = gate.judge(&s, arrival, 0);
    match forgery {
        Some(i) => forged.push((i, verdict)),
        None if !matches!(verdict, Verdict::Accepted | Verdict::Stale) => *genuine_dropped += 1,
        None => {}
    }
    if verdict == Verdict::Accepted {
        out.push(s);
    }
}
