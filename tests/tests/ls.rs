//! Takes about 25 s: two runs through a real Zenoh router (`zenohd`), each process a
//! client of it, 6 s and 4 s of run plus the start lead and the handshakes, and the
//! emulator's tail after the first run's slave is killed.
//!
//! `teleop ls` against the processes it lists (docs/src/guide/operations.md): while a run
//! goes, `teleop ls --json` through the router names its master, slave and emulator,
//! the scheme, a run time within what the test itself measured, every side's step, and
//! the clock offsets, the slave's `--clock-offset` among them; once the slave is killed
//! (SIGKILL: no goodbye) the slave is gone from the listing and named missing within
//! the bound below, and a `teleop ls --watch` started before the run printed it
//! appearing and going. The second run is `teleop run --mode client --connect ROUTER
//! --live`: the live view's frames come through the router and are the master's trace
//! rows at their times.

use serde_json::Value;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use tests::router::{zenohd, Router};
use tests::*;

fn s(v: &str) -> String {
    v.to_string()
}

/// How long `teleop ls` may take to see a killed process go. Zenoh withdraws a
/// session's token when the router loses its link: at once when the process's TCP
/// connection closes (a killed process's kernel closes it), or after the lease (10 s,
/// Zenoh's default `transport/link/tx/lease`) when the link goes silent without a close
/// (a host that lost power). The bound is the lease and a margin, the worst case; what
/// this test measures is printed.
const GONE_WITHIN: Duration = Duration::from_secs(12);

/// `teleop ls --json` once, through `router`: its document.
fn ls(router: &str, logs: &Path) -> Value {
    let args = ["ls", "--mode", "client", "--connect", router, "--json"];
    let out = Command::new(bin("teleop")).args(args).output().expect("teleop ls runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "teleop ls failed: {stderr}");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    std::fs::write(logs.join("ls-last.json"), &text).unwrap();
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("teleop ls --json printed no JSON ({e}): {text}"))
}

/// The run `name` of a listing, if listed.
fn run_of(listing: &Value, name: &str) -> Option<Value> {
    listing["runs"].as_array()?.iter().find(|r| r["run"] == name).cloned()
}

/// The roles of a listed run's processes, in the listing's order.
fn roles(run: &Value) -> Vec<String> {
    run["processes"].as_array().unwrap().iter().map(|p| p["role"].as_str().unwrap().to_string()).collect()
}

/// The status of `role` in a listed run.
fn status(run: &Value, role: &str) -> Value {
    run["processes"].as_array().unwrap().iter().find(|p| p["role"] == role).map(|p| p["status"].clone()).unwrap()
}

fn ns(v: &Value) -> i64 {
    v.as_i64().unwrap_or_else(|| panic!("not an integer: {v}"))
}

