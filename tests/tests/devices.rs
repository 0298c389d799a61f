//! External plants against the real processes: each side's plant is a
//! `teleop device` process over Zenoh (`teleop/<run>/<side>/plant/{state,command}`).
//! A networked run with the slave's plant external, and one with both, track the
//! in-process simulation of the same scenario within 10 %; a device killed mid-run puts
//! its side in safe mode within the state timeout plus one step, and the side resumes when the device is started again;
//! garbage, non-finite and foreign states on the state key are dropped and counted and
//! never reach the node. Each test runs a few seconds of real time plus the handshake;
//! every wait and every sending loop is bounded.

use common::output::{InboxRow, Record, SideRow};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tests::*;
use zenoh::Wait;

fn s(v: &str) -> String {
    v.to_string()
}

/// The scenario `base` with the plants named external, a state timeout of 0.2 s (a stall
/// of this shared machine shorter than that is not a device fault), written into `dir`.
fn external_scenario(dir: &Path, base: &str, sides: &[&str], extra: &str) -> PathBuf {
    let mut text = std::fs::read_to_string(scenario(base)).unwrap();
    for side in sides {
        text.push_str(&format!("\n[{side}.plant]\nkind = \"external\"\nstate_timeout_s = 0.2\n"));
    }
    text.push_str(extra);
    let path = dir.join("external.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn trace(dir: &Path) -> Vec<SideRow> {
    SideRow::read(&std::fs::read_to_string(dir.join("trace.csv")).unwrap()).unwrap()
}

fn inbox(dir: &Path) -> Vec<InboxRow> {
    InboxRow::read(&std::fs::read_to_string(dir.join("inbox.csv")).unwrap()).unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    percentile(&v, 0.5)
}

/// The device log's `command latency ... p50 X` figure (ms).
fn command_latency_p50_ms(log: &Path) -> f64 {
    let text = std::fs::read_to_string(log).unwrap();
    let line = text.lines().rfind(|l| l.contains("command latency")).unwrap_or_else(|| panic!("no latency in {text}"));
    line.split("p50 ").nth(1).and_then(|t| t.split(' ').next()).and_then(|v| v.parse().ok()).unwrap()
}

/// A networked run whose `sides` have external plants, each driven by a `teleop device`
/// at 2 kHz that `teleop run --external` starts (one more attempt if the first is
/// spoilt: a stall of this shared machine longer than the timeout lets a plant run on
/// with a held command). Returns the problems of the last attempt (the exit status and
/// the rms errors against the in-process simulation, which integrates the same plants
/// itself, outside `within`), its summary.json and its folder.
fn external_run(dir: &Path, base: &str, sides: &[&str], within: f64) -> (Vec<String>, serde_json::Value, PathBuf) {
    let path = external_scenario(dir, base, sides, "");
    let attempt = |k: u32| -> (Vec<String>, serde_json::Value, PathBuf) {
        let out = dir.join(format!("run-{k}"));
        let args: Vec<String> = ["run", path.to_str().unwrap(), "--scheme", "proposed", "--duration", "6"]
            .iter()
            .map(|a| a.to_string())
            .chain([s("--external"), sides.join(","), s("--out"), out.display().to_string()])
            .collect();
        let (status, log) =
            run_to_end(&bin("teleop"), &args, dir, &format!("teleop-run-{k}"), Duration::from_secs(120));
        let summary = json(&out.join("summary.json"));
        let e = &summary["proposed"];
        let mut problems = Vec::new();
        if !status.success() {
            problems.push(format!("teleop run exited {status}: {}", log.lines().last().unwrap_or("")));
        }
        for field in ["rms_exm", "rms_exs"] {
            let ratio = f(&e["fidelity"][field]);
            if !(1.0 / within..=within).contains(&ratio) {
                problems.push(format!("{field}: networked/simulated = {ratio}"));
            }
        }
        (problems, summary, out)
    };
    let (problems, summary, out) = attempt(1);
    if problems.is_empty() {
        return (problems, summary, out);
    }
    eprintln!("first attempt spoilt ({problems:?}); trying once more");
    attempt(2)
}

/// What every external side of a finished run must show: complete, every state taken
/// and every command sent, no fault, the age of each state used, an exact replay.
fn check_external_side(run: &Path, side: &str, e: &serde_json::Value) {
    let meta = read_meta(&run.join(side).join("meta.json"));
    let plant = meta.plant.as_ref().expect("an external plant's account");
    assert!(meta.completed, "{side}: {meta:?}");
    assert_eq!(plant.kind, "external");
    assert!(plant.taken > 5000 && plant.commands_sent == 6001, "{side}: {plant:?}");
    assert_eq!((plant.dropped_undecodable, plant.dropped_foreign, plant.device_faults), (0, 0, 0), "{side}");
    let rows = trace(&run.join(side));
    assert!(rows.iter().all(|r| !r.device_fault && r.device_age_s.is_finite()), "{side}: a device fault");
    let age_ms = median(rows.iter().map(|r| r.device_age_s * 1e3).collect());
    let cmd_ms = command_latency_p50_ms(&run.join(format!("{side}-device.log")));
    eprintln!(
        "{side}: rms ratio {:.4}; state age at use p50 {age_ms:.3} ms; command latency p50 {cmd_ms:.3} ms",
        f(&e["fidelity"][if side == "master" { "rms_exm" } else { "rms_exs" }])
    );
    tests::replays_identically(&run.join(side), &run.join(side));
}

/// The slave's plant external (the robot side, as with a ROS 2 robot): the rms errors
/// are within 10 % of the in-process simulation, no safe mode, and the slave replays
/// exactly from its inbox (which holds the device states it took).
#[test]
fn an_external_slave_plant_driven_by_a_device_process_tracks_the_in_process_run() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let (problems, summary, out) = external_run(dir.path(), "paper-nominal.toml", &["slave"], 1.1);
    let e = &summary["proposed"];
    assert!(problems.is_empty(), "{problems:?}\n{e:#}");
    check_external_side(&out.join("proposed"), "slave", e);
}

