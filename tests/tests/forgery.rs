//! Forged samples against the real processes: during a plain-TCP run through
//! the emulator, a test client that holds a Zenoh session of its own publishes, on each
//! receive key, fresh well-formed samples of the run built from the genuine ones it
//! hears: a position 1000 times the limit, a velocity beyond the limit, a jump within
//! the limits, a stamp 30 ms ahead. Each must be dropped in the right counter, no
//! genuine sample may be lost because of it, each side's trajectory must be exactly the
//! one it would have run without them, and replay must be identical. About 10 s.

use common::gate::{Limits, Verdict};
use common::output::{InboxRow, Record, RecordWriter, SideRow};
use common::wire::{decode, encode, Message};
use common::Sample;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tests::{bin, endpoint, exclusive, free_port, read_meta, spawn, wait_until, Proc};
use zenoh::Wait;

fn s(v: &str) -> String {
    v.to_string()
}

/// Forged samples carry sequence numbers from here, so that the inbox tells them apart.
const MARKER_SEQ: u64 = 1 << 60;
const RUN: &str = "forge";
const SCENARIO: &str = "duration_s = 6.0\n";

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Position,
    Velocity,
    Jump,
    Future,
}

impl Kind {
    const ALL: [Kind; 4] = [Kind::Position, Kind::Velocity, Kind::Jump, Kind::Future];

    fn verdict(self) -> Verdict {
        match self {
            Kind::Position | Kind::Velocity => Verdict::Implausible,
            Kind::Jump => Verdict::Jump,
            Kind::Future => Verdict::Future,
        }
    }

    /// The forged copy of `g`, the genuine sample just heard on the receive key, with
    /// `now` the freshest stamp heard on the sender's key (its clock, now).
    fn forge(self, g: &Sample, now: i64, seq: u64) -> Sample {
        let l = Limits::default().master[0];
        let (mut f, ms) = (Sample { seq, ..g.clone() }, 1_000_000);
        match self {
            Kind::Position => f.joints[0].x = 1000.0 * l.position_rad,
            Kind::Velocity => f.joints[0].v = 1.5 * l.velocity_rad_s,
            // 10 ms after the genuine sample, where it would be, plus 0.4 rad (0.5 rad
            // against a real 0.1): inside the limits, far outside the continuity envelope
            // (a dt^2 / 2 + tolerance = 0.06 rad at 10 ms).
            Kind::Jump => {
                f.stamp_ns = g.stamp_ns + 10 * ms;
                f.joints[0].x = g.first().x + g.first().v * 0.010 + 0.4;
            }
            Kind::Future => f.stamp_ns = now + 30 * ms,
        }
        f
    }
}

#[derive(Debug, Default)]
struct Forger {
    /// Per direction (m2s, s2m): forgeries still to send, and what was sent.
    todo: [Vec<Kind>; 2],
    sent: [Vec<(u64, Kind)>; 2],
    heard: [u64; 2],
    now: [i64; 2],
    /// Until when (wall time) every genuine sample is answered with [`FLOOD`] forged
    /// ones: a time, not a count, so that a forger slowed by a loaded machine (each
    /// answer is 12 puts from inside the callback) floods as long as a fast one.
    flood_until: [Option<Instant>; 2],
    flooded: [u64; 2],
}

/// Forged samples (x = 1000 times the limit) per genuine one during a flood: more than
/// `fault_after`, so that the receiver sees them in a row.
const FLOOD: u64 = 12;

fn side_args(dir: &Path, role: &str, ports: [u16; 3]) -> Vec<String> {
    let [pm, ps, pe] = ports;
    let mut a = vec![
        dir.join("scenario.toml").display().to_string(),
        s("--run"),
        s(RUN),
        s("--out"),
        dir.join(role).display().to_string(),
    ];
    a.extend(match role {
        "emulator" => vec![s("--listen"), endpoint(pe)],
        "slave" => vec![s("--listen"), endpoint(ps), s("--connect"), endpoint(pe)],
        _ => vec![s("--listen"), endpoint(pm), s("--connect"), endpoint(ps), s("--connect"), endpoint(pe)],
    });
    a
}

fn inbox(dir: &Path) -> Vec<InboxRow> {
    InboxRow::read(&std::fs::read_to_string(dir.join("inbox.csv")).unwrap()).unwrap()
}

/// A copy of a side's folder without the forged rows of its inbox: the run as it would
/// have been had the forger never spoken (same genuine arrivals, same steps).
fn without_forgeries(side: &Path, to: &Path) -> PathBuf {
    std::fs::create_dir_all(to).unwrap();
    for f in ["meta.json", "scenario.toml", "trace.csv"] {
        std::fs::copy(side.join(f), to.join(f)).unwrap();
    }
    let mut w = RecordWriter::new(std::fs::File::create(to.join("inbox.csv")).unwrap()).unwrap();
    for row in inbox(side).iter().filter(|r| r.seq < MARKER_SEQ) {
        w.write(row).unwrap();
    }
    w.finish().unwrap();
    to.to_path_buf()
}

