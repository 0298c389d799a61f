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
//! The [`ClockFilter`] keeps the last [`WINDOW`] exchanges (none older than
//! [`MAX_AGE_NS`] but the newest) and uses the one with the smallest error bound
//! δ/2 + [`DRIFT_PPM`] × its age (NTP's clock filter picks the smallest δ; with the age
//! term a fresh exchange wins over an old one that was only slightly faster).
//! Requests go out every [`HANDSHAKE_PERIOD_MS`] until the run starts, every
//! [`RUN_PERIOD_MS`] during it.
//!
//! A process applies the estimate through a [`DisciplinedClock`]: reference time =
//! local time - offset. The first estimate is taken as it is (before the start: the
//! followers acknowledge the start instant only once they have one); later changes are
//! slewed at most [`SLEW_DIVISOR`]⁻¹ of the elapsed time (1 %: 10 µs per 1 ms step), so
//! the deadlines stay in order and reference time never goes backwards by more than one
//! step's slew.

use crate::clock::LocalClock;
use crate::keys::Keys;
use anyhow::anyhow;
use common::wire::{decode, encode, ClockReply, ClockRequest, Message, Role};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// Exchanges the filter keeps (NTP's clock filter keeps 8).
pub const WINDOW: usize = 8;
/// Exchanges older than this (on the client's clock) leave the window, except the newest.
pub const MAX_AGE_NS: i64 = 4_000_000_000;
/// Exchanges with a longer round trip are useless for a run's delays and are dropped.
pub const MAX_ROUND_TRIP_NS: i64 = 1_000_000_000;
/// How fast two clocks may drift apart, for the error bound's growth with age: NTP's
/// PHI, 15 ppm (15 µs per second).
pub const DRIFT_PPM: i64 = 15;
/// Request period before the start (20 Hz) ...
pub const HANDSHAKE_PERIOD_MS: u64 = 50;
/// ... and during the run (10 Hz).
pub const RUN_PERIOD_MS: u64 = 100;
/// A change of the estimate is applied at most 1/SLEW_DIVISOR of the elapsed time.
pub const SLEW_DIVISOR: i64 = 100;

/// One request and its reply: `t1`, `t4` on the client's clock, `t2`, `t3` on the master's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exchange {
    pub t1_ns: i64,
    pub t2_ns: i64,
    pub t3_ns: i64,
    pub t4_ns: i64,
}

impl Exchange {
    /// The client's clock minus the master's: ((t1 - t2) + (t4 - t3)) / 2.
    pub fn offset_ns(&self) -> i64 {
        ((self.t1_ns - self.t2_ns) + (self.t4_ns - self.t3_ns)) / 2
    }

    /// The time on the wire, both ways: (t4 - t1) - (t3 - t2).
    pub fn round_trip_ns(&self) -> i64 {
        (self.t4_ns - self.t1_ns) - (self.t3_ns - self.t2_ns)
    }

    /// How far the true offset can be from [`Self::offset_ns`] at the client's time
    /// `now_ns`: half the round trip (rounded up, and half a ns for the integer
    /// division), plus the drift since `t4`.
    pub fn error_bound_ns(&self, now_ns: i64) -> i64 {
        (self.round_trip_ns() + 2) / 2 + (now_ns - self.t4_ns).max(0) / 1_000_000 * DRIFT_PPM
    }
}

/// An offset estimate and its error bound: the true offset is within
/// `offset_ns ± err_ns`. The offset is this clock minus the master's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Estimate {
    pub offset_ns: i64,
    pub err_ns: i64,
}

impl Estimate {
    /// The master's own: its clock is the reference.
    pub const REFERENCE: Estimate = Estimate { offset_ns: 0, err_ns: 0 };
}

/// The recent exchanges and the estimate they give (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct ClockFilter {
    window: VecDeque<Exchange>,
    accepted: u64,
    rejected: u64,
}

