//! `teleop device SCENARIO --role master|slave --run R [--rate HZ]`: the reference
//! device process of a side whose plant is external (`[master.plant]` or
//! `[slave.plant] kind = "external"`). It simulates that side's plant with its operator
//! (master) or environment (slave) at its own rate, holding the last command between
//! its steps, and publishes the measured state, exactly as the driver of a real device
//! would.
//!
//! **This is the template for driver authors.** A driver for a real haptic device or
//! robot does the same four things, in any language (the bytes are in
//! docs/src/reference/wire.md):
//! 1. subscribe to `teleop/<run>/<side>/plant/command` and keep the latest command
//!    (a `PlantCommand`: run id, step, stamp, run time, every joint's force);
//! 2. at its own rate, apply the latest command's force to the actuator (hold it
//!    between commands; apply none before the first, and none once the latest is older
//!    than a watchdog timeout, `--command-timeout` here);
//! 3. read every joint's position, velocity and measured force from outside (the
//!    operator's on a master device, the environment's on a robot) at the same instant;
//! 4. publish them as a `PlantState` on `teleop/<run>/<side>/plant/state`, stamped with
//!    the host's clock (Unix time, ns) when they were read: the side runs on the same
//!    host (or one whose clock is synchronised with it) and judges their age by it.
//!
//! It also declares itself to whoever lists the live runs (`teleop ls`): the token
//! `teleop/<run>/live/<side>-device/any` and its status (`runtime::presence`), which a
//! driver may do too but need not.
//!
//! Only [`SimulatedDevice`] (steps 2 and 3: the scenario's joints, decoupled or the
//! two-link arm under its inner loop) is particular to this reference device: it
//! needs the run's time for the operator's force `Fhext(t)`, and takes it from the
//! commands (`stamp_ns - t_ns` is the run's start on the host clock). It ends when no
//! command has come for `--idle-exit` seconds after the first one (the run is over).

use crate::Failure;
use anyhow::anyhow;
use common::plant::{DeviceJoint, JointMeasurement, PlantState, SimulatedDevice};
use common::role::Role;
use common::sample::PerJoint;
use common::scenario::Scenario;
use common::wire::{decode, encode, Message};
use runtime::keys::Keys;
use runtime::net::ZenohArgs;
use runtime::presence::{Identity, Presence};
use runtime::scenario_args::ScenarioArgs;
use std::sync::{Arc, Mutex};
use zenoh::Wait;

/// The side whose plant a device is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceRole {
    Master,
    Slave,
}

