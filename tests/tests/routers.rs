//! Through the real Zenoh router, `zenohd` (installed by `.ci/run`; see
//! `tests::router`), every process a client of it on loopback: one run, checked for
//! fidelity, replay and that no client opens a listening socket; a side whose peer never
//! comes; three pairs sharing the router; and the router killed and restarted mid-run.
//! About 70 s in all.

use common::output::{InboxRow, Record, SideRow};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tests::episode::{assert_realigned, episode, BOUND_S, SCENARIO};
use tests::router::{children, sockets, zenohd, Router};
use tests::*;

fn s(v: &str) -> String {
    v.to_string()
}

/// A router on a free loopback port, logging into `logs`; `None` when the test is skipped.
fn router(logs: &Path) -> Option<(Router, String, u16)> {
    let exe = zenohd()?;
    let port = free_port();
    let listen = endpoint(port);
    Some((Router::plain("zenohd", &exe, &[], &listen, &[], logs), listen, port))
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// What is wrong with one pair's networked figures: errors within 10 % of the
/// simulation, measured-minus-injected delay under 2 ms at the median and 5 ms at the
/// 90th percentile (each plus the lateness of the machine's own 1 ms sleeps at that
/// quantile, `noise`), and at least what a transport costs (the router's hop is in it).
fn problems(name: &str, e: &serde_json::Value, noise: &Noise) -> Vec<String> {
    let mut p = fidelity_problems(name, e);
    for dir in ["m2s", "s2m"] {
        let d = &e["delay"][dir];
        let (p50, p90) = (f(&d["err_p50_s"]), f(&d["err_p90_s"]));
        if !(f(&d["samples"]) > 1000.0 && p50 > 0.0 && p50 < 0.002 + noise.p50_s && p90 < 0.005 + noise.p90_s) {
            p.push(format!("{name} {dir} delay error: {d} (noise {noise:?})"));
        }
    }
    p
}

/// `teleop run` of paper-nominal, proposed only, every process a client of `router`.
fn run_args(router: &str, out: &Path, duration: &str) -> Vec<String> {
    let scen = scenario("paper-nominal.toml").display().to_string();
    let mut a = vec![s("run"), scen, s("--scheme"), s("proposed"), s("--duration"), s(duration)];
    a.extend([s("--mode"), s("client"), s("--connect"), s(router), s("--out"), out.display().to_string()]);
    a
}

/// Replays both sides of `out/proposed`; each must be identical.
fn replays_exactly(out: &Path, logs: &Path) {
    for side in ["master", "slave"] {
        let dir = out.join("proposed").join(side);
        tests::replays_identically(&dir, logs);
    }
}

/// The sockets of `teleop run`'s children (emulator, slave, master) while they run:
/// none may listen, and every TCP connection must go to the router's port.
fn only_the_router(teleop: &Proc, out: &Path, router_port: u16) {
    let started = || ["master", "slave"].iter().all(|r| out.join("proposed").join(r).join("trace.csv").exists());
    wait_until(started, Duration::from_secs(40), "both sides to start recording");
    let kids = children(teleop.child.id());
    let names: Vec<&str> = kids.iter().map(|(_, n)| n.as_str()).collect();
    assert_eq!(kids.len(), 3, "teleop run's children: {names:?}");
    for (pid, name) in &kids {
        let socks = sockets(*pid);
        eprintln!("{name} ({pid}): {socks:?}");
        assert!(socks.iter().all(|k| !k.listens()), "{name} listens: {socks:?}");
        let tcp: Vec<_> = socks.iter().filter(|k| k.proto.starts_with("tcp")).collect();
        assert!(!tcp.is_empty(), "{name} holds no TCP connection: {socks:?}");
        assert!(tcp.iter().all(|k| k.remote_port == router_port), "{name} talks to more than its router: {socks:?}");
    }
}

#[test]
fn every_process_a_client_of_one_router_tracks_replays_and_listens_nowhere() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let Some((router, listen, port)) = router(dir.path()) else { return };
    let attempt = |k: u32| {
        let out = dir.path().join(format!("one-{k}"));
        let probe = NoiseProbe::start();
        let mut teleop = spawn(&format!("teleop-run-{k}"), &bin("teleop"), &run_args(&listen, &out, "4"), dir.path());
        only_the_router(&teleop, &out, port);
        let status = teleop.wait_for(Duration::from_secs(90)).expect("teleop run ends");
        let noise = probe.finish();
        assert!(status.success(), "teleop run through the router:\n{}", teleop.log_text());
        let summary = json(&out.join("summary.json"));
        (problems("proposed", &summary["proposed"], &noise), summary, out)
    };
    let (first, summary, out) = attempt(1);
    let (summary, out) = if first.is_empty() {
        (summary, out)
    } else {
        eprintln!("first attempt spoilt ({first:?}); trying once more");
        let (second, summary, out) = attempt(2);
        assert!(second.is_empty(), "{first:?} then {second:?}\n{summary:#}");
        (summary, out)
    };
    let d = &summary["proposed"]["delay"];
    eprintln!("through the router: m2s delay error {} / s2m {} (p50, s)", d["m2s"]["err_p50_s"], d["s2m"]["err_p50_s"]);
    replays_exactly(&out, dir.path());
    drop(router);
}

