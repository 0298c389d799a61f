//! The emulator's Zenoh shell: it opens the session, serves every run (clock sync, the
//! run's handshake, one [`Lane`] per direction), moves bytes between the keys and the
//! lanes, publishes each sample at its release, and writes `emulator.json`.

use crate::args::Plan;
use crate::lane::{Lane, Packet};
use crate::summary::DirectionStats;
use anyhow::{anyhow, Context};
use common::channel::{DelayLine, Loss, LossProcess};
use common::delay::ChannelDelay;
use common::output::{Record, ReleaseRow};
use common::wire::{decode, Hello, Message, Role, Start};
use runtime::clock::LocalClock;
use runtime::clocksync::{ClockSync, ClockView, DisciplinedClock};
use runtime::handshake::{self, Control};
use runtime::keys::{Direction, Keys};
use runtime::presence::{Identity, Presence};
use runtime::record::Recorder;
use runtime::report::{ClockEstimate, EmulatorSummary};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::pubsub::Subscriber;
use zenoh::Wait;

/// A lane with its IO: this process's clock converted to the run's master's, and the
/// publisher on the receiving side's key. The direction's subscriber and the release
/// thread share it: the subscriber takes each message in and publishes at once what is
/// already due (the fast path), the release thread publishes the rest at their release.
struct Outlet {
    lane: Lane,
    clock: DisciplinedClock,
    publisher: zenoh::pubsub::Publisher<'static>,
    /// Messages that came before the run's start was known, taken in when it is.
    early: Vec<Packet>,
    started: bool,
    /// Where each release is recorded (the run's `releases.csv`, shared by its lanes),
    /// with the run's name and this lane's direction.
    releases: Releases,
    run: String,
    direction: &'static str,
}

impl Outlet {
    /// Publishes every sample due by now (on `local`), each release error recorded.
    fn release(&mut self, local: LocalClock) -> usize {
        self.clock.update();
        let now = self.clock.to_reference(local.now_ns()) - self.lane.start;
        let Outlet { lane, clock, publisher, releases, run, direction, .. } = self;
        let start = lane.start;
        lane.release_due(now, |release, Packet { payload, attachment }| {
            // The lane queued only its direction's samples: they decode.
            let (seq, stamp_ns) = match decode(&payload) {
                Ok(Message::Master(s) | Message::Slave(s)) => (s.seq, s.stamp_ns),
                _ => (0, 0),
            };
            let _ = publisher.put(payload).attachment(attachment).wait();
            let error_ns = clock.now_ns() - (start + release);
            let t_s = (release + error_ns) as f64 * 1e-9;
            let row = ReleaseRow {
                t_s,
                run: run.clone(),
                direction: direction.to_string(),
                seq,
                stamp_ns,
                release_ns: release,
                error_ns,
            };
            if let Some(r) = releases.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
                r.row(row.line());
            }
            error_ns
        })
    }

    /// The subscriber's part: takes one message in and publishes what is due; whether
    /// something is left for the release thread.
    fn take(&mut self, packet: Packet, local: LocalClock) -> bool {
        if !self.started {
            self.early.push(packet);
            return false;
        }
        self.lane.receive(packet);
        self.release(local);
        !self.lane.line.is_empty()
    }

    /// The run starts at `start_ns` (its master's clock): what came early is taken in.
    fn begin(&mut self, start_ns: i64, local: LocalClock) {
        self.lane.start = start_ns;
        self.started = true;
        for packet in std::mem::take(&mut self.early) {
            self.lane.receive(packet);
        }
        self.release(local);
    }
}

/// The run's `releases.csv`, taken out and finished at the end (a subscriber's callback
/// that outlives the run finds it gone).
type Releases = Arc<Mutex<Option<Recorder>>>;

/// An outlet, locked (a panic elsewhere leaves its counts readable).
fn lock(o: &Mutex<Outlet>) -> std::sync::MutexGuard<'_, Outlet> {
    o.lock().unwrap_or_else(|e| e.into_inner())
}

/// One run the emulator serves: its keys, its control channel, the byes seen, and its
/// presence in the run (`teleop ls`).
struct Served {
    keys: Keys,
    byes: Arc<AtomicU32>,
    control: Control,
    presence: Presence,
}

/// The channel of each direction, from the plan: lane `2 r + d` draws its losses from
/// `seed + 2 r + d`.
struct Channels {
    profiles: [ChannelDelay; 2],
    losses: [Loss; 2],
    dark: [Vec<(i64, i64)>; 2],
    seed: u64,
    preserve_order: bool,
}

