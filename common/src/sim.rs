//! The deterministic simulator: a master and a slave node of one scheme joined by a virtual
//! channel that delivers each sample at the direction's [`ChannelDelay::release_ns`] of
//! its stamp (the emulator's function), with the delay-free target loop run beside them
//! on the same grid.

use crate::channel::{Dropper, Impairment};
use crate::delay::{ChannelDelay, Warm};
use crate::forge::{Direction, Forgery, Injector};
use crate::gate::Gate;
use crate::node::{Node, Pair};
use crate::role::Role;
use crate::sample::Sample;
use crate::scenario::Scenario;
use crate::scheme::Scheme;
use crate::target::{TargetLoop, TargetPoint};
use std::collections::VecDeque;
use std::sync::Arc;

mod metrics;
mod results;
pub use metrics::{drift_rad, ContactMetrics};
pub use results::{EnergySummary, ErrorAccumulator, ErrorSummary, JointRun, Row, SchemeRun};

/// One direction of the virtual channel: each sample is delivered at
/// [`ChannelDelay::release_ns`] of its stamp. The queue is kept sorted by arrival time;
/// arrivals are nearly monotone, so an insertion lands at or near the back.
#[derive(Debug)]
pub struct VirtualChannel<S> {
    delay: ChannelDelay,
    warm: Warm,
    queue: VecDeque<(i64, S)>,
    dropper: Option<Dropper>,
}

impl<S> VirtualChannel<S> {
    pub fn new(delay: ChannelDelay) -> Self {
        Self { delay, warm: Warm::default(), queue: VecDeque::new(), dropper: None }
    }

    /// A channel that also drops what `dropper` says ([`crate::channel::Impairment`]).
    pub fn dropping(delay: ChannelDelay, dropper: Dropper) -> Self {
        Self { dropper: Some(dropper), ..Self::new(delay) }
    }

    /// Puts a sample stamped `stamp_ns` on the wire (unless the channel drops it).
    pub fn send(&mut self, stamp_ns: i64, sample: S) {
        if let Some(arrival_ns) = self.arrival(stamp_ns) {
            self.put(arrival_ns, sample);
        }
    }

    /// When the next sample, stamped `stamp_ns`, arrives, or `None` if it is dropped:
    /// what [`VirtualChannel::send`] decides (the dropper and the solve's warm start move
    /// on with every call).
    fn arrival(&mut self, stamp_ns: i64) -> Option<i64> {
        if self.dropper.as_mut().is_some_and(|d| d.drops(stamp_ns)) {
            return None;
        }
        Some(self.delay.release_ns_warm(stamp_ns, &mut self.warm))
    }

    /// Queues a sample that arrives at `arrival_ns`.
    fn put(&mut self, arrival_ns: i64, sample: S) {
        // After every queued sample with an arrival <= this one: ties keep send order.
        let mut i = self.queue.len();
        while i > 0 && self.queue[i - 1].0 > arrival_ns {
            i -= 1;
        }
        self.queue.insert(i, (arrival_ns, sample));
    }

    /// Moves every sample that has arrived by `t_ns` into `out` (cleared first), with
    /// its arrival time.
    fn deliver_timed(&mut self, t_ns: i64, out: &mut Vec<(i64, S)>) {
        out.clear();
        while self.queue.front().is_some_and(|f| f.0 <= t_ns) {
            out.extend(self.queue.pop_front());
        }
    }

    /// Moves every sample that has arrived by `t_ns` into `out` (cleared first).
    pub fn deliver(&mut self, t_ns: i64, out: &mut Vec<S>) {
        out.clear();
        while self.queue.front().is_some_and(|f| f.0 <= t_ns) {
            out.extend(self.queue.pop_front().map(|f| f.1));
        }
    }
}

/// When each direction's samples arrive: for the sample stamped with the `k`-th grid
/// time, its arrival time (`None`: dropped), as that direction of a [`Simulator`]'s
/// channel computes it. It depends on the scenario's channel alone, not on the scheme,
/// so the simulations of several schemes on one scenario (a sweep point) can share one
/// ([`Simulator::sharing`]) instead of each solving the same release times.
#[derive(Debug, Clone)]
pub struct Arrivals {
    m2s: Arc<[Option<i64>]>,
    s2m: Arc<[Option<i64>]>,
}

impl Arrivals {
    /// The arrivals of every grid time of `s`, its last step's included.
    pub fn of(s: &Scenario) -> Self {
        let [mut m2s, mut s2m] = channels::<()>(s);
        let grid = |c: &mut VirtualChannel<()>| (0..=s.steps()).map(|k| c.arrival(k * s.step_ns)).collect();
        let m2s: Arc<[Option<i64>]> = grid(&mut m2s);
        let s2m = if mirrored(s) { m2s.clone() } else { grid(&mut s2m) };
        Self { m2s, s2m }
    }
}

