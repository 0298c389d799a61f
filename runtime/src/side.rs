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

use crate::clock::{ClockArgs, LocalClock};
use crate::clocksync::{ClockSync, ClockView};
use crate::handshake::{self, Control, HandshakeError};
use crate::keys::{Direction, Keys};
pub use crate::meta::Meta;
use crate::meta::{reserve, write_reserved};
use crate::net::{real_time_publisher, ZenohArgs};
use crate::presence::{Identity, Presence, Progress};
use crate::program::Failure;
use crate::record::tape::Sink;
use crate::rt::RealTime;
use crate::scenario_args::ScenarioArgs;
use account::{account, Outcome};
use anyhow::{anyhow, Context};
use common::node::NodeSetup;
use common::scenario::{fnv1a, Scenario};
use common::scheme::Scheme;
use common::wire::{decode, encode, Hello, Message, Role, Start};
use plant::PlantLink;
use recording::{close_recording, open_recording, Sinks};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::Arc;
use std::time::Duration;
use stepper::{Inbound, LoopPlan, Stepper};
use subscribe::{subscribe_force, subscribe_samples};
use zenoh::pubsub::{Publisher, Subscriber};

mod account;
pub mod plant;
mod recording;
pub mod ros2;
pub mod stepper;
mod subscribe;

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
    pub record: crate::record::args::RecordArgs,
    #[command(flatten)]
    pub clock: ClockArgs,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub rt: crate::rt::RtArgs,
    #[command(flatten)]
    pub auth: crate::auth::AuthArgs,
}

/// The numeric identity of a run name.
pub fn run_id(run: &str) -> u64 {
    fnv1a([run.as_bytes()])
}

/// The shortest loop period the real-time sides accept, in nanoseconds (a 10 kHz loop).
pub const MIN_STEP_NS: i64 = 100_000;

/// What the peer's samples brought that the loop never saw, counted in the callback.
#[derive(Debug, Default)]
struct Counters {
    received: AtomicU64,
    undecodable: AtomicU64,
    other_run: AtomicU64,
    wrong_kind: AtomicU64,
    /// Without a valid authentication code (only with a key).
    unauthenticated: AtomicU64,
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

/// Runs one side to the end of the scenario or until `stop` is set: validate, open the
/// session, declare, handshake, open the recording, loop, write meta.json, undeclare,
/// close.
pub async fn run(role: Role, args: &SideArgs, stop: Arc<AtomicBool>) -> Result<Meta, Failure> {
    let mut side = SideConfig::validate(role, args)?;
    let session = args.zenoh.open().await.map_err(Failure::Input);
    let session = side.or_account(session)?;
    let declared = declare(&side, &session).await;
    let Declared { io, held, mut control, sync, foreign_version } = side.or_account(declared)?;
    let me = Identity::side(role, side.scheme.name(), args.direct);
    let presence =
        side.or_account(Presence::declare(&session, &side.keys, me, Some(sync.view())).map_err(Failure::Run))?;
    let started = handshake(&side, &session, &mut control, &sync, &foreign_version, &stop).await;
    let started = side.or_account(started)?;
    presence.started(&started.start);
    let files = side.or_account(open_recording(&side, &started))?;
    let ran = step_loop(&mut side, &started, io, files.sinks, control, stop, presence.progress()).await;
    let ran = side.or_account(ran)?;
    presence.ending();
    ran.control.say(&Message::Bye { run_id: side.id, role });
    let est_end = started.clock.estimate();
    drop(sync);
    let recording = close_recording(ran.trace, ran.inbox, files.tape);
    let meta = account(&side, &started, ran.outcome, &held.counters, recording, est_end, ran.plant.as_ref());
    write_reserved(
        &side.out.join("meta.json"),
        &(serde_json::to_string_pretty(&meta).map_err(anyhow::Error::from)? + "\n"),
    )?;
    undeclare(held, ran.plant);
    drop(presence);
    close(session).await;
    tracing::info!(
        "{} done: {} of {} steps, {} overruns, wrote {}",
        role.name(),
        meta.steps_run,
        meta.steps_planned,
        meta.overruns,
        side.out.display()
    );
    Ok(meta)
}

/// What every phase of a side's run reads: the validated configuration, the run's
/// identity and the folder it writes to.
struct SideConfig<'a> {
    role: Role,
    args: &'a SideArgs,
    scenario: Scenario,
    scheme: Scheme,
    /// The node's setup for `scheme`, from the scenario.
    setup: NodeSetup,
    /// Checked real-time settings, taken by the loop thread.
    realtime: Option<RealTime>,
    keys: Keys,
    id: u64,
    clock: LocalClock,
    out: PathBuf,
    /// The run's authentication key, if any.
    auth: crate::auth::Auth,
}

