//! Takes about 5 s: one networked run, 3 s of 500 Hz control plus the 1 s start lead and
//! the handshake, with four Zenoh sessions of the test's own around it.
//!
//! The Zenoh links over mutual TLS (docs/src/guide/tls.md). The test makes its
//! own certificates in a temporary folder: a CA that signs one leaf per process
//! (emulator, slave, master) and one for a trusted test peer, all valid for `localhost`
//! and `127.0.0.1`, and an unrelated CA that signs a leaf for a stranger. Emulator,
//! slave and master listen and connect on `tls/127.0.0.1:PORT` only, each with a JSON5
//! `--zenoh-config` that requires client certificates. During the run three strangers
//! try to join, on every process's port: one with the stranger's certificate (it trusts
//! the right CA, so only its own certificate is wrong), one over plain TCP, one over TLS
//! without a client certificate. Each publishes garbage and well-formed samples of the
//! run, stamped at the run's present, on all four sample keys. They must stay without a
//! peer, receive nothing, and leave no trace in any counter, inbox or trajectory; each
//! process's log shows it turned each of them away.
//!
//! The negative control: the trusted test peer, the same code with a valid certificate,
//! does connect, receives the run's samples, and the samples of another run it publishes
//! on the master-to-slave keys are counted by the emulator and the slave. The strangers
//! send on the slave-to-master keys as well, where no counter may move at all.

use common::output::{InboxRow, Record, SideRow};
use common::wire::{encode, Message};
use common::Sample;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tests::*;
use zenoh::Wait;

mod intruders;
use intruders::{expect_success, now_ns, run_id, under_way, wait_for_log};

const RUN: &str = "tls";
const DURATION_S: f64 = 3.0;
/// A 500 Hz loop, not the scenario's 1 kHz: this test is about who may connect, and half
/// the traffic and CPU keeps the run itself healthy on a small machine that other
/// real-time runs share (the fidelity tests check 1 kHz over TCP).
const STEP_S: f64 = 0.002;
/// Position carried by every sample a stranger sends: far from anything the run reaches.
const MARKER_X: f64 = 123.0;
/// The strangers' sequence numbers start here, far above the run's step count.
const MARKER_SEQ: u64 = 1_000_000;
/// At most this many rounds of sending, one every 10 ms (light enough not to starve the
/// run's processes of CPU on a small machine), and never past the run's end.
const ROUNDS: u64 = 400;

fn s(v: &str) -> String {
    v.to_string()
}

fn tls(port: u16) -> String {
    format!("tls/127.0.0.1:{port}")
}

/// The injected delay of paper-nominal.toml, both directions, for a sample stamped t
/// (0.4 + 0.2 sin read at the arrival time).
fn nominal_delay(stamp_s: f64) -> f64 {
    nominal_injected_delay_s(stamp_s)
}

/// A certificate and its private key, PEM files.
#[derive(Debug, Clone)]
struct Leaf {
    cert: PathBuf,
    key: PathBuf,
}

/// A self-signed CA: its certificate in `<dir>/<name>.pem`, its key kept in memory.
fn make_ca(dir: &Path, name: &str) -> (rcgen::CertifiedIssuer<'static, rcgen::KeyPair>, PathBuf) {
    let mut params = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
    params.distinguished_name.push(rcgen::DnType::CommonName, name);
    params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    params.key_usages = vec![rcgen::KeyUsagePurpose::KeyCertSign, rcgen::KeyUsagePurpose::CrlSign];
    let ca = rcgen::CertifiedIssuer::self_signed(params, rcgen::KeyPair::generate().unwrap()).unwrap();
    let path = dir.join(format!("{name}.pem"));
    std::fs::write(&path, ca.pem()).unwrap();
    (ca, path)
}

