//! `channel-emulator`: subscribes to both directions of a run, holds each sample until
//! its release time (`common::delay::ChannelDelay::release_ns`: the direction's profile
//! read at the arrival or the departure time as the scenario's `[delay] convention`
//! says, jitter on top), loses some (Bernoulli or Gilbert-Elliott, seeded; every sample stamped in
//! a blackout window), and republishes the bytes unchanged. It measures its own release
//! error (actual minus scheduled) and writes it to `emulator.json`. The scheduling logic
//! is `common::channel`. Its clock follows each run's master (`runtime::clocksync`):
//! stamps and release times are on the master's clock.

use anyhow::{anyhow, Context};
use clap::Parser;
use common::channel::{DelayLine, Loss, LossProcess};
use common::delay::ChannelDelay;
use common::scenario::{DelaySpec, Scenario, ScenarioSpec};
use common::wire::{decode, Hello, Message, Role};
use runtime::clock::{ClockArgs, LocalClock};
use runtime::clocksync::{ClockSync, DisciplinedClock};
use runtime::handshake::{self, Control};
use runtime::keys::{Direction, Keys};
use runtime::net::ZenohArgs;
use runtime::program::Failure;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

#[derive(Debug, Parser)]
#[command(version, about = "Injects delay, jitter and loss between master and slave (see the README)")]
struct Cli {
    /// The scenario file: its [delay] m2s and s2m profiles are injected.
    scenario: PathBuf,
    /// The run's name (as given to master and slave); repeat to serve several runs.
    #[arg(long, default_value = "default")]
    run: Vec<String>,
    /// Master-to-slave profile instead of the scenario's, as a TOML inline table,
    /// e.g. '{ kind = "constant", delay_s = 0.1 }'.
    #[arg(long, value_name = "PROFILE")]
    m2s: Option<String>,
    /// Slave-to-master profile instead of the scenario's.
    #[arg(long, value_name = "PROFILE")]
    s2m: Option<String>,
    /// Bernoulli loss probability master-to-slave.
    #[arg(long, default_value_t = 0.0)]
    loss_m2s: f64,
    /// Bernoulli loss probability slave-to-master.
    #[arg(long, default_value_t = 0.0)]
    loss_s2m: f64,
    /// Gilbert-Elliott loss master-to-slave: p_good_to_bad,p_bad_to_good,loss_good,loss_bad.
    #[arg(long, value_name = "P,P,P,P")]
    gilbert_m2s: Option<String>,
    /// Gilbert-Elliott loss slave-to-master.
    #[arg(long, value_name = "P,P,P,P")]
    gilbert_s2m: Option<String>,
    /// Seed of the loss processes.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Drop every master-to-slave sample stamped in FROM:TO (seconds of run time), a
    /// blackout of that direction, e.g. 4:7 (repeatable).
    #[arg(long, value_name = "FROM:TO")]
    blackout_m2s: Vec<String>,
    /// Drop every slave-to-master sample stamped in FROM:TO (repeatable).
    #[arg(long, value_name = "FROM:TO")]
    blackout_s2m: Vec<String>,
    /// Never release a sample before one that came in earlier (per direction).
    #[arg(long)]
    preserve_order: bool,
    /// Folder for emulator.json (default: runs/<run>/emulator).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seconds to wait for a master to start the run (default: as long as it takes).
    #[arg(long)]
    handshake_timeout: Option<f64>,
    #[command(flatten)]
    clock: ClockArgs,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn probability(flag: &str, p: f64) -> anyhow::Result<f64> {
    if (0.0..=1.0).contains(&p) {
        Ok(p)
    } else {
        Err(anyhow!("--{flag}: a probability must be in [0, 1], got {p}"))
    }
}

fn loss(flag: &str, p: f64, gilbert: &Option<String>) -> anyhow::Result<Loss> {
    if let Some(spec) = gilbert {
        let v: Vec<f64> = spec
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| anyhow!("--gilbert-{flag}: expected four numbers, got `{spec}`"))?;
        if v.len() != 4 {
            return Err(anyhow!("--gilbert-{flag}: expected p_gb,p_bg,loss_good,loss_bad, got `{spec}`"));
        }
        for &x in &v {
            probability(&format!("gilbert-{flag}"), x)?;
        }
        return Ok(Loss::GilbertElliott { p_gb: v[0], p_bg: v[1], loss_good: v[2], loss_bad: v[3] });
    }
    let p = probability(&format!("loss-{flag}"), p)?;
    Ok(if p > 0.0 { Loss::Bernoulli { p } } else { Loss::None })
}

