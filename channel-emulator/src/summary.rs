//! The per-direction figures the emulator writes to `emulator.json`: what it received
//! and what became of it, and its release error (actual minus scheduled publish time).

use serde::Serialize;

/// One direction's figures (of one run, or summed over all runs).
#[derive(Debug, Default, Serialize)]
pub struct DirectionStats {
    /// Messages that came in on the direction's key.
    pub received: u64,
    /// Bytes that were no message of this wire version.
    pub undecodable: u64,
    /// Samples of another run.
    pub other_run: u64,
    /// Messages of this run that are not this direction's samples (a slave sample on
    /// the master-to-slave key, a Hello, ...): never forwarded.
    pub wrong_kind: u64,
    /// Samples the loss process dropped.
    pub lost: u64,
    /// Samples stamped in a blackout window.
    pub blacked_out: u64,
    /// Samples published on the receiving side's key.
    pub forwarded: u64,
    /// Release error (actual minus scheduled publish time), median, s.
    pub release_err_p50_s: f64,
    pub release_err_p99_s: f64,
    pub release_err_max_s: f64,
    /// Release errors in a histogram (`runtime::health::Lateness`): constant memory.
    #[serde(skip)]
    pub errors: runtime::health::Lateness,
}

impl DirectionStats {
    /// Adds another lane's counts and release errors in.
    pub fn absorb(&mut self, o: &DirectionStats) {
        self.received += o.received;
        self.undecodable += o.undecodable;
        self.other_run += o.other_run;
        self.wrong_kind += o.wrong_kind;
        self.lost += o.lost;
        self.blacked_out += o.blacked_out;
        self.forwarded += o.forwarded;
        self.errors.merge(&o.errors);
    }

    /// Reads the release-error percentiles off the histogram.
    pub fn finish(&mut self) {
        self.release_err_p50_s = self.errors.quantile_s(0.5);
        self.release_err_p99_s = self.errors.quantile_s(0.99);
        self.release_err_max_s = self.errors.max_s();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figures_sum_over_lanes_and_are_written_by_name() {
        let mut lane = DirectionStats { received: 3, other_run: 1, wrong_kind: 1, forwarded: 1, ..Default::default() };
        lane.errors.add(1_000);
        let mut all = DirectionStats::default();
        all.absorb(&lane);
        all.absorb(&lane);
        all.finish();
        assert_eq!((all.received, all.other_run, all.wrong_kind, all.forwarded), (6, 2, 2, 2));
        // Two release errors of 1 us (1000 ns), in the histogram's 1 us bins.
        let one_us = 1_000.0 * 1e-9;
        assert_eq!((all.release_err_p50_s, all.release_err_max_s), (one_us, one_us));
        let json = serde_json::to_value(&all).unwrap();
        assert_eq!((json["wrong_kind"].as_u64(), json["other_run"].as_u64()), (Some(2), Some(2)));
        assert!(json.get("errors").is_none(), "the histogram stays out of emulator.json");
    }
}
