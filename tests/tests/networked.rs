//! The networked runtime, as real processes over Zenoh on localhost. Each test runs the
//! real binaries for a few seconds of real time (plus about two seconds of handshake),
//! so this file takes about a minute; each wait is bounded.

use common::output::{InboxRow, Record, SideRow};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tests::*;

fn s(v: &str) -> String {
    v.to_string()
}

/// `teleop run` of a file of `scenarios/` into `out`; returns summary.json.
fn teleop_run(scenario_file: &str, extra: &[&str], out: &Path) -> serde_json::Value {
    teleop_run_path(&scenario(scenario_file), extra, out)
}

/// `teleop run` of the scenario at `path` into `out`; returns summary.json.
fn teleop_run_path(path: &Path, extra: &[&str], out: &Path) -> serde_json::Value {
    let mut args = vec![path.display().to_string(), s("--out"), out.display().to_string()];
    args.extend(extra.iter().map(|a| a.to_string()));
    let mut full = vec![s("run")];
    full.extend(args);
    let (status, log) =
        run_to_end(&bin("teleop"), &full, out.parent().unwrap(), "teleop-run", Duration::from_secs(120));
    assert!(status.success(), "teleop run failed:\n{log}");
    json(&out.join("summary.json"))
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// What is wrong with one scheme's networked figures, which a stall of the machine can
/// spoil: the errors must be within 10 % of the simulation of the same scenario and
/// duration, for every field, and the measured minus injected delay of each direction
/// under 2 ms at the median and 5 ms for 90 % of the (over 3000) samples.
/// (The 90th percentile, not the 99th: a VM stall of a few tens of ms delays every
/// sample queued behind it, and that is the machine, not the runtime.)
fn load_sensitive_problems(name: &str, e: &serde_json::Value) -> Vec<String> {
    let mut problems = fidelity_problems(name, e);
    for dir in ["m2s", "s2m"] {
        let d = &e["delay"][dir];
        if !(f(&d["samples"]) > 3000.0 && f(&d["err_p50_s"]).abs() < 0.002 && f(&d["err_p90_s"]) < 0.005) {
            problems.push(format!("{name} {dir} delay error: {d}"));
        }
    }
    problems
}

/// Runs `attempt(1)` and judges it; a spoilt first attempt (a machine stall of a few
/// hundred ms spoils the figures of a 4 s run) gets one more, as in `clock.rs`, and that
/// one must pass. Returns the accepted attempt's summary and folder.
fn with_one_more_attempt(
    attempt: impl Fn(u32) -> (serde_json::Value, PathBuf),
    schemes: &[&str],
) -> (serde_json::Value, PathBuf) {
    let judge = |summary: &serde_json::Value| -> Vec<String> {
        schemes.iter().flat_map(|s| load_sensitive_problems(s, &summary[*s])).collect()
    };
    let (summary, out) = attempt(1);
    let first = judge(&summary);
    if first.is_empty() {
        return (summary, out);
    }
    eprintln!("first attempt spoilt ({first:?}); trying once more");
    let (summary, out) = attempt(2);
    let second = judge(&summary);
    assert!(second.is_empty(), "{first:?} then {second:?}\n{summary:#}");
    (summary, out)
}

#[test]
fn nominal_over_the_network_matches_the_simulation_and_replays_exactly() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    // The measured delay follows the injected profile: receive time minus stamp, minus
    // the emulator's scheduled delay, is small next to the 0.2-0.6 s delay.
    let (summary, out) = with_one_more_attempt(
        |k| {
            let out = dir.path().join(format!("nominal-{k}"));
            (teleop_run("paper-nominal.toml", &["--duration", "4"], &out), out)
        },
        &["proposed", "no-prediction"],
    );
    for scheme in ["proposed", "no-prediction"] {
        let e = &summary[scheme];
        for side in ["master", "slave"] {
            assert!(e["loop"][side]["lateness_p50_s"].is_f64(), "{e:#}");
        }
    }
    let (p, n) = (&summary["proposed"], &summary["no-prediction"]);
    assert!(
        f(&p["rms_exm"]) < f(&n["rms_exm"]) && f(&p["rms_exs"]) < f(&n["rms_exs"]),
        "proposed must beat no prediction"
    );

    // Replay: every side of every scheme reproduces its recorded trajectory exactly.
    for scheme in ["proposed", "no-prediction"] {
        for side in ["master", "slave"] {
            let side_dir = out.join(scheme).join(side);
            // The control key stays quiet during the run: running sides answer only the
            // announcements of joining peers (once two echoed each other thousands of
            // times a second).
            let answered = read_meta(&side_dir.join("meta.json")).hellos_answered;
            assert!(answered < 50, "{scheme}/{side} answered {answered} announcements during a 4 s run");
            let (status, log) = run_to_end(
                &bin("teleop"),
                &[s("replay"), side_dir.display().to_string()],
                dir.path(),
                "replay",
                Duration::from_secs(30),
            );
            assert!(status.success(), "replay of {scheme}/{side}: {log}");
            assert!(log.contains("identical"), "{log}");
        }
    }
    // And the replay has power: a tampered inbox is detected.
    let inbox = out.join("proposed").join("slave").join("inbox.csv");
    let mut rows = InboxRow::read(&std::fs::read_to_string(&inbox).unwrap()).unwrap();
    // A sample the node keeps: the last one given at its step (an earlier one of the
    // same step is superseded before it is used).
    let k = (rows.len() / 2..rows.len() - 1).find(|&i| rows[i].step != rows[i + 1].step).unwrap();
    rows[k].x += 1e-6;
    let mut w = common::output::RecordWriter::new(std::fs::File::create(&inbox).unwrap()).unwrap();
    for r in &rows {
        w.write(r).unwrap();
    }
    w.finish().unwrap();
    let (status, log) = run_to_end(
        &bin("teleop"),
        &[s("replay"), inbox.parent().unwrap().display().to_string()],
        dir.path(),
        "replay",
        Duration::from_secs(30),
    );
    assert_eq!(status.code(), Some(1), "{log}");
    assert!(log.contains("differs at step"), "{log}");
}