impl ClockFilter {
    /// Takes an exchange in; returns false (and keeps nothing) when it is not causal
    /// (negative round trip, reply before request) or too slow to be of use.
    pub fn add(&mut self, e: Exchange) -> bool {
        let rt = e.round_trip_ns();
        if e.t4_ns < e.t1_ns || e.t3_ns < e.t2_ns || !(0..=MAX_ROUND_TRIP_NS).contains(&rt) {
            self.rejected += 1;
            return false;
        }
        self.accepted += 1;
        self.window.push_back(e);
        while self.window.len() > WINDOW {
            self.window.pop_front();
        }
        while self.window.len() > 1 && self.window.front().is_some_and(|old| e.t4_ns - old.t4_ns > MAX_AGE_NS) {
            self.window.pop_front();
        }
        true
    }

    /// The estimate at the client's time `now_ns`: the exchange with the smallest
    /// error bound; `None` before the first exchange.
    pub fn estimate(&self, now_ns: i64) -> Option<Estimate> {
        self.window
            .iter()
            .map(|e| Estimate { offset_ns: e.offset_ns(), err_ns: e.error_bound_ns(now_ns) })
            .min_by_key(|e| e.err_ns)
    }

    /// Exchanges taken in and refused so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.accepted, self.rejected)
    }
}

/// Moves the applied offset towards a target no faster than 1/[`SLEW_DIVISOR`] of the
/// elapsed time; the first target is applied at once.
#[derive(Debug, Clone, Copy, Default)]
pub struct Slew {
    applied: Option<(i64, i64)>, // (offset, at), ns
}

impl Slew {
    /// The offset to apply at time `now_ns` (on the clock being corrected) when the
    /// estimate is `target_ns`.
    pub fn toward(&mut self, target_ns: i64, now_ns: i64) -> i64 {
        let offset = match self.applied {
            None => target_ns,
            Some((offset, at)) => {
                let max = (now_ns - at).max(0) / SLEW_DIVISOR;
                offset + (target_ns - offset).clamp(-max, max)
            }
        };
        self.applied = Some((offset, now_ns));
        offset
    }
}

#[derive(Debug, Default)]
struct ClientState {
    filter: ClockFilter,
    /// (seq, t1) of the last requests sent: a reply must match one.
    sent: VecDeque<(u64, i64)>,
}

/// What a process knows about its clock's offset from the master's; cheap to clone
/// and share with the real-time loop.
#[derive(Debug, Clone)]
pub struct ClockView {
    clock: LocalClock,
    /// `None` on the master: it is the reference.
    state: Option<Arc<Mutex<ClientState>>>,
    answered: Arc<AtomicU64>,
}

impl ClockView {
    /// The master's view: offset 0, exactly.
    pub fn reference(clock: LocalClock) -> Self {
        Self { clock, state: None, answered: Arc::default() }
    }

    pub fn local(&self) -> LocalClock {
        self.clock
    }

    /// The current estimate; `None` on a client before its first exchange.
    pub fn estimate(&self) -> Option<Estimate> {
        match &self.state {
            None => Some(Estimate::REFERENCE),
            Some(s) => s.lock().unwrap_or_else(|e| e.into_inner()).filter.estimate(self.clock.now_ns()),
        }
    }

    /// Exchanges used (a client) or requests answered (the master).
    pub fn exchanges(&self) -> u64 {
        match &self.state {
            None => self.answered.load(Ordering::Relaxed),
            Some(s) => s.lock().unwrap_or_else(|e| e.into_inner()).filter.counts().0,
        }
    }

    /// Now on the master's clock by the current estimate (the local clock before one).
    pub fn reference_now_ns(&self) -> i64 {
        self.clock.now_ns() - self.estimate().map_or(0, |e| e.offset_ns)
    }

    /// A clock for a loop: applies this view's estimate, slewed.
    pub fn disciplined(&self) -> DisciplinedClock {
        DisciplinedClock { view: self.clone(), slew: Slew::default(), applied: None }
    }
}

/// Local time converted to the master's, with the estimate applied smoothly: call
/// [`DisciplinedClock::update`] once per step (or loop turn); every conversion until the
/// next update uses the same offset.
#[derive(Debug)]
pub struct DisciplinedClock {
    view: ClockView,
    slew: Slew,
    applied: Option<Estimate>,
}

