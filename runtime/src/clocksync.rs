//! Clock synchronisation: the master's clock is the run's reference, and every other
//! process (the slave, the channel emulator) estimates its own clock's offset from it
//! with NTP's four-timestamp exchange, continuously, over Zenoh.
//!
//! A client sends a [`ClockRequest`] with `t1` (its clock) on `teleop/<run>/clock/request`;
//! the master's subscriber callback answers at once on `teleop/<run>/clock/reply` with
//! `t1` echoed, `t2` (its clock at the request's arrival) and `t3` (at the reply's
//! departure); the client's callback reads `t4` on arrival. Then (see [`Exchange`])
//!
//! - offset (this clock minus the master's) = ((t1 - t2) + (t4 - t3)) / 2, NTP's θ negated;
//! - round trip δ = (t4 - t1) - (t3 - t2), and the true offset is within δ/2 of the
//!   estimate whatever the asymmetry of the two paths.
//!
//! The [`ClockFilter`] keeps the last [`WINDOW`](ntp::WINDOW) exchanges (none older than
//! [`MAX_AGE_NS`](ntp::MAX_AGE_NS) but the newest) and uses the one with the smallest error bound
//! δ/2 + [`DRIFT_PPM`](ntp::DRIFT_PPM) × its age (NTP's clock filter picks the smallest δ; with the age
//! term a fresh exchange wins over an old one that was only slightly faster).
//! Requests go out every [`HANDSHAKE_PERIOD_MS`] until the run starts, every
//! [`RUN_PERIOD_MS`] during it.
//!
//! A process applies the estimate through a [`DisciplinedClock`]: reference time =
//! local time - offset. The first estimate is taken as it is (before the start: the
//! followers acknowledge the start instant only once they have one); later changes are
//! slewed at most [`SLEW_DIVISOR`](ntp::SLEW_DIVISOR)⁻¹ of the elapsed time (1 %: 10 µs per 1 ms step), so
//! the deadlines stay in order and reference time never goes backwards by more than one
//! step's slew.
//!
//! [`ntp`] holds the pure part (the exchange, the filter, the slew, the matching of
//! replies to requests), [`view`] the shared estimate and the loop's clock; this module
//! only moves their messages over Zenoh. With an authentication key (`crate::auth`) every
//! request and reply carries its code, and one without a valid code is ignored: a
//! stranger's reply cannot move the offset.

use crate::auth::Auth;
use crate::clock::LocalClock;
use crate::keys::Keys;
use crate::net::real_time_publisher;
use anyhow::anyhow;
use common::wire::{decode, encode, ClockReply, ClockRequest, Message, Role};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

pub mod ntp;
pub mod view;

pub use ntp::{ClientState, ClockFilter, Estimate, Exchange, Slew};
pub use view::{ClockView, DisciplinedClock};

/// Request period before the start (20 Hz) ...
pub const HANDSHAKE_PERIOD_MS: u64 = 50;
/// ... and during the run (10 Hz).
pub const RUN_PERIOD_MS: u64 = 100;

/// The master's side: answers every request from the subscriber's callback, at once.
#[derive(Debug)]
pub struct ClockServer {
    _requests: zenoh::pubsub::Subscriber<()>,
}

/// Starts answering the clients of run `run_id`; `view` must be the master's
/// ([`ClockView::reference`]) and counts the answers. With a key, only requests with a
/// valid code are answered, and every reply carries one.
pub async fn serve(
    session: &zenoh::Session,
    keys: &Keys,
    run_id: u64,
    view: &ClockView,
    auth: &Auth,
) -> anyhow::Result<ClockServer> {
    let publisher = real_time_publisher(session, keys.clock_reply()).await?;
    let (clock, answered) = (view.clock, view.answered.clone());
    let (auth, asked, replied) = (auth.clone(), auth.seal(&keys.clock_request()), auth.seal(&keys.clock_reply()));
    let requests = session
        .declare_subscriber(keys.clock_request())
        .callback(move |sample| {
            let t2_ns = clock.now_ns();
            if !auth.admits(&asked, &sample) {
                return;
            }
            if let Ok(Message::ClockRequest(r)) = decode(&sample.payload().to_bytes()) {
                if r.run_id == run_id {
                    let t3_ns = clock.now_ns();
                    let reply = ClockReply { run_id, role: r.role, seq: r.seq, t1_ns: r.t1_ns, t2_ns, t3_ns };
                    let _ = crate::auth::put(&publisher, &replied, encode(&Message::ClockReply(reply)));
                    answered.fetch_add(1, Ordering::Relaxed);
                }
            }
        })
        .await
        .map_err(|e| anyhow!("cannot subscribe to the clock requests: {e}"))?;
    Ok(ClockServer { _requests: requests })
}

