//! The handshake as a sans-IO state machine (see [`super`] for the protocol): it is told
//! what came in and what time it is, and answers with what to send and, at the end, the
//! run's [`Start`] or why there is none. The Zenoh code in [`super`] only feeds it.

use super::{HandshakeError, START_LEAD_NS};
use common::scenario::differing_fields;
use common::wire::{Ack, Hello, Message, Role, Start};
use std::time::Duration;

/// The master's clock as this process reads it, ns; `synchronised` is false on a
/// follower that has no offset estimate yet (the reading is then its own clock's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Now {
    pub ns: i64,
    pub synchronised: bool,
}

/// What the handshake is told.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// Its timer fired (every [`Handshake::tick_period`]).
    Tick,
    /// A message came in on the run's control key.
    Message(Message),
}

/// What the driver must do.
#[derive(Debug)]
pub enum Action {
    /// Publish this on the run's control key.
    Send(Message),
    /// The handshake is over: the run starts (or started, when in the past) at this.
    Started(Start),
    /// The handshake failed; nothing more will be said.
    Failed(HandshakeError),
}

#[derive(Debug, Clone)]
enum State {
    /// The master, announcing itself until its peers have.
    Gathering {
        length: (i64, i64),
        expect_slave: bool,
        expect_emulator: bool,
        deadline_ns: i64,
        timeout_s: f64,
        slave: bool,
        /// The slave's Hello said it is running: its Start follows.
        slave_running: bool,
        emulator: bool,
        /// Set when a running slave tells us the run's start: we are rejoining it.
        running: Option<Start>,
    },
    /// The master, repeating its start instant until every peer has acknowledged it.
    Starting { start: Start, slave_ack: bool, emulator_ack: bool },
    /// The slave or the emulator, waiting for the master's start instant.
    Following {
        check: bool,
        deadline_ns: Option<i64>,
        timeout_s: f64,
        master_ok: bool,
        unsynchronised_start: bool,
        start: Option<Start>,
    },
    /// During the run: answers the peers that announce themselves.
    Running { start: Start, answered: u64 },
    /// Started or failed: nothing more to say.
    Over,
}

/// One process's part in the handshake.
#[derive(Debug, Clone)]
pub struct Handshake {
    me: Hello,
    state: State,
    /// The other roles of this run heard so far, in the order first heard: what a
    /// timeout names.
    heard: Vec<Role>,
}

impl Handshake {
    /// The master's (or a load generator's, without a slave): announces itself until the
    /// slave (if `expect_slave`) and the emulator (if `expect_emulator`) have, then fixes
    /// a start instant [`START_LEAD_NS`] ahead with the run's length `(step_ns,
    /// last_step)`; or follows the [`Start`] a running slave answers with.
    pub fn lead(
        me: Hello,
        length: (i64, i64),
        expect_slave: bool,
        expect_emulator: bool,
        timeout: Duration,
        now: Now,
    ) -> Self {
        let state = State::Gathering {
            length,
            expect_slave,
            expect_emulator,
            deadline_ns: now.ns + timeout.as_nanos() as i64,
            timeout_s: timeout.as_secs_f64(),
            slave: !expect_slave,
            slave_running: false,
            emulator: !expect_emulator,
            running: None,
        };
        Self { me, state, heard: Vec::new() }
    }

    /// The slave's and the emulator's: checks the master's parameters (unless `check`
    /// is false), acknowledges its start instant once it can put it on its own clock,
    /// and starts shortly before it. Without a `timeout` it waits as long as it takes.
    pub fn follow(me: Hello, check: bool, timeout: Option<Duration>, now: Now) -> Self {
        let state = State::Following {
            check,
            deadline_ns: timeout.map(|t| now.ns + t.as_nanos() as i64),
            timeout_s: timeout.map_or(0.0, |t| t.as_secs_f64()),
            master_ok: !check,
            unsynchronised_start: false,
            start: None,
        };
        Self { me, state, heard: Vec::new() }
    }

