//! 6. Through a router: master/slave pairs at 1 kHz, every process a client of one real
//!    Zenoh router (`zenohd`, found on `PATH` or given with `--zenohd`), one emulator
//!    carrying every run, at zero injected delay; 1, 2, 4, ... pairs until the worst loop
//!    lateness p99 or the measured delay's p99 doubles against one pair through the same
//!    router, and one pair as peers (no router) for the cost of the router's hop.

use super::emulator::{many_pairs, Net};
use super::{BenchArgs, Report};
use crate::run::{free_port, Proc};
use crate::Failure;
use anyhow::anyhow;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The most pairs tried.
const MAX_PAIRS: usize = 16;

/// `--zenohd`, else the first `zenohd` on `PATH`.
fn zenohd(args: &BenchArgs) -> Option<PathBuf> {
    args.zenohd.clone().or_else(|| crate::launch::on_path("zenohd"))
}

/// Starts `exe` listening on a free loopback port and waits (at most 20 s) until it
/// accepts connections; returns it with its endpoint.
fn start_router(exe: &Path, dir: &Path) -> anyhow::Result<(Proc, String)> {
    let port = free_port()?;
    let listen = format!("tcp/127.0.0.1:{port}");
    let args = ["-l".to_string(), listen.clone(), "--no-multicast-scouting".into()];
    let mut router = Proc::spawn("zenohd", exe, &args, dir.join("zenohd.log"))?;
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if router.poll() || t0.elapsed() > Duration::from_secs(20) {
            return Err(anyhow!("zenohd did not listen on {listen}: {}", router.log_tail(3)));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok((router, listen))
}

/// Measures and reports section 6 on the zero-delay scenario `zero`.
pub(super) fn measure(report: &mut Report, args: &BenchArgs, zero: &Path) -> Result<(), Failure> {
    let us = |x: f64| x * 1e6;
    let g = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    report.say(format!(
        "6. through one Zenoh router (zero delay, {} s each; every process a client; microseconds)",
        args.seconds
    ));
    let Some(exe) = zenohd(args) else {
        report.say("  skipped: no zenohd on PATH (cargo install --locked zenohd, or --zenohd PATH)".into());
        report.insert("router", serde_json::json!({ "skipped": "no zenohd" }));
        return Ok(());
    };
    let dir = args.out.join("router");
    std::fs::create_dir_all(&dir).map_err(anyhow::Error::from)?;
    let (mut router, endpoint) = start_router(&exe, &dir)?;
    report.say(format!(
        "  {:<26} {:>10} {:>14} {:>16} {:>16}",
        "layout", "overruns", "lateness p99", "delay p50", "delay p99"
    ));
    let line = |report: &mut Report, what: String, r: &serde_json::Value| {
        report.say(format!(
            "  {what:<26} {:>10} {:>14.1} {:>16.1} {:>16.1}",
            r["overruns"],
            us(g(r, "worst_lateness_p99_s")),
            us(g(r, "measured_delay_p50_s")),
            us(g(r, "measured_delay_p99_s"))
        ))
    };
    let peers = many_pairs(zero, 1, args.seconds, &dir.join("peers-1"), Net::Peers)?;
    line(report, "1 pair as peers".into(), &peers);
    let mut through = Vec::new();
    let mut n = 1;
    let mut carried = 0;
    while n <= MAX_PAIRS {
        let r = many_pairs(zero, n, args.seconds, &dir.join(format!("router-{n}")), Net::Router(&endpoint))?;
        line(report, format!("{n} pair{} via the router", if n == 1 { "" } else { "s" }), &r);
        let base = through.first().unwrap_or(&r);
        let doubled = ["worst_lateness_p99_s", "measured_delay_p99_s"].iter().any(|k| g(&r, k) > 2.0 * g(base, k));
        through.push(r);
        if doubled {
            break;
        }
        carried = n;
        n *= 2;
    }
    router.terminate();
    let _ = router.wait_status(Duration::from_secs(5));
    let hop = g(&through[0], "measured_delay_p50_s") - g(&peers, "measured_delay_p50_s");
    report
        .say(format!("  the router's hop: {:+.1} us at the median delay (1 pair via the router - as peers)", us(hop)));
    report.say(format!(
        "  pairs one router carried before the p99 lateness or delay doubled against one pair: {carried}{}",
        if carried == n { " (the most tried)" } else { "" }
    ));
    report.insert(
        "router",
        serde_json::json!({ "peers_one_pair": peers, "via_router": through, "hop_p50_s": hop, "pairs_carried": carried }),
    );
    Ok(())
}