/// Replays every side of every scheme of a finished `teleop run` in `out`, which must
/// reproduce its recorded trajectory exactly.
fn every_side_replays_exactly(out: &Path, schemes: &[&str], logs: &Path) {
    for scheme in schemes {
        for side in ["master", "slave"] {
            let side_dir = out.join(scheme).join(side);
            tests::replays_identically(&side_dir, logs);
        }
    }
}

#[test]
fn several_joints_over_the_network_match_their_simulation_and_replay_exactly() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    for (file, joints) in [("two-link-arm.toml", 2usize), ("seven-joints.toml", 7)] {
        let name = file.trim_end_matches(".toml");
        for scheme in ["proposed", "no-prediction"] {
            let (summary, out) = with_one_more_attempt(
                |k| {
                    let out = dir.path().join(format!("{name}-{scheme}-{k}"));
                    (teleop_run(file, &["--duration", "4", "--scheme", scheme], &out), out)
                },
                &[scheme],
            );
            let e = &summary[scheme];
            // Every joint's errors, the networked run's and its simulation's.
            assert_eq!(e["joints"].as_array().map(Vec::len), Some(joints), "{e:#}");
            assert_eq!(e["simulation"]["joints"].as_array().map(Vec::len), Some(joints), "{e:#}");
            // One sample a step carries every joint: the sides' traces have a row per joint.
            let trace = std::fs::read_to_string(out.join(scheme).join("slave").join("trace.csv")).unwrap();
            let rows = SideRow::read(&trace).unwrap();
            assert!(rows.len() > 3000 * joints, "{} rows", rows.len());
            assert!((0..joints as u32).all(|j| rows.iter().filter(|r| r.joint == j).count() * joints == rows.len()));
            let meta = read_meta(&out.join(scheme).join("slave").join("meta.json"));
            assert!(meta.steps_run > 3000 && meta.dropped_implausible == 0, "{meta:?}");
            every_side_replays_exactly(&out, &[scheme], dir.path());
        }
    }
}