/// Both plants external, each driven by its own device process: the rms errors are
/// within 10 % of the in-process simulation (the master's measured force predicted over
/// its age and `lead_s`, docs/model.md section 16), no fault, both replay exactly; the
/// figures are printed.
#[test]
fn both_plants_external_driven_by_device_processes_track_the_in_process_run() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let (problems, summary, out) = external_run(dir.path(), "paper-nominal.toml", &["master", "slave"], 1.1);
    let e = &summary["proposed"];
    assert!(problems.is_empty(), "{problems:?}\n{e:#}");
    for side in ["master", "slave"] {
        check_external_side(&out.join("proposed"), side, e);
    }
    eprintln!(
        "rms exm {:.5} (simulated {:.5}), rms exs {:.5} (simulated {:.5})",
        f(&e["rms_exm"]),
        f(&e["simulation"]["rms_exm"]),
        f(&e["rms_exs"]),
        f(&e["simulation"]["rms_exs"])
    );
}

/// The two-link arm with both plants external, each a `teleop device` playing the arm
/// under its own computed-torque inner loop: within 10 % of the in-process run (whose
/// nodes integrate the same arm), every state and command carries both joints, no
/// fault, both sides replay exactly.
#[test]
fn a_two_link_arm_on_device_processes_tracks_the_in_process_run() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let (problems, summary, out) = external_run(dir.path(), "two-link-arm.toml", &["master", "slave"], 1.1);
    let e = &summary["proposed"];
    assert!(problems.is_empty(), "{problems:?}\n{e:#}");
    for side in ["master", "slave"] {
        let side_dir = out.join("proposed").join(side);
        let states: Vec<InboxRow> = inbox(&side_dir).into_iter().filter(|r| r.is_plant_state()).collect();
        let of_joint = |j| states.iter().filter(|r| r.joint == j).count();
        assert!(of_joint(0) > 5000 && of_joint(0) == of_joint(1) && of_joint(0) * 2 == states.len(), "{side}");
        check_external_side(&out.join("proposed"), side, e);
    }
    for (k, joint) in e["joints"].as_array().unwrap().iter().enumerate() {
        eprintln!("joint {}: rms exm {:.5} rms exs {:.5}", k + 1, f(&joint["rms_exm"]), f(&joint["rms_exs"]));
    }
}

/// A run's three processes and the master's device, by hand, in `dir`.
struct Run {
    dir: PathBuf,
    scenario: PathBuf,
    name: String,
    ports: [u16; 3],
}