impl<'a> SideConfig<'a> {
    /// `result`, after writing a meta.json that says why the side ends when it is a
    /// failure: every side that got past validation leaves a valid meta.json.
    fn or_account<T>(&self, result: Result<T, Failure>) -> Result<T, Failure> {
        result.inspect_err(|failure| {
            let (args, why) = (self.args, failure.to_string().replace('\n', "; "));
            let meta = Meta::ended_early(self.role.name(), self.scheme.name(), &args.run, self.id, &why);
            let text = serde_json::to_string_pretty(&meta).map(|t| t + "\n").map_err(anyhow::Error::from);
            if let Err(e) = text.and_then(|t| write_reserved(&self.out.join("meta.json"), &t)) {
                tracing::error!("{e:#}");
            }
        })
    }

    /// Validates the flags and the scenario, then creates the output folder with a copy
    /// of the scenario and meta.json's reserved blocks. Every error here is an input
    /// error, except a folder or file that cannot be written.
    fn validate(role: Role, args: &'a SideArgs) -> Result<Self, Failure> {
        let scenario = load(args)?;
        let realtime = args.rt.prepare().map_err(|e| Failure::Input(anyhow!(e)))?;
        let scheme = args.scheme;
        let keys = Keys::new(&args.run).map_err(Failure::Input)?;
        let clock = args.clock.clock().map_err(Failure::Input)?;
        let auth = args.auth.load().map_err(Failure::Input)?;
        let out = args.out.clone().unwrap_or_else(|| Path::new("runs").join(&args.run).join(role.name()));
        std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
        std::fs::copy(&args.scenario.scenario, out.join("scenario.toml")).context("cannot copy the scenario")?;
        reserve(&out.join("meta.json"))?;
        let setup = scenario.side_setup(scheme);
        Ok(Self { role, args, scenario, scheme, setup, realtime, keys, id: run_id(&args.run), clock, out, auth })
    }
}

/// What the loop thread takes: the sample publisher with its seal, the inbound queue and
/// this side's external plant and ROS 2 watch, if any.
struct LoopIo {
    publisher: Publisher<'static>,
    seal: common::auth::Seal,
    inbound: Receiver<Inbound>,
    plant: Option<PlantLink>,
    watch: Option<ros2::Watch>,
}

/// What stays declared until the run's files are written.
struct Held {
    samples: Subscriber<()>,
    force: Option<Subscriber<()>>,
    control: Subscriber<()>,
    /// Keeps the inbound queue open for the whole loop, whatever the callbacks do.
    _inbound: Sender<Inbound>,
    counters: Arc<Counters>,
}

/// Everything [`declare`] set up.
struct Declared {
    io: LoopIo,
    held: Held,
    control: Control,
    sync: ClockSync,
    /// The wire version of the last message of another version on the control key (0:
    /// none came).
    foreign_version: Arc<std::sync::atomic::AtomicU8>,
}

