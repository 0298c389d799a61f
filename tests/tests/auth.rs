//! Authenticated samples against the real processes: during a plain-TCP run through the
//! emulator, a test client with a Zenoh session of its own puts, on each key the sides
//! receive on (`m2s/rx`, `s2m/rx`) and on each key the emulator takes (`m2s/tx`,
//! `s2m/tx`), 100 well-formed samples of the run in a row, copies of the genuine ones
//! it hears stamped 10 s ahead of the sender's clock, with no attachment, a garbage one,
//! a code under another key, or the genuine sample's own code. With `--auth-key` on
//! every process each one must be counted as unauthenticated where it lands, none may
//! reach a side's gate or inbox, there is no peer fault, and replay is identical; as the
//! control, the same forgery without a key is a peer fault on both sides (safe mode).
//! About 25 s.

use common::gate::Verdict;
use common::output::{InboxRow, Record, SideRow};
use common::wire::{decode, encode, Message};
use common::Sample;
use runtime::health::SafeReason;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tests::{bin, endpoint, exclusive, free_port, read_emulator, read_meta, spawn, wait_until, Meta, Proc};
use zenoh::Wait;

fn s(v: &str) -> String {
    v.to_string()
}

/// Forged samples carry sequence numbers from here, so that an inbox tells them apart.
const MARKER_SEQ: u64 = 1 << 60;
const RUN: &str = "auth";
const SCENARIO: &str = "duration_s = 6.0\n";
/// Forged samples put in a row on each key.
const BURST: usize = 100;
const DIRECTIONS: [&str; 2] = ["m2s", "s2m"];

/// Emulator, slave and master of `RUN` (paper-nominal, 6 s) in `dir`, each with
/// `--auth-key key` when there is one.
fn spawn_run(dir: &Path, ports: [u16; 3], key: Option<&Path>) -> Vec<Proc> {
    std::fs::write(dir.join("scenario.toml"), SCENARIO).unwrap();
    let [pm, ps, pe] = ports;
    ["emulator", "slave", "master"]
        .iter()
        .map(|&role| {
            let mut a = vec![dir.join("scenario.toml").display().to_string(), s("--run"), s(RUN), s("--out")];
            a.push(dir.join(role).display().to_string());
            a.extend(match role {
                "emulator" => vec![s("--listen"), endpoint(pe)],
                "slave" => vec![s("--listen"), endpoint(ps), s("--connect"), endpoint(pe)],
                _ => vec![s("--listen"), endpoint(pm), s("--connect"), endpoint(ps), s("--connect"), endpoint(pe)],
            });
            if let Some(k) = key {
                a.extend([s("--auth-key"), k.display().to_string()]);
            }
            spawn(role, &bin(if role == "emulator" { "channel-emulator" } else { role }), &a, dir)
        })
        .collect()
}

/// What the forger heard per direction: the freshest stamp on the sender's key, the
/// last genuine sample on the receiver's key with its attachment, and how many.
#[derive(Debug, Default)]
struct Heard {
    now_ns: [i64; 2],
    last: [Option<(Sample, Option<Vec<u8>>)>; 2],
    count: [u64; 2],
}

/// The forger's session, connected to all three processes, listening on every sample
/// key; the subscribers live as long as the returned vector.
fn listen(ports: [u16; 3]) -> (zenoh::Session, Arc<Mutex<Heard>>, Vec<zenoh::pubsub::Subscriber<()>>) {
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let all: Vec<String> = ports.iter().map(|&p| format!("\"{}\"", endpoint(p))).collect();
    config.insert_json5("connect/endpoints", &format!("[{}]", all.join(","))).unwrap();
    let session = zenoh::open(config).wait().unwrap();
    let heard = Arc::new(Mutex::new(Heard::default()));
    let mut subs = Vec::new();
    for (d, dir) in DIRECTIONS.iter().enumerate() {
        for hop in ["tx", "rx"] {
            let h = heard.clone();
            let sub = session
                .declare_subscriber(format!("teleop/{RUN}/{dir}/{hop}"))
                .callback(move |sample| {
                    let Ok(Message::Master(g) | Message::Slave(g)) = decode(&sample.payload().to_bytes()) else {
                        return;
                    };
                    if g.seq >= MARKER_SEQ {
                        return; // our own
                    }
                    let mut h = h.lock().unwrap();
                    if hop == "tx" {
                        h.now_ns[d] = h.now_ns[d].max(g.stamp_ns);
                    } else {
                        h.count[d] += 1;
                        h.last[d] = Some((g, sample.attachment().map(|a| a.to_bytes().into_owned())));
                    }
                })
                .wait()
                .unwrap();
            subs.push(sub);
        }
    }
    (session, heard, subs)
}