/// Whether both directions of `s` release a sample of a given stamp at the same time:
/// the same delay, read the same way, and nothing dropped. Their channels then solve the
/// same release times from the same warm starts, so one solve serves both.
fn mirrored(s: &Scenario) -> bool {
    s.delay_m2s == s.delay_s2m && s.impairments.iter().all(|i| *i == Impairment::default())
}

/// The two directions of the virtual channel of `s`, each with its own seeded dropper.
fn channels<S>(s: &Scenario) -> [VirtualChannel<S>; 2] {
    [
        VirtualChannel::dropping(s.delay_m2s.clone(), Dropper::new(&s.impairments[0], s.loss_seed)),
        VirtualChannel::dropping(s.delay_s2m.clone(), Dropper::new(&s.impairments[1], s.loss_seed.wrapping_add(1))),
    ]
}

/// Everything a simulation produced.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// Every joint's target, in joint order.
    pub targets: Vec<Vec<TargetPoint>>,
    pub runs: Vec<SchemeRun>,
}

/// Every joint's target loop on the scenario's grid, `steps + 1` points each.
pub fn simulate_targets(s: &Scenario) -> Vec<Vec<TargetPoint>> {
    (0..s.joint_count()).map(|j| simulate_target(s, j)).collect()
}

/// Joint `j`'s target loop on the scenario's grid, `steps + 1` points: the joint's
/// one-joint system without delay (docs/model.md; a coupled arm's inner loop aims at
/// it too).
pub fn simulate_target(s: &Scenario, j: usize) -> Vec<TargetPoint> {
    let mut target = target_loop(s, j);
    let h = s.step_ns as f64 * 1e-9;
    let n = s.steps();
    let mut out = Vec::with_capacity(n as usize + 1);
    for k in 0..=n {
        out.push(target.point());
        if k < n {
            target.step((k * s.step_ns) as f64 * 1e-9, h);
        }
    }
    out
}

/// Joint `j`'s target loop at t = 0.
fn target_loop(s: &Scenario, j: usize) -> TargetLoop {
    let joint = &s.joints[j];
    TargetLoop::new(
        joint.models.clone(),
        joint.initial(),
        joint.operator_force.clone(),
        joint.operator_disturbance.clone(),
        joint.environment_disturbance.clone(),
    )
}

/// Joint `j`'s target loop read forward, one grid point at a time: the points of
/// [`simulate_target`], bit for bit, without keeping them (what follows a run as long
/// as a soak).
#[derive(Debug, Clone)]
pub struct TargetCursor {
    target: TargetLoop,
    /// The grid index of `target`'s point.
    k: i64,
    step_ns: i64,
}

impl TargetCursor {
    /// Joint `j`'s target of `s`, at grid point 0.
    pub fn new(s: &Scenario, j: usize) -> Self {
        Self { target: target_loop(s, j), k: 0, step_ns: s.step_ns }
    }

    /// The target at grid point `k`, stepping forward to it; `None` for a point before
    /// the last one read.
    pub fn at(&mut self, k: i64) -> Option<TargetPoint> {
        if k < self.k {
            return None;
        }
        let h = self.step_ns as f64 * 1e-9;
        while self.k < k {
            self.target.step((self.k * self.step_ns) as f64 * 1e-9, h);
            self.k += 1;
        }
        Some(self.target.point())
    }
}

/// Both nodes and the two channel directions, stepped together on the grid. What each
/// direction delivers passes the receiver's plausibility gate ([`crate::gate`]) first,
/// and the forgeries given to [`Simulator::with_forgeries`] are injected before it.
#[derive(Debug)]
pub struct Simulator {
    nodes: Box<dyn Pair>,
    m2s: VirtualChannel<Sample>,
    s2m: VirtualChannel<Sample>,
    to_master: Vec<Sample>,
    to_slave: Vec<Sample>,
    arrived_m: Vec<(i64, Sample)>,
    arrived_s: Vec<(i64, Sample)>,
    /// The master's gate (on the slave's samples) and the slave's.
    pub master_gate: Gate,
    pub slave_gate: Gate,
    pub inject_m2s: Injector,
    pub inject_s2m: Injector,
    delay_m2s: ChannelDelay,
    delay_s2m: ChannelDelay,
    step_ns: i64,
    k: i64,
    arrivals: Option<Arrivals>,
    /// [`mirrored`]: the s2m channel takes the m2s channel's release times.
    mirrored: bool,
}

