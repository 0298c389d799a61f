//! The emulator's Zenoh shell: it opens the session, serves every run (clock sync, the
//! run's handshake, one [`Lane`] per direction), moves bytes between the keys and the
//! lanes, publishes each sample at its release, and writes `emulator.json`.

use crate::args::Plan;
use crate::lane::Lane;
use crate::summary::DirectionStats;
use anyhow::{anyhow, Context};
use common::channel::{DelayLine, LossProcess};
use common::wire::{decode, Hello, Message, Role};
use runtime::clocksync::{ClockSync, DisciplinedClock};
use runtime::handshake::{self, Control};
use runtime::keys::{Direction, Keys};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

/// A lane with its IO: this process's clock converted to the run's master's, and the
/// publisher on the receiving side's key.
struct Outlet {
    lane: Lane,
    clock: DisciplinedClock,
    publisher: zenoh::pubsub::Publisher<'static>,
}

/// One run the emulator serves: its keys, its control channel, the byes seen.
struct Served {
    keys: Keys,
    byes: Arc<std::sync::atomic::AtomicU32>,
    control: Control,
}

/// Serves every run of `plan` until each has ended (or `stop`), then writes
/// `emulator.json`.
pub async fn run(plan: Plan, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    let Plan { cli, scenario, profiles, losses, dark, seed, runs, out, clock } = plan;
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let session = cli.zenoh.open().await?;
    // Lane 2 r + d carries direction d of run r.
    let (tx, rx) = std::sync::mpsc::channel::<(usize, Vec<u8>)>();
    let mut subs = Vec::new();
    let mut lanes = Vec::new();
    let mut served = Vec::new();
    let mut syncs = Vec::new();
    for (r, keys) in runs.into_iter().enumerate() {
        let id = runtime::side::run_id(keys.run());
        let sync = ClockSync::start(&session, &keys, id, Role::Emulator, clock).await?;
        for (d, dir) in [Direction::M2s, Direction::S2m].into_iter().enumerate() {
            let (tx, lane) = (tx.clone(), 2 * r + d);
            subs.push(
                session
                    .declare_subscriber(keys.tx(dir))
                    .callback(move |s| drop(tx.send((lane, s.payload().to_bytes().into_owned()))))
                    .await
                    .map_err(|e| anyhow!("cannot subscribe to {}: {e}", keys.tx(dir)))?,
            );
            let publisher = runtime::net::real_time_publisher(&session, keys.rx(dir)).await?;
            lanes.push(Outlet {
                lane: Lane::new(
                    id,
                    dir,
                    DelayLine::new(profiles[d].clone(), cli.preserve_order),
                    LossProcess::new(losses[d].clone(), seed.wrapping_add(lane as u64)),
                    dark[d].clone(),
                ),
                clock: sync.view().disciplined(),
                publisher,
            });
        }
        let (ctl_tx, ctl_rx) = tokio::sync::mpsc::unbounded_channel();
        let byes = Arc::new(std::sync::atomic::AtomicU32::new(0));
        let byes_cb = byes.clone();
        subs.push(
            session
                .declare_subscriber(keys.control())
                .callback(move |s| {
                    if let Ok(m) = decode(&s.payload().to_bytes()) {
                        if matches!(m, Message::Bye { run_id, .. } if run_id == id) {
                            byes_cb.fetch_add(1, Ordering::Relaxed);
                        }
                        let _ = ctl_tx.send(m);
                    }
                })
                .await
                .map_err(|e| anyhow!("cannot subscribe to the control key: {e}"))?,
        );
        let publisher = session.declare_publisher(keys.control()).await.map_err(|e| anyhow!("{e}"))?;
        let me = Hello { run_id: id, role: Role::Emulator, param_hash: 0, params: vec![], running: false };
        served.push(Served { keys, byes, control: Control { publisher, inbox: ctl_rx, me, clock: sync.view() } });
        syncs.push(sync);
    }
    let names: Vec<String> = served.iter().map(|s| s.keys.run().to_string()).collect();
    tracing::info!("channel emulator waiting on teleop/{{{}}}/", names.join(","));
    // Every run starts on its own master's instant; learn them all.
    let timeout = cli.handshake_timeout.map(Duration::from_secs_f64);
    let mut handshakes = tokio::task::JoinSet::new();
    for (r, mut sv) in served.into_iter().enumerate() {
        let stop = stop.clone();
        handshakes.spawn(async move {
            let start = handshake::follow(&mut sv.control, false, timeout, &stop).await;
            (r, sv, start)
        });
    }
    let mut served: Vec<Option<(Served, common::wire::Start)>> = (0..names.len()).map(|_| None).collect();
    while let Some(joined) = handshakes.join_next().await {
        let (r, sv, start) = joined?;
        let start = start.map_err(|e| anyhow!("run {}: {e}", names[r]))?;
        tracing::info!(
            "run {} starts: {} s of {} ms steps (the master's)",
            names[r],
            start.duration_s(),
            start.step_ns as f64 * 1e-6
        );
        lanes[2 * r].lane.start = start.start_unix_ns;
        lanes[2 * r + 1].lane.start = start.start_unix_ns;
        served[r] = Some((sv, start));
    }
    let served: Vec<(Served, common::wire::Start)> = served.into_iter().flatten().collect();
    for sync in &syncs {
        sync.set_running();
    }
    // After the last run's end (as its master announced it) plus the longest delay,
    // nothing more can come (local clock).
    let tail_ns = ((scenario.delay_bound_s + 5.0) * 1e9) as i64;
    let end_unix = served
        .iter()
        .map(|(sv, s)| s.end_unix_ns() + sv.control.clock.estimate().map_or(0, |e| e.offset_ns))
        .max()
        .unwrap_or_else(|| clock.now_ns())
        + tail_ns;
    let mut wall = runtime::clock::WallSteps::new(&cli.clock.wall_steps);
    let byes: Vec<Arc<std::sync::atomic::AtomicU32>> = served.iter().map(|(s, _)| s.byes.clone()).collect();

    let lanes = tokio::task::spawn_blocking(move || {
        runtime::clock::precise_timers();
        let spin_ns = 150_000;
        loop {
            for lane in lanes.iter_mut() {
                lane.clock.update();
            }
            let now = clock.now_ns();
            if let Some(lane) = lanes.first() {
                wall.poll(lane.clock.to_reference(now) - lane.lane.start);
            }
            let next = lanes
                .iter()
                .filter_map(|l| l.lane.line.next_release_ns().map(|r| l.clock.to_local(l.lane.start + r)))
                .min();
            let wait = next.map_or(10_000_000, |n| (n - now).clamp(0, 10_000_000));
            let item = if wait > spin_ns {
                rx.recv_timeout(Duration::from_nanos((wait - spin_ns) as u64)).ok()
            } else {
                rx.try_recv().ok()
            };
            if let Some((i, bytes)) = item {
                lanes[i].lane.receive(bytes);
            }
            let now = clock.now_ns();
            for Outlet { lane, clock: run_clock, publisher } in lanes.iter_mut() {
                while let Some((release, bytes)) = lane.line.pop_due(run_clock.to_reference(now) - lane.start) {
                    let _ = publisher.put(bytes).wait();
                    lane.stats.forwarded += 1;
                    lane.stats.errors.add(run_clock.now_ns() - (lane.start + release));
                }
            }
            let drained = lanes.iter().all(|l| l.lane.line.is_empty());
            let all_done = byes.iter().all(|b| b.load(Ordering::Relaxed) >= 2);
            if stop.load(Ordering::Relaxed) || (drained && all_done) || now > end_unix {
                break lanes;
            }
        }
    })
    .await?;

    // Per direction over all runs at the top, and per run when there are several.
    let mut report = serde_json::Map::new();
    let mut per_run = serde_json::Map::new();
    let mut all: [DirectionStats; 2] = Default::default();
    for (l, outlet) in lanes.into_iter().enumerate() {
        let (r, d) = (l / 2, l % 2);
        let mut stats = outlet.lane.stats;
        all[d].absorb(&stats);
        stats.finish();
        if names.len() > 1 {
            let entry = per_run.entry(names[r].clone()).or_insert_with(|| serde_json::json!({}));
            entry[["m2s", "s2m"][d]] = serde_json::to_value(&stats)?;
        }
    }
    for (d, mut stats) in all.into_iter().enumerate() {
        stats.finish();
        let dir = ["m2s", "s2m"][d];
        tracing::info!(
            "{dir}: forwarded {} of {} (lost {}), release error p50 {:.1} us, p99 {:.1} us",
            stats.forwarded,
            stats.received,
            stats.lost,
            stats.release_err_p50_s * 1e6,
            stats.release_err_p99_s * 1e6
        );
        report.insert(dir.into(), serde_json::to_value(&stats)?);
    }
    if names.len() > 1 {
        report.insert("runs".into(), serde_json::Value::Object(per_run));
    }
    // Each run's final clock offset estimate: this clock minus that run's master's.
    let mut clocks = serde_json::Map::new();
    for (name, sync) in names.iter().zip(&syncs) {
        let (view, est) = (sync.view(), sync.view().estimate());
        let s = |ns: Option<i64>| ns.map_or(f64::NAN, |n| n as f64 * 1e-9);
        clocks.insert(
            name.clone(),
            serde_json::json!({
                "offset_s": s(est.map(|e| e.offset_ns)),
                "err_s": s(est.map(|e| e.err_ns)),
                "exchanges": view.exchanges(),
            }),
        );
    }
    report.insert("clock".into(), serde_json::Value::Object(clocks));
    report.insert("cpu_s".into(), serde_json::json!(runtime::cpu_seconds()));
    std::fs::write(out.join("emulator.json"), serde_json::to_string_pretty(&report)? + "\n")
        .context("cannot write emulator.json")?;
    drop(subs);
    drop(served);
    drop(syncs);
    session.close().await.map_err(|e| anyhow!("{e}"))?;
    Ok(())
}
