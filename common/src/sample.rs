//! What a side sends every step, as the nodes see it (the wire adds the run's id,
//! [`crate::wire::WireSample`]).

use crate::align::SyncInfo;

/// One side's sample: `(x, v, force)` are `(xm, vm, Fhext)` from the master and
/// `(xs, vs, Fe)` from the slave, taken at `stamp_ns` on the common clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub seq: u64,
    /// Time on the common clock at which the values were taken.
    pub stamp_ns: i64,
    pub x: f64,
    pub v: f64,
    pub force: f64,
    /// The sender's measured incoming delay at the stamp (`None` before it has received
    /// anything).
    pub delay_in_ns: Option<i64>,
    /// The sender's alignment state and its scheme's words ([`crate::law::Law::words`]).
    pub sync: SyncInfo,
}
