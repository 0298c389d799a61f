//! This process's clock. Everything a process schedules or stamps reads
//! [`now_unix_ns`]: `CLOCK_MONOTONIC` (`std::time::Instant`), mapped to Unix time once,
//! at the first reading. It never steps: a wall-clock step (an NTP step, a manual date
//! change, a VM resumed) changes only [`wall_unix_ns`], which nothing on the loop's path
//! reads. [`LocalClock`] adds the artificial offset of `--clock-offset`; the run's common
//! time is the master's such clock, and [`crate::clocksync`] estimates how far every
//! other process's is from it (from the same monotonic readings). Sleeping until an
//! absolute deadline without drift is here too; `--wall-step` steps the wall clock, for
//! tests. A loop reads time through the [`Clock`] trait, so that its unit tests can run
//! it on a [`ManualClock`].

use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The host's wall clock, ns since the Unix epoch, plus every `--wall-step` applied so far.
pub fn wall_unix_ns() -> i64 {
    let wall = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
    wall + WALL_STEP_NS.load(Ordering::Relaxed)
}

/// The injected wall-clock steps so far (a process has one wall clock).
static WALL_STEP_NS: AtomicI64 = AtomicI64::new(0);

/// Steps this process's wall clock by `step_ns` (fault injection for tests).
pub fn step_wall_clock(step_ns: i64) {
    WALL_STEP_NS.fetch_add(step_ns, Ordering::Relaxed);
}

/// The monotonic clock's origin and the wall-clock reading it was mapped to: of five
/// tries, the wall reading that took least between two monotonic ones (a preempted
/// reading would put this process's clock off by the preemption; the clock
/// synchronisation takes out what is left).
fn anchor() -> &'static (Instant, i64) {
    static ANCHOR: OnceLock<(Instant, i64)> = OnceLock::new();
    ANCHOR.get_or_init(|| {
        let mut best: Option<(Duration, Instant, i64)> = None;
        for _ in 0..5 {
            let before = Instant::now();
            let wall = wall_unix_ns();
            let gap = before.elapsed();
            if best.is_none_or(|(g, _, _)| gap < g) {
                best = Some((gap, before + gap / 2, wall));
            }
        }
        best.map_or_else(|| (Instant::now(), wall_unix_ns()), |(_, origin, wall)| (origin, wall))
    })
}

/// Now on this process's clock: the monotonic clock, ns, mapped to Unix time at the
/// first call. Never steps, never goes back.
pub fn now_unix_ns() -> i64 {
    let (origin, unix) = *anchor();
    unix + origin.elapsed().as_nanos() as i64
}

/// The wall clock minus this process's clock, ns: 0 at the first reading, then whatever
/// wall-clock steps (and slews) have happened since.
pub fn wall_minus_monotonic_ns() -> i64 {
    wall_unix_ns() - now_unix_ns()
}

/// The clock a process reads: its monotonic clock mapped to Unix time plus an
/// artificial offset (0 unless `--clock-offset` says otherwise), ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LocalClock {
    pub artificial_offset_ns: i64,
}

impl LocalClock {
    /// Now on this clock.
    pub fn now_ns(self) -> i64 {
        now_unix_ns() + self.artificial_offset_ns
    }

    /// Sleeps until `deadline_ns` on this clock, then returns the time it woke.
    pub fn sleep_until(self, deadline_ns: i64) -> i64 {
        sleep_until(deadline_ns - self.artificial_offset_ns) + self.artificial_offset_ns
    }
}

/// A clock a loop runs on: a reading and an absolute-deadline sleep, both in ns on the
/// same clock. The real ones are [`LocalClock`] and the disciplined clock of
/// [`crate::clocksync`]; tests use a [`ManualClock`].
pub trait Clock {
    /// Now on this clock.
    fn now_ns(&self) -> i64;
    /// Sleeps until `deadline_ns` on this clock, then returns the time it woke (never
    /// before the deadline).
    fn sleep_until(&self, deadline_ns: i64) -> i64;
}

impl Clock for LocalClock {
    fn now_ns(&self) -> i64 {
        LocalClock::now_ns(*self)
    }

    fn sleep_until(&self, deadline_ns: i64) -> i64 {
        LocalClock::sleep_until(*self, deadline_ns)
    }
}

/// For tests: a clock that moves only when told. A sleep jumps to its deadline (or
/// returns at once when the clock is already past it, as a late real sleep would);
/// clones share one time, so that a test can move it while a loop holds it.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    now_ns: Arc<AtomicI64>,
}

