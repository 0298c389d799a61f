//! Takes about 12 s (25 s when a stalled machine spoils the first attempt): two networked
//! runs of paper-nominal, 4 s of real-time control each plus the handshake, one with the
//! processes' clocks artificially off.
//!
//! Clock synchronisation. The master's clock is the run's reference; the slave and the
//! emulator estimate their offset from it (NTP's four timestamps over Zenoh) and apply it
//! to every stamp, receive time and deadline. All three processes here share one host
//! clock, so `--clock-offset` makes the only difference between them, and the true offset
//! is known exactly.

use common::output::{Record, SideRow};
use std::path::Path;
use std::time::{Duration, Instant};
use tests::*;

/// The artificial offsets of the second run, seconds: every process is off, the slave by
/// 0.25 s from the master, the emulator by -0.15 s.
const MASTER_OFFSET_S: f64 = 0.1;
const SLAVE_OFFSET_S: f64 = 0.35;
const EMULATOR_OFFSET_S: f64 = -0.05;
/// The bound of the offset checks and of the measured delay's median error: 2 ms,
/// against a 0.25 s offset and a 0.2-0.6 s delay.
const TOLERANCE_S: f64 = 0.002;
/// The 90th percentile of the measured delay's error may reach 5 ms, as in the nominal
/// test (`networked.rs`): when other work starves the machine, the emulator releases
/// late for everyone, offset or not.
const DELAY_P90_S: f64 = 0.005;
/// Steps before this are left out of the delay checks ("after the first exchanges";
/// the estimate exists before the start, so this is conservative).
const SETTLED_S: f64 = 1.0;

