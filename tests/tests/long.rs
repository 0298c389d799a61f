//! Takes about two minutes and a half: one run is 60 s of real-time control on purpose
//! (a run longer than its scenario file's `duration_s` must keep its channel to the
//! end), the others 3 to 9 s each (a soak of three joints, 6 s).
//!
//! Long sessions: the run's length is the master's (announced in its Start), a degraded
//! run says so and exits 3, and the loops schedule on the monotonic clock, so that a
//! wall-clock step of a process changes nothing.

use common::output::{InboxRow, Record, SideRow};
use std::path::Path;
use std::time::Duration;
use tests::*;

fn s(v: &str) -> String {
    v.to_string()
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// `teleop run` of paper-nominal (proposed) for `seconds` into `out`, with `extra` flags.
fn teleop_run(seconds: f64, extra: &[&str], out: &Path) -> (Option<i32>, String) {
    let mut args = vec![s("run"), scenario("paper-nominal.toml").display().to_string()];
    args.extend([s("--duration"), seconds.to_string(), s("--scheme"), s("proposed")]);
    args.extend([s("--out"), out.display().to_string()]);
    args.extend(extra.iter().map(|a| a.to_string()));
    let limit = Duration::from_secs_f64(seconds + 90.0);
    let (status, log) = run_to_end(&bin("teleop"), &args, out.parent().unwrap(), "teleop-run", limit);
    (status.code(), log)
}

fn trace(out: &Path, side: &str) -> Vec<SideRow> {
    let path = out.join("proposed").join(side).join("trace.csv");
    SideRow::read(&std::fs::read_to_string(&path).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A run that went as planned. Asserted: teleop run ran it (exit 0, or 3 if degraded),
/// both sides completed the master's length, and their traces end at its end. Returned
/// as problems, because a machine starved by other work causes them too (a stall of
/// half a second trips safe mode): safe mode (exit 3), the slave's freshest sample at
/// the end older than the channel's delay, errors off the simulation's.
fn check_clean(name: &str, seconds: f64, code: Option<i32>, log: &str, out: &Path) -> Vec<String> {
    assert!(matches!(code, Some(0) | Some(3)), "{name}: teleop run:\n{log}");
    let mut problems = Vec::new();
    let e = json(&out.join("summary.json"))["proposed"].clone();
    if code != Some(0) || e["health"]["degraded"] != false {
        problems.push(format!("{name}: degraded: {}", e["health"]["reasons"]));
    }
    for side in ["master", "slave"] {
        let meta = read_meta(&out.join("proposed").join(side).join("meta.json"));
        assert!(meta.completed, "{name} {side}: {meta:?}");
        assert_eq!(meta.steps_planned, (seconds * 1000.0).round() as i64 + 1, "{name}: {meta:?}");
        let rows = trace(out, side);
        let end = rows.last().unwrap().t_s;
        assert!((end - seconds).abs() < 1e-9, "{name} {side}: ends at {end}");
        let safe = rows.iter().filter(|r| r.safe).count();
        if safe > 0 || meta.safe_mode.total_s != 0.0 {
            problems.push(format!("{name} {side}: {safe} safe steps: {:?}", meta.safe_mode));
        }
    }
    // The slave received the master's samples to the end: the freshest it had at the
    // last step was stamped within the channel's delay (0.2-0.6 s) of it.
    let last = trace(out, "slave").last().copied().unwrap();
    if last.measured_delay_s >= 0.65 {
        problems.push(format!("{name}: the slave's freshest sample at the end is {} s old", last.measured_delay_s));
    }
    eprintln!("{name}: fidelity {}", e["fidelity"]);
    problems.extend(fidelity_problems(name, &e));
    problems
}

/// Runs `teleop run` for `seconds` with `flags` and checks it with [`check_clean`] and
/// `extra`; one more attempt if the machine spoiled the first (as clock.rs does).
fn clean_run(
    name: &str,
    seconds: f64,
    flags: &[&str],
    extra: impl Fn(&Path) -> Vec<String>,
) -> (tempfile::TempDir, std::path::PathBuf) {
    let mut spoiled = Vec::new();
    for attempt in 1..=2 {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join(name);
        let (code, log) = teleop_run(seconds, flags, &out);
        let mut problems = check_clean(name, seconds, code, &log, &out);
        problems.extend(extra(&out));
        if problems.is_empty() {
            return (dir, out);
        }
        eprintln!("{name}: attempt {attempt}: {problems:?}");
        spoiled.push(problems);
    }
    panic!("{name}: both attempts failed: {spoiled:#?}");
}

#[test]
fn a_run_shorter_than_the_scenario_file_ends_with_the_master() {
    let _one = exclusive();
    let t0 = std::time::Instant::now();
    // With a decimated trace, which replay still checks (the recorded rows).
    let (_dir, out) = clean_run("4 s of a 20 s scenario", 4.0, &["--trace-every", "10"], |_| Vec::new());
    let emu = std::fs::read_to_string(out.join("proposed").join("emulator.log")).unwrap();
    assert!(emu.contains("4 s of 1 ms steps (the master's)"), "{emu}");
    for side in ["master", "slave"] {
        assert_eq!(trace(&out, side).len(), 401, "{side}: every 10th of 4001 steps");
        let dir = out.join("proposed").join(side);
        let o = std::process::Command::new(bin("teleop")).arg("replay").arg(&dir).output().unwrap();
        let text = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success() && text.contains("replayed 401 recorded steps"), "replay of {side}: {text}");
    }
    // The emulator ended with the run, not at the file's 20 s (nor twice that).
    assert!(t0.elapsed() < Duration::from_secs(40), "took {:?}", t0.elapsed());
}

#[test]
fn a_run_longer_than_the_scenario_file_keeps_its_channel_to_the_end() {
    // The longer test of this file: 60 s of a 20 s scenario.
    let _one = exclusive();
    let (_dir, out) = clean_run("60 s of a 20 s scenario", 60.0, &[], |out| {
        // The emulator forwarded to the end: both sides received samples stamped in the
        // run's last second.
        for side in ["master", "slave"] {
            let text = std::fs::read_to_string(out.join("proposed").join(side).join("inbox.csv")).unwrap();
            let last = InboxRow::read(&text).unwrap().iter().map(|r| r.stamp_ns).max().unwrap_or(0);
            assert!(last >= 59_000_000_000, "{side}: the freshest sample received was stamped {last} ns");
        }
        let emu: EmulatorSummary =
            serde_json::from_value(json(&out.join("summary.json"))["proposed"]["emulator"].clone()).unwrap();
        eprintln!("60 s: emulator forwarded m2s {} s2m {}", emu.m2s.forwarded, emu.s2m.forwarded);
        Vec::new()
    });
    let emu = std::fs::read_to_string(out.join("proposed").join("emulator.log")).unwrap();
    assert!(emu.contains("60 s of 1 ms steps (the master's)"), "{emu}");
}

/// The pids of `parent`'s children whose command is `name`.
fn children_named(parent: u32, name: &str) -> Vec<u32> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        let Some((head, rest)) = stat.rsplit_once(')') else { continue };
        let comm = head.split_once('(').map_or("", |(_, c)| c);
        let ppid = rest.split_whitespace().nth(1).and_then(|p| p.parse::<u32>().ok());
        if ppid == Some(parent) && name.starts_with(comm) {
            found.push(pid);
        }
    }
    found
}

