//! What the access-control tests (`acl.rs`, `secure_router.rs`, and in part `tls.rs`) share: certificates signed
//! with the CA that `teleop pki` made, Zenoh sessions of the test's own that count what
//! they hear, and the forged messages an intruder sends.

// Each test file compiles its own copy and uses part of it.
#![allow(dead_code)]

use common::wire::{encode, ClockReply, Message, Role};
use common::Sample;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tests::{
    bin, nominal_injected_delay_s, read_emulator, read_meta, scenario, spawn, wait_until, EmulatorSummary, Meta, Proc,
};
use zenoh::Wait;

/// Waits until `p` has ended (by `deadline`) and asserts that it succeeded.
pub fn expect_success(p: &mut Proc, deadline: Instant) {
    match p.wait_for(deadline.saturating_duration_since(Instant::now())) {
        Some(st) => assert!(st.success(), "{} exited with {st}:\n{}", p.name, p.log_text()),
        None => panic!("{} did not finish in time:\n{}", p.name, p.log_text()),
    }
}

/// Waits (at most 20 s) until `p`'s log holds `text`.
pub fn wait_for_log(p: &Proc, text: &str) {
    wait_until(|| p.log_text().contains(text), Duration::from_secs(20), &format!("`{text}` in the {} log", p.name));
}

