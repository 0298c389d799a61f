//! The MCAP recordings and the live view, against the real binaries: every
//! trace.mcap that `teleop sim`, `teleop run` and the sides write reads back with the
//! `mcap` crate's reader with every topic, one message per CSV row and the CSV's
//! values bit for bit; a side killed with SIGKILL leaves a file that reads up to its
//! last flushed chunk, and a rejoin starts the next file; recording changes no
//! trajectory; `teleop run --live` serves the Foxglove WebSocket protocol, each joint
//! of a run of several on channels of its own.

use common::scenario::fnv1a;
use runtime::mcap::{read, McapRead};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tests::mcap_check::{cells, check_releases, check_side, check_trace};
use tests::{bin, endpoint, exclusive, free_port, run_to_end, scenario, spawn, wait_until};

fn s(v: &str) -> String {
    v.to_string()
}

fn read_file(path: &Path) -> McapRead {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    read(&bytes).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()))
}

fn text(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every topic's messages as (log time, field texts): equal texts are equal bits, and
/// NaN equals NaN.
/// A topic's name, schema text and messages as (log time, field texts).
type TopicTexts = (String, String, Vec<(u64, Vec<String>)>);

fn texts(r: &McapRead) -> Vec<TopicTexts> {
    let topics = r.topics.iter();
    let msgs = |m: &[(u64, common::output::topics::Fields)]| -> Vec<(u64, Vec<String>)> {
        m.iter().map(|(t, f)| (*t, f.iter().map(|(n, v)| format!("{n}={}", v.csv_text())).collect())).collect()
    };
    topics.map(|(name, t)| (name.clone(), t.schema_text.clone(), msgs(&t.messages))).collect()
}

/// `teleop sim paper-nominal --duration 2` into `out` with `extra` flags.
fn sim(out: &Path, extra: &[&str]) {
    let mut args = vec![s("sim"), scenario("paper-nominal.toml").display().to_string(), s("--duration"), s("2")];
    args.extend([s("--out"), out.display().to_string()]);
    args.extend(extra.iter().map(|e| s(e)));
    let logs = out.parent().unwrap();
    let (status, log) = run_to_end(&bin("teleop"), &args, logs, "teleop-sim", Duration::from_secs(60));
    assert!(status.success(), "{log}");
}

#[test]
fn sim_mcap_has_every_topic_and_the_csv_values_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    sim(&out, &[]);
    let r = read_file(&out.join("trace.mcap"));
    assert_eq!(r.torn, None);
    let compared = check_trace(&r, &text(&out.join("trace.csv")));
    // The scenario's 5 schemes x 2001 steps x the 41 columns besides scheme and t_s.
    assert_eq!(compared, 5 * 2001 * 41);
    let names: Vec<&str> = r.attachments.iter().map(|a| a.0.as_str()).collect();
    assert_eq!(names, ["paper-nominal.toml", "summary.json"]);
    assert_eq!(r.attachments[1].2, std::fs::read(out.join("summary.json")).unwrap());
    let run = &r.metadata.iter().find(|m| m.0 == "run").expect("a run metadata record").1;
    assert_eq!(
        (run["command"].as_str(), run["schemes"].as_str()),
        ("sim", "proposed,no-prediction,wave,tdpa,proposed-passive")
    );
    // No prediction: its predictor copies are NaN, on the topic as in the CSV.
    let copies = &r.topics["/no-prediction/master/predictor"].messages;
    assert!(copies.iter().all(|(_, f)| f.iter().all(|(_, v)| v.csv_text() == "NaN")));
}