/// A client's side: a task sending requests, a callback filing the replies. Stops when
/// dropped.
#[derive(Debug)]
pub struct ClockClient {
    view: ClockView,
    running: Arc<AtomicBool>,
    sender: tokio::task::JoinHandle<()>,
    _replies: zenoh::pubsub::Subscriber<()>,
}

impl ClockClient {
    /// The estimate, to share.
    pub fn view(&self) -> ClockView {
        self.view.clone()
    }

    /// The run has started: request at the run's rate from now on.
    pub fn set_running(&self) {
        self.running.store(true, Ordering::Relaxed);
    }
}

impl Drop for ClockClient {
    fn drop(&mut self) {
        self.sender.abort();
    }
}

/// Starts synchronising `role`'s clock with the master of run `run_id`. Call from
/// within the async runtime. With a key, every request carries its code and only
/// replies with a valid one are taken.
pub async fn client(
    session: &zenoh::Session,
    keys: &Keys,
    run_id: u64,
    role: Role,
    clock: LocalClock,
    auth: &Auth,
) -> anyhow::Result<ClockClient> {
    let state = Arc::new(Mutex::new(ClientState::default()));
    let view = ClockView::client(clock, state.clone());
    let replies = {
        let state = state.clone();
        let (auth, replied) = (auth.clone(), auth.seal(&keys.clock_reply()));
        session
            .declare_subscriber(keys.clock_reply())
            .callback(move |sample| {
                let t4_ns = clock.now_ns();
                if !auth.admits(&replied, &sample) {
                    return;
                }
                let Ok(Message::ClockReply(r)) = decode(&sample.payload().to_bytes()) else { return };
                if r.run_id != run_id || r.role != role {
                    return;
                }
                let mut s = state.lock().unwrap_or_else(|e| e.into_inner());
                s.reply(r.seq, r.t1_ns, r.t2_ns, r.t3_ns, t4_ns);
            })
            .await
            .map_err(|e| anyhow!("cannot subscribe to the clock replies: {e}"))?
    };
    let publisher = real_time_publisher(session, keys.clock_request()).await?;
    let running = Arc::new(AtomicBool::new(false));
    let asked = auth.seal(&keys.clock_request());
    let sender = {
        let running = running.clone();
        tokio::spawn(async move {
            for seq in 0u64.. {
                let t1_ns = clock.now_ns();
                state.lock().unwrap_or_else(|e| e.into_inner()).sent(seq, t1_ns);
                let request = encode(&Message::ClockRequest(ClockRequest { run_id, role, seq, t1_ns }));
                let attachment = asked.attachment(&request).map(|a| a.to_vec());
                let _ = publisher.put(request).attachment(attachment).await;
                let period = if running.load(Ordering::Relaxed) { RUN_PERIOD_MS } else { HANDSHAKE_PERIOD_MS };
                tokio::time::sleep(Duration::from_millis(period)).await;
            }
        })
    };
    Ok(ClockClient { view, running, sender, _replies: replies })
}

/// A process's part in the synchronisation: the master serves, the others are clients.
#[derive(Debug)]
pub enum ClockSync {
    Server(ClockServer, ClockView),
    Client(ClockClient),
}

impl ClockSync {
    /// Starts `role`'s part for run `run_id`: the master answers, anyone else asks;
    /// under `auth`'s key, if any.
    pub async fn start(
        session: &zenoh::Session,
        keys: &Keys,
        run_id: u64,
        role: Role,
        clock: LocalClock,
        auth: &Auth,
    ) -> anyhow::Result<Self> {
        Ok(if role == Role::Master {
            let view = ClockView::reference(clock);
            ClockSync::Server(serve(session, keys, run_id, &view, auth).await?, view)
        } else {
            ClockSync::Client(client(session, keys, run_id, role, clock, auth).await?)
        })
    }

    pub fn view(&self) -> ClockView {
        match self {
            ClockSync::Server(_, v) => v.clone(),
            ClockSync::Client(c) => c.view(),
        }
    }

    /// The run has started (see [`ClockClient::set_running`]).
    pub fn set_running(&self) {
        if let ClockSync::Client(c) = self {
            c.set_running();
        }
    }
}