/// The run's start instant (Unix ns, from the master's `master starts at` line), once
/// the run is 200 ms under way.
pub fn under_way(master: &Proc) -> i64 {
    wait_for_log(master, "master starts at ");
    let start_ns: i64 = master
        .log_text()
        .split("master starts at ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("the start instant in the master log");
    wait_until(|| now_ns() > start_ns + 200_000_000, Duration::from_secs(10), "the run to be under way");
    start_ns
}

/// The run's records once it has ended (`out(role)` its folders): asserts that nothing
/// forged was counted anywhere, every `dropped_*` counter of both sides zero and the
/// emulator's counters of what it may not see zero, and that of the `control` samples
/// of another run put on the second slave's own key `s2m/tx` at least half reached the
/// emulator (counted, forwarded to no one). The sides' meta.json and the emulator's
/// summary.
pub fn nothing_forged_counted(out: &dyn Fn(&str) -> PathBuf, control: u64) -> (Meta, Meta, EmulatorSummary) {
    let meta = |role: &str| read_meta(&out(role).join("meta.json"));
    let (mm, sm) = (meta("master"), meta("slave"));
    let emu = read_emulator(&out("emulator").join("emulator.json"));
    eprintln!("master meta: {mm:?}\nslave meta: {sm:?}\nemulator: {emu:?}");
    for (name, m) in [("master", &mm), ("slave", &sm)] {
        let dropped = [
            ("undecodable", m.dropped_undecodable),
            ("other_run", m.dropped_other_run),
            ("wrong_kind", m.dropped_wrong_kind),
            ("implausible", m.dropped_implausible),
            ("jump", m.dropped_jump),
            ("bad_stamp", m.dropped_bad_stamp),
            ("stale", m.dropped_stale),
        ];
        assert!(dropped.iter().all(|(_, n)| *n == 0), "{name}: {dropped:?}");
    }
    // The emulator saw only the two sides' samples, and on s2m/tx the control.
    let (m2s, s2m) = (&emu.m2s, &emu.s2m);
    assert_eq!((m2s.undecodable, m2s.other_run), (0, 0), "emulator m2s: {m2s:?}");
    assert_eq!(s2m.undecodable, 0, "emulator s2m: {s2m:?}");
    assert!(m2s.received <= mm.steps_run as u64, "emulator m2s: {m2s:?}");
    assert!(s2m.received - s2m.other_run <= sm.steps_run as u64, "emulator s2m: {s2m:?}");
    let got = s2m.other_run;
    eprintln!("control: the emulator counted {got} of the second slave's {control} samples on its own key");
    assert!(got as f64 >= 0.5 * control as f64 && got <= control, "control: {got} of {control} reached the emulator");
    (mm, sm, emu)
}

/// `teleop ls --run RUN --json` with the watcher's generated configuration
/// (`<pki>/watcher.json5`), started now; read it with [`listed_with_status`].
pub fn ls_as_watcher(pki: &Path, run: &str, logs: &Path) -> Proc {
    let config = pki.join("watcher.json5").display().to_string();
    let args = ["ls", "--zenoh-config", &config, "--run", run, "--json"].map(String::from);
    spawn("ls", &bin("teleop"), &args, logs)
}

/// Once `ls` (from [`ls_as_watcher`]) has ended well, the roles of run `run` it listed
/// with a status, in its order (an intruder's token in a role's name is listed with
/// none).
pub fn listed_with_status(ls: &mut Proc, run: &str) -> Vec<String> {
    let status = ls.wait_for(Duration::from_secs(20)).expect("teleop ls to end");
    let text = ls.log_text();
    assert!(status.success(), "teleop ls: {text}");
    let line = text.lines().find(|l| l.starts_with('{')).unwrap_or_else(|| panic!("no JSON from teleop ls: {text}"));
    eprintln!("teleop ls as the watcher: {line}");
    let listing: serde_json::Value = serde_json::from_str(line).unwrap();
    let listed = &listing["runs"][0];
    assert_eq!(listed["run"].as_str(), Some(run), "{line}");
    let processes = listed["processes"].as_array().cloned().unwrap_or_default();
    processes.iter().filter(|p| p["status"].is_object()).filter_map(|p| p["role"].as_str().map(String::from)).collect()
}

/// Starts emulator, slave and master of `run` (paper-nominal, `duration_s` at `step_s`)
/// in `dir` (each its output folder `dir/<role>` and its log), each with its generated
/// configuration `<pki>/<role>.json5`, each once the one before waits for its peers.
pub fn start_run(dir: &Path, pki: &Path, run: &str, (duration_s, step_s): (f64, f64)) -> [Proc; 3] {
    let scen = scenario("paper-nominal.toml").display().to_string();
    let args = |role: &str, duration: bool| {
        let out = dir.join(role).display().to_string();
        let mut a = vec![scen.clone(), "--run".into(), run.into(), "--out".into(), out, "--handshake-timeout".into()];
        a.extend(["20".into(), "--zenoh-config".into(), pki.join(format!("{role}.json5")).display().to_string()]);
        if duration {
            a.extend(["--duration".into(), duration_s.to_string(), "--step".into(), step_s.to_string()]);
        }
        a
    };
    let emulator = spawn("emulator", &bin("channel-emulator"), &args("emulator", false), dir);
    wait_for_log(&emulator, "channel emulator waiting");
    let slave = spawn("slave", &bin("slave"), &args("slave", true), dir);
    wait_for_log(&slave, "slave waiting for its peers");
    let master = spawn("master", &bin("master"), &args("master", true), dir);
    [emulator, slave, master]
}

/// How many of a sender's `steps` samples, one every `step_s`, arrive by its last step
/// under paper-nominal's channel.
pub fn due(steps: u64, step_s: f64) -> u64 {
    let end = (steps - 1) as f64 * step_s;
    (0..steps).filter(|k| *k as f64 * step_s + nominal_injected_delay_s(*k as f64 * step_s) <= end).count() as u64
}

/// The position of every forged sample: far from anything the run reaches.
pub const MARKER_X: f64 = 123.0;
/// Sequence numbers of forged samples and clock replies start here.
pub const MARKER_SEQ: u64 = 1_000_000;

pub fn run_id(run: &str) -> u64 {
    common::scenario::fnv1a([run.as_bytes()])
}

pub fn now_ns() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64)
}

/// A free port for `transport`: UDP for QUIC, TCP for TLS.
pub fn free_port_for(transport: &str) -> u16 {
    if transport == "quic" {
        tests::free_udp_port()
    } else {
        tests::free_port()
    }
}

