//! One side node of any registered scheme, driven with wire samples: what the real-time
//! shell and the replayer hold.

use crate::node::{Node, NodeSetup, Telemetry};
use crate::sample::Sample;
use crate::scheme::Scheme;
use crate::wire::WireSample;

/// A master or slave node of any registered scheme, taking and giving [`WireSample`]s.
#[derive(Debug)]
pub struct Side {
    node: Box<dyn Node>,
    arrived: Vec<Sample>,
}

impl Side {
    /// The node of `scheme` of the master (`master`) or the slave built from `setup`.
    pub fn new(scheme: Scheme, master: bool, setup: NodeSetup) -> Self {
        Self { node: scheme.node(master, setup, None), arrived: Vec::new() }
    }

    /// The node restarted mid-run, its plant at rest at `x` (see
    /// [`crate::node::MasterNode::rejoin`]).
    pub fn rejoin(scheme: Scheme, master: bool, setup: NodeSetup, x: f64) -> Self {
        Self { node: scheme.node(master, setup, Some(x)), arrived: Vec::new() }
    }

    /// Steps with the other side's samples that have arrived; returns this side's sample.
    pub fn step(&mut self, run_id: u64, t_ns: i64, arrived: &[WireSample]) -> WireSample {
        self.arrived.clear();
        self.arrived.extend(arrived.iter().map(WireSample::sample));
        WireSample::new(run_id, &self.node.step(t_ns, &self.arrived))
    }

    /// Sets the operator's external force (master only; ignored on the slave).
    pub fn set_external_force(&mut self, force_n: f64) {
        self.node.set_external_force(force_n);
    }

    /// A measured state of this side's external plant, stamped in run time (see
    /// [`Node::set_plant_state`]).
    pub fn set_plant_state(&mut self, state: crate::plant::PlantState) {
        self.node.set_plant_state(state);
    }

    /// See [`Node::set_peer_fault`].
    pub fn set_peer_fault(&mut self, fault: bool) {
        self.node.set_peer_fault(fault);
    }

    pub fn telemetry(&self) -> &Telemetry {
        self.node.telemetry()
    }
}
