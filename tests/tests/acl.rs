//! Takes about 15 s: two secure runs, over QUIC and over TLS, each 3 s of 500 Hz control
//! plus the 1 s start lead and the handshake, with four Zenoh sessions of the test's own.
//!
//! Who may publish where (docs/src/guide/tls.md, access control). `teleop pki`
//! makes the CA, the three roles' certificates and their Zenoh configurations, and
//! emulator, slave and master run with exactly those (`--zenoh-config` only). The test
//! then signs two more certificates with the same CA, both perfectly valid for mutual
//! TLS: `slave2`, a name no rule knows, and a second `slave`, a process of a real role
//! on keys that are not its own. Both connect to every process and publish on every
//! key that is not theirs, each round: a fresh well-formed sample of the run with a
//! marker position, one stamped 10 s ahead, one of another run, one of the wrong kind,
//! and garbage; and forged clock replies. Every one of those, had it been delivered,
//! would show in a `dropped_*` counter, an inbox, the emulator's counts, or (the clock
//! replies) in a witness session that holds the emulator's configuration. None may.
//!
//! The controls that make "nothing arrived" mean something: the intruders' links are
//! up (each has peers); the witness does hear the master's clock replies; and the
//! second slave's samples of another run on its own key, `s2m/tx`, do reach the
//! emulator, which counts them. Without the access-control section in the generated
//! configurations this test fails. The presence of `teleop ls` is bound the same way: the
//! witness sees the master's liveliness token and gets its status, and of the tokens the
//! intruders declare only the second slave's of its own role (a slave's).

mod intruders;

use common::output::{InboxRow, Record};
use common::wire::Role;
use intruders::*;
use std::time::{Duration, Instant};
use tests::*;
use zenoh::Wait;

const RUN: &str = "acl";
/// The run of the samples that must be counted as another run's.
const OTHER: &str = "acl-other";
const DURATION_S: f64 = 3.0;
/// 500 Hz, as the TLS test: this test is about who may publish; half the traffic keeps
/// the run healthy on a small machine shared with other work.
const STEP_S: f64 = 0.002;
/// At most this many rounds of forging, one every 10 ms, never past the run's end.
const ROUNDS: u64 = 200;

fn s(v: &str) -> String {
    v.to_string()
}

