//! ROS 2 over Zenoh as rmw_zenoh (Jazzy) lays it out, sans IO: the messages a ROS 2
//! robot's side exchanges (`sensor_msgs/msg/JointState` in,
//! `std_msgs/msg/Float64MultiArray` to a ros2_control forward effort controller out,
//! and for watching a run `sensor_msgs/msg/JointState` and
//! `geometry_msgs/msg/WrenchStamped`), their CDR payloads (the `cdr` crate: little
//! endian, with the 4-byte encapsulation header), the key expression of each topic, the
//! attachment every message carries (sequence number, source timestamp, publisher GID)
//! and the liveliness tokens that make a node, its publishers and its subscriptions
//! visible to ROS 2 tools. rmw_zenoh's design document (docs/design.md of
//! ros2/rmw_zenoh) is the reference; the book's wire reference has the byte layouts.

use crate::plant::{JointMeasurement, PlantState};
use serde::{Deserialize, Serialize};

/// A ROS 2 message type as rmw_zenoh names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosType {
    /// The ROS name, `package/msg/Type`.
    pub name: &'static str,
    /// The DDS name in the key expressions, `package::msg::dds_::Type_`.
    pub dds: &'static str,
    /// The REP-2016 type hash of its description (Jazzy).
    pub hash: &'static str,
}

pub const JOINT_STATE: RosType = RosType {
    name: "sensor_msgs/msg/JointState",
    dds: "sensor_msgs::msg::dds_::JointState_",
    hash: "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
};

pub const FLOAT64_MULTI_ARRAY: RosType = RosType {
    name: "std_msgs/msg/Float64MultiArray",
    dds: "std_msgs::msg::dds_::Float64MultiArray_",
    hash: "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f",
};

pub const WRENCH_STAMPED: RosType = RosType {
    name: "geometry_msgs/msg/WrenchStamped",
    dds: "geometry_msgs::msg::dds_::WrenchStamped_",
    hash: "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// Unix time in ns (negative times are refused, as ROS does).
    pub fn from_unix_ns(ns: i64) -> Self {
        let ns = ns.max(0);
        Self { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
    }

    pub fn unix_ns(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    pub label: String,
    pub size: u32,
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    pub dim: Vec<MultiArrayDimension>,
    pub data_offset: u32,
}

/// `std_msgs/msg/Float64MultiArray`: what a ros2_control forward command controller
/// takes, one value per joint it commands.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64MultiArray {
    pub layout: MultiArrayLayout,
    pub data: Vec<f64>,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Wrench`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    pub force: Vector3,
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    pub header: Header,
    pub wrench: Wrench,
}

/// The CDR payload of `msg`, as rmw_zenoh puts it in a Zenoh sample.
pub fn to_cdr<T: Serialize>(msg: &T) -> Vec<u8> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).expect("these messages always serialise")
}

/// The message in a CDR payload.
pub fn from_cdr<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, CdrError> {
    cdr::deserialize(bytes).map_err(CdrError)
}

/// A CDR payload that does not hold the message expected.
#[derive(Debug, thiserror::Error)]
#[error("not the CDR message expected: {0}")]
pub struct CdrError(cdr::Error);

/// One joint of a JointState, as an external plant's measured state: its position,
/// velocity and effort (the measured force), stamped with the header's time (Unix ns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointReading {
    pub stamp_ns: i64,
    pub position: f64,
    pub velocity: f64,
    pub effort: f64,
}

/// Why a JointState is not used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum JointError {
    #[error("no joint `{0}`")]
    NoJoint(String),
    #[error("joint `{0}` has no position, velocity and effort")]
    Incomplete(String),
    #[error("joint `{0}`: a non-finite value")]
    NonFinite(String),
}

impl JointState {
    /// The reading of `joint`.
    pub fn reading(&self, joint: &str) -> Result<JointReading, JointError> {
        let i = self.name.iter().position(|n| n == joint).ok_or_else(|| JointError::NoJoint(joint.into()))?;
        let at = |v: &[f64]| v.get(i).copied();
        let (Some(position), Some(velocity), Some(effort)) = (at(&self.position), at(&self.velocity), at(&self.effort))
        else {
            return Err(JointError::Incomplete(joint.into()));
        };
        if !(position.is_finite() && velocity.is_finite() && effort.is_finite()) {
            return Err(JointError::NonFinite(joint.into()));
        }
        Ok(JointReading { stamp_ns: self.header.stamp.unix_ns(), position, velocity, effort })
    }

    /// The plant's state of the joints `names`, in that order (the entries may come in
    /// any order, with other joints among them), stamped by the header: the first joint
    /// missing, incomplete or non-finite refuses the whole message.
    pub fn plant_state(&self, names: &[String]) -> Result<PlantState, JointError> {
        let joints = names
            .iter()
            .map(|n| self.reading(n).map(|r| JointMeasurement { x: r.position, v: r.velocity, force_n: r.effort }))
            .collect::<Result<_, _>>()?;
        Ok(PlantState { run_id: 0, seq: 0, stamp_ns: self.header.stamp.unix_ns(), joints })
    }
}

/// The key expression of a topic: `<domain_id>/<fully qualified name without the
/// leading slash>/<DDS type name>/<type hash>`.
pub fn topic_key(domain_id: u32, topic: &str, ty: &RosType) -> String {
    format!("{domain_id}/{}/{}/{}", topic.trim_start_matches('/'), ty.dds, ty.hash)
}

/// A name with each `/` replaced by `%` (rmw_zenoh's mangling); `%` alone when empty.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// The QoS this side declares (reliable, volatile, keep last 10, rmw_zenoh's compact
/// form as in the design document's examples).
pub const QOS_KEEP_LAST_10: &str = "::,10:,:,:,,";

/// What a liveliness token declares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    Node,
    Publisher,
    Subscription,
}

impl EntityKind {
    fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        }
    }
}