impl Run {
    fn new(dir: &Path, name: &str) -> Run {
        // A shorter delay bound than the paper's, so that a re-alignment fits (faults.rs).
        let extra = "\n[delay]\nbound_s = 0.75\nm2s = { kind = \"sine\", mean_s = 0.2, amplitude_s = 0.1 }\n\
                     s2m = { kind = \"sine\", mean_s = 0.2, amplitude_s = 0.1 }\n";
        let mut text = std::fs::read_to_string(scenario("paper-nominal.toml")).unwrap();
        let at = text.find("[delay]").unwrap();
        text.truncate(at); // the sections from [delay] on: theirs below, the rest defaults
        let watch = "\n[ros2_watch]\nenabled = true\ndomain_id = 5\nevery = 10\n";
        let plant = "\n[master.plant]\nkind = \"external\"\nstate_timeout_s = 0.2\n";
        Run::of(dir, name, &format!("{text}{extra}{watch}{plant}"))
    }

    /// A run of the scenario `text` (written into `dir`).
    fn of(dir: &Path, name: &str, text: &str) -> Run {
        let path = dir.join("device.toml");
        std::fs::write(&path, text).unwrap();
        Run { dir: dir.into(), scenario: path, name: name.into(), ports: [free_port(), free_port(), free_port()] }
    }

    fn spawn(&self, role: &str, log: &str, duration_s: f64) -> Proc {
        let [pm, ps, pe] = self.ports;
        let mut a = vec![self.scenario.display().to_string(), s("--run"), self.name.clone()];
        let (exe, net) = match role {
            "emulator" => ("channel-emulator", vec![s("--listen"), endpoint(pe)]),
            "slave" => ("slave", vec![s("--listen"), endpoint(ps), s("--connect"), endpoint(pe)]),
            "master" => (
                "master",
                vec![s("--listen"), endpoint(pm), s("--connect"), endpoint(ps), s("--connect"), endpoint(pe)],
            ),
            _ => ("teleop", vec![s("--role"), s("master"), s("--connect"), endpoint(pm)]),
        };
        match exe {
            "teleop" => a.insert(0, s("device")),
            "channel-emulator" => a.extend([s("--out"), self.dir.join(role).display().to_string()]),
            _ => {
                a.extend([s("--out"), self.dir.join(role).display().to_string()]);
                a.extend([s("--scheme"), s("proposed"), s("--duration"), duration_s.to_string()]);
            }
        }
        a.extend(net);
        spawn(log, &bin(exe), &a, &self.dir)
    }

    fn last_t(&self, role: &str) -> f64 {
        let text = std::fs::read_to_string(self.dir.join(role).join("trace.csv")).unwrap_or_default();
        let last = text.lines().last().unwrap_or("");
        last.split(',').next().and_then(|t| t.parse().ok()).unwrap_or(-1.0)
    }
}

/// `[ros2_watch]` of sides of two joints (the two-link arm): each side's JointState names
/// both of its joints, `<side>_joint1` and `<side>_joint2`, with both joints' values.
#[test]
fn the_ros2_watch_of_two_joints_publishes_both() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let mut text = std::fs::read_to_string(scenario("two-link-arm.toml")).unwrap();
    text.push_str("\n[ros2_watch]\nenabled = true\ndomain_id = 6\nevery = 10\n");
    let run = Run::of(dir.path(), &format!("dev{}w", std::process::id()), &text);
    let duration = 3.0;
    let mut procs = vec![run.spawn("emulator", "emulator", duration), run.spawn("slave", "slave", duration)];
    procs.push(run.spawn("master", "master", duration));
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    config.insert_json5("listen/endpoints", "[]").unwrap();
    config.insert_json5("connect/endpoints", &format!("[\"{}\"]", endpoint(run.ports[0]))).unwrap();
    let session = zenoh::open(config).wait().unwrap();
    use common::ros2::{self, JointState};
    type Seen = std::sync::Arc<std::sync::Mutex<Vec<JointState>>>;
    let seen: [Seen; 2] = Default::default();
    let subs: Vec<_> = ["master", "slave"]
        .iter()
        .zip(&seen)
        .map(|(side, sink)| {
            let sink = sink.clone();
            let key = ros2::topic_key(6, &format!("/teleop/{side}/joint_state"), &ros2::JOINT_STATE);
            session
                .declare_subscriber(key)
                .callback(move |s| sink.lock().unwrap().push(ros2::from_cdr(&s.payload().to_bytes()).unwrap()))
                .wait()
                .unwrap()
        })
        .collect();
    let enough = || seen.iter().all(|s| s.lock().unwrap().len() > 100);
    wait_until(enough, Duration::from_secs(60), "100 JointState of each side");
    drop(subs);
    let _ = session.close().wait();
    finish(&mut procs);
    for (side, seen) in ["master", "slave"].iter().zip(&seen) {
        let seen = seen.lock().unwrap();
        let names = [format!("{side}_joint1"), format!("{side}_joint2")];
        assert!(seen.iter().all(|j| j.name == names), "{side}: {:?}", seen[0].name);
        let finite = |v: &[f64]| v.len() == 2 && v.iter().all(|x| x.is_finite());
        assert!(seen.iter().all(|j| finite(&j.position) && finite(&j.velocity) && finite(&j.effort)), "{side}");
        // The joints are two: the elbow starts at 0.3 rad, the shoulder where the paper's joint does.
        assert!(seen.iter().any(|j| j.position[0] != j.position[1]), "{side}: one joint's values twice");
    }
}