#[test]
fn recording_as_mcap_changes_no_trajectory_and_export_writes_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    let digest = |p: &Path| fnv1a([std::fs::read(p).unwrap().as_slice()]);
    let (csv, both, mcap) = (dir.path().join("csv"), dir.path().join("both"), dir.path().join("mcap"));
    sim(&csv, &["--trace", "csv"]);
    sim(&both, &["--trace", "both"]);
    sim(&mcap, &["--trace", "mcap"]);
    assert!(!csv.join("trace.mcap").exists() && !mcap.join("trace.csv").exists());
    for f in ["trace.csv", "summary.json"] {
        assert_eq!(digest(&csv.join(f)), digest(&both.join(f)), "{f} with and without MCAP");
    }
    assert_eq!(digest(&both.join("summary.json")), digest(&mcap.join("summary.json")));
    let (with_csv, alone) = (read_file(&both.join("trace.mcap")), read_file(&mcap.join("trace.mcap")));
    assert_eq!(texts(&with_csv), texts(&alone), "the same messages whether or not the CSV is written");
    // `teleop export` of the CSV folder: the very messages teleop sim wrote.
    let exported = dir.path().join("exported.mcap");
    let args =
        [s("export"), csv.display().to_string(), s("--to"), s("mcap"), s("--out"), exported.display().to_string()];
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-export", Duration::from_secs(60));
    assert!(status.success(), "{log}");
    assert_eq!(texts(&read_file(&exported)), texts(&alone));
    // A folder without a trace: one line naming the file.
    let args = [s("export"), dir.path().join("none").display().to_string(), s("--to"), s("mcap")];
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-export-bad", Duration::from_secs(60));
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(log.contains("none/trace.csv"), "{log}");
}

#[test]
fn run_mcap_and_each_sides_mcap_hold_the_csv_rows_bit_for_bit() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("net");
    let mut args = vec![s("run"), scenario("paper-nominal.toml").display().to_string(), s("--scheme"), s("proposed")];
    args.extend([s("--duration"), s("3"), s("--out"), out.display().to_string()]);
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-run", Duration::from_secs(120));
    // A degraded run (exit 3, a machine stall) still writes every file.
    assert!(status.success() || status.code() == Some(3), "{log}");
    let joined = read_file(&out.join("trace.mcap"));
    assert_eq!(joined.torn, None);
    let compared = check_trace(&joined, &text(&out.join("trace.csv")));
    assert!(compared > 2900 * 30, "{compared} values");
    // The emulator's releases: every sample it published, both directions.
    let releases = text(&out.join("proposed").join("emulator").join("releases.csv"));
    let n = check_releases(&joined, "/proposed/emulator", &releases);
    let emu = tests::read_emulator(&out.join("proposed").join("emulator").join("emulator.json"));
    assert_eq!(n as u64, 6 * (emu.m2s.forwarded + emu.s2m.forwarded), "six fields a release, every one recorded");
    for role in ["master", "slave"] {
        let d = out.join("proposed").join(role);
        let (trace, inbox) = (text(&d.join("trace.csv")), text(&d.join("inbox.csv")));
        check_side(&joined, &format!("/proposed/sides/{role}"), &trace, &inbox);
        let own = read_file(&d.join("trace.mcap"));
        assert_eq!(own.torn, None, "{role}: its file was finished");
        let n = check_side(&own, &format!("/{role}"), &trace, &inbox);
        eprintln!("{role}: {n} values of trace.mcap equal to its CSV files");
        assert_eq!(own.attachments[0].0, "scenario.toml");
        let meta = tests::read_meta(&d.join("meta.json"));
        let m = meta.recording.mcap.as_ref().expect("MCAP stats in meta.json");
        assert_eq!((m.rows_lost, m.error.as_deref()), (0, None), "{role}: {m:?}");
        assert_eq!(m.rows_written, (cells(&trace).1.len() + cells(&inbox).1.len()) as u64);
    }
}

/// The trace CSVs of a run's folder of two joints: `trace.csv` and `trace-2.csv`.
fn two_joint_csvs(out: &Path) -> Vec<String> {
    vec![text(&out.join("trace.csv")), text(&out.join("trace-2.csv"))]
}

