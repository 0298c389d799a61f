//! One side of a networked run, master or slave, with the unchanged node of `common`:
//! validate the scenario, open the session, declare the keys, handshake, step at the
//! scenario's rate on absolute deadlines, close. Everything received goes to the inbox
//! file and everything stepped to the trace file, as it happens.
//!
//! A side started again with the same run while its peer is still running (after a
//! crash) rejoins: it learns the start instant from the peer, continues its own trace
//! and inbox after their last complete line, resumes its plant at rest at the last
//! recorded position, and stays in safe mode until the master has re-aligned the
//! predictor copies (`common::align`).

use crate::clock::ClockArgs;
use crate::clocksync::ClockSync;
use crate::handshake::{self, Control, HandshakeError};
use crate::keys::{Direction, Keys};
pub use crate::meta::Meta;
use crate::meta::{reserve, write_reserved, Recording};
use crate::net::{real_time_publisher, ZenohArgs};
use crate::program::Failure;
use crate::record::tape::{self, Sink, Tape};
use crate::record::Recorder;
use crate::scenario_args::ScenarioArgs;
use anyhow::{anyhow, Context};
use common::output::{InboxRow, Record, SideRow};
use common::scenario::{fnv1a, Scenario};
use common::scheme::Scheme;
use common::wire::{decode, encode, Hello, Message, Role};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use stepper::{Inbound, LoopPlan, Stepper};
use zenoh::Wait;

pub mod plant;
pub mod ros2;
pub mod stepper;

/// The flags of `master` and `slave`.
#[derive(Debug, Clone, clap::Args)]
pub struct SideArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// The scheme to run: a registered scheme's name (an unknown one lists them).
    #[arg(long, default_value = "proposed")]
    pub scheme: Scheme,
    /// The run's name: its key space teleop/<run>/ and its identity in every sample.
    #[arg(long, default_value = "default")]
    pub run: String,
    /// Folder for trace.csv, inbox.csv, trace.mcap, meta.json (default: runs/<run>/<side>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No channel emulator: take the peer's samples straight from its publisher and
    /// measure the real network delay.
    #[arg(long)]
    pub direct: bool,
    /// Seconds to wait for the peers before giving up.
    #[arg(long, default_value_t = 30.0)]
    pub handshake_timeout: f64,
    /// Write every Nth step to trace.csv (and the first and last), for long sessions:
    /// N = 10 cuts the trace tenfold. The inbox stays complete (replay needs it).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub trace_every: u64,
    #[command(flatten)]
    pub clock: ClockArgs,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub rt: crate::rt::RtArgs,
}

/// The numeric identity of a run name.
pub fn run_id(run: &str) -> u64 {
    fnv1a([run.as_bytes()])
}

/// The shortest loop period the real-time sides accept: at 5 kHz this 2-core machine
/// already overruns about 1 % of the steps (BENCHMARKS.md); 10 kHz is the limit.
pub const MIN_STEP_NS: i64 = 100_000;

#[derive(Debug, Default)]
struct Counters {
    received: AtomicU64,
    undecodable: AtomicU64,
    other_run: AtomicU64,
    wrong_kind: AtomicU64,
}

/// Loads the scenario with the command line's overrides; errors are input errors.
pub fn load(args: &SideArgs) -> Result<Scenario, Failure> {
    let s = args.scenario.load()?;
    let step = s.step_ns as f64 * 1e-9;
    if s.step_ns < MIN_STEP_NS {
        return Err(Failure::Input(anyhow!(
            "step_s = {step} s is a {:.0} Hz loop; the real-time sides hold at most {:.0} Hz (step_s >= {} s)",
            1.0 / step,
            1e9 / MIN_STEP_NS as f64,
            MIN_STEP_NS as f64 * 1e-9
        )));
    }
    Ok(s)
}

