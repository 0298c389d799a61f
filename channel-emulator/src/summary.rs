//! The per-direction figures the emulator writes to `emulator.json`
//! ([`runtime::report::EmulatorSummary`], the one type it is written from and read back
//! into): what each direction received and what became of it, and its release error
//! (actual minus scheduled publish time).

use runtime::health::Lateness;
use runtime::report::LaneStats;

/// One direction's counts and its release errors in a histogram (constant memory), of
/// one run or summed over all runs.
#[derive(Debug, Default, Clone)]
pub struct DirectionStats {
    /// The counts; the release-error fields are filled in by [`DirectionStats::finish`].
    pub counts: LaneStats,
    pub errors: Lateness,
}

impl DirectionStats {
    /// Adds another lane's counts and release errors in.
    pub fn absorb(&mut self, o: &DirectionStats) {
        let (c, n) = (&mut self.counts, &o.counts);
        c.received += n.received;
        c.undecodable += n.undecodable;
        c.unauthenticated += n.unauthenticated;
        c.other_run += n.other_run;
        c.wrong_kind += n.wrong_kind;
        c.lost += n.lost;
        c.blacked_out += n.blacked_out;
        c.forwarded += n.forwarded;
        self.errors.merge(&o.errors);
    }

    /// The figures as written: the counts with the release-error percentiles read off
    /// the histogram (NaN without any release).
    pub fn finish(&self) -> LaneStats {
        LaneStats {
            release_err_p50_s: self.errors.quantile_s(0.5),
            release_err_p99_s: self.errors.quantile_s(0.99),
            release_err_max_s: self.errors.max_s(),
            ..self.counts.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figures_sum_over_lanes_and_are_written_by_name() {
        let counts = LaneStats { received: 3, other_run: 1, wrong_kind: 1, forwarded: 1, ..Default::default() };
        let mut lane = DirectionStats { counts, ..Default::default() };
        lane.errors.add(1_000);
        let mut all = DirectionStats::default();
        all.absorb(&lane);
        all.absorb(&lane);
        let all = all.finish();
        assert_eq!((all.received, all.other_run, all.wrong_kind, all.forwarded), (6, 2, 2, 2));
        // Two release errors of 1 us (1000 ns), in the histogram's 1 us bins.
        let one_us = 1_000.0 * 1e-9;
        assert_eq!((all.release_err_p50_s, all.release_err_max_s), (one_us, one_us));
        let json = serde_json::to_value(&all).unwrap();
        assert_eq!((json["wrong_kind"].as_u64(), json["other_run"].as_u64()), (Some(2), Some(2)));
    }

    #[test]
    fn a_direction_without_releases_reads_nan_and_is_written_as_null() {
        let none = DirectionStats::default().finish();
        assert!(none.release_err_p50_s.is_nan() && none.release_err_max_s.is_nan());
        let json = serde_json::to_value(&none).unwrap();
        assert!(json["release_err_p99_s"].is_null());
    }
}