/// Puts [`BURST`] forged samples in a row on `teleop/RUN/<dir>/<hop>` for each
/// direction and hop: the last genuine sample heard, stamped 10 s after the freshest
/// stamp of its sender, with, in turn, no attachment, a garbage one, a code of the
/// right form under another key, and the genuine sample's own code.
fn forge(session: &zenoh::Session, heard: &Mutex<Heard>) {
    let stranger = common::auth::MacKey::new(&[0x5a; 32]);
    for (d, dir) in DIRECTIONS.iter().enumerate() {
        let (genuine, code, now_ns) = {
            let h = heard.lock().unwrap();
            let (g, code) = h.last[d].clone().expect("a genuine sample heard");
            (g, code, h.now_ns[d])
        };
        for (h, hop) in ["rx", "tx"].iter().enumerate() {
            let key = format!("teleop/{RUN}/{dir}/{hop}");
            let publisher =
                session.declare_publisher(key).congestion_control(zenoh::qos::CongestionControl::Block).wait().unwrap();
            for i in 0..BURST {
                let seq = MARKER_SEQ + (h * BURST + i) as u64;
                let f = Sample { seq, stamp_ns: now_ns + 10_000_000_000, ..genuine.clone() };
                let bytes = encode(&if d == 0 { Message::Master(f) } else { Message::Slave(f) });
                let attachment = match i % 4 {
                    0 => None,
                    1 => Some(vec![1u8; common::auth::ATTACHMENT_BYTES]),
                    2 => Some(stranger.sign(&format!("teleop/{RUN}/{dir}"), &bytes).to_vec()),
                    _ => code.clone(),
                };
                publisher.put(bytes).attachment(attachment).wait().unwrap();
            }
        }
    }
}

/// Runs the three processes (with `key`, if any), forges once samples flow both ways
/// (about 1.5 s of run time), and waits for the end; the outputs are in `dir`.
fn forged_run(dir: &Path, key: Option<&Path>) {
    let ports = [free_port(), free_port(), free_port()];
    let mut procs = spawn_run(dir, ports, key);
    let (session, heard, subs) = listen(ports);
    let counts = || heard.lock().unwrap().count;
    wait_until(|| counts().iter().all(|&n| n > 1000), Duration::from_secs(40), "samples on both rx keys");
    forge(&session, &heard);
    for p in &mut procs {
        let status = p.wait_for(Duration::from_secs(60)).unwrap_or_else(|| panic!("{} kept running", p.name));
        assert!(status.success(), "{}: {}", p.name, p.log_text());
    }
    drop(subs);
    let _ = session.close().wait();
}

fn inbox(side: &Path) -> Vec<InboxRow> {
    InboxRow::read(&std::fs::read_to_string(side.join("inbox.csv")).unwrap()).unwrap()
}

/// How far (rad, the worst step) a side's position strays from the simulation of the
/// run's scenario, the trajectory of a run without a forger.
fn strays_from_simulation(dir: &Path, role: &str) -> f64 {
    let sc = common::scenario::Scenario::load(&dir.join("scenario.toml")).unwrap();
    let sim = common::sim::simulate(&sc, &[common::scheme::Scheme::PROPOSED]);
    let rows = SideRow::read(&std::fs::read_to_string(dir.join(role).join("trace.csv")).unwrap()).unwrap();
    assert!(rows.len() > 5000, "{role}: {} trace rows", rows.len());
    let sim_x = |s: &common::sim::Row| if role == "master" { s.master.x } else { s.slave.x };
    rows.iter().zip(sim.runs[0].rows()).map(|(r, s)| (r.x - sim_x(s)).abs()).fold(0.0, f64::max)
}

/// Seconds a side spent in safe mode because of its peer's samples (a peer fault).
fn forgery_safe_s(meta: &Meta) -> f64 {
    meta.safe_mode.by_reason.get(&SafeReason::Forgery).copied().unwrap_or(0.0)
}

