//! 5. Live view: loop lateness of master and slave at 1 kHz without `--live` and with it
//!    (a WebSocket client subscribed to every channel), in alternating runs of the same
//!    bench, medians and ratios (docs/src/guide/looking.md).

use super::{lateness_ratios, stats, BenchArgs, Report};
use crate::live::{channels, ws, LiveArgs, LiveView};
use crate::run::run_scheme;
use crate::Failure;
use anyhow::anyhow;
use common::output::{Record, SideRow};
use common::scheme::Scheme;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// A client that subscribes to every channel of a run of `joints` joints and counts the
/// frames it gets, until `stop`.
fn client(
    addr: std::net::SocketAddr,
    joints: usize,
    stop: Arc<AtomicBool>,
    frames: Arc<AtomicU64>,
) -> anyhow::Result<()> {
    use tokio_tungstenite::tungstenite::{self, client::IntoClientRequest, Message};
    let stream = std::net::TcpStream::connect(addr)?;
    stream.set_read_timeout(Some(std::time::Duration::from_millis(200)))?;
    let mut req = format!("ws://{addr}/").into_client_request()?;
    req.headers_mut().insert("sec-websocket-protocol", ws::SUBPROTOCOL.parse()?);
    let (mut socket, _) = tungstenite::client(req, stream).map_err(|e| anyhow!("{e}"))?;
    let subs: Vec<serde_json::Value> =
        channels(joints).iter().map(|c| serde_json::json!({ "id": c.id, "channelId": c.id })).collect();
    socket.send(Message::text(serde_json::json!({ "op": "subscribe", "subscriptions": subs }).to_string()))?;
    while !stop.load(Ordering::Relaxed) {
        match socket.read() {
            Ok(Message::Binary(_)) => {
                frames.fetch_add(1, Ordering::Relaxed);
            }
            Ok(_) => {}
            Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => return Err(e.into()),
        }
    }
    let _ = socket.close(None);
    Ok(())
}

pub(super) fn measure(report: &mut Report, args: &BenchArgs, zero: &Path) -> Result<(), Failure> {
    let us = |x: f64| x * 1e6;
    let mut scenario = crate::load_scenario(zero)?;
    scenario.set_timing(args.seconds, 0.001).map_err(|e| Failure::Input(anyhow!(e.problem)))?;
    report.say(format!("5. live view at 1 kHz ({} s each, alternating; lateness in microseconds)", args.seconds));
    report.say(format!(
        "  {:<28} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "run", "master p50", "master p99", "slave p50", "slave p99", "frames"
    ));
    let live_args = LiveArgs { live: Some("127.0.0.1:0".parse().map_err(anyhow::Error::from)?), live_rate: 100.0 };
    let view = LiveView::start(&live_args, &scenario)?.ok_or_else(|| anyhow!("no live view"))?;
    let mut rows = Vec::new();
    for (k, live) in [false, true, false, true].into_iter().enumerate() {
        tracing::info!("5/5 live view: run {} of 4 ({})", k + 1, if live { "with --live" } else { "without" });
        let dir = args.out.join(format!("live-{k}"));
        let opts = crate::launch::Options { live: live.then(|| view.clone()), ..Default::default() };
        let (stop, frames) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicU64::new(0)));
        let watcher = live.then(|| {
            let (stop, frames, addr, joints) = (stop.clone(), frames.clone(), view.addr, scenario.joint_count());
            std::thread::spawn(move || client(addr, joints, stop, frames))
        });
        let net = run_scheme(zero, &scenario, Scheme::PROPOSED, &dir, &opts)?;
        stop.store(true, Ordering::Relaxed);
        if let Some(w) = watcher {
            w.join().map_err(|_| anyhow!("the live client panicked"))??;
        }
        let side = |s: &str| -> anyhow::Result<[f64; 3]> {
            let rows = SideRow::read(&std::fs::read_to_string(dir.join(s).join("trace.csv"))?)?;
            Ok(stats(rows.iter().map(|r| r.lateness_s).collect()))
        };
        let (m, s) = (side("master")?, side("slave")?);
        let n = frames.load(Ordering::Relaxed);
        let what = if live { "with --live (client on all)" } else { "without --live" };
        report.say(format!(
            "  {:<28} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10}",
            what,
            us(m[0]),
            us(m[1]),
            us(s[0]),
            us(s[1]),
            if live { n.to_string() } else { "-".into() }
        ));
        rows.push(serde_json::json!({ "live": live, "master_lateness_s": m, "slave_lateness_s": s, "frames": n, "loop": net.loop_timing }));
    }
    let ratios = lateness_ratios(report, &rows, "live", ("without", "with"));
    report.insert("live", serde_json::json!({ "runs": rows, "medians": ratios }));
    Ok(())
}