/// Sorted |measured age - profile| over the samples a side received after the first
/// second, the profile read at the receive time (`at_receive`) or at the stamp.
fn reading_errors(side_dir: &Path, channel: &common::delay::ChannelDelay, at_receive: bool) -> Vec<f64> {
    let text = std::fs::read_to_string(side_dir.join("inbox.csv")).unwrap();
    let rows = InboxRow::read(&text).unwrap();
    let mut errs: Vec<f64> = rows
        .iter()
        .filter(|r| !r.is_force() && r.recv_ns > 1_000_000_000)
        .map(|r| {
            let at = if at_receive { r.recv_ns } else { r.stamp_ns };
            ((r.recv_ns - r.stamp_ns) as f64 * 1e-9 - channel.profile.shape_at_s(at as f64 * 1e-9)).abs()
        })
        .collect();
    errs.sort_by(f64::total_cmp);
    errs
}

/// One networked run under `convention`: what it got wrong on the load-sensitive checks
/// (fidelity, the delay bounds). That the other reading misses is asserted outright.
fn convention_run(dir: &Path, convention: &str, attempt: u32) -> Vec<String> {
    let file = dir.join(format!("{convention}.toml"));
    std::fs::write(&file, format!("scheme = \"proposed\"\n[delay]\nconvention = \"{convention}\"\n")).unwrap();
    let out = dir.join(format!("{convention}-{attempt}"));
    let summary = teleop_run_path(&file, &["--duration", "4"], &out);
    let e = &summary["proposed"];
    let mut problems = Vec::new();
    for field in ["rms_exm", "max_exm", "rms_exs", "max_exs"] {
        let ratio = f(&e["fidelity"][field]);
        if !(0.9..=1.1).contains(&ratio) {
            problems.push(format!("{convention} {field}: networked/simulated = {ratio}"));
        }
    }
    let scen = common::scenario::Scenario::load(&file).unwrap();
    for (dir, side, channel) in [("m2s", "slave", &scen.delay_m2s), ("s2m", "master", &scen.delay_s2m)] {
        let d = &e["delay"][dir];
        if !(f(&d["samples"]) > 3000.0 && f(&d["err_p50_s"]).abs() < 0.002 && f(&d["err_p90_s"]) < 0.005) {
            problems.push(format!("{convention} {dir} delay error: {d}"));
        }
        let side_dir = out.join("proposed").join(side);
        let own = reading_errors(&side_dir, channel, convention == "arrival");
        let other = reading_errors(&side_dir, channel, convention != "arrival");
        eprintln!(
            "{convention} {dir}: |age - T(read as {convention})| p50 {:.3} ms p90 {:.3} ms; read the other way p50 {:.1} ms",
            percentile(&own, 0.5) * 1e3,
            percentile(&own, 0.9) * 1e3,
            percentile(&other, 0.5) * 1e3
        );
        if !(own.len() > 2000 && percentile(&own, 0.5) < 0.002 && percentile(&own, 0.9) < 0.005) {
            problems.push(format!("{convention} {dir}: the age does not follow its own reading"));
        }
        // 0.2 cos t of slope over a 0.2-0.6 s delay: tens of ms the other way.
        assert!(percentile(&other, 0.5) > 0.01, "{convention} {dir}: the other reading fits too well");
    }
    problems
}