#[test]
fn a_run_whose_emulator_is_killed_is_reported_degraded_with_exit_code_3() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed");
    let mut args = vec![s("run"), scenario("paper-nominal.toml").display().to_string()];
    args.extend([s("--duration"), s("8"), s("--scheme"), s("proposed"), s("--out"), out.display().to_string()]);
    let mut teleop = spawn("teleop-run", &bin("teleop"), &args, dir.path());
    let master_trace = out.join("proposed").join("master").join("trace.csv");
    wait_until(
        || std::fs::read_to_string(&master_trace).is_ok_and(|t| t.lines().count() > 3000),
        Duration::from_secs(60),
        "the run to reach about 3 s",
    );
    let victims = children_named(teleop.child.id(), "channel-emulator");
    assert_eq!(victims.len(), 1, "one emulator child of teleop: {victims:?}");
    std::process::Command::new("kill").arg("-KILL").arg(victims[0].to_string()).status().unwrap();
    let status = teleop.wait_for(Duration::from_secs(90)).expect("teleop run ends");
    let log = teleop.log_text();
    assert_eq!(status.code(), Some(3), "{log}");
    let last = log.lines().rfind(|l| l.starts_with("error:")).unwrap_or_else(|| panic!("{log}"));
    assert!(last.contains("channel-emulator ended before the others") && last.contains("SIGKILL"), "{last}");
    let health = json(&out.join("summary.json"))["proposed"]["health"].clone();
    eprintln!("degraded run: {last}");
    assert_eq!(health["degraded"], true);
    assert_eq!(health["processes"]["channel-emulator"]["early"], true, "{health:#}");
    for side in ["master", "slave"] {
        // The summary's safe-mode time is the trace's, to the step.
        let rows = trace(&out, side);
        let in_trace = rows.iter().filter(|r| r.safe).count() as f64 * 0.001;
        let reported = f(&health["safe_mode"][side]["total_s"]);
        eprintln!(
            "{side}: safe mode {reported:.3} s in summary.json, {in_trace:.3} s in the trace; {}",
            health["safe_mode"][side]["by_reason"]
        );
        assert!((reported - in_trace).abs() < 1.5e-3, "{side}: {reported} vs {in_trace}");
        assert!(reported > 3.0, "{side}: safe for {reported} s only");
        assert!(f(&health["safe_mode"][side]["by_reason"]["stale"]) > 3.0, "{side}: {health:#}");
        assert!(health["reasons"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r.as_str().unwrap().contains(&format!("the {side} was in safe mode"))));
    }
}