/// The blackout windows of a direction, in ns of run time.
fn blackouts(flag: &str, specs: &[String]) -> anyhow::Result<Vec<(i64, i64)>> {
    specs
        .iter()
        .map(|spec| {
            let bad = || anyhow!("--blackout-{flag}: expected FROM:TO in seconds with 0 <= FROM < TO, got `{spec}`");
            let (a, b) = spec.split_once(':').ok_or_else(bad)?;
            let (a, b): (f64, f64) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
            if !(a.is_finite() && b.is_finite() && 0.0 <= a && a < b) {
                return Err(bad());
            }
            Ok(((a * 1e9).round() as i64, (b * 1e9).round() as i64))
        })
        .collect()
}

/// The scenario's profile for a direction, or the flag's TOML table validated the same way.
fn profile(scenario: &Scenario, flag: &str, spec: &Option<String>) -> anyhow::Result<ChannelDelay> {
    let Some(text) = spec else {
        return Ok(if flag == "m2s" { scenario.delay_m2s.clone() } else { scenario.delay_s2m.clone() });
    };
    let parsed: DelaySpec = toml::from_str(&format!("p = {text}"))
        .map_err(|e| anyhow!("--{flag}: {}", e.message().replace('\n', " ")))
        .and_then(|t: toml::Table| {
            t["p"].clone().try_into().map_err(|e: toml::de::Error| anyhow!("--{flag}: {}", e.message()))
        })?;
    let mut spec = ScenarioSpec { delay: scenario.spec.delay.clone(), ..scenario.spec.clone() };
    if flag == "m2s" {
        spec.delay.m2s = parsed;
    } else {
        spec.delay.s2m = parsed;
    }
    let s = Scenario::from_spec(spec, &format!("--{flag}"), Path::new("."), "flag").map_err(|e| anyhow!("{e}"))?;
    Ok(if flag == "m2s" { s.delay_m2s } else { s.delay_s2m })
}

#[derive(Debug, Default, Serialize)]
struct DirectionStats {
    received: u64,
    undecodable: u64,
    other_run: u64,
    lost: u64,
    blacked_out: u64,
    forwarded: u64,
    release_err_p50_s: f64,
    release_err_p99_s: f64,
    release_err_max_s: f64,
    /// Release errors in a histogram (`runtime::health::Lateness`): constant memory.
    #[serde(skip)]
    errors: runtime::health::Lateness,
}

impl DirectionStats {
    fn absorb(&mut self, o: &DirectionStats) {
        self.received += o.received;
        self.undecodable += o.undecodable;
        self.other_run += o.other_run;
        self.lost += o.lost;
        self.blacked_out += o.blacked_out;
        self.forwarded += o.forwarded;
        self.errors.merge(&o.errors);
    }

    fn finish(&mut self) {
        self.release_err_p50_s = self.errors.quantile_s(0.5);
        self.release_err_p99_s = self.errors.quantile_s(0.99);
        self.release_err_max_s = self.errors.max_s();
    }
}

struct Lane {
    id: u64,
    /// The run's start, on its master's clock ...
    start: i64,
    /// ... and this process's clock converted to that master's.
    clock: DisciplinedClock,
    line: DelayLine<Vec<u8>>,
    loss: LossProcess,
    dark: Vec<(i64, i64)>,
    publisher: zenoh::pubsub::Publisher<'static>,
    stats: DirectionStats,
}

/// Everything checked before the network is touched: errors here are bad input.
struct Plan {
    cli: Cli,
    scenario: Scenario,
    profiles: [ChannelDelay; 2],
    losses: [Loss; 2],
    dark: [Vec<(i64, i64)>; 2],
    runs: Vec<Keys>,
    out: PathBuf,
    clock: LocalClock,
}

