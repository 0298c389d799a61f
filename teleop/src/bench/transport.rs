//! 3. Transport: measured minus injected delay through the emulator at zero injected
//!    delay, against a raw Zenoh publisher/subscriber pair between two processes sending
//!    payloads of a one-joint sample's size (`common::wire::sample_bytes`).

use super::{stats, zenoh_config, BenchArgs, Report};
use crate::run::free_port;
use crate::Failure;
use anyhow::{anyhow, Context};
use common::wire::sample_bytes;

/// The size of a one-joint sample on the wire.
const SAMPLE_BYTES: usize = sample_bytes(1);
use runtime::clock::now_unix_ns;
use std::path::{Path, PathBuf};
use std::time::Duration;
use zenoh::Wait;

/// The raw pair: this process publishes `count` stamped messages of a sample's size at
/// 1 kHz; a child process subscribes and records each one-way latency.
fn raw_zenoh_pair(count: usize, dir: &Path) -> anyhow::Result<Vec<f64>> {
    let port = free_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let out = dir.join("raw-pair.json");
    let mut child = std::process::Command::new(std::env::current_exe()?)
        .args(["raw-sink", "--listen", &endpoint, "--count", &count.to_string(), "--out", &out.display().to_string()])
        .stdout(std::process::Stdio::null())
        .spawn()
        .context("cannot start the raw subscriber")?;
    let session = zenoh::open(zenoh_config(None, &[endpoint])?).wait().map_err(|e| anyhow!("{e}"))?;
    let publisher = session
        .declare_publisher("teleop/bench/raw")
        .priority(zenoh::qos::Priority::RealTime)
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .express(true)
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    std::thread::sleep(Duration::from_millis(1500)); // let the subscription propagate
    let start = now_unix_ns();
    for k in 0..count {
        runtime::clock::sleep_until(start + k as i64 * 1_000_000);
        let mut payload = now_unix_ns().to_le_bytes().to_vec();
        payload.resize(SAMPLE_BYTES, 0); // the size of a sample on the wire
        let _ = publisher.put(payload).wait();
    }
    let status = child.wait()?;
    let _ = session.close().wait();
    if !status.success() {
        return Err(anyhow!("the raw subscriber failed: {status}"));
    }
    Ok(serde_json::from_str(&std::fs::read_to_string(&out)?)?)
}

/// The subscriber half of the raw Zenoh pair (run as a child process).
#[derive(Debug, clap::Args)]
pub struct RawSinkArgs {
    /// The endpoint to listen on.
    #[arg(long)]
    pub listen: String,
    /// How many messages to wait for.
    #[arg(long)]
    pub count: usize,
    /// Where to write the latencies (JSON, s).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs the subscriber half: records every latency it hears, bounded in time.
pub fn raw_sink(args: &RawSinkArgs) -> Result<(), Failure> {
    let session = zenoh::open(zenoh_config(Some(&args.listen), &[])?).wait().map_err(|e| anyhow!("{e}"))?;
    let (tx, rx) = std::sync::mpsc::channel::<f64>();
    let _sub = session
        .declare_subscriber("teleop/bench/raw")
        .callback(move |s| {
            let now = now_unix_ns();
            let b = s.payload().to_bytes();
            if b.len() >= 8 {
                let stamp = i64::from_le_bytes(b[..8].try_into().expect("8 bytes"));
                let _ = tx.send((now - stamp) as f64 * 1e-9);
            }
        })
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    let mut v = Vec::with_capacity(args.count);
    // The publisher sends for count ms after a 1.5 s settle; wait a bounded time.
    let deadline = std::time::Instant::now() + Duration::from_millis(args.count as u64 + 10_000);
    while v.len() < args.count && std::time::Instant::now() < deadline {
        if let Ok(x) = rx.recv_timeout(Duration::from_millis(500)) {
            v.push(x);
        } else if !v.is_empty() {
            break;
        }
    }
    std::fs::write(&args.out, serde_json::to_string(&v).map_err(anyhow::Error::from)?).map_err(anyhow::Error::from)?;
    let _ = session.close().wait();
    Ok(())
}

/// Measures and reports section 3; `through_emulator` is the 1 kHz run's measured minus
/// injected delay from section 2.
pub(super) fn measure(
    report: &mut Report,
    args: &BenchArgs,
    through_emulator: serde_json::Value,
) -> Result<(), Failure> {
    let us = |x: f64| x * 1e6;
    let n = (args.seconds * 1000.0) as usize;
    let raw_all = raw_zenoh_pair(n, &args.out)?;
    let raw_n = raw_all.len();
    let raw = stats(raw_all);
    let d = through_emulator;
    let g = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    report.say("3. transport at zero injected delay, 1 kHz (one way, microseconds)".into());
    report.say(format!(
        "  baseline: raw Zenoh pair, 2 processes ({raw_n}/{n} received): p50 {:.1}, p99 {:.1}",
        us(raw[0]),
        us(raw[1])
    ));
    for dir in ["m2s", "s2m"] {
        let (p50, p99) = (g(&d[dir]["err_p50_s"]), g(&d[dir]["err_p99_s"]));
        report.say(format!(
            "  {dir} through the emulator: p50 {:.1} ({:.2} x raw), p99 {:.1} ({:.2} x raw)",
            us(p50),
            p50 / raw[0],
            us(p99),
            p99 / raw[1]
        ));
    }
    report.insert(
        "transport",
        serde_json::json!({ "raw_one_way_s": raw, "raw_received": raw_n, "raw_payload_bytes": SAMPLE_BYTES, "through_emulator": d }),
    );
    Ok(())
}