/// A run with wall-clock steps: nothing in the loops may notice.
fn wall_steps(name: &str, flags: &[&str], want: &[(&str, f64)]) {
    let (_dir, _out) = clean_run(name, 6.0, flags, |out| {
        let mut problems = Vec::new();
        for &(side, step_s) in want {
            let meta = read_meta(&out.join("proposed").join(side).join("meta.json"));
            // The step happened: the wall clock is now `step_s` off the monotonic clock ...
            assert_eq!(meta.wall_clock_steps_s, [step_s], "{name} {side}: {meta:?}");
            let moved = meta.wall_minus_monotonic_s;
            assert!((moved - step_s).abs() < 0.05, "{name} {side}: the wall clock moved {moved} s");
            // ... and the loop neither stalled nor burst: a step back on the wall clock's
            // schedule would stall one step 2 s, one forward run 2000 steps late back to
            // back (lateness up to 2 s); no step within 0.5 s of it may start 50 ms late.
            let rows = trace(out, side);
            let at = if side == "slave" { 2.0 } else { 3.0 };
            let near: Vec<f64> = rows.iter().filter(|r| (r.t_s - at).abs() < 0.5).map(|r| r.lateness_s).collect();
            assert!(near.len() >= 999, "{name} {side}: {} rows near the step", near.len());
            let worst = near.iter().copied().fold(0.0, f64::max);
            eprintln!(
                "{name}: {side} stepped {step_s:+} s at {at} s: worst lateness within 0.5 s of it {:.3} ms; \
                 in the run {} overruns, lateness p99 {:.3} ms",
                worst * 1e3,
                meta.overruns,
                meta.lateness_p99_s * 1e3
            );
            if worst >= 0.050 {
                problems.push(format!("{name} {side}: worst lateness {worst} s near the step"));
            }
        }
        // Stamps stayed on the common time: the slave's offset estimate (truth 0: one
        // host, one monotonic clock) is within its bound at every step.
        for r in trace(out, "slave") {
            let (o, b) = (r.clock_offset_s, r.clock_offset_err_s);
            assert!(o.abs() <= b + 2e-5, "{name}: t = {}: offset {o} s beyond its bound {b} s", r.t_s);
        }
        problems
    });
}

