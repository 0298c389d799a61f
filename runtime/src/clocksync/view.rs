//! What a process knows about its clock's offset from the master's ([`ClockView`]),
//! and the loop's clock that applies it ([`DisciplinedClock`]). Both run on any
//! [`Clock`]: the process's [`LocalClock`], or a manual clock in tests.

use super::ntp::{ClientState, Estimate, Slew};
use crate::clock::{Clock, LocalClock};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// What a process knows about its clock's offset from the master's; cheap to clone
/// and share with the real-time loop.
#[derive(Debug, Clone)]
pub struct ClockView<C = LocalClock> {
    pub(super) clock: C,
    /// `None` on the master: it is the reference.
    state: Option<Arc<Mutex<ClientState>>>,
    pub(super) answered: Arc<AtomicU64>,
}

impl<C: Clock + Clone> ClockView<C> {
    /// The master's view: offset 0, exactly.
    pub fn reference(clock: C) -> Self {
        Self { clock, state: None, answered: Arc::default() }
    }

    /// A client's view of the exchanges filed in `state`.
    pub fn client(clock: C, state: Arc<Mutex<ClientState>>) -> Self {
        Self { clock, state: Some(state), answered: Arc::default() }
    }

    /// The current estimate; `None` on a client before its first exchange.
    pub fn estimate(&self) -> Option<Estimate> {
        match &self.state {
            None => Some(Estimate::REFERENCE),
            Some(s) => s.lock().unwrap_or_else(|e| e.into_inner()).estimate(self.clock.now_ns()),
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
    pub fn disciplined(&self) -> DisciplinedClock<C> {
        DisciplinedClock { view: self.clone(), slew: Slew::default(), applied: None }
    }
}

/// Local time converted to the master's, with the estimate applied smoothly: call
/// [`DisciplinedClock::update`] once per step (or loop turn); every conversion until the
/// next update uses the same offset. As a [`Clock`] it reads and sleeps on the master's
/// clock.
#[derive(Debug)]
pub struct DisciplinedClock<C = LocalClock> {
    view: ClockView<C>,
    slew: Slew,
    applied: Option<Estimate>,
}

impl<C: Clock + Clone> DisciplinedClock<C> {
    /// Takes the view's current estimate in (slewed); returns the offset now applied
    /// and its error bound (the estimate's, plus what the slew has not applied yet).
    /// Never waits: while a reply is being filed it keeps the offset it has, so that a
    /// preempted callback holding the filter cannot hold up a real-time loop.
    pub fn update(&mut self) -> Option<Estimate> {
        let now_ns = self.view.clock.now_ns();
        let latest = match &self.view.state {
            None => Some(Estimate::REFERENCE),
            Some(state) => match state.try_lock() {
                Ok(s) => s.estimate(now_ns),
                Err(std::sync::TryLockError::Poisoned(p)) => p.into_inner().estimate(now_ns),
                Err(std::sync::TryLockError::WouldBlock) => return self.applied,
            },
        };
        if let Some(e) = latest {
            let offset_ns = self.slew.toward(e.offset_ns, now_ns);
            self.applied = Some(Estimate { offset_ns, err_ns: e.err_ns + (offset_ns - e.offset_ns).abs() });
        }
        self.applied
    }

    /// A local clock reading on the master's clock.
    pub fn to_reference(&self, local_ns: i64) -> i64 {
        to_reference(self.applied, local_ns)
    }

    /// A time on the master's clock on the local clock.
    pub fn to_local(&self, reference_ns: i64) -> i64 {
        reference_ns + self.applied.map_or(0, |e| e.offset_ns)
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

/// A local clock reading on the master's clock, by the `applied` offset (none: as it is).
pub fn to_reference(applied: Option<Estimate>, local_ns: i64) -> i64 {
    local_ns - applied.map_or(0, |e| e.offset_ns)
}

impl<C: Clock + Clone> Clock for DisciplinedClock<C> {
    fn now_ns(&self) -> i64 {
        DisciplinedClock::now_ns(self)
    }

    fn sleep_until(&self, deadline_ns: i64) -> i64 {
        DisciplinedClock::sleep_until(self, deadline_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::super::ntp::Exchange;
    use super::*;
    use crate::clock::ManualClock;

    const MS: i64 = 1_000_000;

    #[test]
    fn a_disciplined_clock_converts_both_ways_and_sleeps_on_the_masters_clock() {
        let clock = ManualClock::new(10_000 * MS);
        let mut c = ClockView::reference(clock.clone()).disciplined();
        assert_eq!(c.update(), Some(Estimate::REFERENCE));
        assert_eq!(c.to_reference(5), 5);
        let state = Arc::new(Mutex::new(ClientState::default()));
        let view = ClockView::client(clock.clone(), state.clone());
        let mut c = view.disciplined();
        assert_eq!(c.update(), None, "nothing before an exchange");
        assert_eq!(view.reference_now_ns(), 10_000 * MS, "the local clock before an estimate");
        // This clock 250 ms ahead; 1 ms each way, the reply in just now.
        let e = Exchange { t1_ns: 9_998 * MS, t2_ns: 9_749 * MS, t3_ns: 9_749 * MS, t4_ns: 10_000 * MS };
        state.lock().unwrap().sent(0, e.t1_ns);
        assert!(state.lock().unwrap().reply(0, e.t1_ns, e.t2_ns, e.t3_ns, e.t4_ns));
        let applied = c.update().unwrap();
        assert_eq!(applied, Estimate { offset_ns: 250 * MS, err_ns: MS + 1 });
        assert_eq!(c.to_reference(1_000 * MS), 750 * MS);
        assert_eq!(c.to_local(750 * MS), 1_000 * MS);
        assert_eq!(c.now_ns(), 9_750 * MS);
        assert_eq!(view.reference_now_ns(), 9_750 * MS);
        // A sleep to 9760 ms on the master's clock is one to 10010 ms on this one.
        assert_eq!(c.sleep_until(9_760 * MS), 9_760 * MS);
        assert_eq!(clock.now_ns(), 10_010 * MS);
        assert_eq!(view.exchanges(), 1);
        // While a reply is being filed the loop keeps what it has instead of waiting.
        let held = state.lock().unwrap();
        assert_eq!(c.update(), Some(applied));
        drop(held);
    }

    #[test]
    fn a_changed_estimate_is_slewed_into_the_loops_clock() {
        let clock = ManualClock::new(0);
        let state = Arc::new(Mutex::new(ClientState::default()));
        let mut c = ClockView::client(clock.clone(), state.clone()).disciplined();
        let file = |seq: u64, offset: i64, t1: i64| {
            let mut s = state.lock().unwrap();
            s.sent(seq, t1);
            // Symmetric and instantaneous: the offset exactly, bound 1 ns.
            assert!(s.reply(seq, t1, t1 - offset, t1 - offset, t1));
        };
        file(0, 5 * MS, 0);
        assert_eq!(c.update().map(|e| e.offset_ns), Some(5 * MS), "the first estimate at once");
        // 10 ms later the estimate is 1 ms more: a tenth of a ms of it, and the rest in the
        // error bound.
        clock.advance(10 * MS);
        file(1, 6 * MS, 10 * MS);
        assert_eq!(c.update(), Some(Estimate { offset_ns: 5 * MS + MS / 10, err_ns: 1 + 9 * MS / 10 }));
    }
}
