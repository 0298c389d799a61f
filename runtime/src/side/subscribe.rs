//! The side's two subscribers of data: the peer's samples (authenticated, decoded and
//! checked in Zenoh's callback, then queued for the loop) and the external operator force.

use super::{Counters, SideConfig};
use crate::side::stepper::Inbound;
use anyhow::anyhow;
use common::wire::{decode, Message, Role};
use std::sync::atomic::Ordering;
use std::sync::mpsc::Sender;
use std::sync::Arc;
use zenoh::pubsub::Subscriber;

/// Subscribes to the peer's samples on `key`: each is authenticated under `seal` (with
/// a key) before anything else, then decoded in the callback, checked (this run, the
/// peer's kind) and queued with its receive time; the rest is counted.
pub(super) async fn subscribe_samples(
    side: &SideConfig<'_>,
    session: &zenoh::Session,
    (key, seal): (String, common::auth::Seal),
    tx: Sender<Inbound>,
    counters: Arc<Counters>,
) -> anyhow::Result<Subscriber<()>> {
    let (role, id, clock) = (side.role, side.id, side.clock);
    session
        .declare_subscriber(key)
        .callback(move |sample| {
            let recv = clock.now_ns();
            let bytes = sample.payload().to_bytes();
            counters.received.fetch_add(1, Ordering::Relaxed);
            if crate::auth::check(&seal, &sample).is_err() {
                counters.unauthenticated.fetch_add(1, Ordering::Relaxed);
                return;
            }
            match decode(&bytes) {
                Ok(Message::Slave(s)) | Ok(Message::Master(s)) if s.run_id != id => {
                    counters.other_run.fetch_add(1, Ordering::Relaxed);
                }
                Ok(Message::Slave(s)) if role == Role::Master => drop(tx.send(Inbound::Sample(recv, s))),
                Ok(Message::Master(s)) if role == Role::Slave => drop(tx.send(Inbound::Sample(recv, s))),
                Ok(_) => drop(counters.wrong_kind.fetch_add(1, Ordering::Relaxed)),
                Err(_) => drop(counters.undecodable.fetch_add(1, Ordering::Relaxed)),
            }
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to the peer's samples: {e}"))
}

/// Subscribes to the external operator force: each is queued with its receive time;
/// anything else on the key is counted as undecodable.
pub(super) async fn subscribe_force(
    side: &SideConfig<'_>,
    session: &zenoh::Session,
    tx: Sender<Inbound>,
    counters: Arc<Counters>,
) -> anyhow::Result<Subscriber<()>> {
    let clock = side.clock;
    session
        .declare_subscriber(side.keys.operator_force())
        .callback(move |sample| match decode(&sample.payload().to_bytes()) {
            Ok(Message::Force(f)) => drop(tx.send(Inbound::Force(clock.now_ns(), f))),
            _ => drop(counters.undecodable.fetch_add(1, Ordering::Relaxed)),
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to the operator force: {e}"))
}
