//! The channel emulator's record of what it released (`releases.csv` in its folder):
//! one row per sample published, with the release the delay profile scheduled and how
//! late the emulator was.

use super::Record;
use serde::{Deserialize, Serialize};

/// One sample released: `t_s` the actual release in run time (s, the master's clock;
/// the MCAP log time), `run` the run's name, `direction` `m2s` or `s2m`, `seq` and
/// `stamp_ns` the sample's, `release_ns` the scheduled release (run time, ns: the
/// profile read as the scenario's convention says, plus jitter) and `error_ns` actual
/// minus scheduled.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReleaseRow {
    pub t_s: f64,
    pub run: String,
    pub direction: String,
    pub seq: u64,
    pub stamp_ns: i64,
    pub release_ns: i64,
    pub error_ns: i64,
}

impl Record for ReleaseRow {
    const WHAT: &'static str = "emulator releases";
}