#[test]
fn ls_lists_a_run_through_a_router_and_sees_a_killed_side_go() {
    let Some(zenohd) = zenohd() else { return };
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path();
    let router = endpoint(free_port());
    let _router = Router::plain("router", &zenohd, &[], &router, &[], logs);
    let watch = spawn(
        "ls-watch",
        &bin("teleop"),
        &["ls", "--mode", "client", "--connect", &router, "--json", "--watch", "0.2"].map(s),
        logs,
    );
    // Its first look, before the run: every process of the run must appear after it.
    wait_until(
        || watch.log_text().lines().any(|l| l.starts_with('{')),
        Duration::from_secs(10),
        "the watch's first look",
    );
    let (run, scen) = ("lsrun", scenario("paper-nominal.toml").display().to_string());
    let args = |role: &str, side: bool| {
        let mut a = vec![scen.clone(), s("--run"), s(run), s("--out"), logs.join(role).display().to_string()];
        a.extend(["--mode", "client", "--connect", &router, "--handshake-timeout", "20"].map(s));
        if side {
            a.extend(["--duration", "6"].map(s));
        }
        if role == "slave" {
            a.extend(["--clock-offset", "0.25"].map(s));
        }
        a
    };
    let emulator = spawn("emulator", &bin("channel-emulator"), &args("emulator", false), logs);
    let mut slave = spawn("slave", &bin("slave"), &args("slave", true), logs);
    let master_spawned = Instant::now();
    let mut master = spawn("master", &bin("master"), &args("master", true), logs);

    // Under way: every side past half a second of run time.
    let mut listed = Value::Null;
    wait_until(
        || {
            listed = run_of(&ls(&router, logs), run).unwrap_or(Value::Null);
            listed != Value::Null
                && roles(&listed) == ["master", "slave", "emulator"]
                && ["master", "slave"].iter().all(|r| status(&listed, r)["run_time_ns"].as_i64() > Some(500_000_000))
                && status(&listed, "emulator")["clock"] != Value::Null
        },
        Duration::from_secs(30),
        "teleop ls to list the run under way with its three processes",
    );
    let since_spawn_ns = master_spawned.elapsed().as_nanos() as i64;
    eprintln!("listed: {listed:#}");
    assert_eq!(listed["scheme"], "proposed");
    assert_eq!(listed["missing"], serde_json::json!([]));
    let (m, sl, e) = (status(&listed, "master"), status(&listed, "slave"), status(&listed, "emulator"));
    for (role, st) in [("master", &m), ("slave", &sl), ("emulator", &e)] {
        assert_eq!(
            (st["run"].as_str(), st["role"].as_str(), st["phase"].as_str()),
            (Some(run), Some(role), Some("running"))
        );
        let run_time = ns(&st["run_time_ns"]);
        // The run started after the master was spawned, with a lead of at least 1 s.
        assert!(
            run_time > 0 && run_time < since_spawn_ns,
            "{role}: run time {run_time} ns, {since_spawn_ns} ns since the master was spawned"
        );
        assert!(ns(&st["uptime_ns"]) > run_time, "{role}: up before the run started");
        assert_eq!((ns(&st["step_ns"]), ns(&st["last_step"])), (1_000_000, 6000), "{role}");
    }
    assert_eq!(ns(&listed["run_time_ns"]), ns(&m["run_time_ns"]), "the run's time is the master's");
    assert_eq!(
        (m["scheme"].as_str(), sl["scheme"].as_str(), e["scheme"].as_str()),
        (Some("proposed"), Some("proposed"), Some("any"))
    );
    for st in [&m, &sl] {
        // A step of the loop, no later than the run time says.
        let (step, bound) = (ns(&st["step"]), ns(&st["run_time_ns"]) / 1_000_000 + 1);
        assert!(step >= 0 && step <= bound, "step {step}, run time {bound} steps");
        assert!(st["safe"].is_boolean());
    }
    assert_eq!(e["step"], Value::Null, "the emulator steps no loop");
    assert_eq!((ns(&m["clock"]["offset_ns"]), ns(&m["clock"]["error_ns"])), (0, 0), "the master is the reference");
    // The true offsets: the slave's clock 250 ms ahead of the master's, the emulator's
    // the same clock (within the two processes' mappings to Unix time, well under 1 ms).
    for (role, st, truth_ns) in [("slave", &sl, 250_000_000), ("emulator", &e, 0)] {
        let (offset, error) = (ns(&st["clock"]["offset_ns"]), ns(&st["clock"]["error_ns"]));
        eprintln!("{role}: clock offset {:+.3} ms ± {:.3} ms", offset as f64 * 1e-6, error as f64 * 1e-6);
        assert!((offset - truth_ns).abs() <= error + 1_000_000, "{role}: {offset} ± {error} ns, truly {truth_ns}");
        assert!(ns(&st["clock"]["exchanges"]) > 0);
    }
    assert_eq!(sl["peers"], serde_json::json!(["master", "emulator"]));

    // Kill the slave: no Bye, no undeclaration, only the closed link.
    let slave_pid = ns(&sl["pid"]) as u32;
    assert_eq!(slave_pid, slave.child.id(), "the status names the slave's process");
    let _ = slave.child.kill();
    let killed = Instant::now();
    let _ = slave.child.wait();
    let (mut after, mut looks) = (Value::Null, 0);
    wait_until(
        || {
            looks += 1;
            after = run_of(&ls(&router, logs), run).unwrap_or(Value::Null);
            after != Value::Null && !roles(&after).contains(&s("slave"))
        },
        GONE_WITHIN,
        "teleop ls to see the slave gone",
    );
    let gone_after = killed.elapsed();
    eprintln!("the killed slave was gone from teleop ls after {:.3} s ({looks} looks)", gone_after.as_secs_f64());
    assert_eq!(roles(&after), ["master", "emulator"]);
    assert_eq!(after["missing"], serde_json::json!(["slave"]));
    // The master, alone, goes into safe mode, and says so.
    wait_until(
        || run_of(&ls(&router, logs), run).is_some_and(|r| status(&r, "master")["safe"] == true),
        Duration::from_secs(5),
        "the master to report safe mode",
    );
    // The watch, started before the run, printed each process appearing and the slave going.
    wait_until(
        || watch.log_text().contains("\"change\":\"gone\""),
        Duration::from_secs(5),
        "the watch to print the slave going",
    );
    let lines: Vec<Value> =
        watch.log_text().lines().filter(|l| l.starts_with('{')).map(|l| serde_json::from_str(l).unwrap()).collect();
    let changes: Vec<(String, String)> = lines
        .iter()
        .flat_map(|l| l["changes"].as_array().cloned().unwrap_or_default())
        .filter(|c| c["run"] == run)
        .map(|c| (c["role"].as_str().unwrap().to_string(), c["change"].as_str().unwrap().to_string()))
        .collect();
    for role in ["master", "slave", "emulator"] {
        assert!(changes.contains(&(s(role), s("appeared"))), "{role} appeared: {changes:?}");
    }
    assert_eq!(changes.iter().filter(|c| c.1 == "gone").collect::<Vec<_>>(), [&(s("slave"), s("gone"))]);
    assert_eq!(lines[0]["changes"], Value::Null, "the first look is the listing alone");
    watch.terminate();

    // The master ends on its own: its token goes with it.
    master.wait_for(Duration::from_secs(30)).expect("the master to finish");
    wait_until(
        || run_of(&ls(&router, logs), run).is_none_or(|r| !roles(&r).contains(&s("master"))),
        GONE_WITHIN,
        "the finished master to leave the listing",
    );
    emulator.terminate();
}

