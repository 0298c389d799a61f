//! Strangers on the network against the real processes over Zenoh on localhost: two
//! runs at once and a stranger publishing garbage and mistimed samples on one run's key;
//! a peer that speaks another wire version. Each wait is bounded.

use common::output::{InboxRow, Record, SideRow};
use std::time::Duration;
use tests::*;

fn s(v: &str) -> String {
    v.to_string()
}

/// Two runs at once on one Zenoh network, and a stranger publishing on one run's key:
/// samples of the other run, garbage (another version, truncated, NaN, oversized), and
/// samples stamped far in the future or before the start are counted and dropped; each run's
/// trajectory is still the simulation's, and replays from its inbox (the mistimed samples
/// in it with the gate's verdict). Forged samples that pass the wire checks are
/// `forgery.rs`'s.
#[test]
fn runs_are_isolated_and_foreign_or_garbage_samples_are_dropped() {
    use zenoh::Wait;
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    // paper-nominal, with peer faults out of the way: 400 impossible stamps among the
    // genuine samples would be one if a stall of the master (at 2 ms per stranger turn,
    // 20 ms) left ten of them in a row; that is `forgery.rs`'s subject, not this test's.
    let scen = dir.path().join("nominal.toml");
    std::fs::write(&scen, "[limits]\nfault_after = 1000000\n").unwrap();
    let scen = scen.display().to_string();
    let ports: Vec<u16> = (0..4).map(|_| free_port()).collect();
    // One mesh: every process listens on its port and connects to all earlier ones.
    let mut procs = Vec::new();
    for (i, (run, role)) in
        [("iso-a", "slave"), ("iso-b", "slave"), ("iso-a", "master"), ("iso-b", "master")].into_iter().enumerate()
    {
        let mut a = vec![scen.clone(), s("--run"), s(run), s("--direct"), s("--duration"), s("4")];
        a.extend([
            s("--out"),
            dir.path().join(run).join(role).display().to_string(),
            s("--listen"),
            endpoint(ports[i]),
        ]);
        a.extend(ports[..i].iter().flat_map(|&p| [s("--connect"), endpoint(p)]));
        procs.push(spawn(&format!("{run}-{role}"), &bin(role), &a, dir.path()));
    }
    // The stranger: publishes run b's samples and garbage on run a's master-to-slave key.
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    config.insert_json5("connect/endpoints", &format!("[\"{}\"]", endpoint(ports[0]))).unwrap();
    let session = zenoh::open(config).wait().unwrap();
    let publisher = session.declare_publisher("teleop/iso-a/m2s/tx").wait().unwrap();
    let foreign_id = common::scenario::fnv1a([b"iso-b".as_slice()]);
    let own_id = common::scenario::fnv1a([b"iso-a".as_slice()]);
    let trace = dir.path().join("iso-a").join("slave").join("trace.csv");
    wait_until(
        || std::fs::read_to_string(&trace).is_ok_and(|t| t.lines().count() > 150),
        Duration::from_secs(30),
        "run a to start",
    );
    let (mut sent_foreign, mut sent_garbage, mut sent_bad_stamp, mut sent_two_joints) = (0u64, 0u64, 0u64, 0u64);
    for k in 0..400u64 {
        let bogus = common::Sample {
            run_id: foreign_id,
            seq: k,
            stamp_ns: 1_000_000_000 + k as i64,
            joints: common::sample::PerJoint::from_buf([common::sample::JointSample {
                x: 9.0,
                v: 9.0,
                force: 9.0,
                words: [0.0; 6],
            }]),
            delay_in_ns: -1,
            sync: Default::default(),
        };
        publisher.put(common::wire::encode(&common::wire::Message::Master(bogus.clone()))).wait().unwrap();
        sent_foreign += 1;
        let mut garbage = common::wire::encode(&common::wire::Message::Master(bogus.clone()));
        garbage[0] = 7; // another wire version
        publisher.put(garbage).wait().unwrap();
        publisher.put(vec![1u8, 0, 0]).wait().unwrap(); // truncated
        let mut nan =
            common::wire::encode(&common::wire::Message::Master(common::Sample { run_id: own_id, ..bogus.clone() }));
        nan[63..71].copy_from_slice(&f64::NAN.to_le_bytes()); // x of a sample of the right run
        publisher.put(nan).wait().unwrap();
        publisher.put(vec![1u8; 70_000]).wait().unwrap(); // oversized
        sent_garbage += 4;
        // Right run and time, but of two joints where the run has one: never read.
        if k % 40 == 0 {
            let mut two = common::Sample { run_id: own_id, stamp_ns: 2_000_000_000 + k as i64, ..bogus.clone() };
            two.joints =
                common::sample::PerJoint::from_elem(common::sample::JointSample { x: 7.0, ..two.joints[0] }, 2);
            publisher.put(common::wire::encode(&common::wire::Message::Master(two))).wait().unwrap();
            sent_two_joints += 1;
        }
        // Right run, but stamped 1000 s in the future or before the start.
        for stamp_ns in [1_000_000_000_000 + k as i64, -5_000_000_000 - k as i64] {
            let wrong_time = common::Sample { run_id: own_id, stamp_ns, ..bogus.clone() };
            publisher.put(common::wire::encode(&common::wire::Message::Master(wrong_time))).wait().unwrap();
            sent_bad_stamp += 1;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    // A process announcing itself on run a's control key mid-run (a would-be slave with
    // other parameters) is answered once: the answers, marked running, are not answered
    // in turn, so the two running sides do not echo each other.
    let joiner = common::wire::Hello {
        run_id: own_id,
        role: common::wire::Role::Slave,
        param_hash: 1,
        params: vec![],
        running: false,
    };
    session.put("teleop/iso-a/control", common::wire::encode(&common::wire::Message::Hello(joiner))).wait().unwrap();
    for p in &mut procs {
        let status = p.wait_for(Duration::from_secs(40)).unwrap_or_else(|| panic!("{} kept running", p.name));
        assert!(status.success(), "{}: {}", p.name, p.log_text());
    }
    let _ = session.close().wait();
    let answered = read_meta(&dir.path().join("iso-a").join("master").join("meta.json")).hellos_answered;
    assert!((1..50).contains(&answered), "run a's master answered {answered} announcements");
    let meta = read_meta(&dir.path().join("iso-a").join("slave").join("meta.json"));
    assert!(meta.dropped_other_run >= sent_foreign * 9 / 10, "{meta:?} after {sent_foreign} foreign samples");
    assert!(meta.dropped_undecodable >= sent_garbage * 9 / 10, "{meta:?} after {sent_garbage} bad datagrams");
    assert!(meta.dropped_bad_stamp >= sent_bad_stamp * 9 / 10, "{meta:?} after {sent_bad_stamp} mistimed samples");
    assert!(meta.dropped_implausible >= sent_two_joints * 9 / 10, "{meta:?} after {sent_two_joints} of two joints");
    assert_eq!(meta.peer_faults, 0, "{meta:?}");
    // Nothing of it reached the node: every sample the gate accepted is run a's
    // master's; the mistimed ones are in the inbox with their verdict, for replay.
    let inbox =
        InboxRow::read(&std::fs::read_to_string(dir.path().join("iso-a").join("slave").join("inbox.csv")).unwrap())
            .unwrap();
    use common::gate::Verdict;
    assert!(inbox.iter().all(|r| r.x != 9.0 || r.verdict != Verdict::Accepted), "a foreign sample was used");
    let two_joints = inbox.iter().filter(|r| r.x == 7.0);
    assert!(two_joints.clone().all(|r| r.verdict == Verdict::Implausible), "samples of two joints");
    assert_eq!(two_joints.filter(|r| r.joint == 1).count() as u64, meta.dropped_implausible, "each in the inbox");
    let mistimed = inbox.iter().filter(|r| r.x == 9.0);
    assert!(mistimed.clone().all(|r| matches!(r.verdict, Verdict::Future | Verdict::Old)), "mistimed samples");
    assert_eq!(mistimed.count() as u64, meta.dropped_bad_stamp);
    // Both runs still follow the simulation of the same scenario over a channel with no
    // delay of its own (--direct: a loopback hop of well under one step).
    let direct = "duration_s = 4.0\n[delay]\nm2s = { kind = \"constant\", delay_s = 0.0 }\ns2m = { kind = \"constant\", delay_s = 0.0 }\n";
    let sim_scenario =
        common::scenario::Scenario::from_toml(direct, "direct", std::path::Path::new("."), "direct").unwrap();
    let reference = common::sim::simulate(&sim_scenario, &[common::scheme::Scheme::PROPOSED]);
    for run in ["iso-a", "iso-b"] {
        let rows =
            SideRow::read(&std::fs::read_to_string(dir.path().join(run).join("slave").join("trace.csv")).unwrap())
                .unwrap();
        let worst = rows.iter().zip(reference.runs[0].rows()).map(|(r, s)| (r.x - s.slave.x).abs()).fold(0.0, f64::max);
        let meta = read_meta(&dir.path().join(run).join("slave").join("meta.json"));
        assert!(worst < 0.01, "{run}: the slave strays {worst} rad from the simulation\n{meta:?}");
        tests::replays_identically(&dir.path().join(run).join("slave"), dir.path());
    }
}

/// A side whose only peer on the control key speaks another wire version says so when
/// its handshake times out, and exits as for bad input (code 2); with no such peer the
/// same timeout is a plain run failure (code 1).
#[test]
fn a_peer_of_another_wire_version_is_named_when_the_handshake_times_out() {
    use zenoh::Wait;
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    for other_version in [true, false] {
        let port = free_port();
        let out = dir.path().join(format!("slave-{other_version}"));
        let args = [
            scenario("paper-nominal.toml").display().to_string(),
            s("--run"),
            s("versions"),
            s("--handshake-timeout"),
            s("3"),
            s("--listen"),
            endpoint(port),
            s("--out"),
            out.display().to_string(),
        ];
        let mut slave = spawn("slave", &bin("slave"), &args, dir.path());
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", "\"peer\"").unwrap();
        config.insert_json5("scouting/multicast/enabled", "false").unwrap();
        config.insert_json5("connect/endpoints", &format!("[\"{}\"]", endpoint(port))).unwrap();
        let session = zenoh::open(config).wait().unwrap();
        // A Hello of this build with its version byte set to 3, as an older build sends.
        let hello = common::wire::Hello {
            run_id: common::scenario::fnv1a([b"versions".as_slice()]),
            role: common::wire::Role::Master,
            param_hash: 1,
            params: vec![],
            running: false,
        };
        let mut old = common::wire::encode(&common::wire::Message::Hello(hello));
        old[0] = 3;
        let started = std::time::Instant::now();
        let status = loop {
            if other_version {
                session.put("teleop/versions/control", old.clone()).wait().unwrap();
            }
            if let Some(status) = slave.wait_for(Duration::from_millis(100)) {
                break status;
            }
            assert!(started.elapsed() < Duration::from_secs(30), "the slave kept waiting");
        };
        let _ = session.close().wait();
        let log = slave.log_text();
        let named = log.contains("a process of wire version 3 is on this run's control key");
        if other_version {
            assert_eq!(status.code(), Some(2), "{log}");
            let ours = format!("this build speaks wire version {}", common::wire::WIRE_VERSION);
            assert!(named && log.contains(&ours), "{log}");
        } else {
            assert_eq!(status.code(), Some(1), "{log}");
            assert!(!named, "{log}");
        }
    }
}
