//! `teleop force`: publishes the operator's external force on a run's force key, as a
//! haptic-device or joystick driver would: `offset + amplitude sin(omega t)` at a fixed
//! rate. It is also the reference for writing such a driver (docs/src/guide/devices.md).

use crate::Failure;
use anyhow::anyhow;
use common::wire::{encode, Force, Message};
use runtime::keys::Keys;
use runtime::net::ZenohArgs;
use runtime::presence::{Identity, Presence};
use std::time::Duration;
use zenoh::Wait;

#[derive(Debug, clap::Args)]
pub struct ForceArgs {
    /// The run's name (as given to master and slave).
    #[arg(long, default_value = "default")]
    pub run: String,
    /// Constant part of the force (N).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub offset: f64,
    /// Amplitude of the sinusoidal part (N).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub amplitude: f64,
    /// Angular frequency of the sinusoidal part (rad/s).
    #[arg(long, default_value_t = 1.0)]
    pub omega: f64,
    /// Messages per second.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Seconds to publish for.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// How many joints the run's master has: each message carries the force for every
    /// one of them (the same force).
    #[arg(long, default_value_t = 1)]
    pub joints: usize,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

pub fn run(args: &ForceArgs) -> Result<(), Failure> {
    let keys = Keys::new(&args.run).map_err(Failure::Input)?;
    for (name, v) in [("--offset", args.offset), ("--amplitude", args.amplitude), ("--omega", args.omega)] {
        if !v.is_finite() {
            return Err(Failure::Input(anyhow!("{name}: must be a finite number, got {v}")));
        }
    }
    if !(args.rate.is_finite() && args.rate > 0.0 && args.rate <= 10_000.0) {
        return Err(Failure::Input(anyhow!("--rate: must be in (0, 10000] per second, got {}", args.rate)));
    }
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(Failure::Input(anyhow!("--duration: must be positive, got {}", args.duration)));
    }
    if !(1..=common::sample::MAX_JOINTS).contains(&args.joints) {
        let most = common::sample::MAX_JOINTS;
        return Err(Failure::Input(anyhow!("--joints: must be 1 to {most}, got {}", args.joints)));
    }
    let config = args.zenoh.config().map_err(Failure::Input)?;
    let session =
        zenoh::open(config).wait().map_err(|e| Failure::Input(anyhow!("cannot open the Zenoh session: {e}")))?;
    let publisher = runtime::net::real_time(&session, keys.operator_force())
        .wait()
        .map_err(|e| anyhow!("cannot declare {}: {e}", keys.operator_force()))?;
    let presence = Presence::declare(&session, &keys, Identity::device("operator", "master"), None)?;
    presence.running();
    let period_ns = (1e9 / args.rate) as i64;
    let count = (args.duration * args.rate).ceil() as u64;
    let start = runtime::clock::now_unix_ns();
    for seq in 0..count {
        runtime::clock::sleep_until(start + seq as i64 * period_ns);
        let t = seq as f64 * period_ns as f64 * 1e-9;
        let force_n = args.offset + args.amplitude * (args.omega * t).sin();
        let force_n = std::iter::repeat_n(force_n, args.joints).collect();
        let _ = publisher.put(encode(&Message::Force(Force { seq, force_n }))).wait();
    }
    std::thread::sleep(Duration::from_millis(100));
    drop(presence);
    let _ = session.close().wait();
    tracing::info!("published {count} force samples on {}", keys.operator_force());
    Ok(())
}