/// Emulator, slave and master of the run `RUN` on `scenario_text`, outputs in `dir`.
fn spawn_run(dir: &Path, scenario_text: &str, ports: [u16; 3]) -> Vec<Proc> {
    std::fs::write(dir.join("scenario.toml"), scenario_text).unwrap();
    ["emulator", "slave", "master"]
        .iter()
        .map(|&role| {
            let exe = bin(if role == "emulator" { "channel-emulator" } else { role });
            spawn(role, &exe, &side_args(dir, role, ports), dir)
        })
        .collect()
}

type Subscribers = Vec<zenoh::pubsub::Subscriber<()>>;

/// The forger: connected to all three, listening to what each side sends (tx) and
/// receives (rx), and answering a genuine rx sample with forged copies on the same key.
fn start_forger(ports: [u16; 3]) -> (zenoh::Session, Arc<Mutex<Forger>>, Subscribers) {
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let all: Vec<String> = ports.iter().map(|&p| format!("\"{}\"", endpoint(p))).collect();
    config.insert_json5("connect/endpoints", &format!("[{}]", all.join(","))).unwrap();
    let session = zenoh::open(config).wait().unwrap();
    let forger = Arc::new(Mutex::new(Forger::default()));
    let mut subs = Vec::new();
    for (d, dir_name) in ["m2s", "s2m"].iter().enumerate() {
        let f = forger.clone();
        subs.push(
            session
                .declare_subscriber(format!("teleop/{RUN}/{dir_name}/tx"))
                .callback(move |sample| {
                    if let Ok(Message::Master(w) | Message::Slave(w)) = decode(&sample.payload().to_bytes()) {
                        let mut f = f.lock().unwrap();
                        f.now[d] = f.now[d].max(w.stamp_ns);
                    }
                })
                .wait()
                .unwrap(),
        );
        let key = format!("teleop/{RUN}/{dir_name}/rx");
        let publisher = session.declare_publisher(key.clone()).wait().unwrap();
        let f = forger.clone();
        subs.push(
            session
                .declare_subscriber(key)
                .callback(move |sample| {
                    let Ok(m) = decode(&sample.payload().to_bytes()) else { return };
                    let (Message::Master(g) | Message::Slave(g)) = m else { return };
                    if g.seq >= MARKER_SEQ {
                        return; // our own
                    }
                    let mut f = f.lock().unwrap();
                    f.heard[d] += 1;
                    if f.flood_until[d].is_some_and(|until| Instant::now() < until) {
                        for _ in 0..FLOOD {
                            let seq = MARKER_SEQ + (1 << 40) + f.flooded[d];
                            let forged = Kind::Position.forge(&g, f.now[d], seq);
                            let bytes = encode(&if d == 0 { Message::Master(forged) } else { Message::Slave(forged) });
                            publisher.put(bytes).wait().unwrap();
                            f.flooded[d] += 1;
                        }
                    }
                    let Some(kind) = f.todo[d].pop() else { return };
                    let seq = MARKER_SEQ + f.sent[d].len() as u64;
                    let forged = kind.forge(&g, f.now[d], seq);
                    let bytes = encode(&if d == 0 { Message::Master(forged) } else { Message::Slave(forged) });
                    publisher.put(bytes).wait().unwrap();
                    f.sent[d].push((seq, kind));
                })
                .wait()
                .unwrap(),
        );
    }
    (session, forger, subs)
}