    /// A process whose run is going: answers every peer that announces itself (a
    /// restarted process) with our [`Hello`], marked running so that it is not answered
    /// in turn (two running processes must not echo each other), and, if its parameters
    /// match, the run's [`Start`].
    pub fn running(mut me: Hello, start: Start) -> Self {
        me.running = true;
        Self { me, state: State::Running { start, answered: 0 }, heard: Vec::new() }
    }

    /// How often the driver should tick: the master repeats its start every 20 ms,
    /// everything else is announced every 100 ms.
    pub fn tick_period(&self) -> Duration {
        match self.state {
            State::Starting { .. } => Duration::from_millis(20),
            _ => Duration::from_millis(100),
        }
    }

    /// Announcements answered while running.
    pub fn answered(&self) -> u64 {
        match self.state {
            State::Running { answered, .. } => answered,
            _ => 0,
        }
    }

    /// Who of the run this process heard, for a timeout: `heard no other process of the
    /// run`, or `heard the channel emulator and the slave`.
    fn heard(&self) -> String {
        let name = |r: &Role| match r {
            Role::Emulator => "the channel emulator",
            Role::Master => "the master",
            Role::Slave => "the slave",
        };
        match self.heard.as_slice() {
            [] => "heard no other process of the run".into(),
            roles => format!("heard {}", roles.iter().map(name).collect::<Vec<_>>().join(" and ")),
        }
    }

    /// Takes `input` in at `now`; returns what to do.
    pub fn on(&mut self, input: Input, now: Now) -> Vec<Action> {
        let mut actions = Vec::new();
        if let Err(e) = self.handle(input, now, &mut actions) {
            self.state = State::Over;
            actions.push(Action::Failed(e));
            return actions;
        }
        match self.settle(now, &mut actions) {
            Ok(Some(start)) => {
                self.state = State::Over;
                actions.push(Action::Started(start));
            }
            Ok(None) => {}
            Err(e) => {
                self.state = State::Over;
                actions.push(Action::Failed(e));
            }
        }
        actions
    }

    fn check(&self, h: &Hello) -> Result<(), HandshakeError> {
        if h.param_hash == self.me.param_hash {
            return Ok(());
        }
        let fields = differing_fields(&self.me.params, &h.params);
        Err(HandshakeError::Mismatch { peer: h.role.name(), fields: fields.join(", ") })
    }

    fn hello_message(&self) -> Message {
        Message::Hello(self.me.clone())
    }