/// The CA `teleop pki` made, from its key: the same distinguished name and key sign
/// leaves that its certificate verifies.
pub fn load_ca(pki: &Path) -> rcgen::Issuer<'static, rcgen::KeyPair> {
    let key = rcgen::KeyPair::from_pem(&std::fs::read_to_string(pki.join("ca-key.pem")).unwrap()).unwrap();
    let mut params = rcgen::CertificateParams::default();
    params.distinguished_name = rcgen::DistinguishedName::new();
    params.distinguished_name.push(rcgen::DnType::CommonName, "teleop-ca");
    params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    params.key_usages = vec![rcgen::KeyUsagePurpose::KeyCertSign, rcgen::KeyUsagePurpose::CrlSign];
    rcgen::Issuer::new(params, key)
}

/// A configuration that shows a valid leaf of `ca` for 127.0.0.1 with common name `cn`
/// (written to `<pki>/<file>.pem` and `<file>-key.pem`): the generated configuration
/// `base` with the files swapped and no access control of its own (an intruder does
/// not restrict itself).
pub fn intruder_config(
    pki: &Path,
    ca: &rcgen::Issuer<'_, rcgen::KeyPair>,
    base: &Path,
    cn: &str,
    file: &str,
) -> zenoh::Config {
    let mut params = rcgen::CertificateParams::new(vec!["127.0.0.1".to_string()]).unwrap();
    params.distinguished_name = rcgen::DistinguishedName::new();
    params.distinguished_name.push(rcgen::DnType::CommonName, cn);
    params.key_usages = vec![rcgen::KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages =
        vec![rcgen::ExtendedKeyUsagePurpose::ServerAuth, rcgen::ExtendedKeyUsagePurpose::ClientAuth];
    params.use_authority_key_identifier_extension = true;
    let key = rcgen::KeyPair::generate().unwrap();
    let cert = params.signed_by(&key, ca).unwrap();
    let (cert_path, key_path): (PathBuf, PathBuf) =
        (pki.join(format!("{file}.pem")), pki.join(format!("{file}-key.pem")));
    std::fs::write(&cert_path, cert.pem()).unwrap();
    std::fs::write(&key_path, key.serialize_pem()).unwrap();
    let mut c = zenoh::Config::from_file(base).unwrap();
    let q = |p: &Path| serde_json::to_string(&p.display().to_string()).unwrap();
    for side in ["listen", "connect"] {
        c.insert_json5(&format!("transport/link/tls/{side}_certificate"), &q(&cert_path)).unwrap();
        c.insert_json5(&format!("transport/link/tls/{side}_private_key"), &q(&key_path)).unwrap();
    }
    c.insert_json5("access_control/enabled", "false").unwrap();
    c
}

/// Whether a message on a run's key is forged: garbage, or a sample or clock reply
/// numbered from [`MARKER_SEQ`].
fn is_marked(bytes: &[u8]) -> bool {
    match common::wire::decode(bytes) {
        Ok(Message::Master(w)) | Ok(Message::Slave(w)) => w.seq >= MARKER_SEQ,
        Ok(Message::ClockReply(r)) => r.seq >= MARKER_SEQ,
        Ok(_) => false,
        Err(_) => true,
    }
}

/// A Zenoh session of the test, counting what it hears on its keys: (marked, genuine)
/// messages per key.
pub struct Peer {
    pub name: &'static str,
    pub session: zenoh::Session,
    heard: Vec<(String, Arc<[AtomicU64; 2]>)>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Peer {
    /// Opens `c` with the endpoints `listen` and `connect`, subscribed to `keys`.
    pub fn open(
        name: &'static str,
        mut c: zenoh::Config,
        listen: &[String],
        connect: &[String],
        keys: &[String],
    ) -> Peer {
        c.insert_json5("listen/endpoints", &serde_json::to_string(listen).unwrap()).unwrap();
        c.insert_json5("connect/endpoints", &serde_json::to_string(connect).unwrap()).unwrap();
        let session = zenoh::open(c).wait().unwrap_or_else(|e| panic!("{name}: cannot open a session: {e}"));
        let (mut heard, mut subscribers) = (Vec::new(), Vec::new());
        for key in keys {
            let counts: Arc<[AtomicU64; 2]> = Arc::new([AtomicU64::new(0), AtomicU64::new(0)]);
            let c = counts.clone();
            let subscriber = session
                .declare_subscriber(key.as_str())
                .callback(move |sample| {
                    let marked = is_marked(&sample.payload().to_bytes());
                    c[usize::from(!marked)].fetch_add(1, Ordering::Relaxed);
                })
                .wait()
                .unwrap();
            heard.push((key.clone(), counts));
            subscribers.push(subscriber);
        }
        Peer { name, session, heard, _subscribers: subscribers }
    }

    /// The peers it has a link with.
    pub fn peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    /// The routers it has a link with.
    pub fn routers(&self) -> usize {
        self.session.info().routers_zid().wait().count()
    }

    /// What it heard on its `k`-th key: (marked, genuine).
    pub fn heard_on(&self, k: usize) -> (u64, u64) {
        let c = &self.heard[k].1;
        (c[0].load(Ordering::Relaxed), c[1].load(Ordering::Relaxed))
    }

    /// What it heard on all its keys: (marked, genuine).
    pub fn heard(&self) -> (u64, u64) {
        (0..self.heard.len()).map(|k| self.heard_on(k)).fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    }

    /// Each key with what it heard there, for the test's log.
    pub fn report(&self) -> String {
        let each: Vec<String> =
            self.heard.iter().enumerate().map(|(k, (key, _))| format!("{key} {:?}", self.heard_on(k))).collect();
        format!("{}: heard (marked, genuine) {}", self.name, each.join(", "))
    }

    pub fn put(&self, key: &str, bytes: Vec<u8>) {
        self.session.put(key, bytes).congestion_control(zenoh::qos::CongestionControl::Block).wait().unwrap();
    }
}

/// A sample of run `run` at position [`MARKER_X`].
fn marker_sample(run: &str, seq: u64, stamp_ns: i64) -> Sample {
    Sample {
        run_id: run_id(run),
        seq,
        stamp_ns,
        joints: common::sample::PerJoint::from_buf([common::sample::JointSample {
            x: MARKER_X,
            v: 0.0,
            force: 0.0,
            words: [0.0; 6],
        }]),
        delay_in_ns: 400_000_000,
        sync: Default::default(),
    }
}

/// Every forged message of one round on `key` of run `run`, whose rightful samples are
/// the master's (m2s) or the slave's: a fresh marker, one 10 s ahead, another run's
/// (`other`), the wrong kind, and garbage.
pub fn forgeries(run: &str, other: &str, key: &str, round: u64, stamp_ns: i64) -> Vec<Vec<u8>> {
    let marker = marker_sample(run, MARKER_SEQ + round, stamp_ns);
    let m2s = key.contains("/m2s/");
    let wrap = |w: Sample, right: bool| encode(&if m2s == right { Message::Master(w) } else { Message::Slave(w) });
    vec![
        wrap(marker.clone(), true),
        wrap(Sample { stamp_ns: stamp_ns + 10_000_000_000, ..marker.clone() }, true),
        wrap(Sample { run_id: run_id(other), ..marker.clone() }, true),
        wrap(marker, false),
        vec![7u8; 61],
    ]
}

/// A well-formed slave sample of the run `other`, numbered `MARKER_SEQ + round`.
pub fn foreign_sample(other: &str, round: u64, stamp_ns: i64) -> Vec<u8> {
    encode(&Message::Slave(marker_sample(other, MARKER_SEQ + round, stamp_ns)))
}

/// A clock reply of run `run` to `role`, numbered from [`MARKER_SEQ`], 50 ms off.
pub fn forged_reply(run: &str, round: u64, role: Role) -> Vec<u8> {
    let t = now_ns();
    encode(&Message::ClockReply(ClockReply {
        run_id: run_id(run),
        role,
        seq: MARKER_SEQ + round,
        t1_ns: t,
        t2_ns: t + 50_000_000,
        t3_ns: t + 50_000_000,
    }))
}