fn finish(procs: &mut [Proc]) {
    for p in procs.iter_mut() {
        let status = p.wait_for(Duration::from_secs(60)).unwrap_or_else(|| panic!("{} did not finish", p.name));
        assert!(status.success(), "{} exited with {status}:\n{}", p.name, p.log_text());
    }
}

/// The master's device is killed (SIGKILL) at about 3 s of a 9 s run and started again
/// at about 5 s. The master enters safe mode (reason `device_fault`) at the first step
/// more than `state_timeout_s` after the last state it took, so within the timeout plus
/// one step (a stall of the machine before the kill may be a device fault of its own:
/// reported); it commands no force meanwhile, keeps recording every step, resumes once
/// the new device's states come (and the copies are re-aligned), and finishes; no NaN;
/// meta.json counts the fault.
#[test]
fn a_killed_device_puts_its_side_in_safe_mode_until_it_is_started_again() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let run = Run::new(dir.path(), &format!("dev{}k", std::process::id()));
    let duration = 9.0;
    let mut procs = vec![run.spawn("emulator", "emulator", duration), run.spawn("slave", "slave", duration)];
    procs.push(run.spawn("master", "master", duration));
    let mut device = run.spawn("device", "device-1", duration);
    wait_until(|| run.last_t("master") >= 3.0, Duration::from_secs(60), "the master at 3 s");
    // The instants of the kill and the restart on the host clock (the trace lags real
    // time by the loop's lateness), put in run time once meta.json has the start.
    let killed_ns = runtime::clock::now_unix_ns();
    device.child.kill().unwrap();
    let _ = device.wait_for(Duration::from_secs(5));
    wait_until(|| run.last_t("master") >= 5.0, Duration::from_secs(30), "the master at 5 s");
    let restarted_ns = runtime::clock::now_unix_ns();
    procs.push(run.spawn("device", "device-2", duration));
    finish(&mut procs);

    let master = dir.path().join("master");
    let meta = read_meta(&master.join("meta.json"));
    let run_s = |unix_ns: i64| (unix_ns - meta.start_unix_ns) as f64 * 1e-9;
    let (killed_at, restarted_at) = (run_s(killed_ns), run_s(restarted_ns));
    eprintln!("device killed at {killed_at:.3} s, started again at {restarted_at:.3} s (run time)");
    let rows = trace(&master);
    let step = 0.001;
    assert_eq!(rows.len(), (duration / step) as usize + 1, "every step recorded");
    for r in &rows {
        for v in [r.x, r.v, r.force, r.u] {
            assert!(v.is_finite(), "t = {}: {r:?}", r.t_s);
        }
    }
    // A stall of this shared machine longer than the timeout is a device fault of its
    // own (reported); the kill's is the first fault entered after the kill.
    let entries: Vec<&SideRow> =
        rows.windows(2).filter(|w| w[1].device_fault && !w[0].device_fault).map(|w| &w[1]).collect();
    eprintln!(
        "device faults entered before the kill (machine stalls): {}",
        entries.iter().filter(|r| r.t_s < killed_at).count()
    );
    let entry = *entries.iter().find(|r| r.t_s >= killed_at).expect("a device fault after the kill");
    assert!(entry.safe && entry.u == 0.0, "safe mode, no force at the fault: {entry:?}");
    // The last state the master took before the fault, from its inbox: the killed
    // device's last (stamped before the kill).
    let states: Vec<InboxRow> = inbox(&master).into_iter().filter(|r| r.is_plant_state()).collect();
    let entry_step = (entry.t_s / step).round() as i64;
    let last = states.iter().rfind(|r| r.step < entry_step).expect("states before the fault");
    let last_s = last.stamp_ns as f64 * 1e-9;
    let after_s = entry.t_s - last_s;
    eprintln!(
        "safe mode at {:.3} s, {:.4} s after the last state's stamp {last_s:.3} s (timeout 0.2 s)",
        entry.t_s, after_s
    );
    assert!(last_s <= killed_at + 1e-3, "the last state is the killed device's: {last_s} s");
    assert!(after_s > 0.2 && after_s <= 0.2 + step + 1e-9, "entered {after_s} s after the last state");
    assert!(entry.t_s <= restarted_at, "the fault is the kill's: {}", entry.t_s);
    // Resumed: the fault ends after the restart and the side leaves safe mode for good.
    let back = rows.iter().find(|r| r.t_s > entry.t_s && !r.device_fault).expect("fresh states again");
    assert!(back.t_s >= restarted_at, "fault over at {} s, before the restart", back.t_s);
    let out = rows.iter().find(|r| r.t_s > back.t_s && !r.safe).expect("out of safe mode after the restart");
    eprintln!("device fault over at {:.3} s, safe mode over at {:.3} s", back.t_s, out.t_s);
    let plant = meta.plant.as_ref().unwrap();
    assert!(plant.device_faults >= 1, "{plant:?}");
    assert!(
        meta.completed && meta.safe_mode.by_reason.contains_key(&runtime::health::SafeReason::DeviceFault),
        "{meta:?}"
    );
    tests::replays_identically(&master, &master);
}

