//! 2. Real time: loop lateness and overruns of master and slave at 1 kHz and 5 kHz with
//!    the emulator on the same machine, against a plain tokio-sleep loop and a plain
//!    `std::thread::sleep` loop; CPU per process; at 1 kHz the pair once more in
//!    real-time mode (`--rt`), when this process may use it, and once more with seven
//!    joints a side, against the one-joint pair.

use super::{stats, BenchArgs, Report};
use crate::run::run_scheme;
use crate::Failure;
use anyhow::anyhow;
use common::output::{Record, SideRow};
use common::scheme::Scheme;
use runtime::clock::now_unix_ns;
use std::path::Path;
use std::time::Duration;

/// A plain-sleep loop on absolute deadlines (`std::thread::sleep` alone): lateness (s).
fn std_sleep_loop(steps: usize, period_ns: i64) -> Vec<f64> {
    let start = now_unix_ns() + 50_000_000;
    (0..steps)
        .map(|k| {
            let deadline = start + k as i64 * period_ns;
            let left = deadline - now_unix_ns();
            if left > 0 {
                std::thread::sleep(Duration::from_nanos(left as u64));
            }
            (now_unix_ns() - deadline) as f64 * 1e-9
        })
        .collect()
}

/// A plain tokio-sleep loop on absolute deadlines: lateness (s) of each step.
fn tokio_sleep_loop(steps: usize, period_ns: u64) -> anyhow::Result<Vec<f64>> {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    Ok(rt.block_on(async move {
        let start = tokio::time::Instant::now() + Duration::from_millis(50);
        let mut late = Vec::with_capacity(steps);
        for k in 0..steps {
            let deadline = start + Duration::from_nanos(period_ns * k as u64);
            tokio::time::sleep_until(deadline).await;
            late.push(tokio::time::Instant::now().duration_since(deadline).as_secs_f64());
        }
        late
    }))
}

/// Measures and reports section 2 on the zero-delay scenario `zero`; returns the 1 kHz
/// run's measured minus injected delay (section 3 compares it with the raw pair).
pub(super) fn measure(report: &mut Report, args: &BenchArgs, zero: &Path) -> Result<serde_json::Value, Failure> {
    let us = |x: f64| x * 1e6;
    let mut scenario = crate::load_scenario(zero)?;
    report.say(format!(
        "2. real time ({} s each; lateness = start of a step after its deadline; microseconds)",
        args.seconds
    ));
    report.say(format!(
        "  {:<34} {:>8} {:>8} {:>9} {:>10} {:>22}",
        "loop", "p50", "p99", "max", "overruns", "CPU master/slave/emu"
    ));
    let mut rt = serde_json::Map::new();
    let mut transport = None;
    for (rate, step) in [(1000u32, 0.001), (5000, 0.0002)] {
        tracing::info!("2/4 real time at {rate} Hz");
        let n = (args.seconds * rate as f64) as usize;
        let base = stats(tokio_sleep_loop(n, (step * 1e9) as u64)?);
        let plain = stats(std_sleep_loop(n, (step * 1e9) as i64));
        scenario.set_timing(args.seconds, step).map_err(|e| Failure::Input(anyhow!(e.problem)))?;
        for (what, v) in [("plain tokio sleep", base), ("std::thread::sleep", plain)] {
            report.say(format!(
                "  {:<34} {:>8.1} {:>8.1} {:>9.1} {:>10}",
                format!("{rate} Hz baseline: {what}"),
                us(v[0]),
                us(v[1]),
                us(v[2]),
                "-"
            ));
        }
        // The pair as it runs by default, then (at 1 kHz) in real-time mode.
        let modes: &[bool] = if rate == 1000 { &[false, true] } else { &[false] };
        let mut pairs = serde_json::Map::new();
        for &realtime in modes {
            let Some(pair) = measure_pair(report, args, zero, &scenario, rate, realtime, plain[1])? else {
                continue;
            };
            let key = if realtime { "rt" } else { "default" };
            if rate == 1000 && !realtime {
                let joints = measure_joints(report, args, zero, &pair)?;
                pairs.insert("seven_joints".into(), joints);
                transport = Some(pair.delay.clone());
            }
            pairs.insert(key.into(), pair.json);
        }
        rt.insert(
            format!("{rate}hz"),
            serde_json::json!({ "tokio_sleep_lateness_s": base, "std_sleep_lateness_s": plain, "pair": pairs }),
        );
    }
    report.insert("real_time", serde_json::Value::Object(rt));
    Ok(transport.unwrap_or_default())
}

/// One master/slave pair measured at `rate`: its part of the JSON report, its measured
/// minus injected delay, and its sides' p99 lateness (s).
struct Pair {
    json: serde_json::Value,
    delay: serde_json::Value,
    p99_s: [f64; 2],
}