impl DeviceRole {
    pub fn role(self) -> Role {
        match self {
            DeviceRole::Master => Role::Master,
            DeviceRole::Slave => Role::Slave,
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct DeviceArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Whose plant this device is.
    #[arg(long)]
    pub role: DeviceRole,
    /// The run's name (as given to master and slave).
    #[arg(long, default_value = "default")]
    pub run: String,
    /// The device's own rate (steps per second): it integrates, reads and publishes
    /// this often, whatever the side's loop rate.
    #[arg(long, default_value_t = 2000.0)]
    pub rate: f64,
    /// Play a ROS 2 ros2_control robot over rmw_zenoh's keys instead (the slave only;
    /// the scenario's `[slave.plant] kind = "ros2"`).
    #[arg(long)]
    pub ros2: bool,
    /// Seconds to wait for the side's first command.
    #[arg(long, default_value_t = 60.0)]
    pub wait: f64,
    /// End when no command has come for this many seconds after the first.
    #[arg(long, default_value_t = 2.0)]
    pub idle_exit: f64,
    /// A command older than this many seconds is no longer applied (the device's
    /// watchdog: zero force until a fresh one comes), as a real driver should do.
    #[arg(long, default_value_t = 0.1)]
    pub command_timeout: f64,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// The latest command as the device loop holds it.
#[derive(Debug, Clone, PartialEq)]
pub struct Latest {
    /// Every joint's force, in joint order.
    pub force_n: PerJoint<f64>,
    /// When it came, on this host's clock (ns).
    pub recv_ns: i64,
    /// The run's start on this host's clock (ns), as the commands tell it.
    pub start_ns: i64,
    /// What orders the commands (the step, or the ROS 2 sequence number): only a later
    /// one replaces the held one.
    pub order: i64,
}

/// What the command subscriber hands the device loop.
#[derive(Debug, Default)]
pub struct Inbox {
    pub latest: Option<Latest>,
    pub commands: u64,
    pub dropped: u64,
    /// Receive time minus stamp of each command (ns; the first million).
    pub latency_ns: Vec<i64>,
}

impl Inbox {
    /// Takes in a decoded command stamped `stamp_ns` (host clock).
    pub fn command(&mut self, c: Latest, stamp_ns: i64) {
        self.commands += 1;
        if self.latency_ns.len() < 1_000_000 {
            self.latency_ns.push(c.recv_ns - stamp_ns);
        }
        if self.latest.as_ref().is_none_or(|l| c.order > l.order) {
            self.latest = Some(c);
        }
    }

    /// Logs what came in, with the command latency line scripts and tests read.
    pub fn report(&self, what: &str, published: u64) {
        tracing::info!(
            "{what} done: {published} states published, {} commands taken, {} dropped",
            self.commands,
            self.dropped
        );
        let lat = runtime::stats::sorted_finite(self.latency_ns.iter().map(|&n| n as f64 * 1e-6).collect());
        if !lat.is_empty() {
            let q = |p| runtime::stats::percentile(&lat, p);
            tracing::info!(
                "command latency (receive minus step instant) ms: p50 {:.3} p90 {:.3} p99 {:.3}",
                q(0.5),
                q(0.9),
                q(0.99)
            );
        }
    }
}

/// How the device integrates between its steps: the command held, the run's time
/// from the commands.
#[derive(Debug)]
pub struct Stepping {
    device: SimulatedDevice,
    /// Run time (s) the plant has been integrated to; `None` before the first command.
    t_s: Option<f64>,
    max_h_s: f64,
}

impl Stepping {
    pub fn new(device: SimulatedDevice, period_s: f64) -> Self {
        Self { device, t_s: None, max_h_s: period_s }
    }

    /// The plant of side `role` of `scenario` (every joint, coupled as the side's arm
    /// is), with its operator or environment, stepped at `rate_hz`.
    pub fn of(scenario: &Scenario, role: Role, rate_hz: f64) -> Self {
        let joints: Vec<DeviceJoint<'_>> = scenario
            .joints
            .iter()
            .map(|j| match role {
                Role::Master => DeviceJoint {
                    models: &j.models,
                    environment: j.environment,
                    x0: j.xm0,
                    v0: j.vm0,
                    force: j.operator_force.clone(),
                    disturbance: j.operator_disturbance.clone(),
                },
                _ => DeviceJoint {
                    models: &j.models,
                    environment: j.environment,
                    x0: j.xs0,
                    v0: j.vs0,
                    force: common::signal::Signal::Zero,
                    disturbance: j.environment_disturbance.clone(),
                },
            })
            .collect();
        let arm = if role == Role::Master { scenario.master_arm.as_ref() } else { scenario.slave_arm.as_ref() };
        Self::new(SimulatedDevice::new(role, &joints, arm), 1.0 / rate_hz)
    }

    /// How many joints the device has.
    pub fn joints(&self) -> usize {
        self.device.joints()
    }

    /// Integrates to run time `t_s` with `command_n` (one per joint) held (in pieces no
    /// longer than the period), and returns what the device measures then. A device
    /// that first hears of the run at `t_s` starts there (at 0 if the run has only just
    /// begun).
    pub fn advance_to(&mut self, t_s: f64, command_n: &[f64]) -> PerJoint<JointMeasurement> {
        let from = *self.t_s.get_or_insert(if t_s < 0.5 { 0.0 } else { t_s });
        let mut t = from;
        while t < t_s {
            let h = (t_s - t).min(self.max_h_s);
            self.device.advance(t, h, command_n);
            t += h;
        }
        self.t_s = Some(t.max(from));
        self.device.measure(t.max(from))
    }

    /// What the device measures while the run has not started (at rest).
    pub fn at_rest(&self) -> PerJoint<JointMeasurement> {
        self.device.measure(0.0)
    }
}

pub fn run(args: &DeviceArgs) -> Result<(), Failure> {
    // A session of its own: where Linux groups the CPU time of a terminal session's
    // processes (autogroup), a reference device started beside its side (by `teleop
    // run --external`) would otherwise take its 2 kHz loop's time from the side's loop.
    // Fails harmlessly when it already leads a process group.
    let _ = nix::unistd::setsid();
    let scenario = args.scenario.load()?;
    let keys = Keys::new(&args.run).map_err(Failure::Input)?;
    let role = args.role.role();
    if !(args.rate.is_finite() && (1.0..=20_000.0).contains(&args.rate)) {
        return Err(Failure::Input(anyhow!("--rate: must be in [1, 20000] steps per second, got {}", args.rate)));
    }
    for (name, v) in
        [("--wait", args.wait), ("--idle-exit", args.idle_exit), ("--command-timeout", args.command_timeout)]
    {
        if !(v.is_finite() && v > 0.0) {
            return Err(Failure::Input(anyhow!("{name}: must be a positive number of seconds, got {v}")));
        }
    }
    if args.ros2 {
        if role == Role::Master {
            return Err(Failure::Input(anyhow!("--ros2: a ROS 2 robot is the slave's plant (--role slave)")));
        }
        return crate::ros2_device::run(args, &scenario);
    }
    let side = role.name();
    let run_id = runtime::side::run_id(&args.run);
    // The run's start on this clock is the command's stamp minus its run time; a command
    // of another joint count is not this device's.
    let joints = scenario.joint_count();
    let (session, inbox, sub) =
        open(args, &keys.plant_command(side), move |sample, recv_ns, _| match decode(&sample.payload().to_bytes()) {
            Ok(Message::PlantCommand(c)) if c.run_id == run_id && c.force_n.len() == joints => {
                let start_ns = c.stamp_ns - c.t_ns;
                Some((Latest { force_n: c.force_n, recv_ns, start_ns, order: c.step as i64 }, c.stamp_ns))
            }
            _ => None,
        })?;
    let publisher = runtime::net::real_time(&session, keys.plant_state(side))
        .wait()
        .map_err(|e| anyhow!("cannot declare {}: {e}", keys.plant_state(side)))?;
    let me = Identity::device(&format!("{side}-device"), side);
    let presence = Presence::declare(&session, &keys, me, None)?;
    presence.running();
    tracing::info!(
        "{side} device of {joints} joint(s) on {} at {} Hz, waiting for commands",
        keys.plant_state(side),
        args.rate
    );
    let stepping = Stepping::of(&scenario, role, args.rate);
    let outcome = drive(args, stepping, &inbox, &keys.plant_command(side), |seq, now, joints| {
        let state = PlantState { run_id, seq, stamp_ns: now, joints };
        let _ = publisher.put(encode(&Message::PlantState(state))).wait();
    });
    drop(sub);
    drop(presence);
    let _ = session.close().wait();
    let published = outcome?;
    inbox.lock().unwrap_or_else(|e| e.into_inner()).report(&format!("{side} device"), published);
    Ok(())
}

/// A device's session, its commands' inbox and their subscriber.
pub type Opened = (zenoh::Session, Arc<Mutex<Inbox>>, zenoh::pubsub::Subscriber<()>);

/// Opens the device's session and subscribes to its commands on `key`, each judged by
/// `take` (the sample, its receive time on the host clock in ns, the command held) into
/// the command and its stamp on the host clock, or `None` to drop it.
pub fn open(
    args: &DeviceArgs,
    key: &str,
    take: impl Fn(&zenoh::sample::Sample, i64, Option<Latest>) -> Option<(Latest, i64)> + Send + Sync + 'static,
) -> Result<Opened, Failure> {
    let config = args.zenoh.config().map_err(Failure::Input)?;
    let session =
        zenoh::open(config).wait().map_err(|e| Failure::Input(anyhow!("cannot open the Zenoh session: {e}")))?;
    let inbox = Arc::new(Mutex::new(Inbox::default()));
    let sink = inbox.clone();
    let sub = session
        .declare_subscriber(key.to_string())
        .callback(move |sample| {
            let recv_ns = runtime::clock::now_unix_ns();
            let mut i = sink.lock().unwrap_or_else(|e| e.into_inner());
            match take(&sample, recv_ns, i.latest.clone()) {
                Some((c, stamp_ns)) => i.command(c, stamp_ns),
                None => i.dropped += 1,
            }
        })
        .wait()
        .map_err(|e| anyhow!("cannot subscribe to {key}: {e}"))?;
    Ok((session, inbox, sub))
}

/// The device loop: every period, integrates to now with the latest command held (at
/// rest before the first; no force once it is older than `--command-timeout`), and
/// `publish`es `(seq, now, every joint's measurement)`; ends `--idle-exit`
/// seconds after the last command, or fails when none came within `--wait`. Returns how
/// many states it published.
pub fn drive(
    args: &DeviceArgs,
    mut stepping: Stepping,
    inbox: &Mutex<Inbox>,
    command_key: &str,
    mut publish: impl FnMut(u64, i64, PerJoint<JointMeasurement>),
) -> Result<u64, Failure> {
    let period_ns = (1e9 / args.rate).round() as i64;
    let began = runtime::clock::now_unix_ns();
    let (wait_ns, idle_ns) = ((args.wait * 1e9) as i64, (args.idle_exit * 1e9) as i64);
    let timeout_ns = (args.command_timeout * 1e9) as i64;
    let mut timed_out = false;
    let mut next = began;
    let mut seq = 0u64;
    loop {
        runtime::clock::sleep_until(next);
        let now = runtime::clock::now_unix_ns();
        next += period_ns;
        let latest = inbox.lock().unwrap_or_else(|e| e.into_inner()).latest.clone();
        let measured = match latest {
            None if now - began > wait_ns => {
                return Err(Failure::Run(anyhow!("no command on {command_key} within {} s", args.wait)))
            }
            None => stepping.at_rest(),
            Some(l) if now - l.recv_ns > idle_ns => return Ok(seq),
            Some(l) => {
                let stale = now - l.recv_ns > timeout_ns;
                if stale != timed_out {
                    timed_out = stale;
                    match stale {
                        true => tracing::warn!("no fresh command for {} s: applying no force", args.command_timeout),
                        false => tracing::info!("fresh commands again"),
                    }
                }
                let none = vec![0.0; stepping.joints()];
                stepping.advance_to((now - l.start_ns) as f64 * 1e-9, if stale { &none } else { &l.force_n })
            }
        };
        publish(seq, now, measured);
        seq += 1;
    }
}
