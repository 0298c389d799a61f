//! One lane: one direction of one run, sans IO. It takes the bytes that came in on the
//! direction's key with their attachment, refuses those without a valid authentication
//! code when it has a key, keeps only that direction's samples of its run (master
//! samples master-to-slave, slave samples slave-to-master), drops those stamped in a
//! blackout window or lost, and holds the rest, attachment and all, in its delay line
//! until their release. Everything else is counted where it belongs: unauthenticated
//! samples, another run's samples, wrong-kind messages and undecodable bytes.
//! [`Lane::release_due`] hands out what is due, both to the release thread and, on
//! arrival, to the subscriber (the fast path).

use crate::summary::DirectionStats;
use common::auth::Seal;
use common::channel::{DelayLine, LossProcess};
use common::wire::{decode, Message};
use runtime::keys::Direction;

/// One message as it came in and as it goes out: the payload and the Zenoh attachment,
/// both forwarded unchanged.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    pub payload: Vec<u8>,
    pub attachment: Option<Vec<u8>>,
}

impl From<Vec<u8>> for Packet {
    /// A payload without an attachment.
    fn from(payload: Vec<u8>) -> Self {
        Self { payload, attachment: None }
    }
}

/// What a lane did with one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Without a valid authentication code (the lane has a key).
    Unauthenticated,
    /// Held in the delay line until its release.
    Queued,
    /// Stamped in a blackout window.
    BlackedOut,
    /// Dropped by the loss process.
    Lost,
    /// A sample of another run.
    OtherRun,
    /// This run's message, but not a sample of this direction.
    WrongKind,
    /// Not a message of this wire version.
    Undecodable,
}

/// One direction of one run.
#[derive(Debug)]
pub struct Lane {
    /// The run's id (`runtime::side::run_id`).
    pub id: u64,
    /// Which samples it carries.
    pub direction: Direction,
    /// The run's start, on its master's clock (0 until the handshake says).
    pub start: i64,
    /// What authenticates the direction's samples (off without a key).
    pub seal: Seal,
    pub line: DelayLine<Packet>,
    pub loss: LossProcess,
    /// Blackout windows, ns of run time.
    pub dark: Vec<(i64, i64)>,
    pub stats: DirectionStats,
}

impl Lane {
    pub fn new(
        id: u64,
        direction: Direction,
        line: DelayLine<Packet>,
        loss: LossProcess,
        dark: Vec<(i64, i64)>,
    ) -> Self {
        Self { id, direction, start: 0, seal: Seal::off(), line, loss, dark, stats: DirectionStats::default() }
    }

    /// The lane, refusing what `seal` does not authenticate.
    pub fn sealed(self, seal: Seal) -> Self {
        Self { seal, ..self }
    }

    /// Takes one message that came in on the direction's key, and counts it.
    pub fn receive(&mut self, packet: impl Into<Packet>) -> Admission {
        let packet = packet.into();
        self.stats.counts.received += 1;
        if self.seal.check(&packet.payload, packet.attachment.as_deref()).is_err() {
            self.stats.counts.unauthenticated += 1;
            return Admission::Unauthenticated;
        }
        let own = |m: &Message| match (self.direction, m) {
            (Direction::M2s, Message::Master(s)) | (Direction::S2m, Message::Slave(s)) => Some(s.stamp_ns),
            _ => None,
        };
        let admission = match decode(&packet.payload) {
            Ok(Message::Master(s) | Message::Slave(s)) if s.run_id != self.id => Admission::OtherRun,
            Ok(m) => match own(&m) {
                Some(stamp_ns) if self.dark.iter().any(|&(a, b)| (a..b).contains(&stamp_ns)) => Admission::BlackedOut,
                Some(_) if self.loss.lose() => Admission::Lost,
                Some(stamp_ns) => {
                    self.line.push(stamp_ns, packet);
                    Admission::Queued
                }
                None => Admission::WrongKind,
            },
            Err(_) => Admission::Undecodable,
        };
        let counter = match admission {
            Admission::Queued | Admission::Unauthenticated => None,
            Admission::BlackedOut => Some(&mut self.stats.counts.blacked_out),
            Admission::Lost => Some(&mut self.stats.counts.lost),
            Admission::OtherRun => Some(&mut self.stats.counts.other_run),
            Admission::WrongKind => Some(&mut self.stats.counts.wrong_kind),
            Admission::Undecodable => Some(&mut self.stats.counts.undecodable),
        };
        if let Some(c) = counter {
            *c += 1;
        }
        admission
    }

