//! ROS 2 through rmw_zenoh's keys. The CDR payloads of `common::ros2` against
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

// ---------------------------------------------------------------------------------
// Against the real processes.

use common::output::{InboxRow, Record};
use std::path::Path;
use std::time::{Duration, Instant};
use tests::*;
use zenoh::Wait;

fn s(v: &str) -> String {
    v.to_string()
}

/// paper-nominal with a ROS 2 robot as the slave's plant (domain 7, the default topics
/// and joint), written into `dir`.
fn ros2_scenario(dir: &Path) -> std::path::PathBuf {
    ros2_scenario_of(dir, "paper-nominal.toml", "")
}

/// The scenario `base` with a ROS 2 robot as the slave's plant (domain 7, the default
/// topics, `ros2` added to its `[slave.plant.ros2]`), written into `dir`.
fn ros2_scenario_of(dir: &Path, base: &str, ros2: &str) -> std::path::PathBuf {
    let mut text = std::fs::read_to_string(scenario(base)).unwrap();
    text.push_str("\n[slave.plant]\nkind = \"ros2\"\nstate_timeout_s = 0.2\n[slave.plant.ros2]\ndomain_id = 7\n");
    text.push_str(ros2);
    let path = dir.join("ros2.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A Zenoh peer of the test listening on `port`, for the processes to connect to.
fn listening_session(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    c.insert_json5("listen/endpoints", &format!("[\"{}\"]", endpoint(port))).unwrap();
    zenoh::open(c).wait().unwrap()
}

/// Asserts that `found` holds the domain-7 node token of `name` (its session id read
/// from it) and the node's two entity tokens: the joint states as `joints` (a publisher
/// on the robot, a subscription on the slave) and the commands the other way. Returns
/// the node.
fn assert_node_tokens(found: &[String], name: &str, joints: EntityKind) -> RosNode {
    let zid = found
        .iter()
        .find(|t| t.ends_with(&format!("/NN/%/%/{name}")))
        .and_then(|t| t.split('/').nth(2))
        .unwrap_or_else(|| panic!("no node token of {name} among {found:?}"));
    let node = RosNode { domain_id: 7, session_id: zid.into(), node_id: 0, name: name.into() };
    let commands = if joints == EntityKind::Publisher { EntityKind::Subscription } else { EntityKind::Publisher };
    for want in [
        node.token(),
        node.entity_token(10, joints, "/joint_states", &JOINT_STATE, QOS_KEEP_LAST_10),
        node.entity_token(11, commands, "/effort_controller/commands", &FLOAT64_MULTI_ARRAY, QOS_KEEP_LAST_10),
    ] {
        assert!(found.contains(&want), "{want} not among {found:?}");
    }
    node
}

/// The liveliness tokens under `@ros2_lv/<domain>/**` that `session` sees.
fn tokens(session: &zenoh::Session, domain: u32) -> Vec<String> {
    let replies = session.liveliness().get(format!("@ros2_lv/{domain}/**")).wait().unwrap();
    let mut out = Vec::new();
    while let Ok(Some(r)) = replies.recv_timeout(Duration::from_secs(2)) {
        if let Ok(sample) = r.result() {
            out.push(sample.key_expr().to_string());
        }
    }
    out
}

/// `teleop device --ros2` plays the robot: its node's tokens are visible, it publishes
/// JointState with the attachment on the state topic's key (at rest at the scenario's
/// x0 before any command), and a Float64MultiArray command on the controller's key
/// (with an attachment, as a ROS 2 publisher sends it) drives the joint: a positive
/// effort of 1 N·m accelerates it forwards.
#[test]
fn the_simulated_robot_speaks_rmw_zenoh() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let path = ros2_scenario(dir.path());
    let port = free_port();
    let session = listening_session(port);
    let joint_key = topic_key(7, "/joint_states", &JOINT_STATE);
    let received = std::sync::Arc::new(std::sync::Mutex::new(Vec::<(JointState, Attachment)>::new()));
    let sink = received.clone();
    let _sub = session
        .declare_subscriber(joint_key.clone())
        .callback(move |sample| {
            let js = from_cdr::<JointState>(&sample.payload().to_bytes()).expect("CDR JointState");
            let a = Attachment::from_bytes(&sample.attachment().expect("an attachment").to_bytes()).unwrap();
            sink.lock().unwrap().push((js, a));
        })
        .wait()
        .unwrap();
    let args: Vec<String> = ["device", path.to_str().unwrap(), "--role", "slave", "--ros2", "--wait", "20"]
        .iter()
        .map(|a| a.to_string())
        .chain([s("--connect"), endpoint(port), s("--idle-exit"), s("1")])
        .collect();
    let mut robot = spawn("robot", &bin("teleop"), &args, dir.path());
    wait_until(|| received.lock().unwrap().len() > 200, Duration::from_secs(30), "the robot's joint states");
    let node = assert_node_tokens(&tokens(&session, 7), "teleop_robot", EntityKind::Publisher);
    {
        let got = received.lock().unwrap();
        let (js, a) = got.last().unwrap();
        let r = js.reading("joint1").unwrap();
        assert_eq!((r.position, r.velocity), (0.1, 0.0), "at rest at x0 before any command");
        // Publishers drop under congestion (on purpose): a loaded machine may lose one,
        // so the numbers must rise, not necessarily by one.
        assert!(got.windows(2).all(|w| w[1].1.sequence > w[0].1.sequence), "sequence numbers count up");
        assert_eq!(a.gid, node.gid(10));
        assert!((a.source_timestamp_ns - r.stamp_ns).abs() < 1_000_000, "the header and the attachment agree");
    }
    // Commands: 1 N·m for 0.5 s, as a ROS 2 publisher would send them.
    let command_key = topic_key(7, "/effort_controller/commands", &FLOAT64_MULTI_ARRAY);
    let publisher = session.declare_publisher(command_key).wait().unwrap();
    let t0 = Instant::now();
    let mut seq = 0i64;
    while t0.elapsed() < Duration::from_millis(500) && seq < 1000 {
        let a = Attachment { sequence: seq, source_timestamp_ns: runtime::clock::now_unix_ns(), gid: [9; 16] };
        // A command of two efforts is not this one-joint robot's: dropped.
        for data in [vec![1.0], vec![50.0, 50.0]] {
            let payload = to_cdr(&Float64MultiArray { data, ..Default::default() });
            publisher.put(payload).attachment(a.to_bytes()).wait().unwrap();
        }
        seq += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = robot.wait_for(Duration::from_secs(20)).expect("the robot ends once commands stop");
    assert!(status.success(), "{}", robot.log_text());
    let got = received.lock().unwrap();
    let last = got.last().unwrap().0.reading("joint1").unwrap();
    eprintln!(
        "after {seq} commands of 1 N·m: x = {:.4}, v = {:.4}, effort = {:.4}",
        last.position, last.velocity, last.effort
    );
    // Pushed forwards while the commands came (then, with the watchdog's zero force, the
    // friction stops it).
    let fastest = got.iter().map(|(js, _)| js.reading("joint1").unwrap().velocity).fold(f64::MIN, f64::max);
    assert!(last.position > 0.5 && fastest > 1.0, "pushed forwards: {last:?}, fastest {fastest}");
    assert_eq!(last.effort, common::model::Params::default().friction(last.velocity), "effort is the friction");
    let taken = format!("{seq} commands taken, {seq} dropped");
    assert!(robot.log_text().contains(&taken), "{}", robot.log_text());
}

/// The slave with a ROS 2 plant declares its node's tokens (the joint-state
/// subscription and the command publisher) as soon as it is up, before any peer.
#[test]
fn the_slave_declares_its_ros2_node_subscription_and_publisher() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let path = ros2_scenario(dir.path());
    let port = free_port();
    let session = listening_session(port);
    let args: Vec<String> = [path.to_str().unwrap(), "--run", "tokens", "--handshake-timeout", "15", "--out"]
        .iter()
        .map(|a| a.to_string())
        .chain([dir.path().join("slave").display().to_string(), s("--connect"), endpoint(port)])
        .collect();
    let _slave = spawn("slave", &bin("slave"), &args, dir.path());
    let mut found = Vec::new();
    wait_until(
        || {
            found = tokens(&session, 7);
            found.iter().filter(|t| t.contains("/teleop_slave")).count() >= 3
        },
        Duration::from_secs(30),
        "the slave's three tokens",
    );
    assert_node_tokens(&found, "teleop_slave", EntityKind::Subscription);
}

/// The whole chain: master (simulated plant), emulator, and a slave whose plant is the
/// simulated ROS 2 robot (`teleop run --external slave` starts `teleop device --ros2`):
/// the rms errors are within 10 % of the in-process simulation; the slave replays
/// exactly. A spoilt first attempt (a stall of the machine) gets one more.
#[test]
fn a_run_with_the_slave_as_a_ros2_robot_tracks_the_in_process_run() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let path = ros2_scenario(dir.path());
    let (_, slave) = ros2_run(dir.path(), &path);
    let meta = read_meta(&slave.join("meta.json"));
    let plant = meta.plant.clone().unwrap();
    assert!(plant.taken > 2000, "{plant:?}");
}