/// The delay convention on the real channel: under arrival (the paper's reading) the age
/// of a sample on receipt follows the profile at the receive time, under departure at
/// the stamp, each within the delay bounds above, and not the other way round; both
/// runs track their simulation. A machine stall of a few hundred ms spoils the fidelity
/// and delay figures of such a short run, so those get one more attempt, as in
/// `clock.rs`.
#[test]
fn the_emulator_reads_the_profile_as_the_convention_says() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    for convention in ["arrival", "departure"] {
        let first = convention_run(dir.path(), convention, 1);
        if first.is_empty() {
            continue;
        }
        eprintln!("{convention}: first attempt spoilt ({first:?}); trying once more");
        let second = convention_run(dir.path(), convention, 2);
        assert!(second.is_empty(), "{convention}: {first:?} then {second:?}");
    }
}

#[test]
fn asymmetric_delays_in_both_estimate_modes() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    for file in ["paper-asymmetric.toml", "paper-asymmetric-per-direction.toml"] {
        let attempt = |k: u32| {
            let out = dir.path().join(format!("{file}-{k}"));
            (teleop_run(file, &["--duration", "4", "--scheme", "proposed"], &out), out)
        };
        with_one_more_attempt(attempt, &["proposed"]);
    }
}

#[test]
fn a_parameter_mismatch_is_refused_naming_the_field() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let other = dir.path().join("other.toml");
    std::fs::write(&other, "[master]\nMm = 0.05\n[slave]\nkf = 1.5\n").unwrap();
    let port = free_port();
    let common = |scen: &Path, role: &str| {
        vec![
            scen.display().to_string(),
            s("--run"),
            s("mismatch"),
            s("--direct"),
            s("--out"),
            dir.path().join(role).display().to_string(),
        ]
    };
    let mut slave_args = common(&other, "slave");
    slave_args.extend([s("--listen"), endpoint(port), s("--handshake-timeout"), s("20")]);
    let mut master_args = common(&scenario("paper-nominal.toml"), "master");
    master_args.extend([s("--connect"), endpoint(port), s("--handshake-timeout"), s("20")]);
    let mut slave = spawn("slave", &bin("slave"), &slave_args, dir.path());
    let mut master = spawn("master", &bin("master"), &master_args, dir.path());
    for p in [&mut master, &mut slave] {
        let status = p.wait_for(Duration::from_secs(30)).unwrap_or_else(|| panic!("{} kept running", p.name));
        let log = p.log_text();
        assert_eq!(status.code(), Some(2), "{}: {log}", p.name);
        let last = log.trim_end().lines().last().unwrap_or_default().to_string();
        assert!(last.starts_with("error: parameter mismatch with the"), "{}: {last}", p.name);
        assert!(last.contains("master.Mm (ours") && last.contains("slave.kf (ours"), "{}: {last}", p.name);
        assert!(!last.contains("master.Km"), "only the differing fields: {last}");
    }
    assert!(!dir.path().join("master").join("trace.csv").exists(), "nothing ran");
}