/// `teleop sim` of the two-link arm: each scheme's `/<scheme>/master/joint_states` and
/// `/<scheme>/slave/joint_states` hold one `sensor_msgs/msg/JointState` a step with both
/// joints, named `joint1` and `joint2`, their values the CSVs' (`trace.csv` for joint 1,
/// `trace-2.csv` for joint 2) bit for bit; `teleop export` of the folder writes the same.
#[test]
fn sim_of_two_joints_has_both_in_one_joint_state_a_step() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("arm");
    let mut args = vec![s("sim"), scenario("two-link-arm.toml").display().to_string(), s("--duration"), s("2")];
    args.extend([s("--out"), out.display().to_string()]);
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-sim", Duration::from_secs(60));
    assert!(status.success(), "{log}");
    let r = read_file(&out.join("trace.mcap"));
    assert_eq!(r.torn, None);
    check_trace(&r, &text(&out.join("trace.csv")));
    let csvs = two_joint_csvs(&out);
    let (header, rows) = cells(&csvs[0]);
    let scheme = header.iter().position(|h| h == "scheme").unwrap();
    let mut schemes: Vec<&str> = rows.iter().map(|r| r[scheme].as_str()).collect();
    schemes.dedup();
    let mut compared = 0;
    for scheme in &schemes {
        for role in ["master", "slave"] {
            let steps = tests::mcap_check::trace_joint_steps(&csvs, scheme, role);
            assert!(steps.iter().all(|(_, joints)| joints.len() == 2));
            let topic = format!("/{scheme}/{role}/joint_states");
            compared += tests::mcap_check::check_joint_states(&r, &topic, &["joint1", "joint2"], &steps);
        }
    }
    // Each scheme's 2001 steps, 2 sides, 2 joints, 3 values.
    assert_eq!(compared, schemes.len() * 2001 * 2 * 2 * 3);
    let exported = dir.path().join("exported.mcap");
    let args =
        [s("export"), out.display().to_string(), s("--to"), s("mcap"), s("--out"), exported.display().to_string()];
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-export", Duration::from_secs(60));
    assert!(status.success(), "{log}");
    assert_eq!(texts(&read_file(&exported)), texts(&r));
}

/// `teleop run` of the two-link arm: the joined trace.mcap's JointState topics (the
/// run's, from its trace CSVs, and each side's own record) hold one message a step with
/// both joints, each side's own trace.mcap one every 10 ms, equal to the CSVs bit for
/// bit.
#[test]
fn run_of_two_joints_records_both_in_one_joint_state() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("net");
    let mut args = vec![s("run"), scenario("two-link-arm.toml").display().to_string(), s("--scheme"), s("proposed")];
    args.extend([s("--duration"), s("2"), s("--out"), out.display().to_string()]);
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-run", Duration::from_secs(120));
    assert!(status.success() || status.code() == Some(3), "{log}");
    let joined = read_file(&out.join("trace.mcap"));
    assert_eq!(joined.torn, None);
    let names = ["joint1", "joint2"];
    let csvs = two_joint_csvs(&out);
    for role in ["master", "slave"] {
        let steps = tests::mcap_check::trace_joint_steps(&csvs, "proposed", role);
        assert!(steps.len() > 1900 && steps.iter().all(|(_, j)| j.len() == 2), "{} steps", steps.len());
        tests::mcap_check::check_joint_states(&joined, &format!("/proposed/{role}/joint_states"), &names, &steps);
        let trace = text(&out.join("proposed").join(role).join("trace.csv"));
        let steps = tests::mcap_check::side_joint_steps(&trace);
        assert!(steps.len() > 1900 && steps.iter().all(|(_, j)| j.len() == 2), "{role}: {} steps", steps.len());
        let topic = format!("/proposed/sides/{role}/joint_states");
        tests::mcap_check::check_joint_states(&joined, &topic, &names, &steps);
        let own = read_file(&out.join("proposed").join(role).join("trace.mcap"));
        let own_steps = tests::mcap_check::every_10_ms(&steps);
        let n = tests::mcap_check::check_joint_states(&own, &format!("/{role}/joint_states"), &names, &own_steps);
        eprintln!("{role}: {n} joint values of its trace.mcap equal to its trace.csv");
    }
}

/// Three processes of one run in a temporary folder, started by hand so that a side can
/// be killed and started again.
struct Run {
    dir: tempfile::TempDir,
    ports: [u16; 3],
}

impl Run {
    fn out(&self, role: &str) -> PathBuf {
        self.dir.path().join(role)
    }