#[test]
fn forged_samples_are_dropped_in_the_right_counter_and_change_nothing() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let ports = [free_port(), free_port(), free_port()];
    // paper-nominal (every key at its default), 6 s.
    let mut procs = spawn_run(dir.path(), SCENARIO, ports);
    let (session, forger, subs) = start_forger(ports);
    // Samples flow both ways (from 0.4 s of run time); then one forgery per direction
    // every 200 samples heard (about 0.2 s), each kind once.
    let heard = |f: &Arc<Mutex<Forger>>| f.lock().unwrap().heard;
    wait_until(|| heard(&forger).iter().all(|&n| n > 300), Duration::from_secs(40), "samples on both rx keys");
    for kind in Kind::ALL {
        let base = heard(&forger);
        wait_until(
            || heard(&forger).iter().zip(&base).all(|(n, b)| *n > b + 200),
            Duration::from_secs(20),
            "200 more samples",
        );
        let mut f = forger.lock().unwrap();
        f.todo = [vec![kind], vec![kind]];
    }
    wait_until(
        || forger.lock().unwrap().sent.iter().all(|s| s.len() == Kind::ALL.len()),
        Duration::from_secs(10),
        "every forgery sent",
    );
    for p in &mut procs {
        let status = p.wait_for(Duration::from_secs(40)).unwrap_or_else(|| panic!("{} kept running", p.name));
        assert!(status.success(), "{}: {}", p.name, p.log_text());
    }
    drop(subs);
    let _ = session.close().wait();
    let sent = std::mem::take(&mut forger.lock().unwrap().sent);

    let nominal = common::scenario::Scenario::from_toml(SCENARIO, "nominal-6s", Path::new("."), "nominal").unwrap();
    let reference = common::sim::simulate(&nominal, &[common::scheme::Scheme::PROPOSED]);
    for (d, role) in ["slave", "master"].into_iter().enumerate() {
        let side = dir.path().join(role);
        let meta = read_meta(&side.join("meta.json"));
        let counts = (meta.dropped_implausible, meta.dropped_jump, meta.dropped_bad_stamp, meta.dropped_stale);
        eprintln!(
            "{role}: implausible, jump, bad stamp, stale {counts:?}, peer faults {}, safe entries {}",
            meta.peer_faults, meta.safe_entries
        );
        assert!(meta.completed, "{meta:?}");
        // Each forgery is in the inbox with the verdict of its kind, counted in its
        // counter; no genuine sample was taken for a forgery, and none was stale or old
        // because of one (none was accepted, so none was ever the freshest): whatever
        // genuine samples are old or stale came so from the channel (a loaded machine
        // delivers some over a second late).
        let rows = inbox(&side);
        // The gate judges staleness before continuity: a jump forgery that a machine
        // stall delivers after a fresher genuine sample was accepted is stale, and
        // dropped as such. Only then is `stale` the right verdict for it.
        let mut overtaken = 0;
        for &(seq, kind) in &sent[d] {
            let row = rows.iter().find(|r| r.seq == seq).unwrap_or_else(|| panic!("{role}: {kind:?} not received"));
            let fresher_before = || {
                rows.iter().any(|g| {
                    g.seq < MARKER_SEQ
                        && g.verdict == Verdict::Accepted
                        && g.recv_ns <= row.recv_ns
                        && g.stamp_ns >= row.stamp_ns
                })
            };
            if kind == Kind::Jump && row.verdict == Verdict::Stale && fresher_before() {
                eprintln!("{role}: the jump forgery arrived after a fresher genuine sample: stale");
                overtaken += 1;
                continue;
            }
            assert_eq!(row.verdict, kind.verdict(), "{role}: {kind:?}: {row:?}");
        }
        let genuine: Vec<&InboxRow> = rows.iter().filter(|r| r.seq < MARKER_SEQ).collect();
        let count = |v: Verdict| genuine.iter().filter(|r| r.verdict == v).count() as u64;
        assert!(genuine.iter().all(|r| !r.verdict.is_forgery()), "{role}: a genuine sample was taken for a forgery");
        assert_eq!(
            (counts, meta.peer_faults),
            ((2, 1 - overtaken, 1 + count(Verdict::Old), count(Verdict::Stale) + overtaken), 0),
            "{role}: {meta:?}"
        );
        // (About 4600 due; a machine loaded with other work delivered as few as 1859.)
        assert!(genuine.len() > 1000, "{role}: {} genuine samples", genuine.len());
        // Replay is identical, and so is the run without the forgeries: the trajectory
        // is exactly the one the genuine samples give.
        tests::replays_identically(&side, dir.path());
        tests::replays_identically(&without_forgeries(&side, &dir.path().join(format!("{role}-clean"))), dir.path());
        let trace = SideRow::read(&std::fs::read_to_string(side.join("trace.csv")).unwrap()).unwrap();
        let worst = trace
            .iter()
            .zip(reference.runs[0].rows())
            .map(|(r, sim)| (r.x - if role == "master" { sim.master.x } else { sim.slave.x }).abs())
            .fold(0.0, f64::max);
        // Against the simulation only a sanity bound: the networked run's own distance
        // from it depends on the machine's load; the run without the forgeries above is
        // the exact reference. A forgery that got through would put a side far off.
        assert!(worst < 0.5, "{role} strays {worst} rad from the simulation");
    }
}