impl Simulator {
    pub fn new(s: &Scenario, scheme: Scheme) -> Self {
        Self::with_forgeries(s, scheme, &[])
    }

    /// A simulator whose channel also carries `forgeries` ([`crate::forge`]).
    pub fn with_forgeries(s: &Scenario, scheme: Scheme, forgeries: &[Forgery]) -> Self {
        let setup = s.node_setup(scheme);
        // What each side sends at t = 0: the base of a forgery before anything arrived.
        let m0 = scheme.node(Role::Master, setup.clone(), None).step(0, &[]);
        let s0 = scheme.node(Role::Slave, setup.clone(), None).step(0, &[]);
        let [m2s, s2m] = channels(s);
        Self {
            arrived_m: Vec::new(),
            arrived_s: Vec::new(),
            master_gate: Gate::new(&s.limits, Role::Slave, setup.horizon_ns),
            slave_gate: Gate::new(&s.limits, Role::Master, setup.horizon_ns),
            inject_m2s: Injector::new(Direction::M2s, forgeries, m0),
            inject_s2m: Injector::new(Direction::S2m, forgeries, s0),
            nodes: scheme.pair(setup),
            m2s,
            s2m,
            to_master: Vec::new(),
            to_slave: Vec::new(),
            delay_m2s: s.delay_m2s.clone(),
            delay_s2m: s.delay_s2m.clone(),
            step_ns: s.step_ns,
            k: 0,
            arrivals: None,
            mirrored: mirrored(s),
        }
    }

    /// A simulator of `scheme` on `s` whose channel takes its arrival times from
    /// `arrivals`, made by [`Arrivals::of`] from the same `s`: over the scenario's steps,
    /// the same rows as [`Simulator::new`], bit for bit, without solving the release
    /// times again (stepped past them, its channel solves its own from scratch).
    pub fn sharing(s: &Scenario, scheme: Scheme, arrivals: &Arrivals) -> Self {
        Self { arrivals: Some(arrivals.clone()), ..Self::new(s, scheme) }
    }

    /// The master's node.
    pub fn master(&self) -> &dyn Node {
        self.nodes.master()
    }

    /// The slave's node.
    pub fn slave(&self) -> &dyn Node {
        self.nodes.slave()
    }

    /// Steps so far whose law's twin part was computed once for both sides
    /// ([`crate::node::Pair::twinned_steps`]).
    pub fn twinned_steps(&self) -> u64 {
        self.nodes.twinned_steps()
    }

    /// Delivers what has arrived, steps both nodes from the current grid time, and puts
    /// their samples on the wire. Returns the first joint's row of that time (target left
    /// at rest); [`Simulator::row`] gives every joint's.
    pub fn step(&mut self) -> Row {
        let t_ns = self.advance();
        self.row(t_ns, 0)
    }

    /// Joint `j`'s row of the last step, at `t_ns` (target left at rest).
    pub fn row(&self, t_ns: i64, j: usize) -> Row {
        let delay_m2s_s = self.delay_m2s.profile.at_ns(t_ns);
        Row {
            t_ns,
            master: self.master().telemetry()[j],
            slave: self.slave().telemetry()[j],
            target: TargetPoint::default(),
            delay_m2s_s,
            delay_s2m_s: if self.mirrored { delay_m2s_s } else { self.delay_s2m.profile.at_ns(t_ns) },
        }
    }

    /// [`Simulator::step`] without making its row: the nodes' telemetry
    /// ([`Node::telemetry`]) is the step's; returns the step's time.
    pub fn advance(&mut self) -> i64 {
        let t_ns = self.k * self.step_ns;
        self.s2m.deliver_timed(t_ns, &mut self.arrived_m);
        self.m2s.deliver_timed(t_ns, &mut self.arrived_s);
        self.inject_s2m.admit(t_ns, &self.arrived_m, &mut self.master_gate, &mut self.to_master);
        self.inject_m2s.admit(t_ns, &self.arrived_s, &mut self.slave_gate, &mut self.to_slave);
        self.nodes.set_peer_faults(self.master_gate.peer_fault(), self.slave_gate.peer_fault());
        let (ms, ss) = self.nodes.step(t_ns, &self.to_master, &self.to_slave);
        // A node's sample is stamped with the step's time, the `k`-th grid time.
        let k = self.k as usize;
        match self.arrivals.as_ref().and_then(|a| Some((*a.m2s.get(k)?, *a.s2m.get(k)?))) {
            Some((m2s, s2m)) => {
                m2s.into_iter().for_each(|at| self.m2s.put(at, ms.clone()));
                s2m.into_iter().for_each(|at| self.s2m.put(at, ss.clone()));
            }
            None if self.mirrored => {
                // Both stamped `t_ns`, neither dropped: one release time for both.
                if let Some(at) = self.m2s.arrival(t_ns) {
                    self.m2s.put(at, ms);
                    self.s2m.put(at, ss);
                }
            }
            None => {
                let (m_stamp, s_stamp) = (ms.stamp_ns, ss.stamp_ns);
                self.m2s.send(m_stamp, ms);
                self.s2m.send(s_stamp, ss);
            }
        }
        self.k += 1;
        t_ns
    }
}