    /// Hands every sample due by `now_ns` (run time) to `publish` with its release time,
    /// earliest first, and counts it forwarded. The release thread calls it when a
    /// release falls due; the subscriber calls it right after [`Lane::receive`] (the fast
    /// path), so a sample already due when it arrives (zero delay, or a late arrival) goes
    /// out at once instead of waiting for the release thread to wake.
    /// `publish` sends one and returns how late it went out (ns after its release), which
    /// goes into the lane's release-error histogram.
    pub fn release_due(&mut self, now_ns: i64, mut publish: impl FnMut(i64, Packet) -> i64) -> usize {
        let mut n = 0;
        while let Some((release, packet)) = self.line.pop_due(now_ns) {
            let late_ns = publish(release, packet);
            self.stats.errors.add(late_ns);
            n += 1;
        }
        self.stats.counts.forwarded += n as u64;
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::channel::Loss;
    use common::wire::{encode, Hello, Role};
    use common::Sample;

    const RUN: u64 = 7;

    fn lane(direction: Direction, loss: Loss, dark: Vec<(i64, i64)>) -> Lane {
        let delay = common::scenario::Scenario::paper().delay_m2s;
        Lane::new(RUN, direction, DelayLine::new(delay, false), LossProcess::new(loss, 1), dark)
    }

    fn sample(run_id: u64, stamp_ns: i64) -> Sample {
        Sample {
            run_id,
            seq: 0,
            stamp_ns,
            delay_in_ns: -1,
            sync: Default::default(),
            joints: common::sample::PerJoint::from_buf([Default::default()]),
        }
    }

    #[test]
    fn a_lane_takes_only_its_own_directions_samples_of_its_run() {
        for (direction, own, other) in [
            (Direction::M2s, Message::Master(sample(RUN, 5)), Message::Slave(sample(RUN, 5))),
            (Direction::S2m, Message::Slave(sample(RUN, 5)), Message::Master(sample(RUN, 5))),
        ] {
            let mut l = lane(direction, Loss::None, vec![]);
            assert_eq!(l.receive(encode(&own)), Admission::Queued, "{direction:?}");
            assert_eq!(l.receive(encode(&other)), Admission::WrongKind, "{direction:?}: the other direction's sample");
            let hello = Hello { run_id: RUN, role: Role::Master, param_hash: 0, params: vec![], running: false };
            assert_eq!(l.receive(encode(&Message::Hello(hello))), Admission::WrongKind);
            let foreign = Message::Master(sample(RUN + 1, 5));
            assert_eq!(l.receive(encode(&foreign)), Admission::OtherRun);
            assert_eq!(l.receive(encode(&Message::Slave(sample(RUN + 1, 5)))), Admission::OtherRun);
            assert_eq!(l.receive(vec![0xff, 1, 2]), Admission::Undecodable);
            let s = &l.stats.counts;
            assert_eq!((s.received, s.wrong_kind, s.other_run, s.undecodable), (6, 2, 2, 1), "{direction:?}");
            assert_eq!((s.lost, s.blacked_out, l.line.len()), (0, 0, 1), "{direction:?}");
        }
    }

    #[test]
    fn blackouts_and_losses_are_counted_and_not_queued() {
        // Dark from 1 s to 2 s: a sample stamped 1 s is dropped, one stamped 2 s is not.
        let mut l = lane(Direction::M2s, Loss::None, vec![(1_000_000_000, 2_000_000_000)]);
        assert_eq!(l.receive(encode(&Message::Master(sample(RUN, 1_000_000_000)))), Admission::BlackedOut);
        assert_eq!(l.receive(encode(&Message::Master(sample(RUN, 2_000_000_000)))), Admission::Queued);
        assert_eq!((l.stats.counts.blacked_out, l.line.len()), (1, 1));
        // Bernoulli p = 1 loses every sample of the lane's direction, and only those.
        let mut l = lane(Direction::S2m, Loss::Bernoulli { p: 1.0 }, vec![]);
        assert_eq!(l.receive(encode(&Message::Slave(sample(RUN, 5)))), Admission::Lost);
        assert_eq!(l.receive(encode(&Message::Master(sample(RUN, 5)))), Admission::WrongKind);
        assert_eq!((l.stats.counts.lost, l.stats.counts.wrong_kind, l.line.len()), (1, 1, 0));
    }

    #[test]
    fn a_queued_sample_comes_out_unchanged_at_its_release() {
        let mut l = lane(Direction::M2s, Loss::None, vec![]);
        let bytes = encode(&Message::Master(sample(RUN, 0)));
        l.receive(bytes.clone());
        let release = l.line.next_release_ns().expect("queued");
        // paper-nominal: T(t) = 0.4 + 0.2 sin t read at the arrival: out at t - T(t) = 0.
        let t = release as f64 * 1e-9;
        assert!((t - 0.4 - 0.2 * t.sin()).abs() < 1e-8, "{t}");
        assert_eq!(l.line.pop_due(release - 1), None);
        assert_eq!(l.line.pop_due(release), Some((release, bytes.into())));
    }

    #[test]
    fn with_a_key_only_authenticated_samples_are_queued_and_their_code_goes_out_unchanged() {
        use common::auth::MacKey;
        let key = std::sync::Arc::new(MacKey::new(&[9; 32]));
        let mut l = lane(Direction::M2s, Loss::None, vec![]).sealed(Seal::new(Some(key.clone()), "teleop/r/m2s"));
        let bytes = encode(&Message::Master(sample(RUN, 0)));
        let signed =
            |scope: &str| Packet { payload: bytes.clone(), attachment: Some(key.sign(scope, &bytes).to_vec()) };
        let other_key = MacKey::new(&[8; 32]).sign("teleop/r/m2s", &bytes).to_vec();
        for refused in [
            Packet::from(bytes.clone()),
            signed("teleop/r/s2m"),
            signed("teleop/other/m2s"),
            Packet { payload: bytes.clone(), attachment: Some(other_key) },
            Packet { payload: bytes.clone(), attachment: Some(vec![1; 17]) },
        ] {
            assert_eq!(l.receive(refused), Admission::Unauthenticated);
        }
        assert_eq!(l.receive(signed("teleop/r/m2s")), Admission::Queued);
        let s = &l.stats.counts;
        assert_eq!((s.received, s.unauthenticated, s.undecodable, l.line.len()), (6, 5, 0, 1));
        let release = l.line.next_release_ns().expect("queued");
        assert_eq!(l.line.pop_due(release), Some((release, signed("teleop/r/m2s"))));
        // Without a key the attachment is forwarded as it came, whatever it is.
        let mut open = lane(Direction::M2s, Loss::None, vec![]);
        let odd = Packet { payload: bytes.clone(), attachment: Some(vec![0xee; 3]) };
        assert_eq!(open.receive(odd.clone()), Admission::Queued);
        let release = open.line.next_release_ns().expect("queued");
        assert_eq!(open.line.pop_due(release), Some((release, odd)));
    }

    use proptest::prelude::*;

    /// Decodes what a lane hands out into `(now, release, seq)`.
    fn released(out: &mut Vec<(i64, i64, u64)>, now: i64) -> impl FnMut(i64, Packet) -> i64 + '_ {
        move |release, packet| {
            let Ok(Message::Master(s)) = decode(&packet.payload) else { panic!("not a master sample") };
            out.push((now, release, s.seq));
            now - release
        }
    }