/// A ROS 2 node of one Zenoh session (no enclave, the root namespace).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosNode {
    pub domain_id: u32,
    /// The Zenoh session id, as its string.
    pub session_id: String,
    pub node_id: u32,
    pub name: String,
}

impl RosNode {
    /// `@ros2_lv/<domain>/<session>/<node_id>/<node_id>/NN/%/%/<node>`.
    pub fn token(&self) -> String {
        let id = self.node_id;
        format!("@ros2_lv/{}/{}/{id}/{id}/NN/%/%/{}", self.domain_id, self.session_id, self.name)
    }

    /// `@ros2_lv/<domain>/<session>/<node_id>/<entity_id>/<MP|MS>/%/%/<node>/<mangled
    /// topic>/<DDS type>/<hash>/<qos>`, `qos` in rmw_zenoh's compact form (this side
    /// declares [`QOS_KEEP_LAST_10`]).
    pub fn entity_token(&self, entity_id: u32, kind: EntityKind, topic: &str, ty: &RosType, qos: &str) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{entity_id}/{}/%/%/{}/{}/{}/{}/{qos}",
            self.domain_id,
            self.session_id,
            self.node_id,
            kind.code(),
            self.name,
            mangle(topic),
            ty.dds,
            ty.hash
        )
    }

    /// A publisher's GID: 16 bytes, from FNV-1a of the session id and the entity id.
    pub fn gid(&self, entity_id: u32) -> [u8; 16] {
        let id = entity_id.to_le_bytes();
        let a = crate::scenario::fnv1a([self.session_id.as_bytes(), &id, b"a"]);
        let b = crate::scenario::fnv1a([self.session_id.as_bytes(), &id, b"b"]);
        let mut gid = [0u8; 16];
        gid[..8].copy_from_slice(&a.to_le_bytes());
        gid[8..].copy_from_slice(&b.to_le_bytes());
        gid
    }
}

/// The attachment of every rmw_zenoh message: the sequence number and the source
/// timestamp (ns since the Unix epoch), each an `i64` little endian, then the GID's
/// length (one byte, 16) and the 16 bytes of the publisher's GID: 33 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    pub sequence: i64,
    pub source_timestamp_ns: i64,
    pub gid: [u8; 16],
}