/// A leaf for `localhost` and `127.0.0.1`, for both ends of a link (server and client
/// authentication), with common name `name`, signed by `ca`.
fn make_leaf(dir: &Path, name: &str, ca: &rcgen::Issuer<'_, rcgen::KeyPair>) -> Leaf {
    let mut params = rcgen::CertificateParams::new(vec![s("localhost"), s("127.0.0.1")]).unwrap();
    params.distinguished_name.push(rcgen::DnType::CommonName, name);
    params.key_usages = vec![rcgen::KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages =
        vec![rcgen::ExtendedKeyUsagePurpose::ServerAuth, rcgen::ExtendedKeyUsagePurpose::ClientAuth];
    params.use_authority_key_identifier_extension = true;
    let key = rcgen::KeyPair::generate().unwrap();
    let cert = params.signed_by(&key, ca).unwrap();
    let leaf = Leaf { cert: dir.join(format!("{name}.pem")), key: dir.join(format!("{name}-key.pem")) };
    std::fs::write(&leaf.cert, cert.pem()).unwrap();
    std::fs::write(&leaf.key, key.serialize_pem()).unwrap();
    leaf
}

fn quoted(p: &Path) -> String {
    serde_json::to_string(&p.display().to_string()).unwrap()
}

/// Writes `<dir>/<name>.json5`: Zenoh's `transport/link/tls` section trusting `ca`, with
/// `leaf` (if any) as the certificate this process shows when it listens and when it
/// connects, and client certificates required on both ends when `mtls`.
fn zenoh_config(dir: &Path, name: &str, ca: &Path, leaf: Option<&Leaf>, mtls: bool) -> PathBuf {
    let mut tls = format!("root_ca_certificate: {}, enable_mtls: {mtls}, verify_name_on_connect: true", quoted(ca));
    if let Some(l) = leaf {
        let (c, k) = (quoted(&l.cert), quoted(&l.key));
        tls += &format!(
            ", listen_certificate: {c}, listen_private_key: {k}, connect_certificate: {c}, connect_private_key: {k}"
        );
    }
    let path = dir.join(format!("{name}.json5"));
    std::fs::write(&path, format!("{{\n  mode: \"peer\",\n  transport: {{ link: {{ tls: {{ {tls} }} }} }},\n}}\n"))
        .unwrap();
    path
}

/// A Zenoh session of the test: `config` (if any), no listener, no multicast, connecting
/// to `endpoints`; it subscribes to the run's master-to-slave receive key (one key, not
/// both: the emulator encrypts every sample once more per subscriber) and counts the
/// master's samples that reach it.
struct Peer {
    name: &'static str,
    session: zenoh::Session,
    heard: Arc<AtomicU64>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Peer {
    fn open(name: &'static str, config: Option<&Path>, endpoints: &[String]) -> Peer {
        let mut c = config.map_or_else(zenoh::Config::default, |p| zenoh::Config::from_file(p).unwrap());
        c.insert_json5("mode", "\"peer\"").unwrap();
        c.insert_json5("scouting/multicast/enabled", "false").unwrap();
        c.insert_json5("listen/endpoints", "[]").unwrap();
        c.insert_json5("connect/endpoints", &serde_json::to_string(endpoints).unwrap()).unwrap();
        let session = zenoh::open(c).wait().unwrap_or_else(|e| panic!("{name}: cannot open a session: {e}"));
        let heard = Arc::new(AtomicU64::new(0));
        let id = run_id(RUN);
        let counter = heard.clone();
        let subscriber = session
            .declare_subscriber(format!("teleop/{RUN}/m2s/rx"))
            .callback(move |sample| {
                let ok = matches!(
                    common::wire::decode(&sample.payload().to_bytes()),
                    Ok(Message::Master(w)) if w.run_id == id && w.seq < MARKER_SEQ
                );
                if ok {
                    counter.fetch_add(1, Ordering::Relaxed);
                }
            })
            .wait()
            .unwrap();
        Peer { name, session, heard, _subscriber: subscriber }
    }

    fn peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    /// Publishes with congestion control "block": the sender itself never drops a sample.
    fn put(&self, key: &str, bytes: Vec<u8>) {
        self.session.put(key, bytes).congestion_control(zenoh::qos::CongestionControl::Block).wait().unwrap();
    }
}

/// How many of a sender's `steps` samples (one per `STEP_S` from stamp 0) arrive no
/// later than its last step, under `delay(stamp)`.
fn due(steps: u64, delay: impl Fn(f64) -> f64) -> u64 {
    let end = (steps - 1) as f64 * STEP_S;
    (0..steps).filter(|k| *k as f64 * STEP_S + delay(*k as f64 * STEP_S) <= end).count() as u64
}

#[test]
fn mutual_tls_run_keeps_out_peers_without_a_valid_certificate() {
    let _one = exclusive();
    let t0 = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let (logs, out) = (dir.path(), |role: &str| dir.path().join(role));
    let pki = dir.path().join("pki");
    std::fs::create_dir(&pki).unwrap();
    let (ca, ca_pem) = make_ca(&pki, "teleop-ca");
    let (other_ca, _) = make_ca(&pki, "other-ca");
    let config = |role: &str| zenoh_config(&pki, role, &ca_pem, Some(&make_leaf(&pki, role, &ca)), true);
    let (emu_cfg, slave_cfg, master_cfg, trusted_cfg) =
        (config("emulator"), config("slave"), config("master"), config("trusted"));
    // The stranger trusts the run's CA but shows a certificate of its own CA; the
    // certificate-less one trusts the run's CA and connects without mTLS.
    let stranger_cfg = zenoh_config(&pki, "stranger", &ca_pem, Some(&make_leaf(&pki, "stranger", &other_ca)), true);
    let no_cert_cfg = zenoh_config(&pki, "no-cert", &ca_pem, None, false);

    let (pe, ps, pm) = (free_port(), free_port(), free_port());
    let scen = scenario("paper-nominal.toml").display().to_string();
    let args = |role: &str, cfg: &Path, listen: u16, connect: &[u16], duration: bool| {
        let mut a = vec![scen.clone(), s("--run"), s(RUN), s("--out"), out(role).display().to_string()];
        a.extend([s("--handshake-timeout"), s("20"), s("--zenoh-config"), cfg.display().to_string()]);
        a.extend([s("--listen"), tls(listen)]);
        a.extend(connect.iter().flat_map(|&p| [s("--connect"), tls(p)]));
        if duration {
            a.extend([s("--duration"), DURATION_S.to_string(), s("--step"), STEP_S.to_string()]);
        }
        a
    };
    let mut emulator = spawn("emulator", &bin("channel-emulator"), &args("emulator", &emu_cfg, pe, &[], false), logs);
    wait_for_log(&emulator, "channel emulator waiting");
    let mut slave = spawn("slave", &bin("slave"), &args("slave", &slave_cfg, ps, &[pe], true), logs);
    wait_for_log(&slave, "slave waiting for its peers");
    let mut master = spawn("master", &bin("master"), &args("master", &master_cfg, pm, &[ps, pe], true), logs);

    // The trusted peer connects to the emulator and learns the others by gossip.
    let trusted = Peer::open("trusted peer", Some(&trusted_cfg), &[tls(pe)]);
    let all_tls: Vec<String> = [pe, ps, pm].iter().map(|&p| tls(p)).collect();
    let strangers = [
        Peer::open("wrong-CA stranger", Some(&stranger_cfg), &all_tls),
        Peer::open("plain-TCP stranger", None, &[pe, ps, pm].map(endpoint)),
        Peer::open("no-certificate stranger", Some(&no_cert_cfg), &all_tls),
    ];

    // The run's start instant, to stamp the strangers' samples at its present.
    let start_ns = under_way(&master);
    let run_end_ns = start_ns + (DURATION_S * 1e9) as i64;
    // Connected to all three (the slave and master by gossip) before anyone sends.
    wait_until(|| trusted.peers() == 3, Duration::from_secs(10), "the trusted peer to connect to all three processes");

    let other_id = run_id("tls-other");
    let own_id = run_id(RUN);
    let keys = |dir: &str| [format!("teleop/{RUN}/{dir}/tx"), format!("teleop/{RUN}/{dir}/rx")];
    let (m2s, s2m) = (keys("m2s"), keys("s2m"));
    let (mut stranger_puts, mut trusted_puts, mut rounds) = (0u64, 0u64, 0u64);
    let mut stranger_peers = 0usize;
    while rounds < ROUNDS && now_ns() < run_end_ns - 1_000_000_000 {
        let k = rounds;
        // Stamped 0.4 s back from now, a delay the run itself has: fresh enough to be taken.
        let stamp_ns = now_ns() - start_ns - 400_000_000;
        let marker = Sample {
            run_id: own_id,
            seq: MARKER_SEQ + k,
            stamp_ns,
            joints: common::sample::PerJoint::from_buf([common::sample::JointSample {
                x: MARKER_X,
                v: 0.0,
                force: 0.0,
                words: [0.0; 6],
            }]),
            delay_in_ns: 400_000_000,
            sync: Default::default(),
        };
        for p in &strangers {
            for key in &m2s {
                p.put(key, encode(&Message::Master(marker.clone())));
                p.put(key, vec![1u8, 0, 0]);
            }
            for key in &s2m {
                p.put(key, encode(&Message::Slave(marker.clone())));
                p.put(key, vec![7u8; 61]);
            }
            stranger_puts += 8;
        }
        // Well-formed samples of another run: counted, never used, by emulator and slave.
        let foreign = Sample { run_id: other_id, ..marker.clone() };
        for key in &m2s {
            trusted.put(key, encode(&Message::Master(foreign.clone())));
        }
        trusted_puts += 1;
        if k % 20 == 0 {
            stranger_peers += strangers.iter().map(Peer::peers).sum::<usize>();
        }
        rounds += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(rounds >= 20, "only {rounds} rounds of sending fitted into the run");
    let trusted_peers = trusted.peers();

    let deadline = Instant::now() + Duration::from_secs(40);
    expect_success(&mut master, deadline);
    expect_success(&mut slave, deadline);
    expect_success(&mut emulator, deadline);
    let run_s = t0.elapsed().as_secs_f64();
    stranger_peers += strangers.iter().map(Peer::peers).sum::<usize>();
    let heard: Vec<(&str, u64)> = strangers.iter().map(|p| (p.name, p.heard.load(Ordering::Relaxed))).collect();
    let trusted_heard = trusted.heard.load(Ordering::Relaxed);
    for p in strangers.into_iter().chain([trusted]) {
        let _ = p.session.close().wait();
    }
    eprintln!(
        "{rounds} rounds: strangers sent {stranger_puts} samples, the trusted peer {trusted_puts} per key; \
         processes done after {run_s:.1} s"
    );
    eprintln!("trusted peer: {trusted_peers} peers, heard {trusted_heard} of the run's samples; strangers: {heard:?}");

    // Each stranger did reach every process's TLS listener, and was turned away there for
    // its own reason (zenoh-link-tls logs the rustls error at warn level).
    for p in [&master, &slave, &emulator] {
        let log = p.log_text();
        for (who, reason) in [
            ("wrong-CA stranger", "invalid peer certificate: UnknownIssuer"),
            // The first bytes of a zenoh frame read as a TLS record header: InvalidContentType
            // or UnknownProtocolVersion, depending on the frame's length.
            ("plain-TCP stranger", "received corrupt message of type"),
            ("no-certificate stranger", "peer sent no certificates"),
        ] {
            assert!(log.contains(reason), "the {} log does not show the {who} rejected (`{reason}`)", p.name);
        }
    }
    // The strangers never had a peer nor heard a sample; the trusted peer had and did.
    assert_eq!(stranger_peers, 0, "a stranger got a peer");
    assert!(heard.iter().all(|(_, n)| *n == 0), "a stranger received the run's samples: {heard:?}");
    // (It had all three before sending; at the end at least one: in one run of about twenty
    // one of its three links had closed by then, for a reason not established.)
    assert!(trusted_peers >= 1 && trusted_heard > 200, "trusted: {trusted_peers} peers, heard {trusted_heard}");

    // Nothing the strangers sent reached anyone: no garbage counted anywhere, nothing
    // beyond the master's and the slave's own samples, no marker in an inbox; and, on the
    // master-to-slave keys only, the trusted peer's samples of another run are counted (so
    // the counters would have shown the strangers'), no more than it sent. Not always all
    // of them: zenoh-link-tls may lose samples on a link with traffic both ways, as the
    // trusted peer's with the emulator, even with congestion control "block"
    // (docs/src/guide/tls.md); TCP does not.
    let meta = |role: &str| read_meta(&out(role).join("meta.json"));
    let (mm, sm) = (meta("master"), meta("slave"));
    let emu = read_emulator(&out("emulator").join("emulator.json"));
    eprintln!("master meta: {mm:?}\nslave meta: {sm:?}\nemulator: {emu:?}");
    for (name, side) in [("master", &mm), ("slave", &sm)] {
        let counts = (side.dropped_undecodable, side.dropped_wrong_kind);
        assert_eq!(counts, (0, 0), "{name} dropped_undecodable, dropped_wrong_kind: {side:#?}");
    }
    assert_eq!(mm.dropped_other_run, 0, "{mm:?}");
    assert_eq!(emu.s2m.other_run, 0, "{emu:?}");
    for (dir, e, sender) in [("m2s", &emu.m2s, &mm), ("s2m", &emu.s2m, &sm)] {
        assert_eq!(e.undecodable, 0, "emulator {dir}: {e:?}");
        assert!(e.received - e.other_run <= sender.steps_run as u64, "emulator {dir}: {e:?}");
        assert_eq!(e.forwarded, e.received - e.other_run - e.lost - e.blacked_out, "emulator {dir}: {e:?}");
    }
    for (what, n) in [("emulator m2s", emu.m2s.other_run), ("slave", sm.dropped_other_run)] {
        eprintln!("{what}: counted {n} foreign samples of the trusted peer's {trusted_puts}");
        assert!(
            n as f64 >= 0.5 * trusted_puts as f64 && n <= trusted_puts,
            "{what} counted {n} foreign samples of the trusted peer's {trusted_puts}"
        );
    }
    for (role, lane) in [("master", &emu.s2m), ("slave", &emu.m2s)] {
        let side = if role == "master" { &mm } else { &sm };
        assert!(side.received - side.dropped_other_run <= lane.forwarded, "{role}: {side:?}");
        let inbox = InboxRow::read(&std::fs::read_to_string(out(role).join("inbox.csv")).unwrap()).unwrap();
        assert!(
            inbox.iter().all(|r| r.x != MARKER_X && r.seq < MARKER_SEQ),
            "a stranger's sample is in the {role} inbox"
        );
        // Each side's trajectory is exactly the one its inbox gives.
        tests::replays_identically(&out(role), logs);
    }

    // The run itself, over TLS: complete, each side received most of what was due, the
    // delays are the emulator's and the trajectories the simulation's. These bounds are
    // looser than the fidelity tests' (90 % received, 2 ms): this test is about who may
    // connect, and a machine busy with other real-time runs starves the processes,
    // whose publishers then drop samples (congestion control "drop", on purpose).
    let sim = {
        let mut sc = common::scenario::Scenario::load(Path::new(&scen)).unwrap();
        sc.set_timing(DURATION_S, STEP_S).unwrap();
        common::sim::simulate(&sc, &[common::scheme::Scheme::PROPOSED])
    };
    for (role, side, other) in [("master", &mm, &sm), ("slave", &sm, &mm)] {
        assert!(side.completed, "{role}: {side:#?}");
        let sent = other.steps_run as u64;
        let could = due(sent, nominal_delay);
        let got = side.received - side.dropped_other_run;
        eprintln!("{role}: received {got} of the other's {sent} samples ({could} due before the end)");
        assert!(got as f64 >= 0.5 * could as f64, "{role} received {got} of the {could} samples due");
        // The measured delay follows the injected 0.4 + 0.2 sin(t) (p90, not the max: a
        // scheduling stall delays some samples for real).
        let rows = SideRow::read(&std::fs::read_to_string(out(role).join("trace.csv")).unwrap()).unwrap();
        let mut errs: Vec<f64> = rows
            .iter()
            .filter(|r| r.t_s >= 1.0 && r.measured_delay_s.is_finite())
            .map(|r| (r.measured_delay_s - nominal_delay(r.t_s - r.measured_delay_s)).abs())
            .collect();
        let late_steps = ((DURATION_S - 1.0) / STEP_S) as usize;
        assert!(errs.len() > late_steps * 9 / 10, "{role}: {} steps after 1 s with a measured delay", errs.len());
        errs.sort_by(f64::total_cmp);
        let (p50, p90) = (percentile(&errs, 0.5), percentile(&errs, 0.9));
        eprintln!("{role}: |measured - injected delay| p50 {:.2} ms, p90 {:.2} ms", p50 * 1e3, p90 * 1e3);
        assert!(p50 <= 0.005 && p90 <= 0.050, "{role}: measured delay off the profile: p50 {p50}, p90 {p90}");
        let worst = rows
            .iter()
            .zip(sim.runs[0].rows())
            .map(|(r, s)| (r.x - if role == "master" { s.master.x } else { s.slave.x }).abs())
            .fold(0.0, f64::max);
        eprintln!("{role}: strays at most {worst:.2e} rad from the simulation");
        assert!(worst < 0.02, "{role}: strays {worst} rad from the simulation");
    }
    eprintln!("test done after {:.1} s", t0.elapsed().as_secs_f64());
}