    fn spawn(&self, role: &str, log: &str) -> tests::Proc {
        let [pm, ps, pe] = self.ports;
        let file = scenario("paper-nominal.toml").display().to_string();
        let mut a = vec![file, s("--run"), s("mcap-crash"), s("--out"), self.out(role).display().to_string()];
        if role != "emulator" {
            a.extend([s("--duration"), s("6")]);
        }
        let net = match role {
            "emulator" => vec![s("--listen"), endpoint(pe)],
            "slave" => vec![s("--listen"), endpoint(ps), s("--connect"), endpoint(pe)],
            _ => vec![s("--listen"), endpoint(pm), s("--connect"), endpoint(ps), s("--connect"), endpoint(pe)],
        };
        a.extend(net);
        let exe = bin(if role == "emulator" { "channel-emulator" } else { role });
        spawn(log, &exe, &a, self.dir.path())
    }

    fn csv_rows(&self, role: &str) -> usize {
        cells(&std::fs::read_to_string(self.out(role).join("trace.csv")).unwrap_or_default()).1.len()
    }
}

/// SIGKILL of the slave mid-run: its trace.mcap has no footer but reads, with the
/// `mcap` crate's reader, up to its last flushed chunk: every message there equal to
/// the CSV row of the same step, and at most a flush interval and a chunk behind the
/// CSV. Started again, it rejoins into trace.2.mcap, a complete file.
#[test]
fn a_killed_side_leaves_an_mcap_readable_to_its_last_chunk_and_rejoins_into_the_next() {
    let _one = exclusive();
    let run = Run { dir: tempfile::tempdir().unwrap(), ports: [free_port(), free_port(), free_port()] };
    let mut emulator = run.spawn("emulator", "emulator");
    let mut slave = run.spawn("slave", "slave");
    let mut master = run.spawn("master", "master");
    wait_until(|| run.csv_rows("slave") >= 2000, Duration::from_secs(40), "the slave to record 2 s");
    slave.child.kill().unwrap(); // SIGKILL
    slave.child.wait().unwrap();
    let csv_rows = run.csv_rows("slave");
    let torn = read_file(&run.out("slave").join("trace.mcap"));
    assert!(torn.torn.is_some(), "a killed writer leaves no footer: {:?}", torn.torn);
    let trace = text(&run.out("slave").join("trace.csv"));
    let (header, rows) = cells(&trace);
    let recorded = &torn.topics["/slave/trace"].messages;
    eprintln!("killed: {} rows in trace.csv, {} on /slave/trace in the torn trace.mcap", csv_rows, recorded.len());
    // 200 ms of flush interval plus a 256 KiB chunk (about 550 rows of all topics).
    // (The two writer threads race by a row or so: the CSV one flushes every burst.)
    assert!(recorded.len() + 700 >= csv_rows && recorded.len() <= csv_rows + 5, "{} of {csv_rows}", recorded.len());
    let head: Vec<&Vec<String>> = rows.iter().take(recorded.len()).collect();
    let t = header.iter().position(|h| h == "t_s").unwrap();
    for name in tests::mcap_check::SIDE_TOPICS {
        let topic = &torn.topics[&format!("/slave/{name}")];
        let k = topic.messages.len().min(head.len());
        tests::mcap_check::check_topics(
            &McapRead { topics: [(format!("/slave/{name}"), topic_prefix(topic, k))].into(), ..McapRead::default() },
            "/slave",
            &[name],
            &header,
            &head[..k],
            |row| tests::mcap_check::t_ns(&row[t]),
        );
    }
    let mut restarted = run.spawn("slave", "slave-restarted");
    for p in [&mut master, &mut emulator, &mut restarted] {
        let status = p.wait_for(Duration::from_secs(40)).unwrap_or_else(|| panic!("{} did not finish", p.name));
        assert!(status.success(), "{} exited with {status}:\n{}", p.name, p.log_text());
    }
    let second = read_file(&run.out("slave").join("trace.2.mcap"));
    assert_eq!(second.torn, None);
    let rejoined = &second.topics["/slave/trace"].messages;
    let first_s = rejoined.first().map_or(0.0, |m| m.0 as f64 * 1e-9);
    assert!(first_s > 2.0 && rejoined.last().is_some_and(|m| m.0 == 6_000_000_000), "{first_s} s ..");
    // `teleop export` of the side's folder joins both parts from the CSV files.
    let joined = run.out("slave").join("joined.mcap");
    let dir = run.out("slave").display().to_string();
    let args = [s("export"), dir, s("--to"), s("mcap"), s("--out"), joined.display().to_string()];
    let (status, log) = run_to_end(&bin("teleop"), &args, run.dir.path(), "teleop-export", Duration::from_secs(60));
    assert!(status.success(), "{log}");
    let inbox = text(&run.out("slave").join("inbox.csv"));
    check_side(&read_file(&joined), "/slave", &text(&run.out("slave").join("trace.csv")), &inbox);
}