#[test]
fn wall_clock_steps_forward_and_back_change_nothing() {
    let _one = exclusive();
    wall_steps(
        "slave-forward-master-back",
        &["--wall-step", "slave=2@2", "--wall-step", "master=-2@3", "--wall-step", "emulator=2@2.5"],
        &[("slave", 2.0), ("master", -2.0)],
    );
    wall_steps(
        "slave-back-master-forward",
        &["--wall-step", "slave=-2@2", "--wall-step", "master=2@3", "--wall-step", "emulator=-2@2.5"],
        &[("slave", -2.0), ("master", 2.0)],
    );
}

#[test]
fn a_two_minute_soak_has_flat_memory_and_no_drift() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("soak");
    let mut args = vec![s("soak"), scenario("paper-nominal.toml").display().to_string()];
    args.extend([s("--minutes"), s("2"), s("--every"), s("10"), s("--scheme"), s("proposed")]);
    args.extend([s("--out"), out.display().to_string()]);
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-soak", Duration::from_secs(240));
    // A degraded soak (exit 3: a stall of the machine tripped safe mode) still reports.
    assert!(matches!(status.code(), Some(0) | Some(3)), "teleop soak:\n{log}");
    let soak = json(&out.join("proposed").join("soak.json"));
    eprintln!("soak health: {}", soak["health"]["reasons"]);
    let rows: Vec<&serde_json::Value> =
        soak["intervals"].as_array().unwrap().iter().filter(|r| r["partial"] == false).collect();
    assert_eq!(rows.len(), 12, "full intervals of 10 s: {:#}", soak["intervals"]);
    // Flat memory: a leak moves the second minute's median RSS above the first's (by
    // half a megabyte for a leak of half a megabyte a minute); the allocator settling
    // moves single intervals, so one interval may rise by at most 2 MB.
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    for p in ["master", "slave", "channel-emulator"] {
        let rss: Vec<f64> = rows.iter().map(|r| f(&r[format!("{p}_rss_mb")])).collect();
        let growth = rss.iter().copied().fold(f64::MIN, f64::max) - rss[0];
        let (first, second) = rss.split_at(rss.len() / 2);
        let trend = median(second) - median(first);
        eprintln!(
            "soak: {p} RSS {:.2} MB at 10 s, {:.2} MB at the end, largest growth after 10 s {growth:.3} MB, second minute's median minus the first's {trend:.3} MB",
            rss[0],
            rss[rss.len() - 1]
        );
        assert!(trend < 0.5, "{p}: RSS grew {trend} MB from the first minute to the second: {rss:?}");
        assert!(growth < 2.0, "{p}: RSS grew {growth} MB after the first 10 s: {rss:?}");
    }
    // No drift: the median delay error of the second minute is that of the first (a
    // clock drifting off at NTP's 15 ppm would move it 0.9 ms; stalls move single
    // intervals, not halves).
    for d in ["m2s", "s2m"] {
        let p50: Vec<f64> = rows.iter().map(|r| f(&r[format!("{d}_delay_err_p50_us")])).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let drift = mean(&p50[6..]) - mean(&p50[..6]);
        eprintln!("soak: {d} delay error p50 per 10 s (us): {p50:.0?}; second minute minus first {drift:+.0} us");
        assert!(drift.abs() < 700.0, "{d}: the delay error drifted by {drift} us: {p50:?}");
    }
    let csv = std::fs::read_to_string(out.join("proposed").join("soak.csv")).unwrap();
    assert_eq!(csv.lines().count(), soak["intervals"].as_array().unwrap().len() + 1);
}