impl DisciplinedClock {
    /// Takes the view's current estimate in (slewed); returns the offset now applied
    /// and its error bound (the estimate's, plus what the slew has not applied yet).
    /// Never waits: while a reply is being filed it keeps the offset it has, so that a
    /// preempted callback holding the filter cannot hold up a real-time loop.
    pub fn update(&mut self) -> Option<Estimate> {
        let now_ns = self.view.clock.now_ns();
        let latest = match &self.view.state {
            None => Some(Estimate::REFERENCE),
            Some(state) => match state.try_lock() {
                Ok(s) => s.filter.estimate(now_ns),
                Err(std::sync::TryLockError::Poisoned(p)) => p.into_inner().filter.estimate(now_ns),
                Err(std::sync::TryLockError::WouldBlock) => return self.applied,
            },
        };
        if let Some(e) = latest {
            let offset_ns = self.slew.toward(e.offset_ns, now_ns);
            self.applied = Some(Estimate { offset_ns, err_ns: e.err_ns + (offset_ns - e.offset_ns).abs() });
        }
        self.applied
    }

    fn offset_ns(&self) -> i64 {
        self.applied.map_or(0, |e| e.offset_ns)
    }

    /// A local clock reading on the master's clock.
    pub fn to_reference(&self, local_ns: i64) -> i64 {
        local_ns - self.offset_ns()
    }

    /// A time on the master's clock on the local clock.
    pub fn to_local(&self, reference_ns: i64) -> i64 {
        reference_ns + self.offset_ns()
    }

    /// Now on the master's clock.
    pub fn now_ns(&self) -> i64 {
        self.to_reference(self.view.clock.now_ns())
    }

    /// Sleeps until `deadline_ns` on the master's clock; returns the time it woke, on
    /// the master's clock.
    pub fn sleep_until(&self, deadline_ns: i64) -> i64 {
        self.to_reference(self.view.clock.sleep_until(self.to_local(deadline_ns)))
    }
}

async fn fast_publisher(session: &zenoh::Session, key: String) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    // The same path as the samples: the offset error is half the paths' asymmetry.
    session
        .declare_publisher(key.clone())
        .priority(Priority::RealTime)
        .congestion_control(CongestionControl::Drop)
        .express(true)
        .await
        .map_err(|e| anyhow!("cannot declare the publisher on {key}: {e}"))
}

/// The master's side: answers every request from the subscriber's callback, at once.
#[derive(Debug)]
pub struct ClockServer {
    _requests: zenoh::pubsub::Subscriber<()>,
}

