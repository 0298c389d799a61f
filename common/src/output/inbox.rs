//! The inbox a side writes: every message of its run it took in.

use super::{flag, Record};
use crate::align::SyncInfo;
use crate::gate::Verdict;
use crate::plant::PlantState;
use crate::sample::Sample;
use serde::{Deserialize, Serialize};

/// One message taken in: the step it was judged at, its receive time (ns since the
/// run's start), `kind` (`master` or `slave`: a sample from that side; `force`: an
/// external operator force, in `force`, with the sample's other fields zero and
/// `delay_in_ns` -1; `device`: a measured state of the side's external plant, its
/// stamp in run time, `x`, `v`, `force` the measured values, the sync fields zero) and
/// its content. The `sync_*` columns are the sample's
/// [`SyncInfo`] (`sync_z1..6` its `state`); `verdict` is the plausibility gate's
/// ([`Verdict::name`]: only `accepted` rows reach the node) and `clock_err_ns` the
/// receiver's clock offset bound it was judged with, so that replay re-runs the gate on
/// exactly the same inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InboxRow {
    pub step: i64,
    pub recv_ns: i64,
    pub kind: String,
    pub seq: u64,
    pub stamp_ns: i64,
    pub x: f64,
    pub v: f64,
    pub force: f64,
    pub delay_in_ns: i64,
    pub sync_epoch: u32,
    #[serde(with = "flag")]
    pub sync_safe: bool,
    #[serde(with = "flag")]
    pub sync_confirmed: bool,
    pub sync_proposal: u32,
    pub sync_resume_ns: i64,
    pub sync_z1: f64,
    pub sync_z2: f64,
    pub sync_z3: f64,
    pub sync_z4: f64,
    pub sync_z5: f64,
    pub sync_z6: f64,
    #[serde(with = "verdict")]
    pub verdict: Verdict,
    pub clock_err_ns: i64,
}

impl Record for InboxRow {
    const WHAT: &'static str = "inbox";
}

/// The kind of an external operator force's row.
pub const FORCE_KIND: &str = "force";
/// The kind of an external plant's measured state.
pub const DEVICE_KIND: &str = "device";

impl InboxRow {
    /// A received sample from side `kind`, with the gate's verdict on it.
    pub fn of_sample(step: i64, recv_ns: i64, kind: &str, s: &Sample, verdict: Verdict, clock_err_ns: i64) -> Self {
        let y = &s.sync;
        let [sync_z1, sync_z2, sync_z3, sync_z4, sync_z5, sync_z6] = y.state;
        Self {
            step,
            recv_ns,
            kind: kind.to_string(),
            seq: s.seq,
            stamp_ns: s.stamp_ns,
            x: s.x,
            v: s.v,
            force: s.force,
            delay_in_ns: s.delay_in_ns,
            sync_epoch: y.epoch,
            sync_safe: y.safe,
            sync_confirmed: y.confirmed,
            sync_proposal: y.proposal,
            sync_resume_ns: y.resume_ns,
            sync_z1,
            sync_z2,
            sync_z3,
            sync_z4,
            sync_z5,
            sync_z6,
            verdict,
            clock_err_ns,
        }
    }

    /// An external operator force (no stamp, no clock bound).
    pub fn of_force(step: i64, recv_ns: i64, seq: u64, force_n: f64, verdict: Verdict) -> Self {
        let none = Sample {
            run_id: 0,
            seq,
            stamp_ns: 0,
            x: 0.0,
            v: 0.0,
            force: force_n,
            delay_in_ns: -1,
            sync: SyncInfo::default(),
        };
        Self::of_sample(step, recv_ns, FORCE_KIND, &none, verdict, 0)
    }

    /// A measured state of the side's external plant (stamped in run time).
    pub fn of_plant_state(step: i64, recv_ns: i64, s: &PlantState) -> Self {
        let row = Sample {
            run_id: 0,
            seq: s.seq,
            stamp_ns: s.stamp_ns,
            x: s.x,
            v: s.v,
            force: s.force_n,
            delay_in_ns: -1,
            sync: SyncInfo::default(),
        };
        Self::of_sample(step, recv_ns, DEVICE_KIND, &row, Verdict::Accepted, 0)
    }

    pub fn is_plant_state(&self) -> bool {
        self.kind == DEVICE_KIND
    }

    /// The measured state of a [`DEVICE_KIND`] row.
    pub fn plant_state(&self) -> PlantState {
        PlantState { run_id: 0, seq: self.seq, stamp_ns: self.stamp_ns, x: self.x, v: self.v, force_n: self.force }
    }

    pub fn is_force(&self) -> bool {
        self.kind == FORCE_KIND
    }

    /// The sample as it came (the run's id is not recorded: `run_id`).
    pub fn sample(&self, run_id: u64) -> Sample {
        Sample {
            run_id,
            seq: self.seq,
            stamp_ns: self.stamp_ns,
            x: self.x,
            v: self.v,
            force: self.force,
            delay_in_ns: self.delay_in_ns,
            sync: SyncInfo {
                epoch: self.sync_epoch,
                safe: self.sync_safe,
                confirmed: self.sync_confirmed,
                proposal: self.sync_proposal,
                resume_ns: self.sync_resume_ns,
                state: [self.sync_z1, self.sync_z2, self.sync_z3, self.sync_z4, self.sync_z5, self.sync_z6],
            },
        }
    }
}

/// A verdict by its name.
mod verdict {
    use crate::gate::Verdict;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &Verdict, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(v.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Verdict, D::Error> {
        let name = <std::borrow::Cow<str>>::deserialize(d)?;
        Verdict::from_name(&name).ok_or_else(|| {
            let known: Vec<&str> = Verdict::ALL.iter().map(|v| v.name()).collect();
            serde::de::Error::custom(format!("unknown verdict `{name}` (known: {})", known.join(", ")))
        })
    }
}