/// Serves every run of `plan` until each has ended (or `stop`), then writes
/// `emulator.json`: create the folder, open the session, declare every run's keys,
/// handshake with every run, release, report, undeclare, close.
pub async fn run(plan: Plan, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    let Plan { cli, scenario, profiles, losses, dark, seed, runs, out, clock, realtime, auth } = plan;
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let session = cli.zenoh.open().await?;
    let channels = Channels { profiles, losses, dark, seed, preserve_order: cli.preserve_order };
    // A subscriber wakes the release thread when it leaves a sample waiting.
    let (wake, woken) = std::sync::mpsc::channel::<()>();
    // One releases.csv for every run (each row names its run).
    let releases: Releases =
        Arc::new(Mutex::new(Some(Recorder::create(&out.join("releases.csv"), ReleaseRow::columns())?)));
    let Declared { subs, lanes, served, syncs } =
        declare(&session, runs, &channels, (clock, &auth), &releases, &wake).await?;
    let names: Vec<String> = served.iter().map(|s| s.keys.run().to_string()).collect();
    tracing::info!("channel emulator waiting on teleop/{{{}}}/", names.join(","));
    let timeout = cli.handshake_timeout.map(Duration::from_secs_f64);
    let served = handshake_all(served, &names, &lanes, timeout, clock, &stop).await?;
    for sync in &syncs {
        sync.set_running();
    }
    let release = Release {
        end_unix_ns: last_instant(&served, scenario.delay_bound_s, clock),
        wall: runtime::clock::WallSteps::new(&cli.clock.wall_steps),
        byes: served.iter().map(|(s, _)| s.byes.clone()).collect(),
        lanes,
        woken,
        clock,
        realtime,
        stop,
    };
    let lanes = tokio::task::spawn_blocking(move || release.run()).await?;
    for (sv, _) in &served {
        sv.presence.ending();
    }
    // The subscribers go first: nothing is counted after the figures are read.
    drop(subs);
    let mut report = summarise(&lanes, &names);
    add_clock_estimates(&mut report, &names, &syncs);
    report.ignored_unauthenticated = auth.refused();
    finish_releases(&releases);
    report.cpu_s = runtime::cpu_seconds();
    std::fs::write(out.join("emulator.json"), serde_json::to_string_pretty(&report)? + "\n")
        .context("cannot write emulator.json")?;
    drop(served);
    drop(syncs);
    // emulator.json is written: a close that times out costs nothing of the run.
    if let Err(e) = session.close().await {
        tracing::warn!("closing the session: {e} (emulator.json is complete)");
    }
    Ok(())
}

/// Everything [`declare`] set up, in run order.
struct Declared {
    /// Every direction's subscriber and every run's control subscriber.
    subs: Vec<Subscriber<()>>,
    /// Lane `2 r + d` carries direction `d` of run `r`.
    lanes: Vec<Arc<Mutex<Outlet>>>,
    served: Vec<Served>,
    syncs: Vec<ClockSync>,
}

/// Declares every run's keys, run by run: its clock synchronisation, then per direction
/// the publisher on the receiving side's key and the subscriber on the sending side's,
/// then its control key; everything under `auth`'s key, if any.
async fn declare(
    session: &zenoh::Session,
    runs: Vec<Keys>,
    channels: &Channels,
    (clock, auth): (LocalClock, &runtime::auth::Auth),
    releases: &Releases,
    wake: &Sender<()>,
) -> anyhow::Result<Declared> {
    let mut declared = Declared { subs: Vec::new(), lanes: Vec::new(), served: Vec::new(), syncs: Vec::new() };
    for (r, keys) in runs.into_iter().enumerate() {
        let id = runtime::side::run_id(keys.run());
        let sync = ClockSync::start(session, &keys, id, Role::Emulator, clock, auth).await?;
        for (d, dir) in [Direction::M2s, Direction::S2m].into_iter().enumerate() {
            let lane = 2 * r + d;
            let outlet = Arc::new(Mutex::new(Outlet {
                lane: Lane::new(
                    id,
                    dir,
                    DelayLine::new(channels.profiles[d].clone(), channels.preserve_order),
                    LossProcess::new(channels.losses[d].clone(), channels.seed.wrapping_add(lane as u64)),
                    channels.dark[d].clone(),
                )
                .sealed(auth.seal(&keys.sample_scope(dir))),
                clock: sync.view().disciplined(),
                publisher: runtime::net::real_time_publisher(session, keys.rx(dir)).await?,
                early: Vec::new(),
                started: false,
                releases: releases.clone(),
                run: keys.run().to_string(),
                direction: dir.name(),
            }));
            let (o, wake) = (outlet.clone(), wake.clone());
            declared.subs.push(
                session
                    .declare_subscriber(keys.tx(dir))
                    .callback(move |s| {
                        let attachment = s.attachment().map(|a| a.to_bytes().into_owned());
                        let packet = Packet { payload: s.payload().to_bytes().into_owned(), attachment };
                        if lock(&o).take(packet, clock) {
                            let _ = wake.send(());
                        }
                    })
                    .await
                    .map_err(|e| anyhow!("cannot subscribe to {}: {e}", keys.tx(dir)))?,
            );
            declared.lanes.push(outlet);
        }
        let (sub, served) = declare_control(session, keys, id, sync.view(), auth).await?;
        declared.subs.push(sub);
        declared.served.push(served);
        declared.syncs.push(sync);
    }
    Ok(declared)
}