/// A soak of three decoupled joints (6 s, a row every 2 s; joint 2 a copy of joint 1,
/// joint 3 with an operator of its own): each row has the side's figures once per step
/// (the overruns and safe rows are joint 1's rows' count, not three times it), and each
/// joint's tracking errors and the whole side's, which are those computed again from the
/// two traces against `common::sim::simulate_target`; the copy tracks exactly as joint 1
/// (the same law on the same samples), joint 3 not.
#[test]
fn a_soak_of_three_joints_reports_each_joint() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("three.toml");
    let text =
        "joints = 3\n[joint.3]\noperator = { force = { kind = \"sine\", amplitude = 3.0, omega_rad_s = 1.5 } }\n";
    std::fs::write(&file, text).unwrap();
    let out = dir.path().join("soak");
    let mut args = vec![s("soak"), file.display().to_string()];
    args.extend([s("--minutes"), s("0.1"), s("--every"), s("2"), s("--scheme"), s("proposed")]);
    args.extend([s("--out"), out.display().to_string()]);
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop-soak", Duration::from_secs(120));
    // A degraded soak (exit 3: a stall of the machine tripped safe mode) still reports.
    assert!(matches!(status.code(), Some(0) | Some(3)), "teleop soak:\n{log}");
    let soak = json(&out.join("proposed").join("soak.json"));
    let intervals = soak["intervals"].as_array().unwrap();
    assert!(intervals.len() >= 3, "{:#}", soak["intervals"]);
    let mut scenario = common::scenario::Scenario::load(&file).unwrap();
    scenario.set_timing(6.0, 0.001).unwrap();
    let step = |r: &SideRow| (r.t_s * 1e3).round() as usize;
    let sides = [trace(&out, "master"), trace(&out, "slave")];
    let targets: Vec<_> = (0..3).map(|j| common::sim::simulate_target(&scenario, j)).collect();
    for row in intervals {
        let i = row["interval"].as_i64().unwrap();
        let within = |r: &&SideRow| (r.t_s / 2.0).floor() as i64 == i;
        for (side, rows) in ["master", "slave"].into_iter().zip(&sides) {
            let first: Vec<&SideRow> = rows.iter().filter(within).filter(|r| r.joint == 0).collect();
            let overruns = first.iter().filter(|r| r.lateness_s + r.compute_s > 0.001).count();
            let safe = first.iter().filter(|r| r.safe).count();
            assert_eq!(row[format!("{side}_overruns")], overruns, "interval {i} {side}");
            assert_eq!(row[format!("{side}_safe_rows")], safe, "interval {i} {side}");
        }
        // (sum of squares, rows, largest) of each side's error of joint `j`, or of every
        // joint's for None.
        let spread = |k: usize, j: Option<u32>| {
            let rows = sides[k].iter().filter(within).filter(|r| j.is_none_or(|j| r.joint == j));
            rows.fold((0.0, 0usize, 0.0f64), |(sq, n, max), r| {
                let t = targets[r.joint as usize][step(r)];
                let e = r.x - if k == 0 { t.xm } else { t.xs };
                (sq + e * e, n + 1, max.max(e.abs()))
            })
        };
        // An interval without a side's rows (the last, partial one) has `null` there.
        let close = |got: &serde_json::Value, want: f64, n: usize, what: &str| {
            if n == 0 {
                return assert!(got.is_null(), "interval {i} {what}: {got} over no rows");
            }
            let got = f(got);
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1e-9), "interval {i} {what}: {got} vs {want}");
        };
        for (prefix, j) in [("", None), ("joint1_", Some(0)), ("joint2_", Some(1)), ("joint3_", Some(2))] {
            for (k, e) in [(0, "exm"), (1, "exs")] {
                let (sq, n, max) = spread(k, j);
                close(&row[format!("{prefix}rms_{e}")], (sq / n as f64).sqrt(), n, &format!("{prefix}rms_{e}"));
                close(&row[format!("{prefix}max_{e}")], max, n, &format!("{prefix}max_{e}"));
            }
        }
        for k in ["rms_exm", "max_exm", "rms_exs", "max_exs"] {
            assert_eq!(row[format!("joint1_{k}")], row[format!("joint2_{k}")], "interval {i} {k}");
            if !row[format!("joint1_{k}")].is_null() {
                assert_ne!(row[format!("joint1_{k}")], row[format!("joint3_{k}")], "interval {i} {k}");
            }
        }
    }
    let csv = std::fs::read_to_string(out.join("proposed").join("soak.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for k in ["master_overruns", "rms_exm", "joint3_max_exs"] {
        assert!(header.contains(&k), "soak.csv lacks {k}: {header:?}");
    }
}
