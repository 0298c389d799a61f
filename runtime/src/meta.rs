//! What a side writes to meta.json at the end of its run, and how: the file's blocks
//! are reserved at the start, so that a disk that fills up during the run still gets
//! the account of what was lost. Also the `main` of `master` and `slave`.

use anyhow::Context;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What a side writes to meta.json at the end, and what its readers read back (a NaN
/// is written as `null` and read back as NaN).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Meta {
    pub role: String,
    pub scheme: String,
    pub run: String,
    pub run_id: u64,
    pub start_unix_ns: i64,
    pub step_ns: i64,
    pub steps_planned: i64,
    pub steps_run: i64,
    pub completed: bool,
    pub received: u64,
    pub dropped_undecodable: u64,
    pub dropped_other_run: u64,
    pub dropped_wrong_kind: u64,
    /// Whether the side ran with an authentication key (`--auth-key`): every message it
    /// sent carried a code, and it read only messages with a valid one.
    #[serde(default)]
    pub authenticated: bool,
    /// With a key: the peer's samples without a valid code (no attachment, another key,
    /// another direction or run, altered bytes), dropped before they were decoded; none
    /// reaches the gate, the inbox or the node.
    #[serde(default)]
    pub dropped_unauthenticated: u64,
    /// With a key: control and clock messages without a valid code, ignored.
    #[serde(default)]
    pub ignored_unauthenticated: u64,
    /// The plausibility gate (`common::gate`): beyond the sender's physical limits
    /// (`[limits]`), and an external operator force beyond the master's force limit.
    pub dropped_implausible: u64,
    /// The gate: inconsistent with the previous accepted sample (a jump in position or
    /// velocity that the acceleration limit rules out).
    pub dropped_jump: u64,
    /// The gate: stamped ahead of the receiver's clock by more than its offset bound
    /// plus `[limits] stamp_margin_s`, before the start, or older than the history
    /// horizon (the delay bound plus 0.25 s).
    pub dropped_bad_stamp: u64,
    /// Not fresher than the freshest sample already taken: late, duplicated, reordered.
    pub dropped_stale: u64,
    /// How often the gate declared a peer fault (`[limits] fault_after` implausible
    /// samples in a row: safe mode, reason "forgery", until as many genuine ones in a row).
    pub peer_faults: u64,
    /// How often the side entered safe mode, and how many steps it spent there.
    pub safe_entries: u64,
    pub safe_steps: u64,
    /// How often the predictor copies were re-aligned, and their final epoch.
    pub realignments: u64,
    pub epoch: u32,
    /// Set when this process joined the run already going (after a crash): the run
    /// time of its first step.
    pub rejoined_at_s: Option<f64>,
    /// Announcements of joining peers answered during the run: a peer's handshake
    /// overlapping our start, or a restarted peer (a few each).
    pub hellos_answered: u64,
    pub overruns: u64,
    /// Whether the loop thread ran in real-time mode (`--rt`: it entered SCHED_FIFO, the
    /// process's memory locked).
    #[serde(default)]
    pub rt: bool,
    /// The loop's lateness (step start minus deadline, on the monotonic clock), s.
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub lateness_p50_s: f64,
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub lateness_p99_s: f64,
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub lateness_max_s: f64,
    /// Safe-mode time by reason, and its episodes.
    pub safe_mode: crate::health::SafeLog,
    /// Where the run's length came from: "own" (the master), "master" (a follower).
    pub length_from: String,
    /// Every `trace_every`-th step is in trace.csv (and each stretch's first and last).
    #[serde(default = "every_step")]
    pub trace_every: u64,
    /// What the recorders wrote and lost (disk full, I/O error, writer behind).
    pub recording: Recording,
    /// Wall-clock steps injected with `--wall-step` (s), and the wall clock minus this
    /// process's monotonic clock at the end (s): steps and slews the loop did not follow.
    pub wall_clock_steps_s: Vec<f64>,
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub wall_minus_monotonic_s: f64,
    /// CPU time (user + system) of the whole process, and the loop's wall time.
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub cpu_s: f64,
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub wall_s: f64,
    /// The final clock offset estimate (this clock minus the master's; 0 on the master),
    /// its error bound, and the clock exchanges (on the master: requests answered).
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub clock_offset_s: f64,
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub clock_offset_err_s: f64,
    pub clock_exchanges: u64,
    /// An external plant's account (`runtime::side::plant::PlantMeta`); absent for a
    /// simulated plant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<crate::side::plant::PlantMeta>,
    /// Why the side ended before its run did (one line: the handshake timed out and who
    /// did not answer, a peer's parameters differ, the session could not open...);
    /// absent when the side ran to the end or was stopped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
}

impl Meta {
    /// The account of a side that ended before or during its run with `failure`: who it
    /// is, that it did not complete, and why; every figure it could not measure is NaN.
    pub fn ended_early(role: &str, scheme: &str, run: &str, run_id: u64, failure: &str) -> Self {
        Self {
            role: role.to_string(),
            scheme: scheme.to_string(),
            run: run.to_string(),
            run_id,
            lateness_p50_s: f64::NAN,
            lateness_p99_s: f64::NAN,
            lateness_max_s: f64::NAN,
            wall_minus_monotonic_s: f64::NAN,
            cpu_s: f64::NAN,
            wall_s: f64::NAN,
            clock_offset_s: f64::NAN,
            clock_offset_err_s: f64::NAN,
            trace_every: 1,
            failure: Some(failure.to_string()),
            ..Self::default()
        }
    }
}

/// `trace_every` of a run from before the flag existed.
fn every_step() -> u64 {
    1
}

/// What the trace and inbox recorders wrote and lost (rows and bytes of the CSV files;
/// all zero for one not written, `--trace mcap`), and the MCAP file's (`None` without one).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Recording {
    pub trace: crate::record::RecordStats,
    pub inbox: crate::record::RecordStats,
    #[serde(default)]
    pub mcap: Option<crate::record::RecordStats>,
    /// The MCAP pieces this process wrote, in order (`trace.mcap`, `trace.2.mcap`, ...).
    #[serde(default)]
    pub mcap_pieces: Vec<String>,
}

/// Room kept for meta.json from the start, so that it can be written at the end even
/// when the disk filled up during the run.
pub const META_RESERVE_BYTES: usize = 64 * 1024;

/// Reserves `path`'s blocks (a file of spaces) so that [`write_reserved`] needs none.
pub(crate) fn reserve(path: &Path) -> anyhow::Result<()> {
    std::fs::write(path, vec![b' '; META_RESERVE_BYTES]).with_context(|| format!("cannot create {}", path.display()))
}

/// Writes `text` over the reserved file and cuts it to length.
pub(crate) fn write_reserved(path: &Path, text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    f.write_all(text.as_bytes())
        .and_then(|()| f.set_len(text.len() as u64))
        .and_then(|()| f.sync_all())
        .with_context(|| format!("cannot write {}", path.display()))
}