/// Runs one scheme against precomputed targets (every joint's, one point per grid time).
pub fn simulate_scheme(s: &Scenario, scheme: Scheme, targets: &[Vec<TargetPoint>]) -> SchemeRun {
    simulate_scheme_in_chunks(s, scheme, targets, usize::MAX, |_, _| {})
}

/// [`simulate_scheme`], handing `each` every joint's (by its index) `chunk` rows (and
/// the last, shorter chunk) as soon as they are simulated: what writes a trace while
/// the run goes on.
pub fn simulate_scheme_in_chunks(
    s: &Scenario,
    scheme: Scheme,
    targets: &[Vec<TargetPoint>],
    chunk: usize,
    mut each: impl FnMut(usize, &[Row]),
) -> SchemeRun {
    let mut sim = Simulator::new(s, scheme);
    let steps = targets.first().map_or(0, Vec::len);
    let mut rows: Vec<Vec<Row>> = targets.iter().map(|_| Vec::with_capacity(steps)).collect();
    let mut handed = 0;
    for k in 0..steps {
        let t_ns = sim.advance();
        for (j, (rows, target)) in rows.iter_mut().zip(targets).enumerate() {
            rows.push(Row { target: target[k], ..sim.row(t_ns, j) });
        }
        if k + 1 - handed >= chunk {
            rows.iter().enumerate().for_each(|(j, rows)| each(j, &rows[handed..]));
            handed = k + 1;
        }
    }
    if handed < steps {
        rows.iter().enumerate().for_each(|(j, rows)| each(j, &rows[handed..]));
    }
    let joints = rows
        .into_iter()
        .map(|rows| {
            let errors = ErrorSummary::of(rows.iter().map(|r| (r.exm(), r.exs())));
            JointRun { rows, errors }
        })
        .collect();
    SchemeRun { scheme, joints }
}

/// Every joint's target loop and every scheme of `schemes`.
pub fn simulate(s: &Scenario, schemes: &[Scheme]) -> Simulation {
    let targets = simulate_targets(s);
    let runs = schemes.iter().map(|&scheme| simulate_scheme(s, scheme, &targets)).collect();
    Simulation { targets, runs }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_target_cursor_reads_the_simulated_target() {
        let mut s = Scenario::paper();
        s.set_timing(0.5, 0.001).unwrap();
        let target = simulate_target(&s, 0);
        let mut cursor = TargetCursor::new(&s, 0);
        // Every third point, skipping as a trace of every third step does.
        for k in (0..target.len()).step_by(3) {
            assert_eq!(cursor.at(k as i64), Some(target[k]), "point {k}");
        }
        assert_eq!(cursor.at(1), None);
    }

    fn scenario(delay: &str, channel: &str) -> Scenario {
        let text = format!("[delay]\n{delay}\n[channel]\n{channel}\n");
        Scenario::from_toml(&text, "test.toml", std::path::Path::new("."), "test").unwrap()
    }

    #[test]
    fn one_solve_serves_both_directions_only_when_they_cannot_differ() {
        let sine = |seed: u64| {
            format!(
                "{{ kind = \"sine\", mean_s = 0.4, amplitude_s = 0.2, jitter = {{ bound_s = 0.001, seed = {seed} }} }}"
            )
        };
        let both = |m: &str, s: &str| format!("m2s = {m}\ns2m = {s}");
        assert!(mirrored(&scenario(&both(&sine(1), &sine(1)), "")));
        assert!(!mirrored(&scenario(&both(&sine(1), &sine(2)), "")), "jitter drawn apart");
        assert!(!mirrored(&scenario(&both(&sine(1), &sine(1)), "loss_m2s = { kind = \"bernoulli\", p = 0.1 }")));
        assert!(!mirrored(&scenario(&both(&sine(1), &sine(1)), "blackout_s2m = [[1.0, 2.0]]")));
        let departure = format!("convention = \"departure\"\n{}", both(&sine(1), &sine(1)));
        assert!(mirrored(&scenario(&departure, "")));
        let constant = "{ kind = \"constant\", delay_s = 0.4 }";
        assert!(!mirrored(&scenario(&both(&sine(1), constant), "")));
    }
}
