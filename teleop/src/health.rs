//! Whether a networked run was degraded, and why, in words and in summary.json: how
//! long each side was in safe mode and for what reason (from its meta.json), which
//! process ended before the others, and what recording was lost. `teleop run` exits
//! with [`DEGRADED_EXIT_CODE`] when a run was degraded by something the user did not
//! schedule (blackouts given on the command line are scheduled).

use crate::launch::{Endings, Options};
use common::scenario::Scenario;
use runtime::meta::Meta;

/// The exit code of `teleop run` and `teleop soak` for a degraded run.
pub const DEGRADED_EXIT_CODE: u8 = runtime::program::DEGRADED_EXIT_CODE;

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
    /// Whether the run was degraded: it has a reason.
    pub fn degraded(&self) -> bool {
        !self.reasons.is_empty()
    }
}

/// Safe-mode time by reason in words, in the order summary.json lists the reasons (by name).
fn by_reason(log: &runtime::health::SafeLog) -> Vec<String> {
    let named = serde_json::json!(log.by_reason);
    let each = named.as_object().into_iter().flatten();
    each.map(|(k, v)| format!("{k} {:.3} s", v.as_f64().unwrap_or(f64::NAN))).collect()
}

/// Assesses a finished run from its processes' endings and the sides' meta.json
/// (`None` when a side wrote none); `emulator_report` says whether emulator.json exists.
pub fn assess(
    scenario: &Scenario,
    opts: &Options,
    endings: &Endings,
    master: Option<&Meta>,
    slave: Option<&Meta>,
    emulator_report: bool,
) -> Health {
    let mut h = Health::default();
    let processes = h.assess_endings(scenario.duration_s, endings, master, slave);
    if !emulator_report && !opts.direct {
        h.reasons.push("the channel emulator wrote no emulator.json".into());
    }
    let mut safe = serde_json::Map::new();
    let mut recording = serde_json::Map::new();
    for (role, m) in [("master", master), ("slave", slave)] {
        let Some(m) = m else {
            h.reasons.push(format!("the {role} wrote no meta.json"));
            continue;
        };
        safe.insert(role.into(), serde_json::json!(m.safe_mode));
        recording.insert(role.into(), serde_json::json!(m.recording));
        h.assess_side(role, m, opts.scheduled_outage());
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

impl Health {
    /// Judges how each process ended: early if its status is not a clean exit, its
    /// side's run is incomplete, or (the emulator) it ended half a second or more before
    /// the run's `duration_s`; each early one is a reason. Returns summary.json's
    /// `processes`.
    fn assess_endings(
        &mut self,
        duration_s: f64,
        endings: &Endings,
        master: Option<&Meta>,
        slave: Option<&Meta>,
    ) -> serde_json::Map<String, serde_json::Value> {
        let start_ns = master.or(slave).map(|m| m.start_unix_ns);
        let mut processes = serde_json::Map::new();
        for (name, status, at_ns) in endings {
            let at_s = start_ns.map(|s| (at_ns - s) as f64 * 1e-9);
            let (side, meta) = match name.as_str() {
                "master" => (true, master),
                "slave" => (true, slave),
                _ => (false, None),
            };
            let incomplete = side && meta.is_none_or(|m| !m.completed);
            let before_end = at_s.is_some_and(|t| t < duration_s - 0.5);
            let early = status.as_deref() != Some("exit 0") || incomplete || (!side && before_end);
            processes.insert(
                name.to_string(),
                serde_json::json!({ "ended": status, "at_s": at_s, "early": early, "completed": meta.map(|m| m.completed) }),
            );
            if early {
                let when = at_s.map_or(String::new(), |t| format!(" at about {t:.1} s of {duration_s} s"));
                let how = status.as_deref().unwrap_or("did not end by itself and was killed");
                let what = if incomplete { ", its run incomplete" } else { "" };
                self.reasons.push(format!("{name} ended before the others{when} ({how}{what})"));
            }
        }
        processes
    }

    /// Judges one side from its meta.json: time in safe mode is a reason (excused
    /// during a `scheduled` blackout), and so is every recording file that lost rows.
    fn assess_side(&mut self, role: &str, m: &Meta, scheduled: bool) {
        let log = &m.safe_mode;
        let total = log.total_s;
        if total > 0.0 {
            let by = by_reason(log);
            let line = format!("the {role} was in safe mode for {total:.3} s ({})", by.join(", "));
            if scheduled {
                self.excused.push(line + ", during a scheduled blackout");
            } else {
                self.reasons.push(line);
            }
        }
        let files = [("trace.csv", Some(&m.recording.trace)), ("inbox.csv", Some(&m.recording.inbox))];
        let mcap = [("trace.mcap", m.recording.mcap.as_ref())];
        for (file, r) in files.into_iter().chain(mcap).filter_map(|(f, r)| Some((f, r?))) {
            if r.rows_lost > 0 {
                self.reasons.push(format!(
                    "the {role} lost {} rows of its {file} ({})",
                    r.rows_lost,
                    r.error.as_deref().unwrap_or("the writer fell behind")
                ));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(safe_s: f64, completed: bool) -> Meta {
        let mut safe_mode = runtime::health::SafeLog::default();
        for k in 0..(safe_s * 1000.0).round() as i64 {
            safe_mode.step(k as f64 * 0.001, 0.001, Some(runtime::health::SafeReason::Stale));
        }
        Meta { start_unix_ns: 1_000_000_000, completed, safe_mode, ..Meta::default() }
    }

    #[test]
    fn a_killed_emulator_and_safe_mode_degrade_a_run_a_scheduled_blackout_does_not() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-nominal.toml");
        let scenario = Scenario::load(&path).unwrap();
        let ok = |name: &str| (name.to_string(), Some("exit 0".to_string()), 1_000_000_000 + 21_000_000_000);
        let endings = vec![ok("channel-emulator"), ok("slave"), ok("master")];
        let h = assess(&scenario, &Options::default(), &endings, Some(&meta(0.0, true)), Some(&meta(0.0, true)), true);
        assert!(!h.degraded(), "{:?}", h.reasons);
        let mut killed = endings.clone();
        killed[0] = ("channel-emulator".into(), Some("killed by SIGKILL".into()), 1_000_000_000 + 3_000_000_000);
        let h =
            assess(&scenario, &Options::default(), &killed, Some(&meta(17.2, true)), Some(&meta(17.25, true)), false);
        assert_eq!(h.reasons[0], "channel-emulator ended before the others at about 3.0 s of 20 s (killed by SIGKILL)");
        assert!(
            h.reasons.iter().any(|r| r == "the slave was in safe mode for 17.250 s (stale 17.250 s)"),
            "{:?}",
            h.reasons
        );
        assert_eq!(h.report["processes"]["channel-emulator"]["early"], true);
        let blackout = Options { blackout_m2s: vec!["2:3".into()], ..Options::default() };
        let h = assess(&scenario, &blackout, &endings, Some(&meta(1.5, true)), Some(&meta(1.5, true)), true);
        assert!(!h.degraded() && h.excused.len() == 2, "{:?} {:?}", h.reasons, h.excused);
        // A side that wrote no meta.json: its run counts as incomplete.
        let h = assess(&scenario, &Options::default(), &endings, Some(&meta(0.0, true)), None, true);
        assert!(h.reasons.iter().any(|r| r == "the slave wrote no meta.json"), "{:?}", h.reasons);
        assert!(h.reasons.iter().any(|r| r.starts_with("slave ended before") && r.ends_with("its run incomplete)")));
        assert_eq!(h.report["processes"]["slave"]["completed"], serde_json::Value::Null);
    }
}