/// `teleop run --mode client --connect ROUTER --live`: every process a client of the
/// router, the live view's too. Its Foxglove frames of `/master/state` are the master's
/// trace rows at their times, and `teleop ls` lists the run while it goes.
#[test]
fn a_run_of_clients_of_a_router_is_listed_and_feeds_the_live_view() {
    use tokio_tungstenite::tungstenite::{self, client::IntoClientRequest, Message};
    let Some(zenohd) = zenohd() else { return };
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path();
    let router = endpoint(free_port());
    let _router = Router::plain("router", &zenohd, &[], &router, &[], logs);
    let (port, out) = (free_port(), logs.join("run"));
    let mut args = vec![s("run"), scenario("paper-nominal.toml").display().to_string()];
    args.extend(["--scheme", "proposed", "--duration", "4", "--mode", "client", "--connect", &router].map(s));
    args.extend([s("--out"), out.display().to_string(), s("--live"), format!("127.0.0.1:{port}")]);
    let mut run = spawn("teleop-run", &bin("teleop"), &args, logs);
    let mut stream = None;
    wait_until(
        || {
            stream = std::net::TcpStream::connect(("127.0.0.1", port)).ok();
            stream.is_some()
        },
        Duration::from_secs(30),
        "the live view to listen",
    );
    let stream = stream.unwrap();
    stream.set_read_timeout(Some(Duration::from_millis(500))).unwrap();
    let mut req = format!("ws://127.0.0.1:{port}/").into_client_request().unwrap();
    req.headers_mut().insert("sec-websocket-protocol", "foxglove.websocket.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::client(req, stream).unwrap();
    let mut texts = Vec::new();
    while texts.len() < 2 {
        if let Message::Text(t) = ws.read().unwrap() {
            texts.push(serde_json::from_str::<Value>(t.as_str()).unwrap());
        }
    }
    let chans = texts[1]["channels"].as_array().unwrap().clone();
    let state = chans.iter().find(|c| c["topic"] == "/master/state").unwrap().clone();
    let sub = serde_json::json!({ "op": "subscribe", "subscriptions": [{ "id": 7, "channelId": state["id"] }] });
    ws.send(Message::text(sub.to_string())).unwrap();
    let mut frames: Vec<(u64, Vec<(String, String)>)> = Vec::new();
    let mut listed = None;
    let t0 = Instant::now();
    while frames.len() < 100 || listed.is_none() {
        assert!(t0.elapsed() < Duration::from_secs(40), "{} frames after 40 s, listed: {listed:?}", frames.len());
        if listed.is_none() && frames.len() % 20 == 10 {
            let all = ls(&router, logs);
            listed =
                all["runs"].as_array().unwrap().iter().find(|r| roles(r) == ["master", "slave", "emulator"]).cloned();
        }
        let frame = match ws.read() {
            Ok(Message::Binary(b)) => b,
            Ok(_) => continue,
            Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
            Err(e) => panic!("{e}"),
        };
        let time = u64::from_le_bytes(frame[5..13].try_into().unwrap());
        let fields = common::output::topics::decode(state["schema"].as_str().unwrap(), &frame[13..]).unwrap();
        frames.push((time, fields.into_iter().map(|(n, v)| (n, v.csv_text())).collect()));
    }
    let _ = ws.close(None);
    let listed = listed.unwrap();
    assert_eq!(listed["scheme"], "proposed");
    let status = run.wait_for(Duration::from_secs(60)).expect("teleop run to finish");
    assert!(status.success() || status.code() == Some(3), "{}", run.log_text());
    assert!(run.log_text().contains("proposed: "), "{}", run.log_text());
    // Each frame is the master's trace row at its time: x and v, bit for bit.
    let trace = std::fs::read_to_string(out.join("proposed/master/trace.csv")).unwrap();
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: std::collections::HashMap<u64, (String, String)> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .map(|r| (tests::mcap_check::t_ns(r[at("t_s")]), (r[at("x")].to_string(), r[at("v")].to_string())))
        .collect();
    for (time, fields) in &frames {
        let get = |n: &str| fields.iter().find(|f| f.0 == n).map(|f| f.1.clone()).unwrap();
        assert_eq!(Some(&(get("x"), get("v"))), rows.get(time), "the frame at {time} ns");
    }
    eprintln!("{} live frames through the router, each the master's trace row", frames.len());
}

#[test]
fn bad_input_to_ls_is_one_line_and_exit_code_2() {
    let cases: [(&[&str], &str); 5] = [
        (&["--watch", "0"], "--watch: a number of seconds, more than 0 and at most 3600, got 0"),
        (&["--timeout", "nan"], "--timeout: a number of seconds"),
        (&["--run", "a/b"], "--run `a/b`: use letters, digits"),
        (&["--mode", "client"], "--mode client needs its router"),
        (&["--connect", "nonsense"], "nonsense"),
    ];
    for (args, want) in cases {
        let o = Command::new(bin("teleop")).arg("ls").args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: want {want:?} in {err}");
    }
}