    fn handle(&mut self, input: Input, now: Now, out: &mut Vec<Action>) -> Result<(), HandshakeError> {
        let run_id = self.me.run_id;
        let checked = match &input {
            Input::Message(Message::Hello(h)) if h.run_id == run_id => Some(self.check(h)),
            _ => None,
        };
        if let Input::Message(Message::Hello(h)) = &input {
            if h.run_id == run_id && h.role != self.me.role && !self.heard.contains(&h.role) {
                self.heard.push(h.role);
            }
        }
        let hello = self.hello_message();
        match (&mut self.state, input) {
            (State::Gathering { .. } | State::Following { .. }, Input::Tick) => out.push(Action::Send(hello)),
            (State::Starting { start, .. }, Input::Tick) => {
                out.push(Action::Send(hello));
                out.push(Action::Send(Message::Start(*start)));
            }
            (State::Gathering { slave, slave_running, emulator, .. }, Input::Message(Message::Hello(h)))
                if h.run_id == run_id =>
            {
                match h.role {
                    Role::Slave => {
                        checked.unwrap_or(Ok(()))?;
                        *slave = true;
                        *slave_running |= h.running;
                    }
                    Role::Emulator => *emulator = true,
                    Role::Master => {}
                }
            }
            // Nobody else sends a start before ours: a peer of a run in progress.
            (State::Gathering { running, expect_slave: true, .. }, Input::Message(Message::Start(s)))
                if s.run_id == run_id =>
            {
                *running = Some(s)
            }
            (State::Starting { start, slave_ack, emulator_ack }, Input::Message(Message::Ack(a)))
                if a.run_id == run_id && a.start_unix_ns == start.start_unix_ns =>
            {
                match a.role {
                    Role::Slave => *slave_ack = true,
                    Role::Emulator => *emulator_ack = true,
                    Role::Master => {}
                }
            }
            (State::Following { check, master_ok, .. }, Input::Message(Message::Hello(h)))
                if h.run_id == run_id && h.role == Role::Master =>
            {
                if *check {
                    checked.unwrap_or(Ok(()))?;
                }
                *master_ok = true;
            }
            (
                State::Following { master_ok: true, unsynchronised_start, start, .. },
                Input::Message(Message::Start(s)),
            ) if s.run_id == run_id => {
                // Without an offset estimate the start instant cannot be put on this
                // clock: wait for one (the master repeats the start every 20 ms).
                if !now.synchronised {
                    *unsynchronised_start = true;
                    return Ok(());
                }
                if let Some(old) = start.filter(|old| *old != s) {
                    return Err(HandshakeError::StartChanged { old, new: s });
                }
                *start = Some(s);
                out.push(Action::Send(Message::Ack(Ack {
                    run_id,
                    role: self.me.role,
                    start_unix_ns: s.start_unix_ns,
                })));
            }
            (State::Running { start, answered }, Input::Message(Message::Hello(h)))
                if h.run_id == run_id && h.role != self.me.role && !h.running =>
            {
                out.push(Action::Send(hello));
                *answered += 1;
                if h.role == Role::Emulator || checked.is_some_and(|c| c.is_ok()) {
                    tracing::info!("the {} (re)joins the run", h.role.name());
                    out.push(Action::Send(Message::Start(*start)));
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// What the state has come to at `now`: the start, a timeout, or the next phase.
    fn settle(&mut self, now: Now, out: &mut Vec<Action>) -> Result<Option<Start>, HandshakeError> {
        match &self.state {
            // A running slave (we are rejoining) answers its Hello and then the Start:
            // wait for the Start rather than fix a new one it would never acknowledge.
            State::Gathering { slave: true, slave_running, emulator, running, .. }
                if running.is_some() || (*emulator && !*slave_running) =>
            {
                if let Some(start) = running {
                    return Ok(Some(*start));
                }
                let State::Gathering { length: (step_ns, last_step), expect_slave, expect_emulator, .. } = self.state
                else {
                    unreachable!("matched above")
                };
                let start = Start { run_id: self.me.run_id, start_unix_ns: now.ns + START_LEAD_NS, step_ns, last_step };
                self.state = State::Starting { start, slave_ack: !expect_slave, emulator_ack: !expect_emulator };
                out.push(Action::Send(self.hello_message()));
                out.push(Action::Send(Message::Start(start)));
                Ok(None)
            }
            State::Gathering { deadline_ns, timeout_s, slave, .. } if now.ns > *deadline_ns => {
                let missing = if *slave { "the channel emulator" } else { "the slave" };
                Err(HandshakeError::Timeout(format!(
                    "{missing} did not answer within {timeout_s} s ({})",
                    self.heard()
                )))
            }
            State::Starting { start, slave_ack: true, emulator_ack: true } => Ok(Some(*start)),
            State::Starting { start, .. } if now.ns > start.start_unix_ns - START_LEAD_NS / 5 => {
                Err(HandshakeError::Timeout("the peers did not acknowledge the start instant in time".into()))
            }
            // Keep acknowledging until shortly before the start, in case an Ack was lost.
            State::Following { start: Some(s), .. } if now.ns > s.start_unix_ns - START_LEAD_NS / 5 => Ok(Some(*s)),
            State::Following { start: None, deadline_ns: Some(d), timeout_s, unsynchronised_start, .. }
                if now.ns > *d =>
            {
                let what = if *unsynchronised_start {
                    "the master answered no clock request"
                } else {
                    "no master started the run"
                };
                Err(HandshakeError::Timeout(format!("{what} within {timeout_s} s ({})", self.heard())))
            }
            _ => Ok(None),
        }
    }
}

#[cfg(test)]
mod tests;
