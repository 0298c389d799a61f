//! One side node of any registered scheme as the real-time shell and the replayer hold
//! it: it stamps the run's id on what it sends.

use crate::node::{Node, NodeSetup, Telemetry};
use crate::role::Role;
use crate::sample::Sample;
use crate::scheme::Scheme;

/// A master or slave node of any registered scheme, stepped with the samples of the run.
#[derive(Debug)]
pub struct Side {
    node: Box<dyn Node>,
}

impl Side {
    /// The node of `scheme` of side `role` built from `setup`.
    pub fn new(scheme: Scheme, role: Role, setup: NodeSetup) -> Self {
        Self { node: scheme.node(role, setup, None) }
    }

    /// The node restarted mid-run, each joint's plant at rest at its `x` (see
    /// [`crate::node::MasterNode::rejoin`]).
    pub fn rejoin(scheme: Scheme, role: Role, setup: NodeSetup, x: &[f64]) -> Self {
        Self { node: scheme.node(role, setup, Some(x)) }
    }

    /// Steps with the other side's samples that have arrived; returns this side's sample
    /// of run `run_id`.
    pub fn step(&mut self, run_id: u64, t_ns: i64, arrived: &[Sample]) -> Sample {
        Sample { run_id, ..self.node.step(t_ns, arrived) }
    }

    /// Sets the operator's external force on each joint (master only; ignored on the
    /// slave).
    pub fn set_external_force(&mut self, force_n: &[f64]) {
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

    /// Every joint's values of the last step ([`Node::telemetry`]).
    pub fn telemetry(&self) -> &[Telemetry] {
        self.node.telemetry()
    }
}
