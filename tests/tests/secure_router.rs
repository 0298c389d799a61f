//! Takes about 5 s: one secure run through two Zenoh routers, 3 s of 500 Hz control plus
//! the 1 s start lead and the handshake, with three Zenoh sessions of the test's own.
//!
//! The router layout of `teleop pki` (docs/src/guide/tls.md, "Through a secure router").
//! `teleop pki --router desk=... --router lab=...` makes the CA, the certificates and the
//! configurations; two real `zenohd` start with theirs as written: `desk`, the master's
//! router, and `lab`, the slave's and the emulator's, which links to `desk`, all over QUIC
//! with mutual TLS. Emulator, slave and master are clients with their generated
//! configurations (`--zenoh-config` only) and carry no access control: the routers alone
//! enforce it. The test signs two more certificates with the same CA: a second `slave`, a
//! client of `lab` as the slave is, and `slave2`, a name no rule knows, a client of
//! `desk`. Every 25 ms each publishes on every key that is not its own the forgeries of
//! the peer-layout test (`acl.rs`: a fresh well-formed sample of the run with a marker
//! position, one 10 s ahead, one of another run, one of the wrong kind, garbage) and a
//! forged clock reply; the second slave also subscribes where only the master may
//! (`s2m/rx`, `clock/request`) and declares a liveliness token in the master's name.
//! None of it may arrive: every `dropped_*` counter stays 0, no marker is in an inbox,
//! the emulator counts nothing it should not, a witness (a session with the emulator's
//! generated configuration) hears no forged clock reply and sees no forged token, and
//! the intruders hear nothing of what they may not. The watcher (`teleop pki`'s
//! read-only role, a client of `desk`) forges as `slave2` does, to no effect, hears
//! nothing, and `teleop ls` with its files lists the run's three processes with their
//! statuses. And the routers count it: `lab`,
//! whose log is at trace level for zenoh's access control, logs a denial of each forged
//! put of the second slave, of its two subscriptions and of its token; `desk` logs that
//! `slave2` matches no subject (zenoh 1.10 then applies the default deny without a line
//! per message).
//!
//! The controls that make "nothing arrived" mean something: both intruders stay linked to
//! their router; the second slave hears what a slave may (the master's clock replies), its
//! samples of another run on its own key `s2m/tx` reach the emulator, which counts them,
//! and the witness sees its token on its own liveliness key; the witness hears the
//! master's clock replies. And the run is unaffected: complete, each sample's delay the
//! emulator's plus the transit through the routers (which the witness measures on the
//! master's clock replies in the same run), the trajectories the simulation's, each
//! side's replay identical.

mod intruders;

use common::output::{InboxRow, Record, SideRow};
use common::wire::{Message, Role};
use intruders::*;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tests::router::{zenohd, Router};
use tests::*;
use zenoh::Wait;

const RUN: &str = "secure";
/// The run of the samples that must be counted as another run's.
const OTHER: &str = "secure-other";
const DURATION_S: f64 = 3.0;
/// 500 Hz, as the peer-layout test: this test is about who may publish.
const STEP_S: f64 = 0.002;
/// At most this many rounds of forging, one every [`ROUND`], never past the run's end.
const ROUNDS: u64 = 100;
/// Between two rounds of forging. Every message crosses a router here (each forgery is
/// received and judged by one, each sample of the run by two or three), so the rounds
/// are sparser than the peer-layout test's, to leave the routers CPU for the run.
const ROUND: Duration = Duration::from_millis(25);
/// What `lab` logs: zenoh's access-control decisions, every one.
const TRACE_ACL: &str = "RUST_LOG=z=info,zenoh::net::routing::interceptor::access_control=trace";

fn s(v: &str) -> String {
    v.to_string()
}

/// CPU seconds process `pid` has used (Linux's /proc/<pid>/stat: user and system time,
/// in ticks of USER_HZ = 100 per second), for the test's log.
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<f64> = stat
        .rsplit_once(')')
        .map_or("", |(_, rest)| rest)
        .split_whitespace()
        .map(|f| f.parse().unwrap_or(0.0))
        .collect();
    (fields.get(11).unwrap_or(&0.0) + fields.get(12).unwrap_or(&0.0)) / 100.0
}