impl ManualClock {
    /// A clock that reads `now_ns`.
    pub fn new(now_ns: i64) -> Self {
        Self { now_ns: Arc::new(AtomicI64::new(now_ns)) }
    }

    /// Moves the clock on by `ns` (a stall, a slow send).
    pub fn advance(&self, ns: i64) {
        self.now_ns.fetch_add(ns, Ordering::Relaxed);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> i64 {
        self.now_ns.load(Ordering::Relaxed)
    }

    fn sleep_until(&self, deadline_ns: i64) -> i64 {
        self.now_ns.fetch_max(deadline_ns, Ordering::Relaxed).max(deadline_ns)
    }
}

/// A wall-clock step to inject: `step_ns` at `at_run_ns` of run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WallStep {
    pub step_ns: i64,
    pub at_run_ns: i64,
}

impl WallStep {
    /// Parses `SECONDS@RUN_TIME`, e.g. `2@3` or `-2@4.5`.
    pub fn parse(text: &str) -> Result<WallStep, WallStepError> {
        let bad = || WallStepError::Syntax(text.to_string());
        let (step, at) = text.split_once('@').ok_or_else(bad)?;
        let (step, at): (f64, f64) = (step.trim().parse().map_err(|_| bad())?, at.trim().parse().map_err(|_| bad())?);
        if !(step.is_finite() && step.abs() <= MAX_ARTIFICIAL_OFFSET_S && at.is_finite() && at >= 0.0) {
            return Err(WallStepError::OutOfRange(text.to_string()));
        }
        Ok(WallStep { step_ns: (step * 1e9).round() as i64, at_run_ns: (at * 1e9).round() as i64 })
    }
}

/// A `--wall-step` value that is not a step to inject; each variant holds the text.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WallStepError {
    #[error("expected SECONDS@RUN_TIME (e.g. -2@3), got `{0}`")]
    Syntax(String),
    #[error("the step must be within ±{MAX_ARTIFICIAL_OFFSET_S} s and the run time >= 0, got `{0}`")]
    OutOfRange(String),
}

/// Applies the scheduled wall-clock steps as the run time passes them.
#[derive(Debug, Clone, Default)]
pub struct WallSteps {
    pending: Vec<WallStep>,
    /// The steps applied so far, s.
    pub applied_s: Vec<f64>,
}

impl WallSteps {
    pub fn new(steps: &[WallStep]) -> Self {
        Self { pending: steps.to_vec(), applied_s: Vec::new() }
    }

    /// Applies every step due at run time `run_ns` (call once per loop turn).
    pub fn poll(&mut self, run_ns: i64) {
        if self.pending.is_empty() {
            return;
        }
        let (due, later): (Vec<WallStep>, Vec<WallStep>) = self.pending.iter().partition(|w| w.at_run_ns <= run_ns);
        self.pending = later;
        for w in due {
            step_wall_clock(w.step_ns);
            self.applied_s.push(w.step_ns as f64 * 1e-9);
            tracing::warn!(
                "fault injection: the wall clock stepped by {:+.3} s at t = {:.3} s (the loop runs on the monotonic clock)",
                w.step_ns as f64 * 1e-9,
                run_ns as f64 * 1e-9
            );
        }
    }
}

/// The largest `--clock-offset` accepted: a day.
pub const MAX_ARTIFICIAL_OFFSET_S: f64 = 86_400.0;

/// The clock flag of `master`, `slave` and `channel-emulator`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ClockArgs {
    /// For tests and demos only: add SECONDS (may be negative) to every reading of this
    /// process's clock, as if its host's clock were that far off. The clock
    /// synchronisation with the master should take it out of every stamp again (see
    /// clock_offset_s in the trace).
    #[arg(long = "clock-offset", value_name = "SECONDS", allow_negative_numbers = true, default_value_t = 0.0)]
    pub clock_offset: f64,
    /// For tests: step this process's wall clock by SECONDS when the run reaches
    /// RUN_TIME seconds (repeatable), as an NTP step or a manual date change would. The
    /// loop schedules on the monotonic clock and must neither stall nor burst.
    #[arg(long = "wall-step", value_name = "SECONDS@RUN_TIME", allow_hyphen_values = true, value_parser = WallStep::parse)]
    pub wall_steps: Vec<WallStep>,
}

impl ClockArgs {
    /// The clock these flags describe; the error names the flag.
    pub fn clock(&self) -> anyhow::Result<LocalClock> {
        let s = self.clock_offset;
        if !s.is_finite() || s.abs() > MAX_ARTIFICIAL_OFFSET_S {
            anyhow::bail!("--clock-offset: must be a number of seconds within ±{MAX_ARTIFICIAL_OFFSET_S}, got {s}");
        }
        Ok(LocalClock { artificial_offset_ns: (s * 1e9).round() as i64 })
    }
}

