//! Whether a networked run was degraded, and why, in words and in summary.json: how
//! long each side was in safe mode and for what reason (from its meta.json), which
//! process ended before the others, and what recording was lost. `teleop run` exits
//! with [`DEGRADED_EXIT_CODE`] when a run was degraded by something the user did not
//! schedule (blackouts given on the command line are scheduled).

use crate::launch::Options;
use crate::run::Endings;
use common::scenario::Scenario;

/// The exit code of `teleop run` and `teleop soak` for a degraded run.
pub const DEGRADED_EXIT_CODE: u8 = 3;

/// A run's health: the report for summary.json and the reasons it was degraded.
#[derive(Debug, Clone, Default)]
pub struct Health {
    pub report: serde_json::Value,
    /// One line each; empty when the run was not degraded.
    pub reasons: Vec<String>,
    /// Degraded runs whose every reason was a fault the user scheduled.
    pub excused: Vec<String>,
}

impl Health {
    pub fn degraded(&self) -> bool {
        !self.reasons.is_empty()
    }
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Assesses a finished run from its processes' endings and the sides' meta.json
/// (`Null` when a side wrote none); `emulator_report` says whether emulator.json exists.
pub fn assess(
    scenario: &Scenario,
    opts: &Options,
    endings: &Endings,
    master: &serde_json::Value,
    slave: &serde_json::Value,
    emulator_report: bool,
) -> Health {
    let mut h = Health::default();
    let start_ns = master["start_unix_ns"].as_i64().or_else(|| slave["start_unix_ns"].as_i64());
    let duration_s = scenario.duration_s;
    let mut processes = serde_json::Map::new();
    for (name, status, at_ns) in endings {
        let at_s = start_ns.map(|s| (at_ns - s) as f64 * 1e-9);
        let meta = match name.as_str() {
            "master" => Some(master),
            "slave" => Some(slave),
            _ => None,
        };
        let incomplete = meta.is_some_and(|m| m["completed"] != true);
        let before_end = at_s.is_some_and(|t| t < duration_s - 0.5);
        let early = status.as_deref() != Some("exit 0") || incomplete || (meta.is_none() && before_end);
        processes.insert(
            name.to_string(),
            serde_json::json!({ "ended": status, "at_s": at_s, "early": early, "completed": meta.map(|m| m["completed"].clone()) }),
        );
        if early {
            let when = at_s.map_or(String::new(), |t| format!(" at about {t:.1} s of {duration_s} s"));
            let how = status.as_deref().unwrap_or("did not end by itself and was killed");
            let what = if incomplete { ", its run incomplete" } else { "" };
            h.reasons.push(format!("{name} ended before the others{when} ({how}{what})"));
        }
    }
    if !emulator_report && !opts.direct {
        h.reasons.push("the channel emulator wrote no emulator.json".into());
    }
    let mut safe = serde_json::Map::new();
    let mut recording = serde_json::Map::new();
    for (role, m) in [("master", master), ("slave", slave)] {
        if m.is_null() {
            h.reasons.push(format!("the {role} wrote no meta.json"));
            continue;
        }
        let log = &m["safe_mode"];
        safe.insert(role.into(), log.clone());
        let total = f(&log["total_s"]);
        if total > 0.0 {
            let by: Vec<String> = log["by_reason"]
                .as_object()
                .map(|o| o.iter().map(|(k, v)| format!("{k} {:.3} s", f(v))).collect())
                .unwrap_or_default();
            let line = format!("the {role} was in safe mode for {total:.3} s ({})", by.join(", "));
            if opts.scheduled_outage() {
                h.excused.push(line + ", during a scheduled blackout");
            } else {
                h.reasons.push(line);
            }
        }
        recording.insert(role.into(), m["recording"].clone());
        for file in ["trace", "inbox"] {
            let r = &m["recording"][file];
            if r["rows_lost"].as_u64().unwrap_or(0) > 0 {
                h.reasons.push(format!(
                    "the {role} lost {} rows of its {file}.csv ({})",
                    r["rows_lost"],
                    r["error"].as_str().unwrap_or("the writer fell behind")
                ));
            }
        }
    }
    h.report = serde_json::json!({
        "degraded": h.degraded(),
        "reasons": h.reasons,
        "scheduled": h.excused,
        "safe_mode": safe,
        "processes": processes,
        "recording": recording,
    });
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(safe_s: f64, completed: bool) -> serde_json::Value {
        serde_json::json!({
            "start_unix_ns": 1_000_000_000i64, "completed": completed,
            "safe_mode": { "total_s": safe_s, "by_reason": { "stale": safe_s }, "episodes": [] },
            "recording": { "trace": { "rows_lost": 0 }, "inbox": { "rows_lost": 0 } },
        })
    }

    #[test]
    fn a_killed_emulator_and_safe_mode_degrade_a_run_a_scheduled_blackout_does_not() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-nominal.toml");
        let scenario = Scenario::load(&path).unwrap();
        let ok = |name: &str| (name.to_string(), Some("exit 0".to_string()), 1_000_000_000 + 21_000_000_000);
        let endings = vec![ok("channel-emulator"), ok("slave"), ok("master")];
        let h = assess(&scenario, &Options::default(), &endings, &meta(0.0, true), &meta(0.0, true), true);
        assert!(!h.degraded(), "{:?}", h.reasons);
        let mut killed = endings.clone();
        killed[0] = ("channel-emulator".into(), Some("killed by SIGKILL".into()), 1_000_000_000 + 3_000_000_000);
        let h = assess(&scenario, &Options::default(), &killed, &meta(17.2, true), &meta(17.25, true), false);
        assert_eq!(h.reasons[0], "channel-emulator ended before the others at about 3.0 s of 20 s (killed by SIGKILL)");
        assert!(
            h.reasons.iter().any(|r| r == "the slave was in safe mode for 17.250 s (stale 17.250 s)"),
            "{:?}",
            h.reasons
        );
        assert_eq!(h.report["processes"]["channel-emulator"]["early"], true);
        let blackout = Options { blackout_m2s: vec!["2:3".into()], ..Options::default() };
        let h = assess(&scenario, &blackout, &endings, &meta(1.5, true), &meta(1.5, true), true);
        assert!(!h.degraded() && h.excused.len() == 2, "{:?} {:?}", h.reasons, h.excused);
    }
}