/// Starts answering the clients of run `run_id`; `view` must be the master's
/// ([`ClockView::reference`]) and counts the answers.
pub async fn serve(
    session: &zenoh::Session,
    keys: &Keys,
    run_id: u64,
    view: &ClockView,
) -> anyhow::Result<ClockServer> {
    let publisher = fast_publisher(session, keys.clock_reply()).await?;
    let (clock, answered) = (view.clock, view.answered.clone());
    let requests = session
        .declare_subscriber(keys.clock_request())
        .callback(move |sample| {
            let t2_ns = clock.now_ns();
            if let Ok(Message::ClockRequest(r)) = decode(&sample.payload().to_bytes()) {
                if r.run_id == run_id {
                    let t3_ns = clock.now_ns();
                    let reply = ClockReply { run_id, role: r.role, seq: r.seq, t1_ns: r.t1_ns, t2_ns, t3_ns };
                    let _ = publisher.put(encode(&Message::ClockReply(reply))).wait();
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
/// within the async runtime.
pub async fn client(
    session: &zenoh::Session,
    keys: &Keys,
    run_id: u64,
    role: Role,
    clock: LocalClock,
) -> anyhow::Result<ClockClient> {
    let state = Arc::new(Mutex::new(ClientState::default()));
    let view = ClockView { clock, state: Some(state.clone()), answered: Arc::default() };
    let replies = {
        let state = state.clone();
        session
            .declare_subscriber(keys.clock_reply())
            .callback(move |sample| {
                let t4_ns = clock.now_ns();
                let Ok(Message::ClockReply(r)) = decode(&sample.payload().to_bytes()) else { return };
                if r.run_id != run_id || r.role != role {
                    return;
                }
                let mut s = state.lock().unwrap_or_else(|e| e.into_inner());
                if s.sent.contains(&(r.seq, r.t1_ns)) {
                    s.sent.retain(|&(seq, _)| seq != r.seq);
                    s.filter.add(Exchange { t1_ns: r.t1_ns, t2_ns: r.t2_ns, t3_ns: r.t3_ns, t4_ns });
                }
            })
            .await
            .map_err(|e| anyhow!("cannot subscribe to the clock replies: {e}"))?
    };
    let publisher = fast_publisher(session, keys.clock_request()).await?;
    let running = Arc::new(AtomicBool::new(false));
    let sender = {
        let running = running.clone();
        tokio::spawn(async move {
            for seq in 0u64.. {
                let t1_ns = clock.now_ns();
                {
                    let mut s = state.lock().unwrap_or_else(|e| e.into_inner());
                    s.sent.push_back((seq, t1_ns));
                    while s.sent.len() > 2 * WINDOW {
                        s.sent.pop_front();
                    }
                }
                let _ = publisher.put(encode(&Message::ClockRequest(ClockRequest { run_id, role, seq, t1_ns }))).await;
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
    /// Starts `role`'s part for run `run_id`: the master answers, anyone else asks.
    pub async fn start(
        session: &zenoh::Session,
        keys: &Keys,
        run_id: u64,
        role: Role,
        clock: LocalClock,
    ) -> anyhow::Result<Self> {
        Ok(if role == Role::Master {
            let view = ClockView::reference(clock);
            ClockSync::Server(serve(session, keys, run_id, &view).await?, view)
        } else {
            ClockSync::Client(client(session, keys, run_id, role, clock).await?)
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

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    /// The client's clock is `offset` ahead of the master's; the request takes `up`,
    /// the master `serve`, the reply `down`; the request leaves at master time `at`.
    fn exchange(offset: i64, at: i64, up: i64, serve: i64, down: i64) -> Exchange {
        let t1_ns = at + offset;
        let t2_ns = at + up;
        let t3_ns = t2_ns + serve;
        Exchange { t1_ns, t2_ns, t3_ns, t4_ns: t3_ns + down + offset }
    }

    #[test]
    fn four_timestamps_by_hand() {
        // Client 250 ms ahead; 3 ms up, 0.5 ms in the master, 1 ms down. t1 = 1000 ms
        // (client), t2 = 753, t3 = 753.5 (master), t4 = 1004.5 (client):
        // offset = ((1000 - 753) + (1004.5 - 753.5)) / 2 = (247 + 251) / 2 = 249 ms,
        // round trip = 4.5 - 0.5 = 4 ms, bound 2 ms; the 1 ms error is the asymmetry
        // (1 - 3) / 2, inside the bound.
        let e = exchange(250 * MS, 750 * MS, 3 * MS, MS / 2, MS);
        assert_eq!((e.t1_ns, e.t2_ns, e.t3_ns, e.t4_ns), (1000 * MS, 753 * MS, 753 * MS + MS / 2, 1004 * MS + MS / 2));
        assert_eq!(e.offset_ns(), 249 * MS);
        assert_eq!(e.round_trip_ns(), 4 * MS);
        assert_eq!(e.error_bound_ns(e.t4_ns), 2 * MS + 1);
        // Symmetric paths: exact. A clock behind: negative.
        assert_eq!(exchange(-7 * MS, 0, 2 * MS, 5 * MS, 2 * MS).offset_ns(), -7 * MS);
        // The bound grows by 15 µs per second of age.
        assert_eq!(e.error_bound_ns(e.t4_ns + 2_000 * MS), 2 * MS + 1 + 30_000);
    }

    #[test]
    fn the_filter_uses_the_tightest_recent_exchange() {
        let mut f = ClockFilter::default();
        assert_eq!(f.estimate(0), None);
        // Ten exchanges 100 ms apart, all with the truth at 250 ms and 1 ms asymmetry
        // per ms of round trip beyond the first; the fastest is the 4th (round trip 1 ms).
        let trips = [5, 3, 4, 1, 6, 2, 7, 8, 9, 9];
        for (i, &rt) in trips.iter().enumerate() {
            assert!(f.add(exchange(250 * MS, i as i64 * 100 * MS, rt * MS, 0, 0)));
        }
        let now = 1_000 * MS + 250 * MS;
        let e = f.estimate(now).unwrap();
        // All up-path: offset = 250 - rt/2 ms; the window (last 8) still holds rt = 1.
        assert_eq!(e.offset_ns, 250 * MS - MS / 2);
        let age_ms = now - (3 * 100 * MS + MS + 250 * MS);
        assert_eq!(e.err_ns, MS / 2 + 1 + age_ms / MS * DRIFT_PPM);
        assert!((e.offset_ns - 250 * MS).abs() <= e.err_ns, "the truth is within the bound");
        // Two more push the rt = 1 exchange out: the best left is rt = 2.
        for i in 10..12 {
            f.add(exchange(250 * MS, i * 100 * MS, 9 * MS, 0, 0));
        }
        assert_eq!(f.estimate(now).unwrap().offset_ns, 250 * MS - MS);
        assert_eq!(f.window.len(), WINDOW);
        // An old exchange leaves once the newest is 4 s younger, the newest always stays.
        let mut g = ClockFilter::default();
        g.add(exchange(0, 0, MS, 0, 0));
        g.add(exchange(0, 5_000 * MS, 3 * MS, 0, 0));
        assert_eq!(g.window.len(), 1);
        assert_eq!(g.estimate(10_000 * MS).unwrap().offset_ns, -3 * MS / 2);
    }

    #[test]
    fn impossible_exchanges_are_refused() {
        let mut f = ClockFilter::default();
        let good = exchange(0, 0, MS, MS, MS);
        assert!(!f.add(Exchange { t4_ns: good.t1_ns - 1, ..good }), "reply before request");
        assert!(!f.add(Exchange { t3_ns: good.t2_ns - 1, ..good }), "master answered before asked");
        assert!(
            !f.add(Exchange { t2_ns: good.t2_ns - 5 * MS, t3_ns: good.t3_ns + 5 * MS, ..good }),
            "negative round trip"
        );
        assert!(!f.add(exchange(0, 0, 600 * MS, 0, 600 * MS)), "too slow");
        assert_eq!(f.counts(), (0, 4));
        assert!(f.add(good));
        assert_eq!(f.counts(), (1, 4));
    }

    #[test]
    fn the_slew_takes_the_first_estimate_then_moves_one_percent() {
        let mut s = Slew::default();
        assert_eq!(s.toward(250 * MS, 0), 250 * MS);
        // 1 ms later, a 1 ms change: 10 µs of it.
        assert_eq!(s.toward(251 * MS, MS), 250 * MS + 10_000);
        assert_eq!(s.toward(249 * MS, 2 * MS), 250 * MS);
        // 100 ms later the rest of a small change is applied in one go.
        assert_eq!(s.toward(250 * MS + 300_000, 102 * MS), 250 * MS + 300_000);
        // Time going backwards slews nothing.
        assert_eq!(s.toward(0, 0), 250 * MS + 300_000);
    }

    #[test]
    fn a_disciplined_clock_converts_both_ways() {
        let clock = LocalClock { artificial_offset_ns: 0 };
        let mut c = ClockView::reference(clock).disciplined();
        assert_eq!(c.update(), Some(Estimate::REFERENCE));
        assert_eq!(c.to_reference(5), 5);
        let state = Arc::new(Mutex::new(ClientState::default()));
        let view = ClockView { clock, state: Some(state.clone()), answered: Arc::default() };
        let mut c = view.disciplined();
        assert_eq!(c.update(), None, "nothing before an exchange");
        let now = clock.now_ns();
        state.lock().unwrap().filter.add(exchange(250 * MS, now - 250 * MS - 2 * MS, MS, 0, MS));
        let e = c.update().unwrap();
        assert_eq!(e.offset_ns, 250 * MS);
        assert_eq!(c.to_reference(1_000 * MS), 750 * MS);
        assert_eq!(c.to_local(750 * MS), 1_000 * MS);
        let ahead = c.now_ns() + MS;
        assert!(c.sleep_until(ahead) >= ahead);
        // While a reply is being filed the loop keeps what it has instead of waiting.
        let held = state.lock().unwrap();
        assert_eq!(c.update(), Some(e));
        drop(held);
    }
}