fn s(v: &str) -> String {
    v.to_string()
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// `teleop run` of paper-nominal (proposed scheme, 4 s) into `out`; returns summary.json.
fn teleop_run(extra: &[&str], out: &Path) -> serde_json::Value {
    let mut args = vec![s("run"), scenario("paper-nominal.toml").display().to_string()];
    args.extend([s("--duration"), s("4"), s("--scheme"), s("proposed"), s("--out"), out.display().to_string()]);
    args.extend(extra.iter().map(|a| a.to_string()));
    let (status, log) = run_to_end(&bin("teleop"), &args, out.parent().unwrap(), "teleop-run", Duration::from_secs(90));
    assert!(status.success(), "teleop run failed:\n{log}");
    json(&out.join("summary.json"))["proposed"].clone()
}

fn trace(out: &Path, side: &str) -> Vec<SideRow> {
    let path = out.join("proposed").join(side).join("trace.csv");
    SideRow::read(&std::fs::read_to_string(&path).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Sorted |v| of the steps after `SETTLED_S` where `v` is defined.
fn settled(rows: &[SideRow], v: impl Fn(&SideRow) -> f64) -> Vec<f64> {
    let late: Vec<&SideRow> = rows.iter().filter(|r| r.t_s >= SETTLED_S).collect();
    let mut out: Vec<f64> = late.iter().map(|r| v(r).abs()).filter(|x| x.is_finite()).collect();
    assert!(out.len() as f64 >= 0.9 * late.len() as f64, "{} of {} steps defined", out.len(), late.len());
    out.sort_by(f64::total_cmp);
    out
}

fn ms(sorted: &[f64]) -> String {
    format!(
        "p50 {:.3} ms, p90 {:.3} ms, max {:.3} ms",
        percentile(sorted, 0.5) * 1e3,
        percentile(sorted, 0.9) * 1e3,
        percentile(sorted, 1.0) * 1e3
    )
}

/// What both runs must show: each side's measured delay follows the injected profile,
/// in the trace (after `SETTLED_S`) and in the inbox (summary.json); the tracking errors
/// are the simulation's. These measure the machine as much as the runtime, so they are
/// returned, not asserted (see the test).
fn delays_and_fidelity(name: &str, out: &Path, e: &serde_json::Value) -> Vec<String> {
    let mut problems = Vec::new();
    let scen = common::scenario::Scenario::load(&scenario("paper-nominal.toml")).unwrap();
    for (side, channel) in [("master", &scen.delay_s2m), ("slave", &scen.delay_m2s)] {
        // The freshest sample's stamp is the step's time minus the measured delay, to
        // within a step (0.2 ms of profile at most); the channel gave it release - stamp.
        let errs = settled(&trace(out, side), |r| {
            let m = r.measured_delay_s;
            let stamp = ((r.t_s - m) * 1e9) as i64;
            m - (channel.release_ns(stamp) - stamp) as f64 * 1e-9
        });
        eprintln!("{name}: {side} |measured - injected delay|: {}", ms(&errs));
        if percentile(&errs, 0.5) > TOLERANCE_S || percentile(&errs, 0.9) > DELAY_P90_S {
            problems.push(format!("{name} {side} delay error: {}", ms(&errs)));
        }
    }
    for dir in ["m2s", "s2m"] {
        let d = &e["delay"][dir];
        eprintln!("{name}: {dir} inbox delay error: {d}");
        if f(&d["samples"]) < 3000.0 || f(&d["err_p50_s"]).abs() > TOLERANCE_S || f(&d["err_p90_s"]) > DELAY_P90_S {
            problems.push(format!("{name} {dir} inbox delay error: {d}"));
        }
    }
    eprintln!("{name}: fidelity {}", e["fidelity"]);
    problems.extend(fidelity_problems(name, e));
    problems
}

/// The offset a process reports (its clock minus the master's) is `want` within its own
/// error bound at every step: asserted, NTP's bound holds whatever the paths and stalls.
/// Returned as problems: the estimate off by more than `TOLERANCE_S`, or a bound over
/// it, at more than 10 % of the steps after `SETTLED_S` (sustained starvation of the
/// machine lengthens every round trip).
fn check_offset(name: &str, rows: &[SideRow], want_s: f64) -> Vec<String> {
    for r in rows {
        let (got, err) = (r.clock_offset_s, r.clock_offset_err_s);
        assert!(got.is_finite() && err.is_finite(), "{name}: no clock estimate at t = {}", r.t_s);
        // The true offset is exactly known here.
        assert!((got - want_s).abs() <= err + 1e-9, "{name} at t = {}: {got} ± {err}, truth {want_s}", r.t_s);
    }
    let off = settled(rows, |r| r.clock_offset_s - want_s);
    let err = settled(rows, |r| r.clock_offset_err_s);
    eprintln!("{name}: |estimate - truth| {}; error bound {}", ms(&off), ms(&err));
    if percentile(&off, 0.9) > TOLERANCE_S || percentile(&err, 0.9) > TOLERANCE_S {
        return vec![format!("{name}: |estimate - truth| {}; error bound {}", ms(&off), ms(&err))];
    }
    vec![]
}

/// One attempt: a run without and one with offsets. Asserts what holds however busy the
/// machine is (every estimate within its bound of the truth, replay); returns the
/// problems of the rest.
fn attempt(dir: &Path) -> Vec<String> {
    let (base_out, off_out) = (dir.join("base"), dir.join("offset"));
    let base = teleop_run(&[], &base_out);
    let offsets = [
        format!("master={MASTER_OFFSET_S}"),
        format!("slave={SLAVE_OFFSET_S}"),
        format!("emulator={EMULATOR_OFFSET_S}"),
    ];
    let flags: Vec<&str> = offsets.iter().flat_map(|o| ["--clock-offset", o.as_str()]).collect();
    let off = teleop_run(&flags, &off_out);

    // The estimates: the slave's clock is 0.25 s ahead of the master's, the emulator's
    // 0.15 s behind; without offsets both are 0. The master is the reference: 0 and 0.
    let slave_truth = SLAVE_OFFSET_S - MASTER_OFFSET_S;
    let emulator_truth = EMULATOR_OFFSET_S - MASTER_OFFSET_S;
    let mut problems = check_offset("slave, no offset", &trace(&base_out, "slave"), 0.0);
    problems.extend(check_offset("slave, offset", &trace(&off_out, "slave"), slave_truth));
    for out in [&base_out, &off_out] {
        assert!(trace(out, "master").iter().all(|r| r.clock_offset_s == 0.0 && r.clock_offset_err_s == 0.0));
    }
    let clock = &off["clock"];
    eprintln!("final estimates: {clock}");
    for (role, truth) in [("slave", slave_truth), ("emulator", emulator_truth), ("master", 0.0)] {
        let (got, err) = (f(&clock[role]["offset_s"]), f(&clock[role]["err_s"]));
        assert!((got - truth).abs() <= err + 1e-9, "{role}: {got} ± {err}, truth {truth}");
        if err > TOLERANCE_S {
            problems.push(format!("{role}: final estimate {got} ± {err}"));
        }
        assert!(f(&clock[role]["exchanges"]) >= 20.0, "{role}: {clock}");
    }
    // Replay stays exact: the clock decides at which step a sample is taken, which the
    // inbox records, and nothing of what the node computes.
    for side in ["master", "slave"] {
        let side_dir = off_out.join("proposed").join(side);
        tests::replays_identically(&side_dir, dir);
    }

    problems.extend(delays_and_fidelity("no offset", &base_out, &base));
    problems.extend(delays_and_fidelity("offset", &off_out, &off));
    // The same tracking errors with and without the offsets, as closely as each is to
    // the simulation.
    for field in ["rms_exm", "rms_exs"] {
        let ratio = f(&off[field]) / f(&base[field]);
        eprintln!("{field}: offset / no offset = {ratio:.4}");
        if !(0.9..=1.1).contains(&ratio) {
            problems.push(format!("{field}: with offsets {} vs without {}", off[field], base[field]));
        }
    }
    problems
}

/// The figures can fail, offsets or not, when other work stalls the machine for tens of
/// ms during a run (the emulator releases late, the loops overrun, round trips
/// lengthen). One more attempt is allowed for them, and only for them: the bound and
/// replay checks hold in every attempt.
const ATTEMPTS: usize = 2;

#[test]
fn a_clock_offset_is_estimated_and_taken_out_of_every_stamp() {
    let _one = exclusive();
    let t0 = Instant::now();
    for n in 1..=ATTEMPTS {
        let dir = tempfile::tempdir().unwrap();
        let problems = attempt(dir.path());
        if problems.is_empty() {
            eprintln!("passed at attempt {n}, took {:.1} s", t0.elapsed().as_secs_f64());
            return;
        }
        eprintln!("attempt {n} of {ATTEMPTS} off (a stalled machine?):\n  {}", problems.join("\n  "));
        assert!(n < ATTEMPTS, "the figures are off in all {ATTEMPTS} attempts (see above)");
    }
}