/// seven-joints.toml with the slave a seven-joint ROS 2 robot (`teleop device --ros2`)
/// whose JointState names the joints `j1..j7`: within 10 % of the in-process run, every
/// state taken carries the seven joints, the slave replays exactly.
#[test]
fn a_seven_joint_ros2_robot_tracks_the_in_process_run() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let names = "joints = [\"j1\", \"j2\", \"j3\", \"j4\", \"j5\", \"j6\", \"j7\"]\n";
    let path = ros2_scenario_of(dir.path(), "seven-joints.toml", names);
    let (e, slave) = ros2_run(dir.path(), &path);
    let rows = InboxRow::read(&std::fs::read_to_string(slave.join("inbox.csv")).unwrap()).unwrap();
    let states: Vec<&InboxRow> = rows.iter().filter(|r| r.is_plant_state()).collect();
    assert!(states.len() > 7 * 2000, "{} device rows", states.len());
    assert!((0..7).all(|j| states.iter().filter(|r| r.joint == j).count() * 7 == states.len()));
    assert_eq!(e["joints"].as_array().map(Vec::len), Some(7), "{e:#}");
}

/// A networked run of `path` (the slave a ROS 2 robot played by `teleop device --ros2`,
/// started by `teleop run --external slave`): within 10 % of the in-process simulation
/// (one more attempt if the first is spoilt), nothing dropped, an exact replay of the
/// slave. Returns the scheme's summary entry and the slave's folder.
fn ros2_run(dir: &Path, path: &Path) -> (serde_json::Value, std::path::PathBuf) {
    let attempt = |k: u32| {
        let out = dir.join(format!("run-{k}"));
        let args: Vec<String> = ["run", path.to_str().unwrap(), "--scheme", "proposed", "--duration", "6"]
            .iter()
            .map(|a| a.to_string())
            .chain([s("--external"), s("slave"), s("--out"), out.display().to_string()])
            .collect();
        let (status, log) =
            run_to_end(&bin("teleop"), &args, dir, &format!("teleop-run-{k}"), Duration::from_secs(120));
        let summary = json(&out.join("summary.json"));
        let e = summary["proposed"].clone();
        let ratio = |f: &str| e["fidelity"][f].as_f64().unwrap_or(f64::NAN);
        let mut problems = Vec::new();
        if !status.success() {
            problems.push(format!("teleop run exited {status}: {}", log.lines().last().unwrap_or("")));
        }
        for f in ["rms_exm", "rms_exs"] {
            if !(0.9..=1.1).contains(&ratio(f)) {
                problems.push(format!("{f}: networked/simulated = {}", ratio(f)));
            }
        }
        (problems, e, out)
    };
    let (mut problems, mut e, mut out) = attempt(1);
    if !problems.is_empty() {
        eprintln!("first attempt spoilt ({problems:?}); trying once more");
        (problems, e, out) = attempt(2);
    }
    assert!(problems.is_empty(), "{problems:?}\n{e:#}");
    let slave = out.join("proposed").join("slave");
    let meta = read_meta(&slave.join("meta.json"));
    let plant = meta.plant.clone().unwrap();
    assert_eq!(plant.kind, "ros2");
    assert!(plant.dropped_undecodable == 0 && plant.dropped_foreign == 0, "{plant:?}");
    eprintln!(
        "ROS 2 slave: rms exm ratio {:.4}, rms exs ratio {:.4}; {plant:?}",
        e["fidelity"]["rms_exm"].as_f64().unwrap(),
        e["fidelity"]["rms_exs"].as_f64().unwrap()
    );
    tests::replays_identically(&slave, dir);
    (e, slave)
}