/// Runs one side to the end of the scenario or until `stop` is set.
pub async fn run(role: Role, args: &SideArgs, stop: Arc<AtomicBool>) -> Result<Meta, Failure> {
    let master = role == Role::Master;
    let scenario = load(args)?;
    let realtime = args.rt.prepare().map_err(|e| Failure::Input(anyhow!(e)))?;
    let scheme = args.scheme;
    let keys = Keys::new(&args.run).map_err(Failure::Input)?;
    let id = run_id(&args.run);
    let clock = args.clock.clock().map_err(Failure::Input)?;
    let out = args.out.clone().unwrap_or_else(|| Path::new("runs").join(&args.run).join(role.name()));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::copy(&args.scenario.scenario, out.join("scenario.toml")).context("cannot copy the scenario")?;
    reserve(&out.join("meta.json"))?;

    let session = args.zenoh.open().await.map_err(Failure::Input)?;
    let (own, peer) = if master { (Direction::M2s, Direction::S2m) } else { (Direction::S2m, Direction::M2s) };
    let publisher = real_time_publisher(&session, keys.tx(own)).await?;

    // Samples from the peer: decoded in the callback, checked, queued with their
    // receive time for the loop.
    let counters = Arc::new(Counters::default());
    let (tx, rx) = std::sync::mpsc::channel::<Inbound>();
    let peer_key = if args.direct { keys.tx(peer) } else { keys.rx(peer) };
    let sample_sub = {
        let (tx, counters) = (tx.clone(), counters.clone());
        session
            .declare_subscriber(peer_key)
            .callback(move |sample| {
                let recv = clock.now_ns();
                let bytes = sample.payload().to_bytes();
                counters.received.fetch_add(1, Ordering::Relaxed);
                match decode(&bytes) {
                    Ok(Message::Slave(s)) | Ok(Message::Master(s)) if s.run_id != id => {
                        counters.other_run.fetch_add(1, Ordering::Relaxed);
                    }
                    Ok(Message::Slave(s)) if master => drop(tx.send(Inbound::Sample(recv, s))),
                    Ok(Message::Master(s)) if !master => drop(tx.send(Inbound::Sample(recv, s))),
                    Ok(_) => drop(counters.wrong_kind.fetch_add(1, Ordering::Relaxed)),
                    Err(_) => drop(counters.undecodable.fetch_add(1, Ordering::Relaxed)),
                }
            })
            .await
            .map_err(|e| anyhow!("cannot subscribe to the peer's samples: {e}"))?
    };
    let force_sub = if master && matches!(scenario.operator_force, common::signal::Signal::External) {
        let tx = tx.clone();
        let counters = counters.clone();
        Some(
            session
                .declare_subscriber(keys.operator_force())
                .callback(move |sample| match decode(&sample.payload().to_bytes()) {
                    Ok(Message::Force(f)) => drop(tx.send(Inbound::Force(clock.now_ns(), f))),
                    _ => drop(counters.undecodable.fetch_add(1, Ordering::Relaxed)),
                })
                .await
                .map_err(|e| anyhow!("cannot subscribe to the operator force: {e}"))?,
        )
    } else {
        None
    };

    let plant_kind = scenario.plant(master).kind;
    let mut plant = match (plant_kind, scenario.ros2()) {
        (common::plant::PlantKind::Simulated, _) => None,
        (common::plant::PlantKind::Ros2, Some(spec)) => Some(ros2::open(&session, &spec, id, clock, tx.clone()).await?),
        _ => Some(plant::PlantLink::open(&session, &keys, role.name(), id, clock, tx.clone()).await?),
    };

    let watch = if scenario.spec.ros2_watch.enabled {
        let params = scenario.models.params;
        Some(ros2::Watch::open(&session, role.name(), &scenario.spec.ros2_watch, params).await?)
    } else {
        None
    };

    let (ctl_tx, ctl_rx) = tokio::sync::mpsc::unbounded_channel();
    let control_sub = session
        .declare_subscriber(keys.control())
        .callback(move |sample| {
            if let Ok(m) = decode(&sample.payload().to_bytes()) {
                let _ = ctl_tx.send(m);
            }
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to the control key: {e}"))?;
    let control_pub = session
        .declare_publisher(keys.control())
        .await
        .map_err(|e| anyhow!("cannot declare the control publisher: {e}"))?;
    // Before the handshake, so that the followers know the offset when the start comes.
    let sync = ClockSync::start(&session, &keys, id, role, clock).await?;
    let mut ctl = Control {
        clock: sync.view(),
        publisher: control_pub,
        inbox: ctl_rx,
        me: Hello {
            run_id: id,
            role,
            param_hash: scenario.predictor_hash(scheme),
            params: scenario.predictor_fields(scheme),
            running: false,
        },
    };
    tracing::info!("{} waiting for its peers on teleop/{}/ ({} scheme)", role.name(), keys.run(), scheme.name());
    let timeout = Duration::try_from_secs_f64(args.handshake_timeout.max(0.1)).map_err(|_| {
        Failure::Input(anyhow!("--handshake-timeout: must be a number of seconds, got {}", args.handshake_timeout))
    })?;
    let own_length = (scenario.step_ns, scenario.steps());
    let handshake = if master {
        handshake::lead(&mut ctl, own_length, true, !args.direct, timeout, &stop).await
    } else {
        handshake::follow(&mut ctl, true, Some(timeout), &stop).await
    };
    let start = match handshake {
        Ok(s) => s,
        Err(e @ HandshakeError::Mismatch { .. }) => {
            // Let the peer see our Hello too before we leave, so both sides can name it.
            for _ in 0..5 {
                let _ = ctl.publisher.put(encode(&Message::Hello(ctl.me.clone()))).wait();
                tokio::time::sleep(Duration::from_millis(60)).await;
            }
            let _ = session.close().await;
            return Err(Failure::Input(anyhow!("{e}: refusing to start")));
        }
        Err(e) => {
            let _ = session.close().await;
            return Err(Failure::Run(anyhow!("{e}")));
        }
    };
    sync.set_running();
    // The master's length is the run's: a follower (or a master rejoining a running
    // slave) ends with it, and says so in one line if its own disagrees.
    let length_from = if start.step_ns == scenario.step_ns && start.last_step == scenario.steps() {
        if master {
            "own"
        } else {
            "master"
        }
    } else {
        let given = master || args.scenario.duration.is_some();
        if let Some(line) = handshake::check_length(given.then_some(own_length), &start) {
            tracing::warn!("{line}");
        } else {
            tracing::info!("the run lasts {} s (the master's)", start.duration_s());
        }
        "master"
    };
    let whole = start;
    let start = whole.start_unix_ns;
    let clock_view = sync.view();
    let rejoining = clock_view.reference_now_ns() > start;
    let est = clock_view.estimate().unwrap_or(crate::clocksync::Estimate::REFERENCE);
    tracing::info!(
        "{} {} at {} (in {:.0} ms); clock offset from the master's {:+.3} ms ± {:.3} ms",
        role.name(),
        if rejoining { "rejoins a run that started" } else { "starts" },
        start,
        (start - clock_view.reference_now_ns()) as f64 * 1e-6,
        est.offset_ns as f64 * 1e-6,
        est.err_ns as f64 * 1e-6
    );
    let setup = scenario.side_setup(scheme);
    let format = args.scenario.trace;
    let csv = |name: &str, columns: &[&str]| -> anyhow::Result<(Option<Recorder>, Option<String>)> {
        let path = out.join(name);
        Ok(match (format.csv(), rejoining) {
            (false, _) => (None, None),
            (true, true) => Recorder::append(&path, columns).map(|(r, last)| (Some(r), last))?,
            (true, false) => (Some(Recorder::create(&path, columns)?), None),
        })
    };
    let (trace, last) = csv("trace.csv", SideRow::columns())?;
    let (inbox, _) = csv("inbox.csv", InboxRow::columns())?;
    let resume_x = rejoining.then(|| {
        last_position(last.as_deref()).unwrap_or_else(|why| {
            tracing::warn!("{}: {why}: the plant resumes from the scenario's initial state", out.display());
            if master {
                setup.xm0
            } else {
                setup.xs0
            }
        })
    });
    let tape = if format.mcap() {
        let pairs = [("role", role.name()), ("scheme", scheme.name()), ("run", &args.run)];
        let mut pairs: Vec<(String, String)> = pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        pairs.extend([("start_unix_ns".into(), start.to_string()), ("step_ns".into(), whole.step_ns.to_string())]);
        let scenario_text = std::fs::read(out.join("scenario.toml")).unwrap_or_default();
        Some(Tape::create(&tape::path_in(&out, rejoining), role.name(), pairs, &scenario_text)?)
    } else {
        None
    };
    let feed = || tape.as_ref().map(|t| t.feed());
    let (trace, inbox) = (Sink { csv: trace, mcap: feed() }, Sink { csv: inbox, mcap: feed() });
    let done = Arc::new(tokio::sync::Notify::new());
    let answering = tokio::spawn(handshake::answer_during_run(ctl, whole, done.clone()));
    let step_ns = whole.step_ns;
    let steps = whole.last_step;
    let mut wall = crate::clock::WallSteps::new(&args.clock.wall_steps);
    let mut plan = LoopPlan {
        master,
        run_id: id,
        start_ns: start,
        step_ns,
        first_step: 0,
        last_step: steps,
        trace_every: args.trace_every as i64,
        limits: scenario.limits,
        horizon_ns: setup.horizon_ns,
        delay_bound_ns: setup.delay_bound_ns,
        external_plant: plant.is_some(),
    };
    let loop_stop = stop.clone();
    let mut clock_loop = clock_view.disciplined();
    // The loop runs on its own OS thread: no async runtime between it and its deadlines.
    let looped = std::thread::Builder::new()
        .name(format!("{}-loop", role.name()))
        .spawn(move || {
            crate::clock::precise_timers();
            // Checked by `prepare` at start-up; kept until the loop ends.
            let entered = realtime.and_then(|r| r.enter().map_err(|e| tracing::error!("{e}")).ok());
            if let Some(x) = resume_x {
                clock_loop.update();
                plan.first_step = stepper::rejoin_step(clock_loop.now_ns(), start, step_ns);
                tracing::warn!(
                    "{} rejoins the run at t = {:.3} s, its plant at rest at x = {x:.6}; safe mode until re-aligned",
                    if master { "master" } else { "slave" },
                    plan.first_step as f64 * step_ns as f64 * 1e-9
                );
            }
            let node = stepper::node(scheme, master, setup, resume_x);
            let mut looped = Stepper::new(plan, node, trace, inbox);
            stepper::run(&mut looped, &mut clock_loop, &rx, &mut wall, &loop_stop, |sample, command, telemetry| {
                // The device first: its command is what the step is late for.
                if let (Some(p), Some(c)) = (plant.as_mut(), command) {
                    p.command(c);
                }
                let bytes = encode(&if master { Message::Master(*sample) } else { Message::Slave(*sample) });
                let _ = publisher.put(bytes).wait();
                if let Some(w) = &watch {
                    w.step(telemetry.t_ns / step_ns, start + telemetry.t_ns, telemetry);
                }
            });
            let rt = entered.is_some();
            drop(entered);
            (looped.finish(), std::mem::take(&mut wall.applied_s), plant, rt)
        })
        .context("cannot start the loop thread")?;
    let (stepped, wall_steps_s, plant, rt) = tokio::task::spawn_blocking(move || looped.join())
        .await
        .map_err(|e| anyhow!("{e}"))?
        .map_err(|_| anyhow!("the loop panicked"))?;
    let stepper::Stepped { first, end, counts, health, trace, inbox } = stepped;
    let overruns = counts.overruns;
    done.notify_one();
    let (ctl, hellos_answered) = answering.await.map_err(|e| anyhow!("{e}"))?;
    let steps_run = end - first;

    let _ = ctl.publisher.put(encode(&Message::Bye { run_id: id, role })).wait();
    let est_end = clock_view.estimate();
    drop(sync);
    let (trace, inbox) = (trace.finish(), inbox.finish());
    let recording = Recording { trace, inbox, mcap: tape.map(Tape::finish) };
    let files = [
        ("trace.csv", Some(&recording.trace)),
        ("inbox.csv", Some(&recording.inbox)),
        ("trace.mcap", recording.mcap.as_ref()),
    ];
    for (name, r) in files.into_iter().filter_map(|(n, r)| Some((n, r?))) {
        if r.rows_lost > 0 {
            tracing::error!(
                "{name}: {} rows written, {} lost ({})",
                r.rows_written,
                r.rows_lost,
                r.error.as_deref().unwrap_or("the writer fell behind")
            );
        }
    }
    let meta = Meta {
        role: role.name().into(),
        scheme: scheme.name().into(),
        run: args.run.clone(),
        run_id: id,
        start_unix_ns: start,
        step_ns,
        steps_planned: steps + 1,
        steps_run,
        completed: end == steps + 1,
        rt,
        received: counters.received.load(Ordering::Relaxed),
        dropped_undecodable: counters.undecodable.load(Ordering::Relaxed),
        dropped_other_run: counters.other_run.load(Ordering::Relaxed),
        dropped_wrong_kind: counters.wrong_kind.load(Ordering::Relaxed),
        dropped_implausible: counts.implausible,
        dropped_jump: counts.jump,
        dropped_bad_stamp: counts.bad_stamp,
        dropped_stale: counts.stale,
        peer_faults: counts.peer_faults,
        safe_entries: counts.safe_entries,
        safe_steps: counts.safe_steps,
        realignments: counts.realignments,
        epoch: counts.epoch,
        rejoined_at_s: rejoining.then_some(first as f64 * step_ns as f64 * 1e-9),
        hellos_answered,
        overruns,
        lateness_p50_s: health.lateness.quantile_s(0.5),
        lateness_p99_s: health.lateness.quantile_s(0.99),
        lateness_max_s: health.lateness.max_s(),
        safe_mode: health.safe,
        length_from: length_from.into(),
        trace_every: args.trace_every,
        recording,
        wall_clock_steps_s: wall_steps_s,
        wall_minus_monotonic_s: crate::clock::wall_minus_monotonic_ns() as f64 * 1e-9,
        cpu_s: crate::cpu_seconds(),
        wall_s: (clock_view.reference_now_ns() - start).max(0) as f64 * 1e-9,
        clock_offset_s: est_end.map_or(f64::NAN, |e| e.offset_ns as f64 * 1e-9),
        clock_offset_err_s: est_end.map_or(f64::NAN, |e| e.err_ns as f64 * 1e-9),
        clock_exchanges: clock_view.exchanges(),
        plant: plant.as_ref().map(|p| p.meta(plant_kind.name(), &counts)),
    };
    write_reserved(
        &out.join("meta.json"),
        &(serde_json::to_string_pretty(&meta).map_err(anyhow::Error::from)? + "\n"),
    )?;
    drop(sample_sub);
    drop(force_sub);
    drop(plant);
    drop(control_sub);
    // Everything is written: a close that times out (a peer already gone, a QUIC link
    // slow to shut) costs nothing of the run.
    if let Err(e) = session.close().await {
        tracing::warn!("closing the session: {e} (the run's files are complete)");
    }
    tracing::info!(
        "{} done: {} of {} steps, {} overruns, wrote {}",
        role.name(),
        steps_run,
        steps + 1,
        overruns,
        out.display()
    );
    Ok(meta)
}

/// The position in a side's last trace row, where a restarted plant resumes.
fn last_position(row: Option<&str>) -> Result<f64, String> {
    let row = row.ok_or("trace.csv has no rows")?;
    let rows = SideRow::read_rows(&format!("{row}\n"), 1).map_err(|e| format!("its last row: {}", e.why))?;
    rows.first().map(|r| r.x).ok_or_else(|| "trace.csv's last line is empty".into())
}

/// The command line of `master` and `slave` (each binary's name comes from its own
/// path).
#[derive(Debug, clap::Parser)]
#[command(
    version,
    about = "One side of a networked teleoperation run (see the book, docs/src/guide/networked.md)",
    long_about = None
)]
pub struct Cli {
    #[command(flatten)]
    pub args: SideArgs,
}

/// The `main` of `master` and `slave`: flags, logging, Ctrl-C/SIGTERM, exit codes
/// ([`crate::program::main`]).
pub fn main(role: Role) -> std::process::ExitCode {
    crate::program::main(crate::program::LogTargets::Shown, |cli: Cli| {
        crate::program::block_on(|stop| async move { run(role, &cli.args, stop).await.map(drop) })
    })
}