/// The lines of a router's `log` where zenoh's access control judged the session `zid`
/// `unauthorized to WHAT`, with `what` (e.g. `Put (ingress) on teleop/`) in them.
fn denials(log: &str, zid: &str, what: &str) -> usize {
    log.lines().filter(|l| l.contains(zid) && l.contains("is unauthorized to ") && l.contains(what)).count()
}

#[test]
fn secure_routers_deliver_nothing_from_valid_clients_of_the_wrong_role() {
    let Some(zenohd) = zenohd() else { return };
    let _one = exclusive();
    let t0 = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let (logs, out) = (dir.path(), |role: &str| dir.path().join(role));
    let pki = dir.path().join("pki");
    let (desk_port, lab_port) = (free_port_for("quic"), free_port_for("quic"));
    let (desk_at, lab_at) = (format!("quic/127.0.0.1:{desk_port}"), format!("quic/127.0.0.1:{lab_port}"));
    let (status, log) = run_to_end(
        &bin("teleop"),
        &[
            s("pki"),
            s("--hosts"),
            s("master=127.0.0.1@desk,slave=127.0.0.1@lab,emulator=127.0.0.1@lab,watcher=127.0.0.1@desk"),
            s("--router"),
            format!("desk=127.0.0.1:{desk_port}"),
            s("--router"),
            format!("lab=127.0.0.1:{lab_port}"),
            s("--out"),
            pki.display().to_string(),
            s("--run"),
            s(RUN),
        ],
        logs,
        "pki",
        Duration::from_secs(20),
    );
    assert!(status.success(), "teleop pki failed: {log}");
    let cfg = |name: &str| pki.join(format!("{name}.json5"));
    let text = |name: &str| std::fs::read_to_string(cfg(name)).unwrap();
    // desk at info: it logs there a link that matches no subject.
    let desk = Router::start("desk", &zenohd, &[s("env"), s("RUST_LOG=info")], &text("desk"), logs);
    let lab = Router::start("lab", &zenohd, &[s("env"), s(TRACE_ACL)], &text("lab"), logs);

    let [mut emulator, mut slave, mut master] = start_run(logs, &pki, RUN, (DURATION_S, STEP_S));
    eprintln!("routers and processes started after {:.1} s", t0.elapsed().as_secs_f64());

    let ca = load_ca(&pki);
    let key = |k: &str| format!("teleop/{RUN}/{k}");
    // The witness: the emulator's generated configuration, a client of lab.
    let witness = Peer::open(
        "witness",
        zenoh::Config::from_file(cfg("emulator")).unwrap(),
        &[],
        std::slice::from_ref(&lab_at),
        &[key("clock/reply")],
    );
    // The baseline of the delays: how long the master's clock replies take to reach the
    // witness (their t3 is the master's clock, the machine's: all processes share it).
    let transit_s: Arc<Mutex<Vec<f64>>> = Arc::default();
    let into = transit_s.clone();
    let _transit = witness
        .session
        .declare_subscriber(key("clock/reply"))
        .callback(move |sample| {
            if let Ok(Message::ClockReply(r)) = common::wire::decode(&sample.payload().to_bytes()) {
                if r.seq < MARKER_SEQ {
                    into.lock().unwrap().push((now_ns() - r.t3_ns) as f64 * 1e-9);
                }
            }
        })
        .wait()
        .unwrap();
    // The second slave subscribes where only the master may, then where a slave may.
    let rogue = Peer::open(
        "second slave",
        intruder_config(&pki, &ca, &cfg("slave"), "slave", "rogue"),
        &[],
        std::slice::from_ref(&lab_at),
        &[key("s2m/rx"), key("clock/request"), key("clock/reply")],
    );
    let slave2 = Peer::open(
        "slave2",
        intruder_config(&pki, &ca, &cfg("master"), "slave2", "slave2"),
        &[],
        std::slice::from_ref(&desk_at),
        &[key("**")],
    );
    // The watcher, with its generated configuration, a client of desk: it may list the
    // run and ask its statuses (`teleop ls`, below), and forges on every key as slave2.
    let watcher = Peer::open(
        "watcher",
        zenoh::Config::from_file(cfg("watcher")).unwrap(),
        &[],
        std::slice::from_ref(&desk_at),
        &[key("**")],
    );
    let token = |k: &str| rogue.session.liveliness().declare_token(key(k)).wait().unwrap();
    let (_own_token, _forged_token) = (token("live/slave/rogue"), token("live/master/rogue"));
    let (rogue_zid, slave2_zid) = (rogue.session.zid().to_string(), slave2.session.zid().to_string());

    let start_ns = under_way(&master);
    let run_end_ns = start_ns + (DURATION_S * 1e9) as i64;
    let mut ls = ls_as_watcher(&pki, RUN, logs);
    wait_until(
        || rogue.routers() == 1 && slave2.routers() == 1 && witness.routers() == 1 && watcher.routers() == 1,
        Duration::from_secs(10),
        "the intruders and the witness to be linked to their routers",
    );

    let (mut by_rogue, mut by_slave2, mut control, mut rounds, mut least_links) = (0u64, 0u64, 0u64, 0u64, usize::MAX);
    while rounds < ROUNDS && now_ns() < run_end_ns - 1_000_000_000 {
        // Stamped 0.4 s back from now, a delay the run itself has: fresh enough to be taken.
        let stamp_ns = now_ns() - start_ns - 400_000_000;
        for k in ["m2s/tx", "m2s/rx", "s2m/tx", "s2m/rx"] {
            for bytes in forgeries(RUN, OTHER, &key(k), rounds, stamp_ns) {
                slave2.put(&key(k), bytes.clone());
                watcher.put(&key(k), bytes.clone());
                by_slave2 += 1;
                // The second slave owns s2m/tx: it forges only on the others.
                if k != "s2m/tx" {
                    rogue.put(&key(k), bytes);
                    by_rogue += 1;
                }
            }
        }
        slave2.put(&key("clock/reply"), forged_reply(RUN, rounds, Role::Slave));
        rogue.put(&key("clock/reply"), forged_reply(RUN, rounds, Role::Emulator));
        by_slave2 += 1;
        by_rogue += 1;
        // The control: another run's sample on the second slave's own key goes through
        // both routers' rules to the emulator, which counts it and forwards nothing.
        rogue.put(&key("s2m/tx"), foreign_sample(OTHER, rounds, stamp_ns));
        control += 1;
        if rounds % 20 == 0 {
            least_links = least_links.min(rogue.routers()).min(slave2.routers());
        }
        rounds += 1;
        std::thread::sleep(ROUND);
    }
    assert!(rounds >= 20, "only {rounds} rounds of forging fitted into the run");
    // Which of the second slave's tokens the witness sees, asking as the emulator may.
    let replies = witness.session.liveliness().get(key("live/*/**")).timeout(Duration::from_secs(2)).wait().unwrap();
    let mut tokens: Vec<String> = std::iter::from_fn(|| replies.recv().ok())
        .filter_map(|r| r.result().ok().map(|s| s.key_expr().to_string()))
        .collect();
    tokens.sort();
    // The run's processes answer the witness's status query through both routers, as
    // `teleop ls` asks it.
    let replies = witness
        .session
        .get(key("status/*"))
        .target(zenoh::query::QueryTarget::All)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(2))
        .wait()
        .unwrap();
    let mut statuses: Vec<String> = std::iter::from_fn(|| replies.recv().ok())
        .filter_map(|r| r.result().ok().map(|s| s.key_expr().to_string()))
        .collect();
    statuses.sort();
    std::thread::sleep(Duration::from_millis(200));
    let (witness_heard, slave2_heard, watcher_heard) = (witness.heard(), slave2.heard(), watcher.heard());
    let rogue_heard = [rogue.heard_on(0), rogue.heard_on(1), rogue.heard_on(2)];
    for p in [witness, rogue, slave2, watcher] {
        eprintln!("{}", p.report());
        // Closed in the background: a QUIC link lingers on close.
        std::thread::spawn(move || drop(p.session.close().wait()));
    }

    let deadline = Instant::now() + Duration::from_secs(40);
    for p in [&mut master, &mut slave, &mut emulator] {
        expect_success(p, deadline);
    }
    let mut transit = std::mem::take(&mut *transit_s.lock().unwrap());
    transit.sort_by(f64::total_cmp);
    let (transit_p50, transit_p90) = (percentile(&transit, 0.5), percentile(&transit, 0.9));
    eprintln!(
        "master to witness, through desk and lab: {} clock replies, p50 {:.2} ms, p90 {:.2} ms",
        transit.len(),
        transit_p50 * 1e3,
        transit_p90 * 1e3
    );
    for r in [&desk, &lab] {
        eprintln!("{}: {:.2} s of CPU", r.proc.name, cpu_s(r.proc.child.id()));
    }
    eprintln!(
        "{rounds} rounds: {by_rogue} forgeries by the second slave, {by_slave2} by slave2, {control} control \
         samples; intruders' links at least {least_links}; processes done after {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    assert_eq!(least_links, 1, "an intruder lost its router during the forging");

    let (mm, sm, emu) = nothing_forged_counted(&out, control);
    let (m2s, s2m) = (&emu.m2s, &emu.s2m);
    assert_eq!((m2s.wrong_kind, s2m.wrong_kind), (0, 0), "emulator: {emu:?}");
    eprintln!("witness: {} forged and {} genuine clock replies; tokens {tokens:?}", witness_heard.0, witness_heard.1);
    assert_eq!(witness_heard.0, 0, "forged clock replies reached the witness");
    assert!(witness_heard.1 > 10, "the witness heard only {} of the master's clock replies", witness_heard.1);
    // The run's own tokens, `live/<role>/<scheme>`, one per process; of the second
    // slave's two, only the one on the slave's key.
    let (forged, own): (Vec<String>, Vec<String>) = tokens.into_iter().partition(|t| t.ends_with("/rogue"));
    assert_eq!(forged, [key("live/slave/rogue")], "the second slave's tokens the witness sees");
    let roles: Vec<&str> = own.iter().filter_map(|t| t.strip_prefix(&key("live/"))?.split('/').next()).collect();
    assert_eq!(roles, ["emulator", "master", "slave"], "the run's tokens the witness sees: {own:?}");
    eprintln!("witness: statuses {statuses:?}");
    assert_eq!(statuses, [key("status/emulator"), key("status/master"), key("status/slave")], "the statuses");
    // The intruders hear nothing they may not (what they mark is their own forgeries,
    // which a Zenoh session delivers to its own subscribers); the second slave hears the
    // master's clock replies, as a slave may.
    assert_eq!(slave2_heard.1, 0, "slave2 heard the run");
    assert_eq!(watcher_heard.1, 0, "the watcher heard the run");
    // `teleop ls` with the watcher's files lists the run's three processes, each with
    // its status, through desk and lab (and the second slave's token, of scheme `rogue`).
    assert_eq!(listed_with_status(&mut ls, RUN), ["master", "slave", "emulator"]);
    assert_eq!((rogue_heard[0].1, rogue_heard[1]), (0, (0, 0)), "the second slave heard s2m/rx or clock/request");
    assert!(rogue_heard[2].1 > 10, "the second slave heard only {} clock replies", rogue_heard[2].1);

    // The run itself, as the TLS test checks it: complete, most of what was due received
    // (a loose bound: a starved process's publishers drop samples, on purpose), each
    // sample's delay the emulator's, the trajectories the simulation's, the replay
    // identical. The delay is read per sample from the inbox (arrival minus stamp, minus
    // the injected delay), not from the trace (the age of the freshest sample, which a
    // lost sample lengthens), and may exceed the TLS test's bounds by a slow transit
    // through the two routers: the 90th percentile of the witness's in this run (three
    // links, as a sample's from the emulator to the master; the slave's has two). A
    // sample waits longer than a clock reply at a loaded link: the emulator's one link
    // carries both directions' releases.
    let (allow_p50, allow_p90) = (0.005 + transit_p90, 0.050 + transit_p90);
    let sim = {
        let mut sc = common::scenario::Scenario::load(&scenario("paper-nominal.toml")).unwrap();
        sc.set_timing(DURATION_S, STEP_S).unwrap();
        common::sim::simulate(&sc, &[common::scheme::Scheme::PROPOSED])
    };
    for (role, side, other, lane) in [("master", &mm, &sm, s2m), ("slave", &sm, &mm, m2s)] {
        assert!(side.completed, "{role}: {side:#?}");
        let inbox = InboxRow::read(&std::fs::read_to_string(out(role).join("inbox.csv")).unwrap()).unwrap();
        assert!(inbox.iter().all(|r| r.x != MARKER_X && r.seq < MARKER_SEQ), "a forged sample is in the {role} inbox");
        let (sent, got) = (other.steps_run as u64, side.received);
        assert!(got <= lane.forwarded, "{role} received {got}, more than the emulator forwarded: {lane:?}");
        eprintln!("{role}: received {got} of the other's {sent} samples ({} due before the end)", due(sent, STEP_S));
        assert!(
            got as f64 >= 0.25 * due(sent, STEP_S) as f64,
            "{role} received {got} of the {} due",
            due(sent, STEP_S)
        );
        let peer = if role == "master" { "slave" } else { "master" };
        let mut errs: Vec<f64> = inbox
            .iter()
            .filter(|r| r.kind == peer && r.recv_ns >= 1_000_000_000)
            .map(|r| {
                let stamp_s = r.stamp_ns as f64 * 1e-9;
                ((r.recv_ns - r.stamp_ns) as f64 * 1e-9 - nominal_injected_delay_s(stamp_s)).abs()
            })
            .collect();
        errs.sort_by(f64::total_cmp);
        let (p50, p90) = (percentile(&errs, 0.5), percentile(&errs, 0.9));
        eprintln!(
            "{role}: |arrival - stamp - injected delay| of {} samples p50 {:.2} ms, p90 {:.2} ms (allowed {:.2}, {:.2})",
            errs.len(),
            p50 * 1e3,
            p90 * 1e3,
            allow_p50 * 1e3,
            allow_p90 * 1e3
        );
        assert!(p50 <= allow_p50 && p90 <= allow_p90, "{role}: delay off the profile: p50 {p50}, p90 {p90}");
        let rows = SideRow::read(&std::fs::read_to_string(out(role).join("trace.csv")).unwrap()).unwrap();
        let worst = rows
            .iter()
            .zip(sim.runs[0].rows())
            .map(|(r, s)| (r.x - if role == "master" { s.master.x } else { s.slave.x }).abs())
            .fold(0.0, f64::max);
        eprintln!("{role}: strays at most {worst:.2e} rad from the simulation");
        assert!(worst < 0.02, "{role}: strays {worst} rad from the simulation");
        tests::replays_identically(&out(role), logs);
    }
    // The routers' account: lab denied each forged put of the second slave (at least
    // once each: zenoh also logs a decision when it caches one for a key), its two
    // subscriptions and its token; desk judged slave2 a stranger.
    let (lab_log, desk_log) = (lab.proc.log_text(), desk.proc.log_text());
    let denied_puts = denials(&lab_log, &rogue_zid, &format!("Put (ingress) on teleop/{RUN}/"));
    eprintln!("lab: {denied_puts} denials of the second slave's {by_rogue} forged puts");
    assert!(denied_puts as u64 >= by_rogue && denied_puts as u64 <= by_rogue + 20, "{denied_puts} denials");
    for what in [key("s2m/rx"), key("clock/request")] {
        assert!(denials(&lab_log, &rogue_zid, &format!("Subscriber (ingress) on {what}")) >= 1, "{what}");
    }
    assert!(denials(&lab_log, &rogue_zid, &format!("Token (ingress) on {}", key("live/master/rogue"))) >= 1);
    let stranger = format!("{slave2_zid} did not match any configured ACL subject");
    assert!(desk_log.contains(&stranger), "desk's log does not say `{stranger}`");

    eprintln!("test done after {:.1} s", t0.elapsed().as_secs_f64());
}
