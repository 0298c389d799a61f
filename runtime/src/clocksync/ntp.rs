//! The pure part of the clock synchronisation (see [`super`]): NTP's four-timestamp
//! [`Exchange`], the [`ClockFilter`] that picks the best recent one, the [`Slew`] that
//! applies a changed estimate smoothly, and the [`ClientState`] that matches replies to
//! the requests sent. No clock, no socket: every time is passed in.

use std::collections::VecDeque;

/// Exchanges the filter keeps (NTP's clock filter keeps 8).
pub const WINDOW: usize = 8;
/// Exchanges older than this (on the client's clock) leave the window, except the newest.
pub const MAX_AGE_NS: i64 = 4_000_000_000;
/// Exchanges with a longer round trip are useless for a run's delays and are dropped.
pub const MAX_ROUND_TRIP_NS: i64 = 1_000_000_000;
/// How fast two clocks may drift apart, for the error bound's growth with age: NTP's
/// PHI, 15 ppm (15 µs per second).
pub const DRIFT_PPM: i64 = 15;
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

/// A client's requests in flight and the exchanges they gave: what the reply callback
/// and the request sender share.
#[derive(Debug, Default)]
pub struct ClientState {
    pub(crate) filter: ClockFilter,
    /// (seq, t1) of the last requests sent: a reply must match one.
    sent: VecDeque<(u64, i64)>,
}

impl ClientState {
    /// Request `seq` left at `t1_ns` (client's clock); the last 2 × [`WINDOW`] are kept.
    pub fn sent(&mut self, seq: u64, t1_ns: i64) {
        self.sent.push_back((seq, t1_ns));
        while self.sent.len() > 2 * WINDOW {
            self.sent.pop_front();
        }
    }

    /// A reply came in at `t4_ns` (client's clock): filed when it answers a request in
    /// flight (each once), else ignored. Returns whether the filter took it.
    pub fn reply(&mut self, seq: u64, t1_ns: i64, t2_ns: i64, t3_ns: i64, t4_ns: i64) -> bool {
        if !self.sent.contains(&(seq, t1_ns)) {
            return false;
        }
        self.sent.retain(|&(s, _)| s != seq);
        self.filter.add(Exchange { t1_ns, t2_ns, t3_ns, t4_ns })
    }

    /// The filter's estimate at the client's time `now_ns`.
    pub fn estimate(&self, now_ns: i64) -> Option<Estimate> {
        self.filter.estimate(now_ns)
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
    fn a_reply_counts_once_and_only_for_a_request_in_flight() {
        let mut c = ClientState::default();
        let e = exchange(250 * MS, 0, MS, 0, MS);
        assert!(!c.reply(0, e.t1_ns, e.t2_ns, e.t3_ns, e.t4_ns), "nothing was sent");
        c.sent(0, e.t1_ns);
        assert!(!c.reply(0, e.t1_ns + 1, e.t2_ns, e.t3_ns, e.t4_ns), "another request's t1 (forged or stale)");
        assert!(c.reply(0, e.t1_ns, e.t2_ns, e.t3_ns, e.t4_ns));
        assert!(!c.reply(0, e.t1_ns, e.t2_ns, e.t3_ns, e.t4_ns), "a duplicate");
        assert_eq!(c.estimate(e.t4_ns), Some(Estimate { offset_ns: 250 * MS, err_ns: MS + 1 }));
        // Only the last 2 × WINDOW requests are waited for.
        for seq in 1..=(2 * WINDOW as u64 + 1) {
            c.sent(seq, seq as i64);
        }
        assert!(!c.reply(1, 1, 1, 1, 2), "request 1 was given up");
        assert!(c.reply(2, 2, 2, 2, 3));
    }
}