/// The fault runs' scenario (as `faults.rs`): T* = 0.75 s, 0.2 + 0.1 sin t each way, so
/// that the fault and the re-alignment fit in the run.
const FAULT_SCENARIO: &str = "duration_s = 9.0
scheme = \"proposed\"
[delay]
bound_s = 0.75
m2s = { kind = \"sine\", mean_s = 0.2, amplitude_s = 0.1, omega_rad_s = 1.0 }
s2m = { kind = \"sine\", mean_s = 0.2, amplitude_s = 0.1, omega_rad_s = 1.0 }
";

/// The steps (run time, s) at which a side's trace enters and leaves safe mode.
fn safe_stretches(side: &Path) -> (Vec<f64>, Vec<f64>) {
    let rows = SideRow::read(&std::fs::read_to_string(side.join("trace.csv")).unwrap()).unwrap();
    let (mut enter, mut leave, mut was) = (Vec::new(), Vec::new(), false);
    for r in &rows {
        let t = r.telemetry();
        if t.safe != was {
            (if t.safe { &mut enter } else { &mut leave }).push(t.t_ns as f64 * 1e-9);
        }
        was = t.safe;
    }
    (enter, leave)
}

#[test]
fn a_sustained_forgery_is_a_peer_fault_and_the_run_recovers() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let ports = [free_port(), free_port(), free_port()];
    let mut procs = spawn_run(dir.path(), FAULT_SCENARIO, ports);
    let (session, forger, subs) = start_forger(ports);
    // From about 2 s of run time, for 1 s of wall time: every genuine master sample the slave
    // gets is followed by 12 forged ones (x = 10^4 rad).
    let heard = |f: &Arc<Mutex<Forger>>| f.lock().unwrap().heard;
    wait_until(|| heard(&forger)[0] > 1500, Duration::from_secs(40), "1500 samples on m2s/rx");
    let until = Instant::now() + Duration::from_secs(1);
    forger.lock().unwrap().flood_until[0] = Some(until);
    wait_until(|| Instant::now() > until, Duration::from_secs(5), "the flood to end");
    for p in &mut procs {
        let status = p.wait_for(Duration::from_secs(40)).unwrap_or_else(|| panic!("{} kept running", p.name));
        assert!(status.success(), "{}: {}", p.name, p.log_text());
    }
    drop(subs);
    let _ = session.close().wait();
    let flooded = forger.lock().unwrap().flooded[0];

    let slave = dir.path().join("slave");
    let meta = read_meta(&slave.join("meta.json"));
    let rows = inbox(&slave);
    let forged: Vec<&InboxRow> = rows.iter().filter(|r| r.seq >= MARKER_SEQ).collect();
    let (first, last) = (forged[0].recv_ns as f64 * 1e-9, forged[forged.len() - 1].recv_ns as f64 * 1e-9);
    let (enter, leave) = safe_stretches(&slave);
    let (m_enter, m_leave) = safe_stretches(&dir.path().join("master"));
    eprintln!(
        "{flooded} forged sent, {} received from {first:.3} s to {last:.3} s; slave safe {enter:?} -> {leave:?}, master {m_enter:?} -> {m_leave:?}; {meta:?}",
        forged.len()
    );
    assert!(forged.iter().all(|r| r.verdict == Verdict::Implausible));
    assert_eq!(forged.len() as u64, meta.dropped_implausible);
    assert!(forged.len() as u64 > flooded / 2, "{} of {flooded} forged samples arrived", forged.len());
    // No genuine sample was taken for a forgery (a loaded machine may deliver some late
    // enough to be old or stale).
    assert!(rows.iter().filter(|r| r.seq < MARKER_SEQ).all(|r| !r.verdict.is_forgery()));
    // A peer fault, each logged once (more than one when a clump of ten genuine samples
    // came through between two bursts on a loaded machine); the slave safe from
    // the flood's start to its end, and both sides out of safe mode together after it,
    // re-aligned.
    let faults = meta.peer_faults;
    let log = procs[1].log_text();
    assert!(faults >= 1 && log.matches("peer fault at").count() as u64 == faults, "{meta:?}\n{log}");
    let trace = SideRow::read(&std::fs::read_to_string(slave.join("trace.csv")).unwrap()).unwrap();
    let during = trace.iter().map(|r| r.telemetry()).filter(|t| (first + 0.1..=last).contains(&(t.t_ns as f64 * 1e-9)));
    assert!(during.clone().count() > 500 && during.clone().all(|t| t.safe), "the slave was not safe throughout");
    assert!(leave.last().is_some_and(|&t| t > last), "slave leaves safe mode at {leave:?}, flood until {last}");
    assert_eq!(leave.last(), m_leave.last(), "both sides resume at the same step");
    assert!(enter.len() == leave.len() && m_enter.len() == m_leave.len(), "both end the run out of safe mode");
    for role in ["slave", "master"] {
        let m = read_meta(&dir.path().join(role).join("meta.json"));
        assert!(m.completed, "{m:?}");
        assert!(m.realignments >= 1, "{role}: {m:?}");
        tests::replays_identically(&dir.path().join(role), dir.path());
    }
}