/// The 1 kHz pair once more with seven joints a side (the zero-delay scenario, `joints =
/// 7`), its p99 lateness and measured-delay error next to the one-joint pair `one`'s.
fn measure_joints(
    report: &mut Report,
    args: &BenchArgs,
    zero: &Path,
    one: &Pair,
) -> Result<serde_json::Value, Failure> {
    let text = std::fs::read_to_string(zero).map_err(anyhow::Error::from)?;
    let path = args.out.join("zero-delay-7-joints.toml");
    std::fs::write(&path, format!("joints = 7\n{text}")).map_err(anyhow::Error::from)?;
    let mut scenario = crate::load_scenario(&path)?;
    scenario.set_timing(args.seconds, 0.001).map_err(|e| Failure::Input(anyhow!(e.problem)))?;
    let dir = args.out.join("rt-1000-7-joints");
    let net = run_scheme(&path, &scenario, Scheme::PROPOSED, &dir, &crate::run::Options::default())?;
    let side = |s: &str| -> anyhow::Result<f64> {
        let rows = SideRow::read(&std::fs::read_to_string(dir.join(s).join("trace.csv"))?)?;
        Ok(stats(rows.iter().filter(|r| r.joint == 0).map(|r| r.lateness_s).collect())[1])
    };
    let seven = [side("master")?, side("slave")?];
    let err = |d: &serde_json::Value, dir: &str| d[dir]["err_p99_s"].as_f64().unwrap_or(f64::NAN);
    report.say(format!(
        "  {:<34} p99 lateness master {:.1} us ({:.2} x one joint's), slave {:.1} us ({:.2} x)",
        "1000 Hz, 7 joints a side",
        seven[0] * 1e6,
        seven[0] / one.p99_s[0],
        seven[1] * 1e6,
        seven[1] / one.p99_s[1]
    ));
    let ratios = ["m2s", "s2m"].map(|d| err(&net.delay, d) / err(&one.delay, d));
    report.say(format!(
        "  {:<34} p99 measured-delay error m2s {:.1} us ({:.2} x), s2m {:.1} us ({:.2} x)",
        "",
        err(&net.delay, "m2s") * 1e6,
        ratios[0],
        err(&net.delay, "s2m") * 1e6,
        ratios[1]
    ));
    Ok(serde_json::json!({
        "master_lateness_p99_s": seven[0], "slave_lateness_p99_s": seven[1],
        "lateness_p99_ratio": [seven[0] / one.p99_s[0], seven[1] / one.p99_s[1]],
        "delay": net.delay, "delay_err_p99_ratio": ratios,
    }))
}

/// Runs the pair at `rate` (in real-time mode with `realtime`) and reports its lateness,
/// overruns and CPU, in real-time mode against `plain_p99_s`, the plain sleep loop's p99
/// lateness; `None` (said in the report) when real-time mode is not available here.
fn measure_pair(
    report: &mut Report,
    args: &BenchArgs,
    zero: &Path,
    scenario: &common::scenario::Scenario,
    rate: u32,
    realtime: bool,
    plain_p99_s: f64,
) -> Result<Option<Pair>, Failure> {
    let us = |x: f64| x * 1e6;
    let tag = if realtime { " --rt" } else { "" };
    if realtime {
        if let Err(e) = (runtime::rt::RtArgs { rt: true, ..Default::default() }).probe() {
            report.say(format!("  {rate} Hz master/slave --rt: not measured: {e}"));
            return Ok(None);
        }
    }
    let dir = args.out.join(format!("rt-{rate}{}", if realtime { "-rt" } else { "" }));
    let opts = crate::run::Options { rt: realtime, ..Default::default() };
    let net = run_scheme(zero, scenario, Scheme::PROPOSED, &dir, &opts)?;
    let side = |s: &str| -> anyhow::Result<[f64; 3]> {
        let rows = SideRow::read(&std::fs::read_to_string(dir.join(s).join("trace.csv"))?)?;
        Ok(stats(rows.iter().map(|r| r.lateness_s).collect()))
    };
    let (m, s) = (side("master")?, side("slave")?);
    let l = &net.loop_timing;
    let emu_cpu = net.emulator.as_ref().map_or(f64::NAN, |e| e.cpu_s) / args.seconds;
    let frac = |v: &serde_json::Value| v["cpu_fraction"].as_f64().unwrap_or(f64::NAN);
    report.say(format!(
        "  {:<34} {:>8.1} {:>8.1} {:>9.1} {:>10} {:>8.0}% {:>5.0}% {:>5.0}%",
        format!("{rate} Hz master{tag}"),
        us(m[0]),
        us(m[1]),
        us(m[2]),
        l["master"]["overruns"],
        frac(&l["master"]) * 100.0,
        frac(&l["slave"]) * 100.0,
        emu_cpu * 100.0
    ));
    report.say(format!(
        "  {:<34} {:>8.1} {:>8.1} {:>9.1} {:>10}",
        format!("{rate} Hz slave{tag}"),
        us(s[0]),
        us(s[1]),
        us(s[2]),
        l["slave"]["overruns"]
    ));
    if realtime {
        report.say(format!(
            "  {:<34} master {:.2} x, slave {:.2} x the std::thread::sleep p99",
            format!("{rate} Hz --rt p99 lateness"),
            m[1] / plain_p99_s,
            s[1] / plain_p99_s
        ));
    }
    let json = serde_json::json!({ "master_lateness_s": m, "slave_lateness_s": s, "loop": l, "emulator_cpu_fraction": emu_cpu });
    Ok(Some(Pair { json, delay: net.delay.clone(), p99_s: [m[1], s[1]] }))
}
