//! What a side sends every step: one type for the nodes and the wire.

use crate::align::SyncInfo;
use serde::{Deserialize, Serialize};

/// One side's sample: `(x, v, force)` are `(xm, vm, Fhext)` from the master and
/// `(xs, vs, Fe)` from the slave, taken at `stamp_ns` on the common clock.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// The run it belongs to: a node leaves it zero, the shell that sends it sets it.
    pub run_id: u64,
    pub seq: u64,
    /// Time on the common clock at which the values were taken.
    pub stamp_ns: i64,
    pub x: f64,
    pub v: f64,
    pub force: f64,
    /// The sender's measured incoming delay at the stamp, `-1` before it has received
    /// anything (any negative value reads as none: [`Sample::delay_in`]).
    pub delay_in_ns: i64,
    /// The sender's alignment state and its scheme's words ([`crate::law::Law::words`]).
    pub sync: SyncInfo,
}

impl Sample {
    /// The sender's measured incoming delay, `None` before it had received anything.
    #[inline]
    pub fn delay_in(&self) -> Option<i64> {
        (self.delay_in_ns >= 0).then_some(self.delay_in_ns)
    }
}