/// The first `k` messages of a topic.
fn topic_prefix(t: &runtime::mcap::TopicRead, k: usize) -> runtime::mcap::TopicRead {
    runtime::mcap::TopicRead { messages: t.messages[..k].to_vec(), ..t.clone() }
}

/// A Foxglove WebSocket client of the live view on `port` once it listens, with its
/// handshake's response.
fn live_client(
    port: u16,
) -> (
    tokio_tungstenite::tungstenite::WebSocket<std::net::TcpStream>,
    tokio_tungstenite::tungstenite::handshake::client::Response,
) {
    use tokio_tungstenite::tungstenite::{self, client::IntoClientRequest};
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
    tungstenite::client(req, stream).unwrap()
}

/// `teleop run --live`: a WebSocket client offers `foxglove.websocket.v1`, gets
/// serverInfo and the advertised channels, subscribes to two of them and receives
/// Message Data frames whose CDR payloads are, bit for bit, the side's trace row and the
/// run's trace row at the frame's time, 100 per second of run time. The sides' replays
/// of that run are exact: the live view changed nothing they computed.
#[test]
fn the_live_view_serves_foxglove_websocket_with_the_trace_values() {
    use tokio_tungstenite::tungstenite::{self, Message};
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live");
    let port = free_port();
    let mut args = vec![s("run"), scenario("paper-nominal.toml").display().to_string(), s("--scheme"), s("proposed")];
    args.extend([s("--duration"), s("4"), s("--out"), out.display().to_string()]);
    args.extend([s("--live"), format!("127.0.0.1:{port}")]);
    let mut run = spawn("teleop-run", &bin("teleop"), &args, dir.path());
    let (mut ws, resp) = live_client(port);
    assert_eq!(resp.headers()["sec-websocket-protocol"], "foxglove.websocket.v1");
    let mut json = || -> serde_json::Value {
        match ws.read().unwrap() {
            Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
            other => panic!("expected a text message, got {other:?}"),
        }
    };
    assert_eq!(json()["op"], "serverInfo");
    let adv = json();
    assert_eq!(adv["op"], "advertise");
    let chans = adv["channels"].as_array().unwrap().clone();
    let chan =
        |topic: &str| chans.iter().find(|c| c["topic"] == topic).unwrap_or_else(|| panic!("no {topic}: {chans:?}"));
    let (state, error) = (chan("/master/state"), chan("/slave/error"));
    for c in [state, error] {
        assert_eq!((c["encoding"].as_str(), c["schemaEncoding"].as_str()), (Some("cdr"), Some("ros2msg")));
    }
    assert_eq!(state["schema"], "float64 x\nfloat64 v\nfloat64 force_sent\n");
    let sub = serde_json::json!({ "op": "subscribe", "subscriptions": [
        { "id": 10, "channelId": state["id"] }, { "id": 11, "channelId": error["id"] } ] });
    ws.send(Message::text(sub.to_string())).unwrap();
    let schema = |c: &serde_json::Value| c["schema"].as_str().unwrap().to_string();
    let (state_schema, error_schema) = (schema(state), schema(error));
    let mut got: Vec<(u32, u64, Vec<String>)> = Vec::new();
    let t0 = std::time::Instant::now();
    while got.iter().filter(|g| g.0 == 10).count() < 150 || got.iter().filter(|g| g.0 == 11).count() < 150 {
        assert!(t0.elapsed() < Duration::from_secs(40), "{} frames after 40 s", got.len());
        let frame = match ws.read() {
            Ok(Message::Binary(b)) => b,
            Ok(_) => continue,
            Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(frame[0], 1, "opcode of Message Data");
        let sub_id = u32::from_le_bytes(frame[1..5].try_into().unwrap());
        let time = u64::from_le_bytes(frame[5..13].try_into().unwrap());
        let text = if sub_id == 10 { &state_schema } else { &error_schema };
        let fields = common::output::topics::decode(text, &frame[13..]).unwrap();
        // The state's x and v (force_sent is the sample's force, not a trace column).
        let fields = fields.iter().filter(|(n, _)| n != "force_sent");
        got.push((sub_id, time, fields.map(|(n, v)| format!("{n}={}", v.csv_text())).collect()));
    }
    let _ = ws.close(None);
    let status = run.wait_for(Duration::from_secs(60)).expect("teleop run to finish");
    assert!(status.success() || status.code() == Some(3), "{}", run.log_text());
    // Against the master's trace.csv and the run's trace.csv, by time.
    let by_time = |csv: &str, cols: &[(&str, &str)]| -> std::collections::HashMap<u64, Vec<String>> {
        let (header, rows) = cells(csv);
        let at = |n: &str| header.iter().position(|h| h == n).unwrap();
        let t = at("t_s");
        rows.iter()
            .map(|r| {
                (
                    tests::mcap_check::t_ns(&r[t]),
                    cols.iter().map(|(live, col)| format!("{live}={}", r[at(col)])).collect(),
                )
            })
            .collect()
    };
    let master = by_time(&text(&out.join("proposed/master/trace.csv")), &[("x", "x"), ("v", "v")]);
    let joined = by_time(&text(&out.join("trace.csv")), &[("x_r", "xs_r"), ("e", "exs")]);
    for (sub_id, time, fields) in &got {
        let want = if *sub_id == 10 { master.get(time) } else { joined.get(time) };
        assert_eq!(Some(fields), want, "subscription {sub_id} at {time} ns");
    }
    let times: Vec<u64> = got.iter().filter(|g| g.0 == 10).map(|g| g.1).collect();
    // One per 10 ms period of run time at most (a late one starts its period late).
    let period = |t: &u64| *t / 10_000_000;
    assert!(times.windows(2).all(|w| period(&w[1]) > period(&w[0])), "100 Hz at most: {times:?}");
    let on_grid = times.iter().filter(|t| *t % 10_000_000 == 0).count();
    assert!(on_grid * 10 >= times.len() * 9, "{on_grid} of {} on the 10 ms grid", times.len());
    for role in ["master", "slave"] {
        tests::replays_identically(&out.join("proposed").join(role), dir.path());
    }
}

/// `teleop run --live` of the two-link arm (two joints): the server advertises joint 1's
/// eight channels and joint 2's four (`/master/joint2/state`, ...), and the frames of
/// `/master/joint2/state`, `/slave/joint2/error` and `/master/state` are, bit for bit,
/// the master's trace rows of joint 2 and of joint 1 and the run's `trace-2.csv` at the
/// frame's time.
#[test]
fn the_live_view_of_two_joints_sends_each_joint_on_its_own_channels() {
    use tokio_tungstenite::tungstenite::{self, Message};
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live");
    let port = free_port();
    let mut args = vec![s("run"), scenario("two-link-arm.toml").display().to_string(), s("--scheme"), s("proposed")];
    args.extend([s("--duration"), s("3"), s("--out"), out.display().to_string(), s("--trace"), s("csv")]);
    args.extend([s("--live"), format!("127.0.0.1:{port}")]);
    let mut run = spawn("teleop-run", &bin("teleop"), &args, dir.path());
    let (mut ws, _) = live_client(port);
    let mut json = || -> serde_json::Value {
        match ws.read().unwrap() {
            Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
            other => panic!("expected a text message, got {other:?}"),
        }
    };
    assert_eq!(json()["op"], "serverInfo");
    let chans = json()["channels"].as_array().unwrap().clone();
    let listed: Vec<(u64, &str)> =
        chans.iter().map(|c| (c["id"].as_u64().unwrap(), c["topic"].as_str().unwrap())).collect();
    let sides = ["master", "slave"];
    let mut want: Vec<String> =
        sides.iter().flat_map(|s| ["state", "error", "delay", "safe"].map(|t| format!("/{s}/{t}"))).collect();
    want.extend(sides.iter().flat_map(|s| ["state", "error"].map(|t| format!("/{s}/joint2/{t}"))));
    assert_eq!(listed, want.iter().enumerate().map(|(i, t)| (i as u64 + 1, t.as_str())).collect::<Vec<_>>());
    let chan = |topic: &str| chans.iter().find(|c| c["topic"] == topic).unwrap().clone();
    // Subscription 10: joint 2's master state, 11: joint 2's slave error, 12: joint 1's
    // master state.
    let subscribed =
        [(10, chan("/master/joint2/state")), (11, chan("/slave/joint2/error")), (12, chan("/master/state"))];
    let subs: Vec<serde_json::Value> =
        subscribed.iter().map(|(id, c)| serde_json::json!({ "id": id, "channelId": c["id"] })).collect();
    ws.send(Message::text(serde_json::json!({ "op": "subscribe", "subscriptions": subs }).to_string())).unwrap();
    let mut got: Vec<(u32, u64, Vec<String>)> = Vec::new();
    let t0 = std::time::Instant::now();
    while subscribed.iter().any(|(id, _)| got.iter().filter(|g| g.0 == *id).count() < 100) {
        assert!(t0.elapsed() < Duration::from_secs(40), "{} frames after 40 s", got.len());
        let frame = match ws.read() {
            Ok(Message::Binary(b)) => b,
            Ok(_) => continue,
            Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(frame[0], 1, "opcode of Message Data");
        let sub_id = u32::from_le_bytes(frame[1..5].try_into().unwrap());
        let time = u64::from_le_bytes(frame[5..13].try_into().unwrap());
        let (_, c) = subscribed.iter().find(|(id, _)| *id == sub_id).unwrap();
        let fields = common::output::topics::decode(c["schema"].as_str().unwrap(), &frame[13..]).unwrap();
        let fields = fields.iter().filter(|(n, _)| n != "force_sent");
        got.push((sub_id, time, fields.map(|(n, v)| format!("{n}={}", v.csv_text())).collect()));
    }
    let _ = ws.close(None);
    let status = run.wait_for(Duration::from_secs(60)).expect("teleop run to finish");
    assert!(status.success() || status.code() == Some(3), "{}", run.log_text());
    // The rows of `csv` (of joint `joint` from 0, if it has a `joint` column) by time.
    let by_time = |csv: &str, joint: &str, cols: &[(&str, &str)]| -> std::collections::HashMap<u64, Vec<String>> {
        let (header, rows) = cells(csv);
        let at = |n: &str| header.iter().position(|h| h == n);
        let (t, j) = (at("t_s").unwrap(), at("joint"));
        rows.iter()
            .filter(|r| j.is_none_or(|j| r[j] == joint))
            .map(|r| {
                let fields = cols.iter().map(|(live, col)| format!("{live}={}", r[at(col).unwrap()])).collect();
                (tests::mcap_check::t_ns(&r[t]), fields)
            })
            .collect()
    };
    let master = text(&out.join("proposed/master/trace.csv"));
    let want = [
        (10, by_time(&master, "1", &[("x", "x"), ("v", "v")])),
        (11, by_time(&text(&out.join("trace-2.csv")), "", &[("x_r", "xs_r"), ("e", "exs")])),
        (12, by_time(&master, "0", &[("x", "x"), ("v", "v")])),
    ];
    for (sub_id, time, fields) in &got {
        let (_, rows) = want.iter().find(|(id, _)| id == sub_id).unwrap();
        assert_eq!(Some(fields), rows.get(time), "subscription {sub_id} at {time} ns");
    }
}
