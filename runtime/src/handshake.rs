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

use crate::clocksync::ClockView;
use common::scenario::differing_fields;
use common::wire::{encode, Ack, Hello, Message, Role, Start};
use std::time::Duration;
use tokio::sync::mpsc::UnboundedReceiver;
use zenoh::Wait;

/// How far in the future the master puts the start instant.
pub const START_LEAD_NS: i64 = 1_000_000_000;

/// Why a handshake failed: the parameters disagree (bad input) or nobody answered.
#[derive(Debug, thiserror::Error)]
pub enum HandshakeError {
    #[error("parameter mismatch with the {peer}: {fields}")]
    Mismatch { peer: &'static str, fields: String },
    #[error("{0}")]
    Timeout(String),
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
}

impl Control {
    fn say(&self, m: &Message) {
        let _ = self.publisher.put(encode(m)).wait();
    }

    fn check(&self, h: &Hello) -> Result<(), HandshakeError> {
        if h.param_hash == self.me.param_hash {
            return Ok(());
        }
        let fields = differing_fields(&self.me.params, &h.params);
        Err(HandshakeError::Mismatch { peer: h.role.name(), fields: fields.join(", ") })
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
    let run_id = ctl.me.run_id;
    let clock = ctl.clock.clone();
    let now_unix_ns = || clock.reference_now_ns();
    let deadline = now_unix_ns() + timeout.as_nanos() as i64;
    let (mut slave, mut emulator) = (!expect_slave, !expect_emulator);
    // Set when a running slave tells us the run's start: we are rejoining it.
    let mut running: Option<Start> = None;
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    while !(slave && (emulator || running.is_some())) {
        if interrupted(stop) {
            return Err(HandshakeError::Interrupted);
        }
        if now_unix_ns() > deadline {
            let missing = if slave { "the channel emulator" } else { "the slave" };
            return Err(HandshakeError::Timeout(format!(
                "{missing} did not answer within {} s",
                timeout.as_secs_f64()
            )));
        }
        tokio::select! {
            _ = tick.tick() => ctl.say(&Message::Hello(ctl.me.clone())),
            Some(m) = ctl.inbox.recv() => match m {
                Message::Hello(h) if h.run_id == run_id => match h.role {
                    Role::Slave => { ctl.check(&h)?; slave = true; }
                    Role::Emulator => emulator = true,
                    Role::Master => {}
                },
                // Nobody else sends a start before ours: a peer of a run in progress.
                Message::Start(s) if s.run_id == run_id && expect_slave => running = Some(s),
                _ => {}
            },
        }
    }
    if let Some(start) = running {
        return Ok(start);
    }
    let (step_ns, last_step) = length;
    let start = Start { run_id, start_unix_ns: now_unix_ns() + START_LEAD_NS, step_ns, last_step };
    let (mut slave_ack, mut emulator_ack) = (!expect_slave, !expect_emulator);
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    while !(slave_ack && emulator_ack) {
        if interrupted(stop) {
            return Err(HandshakeError::Interrupted);
        }
        if now_unix_ns() > start.start_unix_ns - START_LEAD_NS / 5 {
            return Err(HandshakeError::Timeout("the peers did not acknowledge the start instant in time".into()));
        }
        tokio::select! {
            _ = tick.tick() => {
                ctl.say(&Message::Hello(ctl.me.clone()));
                ctl.say(&Message::Start(start));
            }
            Some(m) = ctl.inbox.recv() => if let Message::Ack(a) = m {
                if a.run_id == run_id && a.start_unix_ns == start.start_unix_ns {
                    match a.role { Role::Slave => slave_ack = true, Role::Emulator => emulator_ack = true, Role::Master => {} }
                }
            },
        }
    }
    Ok(start)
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
    let run_id = ctl.me.run_id;
    let clock = ctl.clock.clone();
    let now_unix_ns = || clock.reference_now_ns();
    let deadline = timeout.map(|t| now_unix_ns() + t.as_nanos() as i64);
    let mut master_ok = !check;
    let mut unsynchronised_start = false;
    let mut start: Option<Start> = None;
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        if interrupted(stop) {
            return Err(HandshakeError::Interrupted);
        }
        let now = now_unix_ns();
        if let Some(s) = start {
            // Keep acknowledging until shortly before the start, in case an Ack was lost.
            if now > s.start_unix_ns - START_LEAD_NS / 5 {
                return Ok(s);
            }
        } else if deadline.is_some_and(|d| now > d) {
            let what =
                if unsynchronised_start { "the master answered no clock request" } else { "no master started the run" };
            let limit = timeout.map_or(0.0, |t| t.as_secs_f64());
            return Err(HandshakeError::Timeout(format!("{what} within {limit} s")));
        }
        tokio::select! {
            _ = tick.tick() => ctl.say(&Message::Hello(ctl.me.clone())),
            Some(m) = ctl.inbox.recv() => match m {
                Message::Hello(h) if h.run_id == run_id && h.role == Role::Master => {
                    if check { ctl.check(&h)?; }
                    master_ok = true;
                }
                // Without an offset estimate the start instant cannot be put on this
                // clock: wait for one (the master repeats the start every 20 ms).
                Message::Start(s) if s.run_id == run_id && master_ok && clock.estimate().is_none() => {
                    unsynchronised_start = true;
                }
                Message::Start(s) if s.run_id == run_id && master_ok => {
                    if start.is_some_and(|old| old != s) {
                        return Err(HandshakeError::Timeout("the master changed the start instant".into()));
                    }
                    start = Some(s);
                    ctl.say(&Message::Ack(Ack { run_id, role: ctl.me.role, start_unix_ns: s.start_unix_ns }));
                }
                _ => {}
            },
        }
    }
}

/// During the run: answers every peer that announces itself (a restarted process) with
/// our [`Hello`] (marked running, so that it is not answered in turn: two running
/// processes must not echo each other) and, if its parameters match, the run's
/// [`Start`], until `done` is set. Returns the control channel for the farewell and how
/// many announcements it answered.
pub async fn answer_during_run(
    mut ctl: Control,
    start: Start,
    done: std::sync::Arc<tokio::sync::Notify>,
) -> (Control, u64) {
    let run_id = ctl.me.run_id;
    ctl.me.running = true;
    let mut answered = 0u64;
    loop {
        tokio::select! {
            _ = done.notified() => return (ctl, answered),
            m = ctl.inbox.recv() => match m {
                Some(Message::Hello(h)) if h.run_id == run_id && h.role != ctl.me.role && !h.running => {
                    ctl.say(&Message::Hello(ctl.me.clone()));
                    answered += 1;
                    if h.role == Role::Emulator || ctl.check(&h).is_ok() {
                        tracing::info!("the {} (re)joins the run", h.role.name());
                        ctl.say(&Message::Start(start));
                    }
                }
                Some(_) => {}
                None => return (ctl, answered),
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
