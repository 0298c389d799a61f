//! The JSON files a run's processes write about themselves, as types to read them back
//! into: each side's meta.json ([`crate::meta::Meta`]) and the emulator's emulator.json
//! ([`EmulatorSummary`]). serde_json writes a NaN as `null`; these types read it back
//! as NaN.

use anyhow::Context;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Reads a JSON file into its type; the error names the file and what is wrong.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} does not read", path.display()))
}

/// What the channel emulator writes to emulator.json at the end: each direction over
/// all runs, per run when it served several, each run's clock estimate and its CPU time.
/// Fields are in alphabetical order, the order the emulator has always written them in.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EmulatorSummary {
    /// Per run served, its final clock offset estimate: this clock minus that run's master's.
    pub clock: BTreeMap<String, ClockEstimate>,
    /// CPU time (user + system) of the emulator process, s.
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub cpu_s: f64,
    /// With an authentication key: control and clock messages without a valid code,
    /// ignored (absent before authentication existed: read as 0).
    #[serde(default)]
    pub ignored_unauthenticated: u64,
    pub m2s: LaneStats,
    /// Per run, present only when the emulator served more than one.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub runs: BTreeMap<String, RunLanes>,
    pub s2m: LaneStats,
}

/// One run's two directions.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunLanes {
    pub m2s: LaneStats,
    pub s2m: LaneStats,
}

/// What one direction took in and sent on, and how late it released samples (actual
/// minus scheduled publish, s; NaN without any).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LaneStats {
    /// Dropped by a `--blackout-*` window.
    pub blacked_out: u64,
    pub forwarded: u64,
    /// Dropped by the loss model.
    pub lost: u64,
    /// Samples of another run on this direction's key.
    pub other_run: u64,
    pub received: u64,
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub release_err_max_s: f64,
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub release_err_p50_s: f64,
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub release_err_p99_s: f64,
    /// With an authentication key: samples without a valid code, refused and not
    /// forwarded (absent before authentication existed: read as 0).
    #[serde(default)]
    pub unauthenticated: u64,
    pub undecodable: u64,
    /// Messages of this run that are not this direction's samples (absent before the
    /// emulator counted them: read as 0).
    #[serde(default)]
    pub wrong_kind: u64,
}

/// A clock offset estimate at the end of a run (NaN: none).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ClockEstimate {
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub err_s: f64,
    pub exchanges: u64,
    #[serde(deserialize_with = "common::output::null_as_nan")]
    pub offset_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A direction's stats as the emulator writes them (`serde_json::to_value` of its
    /// own struct, so a map with sorted keys).
    fn lane(n: u64, err_s: f64) -> serde_json::Value {
        serde_json::json!({
            "received": n + 4, "undecodable": 0, "other_run": 0, "lost": 1, "blacked_out": 3, "forwarded": n,
            "release_err_p50_s": err_s, "release_err_p99_s": err_s * 5.0, "release_err_max_s": err_s * 50.0,
            "wrong_kind": 2, "unauthenticated": 6,
        })
    }

    /// emulator.json as the emulator writes it (a `serde_json::Map`, its keys sorted):
    /// two runs, one without a clock estimate and one direction without samples.
    fn written() -> String {
        let report = serde_json::json!({
            "m2s": lane(20000, 2e-5), "s2m": lane(0, f64::NAN),
            "runs": { "a": { "m2s": lane(20000, 2e-5), "s2m": lane(0, f64::NAN) } },
            "clock": {
                "a": { "offset_s": -0.25, "err_s": 1e-5, "exchanges": 40 },
                "b": { "offset_s": f64::NAN, "err_s": f64::NAN, "exchanges": 0 },
            },
            "cpu_s": 1.5,
            "ignored_unauthenticated": 7,
        });
        serde_json::to_string_pretty(&report).unwrap()
    }

    #[test]
    fn emulator_json_reads_back_and_writes_the_same_bytes() {
        let written = written();
        let e: EmulatorSummary = serde_json::from_str(&written).unwrap();
        assert_eq!(e.m2s.forwarded, 20000);
        assert!(e.s2m.release_err_p99_s.is_nan() && e.clock["b"].offset_s.is_nan());
        assert_eq!(e.runs["a"].m2s, e.m2s);
        assert_eq!((e.m2s.unauthenticated, e.ignored_unauthenticated), (6, 7));
        assert_eq!(serde_json::to_string_pretty(&e).unwrap(), written);
        // A file from before authentication: its counts read as 0.
        let old = written.replace(",\n  \"ignored_unauthenticated\": 7", "").replace("\"unauthenticated\": 6,", "");
        let o: EmulatorSummary = serde_json::from_str(&old).unwrap();
        assert_eq!((o.m2s.unauthenticated, o.ignored_unauthenticated), (0, 0));
        // Through a `serde_json::Value` (how summary.json embeds it): the same again.
        assert_eq!(serde_json::to_string_pretty(&serde_json::to_value(&e).unwrap()).unwrap(), written);
        // One run: no `runs`.
        let one = EmulatorSummary { runs: BTreeMap::new(), ..e };
        assert!(!serde_json::to_string(&one).unwrap().contains("runs"));
        let back: EmulatorSummary = serde_json::from_str(&serde_json::to_string(&one).unwrap()).unwrap();
        assert!(back.runs.is_empty());
    }

    #[test]
    fn a_file_that_does_not_read_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("emulator.json");
        std::fs::write(&path, r#"{"cpu_s": 1}"#).unwrap();
        let e = format!("{:#}", read_json::<EmulatorSummary>(&path).unwrap_err());
        assert!(e.contains("emulator.json does not read: missing field `clock`"), "{e}");
        let e = format!("{:#}", read_json::<EmulatorSummary>(&dir.path().join("none.json")).unwrap_err());
        assert!(e.starts_with("cannot read "), "{e}");
    }

    #[test]
    fn meta_json_reads_back_with_its_nans() {
        let meta = crate::meta::Meta { clock_offset_s: f64::NAN, trace_every: 4, cpu_s: 0.5, ..Default::default() };
        let text = serde_json::to_string_pretty(&meta).unwrap();
        assert!(text.contains("\"clock_offset_s\": null"), "{text}");
        let back: crate::meta::Meta = serde_json::from_str(&text).unwrap();
        assert!(back.clock_offset_s.is_nan());
        assert_eq!((back.trace_every, back.cpu_s), (4, 0.5));
        assert_eq!(serde_json::to_string_pretty(&back).unwrap(), text);
    }
}