/// Declares run `id`'s control key (a subscriber that counts its byes and queues every
/// message for the handshake, those with a valid code under a key, and the emulator's
/// publisher), then its presence.
async fn declare_control(
    session: &zenoh::Session,
    keys: Keys,
    id: u64,
    clock: ClockView,
    auth: &runtime::auth::Auth,
) -> anyhow::Result<(Subscriber<()>, Served)> {
    let (ctl_tx, ctl_rx) = tokio::sync::mpsc::unbounded_channel();
    let byes = Arc::new(AtomicU32::new(0));
    let byes_cb = byes.clone();
    let (seal, auth) = (auth.seal(&keys.control()), auth.clone());
    let seal_cb = seal.clone();
    let sub = session
        .declare_subscriber(keys.control())
        .callback(move |s| {
            if !auth.admits(&seal_cb, &s) {
                return;
            }
            if let Ok(m) = decode(&s.payload().to_bytes()) {
                if matches!(m, Message::Bye { run_id, .. } if run_id == id) {
                    byes_cb.fetch_add(1, Ordering::Relaxed);
                }
                let _ = ctl_tx.send(m);
            }
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to the control key: {e}"))?;
    let publisher = session.declare_publisher(keys.control()).await.map_err(|e| anyhow!("{e}"))?;
    let me = Hello { run_id: id, role: Role::Emulator, param_hash: 0, params: vec![], running: false };
    let presence = Presence::declare(session, &keys, Identity::emulator(), Some(clock.clone()))?;
    Ok((sub, Served { keys, byes, control: Control { publisher, inbox: ctl_rx, me, clock, seal }, presence }))
}

/// Follows every run's handshake at once (every run starts on its own master's
/// instant) and starts its two lanes as its start comes; returns the runs in their
/// order with their starts, or the first run whose handshake failed.
async fn handshake_all(
    served: Vec<Served>,
    names: &[String],
    lanes: &[Arc<Mutex<Outlet>>],
    timeout: Option<Duration>,
    clock: LocalClock,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<Vec<(Served, Start)>> {
    let mut handshakes = tokio::task::JoinSet::new();
    for (r, mut sv) in served.into_iter().enumerate() {
        let stop = stop.clone();
        handshakes.spawn(async move {
            let start = handshake::follow(&mut sv.control, false, timeout, &stop).await;
            (r, sv, start)
        });
    }
    let mut served: Vec<Option<(Served, Start)>> = (0..names.len()).map(|_| None).collect();
    while let Some(joined) = handshakes.join_next().await {
        let (r, sv, start) = joined?;
        let start = start.map_err(|e| anyhow!("run {}: {e}", names[r]))?;
        tracing::info!(
            "run {} starts: {} s of {} ms steps (the master's)",
            names[r],
            start.duration_s(),
            start.step_ns as f64 * 1e-6
        );
        lock(&lanes[2 * r]).begin(start.start_unix_ns, clock);
        lock(&lanes[2 * r + 1]).begin(start.start_unix_ns, clock);
        sv.presence.started(&start);
        served[r] = Some((sv, start));
    }
    Ok(served.into_iter().flatten().collect())
}

/// The instant (local clock) after which nothing more can come: the last run's end, as
/// its master announced it, plus the longest delay and a margin.
fn last_instant(served: &[(Served, Start)], delay_bound_s: f64, clock: LocalClock) -> i64 {
    let tail_ns = ((delay_bound_s + 5.0) * 1e9) as i64;
    served
        .iter()
        .map(|(sv, s)| s.end_unix_ns() + sv.control.clock.estimate().map_or(0, |e| e.offset_ns))
        .max()
        .unwrap_or_else(|| clock.now_ns())
        + tail_ns
}

/// The release thread's work: it publishes every lane's samples at their release until
/// every run has said goodbye twice and its lanes are drained, the last instant has
/// passed, or `stop` is set.
struct Release {
    lanes: Vec<Arc<Mutex<Outlet>>>,
    /// Woken by a subscriber that left a sample waiting.
    woken: Receiver<()>,
    wall: runtime::clock::WallSteps,
    byes: Vec<Arc<AtomicU32>>,
    /// The last instant, on the local clock (see [`last_instant`]).
    end_unix_ns: i64,
    clock: LocalClock,
    realtime: Option<runtime::rt::RealTime>,
    stop: Arc<AtomicBool>,
}

impl Release {
    /// Runs to the end (on a thread that may block) and hands the lanes back.
    fn run(mut self) -> Vec<Arc<Mutex<Outlet>>> {
        runtime::clock::precise_timers();
        // Checked by `plan` at start-up; the guard hands the pool thread back under the
        // normal policy.
        let _rt = self.realtime.take().map(|r| r.enter().map_err(|e| tracing::error!("{e}")));
        let spin_ns = 150_000;
        loop {
            let now = self.clock.now_ns();
            let next = self.next_release(now);
            let wait = next.map_or(10_000_000, |n: i64| (n - now).clamp(0, 10_000_000));
            if wait > spin_ns {
                let _ = self.woken.recv_timeout(Duration::from_nanos((wait - spin_ns) as u64));
            }
            while self.woken.try_recv().is_ok() {}
            let mut drained = true;
            for outlet in &self.lanes {
                let mut o = lock(outlet);
                o.release(self.clock);
                drained &= o.lane.line.is_empty();
            }
            let all_done = self.byes.iter().all(|b| b.load(Ordering::Relaxed) >= 2);
            if self.stop.load(Ordering::Relaxed) || (drained && all_done) || self.clock.now_ns() > self.end_unix_ns {
                return self.lanes;
            }
        }
    }

    /// The earliest release of any lane (local clock), after bringing every lane's clock
    /// up to date and applying the wall-clock steps due on the first lane's time.
    fn next_release(&mut self, now: i64) -> Option<i64> {
        let mut next = None;
        for (l, outlet) in self.lanes.iter().enumerate() {
            let mut o = lock(outlet);
            o.clock.update();
            if l == 0 {
                self.wall.poll(o.clock.to_reference(now) - o.lane.start);
            }
            let release = o.lane.line.next_release_ns().map(|r| o.clock.to_local(o.lane.start + r));
            next = match (next, release) {
                (Some(a), Some(b)) => Some(std::cmp::min(a, b)),
                (a, b) => a.or(b),
            };
        }
        next
    }
}

/// The figures of `emulator.json`: per direction over all runs at the top (each said
/// in one line), and per run when there are several.
fn summarise(lanes: &[Arc<Mutex<Outlet>>], names: &[String]) -> EmulatorSummary {
    let mut report = EmulatorSummary::default();
    let mut all: [DirectionStats; 2] = Default::default();
    for (l, outlet) in lanes.iter().enumerate() {
        let (r, d) = (l / 2, l % 2);
        let stats = &lock(outlet).lane.stats;
        all[d].absorb(stats);
        if names.len() > 1 {
            let run = report.runs.entry(names[r].clone()).or_default();
            *[&mut run.m2s, &mut run.s2m][d] = stats.finish();
        }
    }
    for (d, stats) in all.iter().enumerate() {
        let stats = stats.finish();
        tracing::info!(
            "{}: forwarded {} of {} (lost {}), release error p50 {:.1} us, p99 {:.1} us",
            ["m2s", "s2m"][d],
            stats.forwarded,
            stats.received,
            stats.lost,
            stats.release_err_p50_s * 1e6,
            stats.release_err_p99_s * 1e6
        );
        *[&mut report.m2s, &mut report.s2m][d] = stats;
    }
    report
}

/// Adds each run's final clock offset estimate: this clock minus that run's master's.
fn add_clock_estimates(report: &mut EmulatorSummary, names: &[String], syncs: &[ClockSync]) {
    for (name, sync) in names.iter().zip(syncs) {
        let (view, est) = (sync.view(), sync.view().estimate());
        let s = |ns: Option<i64>| ns.map_or(f64::NAN, |n| n as f64 * 1e-9);
        let estimate = ClockEstimate {
            offset_s: s(est.map(|e| e.offset_ns)),
            err_s: s(est.map(|e| e.err_ns)),
            exchanges: view.exchanges(),
        };
        report.clock.insert(name.clone(), estimate);
    }
}

/// Takes releases.csv out (a late callback finds it gone), finishes it and says what it
/// lost, if anything.
fn finish_releases(releases: &Releases) {
    let taken = releases.lock().unwrap_or_else(|e| e.into_inner()).take();
    if let Some(stats) = taken.map(Recorder::finish) {
        if stats.rows_lost > 0 || stats.error.is_some() {
            let (written, lost) = (stats.rows_written, stats.rows_lost);
            tracing::error!("releases.csv: {written} rows written, {lost} lost ({})", stats.error.unwrap_or_default());
        }
    }
}
