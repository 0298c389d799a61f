//! This process's clock. [`now_unix_ns`] is the host's Unix time; [`LocalClock`] is what
//! every part of a process reads: that plus the artificial offset of `--clock-offset`
//! (for tests and demos). The run's common time is the master's clock, and
//! [`crate::clocksync`] estimates how far every other process's clock is from it.
//! Sleeping until an absolute deadline without drift is here too.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Now on the host's clock, ns since the Unix epoch.
pub fn now_unix_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64)
}

/// The clock a process reads: the host's Unix time plus an artificial offset (0 unless
/// `--clock-offset` says otherwise), ns.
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

/// How long before a deadline the thread stops sleeping and spins: even with the timer
/// slack at 1 ns (see [`precise_timers`]) a sleeper wakes some 20 µs late here.
const SPIN_NS: i64 = 60_000;

/// Asks the kernel to wake this thread's sleeps on time: Linux groups timer expiries by
/// up to 50 µs by default ("timer slack"), which is most of a real-time loop's lateness.
/// Best effort; elsewhere it does nothing.
pub fn precise_timers() {
    #[cfg(target_os = "linux")]
    let _ = nix::sys::prctl::set_timerslack(1);
}

/// Sleeps until `deadline_unix_ns` (absolute, host clock), then returns the time it woke.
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
        let clock = ClockArgs { clock_offset: -0.25 }.clock().unwrap();
        assert_eq!(clock.artificial_offset_ns, -250_000_000);
        let (before, read, after) = (now_unix_ns(), clock.now_ns(), now_unix_ns());
        assert!(before - 250_000_000 <= read && read <= after - 250_000_000);
        let woke = clock.sleep_until(read + 1_000_000);
        assert!(woke >= read + 1_000_000);
        for bad in [f64::NAN, f64::INFINITY, 86_401.0] {
            let e = ClockArgs { clock_offset: bad }.clock().unwrap_err().to_string();
            assert!(e.starts_with("--clock-offset: "), "{e}");
        }
    }
}
