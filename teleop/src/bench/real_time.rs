//! 2. Real time: loop lateness and overruns of master and slave at 1 kHz and 5 kHz with
//!    the emulator on the same machine, against a plain tokio-sleep loop and a plain
//!    `std::thread::sleep` loop; CPU per process; at 1 kHz the pair once more in
//!    real-time mode (`--rt`), when this process may use it.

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
            pairs.insert(key.into(), pair.json);
            if rate == 1000 && !realtime {
                transport = Some(pair.delay);
            }
        }
        rt.insert(
            format!("{rate}hz"),
            serde_json::json!({ "tokio_sleep_lateness_s": base, "std_sleep_lateness_s": plain, "pair": pairs }),
        );
    }
    report.insert("real_time", serde_json::Value::Object(rt));
    Ok(transport.unwrap_or_default())
}

/// One master/slave pair measured at `rate`: its part of the JSON report and its
/// measured minus injected delay.
struct Pair {
    json: serde_json::Value,
    delay: serde_json::Value,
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
    Ok(Some(Pair { json, delay: net.delay.clone() }))
}