#[test]
fn a_side_whose_peer_never_comes_says_so_in_its_meta_json() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let Some((router, listen, _)) = router(dir.path()) else { return };
    let side = |role: &str| -> Vec<String> {
        let out = dir.path().join(role).display().to_string();
        let scen = scenario("paper-nominal.toml").display().to_string();
        vec![scen, s("--run"), s("lonely"), s("--out"), out, s("--mode"), s("client"), s("--connect"), listen.clone()]
    };
    let mut emu_args = side("emulator");
    emu_args.extend([s("--handshake-timeout"), s("30")]);
    let emulator = spawn("emulator", &bin("channel-emulator"), &emu_args, dir.path());
    wait_until(|| emulator.log_text().contains("waiting"), Duration::from_secs(20), "the emulator to wait");
    // The master hears the emulator, never a slave.
    let mut master_args = side("master");
    master_args.extend([s("--handshake-timeout"), s("2")]);
    let (status, log) = run_to_end(&bin("master"), &master_args, dir.path(), "master", Duration::from_secs(30));
    assert_eq!(status.code(), Some(1), "{log}");
    let text = std::fs::read_to_string(dir.path().join("master/meta.json")).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("meta.json: {e}: {text:?}"));
    let failure = meta["failure"].as_str().unwrap_or_else(|| panic!("no failure in {text}"));
    assert_eq!(failure, "the slave did not answer within 2 s (heard the channel emulator)");
    assert_eq!((meta["completed"].as_bool(), meta["steps_run"].as_u64()), (Some(false), Some(0)), "{text}");
    assert!(log.trim_end().ends_with(&format!("error: {failure}")), "the last line names it: {log}");
    drop((emulator, router));
}

#[test]
fn three_pairs_share_one_router_each_alone_on_its_keys() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let Some((router, listen, _)) = router(dir.path()) else { return };
    let attempt = |k: u32| -> (Vec<String>, Vec<(serde_json::Value, PathBuf)>) {
        let probe = NoiseProbe::start();
        let outs: Vec<PathBuf> = (0..3).map(|i| dir.path().join(format!("pair{i}-{k}"))).collect();
        let mut runs: Vec<Proc> = outs
            .iter()
            .enumerate()
            .map(|(i, out)| spawn(&format!("pair{i}-{k}"), &bin("teleop"), &run_args(&listen, out, "10"), dir.path()))
            .collect();
        let statuses: Vec<_> =
            runs.iter_mut().map(|r| r.wait_for(Duration::from_secs(120)).expect("teleop run ends")).collect();
        let noise = probe.finish();
        eprintln!("the machine's 1 ms sleeps beside the three pairs: {noise:?}");
        for (r, status) in runs.iter().zip(statuses) {
            assert!(status.success(), "{}:\n{}", r.name, r.log_text());
        }
        let pairs: Vec<_> = outs.into_iter().map(|o| (json(&o.join("summary.json")), o)).collect();
        let judged =
            pairs.iter().enumerate().flat_map(|(i, (sm, _))| problems(&format!("pair {i}"), &sm["proposed"], &noise));
        (judged.collect(), pairs)
    };
    let (first, mut pairs) = attempt(1);
    if !first.is_empty() {
        eprintln!("first attempt spoilt ({first:?}); trying once more");
        let (second, again) = attempt(2);
        assert!(second.is_empty(), "{first:?} then {second:?}");
        pairs = again;
    }
    for (i, (summary, out)) in pairs.iter().enumerate() {
        let e = &summary["proposed"];
        eprintln!("pair {i}: fidelity {} lateness {}", e["fidelity"], e["loop"]);
        for side in ["master", "slave"] {
            let meta = read_meta(&out.join("proposed").join(side).join("meta.json"));
            // Isolation: keys are per run, so no sample of another pair ever arrives.
            assert_eq!(meta.dropped_other_run, 0, "pair {i} {side} heard another run: {meta:?}");
            assert_eq!((meta.dropped_undecodable, meta.dropped_wrong_kind), (0, 0), "pair {i} {side}: {meta:?}");
            assert!(meta.completed && meta.received > 9000, "pair {i} {side}: {meta:?}");
        }
        replays_exactly(out, dir.path());
    }
    drop(router);
}