#[test]
fn with_a_key_forged_samples_are_counted_dropped_and_change_nothing_and_without_one_they_fault_the_peer() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("run.key");
    std::fs::write(&key, common::auth::key_file_text(&[0x42; 32])).unwrap();

    // With the key on every process.
    let on: PathBuf = dir.path().join("on");
    std::fs::create_dir_all(&on).unwrap();
    forged_run(&on, Some(&key));
    let emulator = read_emulator(&on.join("emulator").join("emulator.json"));
    eprintln!("emulator: m2s {:?}, s2m {:?}", emulator.m2s, emulator.s2m);
    // The emulator refused every forged sample put on the keys it takes, and the
    // authenticated control and clock messages all passed.
    assert_eq!((emulator.m2s.unauthenticated, emulator.s2m.unauthenticated), (BURST as u64, BURST as u64));
    assert_eq!(emulator.ignored_unauthenticated, 0);
    for role in ["slave", "master"] {
        let side = on.join(role);
        let meta = read_meta(&side.join("meta.json"));
        eprintln!(
            "with a key, {role}: received {}, unauthenticated {}, peer faults {}, safe {:?}",
            meta.received, meta.dropped_unauthenticated, meta.peer_faults, meta.safe_mode.by_reason
        );
        assert!(meta.completed && meta.authenticated, "{meta:?}");
        assert_eq!(meta.dropped_unauthenticated, BURST as u64, "{role}: {meta:?}");
        assert_eq!(meta.ignored_unauthenticated, 0, "{role}: a genuine control or clock message was refused");
        assert_eq!((meta.peer_faults, forgery_safe_s(&meta)), (0, 0.0), "{role}: {meta:?}");
        // Nothing forged reached the gate: every inbox row is a genuine sample, none of
        // them taken for a forgery, and no sample was lost to another check (what came
        // after the loop's last step is received and in no inbox).
        let rows = inbox(&side);
        assert!(rows.iter().all(|r| r.seq < MARKER_SEQ), "{role}: a forged sample is in the inbox");
        assert!(rows.iter().all(|r| !r.verdict.is_forgery()), "{role}: a genuine sample was taken for a forgery");
        assert!(rows.len() as u64 + meta.dropped_unauthenticated <= meta.received, "{role}: {meta:?}");
        let wire = (meta.dropped_undecodable, meta.dropped_other_run, meta.dropped_wrong_kind);
        assert_eq!(wire, (0, 0, 0), "{role}: {meta:?}");
        assert!(rows.len() > 1000, "{role}: {} genuine samples", rows.len());
        // The trajectory is the one without a forger (the TLS test's bound), and the
        // node's on the genuine arrivals alone, step for step.
        let worst = strays_from_simulation(&on, role);
        eprintln!("with a key, {role}: strays at most {worst:.2e} rad from the simulation");
        assert!(worst < 0.02, "{role}: strays {worst} rad from the simulation");
        tests::replays_identically(&side, dir.path());
    }

    // The control: the same forgery, no key anywhere.
    let off = dir.path().join("off");
    std::fs::create_dir_all(&off).unwrap();
    forged_run(&off, None);
    for role in ["slave", "master"] {
        let side = off.join(role);
        let meta = read_meta(&side.join("meta.json"));
        let forged: Vec<InboxRow> = inbox(&side).into_iter().filter(|r| r.seq >= MARKER_SEQ).collect();
        eprintln!(
            "without a key, {role}: {} forged samples in the inbox, peer faults {}, safe mode by forgery {:.3} s (in all {:.3} s, {:?})",
            forged.len(),
            meta.peer_faults,
            forgery_safe_s(&meta),
            meta.safe_mode.total_s,
            meta.safe_mode.by_reason
        );
        assert!(!meta.authenticated && meta.dropped_unauthenticated == 0, "{meta:?}");
        // The forged samples put on the receive key reach the gate, which finds each
        // stamped in the future: ten in a row are a peer fault, and safe mode.
        assert_eq!(forged.len(), BURST, "{role}");
        assert!(forged.iter().all(|r| r.verdict == Verdict::Future), "{role}: {forged:?}");
        assert!(meta.peer_faults >= 1 && forgery_safe_s(&meta) > 0.0, "{role}: {meta:?}");
        eprintln!(
            "without a key, {role}: strays at most {:.2e} rad from the simulation",
            strays_from_simulation(&off, role)
        );
        tests::replays_identically(&side, dir.path());
    }
}