/// How long before a deadline the thread stops sleeping and spins: more than a sleep
/// wakes late with the timer slack at 1 ns ([`precise_timers`]), so that the wake-up
/// itself is on time.
pub const SPIN_NS: i64 = 60_000;

/// Asks the kernel to wake this thread's sleeps on time: Linux groups timer expiries by
/// up to 50 µs by default ("timer slack"), which a real-time loop would see as lateness.
/// Best effort; elsewhere it does nothing.
pub fn precise_timers() {
    #[cfg(target_os = "linux")]
    let _ = nix::sys::prctl::set_timerslack(1);
}

/// Sleeps until `deadline_unix_ns` (absolute, on [`now_unix_ns`], the monotonic clock),
/// then returns the time it woke. `std::thread::sleep` is a relative sleep on
/// `CLOCK_MONOTONIC`, so a wall-clock step changes neither the wait nor the wake.
pub fn sleep_until(deadline_unix_ns: i64) -> i64 {
    loop {
        let now = now_unix_ns();
        let left = deadline_unix_ns - now;
        if left <= 0 {
            return now;
        }
        if left > SPIN_NS {
            std::thread::sleep(Duration::from_nanos((left - SPIN_NS) as u64));
        } else {
            std::hint::spin_loop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flag_offsets_readings_and_rejects_nonsense() {
        let clock = ClockArgs { clock_offset: -0.25, wall_steps: vec![] }.clock().unwrap();
        assert_eq!(clock.artificial_offset_ns, -250_000_000);
        let (before, read, after) = (now_unix_ns(), clock.now_ns(), now_unix_ns());
        assert!(before - 250_000_000 <= read && read <= after - 250_000_000);
        let woke = clock.sleep_until(read + 1_000_000);
        assert!(woke >= read + 1_000_000);
        for bad in [f64::NAN, f64::INFINITY, 86_401.0] {
            let e = ClockArgs { clock_offset: bad, wall_steps: vec![] }.clock().unwrap_err().to_string();
            assert!(e.starts_with("--clock-offset: "), "{e}");
        }
    }

    #[test]
    fn a_manual_clock_moves_when_told_and_sleeps_to_the_deadline() {
        let clock = ManualClock::new(1_000);
        let shared = clock.clone();
        assert_eq!(Clock::now_ns(&clock), 1_000);
        assert_eq!(clock.sleep_until(1_500), 1_500);
        shared.advance(2_000);
        assert_eq!(clock.now_ns(), 3_500, "clones share one time");
        // Already past the deadline: wakes at once, late, and the clock stays put.
        assert_eq!(clock.sleep_until(2_000), 3_500);
        assert_eq!(clock.now_ns(), 3_500);
    }

    #[test]
    fn a_wall_clock_step_moves_the_wall_clock_only() {
        assert_eq!(WallStep::parse("-2@3.5"), Ok(WallStep { step_ns: -2_000_000_000, at_run_ns: 3_500_000_000 }));
        for bad in ["2", "x@1"] {
            assert_eq!(WallStep::parse(bad), Err(WallStepError::Syntax(bad.into())));
        }
        for bad in ["2@-1", "nan@1", "1e9@1"] {
            assert_eq!(WallStep::parse(bad), Err(WallStepError::OutOfRange(bad.into())));
        }
        let mut steps = WallSteps::new(&[WallStep { step_ns: 5_000_000_000, at_run_ns: 1_000 }]);
        let (wall0, mono0) = (wall_minus_monotonic_ns(), now_unix_ns());
        steps.poll(999);
        assert!(steps.applied_s.is_empty());
        steps.poll(1_000);
        steps.poll(2_000);
        assert_eq!(steps.applied_s, vec![5.0]);
        let jump = wall_minus_monotonic_ns() - wall0;
        assert!((jump - 5_000_000_000).abs() < 50_000_000, "the wall clock jumped {jump} ns");
        // The process clock went on as before: no jump, and a sleep is as long as asked.
        let mono1 = now_unix_ns();
        assert!(mono1 - mono0 < 1_000_000_000, "the monotonic clock did not follow the step");
        let woke = sleep_until(mono1 + 2_000_000);
        assert!(woke - mono1 >= 2_000_000 && woke - mono1 < 500_000_000);
        step_wall_clock(-5_000_000_000);
    }
}