fn plan(cli: Cli) -> anyhow::Result<Plan> {
    let scenario = Scenario::load(&cli.scenario).map_err(|e| anyhow!("{e}"))?;
    let profiles = [profile(&scenario, "m2s", &cli.m2s)?, profile(&scenario, "s2m", &cli.s2m)?];
    let losses = [loss("m2s", cli.loss_m2s, &cli.gilbert_m2s)?, loss("s2m", cli.loss_s2m, &cli.gilbert_s2m)?];
    let dark = [blackouts("m2s", &cli.blackout_m2s)?, blackouts("s2m", &cli.blackout_s2m)?];
    let runs: Vec<Keys> = cli.run.iter().map(|r| Keys::new(r)).collect::<anyhow::Result<_>>()?;
    let out = cli.out.clone().unwrap_or_else(|| Path::new("runs").join(&cli.run[0]).join("emulator"));
    let clock = cli.clock.clock()?;
    if let Some(t) = cli.handshake_timeout.filter(|t| !(t.is_finite() && *t > 0.0)) {
        return Err(anyhow!("--handshake-timeout: must be a positive number of seconds, got {t}"));
    }
    Ok(Plan { cli, scenario, profiles, losses, dark, runs, out, clock })
}

/// One run the emulator serves: its keys, its control channel, the byes seen.
struct Served {
    keys: Keys,
    byes: Arc<std::sync::atomic::AtomicU32>,
    control: Control,
}

async fn run(plan: Plan, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    let Plan { cli, scenario, profiles, losses, dark, runs, out, clock } = plan;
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
            lanes.push(Lane {
                id,
                start: 0,
                clock: sync.view().disciplined(),
                line: DelayLine::new(profiles[d].clone(), cli.preserve_order),
                loss: LossProcess::new(losses[d].clone(), cli.seed.wrapping_add(lane as u64)),
                dark: dark[d].clone(),
                publisher,
                stats: DirectionStats::default(),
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
        lanes[2 * r].start = start.start_unix_ns;
        lanes[2 * r + 1].start = start.start_unix_ns;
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
                wall.poll(lane.clock.to_reference(now) - lane.start);
            }
            let next =
                lanes.iter().filter_map(|l| l.line.next_release_ns().map(|r| l.clock.to_local(l.start + r))).min();
            let wait = next.map_or(10_000_000, |n| (n - now).clamp(0, 10_000_000));
            let item = if wait > spin_ns {
                rx.recv_timeout(Duration::from_nanos((wait - spin_ns) as u64)).ok()
            } else {
                rx.try_recv().ok()
            };
            if let Some((i, bytes)) = item {
                let lane = &mut lanes[i];
                lane.stats.received += 1;
                match decode(&bytes) {
                    Ok(Message::Master(s)) | Ok(Message::Slave(s)) if s.run_id == lane.id => {
                        if lane.dark.iter().any(|&(a, b)| (a..b).contains(&s.stamp_ns)) {
                            lane.stats.blacked_out += 1;
                        } else if lane.loss.lose() {
                            lane.stats.lost += 1;
                        } else {
                            lane.line.push(s.stamp_ns, bytes);
                        }
                    }
                    Ok(_) => lane.stats.other_run += 1,
                    Err(_) => lane.stats.undecodable += 1,
                }
            }
            let now = clock.now_ns();
            for lane in lanes.iter_mut() {
                while let Some((release, bytes)) = lane.line.pop_due(lane.clock.to_reference(now) - lane.start) {
                    let _ = lane.publisher.put(bytes).wait();
                    lane.stats.forwarded += 1;
                    lane.stats.errors.add(lane.clock.now_ns() - (lane.start + release));
                }
            }
            let drained = lanes.iter().all(|l| l.line.is_empty());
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
    for (l, lane) in lanes.into_iter().enumerate() {
        let (r, d) = (l / 2, l % 2);
        let mut stats = lane.stats;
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

fn main() -> ExitCode {
    runtime::program::main(runtime::program::LogTargets::Shown, |cli: Cli| {
        let plan = plan(cli).map_err(Failure::Input)?;
        runtime::program::block_on(|stop| async move { run(plan, stop).await.map_err(Failure::Run) })
    })
}