/// Declares the side's publishers and subscribers in a fixed order: its sample
/// publisher, the peer's samples, the operator force (a master with an external force),
/// the plant, the ROS 2 watch, the control key, and last the clock synchronisation, so
/// that the followers know the offset when the start comes.
async fn declare(side: &SideConfig<'_>, session: &zenoh::Session) -> Result<Declared, Failure> {
    let (role, id, keys) = (side.role, side.id, &side.keys);
    let (own, peer) =
        if role == Role::Master { (Direction::M2s, Direction::S2m) } else { (Direction::S2m, Direction::M2s) };
    let publisher = real_time_publisher(session, keys.tx(own)).await?;
    let counters = Arc::new(Counters::default());
    let (tx, rx) = std::sync::mpsc::channel::<Inbound>();
    let peer_key = if side.args.direct { keys.tx(peer) } else { keys.rx(peer) };
    let seal = side.auth.seal(&keys.sample_scope(peer));
    let samples = subscribe_samples(side, session, (peer_key, seal), tx.clone(), counters.clone()).await?;
    let force =
        if role == Role::Master && matches!(side.scenario.joints[0].operator_force, common::signal::Signal::External) {
            Some(subscribe_force(side, session, tx.clone(), counters.clone()).await?)
        } else {
            None
        };
    let plant = match (side.scenario.plant(role).kind, side.scenario.ros2()) {
        (common::plant::PlantKind::Simulated, _) => None,
        (common::plant::PlantKind::Ros2, Some(spec)) => {
            Some(ros2::open(session, &spec, id, side.clock, tx.clone()).await?)
        }
        _ => {
            let joints = side.scenario.joint_count();
            Some(PlantLink::open(session, keys, side.role.name(), (id, joints), side.clock, tx.clone()).await?)
        }
    };
    let watch = if side.scenario.spec.ros2_watch.enabled {
        let params = side.scenario.models().params;
        Some(ros2::Watch::open(session, side.role.name(), &side.scenario.spec.ros2_watch, params).await?)
    } else {
        None
    };
    let (ctl_tx, ctl_rx) = tokio::sync::mpsc::unbounded_channel();
    let foreign_version = Arc::new(std::sync::atomic::AtomicU8::new(0));
    let (seen, auth, seal) = (foreign_version.clone(), side.auth.clone(), side.auth.seal(&keys.control()));
    let control_sub = session
        .declare_subscriber(keys.control())
        .callback(move |sample| match decode(&sample.payload().to_bytes()) {
            _ if !auth.admits(&seal, &sample) => {}
            Ok(m) => {
                let _ = ctl_tx.send(m);
            }
            Err(common::wire::WireError::Version(v)) => {
                if seen.swap(v, Ordering::Relaxed) != v {
                    tracing::error!("{}", other_version(v));
                }
            }
            Err(_) => {}
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to the control key: {e}"))?;
    let control_pub = session
        .declare_publisher(keys.control())
        .await
        .map_err(|e| anyhow!("cannot declare the control publisher: {e}"))?;
    let sync = ClockSync::start(session, keys, id, side.role, side.clock, &side.auth).await?;
    let me = Hello {
        run_id: id,
        role: side.role,
        param_hash: side.scenario.predictor_hash(side.scheme),
        params: side.scenario.predictor_fields(side.scheme),
        running: false,
    };
    let seal = side.auth.seal(&keys.control());
    let control = Control { clock: sync.view(), publisher: control_pub, inbox: ctl_rx, me, seal };
    let io = LoopIo { publisher, seal: side.auth.seal(&keys.sample_scope(own)), inbound: rx, plant, watch };
    let held = Held { samples, force, control: control_sub, _inbound: tx, counters };
    Ok(Declared { io, held, control, sync, foreign_version })
}

/// The run as the handshake settled it.
struct Started {
    /// The master's start and length, which this side follows.
    start: Start,
    /// Whose length the run has: `"own"` or `"master"`.
    length_from: &'static str,
    /// The run had started before this side joined it.
    rejoining: bool,
    /// The master's clock as this side knows it.
    clock: ClockView,
}

/// Handshakes with the peers (the master leads, the slave follows) and says how the
/// side starts. A parameter mismatch is an input error, announced to the peer a few
/// times before the session closes; any other handshake failure is a run error.
async fn handshake(
    side: &SideConfig<'_>,
    session: &zenoh::Session,
    ctl: &mut Control,
    sync: &ClockSync,
    foreign_version: &std::sync::atomic::AtomicU8,
    stop: &AtomicBool,
) -> Result<Started, Failure> {
    let (role, args) = (side.role, side.args);
    tracing::info!(
        "{} waiting for its peers on teleop/{}/ ({} scheme)",
        role.name(),
        side.keys.run(),
        side.scheme.name()
    );
    let timeout = Duration::try_from_secs_f64(args.handshake_timeout.max(0.1)).map_err(|_| {
        Failure::Input(anyhow!("--handshake-timeout: must be a number of seconds, got {}", args.handshake_timeout))
    })?;
    let own_length = (side.scenario.step_ns, side.scenario.steps());
    let handshake = if side.role == Role::Master {
        handshake::lead(ctl, own_length, true, !args.direct, timeout, stop).await
    } else {
        handshake::follow(ctl, true, Some(timeout), stop).await
    };
    let start = match handshake {
        Ok(s) => s,
        Err(e @ HandshakeError::Mismatch { .. }) => {
            // Let the peer see our Hello too before we leave, so both sides can name it.
            for _ in 0..5 {
                ctl.say(&Message::Hello(ctl.me.clone()));
                tokio::time::sleep(Duration::from_millis(60)).await;
            }
            let _ = session.close().await;
            return Err(Failure::Input(anyhow!("{e}: refusing to start")));
        }
        Err(e) => {
            let _ = session.close().await;
            return Err(match foreign_version.load(Ordering::Relaxed) {
                0 => Failure::Run(anyhow!("{e}")),
                v => Failure::Input(anyhow!("{e}: {}", other_version(v))),
            });
        }
    };
    sync.set_running();
    let length_from = length_from(side, own_length, &start);
    let clock = sync.view();
    let rejoining = clock.reference_now_ns() > start.start_unix_ns;
    let est = clock.estimate().unwrap_or(crate::clocksync::Estimate::REFERENCE);
    tracing::info!(
        "{} {} at {} (in {:.0} ms); clock offset from the master's {:+.3} ms ± {:.3} ms",
        role.name(),
        if rejoining { "rejoins a run that started" } else { "starts" },
        start.start_unix_ns,
        (start.start_unix_ns - clock.reference_now_ns()) as f64 * 1e-6,
        est.offset_ns as f64 * 1e-6,
        est.err_ns as f64 * 1e-6
    );
    Ok(Started { start, length_from, rejoining, clock })
}

/// Why a process of wire version `v` cannot be this one's peer.
fn other_version(v: u8) -> String {
    let ours = common::wire::WIRE_VERSION;
    format!("a process of wire version {v} is on this run's control key; this build speaks wire version {ours} (every process of a run needs the same build)")
}

/// Whose length the run has. The master's length is the run's: a follower (or a master
/// rejoining a running slave) ends with it, and says so in one line if its own disagrees.
fn length_from(side: &SideConfig<'_>, own_length: (i64, i64), start: &Start) -> &'static str {
    if start.step_ns == side.scenario.step_ns && start.last_step == side.scenario.steps() {
        if side.role == Role::Master {
            "own"
        } else {
            "master"
        }
    } else {
        let given = side.role == Role::Master || side.args.scenario.duration.is_some();
        if let Some(line) = handshake::check_length(given.then_some(own_length), start) {
            tracing::warn!("{line}");
        } else {
            tracing::info!("the run lasts {} s (the master's)", start.duration_s());
        }
        "master"
    }
}

/// What [`step_loop`] hands back once the loop has ended.
struct Ran {
    outcome: Outcome,
    trace: Sink,
    inbox: Sink,
    plant: Option<PlantLink>,
    /// The control channel, for the farewell.
    control: Control,
}

/// Steps the node on its own OS thread, on absolute deadlines of the master's clock,
/// to the run's last step or until `stop` is set, each step told to `progress`, while the
/// control key's announcements are answered; returns once both have ended.
async fn step_loop(
    side: &mut SideConfig<'_>,
    started: &Started,
    io: LoopIo,
    sinks: Sinks,
    control: Control,
    stop: Arc<AtomicBool>,
    progress: Arc<Progress>,
) -> Result<Ran, Failure> {
    let (role, step_ns, start) = (side.role, started.start.step_ns, started.start.start_unix_ns);
    let done = Arc::new(tokio::sync::Notify::new());
    let answering = tokio::spawn(handshake::answer_during_run(control, started.start, done.clone()));
    let mut wall = crate::clock::WallSteps::new(&side.args.clock.wall_steps);
    let mut plan = loop_plan(side, &started.start, io.plant.is_some());
    let (realtime, scheme, setup) = (side.realtime.take(), side.scheme, side.setup.clone());
    let mut clock_loop = started.clock.disciplined();
    let LoopIo { publisher, seal, inbound, mut plant, watch } = io;
    let Sinks { trace, inbox, resume_x } = sinks;
    // The loop runs on its own OS thread: no async runtime between it and its deadlines.
    let looped = std::thread::Builder::new()
        .name(format!("{}-loop", side.role.name()))
        .spawn(move || {
            crate::clock::precise_timers();
            // Checked by `prepare` at start-up; kept until the loop ends.
            let entered = realtime.and_then(|r| r.enter().map_err(|e| tracing::error!("{e}")).ok());
            if let Some(x) = &resume_x {
                clock_loop.update();
                plan.first_step = stepper::rejoin_step(clock_loop.now_ns(), start, step_ns);
                let x: Vec<String> = x.iter().map(|x| format!("{x:.6}")).collect();
                let x = x.join(", ");
                tracing::warn!(
                    "{} rejoins the run at t = {:.3} s, its plant at rest at x = {x}; safe mode until re-aligned",
                    role.name(),
                    plan.first_step as f64 * step_ns as f64 * 1e-9
                );
            }
            let node = stepper::node(scheme, role, setup, resume_x);
            let mut looped = Stepper::new(plan, node, trace, inbox);
            stepper::run(&mut looped, &mut clock_loop, &inbound, &mut wall, &stop, |sample, command, telemetry| {
                // The device first: its command is what the step is late for.
                if let (Some(p), Some(c)) = (plant.as_mut(), command) {
                    p.command(c);
                }
                let bytes = encode(&if role == Role::Master {
                    Message::Master(sample.clone())
                } else {
                    Message::Slave(sample.clone())
                });
                let _ = crate::auth::put(&publisher, &seal, bytes);
                progress.stepped(telemetry[0].t_ns / step_ns, telemetry.iter().any(|t| t.safe));
                if let Some(w) = &watch {
                    let t_ns = telemetry[0].t_ns;
                    w.step(t_ns / step_ns, start + t_ns, telemetry);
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
    done.notify_one();
    let (control, hellos_answered) = answering.await.map_err(|e| anyhow!("{e}"))?;
    let outcome = Outcome { first, end, counts, health, wall_steps_s, rt, hellos_answered };
    Ok(Ran { outcome, trace, inbox, plant, control })
}

/// The loop's plan: the run's start and length from the handshake, the side's limits
/// and horizons from the scenario, starting at step 0 (a rejoining side moves it).
fn loop_plan(side: &SideConfig<'_>, start: &Start, external_plant: bool) -> LoopPlan {
    LoopPlan {
        role: side.role,
        run_id: side.id,
        start_ns: start.start_unix_ns,
        step_ns: start.step_ns,
        first_step: 0,
        last_step: start.last_step,
        trace_every: side.args.trace_every as i64,
        limits: side.scenario.limits.clone(),
        horizon_ns: side.setup.horizon_ns,
        delay_bound_ns: side.setup.delay_bound_ns,
        external_plant,
    }
}

/// Undeclares the peer's samples, the operator force, the plant and the control key,
/// in that order.
fn undeclare(held: Held, plant: Option<PlantLink>) {
    drop(held.samples);
    drop(held.force);
    drop(plant);
    drop(held.control);
}

/// Closes the session. Everything is written by then: a close that times out (a peer
/// already gone, a QUIC link slow to shut) costs nothing of the run.
async fn close(session: zenoh::Session) {
    if let Err(e) = session.close().await {
        tracing::warn!("closing the session: {e} (the run's files are complete)");
    }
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
