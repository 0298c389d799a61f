//! Forged samples against the real processes (issue 15): during a plain-TCP run through
//! the emulator, a test client that holds a Zenoh session of its own publishes, on each
//! receive key, fresh well-formed samples of the run built from the genuine ones it
//! hears: a position 1000 times the limit, a velocity beyond the limit, a jump within
//! the limits, a stamp 30 ms ahead. Each must be dropped in the right counter, no
//! genuine sample may be lost because of it, each side's trajectory must be exactly the
//! one it would have run without them, and replay must be identical. About 10 s.

use common::gate::{Limits, Verdict};
use common::output::{read_inbox, read_side_trace, InboxRow};
use common::wire::{decode, encode, Message, WireSample};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tests::{bin, endpoint, exclusive, free_port, json, run_to_end, wait_until, Proc};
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
    fn forge(self, g: &WireSample, now: i64, seq: u64) -> WireSample {
        let l = Limits::default().master;
        let (mut f, ms) = (WireSample { seq, ..*g }, 1_000_000);
        match self {
            Kind::Position => f.x = 1000.0 * l.position_rad,
            Kind::Velocity => f.v = 1.5 * l.velocity_rad_s,
            // 10 ms after the genuine sample, where it would be, plus 0.4 rad (0.5 rad
            // against a real 0.1): inside the limits, far outside the continuity envelope
            // (a dt^2 / 2 + tolerance = 0.06 rad at 10 ms).
            Kind::Jump => {
                f.stamp_ns = g.stamp_ns + 10 * ms;
                f.x = g.x + g.v * 0.010 + 0.4;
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
}

fn side_args(dir: &Path, role: &str, ports: [u16; 3]) -> Vec<String> {
    let [pm, ps, pe] = ports;
    let mut a = vec![
        dir.join("nominal-6s.toml").display().to_string(),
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
    read_inbox(&std::fs::read_to_string(dir.join("inbox.csv")).unwrap(), 0).unwrap()
}

fn replay(dir: &Path, logs: &Path) -> String {
    let (status, log) =
        run_to_end(&bin("teleop"), &[s("replay"), dir.display().to_string()], logs, "replay", Duration::from_secs(30));
    assert!(status.success() && log.contains("identical"), "replay of {}: {log}", dir.display());
    log
}

/// A copy of a side's folder without the forged rows of its inbox: the run as it would
/// have been had the forger never spoken (same genuine arrivals, same steps).
fn without_forgeries(side: &Path, to: &Path) -> PathBuf {
    std::fs::create_dir_all(to).unwrap();
    for f in ["meta.json", "scenario.toml", "trace.csv"] {
        std::fs::copy(side.join(f), to.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(side.join("inbox.csv")).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| l.split(',').nth(3).and_then(|q| q.parse::<u64>().ok()).is_none_or(|q| q < MARKER_SEQ))
        .collect();
    std::fs::write(to.join("inbox.csv"), kept.join("\n") + "\n").unwrap();
    to.to_path_buf()
}

#[test]
fn forged_samples_are_dropped_in_the_right_counter_and_change_nothing() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let ports = [free_port(), free_port(), free_port()];
    // paper-nominal (every key at its default), 6 s.
    std::fs::write(dir.path().join("nominal-6s.toml"), SCENARIO).unwrap();
    let mut procs: Vec<Proc> = ["emulator", "slave", "master"]
        .iter()
        .map(|&role| {
            let exe = bin(if role == "emulator" { "channel-emulator" } else { role });
            Proc::spawn(role, &exe, &side_args(dir.path(), role, ports), dir.path())
        })
        .collect();

    // The forger: connected to all three, listening to what each side sends (tx) and
    // receives (rx), and answering a genuine rx sample with a forged copy on the same key.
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
    let reference = common::sim::simulate(&nominal, &[common::node::Scheme::Proposed]);
    for (d, role) in ["slave", "master"].into_iter().enumerate() {
        let side = dir.path().join(role);
        let meta = json(&side.join("meta.json"));
        let n = |k: &str| meta[k].as_u64().unwrap_or_else(|| panic!("{k} in {meta}"));
        eprintln!(
            "{role}: implausible {}, jump {}, bad stamp {}, stale {}, peer faults {}, safe entries {}",
            n("dropped_implausible"),
            n("dropped_jump"),
            n("dropped_bad_stamp"),
            n("dropped_stale"),
            n("peer_faults"),
            n("safe_entries")
        );
        assert_eq!(meta["completed"], true, "{meta}");
        assert_eq!(
            (n("dropped_implausible"), n("dropped_jump"), n("dropped_bad_stamp"), n("peer_faults")),
            (2, 1, 1, 0),
            "{role}: {meta}"
        );
        // Each forgery is in the inbox with the verdict of its kind; every genuine sample
        // was accepted, or was stale against an earlier genuine one (no forgery was ever
        // the freshest: none was accepted).
        let rows = inbox(&side);
        for &(seq, kind) in &sent[d] {
            let row =
                rows.iter().find(|r| r.sample.seq == seq).unwrap_or_else(|| panic!("{role}: {kind:?} not received"));
            assert_eq!(row.verdict, kind.verdict(), "{role}: {kind:?}: {row:?}");
        }
        let genuine: Vec<&InboxRow> = rows.iter().filter(|r| r.sample.seq < MARKER_SEQ).collect();
        let stale = genuine.iter().filter(|r| r.verdict == Verdict::Stale).count() as u64;
        assert!(genuine.iter().all(|r| matches!(r.verdict, Verdict::Accepted | Verdict::Stale)), "{role}");
        assert_eq!(stale, n("dropped_stale"), "{role}");
        assert!(genuine.len() > 3000, "{role}: {} genuine samples", genuine.len());
        // Replay is identical, and so is the run without the forgeries: the trajectory
        // is exactly the one the genuine samples give.
        replay(&side, dir.path());
        replay(&without_forgeries(&side, &dir.path().join(format!("{role}-clean"))), dir.path());
        let trace = read_side_trace(&std::fs::read_to_string(side.join("trace.csv")).unwrap()).unwrap();
        let worst = trace
            .iter()
            .zip(&reference.runs[0].rows)
            .map(|(r, sim)| (r.values[1] - if role == "master" { sim.master.x } else { sim.slave.x }).abs())
            .fold(0.0, f64::max);
        // Against the simulation only a sanity bound: the networked run's own distance
        // from it is the machine's (1e-3 on a quiet one, 1.5e-2 with three builds
        // running beside it); the run without forgeries above is the exact reference.
        // Issue 15's single forgery put the master 15.6 rad off.
        eprintln!("{role}: at most {worst:.2e} rad from the simulation");
        assert!(worst < 0.1, "{role} strays {worst} rad from the simulation");
    }
}
