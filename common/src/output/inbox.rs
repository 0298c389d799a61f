//! The inbox a side writes: every message of its run it took in.

use super::{flag, Record};
use crate::align::SyncInfo;
use crate::gate::Verdict;
use crate::plant::{JointMeasurement, PlantState};
use crate::sample::{JointSample, Sample};
use serde::{Deserialize, Serialize};

/// One message taken in: the step it was judged at, its receive time (ns since the
/// run's start), `kind` (`master` or `slave`: a sample from that side; `force`: an
/// external operator force, in `force`, with the sample's other fields zero and
/// `delay_in_ns` -1; `device`: a measured state of the side's external plant, its
/// stamp in run time, `x`, `v`, `force` the measured values, the sync fields zero) and
/// its content. The `sync_*` columns are the sample's
/// [`SyncInfo`] (`sync_z1..6` the joint's words); `verdict` is the plausibility gate's
/// ([`Verdict::name`]: only `accepted` rows reach the node) and `clock_err_ns` the
/// receiver's clock offset bound it was judged with, so that replay re-runs the gate on
/// exactly the same inputs. A sample of `J` joints is `J` rows in a row, alike but for
/// `joint` (0 to `J - 1`) and the joint's `x`, `v`, `force` and `sync_z1..6`.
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
    pub joint: u32,
}

impl Record for InboxRow {
    const WHAT: &'static str = "inbox";
    /// 2: `joint` added (a file of version 1 has one joint).
    const VERSION: u32 = 2;
    const ADDED_COLUMNS_DEFAULT: &'static [&'static [&'static str]] = &[&["0"]];
}

/// The kind of an external operator force's row.
pub const FORCE_KIND: &str = "force";
/// The kind of an external plant's measured state.
pub const DEVICE_KIND: &str = "device";

impl InboxRow {
    /// A received sample from side `kind`, with the gate's verdict on it: a row per
    /// joint.
    pub fn of_sample<'a>(
        step: i64,
        recv_ns: i64,
        kind: &str,
        s: &'a Sample,
        verdict: Verdict,
        clock_err_ns: i64,
    ) -> impl Iterator<Item = Self> + 'a {
        let kind = kind.to_string();
        s.joints
            .iter()
            .enumerate()
            .map(move |(j, q)| Self::of_joint(step, recv_ns, kind.clone(), s, j as u32, q, verdict, clock_err_ns))
    }

    #[allow(clippy::too_many_arguments)]
    fn of_joint(
        step: i64,
        recv_ns: i64,
        kind: String,
        s: &Sample,
        joint: u32,
        q: &JointSample,
        verdict: Verdict,
        clock_err_ns: i64,
    ) -> Self {
        let y = &s.sync;
        let [sync_z1, sync_z2, sync_z3, sync_z4, sync_z5, sync_z6] = q.words;
        Self {
            step,
            recv_ns,
            kind,
            seq: s.seq,
            stamp_ns: s.stamp_ns,
            x: q.x,
            v: q.v,
            force: q.force,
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
            joint,
        }
    }

    /// A row of joint `joint`'s value without a sample: `seq`, `stamp_ns`, `(x, v, force)`.
    fn of_value(step: i64, recv_ns: i64, kind: &str, seq: u64, stamp_ns: i64, joint: u32, values: [f64; 3]) -> Self {
        let [x, v, force] = values;
        let none =
            Sample { run_id: 0, seq, stamp_ns, delay_in_ns: -1, sync: SyncInfo::default(), joints: Default::default() };
        let q = JointSample { x, v, force, words: [0.0; 6] };
        Self::of_joint(step, recv_ns, kind.to_string(), &none, joint, &q, Verdict::Accepted, 0)
    }

    /// An external operator force (no stamp, no clock bound): a row per joint.
    pub fn of_force<'a>(
        step: i64,
        recv_ns: i64,
        seq: u64,
        force_n: &'a [f64],
        verdict: Verdict,
    ) -> impl Iterator<Item = Self> + 'a {
        force_n.iter().enumerate().map(move |(j, &f)| Self {
            verdict,
            ..Self::of_value(step, recv_ns, FORCE_KIND, seq, 0, j as u32, [0.0, 0.0, f])
        })
    }

    /// A measured state of the side's external plant (stamped in run time): a row per
    /// joint.
    pub fn of_plant_state<'a>(step: i64, recv_ns: i64, s: &'a PlantState) -> impl Iterator<Item = Self> + 'a {
        s.joints.iter().enumerate().map(move |(j, m)| {
            Self::of_value(step, recv_ns, DEVICE_KIND, s.seq, s.stamp_ns, j as u32, [m.x, m.v, m.force_n])
        })
    }

    pub fn is_plant_state(&self) -> bool {
        self.kind == DEVICE_KIND
    }

    /// The measured state of `rows`, a [`DEVICE_KIND`] message's rows (one per joint, in
    /// joint order).
    pub fn plant_state(rows: &[InboxRow]) -> PlantState {
        let joints = rows.iter().map(|r| JointMeasurement { x: r.x, v: r.v, force_n: r.force }).collect();
        PlantState { run_id: 0, seq: rows[0].seq, stamp_ns: rows[0].stamp_ns, joints }
    }

    pub fn is_force(&self) -> bool {
        self.kind == FORCE_KIND
    }

    /// The forces of `rows`, an external operator force's rows (one per joint, in joint
    /// order).
    pub fn forces(rows: &[InboxRow]) -> Vec<f64> {
        rows.iter().map(|r| r.force).collect()
    }

    /// The joint of this row as it came.
    fn joint_sample(&self) -> JointSample {
        let words = [self.sync_z1, self.sync_z2, self.sync_z3, self.sync_z4, self.sync_z5, self.sync_z6];
        JointSample { x: self.x, v: self.v, force: self.force, words }
    }

    /// The sample of `rows`, a message's rows (one per joint, in joint order), as it
    /// came (the run's id is not recorded: `run_id`).
    pub fn sample(rows: &[InboxRow], run_id: u64) -> Sample {
        let first = &rows[0];
        Sample {
            run_id,
            seq: first.seq,
            stamp_ns: first.stamp_ns,
            delay_in_ns: first.delay_in_ns,
            sync: SyncInfo {
                epoch: first.sync_epoch,
                safe: first.sync_safe,
                confirmed: first.sync_confirmed,
                proposal: first.sync_proposal,
                resume_ns: first.sync_resume_ns,
            },
            joints: rows.iter().map(InboxRow::joint_sample).collect(),
        }
    }

    /// Whether `next` is a further joint of the message this row begins or continues.
    pub fn continued_by(&self, next: &InboxRow) -> bool {
        next.joint == self.joint + 1
            && (next.step, next.recv_ns, next.seq, &next.kind) == (self.step, self.recv_ns, self.seq, &self.kind)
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
