//! Starting together. Every process announces itself on the run's control key with a
//! [`Hello`] carrying the hash of every parameter its predictors depend on (and the
//! parameters, so that a mismatch can be named). The master waits for the slave (and the
//! emulator unless direct), then fixes a start instant shortly in the future (on its own
//! clock, the run's reference) and repeats it until every peer has acknowledged it. A
//! follower acknowledges only once it has a clock offset estimate, so that it can put the
//! start instant on its own clock.
//!
//! A process that joins a run already going (it crashed and was restarted) learns the
//! start instant from a running peer: during the run each side answers a peer's
//! [`Hello`] with its own and the [`Start`] ([`answer_during_run`]). A start instant in
//! the past is how the caller knows it rejoins.
//!
//! The [`Start`] also carries the run's planned end (its step and last step): the
//! master's length is the run's, and every follower (the emulator, a rejoining side)
//! ends with it whatever duration it was given; [`check_length`] names a disagreement.
//!
//! The protocol is the sans-IO [`Handshake`] ([`machine`]); [`lead`], [`follow`] and
//! [`answer_during_run`] feed it the control key's messages and a timer over Zenoh.

use crate::clocksync::ClockView;
use common::wire::{encode, Hello, Message, Start};
use std::time::Duration;
use tokio::sync::mpsc::UnboundedReceiver;

pub mod machine;

pub use machine::{Action, Handshake, Input, Now};

/// How far in the future the master puts the start instant.
pub const START_LEAD_NS: i64 = 1_000_000_000;

/// Why a handshake failed: the parameters disagree (bad input), nobody answered, the
/// master contradicted itself, or we were told to stop.
#[derive(Debug, thiserror::Error)]
pub enum HandshakeError {
    #[error("parameter mismatch with the {peer}: {fields}")]
    Mismatch { peer: &'static str, fields: String },
    #[error("{0}")]
    Timeout(String),
    /// Two different start instants for the same run: a restarted master, or a second
    /// master on the same run name.
    #[error(
        "the master changed the start instant (from {} to {} ns on its clock): a restarted master, or two on one run",
        .old.start_unix_ns,
        .new.start_unix_ns
    )]
    StartChanged { old: Start, new: Start },
    #[error("interrupted before the start")]
    Interrupted,
}

/// The control channel of one process.
#[derive(Debug)]
pub struct Control {
    pub publisher: zenoh::pubsub::Publisher<'static>,
    pub inbox: UnboundedReceiver<Message>,
    pub me: Hello,
    /// The master's clock as this process knows it.
    pub clock: ClockView,
    /// Signs what this process says on the control key (`crate::auth`; off without a key).
    pub seal: common::auth::Seal,
}

impl Control {
    /// Puts `m` on the control key, with its code.
    pub fn say(&self, m: &Message) {
        let _ = crate::auth::put(&self.publisher, &self.seal, encode(m));
    }

    fn now(&self) -> Now {
        Now { ns: self.clock.reference_now_ns(), synchronised: self.clock.estimate().is_some() }
    }
}

fn interrupted(stop: &std::sync::atomic::AtomicBool) -> bool {
    stop.load(std::sync::atomic::Ordering::Relaxed)
}

/// A follower's own idea of the run's length against the master's [`Start`]: `None`
/// when they agree (or the follower has none), else the one line that says so.
pub fn check_length(own: Option<(i64, i64)>, start: &Start) -> Option<String> {
    let (step_ns, last_step) = own?;
    (step_ns != start.step_ns || last_step != start.last_step).then(|| {
        format!(
            "the run's length disagrees: ours {} s (step {} ms), the master's {} s (step {} ms); following the master's",
            last_step.saturating_mul(step_ns) as f64 / 1e9,
            step_ns as f64 * 1e-6,
            start.duration_s(),
            start.step_ns as f64 * 1e-6
        )
    })
}

/// The master's side (or a load generator's, without a slave): returns the start
/// instant (ns on the master's clock) with the run's length `(step_ns, last_step)`, or
/// the [`Start`] a running slave answered with (a master that rejoins follows it).
pub async fn lead(
    ctl: &mut Control,
    length: (i64, i64),
    expect_slave: bool,
    expect_emulator: bool,
    timeout: Duration,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Start, HandshakeError> {
    let machine = Handshake::lead(ctl.me.clone(), length, expect_slave, expect_emulator, timeout, ctl.now());
    drive(ctl, machine, stop).await
}

/// The slave's and the emulator's side: checks the master's parameters (unless
/// `check` is false), acknowledges its start instant and returns its [`Start`] (on the
/// master's clock). Without a `timeout` it waits for a master as long as it takes.
pub async fn follow(
    ctl: &mut Control,
    check: bool,
    timeout: Option<Duration>,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Start, HandshakeError> {
    let machine = Handshake::follow(ctl.me.clone(), check, timeout, ctl.now());
    drive(ctl, machine, stop).await
}

/// Feeds `machine` the control key's messages and its timer until it starts or fails.
async fn drive(
    ctl: &mut Control,
    mut machine: Handshake,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Start, HandshakeError> {
    let mut period = machine.tick_period();
    let mut tick = tokio::time::interval(period);
    loop {
        if interrupted(stop) {
            return Err(HandshakeError::Interrupted);
        }
        let input = tokio::select! {
            _ = tick.tick() => Input::Tick,
            Some(m) = ctl.inbox.recv() => Input::Message(m),
        };
        for action in machine.on(input, ctl.now()) {
            match action {
                Action::Send(m) => ctl.say(&m),
                Action::Started(start) => return Ok(start),
                Action::Failed(e) => return Err(e),
            }
        }
        if machine.tick_period() != period {
            // The new phase has just said its piece: its next tick is one period away.
            period = machine.tick_period();
            tick = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
        }
    }
}

/// During the run: answers every peer that announces itself (a restarted process) with
/// our [`Hello`] and, if its parameters match, the run's [`Start`] (see
/// [`Handshake::running`]), until `done` is set. Returns the control channel for the
/// farewell and how many announcements it answered.
pub async fn answer_during_run(
    ctl: Control,
    start: Start,
    done: std::sync::Arc<tokio::sync::Notify>,
) -> (Control, u64) {
    let mut machine = Handshake::running(ctl.me.clone(), start);
    let mut ctl = ctl;
    loop {
        tokio::select! {
            _ = done.notified() => return (ctl, machine.answered()),
            m = ctl.inbox.recv() => match m {
                Some(m) => {
                    for action in machine.on(Input::Message(m), ctl.now()) {
                        if let Action::Send(m) = action {
                            ctl.say(&m);
                        }
                    }
                }
                None => return (ctl, machine.answered()),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_length_that_disagrees_with_the_master_is_named() {
        let start = Start { run_id: 1, start_unix_ns: 0, step_ns: 1_000_000, last_step: 300_000 };
        assert_eq!(check_length(None, &start), None);
        assert_eq!(check_length(Some((1_000_000, 300_000)), &start), None);
        let line = check_length(Some((1_000_000, 20_000)), &start).unwrap();
        assert_eq!(
            line,
            "the run's length disagrees: ours 20 s (step 1 ms), the master's 300 s (step 1 ms); following the master's"
        );
    }
}