impl Attachment {
    pub const BYTES: usize = 33;

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(Self::BYTES);
        out.extend(self.sequence.to_le_bytes());
        out.extend(self.source_timestamp_ns.to_le_bytes());
        out.push(16);
        out.extend(self.gid);
        out
    }

    /// The attachment in `b`: exactly [`Attachment::BYTES`] bytes, with a GID length of 16.
    pub fn from_bytes(b: &[u8]) -> Result<Self, AttachmentError> {
        if b.len() != Self::BYTES {
            return Err(AttachmentError::Length(b.len()));
        }
        if b[16] != 16 {
            return Err(AttachmentError::GidLength(b[16]));
        }
        let word = |i: usize| i64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
        Ok(Self { sequence: word(0), source_timestamp_ns: word(8), gid: b[17..].try_into().expect("16 bytes") })
    }
}

/// Bytes that are not an rmw_zenoh attachment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum AttachmentError {
    #[error("an attachment of {0} bytes (want {want})", want = Attachment::BYTES)]
    Length(usize),
    #[error("an attachment whose GID length is {0} (want 16)")]
    GidLength(u8),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_joint_is_read_by_name_and_incomplete_or_non_finite_ones_refused() {
        let js = JointState {
            header: Header { stamp: Time { sec: 2, nanosec: 5 }, frame_id: String::new() },
            name: vec!["a".into(), "joint1".into()],
            position: vec![0.0, 1.0],
            velocity: vec![0.0, 2.0],
            effort: vec![0.0, 3.0],
        };
        let r = js.reading("joint1").unwrap();
        assert_eq!((r.stamp_ns, r.position, r.velocity, r.effort), (2_000_000_005, 1.0, 2.0, 3.0));
        assert_eq!(js.reading("b"), Err(JointError::NoJoint("b".into())));
        let short = JointState { effort: vec![0.0], ..js.clone() };
        assert_eq!(short.reading("joint1"), Err(JointError::Incomplete("joint1".into())));
        let nan = JointState { velocity: vec![0.0, f64::NAN], ..js.clone() };
        assert_eq!(nan.reading("joint1"), Err(JointError::NonFinite("joint1".into())));
        // Several joints in the order asked for, whatever the message's; one missing or
        // non-finite refuses all.
        let names = |n: &[&str]| n.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let state = js.plant_state(&names(&["joint1", "a"])).unwrap();
        let m = |x, v, force_n| JointMeasurement { x, v, force_n };
        assert_eq!(state.stamp_ns, 2_000_000_005);
        assert_eq!(state.joints.as_slice(), &[m(1.0, 2.0, 3.0), m(0.0, 0.0, 0.0)]);
        assert_eq!(js.plant_state(&names(&["joint1", "b"])), Err(JointError::NoJoint("b".into())));
        assert_eq!(nan.plant_state(&names(&["a", "joint1"])), Err(JointError::NonFinite("joint1".into())));
    }

    #[test]
    fn messages_round_trip_through_cdr() {
        let m = Float64MultiArray { data: vec![1.5, -2.0], ..Default::default() };
        assert_eq!(from_cdr::<Float64MultiArray>(&to_cdr(&m)).unwrap(), m);
        assert!(from_cdr::<JointState>(&[0, 1, 0, 0, 9]).is_err());
        let t = Time::from_unix_ns(1_700_000_000_123_456_789);
        assert_eq!((t.sec, t.nanosec, t.unix_ns()), (1_700_000_000, 123_456_789, 1_700_000_000_123_456_789));
    }

    #[test]
    fn attachments_are_33_bytes_and_checked() {
        let a = Attachment { sequence: 1, source_timestamp_ns: -2, gid: [7; 16] };
        let b = a.to_bytes();
        assert_eq!(b.len(), 33);
        assert_eq!(Attachment::from_bytes(&b), Ok(a));
        assert_eq!(Attachment::from_bytes(&b[..32]), Err(AttachmentError::Length(32)));
        let mut bad = b.clone();
        bad[16] = 15;
        assert_eq!(Attachment::from_bytes(&bad), Err(AttachmentError::GidLength(15)));
    }
}