/// One side's trace.
fn trace(dir: &Path, role: &str) -> Vec<SideRow> {
    let text = std::fs::read_to_string(dir.join(role).join("trace.csv")).unwrap_or_default();
    if text.is_empty() {
        return Vec::new();
    }
    SideRow::read(&text).unwrap_or_else(|e| panic!("{role} trace: {e}"))
}

#[test]
fn a_router_outage_is_survived_rejoined_and_realigned_with_no_row_lost() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let Some((mut router, listen, _)) = router(dir.path()) else { return };
    let file = dir.path().join("faults.toml");
    std::fs::write(&file, SCENARIO).unwrap();
    let proc_of = |role: &str| {
        let exe = bin(if role == "emulator" { "channel-emulator" } else { role });
        let out = dir.path().join(role).display().to_string();
        let args = [file.display().to_string(), s("--run"), s("outage"), s("--out"), out]
            .into_iter()
            .chain([s("--mode"), s("client"), s("--connect"), listen.clone()])
            .collect::<Vec<_>>();
        spawn(role, &exe, &args, dir.path())
    };
    let mut procs = [proc_of("emulator"), proc_of("slave"), proc_of("master")];
    let last_t = |role: &str| trace(dir.path(), role).last().map_or(-1.0, |r| r.t_s);
    wait_until(|| last_t("master") >= 3.0 && last_t("slave") >= 3.0, Duration::from_secs(40), "the run to reach 3 s");
    router.kill();
    let killed_at = Instant::now();
    let killed_t = last_t("master");
    let both_safe = || ["master", "slave"].iter().all(|r| trace(dir.path(), r).last().is_some_and(|x| x.safe));
    wait_until(both_safe, Duration::from_secs(10), "both sides in safe mode");
    eprintln!("router killed at t = {killed_t:.3} s; both safe {:.3} s later", killed_at.elapsed().as_secs_f64());
    router.restart();
    for p in procs.iter_mut() {
        let status = p.wait_for(Duration::from_secs(40)).unwrap_or_else(|| panic!("{} did not finish", p.name));
        assert!(status.success(), "{} exited with {status}:\n{}", p.name, p.log_text());
    }
    let (mr, sr) = (trace(dir.path(), "master"), trace(dir.path(), "slave"));
    let (m, sl) = (episode(&mr, killed_t - 0.1), episode(&sr, killed_t - 0.1));
    for (role, rows, e) in [("master", &mr, &m), ("slave", &sr, &sl)] {
        // Safe within the delay bound of the freshest sample it had when the router went.
        let inbox = InboxRow::read(&std::fs::read_to_string(dir.path().join(role).join("inbox.csv")).unwrap()).unwrap();
        let freshest = inbox.iter().map(|r| r.stamp_ns).filter(|&t| (t as f64) < e.enter_s * 1e9).max().unwrap();
        let latency = e.enter_s - freshest as f64 * 1e-9;
        eprintln!("{role}: safe at {:.3} s, {latency:.4} s after its freshest sample's stamp", e.enter_s);
        assert!(latency > BOUND_S && latency < BOUND_S + 0.02, "{role}: entry latency {latency} s");
        // Every step recorded, none lost or doubled.
        let meta = read_meta(&dir.path().join(role).join("meta.json"));
        assert!(meta.completed && meta.steps_run == meta.steps_planned, "{meta:?}");
        assert_eq!(rows.len() as i64, meta.steps_planned, "{role}: one trace row per step");
        assert!(rows.windows(2).all(|w| (w[1].t_s - w[0].t_s - 0.001).abs() < 1e-9), "{role}: a gap in the trace");
        assert_eq!((meta.recording.trace.rows_lost, meta.recording.inbox.rows_lost), (0, 0), "{meta:?}");
        assert!(meta.safe_entries >= 1 && meta.realignments >= 1, "{meta:?}");
        tests::replays_identically(&dir.path().join(role), dir.path());
    }
    let scenario = common::scenario::Scenario::load(&file).unwrap();
    assert_realigned(&scenario, &mr, &sr, &m, &sl);
}