/// While the master's device drives the run, an intruder publishes on the master's
/// state key every 5 ms for 3 s: garbage bytes, a state with a NaN velocity, one with
/// an infinite force, a state of another run, a state of two joints (the master has
/// one), and a peer's sample (a foreign kind);
/// each forged state carries a marker position. The master counts every one as
/// undecodable or foreign, none is in its inbox or its trajectory, and replay from the inbox is exact (the node saw the inbox's states and no
/// other). The run also has `[ros2_watch]` on: the intruder's session hears the master's
/// JointState and WrenchStamped at 100 Hz and sees both sides' watch tokens.
#[test]
fn garbage_non_finite_and_foreign_states_are_dropped_and_counted() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let run = Run::new(dir.path(), &format!("dev{}g", std::process::id()));
    let duration = 6.0;
    let mut procs = vec![run.spawn("emulator", "emulator", duration), run.spawn("slave", "slave", duration)];
    procs.push(run.spawn("master", "master", duration));
    procs.push(run.spawn("device", "device", duration));
    wait_until(|| run.last_t("master") >= 1.0, Duration::from_secs(60), "the master at 1 s");

    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    config.insert_json5("listen/endpoints", "[]").unwrap();
    config.insert_json5("connect/endpoints", &format!("[\"{}\"]", endpoint(run.ports[0]))).unwrap();
    let session = zenoh::open(config).wait().unwrap();
    // [ros2_watch]: the master's state and reflected force, as ROS 2 tools would see them.
    use common::ros2::{self, JointState, WrenchStamped};
    let watched = std::sync::Arc::new(std::sync::Mutex::new((Vec::<JointState>::new(), Vec::<WrenchStamped>::new())));
    let sink = watched.clone();
    let _joint_sub = session
        .declare_subscriber(ros2::topic_key(5, "/teleop/master/joint_state", &ros2::JOINT_STATE))
        .callback(move |s| sink.lock().unwrap().0.push(ros2::from_cdr(&s.payload().to_bytes()).unwrap()))
        .wait()
        .unwrap();
    let sink = watched.clone();
    let _wrench_sub = session
        .declare_subscriber(ros2::topic_key(5, "/teleop/master/reflected_force", &ros2::WRENCH_STAMPED))
        .callback(move |s| sink.lock().unwrap().1.push(ros2::from_cdr(&s.payload().to_bytes()).unwrap()))
        .wait()
        .unwrap();
    let key = format!("teleop/{}/master/plant/state", run.name);
    let publisher = session.declare_publisher(key).wait().unwrap();
    let id = runtime::side::run_id(&run.name);
    const MARK: f64 = 7.77;
    let state = |run_id, v, force_n| {
        let stamp_ns = runtime::clock::now_unix_ns() + 1_000_000;
        let joint = common::plant::JointMeasurement { x: MARK, v, force_n };
        common::plant::PlantState { run_id, seq: 0, stamp_ns, joints: [joint].into_iter().collect() }
    };
    let two_joints = |run_id| {
        let mut s = state(run_id, 0.0, 0.0);
        s.joints.push(s.joints[0]);
        s
    };
    let t0 = Instant::now();
    let (mut rounds, mut undecodable, mut foreign) = (0u64, 0u64, 0u64);
    while t0.elapsed() < Duration::from_secs(3) && rounds < 1000 {
        use common::wire::{encode, Message};
        let sample = common::Sample {
            run_id: id,
            seq: rounds,
            stamp_ns: 0,
            joints: common::sample::PerJoint::from_buf([common::sample::JointSample {
                x: MARK,
                v: 0.0,
                force: 0.0,
                words: [0.0; 6],
            }]),
            delay_in_ns: -1,
            sync: Default::default(),
        };
        for (bytes, bad) in [
            (vec![common::wire::WIRE_VERSION, 9, 0, 0], true),
            (b"garbage".to_vec(), true),
            (encode(&Message::PlantState(state(id, f64::NAN, 0.0))), true),
            (encode(&Message::PlantState(state(id, 0.0, f64::INFINITY))), true),
            (encode(&Message::PlantState(state(id ^ 1, 0.0, 0.0))), false),
            (encode(&Message::PlantState(two_joints(id))), false),
            (encode(&Message::Master(sample)), false),
        ] {
            publisher.put(bytes).wait().unwrap();
            if bad {
                undecodable += 1;
            } else {
                foreign += 1;
            }
        }
        rounds += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(publisher);
    let tokens: Vec<String> = {
        let replies = session.liveliness().get("@ros2_lv/5/**").wait().unwrap();
        std::iter::from_fn(|| replies.recv_timeout(Duration::from_secs(2)).ok().flatten())
            .filter_map(|r| r.result().ok().map(|s| s.key_expr().to_string()))
            .collect()
    };
    let elapsed = t0.elapsed().as_secs_f64();
    let (joints, wrenches) = std::mem::take(&mut *watched.lock().unwrap());
    let _ = session.close().wait();
    finish(&mut procs);
    // 100 Hz of each over the time the test listened (at least the 3 s of forgeries).
    eprintln!(
        "[ros2_watch]: {} JointState and {} WrenchStamped in {elapsed:.1} s; tokens {tokens:?}",
        joints.len(),
        wrenches.len()
    );
    assert!(joints.len() > 150 && wrenches.len() > 150, "{} {}", joints.len(), wrenches.len());
    assert!(joints.iter().all(|j| j.name == ["master"] && j.reading("master").is_ok()));
    assert!(
        wrenches.iter().any(|w| w.wrench.torque.z != 0.0) && wrenches.iter().all(|w| w.wrench.torque.z.is_finite())
    );
    for want in [
        "/NN/%/%/teleop_master_watch",
        "/MP/%/%/teleop_master_watch/%teleop%master%joint_state/",
        "/MP/%/%/teleop_master_watch/%teleop%master%reflected_force/",
    ] {
        assert!(tokens.iter().any(|t| t.contains(want)), "{want} not among {tokens:?}");
    }
    assert!(tokens.iter().any(|t| t.contains("/teleop_slave_watch/%teleop%slave%joint_state/")), "{tokens:?}");

    let master = dir.path().join("master");
    let meta = read_meta(&master.join("meta.json"));
    let plant = meta.plant.clone().unwrap();
    eprintln!("sent {undecodable} undecodable and {foreign} foreign in {rounds} rounds; the master counted {plant:?}");
    assert!(rounds > 100, "only {rounds} rounds");
    // What reached the master's session is counted; on loopback that is all of it.
    assert!(plant.dropped_undecodable >= undecodable * 9 / 10, "{plant:?}");
    assert!(plant.dropped_foreign >= foreign * 9 / 10, "{plant:?}");
    assert!(plant.dropped_undecodable <= undecodable && plant.dropped_foreign <= foreign, "{plant:?}");
    // A stall of this shared machine can starve the device past its timeout (a device
    // fault, not a forged state's doing): reported, not judged here.
    eprintln!("device faults {}, safe mode {:.3} s", plant.device_faults, meta.safe_mode.total_s);
    assert!(meta.completed, "{meta:?}");
    let states: Vec<InboxRow> = inbox(&master).into_iter().filter(|r| r.is_plant_state()).collect();
    assert!(states.len() as u64 == plant.taken && plant.taken > 1000, "{} states in the inbox", states.len());
    assert!(states.iter().all(|r| r.x != MARK), "a forged state reached the node");
    let rows = trace(&master);
    assert!(rows.iter().all(|r| r.x != MARK && r.x.is_finite() && r.v.is_finite()));
    tests::replays_identically(&master, &master);
}