#[test]
fn sigterm_stops_cleanly_with_complete_outputs() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let (pm, ps, pe) = (free_port(), free_port(), free_port());
    let scen = scenario("paper-nominal.toml").display().to_string();
    let out = |role: &str| dir.path().join(role);
    let emulator = spawn(
        "emulator",
        &bin("channel-emulator"),
        &[
            scen.clone(),
            s("--run"),
            s("term"),
            s("--out"),
            out("emulator").display().to_string(),
            s("--listen"),
            endpoint(pe),
        ],
        dir.path(),
    );
    let slave = spawn(
        "slave",
        &bin("slave"),
        &[
            scen.clone(),
            s("--run"),
            s("term"),
            s("--out"),
            out("slave").display().to_string(),
            s("--listen"),
            endpoint(ps),
            s("--connect"),
            endpoint(pe),
        ],
        dir.path(),
    );
    let master = spawn(
        "master",
        &bin("master"),
        &[
            scen.clone(),
            s("--run"),
            s("term"),
            s("--out"),
            out("master").display().to_string(),
            s("--listen"),
            endpoint(pm),
            s("--connect"),
            endpoint(ps),
            s("--connect"),
            endpoint(pe),
        ],
        dir.path(),
    );
    // Let the 20 s run get going (1.5 s of steps, past the delay), then stop everything
    // mid-run.
    let trace = out("master").join("trace.csv");
    wait_until(
        || std::fs::read_to_string(&trace).is_ok_and(|t| t.lines().count() > 1500),
        Duration::from_secs(30),
        "the master to record",
    );
    let mut procs = [master, slave, emulator];
    for p in &procs {
        p.terminate();
    }
    for p in &mut procs {
        let status = p.wait_for(Duration::from_secs(15)).unwrap_or_else(|| panic!("{} ignored SIGTERM", p.name));
        assert!(status.success(), "{} exited with {status}: {}", p.name, p.log_text());
    }
    for role in ["master", "slave"] {
        let meta = read_meta(&out(role).join("meta.json"));
        assert!(!meta.completed, "{meta:?}");
        let steps = meta.steps_run;
        assert!(steps > 500 && steps < 20_001, "{meta:?}");
        let text = std::fs::read_to_string(out(role).join("trace.csv")).unwrap();
        assert!(text.ends_with('\n'), "the last row is complete");
        let rows = SideRow::read(&text).unwrap();
        assert_eq!(rows.len() as i64, steps, "every step that ran is in the trace");
        let inbox = InboxRow::read(&std::fs::read_to_string(out(role).join("inbox.csv")).unwrap()).unwrap();
        assert!(inbox.len() > 100, "{role} inbox has {}", inbox.len());
    }
    let emu = read_emulator(&out("emulator").join("emulator.json"));
    assert!(emu.m2s.forwarded > 100, "{emu:?}");
}

#[test]
fn the_operator_force_can_come_from_another_program() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let scen = dir.path().join("external.toml");
    std::fs::write(&scen, "[operator]\nforce = { kind = \"external\" }\n").unwrap();
    let (ps, pm) = (free_port(), free_port());
    let side = |role: &str, listen: u16, connect: Option<u16>| {
        let mut a = vec![scen.display().to_string(), s("--run"), s("ext"), s("--direct"), s("--duration"), s("6")];
        a.extend([s("--out"), dir.path().join(role).display().to_string(), s("--listen"), endpoint(listen)]);
        a.extend(connect.into_iter().flat_map(|c| [s("--connect"), endpoint(c)]));
        a
    };
    let mut slave = spawn("slave", &bin("slave"), &side("slave", ps, None), dir.path());
    let mut master = spawn("master", &bin("master"), &side("master", pm, Some(ps)), dir.path());
    let force_args = [
        s("force"),
        s("--run"),
        s("ext"),
        s("--offset"),
        s("3"),
        s("--rate"),
        s("200"),
        s("--duration"),
        s("10"),
        s("--connect"),
        endpoint(pm),
    ];
    let mut driver = spawn("force", &bin("teleop"), &force_args, dir.path());
    for p in [&mut master, &mut slave, &mut driver] {
        let status = p.wait_for(Duration::from_secs(40)).unwrap_or_else(|| panic!("{} kept running", p.name));
        assert!(status.success(), "{}: {}", p.name, p.log_text());
    }
    let master_dir = dir.path().join("master");
    let inbox = InboxRow::read(&std::fs::read_to_string(master_dir.join("inbox.csv")).unwrap()).unwrap();
    let forces: Vec<f64> = inbox.iter().filter(|r| r.is_force()).map(|r| r.force).collect();
    assert!(forces.len() > 300 && forces.iter().all(|&f| f == 3.0), "{} force samples", forces.len());
    // A constant 3 N pushes the master towards its static gain (1-alpha)/(Km - (1-alpha) Khn/Khd) * 3 = 1 rad.
    let rows = SideRow::read(&std::fs::read_to_string(master_dir.join("trace.csv")).unwrap()).unwrap();
    let xm_end = rows.last().unwrap().x;
    assert!(xm_end > 0.5, "xm at the end: {xm_end}");
    tests::replays_identically(&master_dir, dir.path());
}
