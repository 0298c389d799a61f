//! The Zenoh end of a side's external plant: the device's measured states come in on
//! `teleop/<run>/<side>/plant/state`, decoded in the callback, checked (another wire
//! version, truncated, non-finite: undecodable; another run's, one of another joint
//! count, or any other message: foreign; both dropped and counted), and queued for the loop with their receive time;
//! the loop's commands go out on `teleop/<run>/<side>/plant/command`. What the loop makes
//! of the states (freshest by the deadline, age, device fault) is the node's
//! (`common::plant`).

use super::stepper::Inbound;
use crate::clock::LocalClock;
use crate::keys::Keys;
use anyhow::anyhow;
use common::wire::{decode, encode, Message, PlantCommand};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;
use zenoh::Wait;

/// What came in on the state key, in meta.json's `plant`.
#[derive(Debug, Default)]
pub struct PlantCounters {
    pub(super) received: AtomicU64,
    pub(super) undecodable: AtomicU64,
    pub(super) foreign: AtomicU64,
}

/// meta.json's `plant` (for an external plant): its kind, what came in on the state key
/// (`received`; dropped as `dropped_undecodable` or `dropped_foreign`; `taken` by the
/// loop, the freshest due at a step, each recorded in the inbox; `superseded` by a
/// fresher one due at the same step), how often the device was found at fault (`device_faults`), and the commands
/// sent.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlantMeta {
    pub kind: String,
    pub received: u64,
    pub dropped_undecodable: u64,
    pub dropped_foreign: u64,
    pub taken: u64,
    pub superseded: u64,
    pub device_faults: u64,
    pub commands_sent: u64,
}

/// How commands go out: in the project's wire format, or as a ROS 2 robot's effort
/// commands (`super::ros2`).
#[derive(Debug)]
pub(super) enum Commands {
    Wire,
    Ros2(super::ros2::Ros2Out),
}

/// The state subscriber and the command publisher of one side's external plant.
#[derive(Debug)]
pub struct PlantLink {
    pub(super) _states: zenoh::pubsub::Subscriber<()>,
    pub(super) commands: zenoh::pubsub::Publisher<'static>,
    pub(super) counters: Arc<PlantCounters>,
    pub(super) clock: LocalClock,
    pub(super) sent: u64,
    pub(super) encoding: Commands,
}

impl PlantLink {
    /// Declares the keys of `side`'s plant of `joints` joints; states go to `tx` for the
    /// loop.
    pub async fn open(
        session: &zenoh::Session,
        keys: &Keys,
        side: &str,
        (run_id, joints): (u64, usize),
        clock: LocalClock,
        tx: Sender<Inbound>,
    ) -> anyhow::Result<Self> {
        let counters = Arc::new(PlantCounters::default());
        let c = counters.clone();
        let key = keys.plant_state(side);
        let states = session
            .declare_subscriber(keys.plant_state(side))
            .callback(move |sample| {
                let recv = clock.now_ns();
                c.received.fetch_add(1, Ordering::Relaxed);
                match decode(&sample.payload().to_bytes()) {
                    // The device stamps on the host's clock; this process's clock is
                    // that plus its artificial offset (`--clock-offset`).
                    Ok(Message::PlantState(mut s)) if s.run_id == run_id && s.joints.len() == joints => {
                        s.stamp_ns = s.stamp_ns.saturating_add(clock.artificial_offset_ns);
                        let _ = tx.send(Inbound::Plant(recv, s));
                    }
                    Ok(Message::PlantState(s)) if s.run_id == run_id => {
                        if c.foreign.fetch_add(1, Ordering::Relaxed) == 0 {
                            tracing::warn!(
                                "{key}: a state of {} joints, the side has {joints}: dropped (counted as foreign)",
                                s.joints.len()
                            );
                        }
                    }
                    Ok(_) => drop(c.foreign.fetch_add(1, Ordering::Relaxed)),
                    Err(_) => drop(c.undecodable.fetch_add(1, Ordering::Relaxed)),
                }
            })
            .await
            .map_err(|e| anyhow!("cannot subscribe to {}: {e}", keys.plant_state(side)))?;
        let commands = crate::net::real_time_publisher(session, keys.plant_command(side)).await?;
        Ok(Self { _states: states, commands, counters, clock, sent: 0, encoding: Commands::Wire })
    }

    /// Sends one command, its stamp put on the host's clock.
    pub fn command(&mut self, c: &PlantCommand) {
        self.sent += 1;
        let c = PlantCommand { stamp_ns: c.stamp_ns.saturating_sub(self.clock.artificial_offset_ns), ..c.clone() };
        let _ = match &self.encoding {
            Commands::Wire => self.commands.put(encode(&Message::PlantCommand(c))).wait(),
            Commands::Ros2(out) => {
                let (payload, attachment) = out.command(&c);
                self.commands.put(payload).attachment(attachment).wait()
            }
        };
    }

    /// The figures for meta.json, with the loop's `counts`.
    pub fn meta(&self, kind: &str, counts: &super::stepper::LoopCounts) -> PlantMeta {
        let c = &self.counters;
        PlantMeta {
            kind: kind.into(),
            received: c.received.load(Ordering::Relaxed),
            dropped_undecodable: c.undecodable.load(Ordering::Relaxed),
            dropped_foreign: c.foreign.load(Ordering::Relaxed),
            taken: counts.plant_states,
            superseded: counts.plant_superseded,
            device_faults: counts.device_faults,
            commands_sent: self.sent,
        }
    }
}
