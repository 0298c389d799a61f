//! ROS 2 through rmw_zenoh's keys (issue 12). The CDR payloads of `common::ros2` against
//! an independent encoder (the bytes of `tests/fixtures/ros2/cdr.json`, made with the
//! pure-Python `rosbags` by the script beside it), its type hashes against the same
//! file, and its key expressions, liveliness tokens and attachment against the
//! examples and the layout of rmw_zenoh's design document (docs/design.md of
//! ros2/rmw_zenoh). No Python is needed here: the fixture is committed.

use common::ros2::*;

fn fixture() -> serde_json::Value {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/ros2/cdr.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn entry<'a>(f: &'a serde_json::Value, key: &str) -> (&'a str, &'a str, &'a str) {
    let e = &f[key];
    (e["type"].as_str().unwrap(), e["hash"].as_str().unwrap(), e["cdr_hex"].as_str().unwrap())
}

fn header(sec: i32, nanosec: u32, frame_id: &str) -> Header {
    Header { stamp: Time { sec, nanosec }, frame_id: frame_id.into() }
}

#[test]
fn cdr_payloads_are_byte_for_byte_those_of_an_independent_encoder() {
    let f = fixture();
    let js = JointState {
        header: header(1_700_000_000, 123_456_789, ""),
        name: vec!["joint1".into()],
        position: vec![0.25],
        velocity: vec![-0.5],
        effort: vec![1.5],
    };
    let two = JointState {
        header: header(5, 6, "base"),
        name: vec!["wrist".into(), "joint1".into()],
        position: vec![9.0, -0.125],
        velocity: vec![9.0, 2.0],
        effort: vec![9.0, -3.0],
    };
    let command = Float64MultiArray { layout: MultiArrayLayout::default(), data: vec![-2.75] };
    let wrench = WrenchStamped {
        header: header(1, 2, "master"),
        wrench: Wrench { force: Vector3 { x: 0.5, y: 0.0, z: 0.0 }, torque: Vector3 { x: 0.0, y: 0.0, z: -1.25 } },
    };
    let cases: [(&str, Vec<u8>, &RosType); 4] = [
        ("joint_state", to_cdr(&js), &JOINT_STATE),
        ("joint_state_two", to_cdr(&two), &JOINT_STATE),
        ("float64_multi_array", to_cdr(&command), &FLOAT64_MULTI_ARRAY),
        ("wrench_stamped", to_cdr(&wrench), &WRENCH_STAMPED),
    ];
    for (key, ours, ty) in cases {
        let (name, hash, want) = entry(&f, key);
        assert_eq!(hex(&ours), want, "{key}: our CDR against rosbags'");
        assert_eq!((ty.name, ty.hash), (name, hash), "{key}: type name and RIHS01 hash");
        assert_eq!(&ours[..4], &[0, 1, 0, 0], "{key}: CDR little endian encapsulation");
    }
    // And the independent bytes decode to the same messages.
    let bytes = |key: &str| {
        let h = entry(&f, key).2;
        (0..h.len()).step_by(2).map(|i| u8::from_str_radix(&h[i..i + 2], 16).unwrap()).collect::<Vec<u8>>()
    };
    assert_eq!(from_cdr::<JointState>(&bytes("joint_state")).unwrap(), js);
    assert_eq!(from_cdr::<JointState>(&bytes("joint_state_two")).unwrap(), two);
    assert_eq!(from_cdr::<Float64MultiArray>(&bytes("float64_multi_array")).unwrap(), command);
    assert_eq!(from_cdr::<WrenchStamped>(&bytes("wrench_stamped")).unwrap(), wrench);
    // The joint is found by name wherever it is.
    let r = two.reading("joint1").unwrap();
    assert_eq!((r.stamp_ns, r.position, r.velocity, r.effort), (5_000_000_006, -0.125, 2.0, -3.0));
}

/// The design document's own examples (demo_nodes_cpp's chatter, `std_msgs/msg/String`).
const STRING: RosType = RosType {
    name: "std_msgs/msg/String",
    dds: "std_msgs::msg::dds_::String_",
    hash: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
};

#[test]
fn key_expressions_and_liveliness_tokens_are_the_design_documents() {
    assert_eq!(
        topic_key(0, "/chatter", &STRING),
        "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    );
    assert_eq!(
        topic_key(0, "/robot1/chatter", &STRING),
        "0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    );
    let listener = RosNode {
        domain_id: 2,
        session_id: "aac3178e146ba6f1fc6e6a4085e77f21".into(),
        node_id: 0,
        name: "listener".into(),
    };
    assert_eq!(listener.token(), "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener");
    assert_eq!(
        listener.entity_token(10, EntityKind::Subscription, "/chatter", &STRING, QOS_KEEP_LAST_10),
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,"
    );
    let talker = RosNode {
        domain_id: 2,
        session_id: "8b20917502ee955ac4476e0266340d5c".into(),
        node_id: 0,
        name: "talker".into(),
    };
    assert_eq!(
        talker.entity_token(10, EntityKind::Publisher, "/chatter", &STRING, "::,7:,:,:,,"),
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
    );
    // This side's: the robot's joint states and its effort controller's commands.
    assert_eq!(
        topic_key(0, "/joint_states", &JOINT_STATE),
        "0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
    );
    assert_eq!(
        topic_key(3, "/effort_controller/commands", &FLOAT64_MULTI_ARRAY),
        "3/effort_controller/commands/std_msgs::msg::dds_::Float64MultiArray_/RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"
    );
    assert_eq!(mangle("/effort_controller/commands"), "%effort_controller%commands");
}

#[test]
fn the_attachment_is_sequence_timestamp_and_gid_as_the_design_document_lays_it_out() {
    // 8 bytes sequence number (i64 LE), 8 bytes timestamp (ns since the epoch, i64 LE),
    // 1 byte GID length (16), 16 bytes GID.
    let gid: [u8; 16] = core::array::from_fn(|i| i as u8 + 1);
    let a = Attachment { sequence: 258, source_timestamp_ns: 1_700_000_000_123_456_789, gid };
    let mut want = 258i64.to_le_bytes().to_vec();
    want.extend(1_700_000_000_123_456_789i64.to_le_bytes());
    want.push(16);
    want.extend(1u8..=16);
    assert_eq!(a.to_bytes(), want);
    assert_eq!(want.len(), 33);
    assert_eq!(Attachment::from_bytes(&want), Ok(a));
    // GIDs differ between a node's entities and between sessions.
    let node = |s: &str| RosNode { domain_id: 0, session_id: s.into(), node_id: 0, name: "n".into() };
    assert_ne!(node("a").gid(10), node("a").gid(11));
    assert_ne!(node("a").gid(10), node("b").gid(10));
}