    proptest! {
        /// The fast path and the release thread together, over random stamps, arrival
        /// lateness, profiles (constant or sine, with or without jitter, both
        /// conventions), order preservation and wake-ups: every queued sample comes out
        /// exactly once, never before its release time, and at the first call at or after
        /// both its arrival and its release (none is held back).
        #[test]
        fn nothing_is_released_early_twice_or_late(
            gaps in proptest::collection::vec(0i64..3_000_000, 1..120),
            lateness in proptest::collection::vec(0i64..50_000_000, 120),
            wakes in proptest::collection::vec(0i64..4_000_000, 1..400),
            mean_ms in 0i64..300,
            amplitude_ms in 0i64..100,
            jitter_ms in 0i64..20,
            departure in any::<bool>(),
            preserve_order in any::<bool>(),
        ) {
            use common::delay::{ChannelDelay, DelayConvention, DelayProfile, DelayShape, Jitter};
            let amplitude_ms = amplitude_ms.min(mean_ms);
            let shape = if amplitude_ms == 0 {
                DelayShape::Constant { delay_s: mean_ms as f64 * 1e-3 }
            } else {
                // omega = 1 rad/s keeps T' < 1 (the arrival reading's condition).
                DelayShape::Sine { mean_s: mean_ms as f64 * 1e-3, amplitude_s: amplitude_ms as f64 * 1e-3, omega_rad_s: 1.0, phase_rad: 0.0 }
            };
            let jitter = (jitter_ms > 0 && jitter_ms <= mean_ms - amplitude_ms)
                .then_some(Jitter { bound_s: jitter_ms as f64 * 1e-3, seed: 3 });
            let convention = if departure { DelayConvention::Departure } else { DelayConvention::Arrival };
            let delay = ChannelDelay::new(DelayProfile { shape, jitter }, convention);
            let line = DelayLine::new(delay, preserve_order);
            let mut l = Lane::new(RUN, Direction::M2s, line, LossProcess::new(Loss::None, 1), vec![]);
            // Arrivals: stamps increase by `gaps`, each arrives `lateness` after its stamp
            // (the subscriber: receive, then release what is due); the release thread
            // wakes at the `wakes` instants. Events in time order.
            let mut stamp = 0i64;
            let mut events: Vec<(i64, Option<(u64, i64)>)> = Vec::new();
            let mut arrived = std::collections::HashMap::new();
            for (k, gap) in gaps.iter().enumerate() {
                stamp += gap;
                events.push((stamp + lateness[k], Some((k as u64, stamp))));
                arrived.insert(k as u64, stamp + lateness[k]);
            }
            let mut t = 0;
            for w in &wakes {
                t += w;
                events.push((t, None));
            }
            events.sort_by_key(|e| e.0);
            let mut out = Vec::new();
            for &(now, arrival) in &events {
                if let Some((seq, stamp_ns)) = arrival {
                    let bytes = encode(&Message::Master(Sample { seq, ..sample(RUN, stamp_ns) }));
                    prop_assert_eq!(l.receive(bytes), Admission::Queued);
                }
                l.release_due(now, released(&mut out, now));
            }
            // What is left goes at the end, as the release thread drains its lines.
            let end = events.last().map_or(0, |e| e.0) + 10_000_000_000;
            l.release_due(end, released(&mut out, end));
            let calls: Vec<i64> = events.iter().map(|e| e.0).chain([end]).collect();
            let mut seen = std::collections::HashSet::new();
            for &(now, release, seq) in &out {
                prop_assert!(seen.insert(seq), "sample {} released twice", seq);
                prop_assert!(now >= release, "sample {} out at {} before its release {}", seq, now, release);
                let first = calls.iter().copied().find(|&c| c >= release.max(arrived[&seq]));
                prop_assert_eq!(Some(now), first, "sample {} held back", seq);
            }
            prop_assert_eq!(seen.len(), gaps.len(), "every sample out once");
            prop_assert_eq!(l.stats.counts.forwarded, gaps.len() as u64);
        }
    }
}