fn secure_run_delivers_nothing_from_valid_peers_of_the_wrong_role(transport: &str) {
    let _one = exclusive();
    let t0 = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let (logs, out) = (dir.path(), |role: &str| dir.path().join(role));
    let pki = dir.path().join("pki");
    let (pe, ps, pm, pw) =
        (free_port_for(transport), free_port_for(transport), free_port_for(transport), free_port_for(transport));
    let at = |p: u16| format!("{transport}/127.0.0.1:{p}");
    let hosts = format!("emulator=127.0.0.1:{pe},slave=127.0.0.1:{ps},master=127.0.0.1:{pm},watcher=127.0.0.1");
    let (status, log) = run_to_end(
        &bin("teleop"),
        &[s("pki"), s("--hosts"), hosts, s("--out"), pki.display().to_string(), s("--run"), s(RUN)]
            .into_iter()
            .chain([s("--transport"), s(transport)])
            .collect::<Vec<_>>(),
        logs,
        "pki",
        Duration::from_secs(20),
    );
    assert!(status.success(), "teleop pki failed: {log}");
    let cfg = |role: &str| pki.join(format!("{role}.json5"));

    let [mut emulator, mut slave, mut master] = start_run(logs, &pki, RUN, (DURATION_S, STEP_S));

    eprintln!("{transport}: pki and processes started after {:.1} s", t0.elapsed().as_secs_f64());
    let ca = load_ca(&pki);
    let everyone: Vec<String> = [pe, ps, pm, pw].iter().map(|&p| at(p)).collect();
    let all_keys = format!("teleop/{RUN}/**");
    let key = |k: &str| format!("teleop/{RUN}/{k}");
    // The witness is a copy of the emulator's role (its generated configuration, access
    // control on) on a port of its own, linked to the master: it must hear the master's
    // clock replies and nobody else's.
    let witness = Peer::open(
        "witness",
        zenoh::Config::from_file(cfg("emulator")).unwrap(),
        &[at(pw)],
        &[at(pm)],
        &[format!("teleop/{RUN}/clock/reply")],
    );
    let slave2 = Peer::open(
        "slave2",
        intruder_config(&pki, &ca, &cfg("slave"), "slave2", "slave2"),
        &[],
        &everyone,
        &[all_keys],
    );
    // (The second slave may subscribe, as the slave may: to the quiet control key, to
    // spare the machine the run's samples.)
    let rogue = Peer::open(
        "second slave",
        intruder_config(&pki, &ca, &cfg("slave"), "slave", "rogue"),
        &[],
        &everyone,
        &[key("control")],
    );

    eprintln!("{transport}: witness and intruders open after {:.1} s", t0.elapsed().as_secs_f64());
    let start_ns = under_way(&master);
    let run_end_ns = start_ns + (DURATION_S * 1e9) as i64;
    // The watcher lists the run, a peer of the three processes as its configuration says.
    let mut ls = ls_as_watcher(&pki, RUN, logs);
    wait_until(
        || slave2.peers() >= 4 && rogue.peers() >= 4,
        Duration::from_secs(10),
        "both intruders to be linked to the three processes and the witness",
    );
    presence_is_bound_to_the_role(&witness, &rogue, &slave2);

    let (mut forged, mut control, mut rounds, mut least_peers) = (0u64, 0u64, 0u64, usize::MAX);
    while rounds < ROUNDS && now_ns() < run_end_ns - 1_000_000_000 {
        // Stamped 0.4 s back from now, a delay the run itself has: fresh enough to be taken.
        let stamp_ns = now_ns() - start_ns - 400_000_000;
        for k in ["m2s/tx", "m2s/rx", "s2m/tx", "s2m/rx"] {
            for bytes in forgeries(RUN, OTHER, &key(k), rounds, stamp_ns) {
                slave2.put(&key(k), bytes.clone());
                forged += 1;
                // The second slave owns s2m/tx: it forges only on the others.
                if k != "s2m/tx" {
                    rogue.put(&key(k), bytes);
                    forged += 1;
                }
            }
        }
        for (p, role) in [(&slave2, Role::Slave), (&rogue, Role::Emulator)] {
            p.put(&key("clock/reply"), forged_reply(RUN, rounds, role));
            forged += 1;
        }
        // The control: another run's sample on the second slave's own key is allowed
        // through to the emulator, which counts it and forwards nothing.
        rogue.put(&key("s2m/tx"), foreign_sample(OTHER, rounds, stamp_ns));
        control += 1;
        if rounds % 20 == 0 {
            least_peers = least_peers.min(slave2.peers()).min(rogue.peers());
        }
        rounds += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(rounds >= 20, "only {rounds} rounds of forging fitted into the run");
    // Closed in the background, now: a QUIC link lingers up to 10 s on close, and a
    // session closed after its peers have gone waits some 20 s for them.
    std::thread::sleep(Duration::from_millis(200));
    let (witness_heard, slave2_heard) = (witness.heard(), slave2.heard());
    for p in [witness, slave2, rogue] {
        eprintln!("{}: heard (marked, genuine) {:?}", p.name, p.heard());
        std::thread::spawn(move || drop(p.session.close().wait()));
    }

    assert_eq!(listed_with_status(&mut ls, RUN), ["master", "slave", "emulator"], "{transport}");
    let deadline = Instant::now() + Duration::from_secs(40);
    for p in [&mut master, &mut slave, &mut emulator] {
        expect_success(p, deadline);
        eprintln!("{transport}: {} exited after {:.1} s", p.name, t0.elapsed().as_secs_f64());
    }
    eprintln!(
        "{transport}: {rounds} rounds, {forged} forgeries and {control} control samples sent, intruders' peers \
         at least {least_peers}; processes done after {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    assert!(least_peers >= 3, "an intruder lost its links during the forging ({least_peers} peers)");

    let (mm, sm, emu) = nothing_forged_counted(&out, control);
    let (m2s, s2m) = (&emu.m2s, &emu.s2m);
    // No forged clock reply reached the witness; the master's did.
    eprintln!("witness: {} forged and {} genuine clock replies", witness_heard.0, witness_heard.1);
    assert_eq!(witness_heard.0, 0, "forged clock replies reached the witness");
    assert!(witness_heard.1 > 10, "the witness heard only {} of the master's clock replies", witness_heard.1);
    // The unknown name hears nothing of the run either (what it marks is its own
    // forgeries, which a Zenoh session delivers to its own subscribers).
    assert_eq!(slave2_heard.1, 0, "slave2 heard the run");

    for (role, side, other, lane) in [("master", &mm, &sm, s2m), ("slave", &sm, &mm, m2s)] {
        assert!(side.completed, "{role}: {side:#?}");
        let inbox = InboxRow::read(&std::fs::read_to_string(out(role).join("inbox.csv")).unwrap()).unwrap();
        assert!(inbox.iter().all(|r| r.x != MARKER_X && r.seq < MARKER_SEQ), "a forged sample is in the {role} inbox");
        let (sent, got) = (other.steps_run as u64, side.received);
        assert!(got <= lane.forwarded, "{role} received {got}, more than the emulator forwarded: {lane:?}");
        eprintln!("{role}: received {got} of the other's {sent} samples ({} due before the end)", due(sent, STEP_S));
        // A loose bound: on a loaded machine a starved process's publishers drop
        // samples (congestion control "drop", on purpose); the soak test measures the
        // links' delivery, this one who may use them.
        assert!(
            got as f64 >= 0.25 * due(sent, STEP_S) as f64,
            "{role} received {got} of the {} due",
            due(sent, STEP_S)
        );
    }
    eprintln!("{transport} test done after {:.1} s", t0.elapsed().as_secs_f64());
}

/// The key and payload of every reply to a query, each waited for at most 2 s.
fn replies_of(replies: zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>) -> Vec<(String, Vec<u8>)> {
    std::iter::from_fn(|| replies.recv_timeout(Duration::from_secs(2)).ok().flatten())
        .filter_map(|r| r.result().ok().map(|s| (s.key_expr().to_string(), s.payload().to_bytes().to_vec())))
        .collect()
}

/// The liveliness tokens and status queryables of `runtime::presence` under the same
/// rules: the witness (the emulator's configuration) sees the master's token and gets its
/// status; of the tokens the intruders declare, it sees only the one of the second
/// slave's own role (the control), neither one of another role's.
fn presence_is_bound_to_the_role(witness: &Peer, rogue: &Peer, slave2: &Peer) {
    let key = |k: &str| format!("teleop/{RUN}/{k}");
    let declared = [(rogue, "live/slave/rogue"), (rogue, "live/master/forged"), (slave2, "live/emulator/forged")];
    let _tokens: Vec<_> =
        declared.iter().map(|(p, k)| p.session.liveliness().declare_token(key(k)).wait().unwrap()).collect();
    let mut seen = Vec::new();
    wait_until(
        || {
            seen = replies_of(witness.session.liveliness().get(key("live/**")).wait().unwrap());
            [key("live/master/proposed"), key("live/slave/rogue")].iter().all(|k| seen.iter().any(|(s, _)| s == k))
        },
        Duration::from_secs(10),
        "the witness to see the master's token and the second slave's own",
    );
    eprintln!("witness: tokens {:?}", seen.iter().map(|(k, _)| k).collect::<Vec<_>>());
    assert!(!seen.iter().any(|(k, _)| k.ends_with("/forged")), "a token of another role came through: {seen:?}");
    let replies = witness.session.get(key("status/master")).timeout(Duration::from_secs(2)).wait().unwrap();
    let statuses: Vec<_> =
        replies_of(replies).iter().filter_map(|(_, b)| runtime::presence::Status::parse(b)).collect();
    assert!(statuses.iter().any(|s| s.run == RUN && s.role == "master"), "no status of the master: {statuses:?}");
}

#[test]
fn quic_run_delivers_nothing_from_valid_peers_of_the_wrong_role() {
    secure_run_delivers_nothing_from_valid_peers_of_the_wrong_role("quic");
}

#[test]
fn tls_run_delivers_nothing_from_valid_peers_of_the_wrong_role() {
    secure_run_delivers_nothing_from_valid_peers_of_the_wrong_role("tls");
}
