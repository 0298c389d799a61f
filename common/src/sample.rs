//! What a side sends every step: one type for the nodes and the wire.

use crate::align::SyncInfo;
use serde::{Deserialize, Serialize};
use smallvec::SmallVec;

/// The most joints a side may have.
pub const MAX_JOINTS: usize = 16;

/// One value per joint, in joint order: inline for one joint, on the heap for more.
pub type PerJoint<T> = SmallVec<[T; 1]>;

/// One joint's part of a sample: `(x, v, force)` are `(xm, vm, Fhext)` from the master
/// and `(xs, vs, Fe)` from the slave; `words` the joint's law's six words
/// ([`crate::law::Law::sent_words`]), or with a re-alignment proposal open at the
/// master, the state the joint's copies restart from ([`crate::align`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct JointSample {
    pub x: f64,
    pub v: f64,
    pub force: f64,
    pub words: [f64; 6],
}

/// One side's sample of all its joints, taken at `stamp_ns` on the common clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// The run it belongs to: a node leaves it zero, the shell that sends it sets it.
    pub run_id: u64,
    pub seq: u64,
    /// Time on the common clock at which the values were taken.
    pub stamp_ns: i64,
    /// The sender's measured incoming delay at the stamp, `-1` before it has received
    /// anything (any negative value reads as none: [`Sample::delay_in`]).
    pub delay_in_ns: i64,
    /// The sender's alignment state.
    pub sync: SyncInfo,
    /// Every joint, in joint order: as many as the scenario's `joints`.
    pub joints: PerJoint<JointSample>,
}

impl Sample {
    /// The sender's measured incoming delay, `None` before it had received anything.
    #[inline]
    pub fn delay_in(&self) -> Option<i64> {
        (self.delay_in_ns >= 0).then_some(self.delay_in_ns)
    }

    /// The first joint: the whole sample of a one-joint side.
    #[inline]
    pub fn first(&self) -> &JointSample {
        &self.joints[0]
    }

    /// The six words of every joint, in joint order.
    pub fn words(&self) -> PerJoint<[f64; 6]> {
        self.joints.iter().map(|j| j.words).collect()
    }
}
