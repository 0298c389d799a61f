//! Both sides of one scheme stepped together in one process: the simulator's [`Pair`].

use super::rk4::{rk4_pair, Alone, Give, Leg, StageRates, Take};
use super::{master, slave, MasterNode, Node, SlaveNode};
use crate::law::{SideLaw, Twinned};
use crate::sample::{PerJoint, Sample};
use std::cell::Cell;

/// Both sides of one scheme in one process, as the simulator steps them: the same steps
/// as each side's [`Node::step`] (bit for bit), with the two RK4 integrations
/// interleaved ([`rk4_pair`]). The sides share nothing within a step; what one sends
/// reaches the other through the caller's channel.
pub trait Pair: std::fmt::Debug + Send {
    fn master(&self) -> &dyn Node;
    fn slave(&self) -> &dyn Node;
    /// [`Node::set_peer_fault`] of each side.
    fn set_peer_faults(&mut self, master_fault: bool, slave_fault: bool);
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

    fn set_peer_faults(&mut self, master_fault: bool, slave_fault: bool) {
        self.master.set_peer_fault(master_fault);
        self.slave.set_peer_fault(slave_fault);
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
        let (m, s) = (&master.core.setup.joints, &slave.core.setup.joints);
        let same_models = m.iter().map(|j| &j.models).eq(s.iter().map(|j| &j.models));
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

    fn set_peer_faults(&mut self, master_fault: bool, slave_fault: bool) {
        self.pair.set_peer_faults(master_fault, slave_fault);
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
            let parts: PerJoint<Cell<Option<M::Part>>> = (0..p.master.joints()).map(|_| Cell::new(None)).collect();
            p.step_with(t_ns, (bm, bs), Give(&parts), Take(&parts))
        } else {
            p.step_with(t_ns, (bm, bs), Alone, Alone)
        }
    }
}
