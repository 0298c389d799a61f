//! A side's recording: trace.csv, inbox.csv and trace.mcap opened for the run (continued
//! after their last complete line when the side rejoins) and closed at its end.

use super::{SideConfig, Started};
use crate::meta::Recording;
use crate::program::Failure;
use crate::record::tape::{self, Sink, Tape};
use crate::record::Recorder;
use common::output::{InboxRow, Record, SideRow};
use common::wire::Role;

/// The recording a side writes to, opened for the run.
pub(super) struct Files {
    pub(super) sinks: Sinks,
    pub(super) tape: Option<Tape>,
}

/// The trace and inbox sinks the loop writes to, with the position the plant resumes
/// at when the side rejoins.
pub(super) struct Sinks {
    pub(super) trace: Sink,
    pub(super) inbox: Sink,
    /// Each joint's position, in joint order.
    pub(super) resume_x: Option<Vec<f64>>,
}

/// Opens trace.csv and inbox.csv (continued after their last complete line when the
/// side rejoins) and trace.mcap, as `--trace` asks; a rejoining side resumes its plant
/// at the last recorded position, or at the scenario's initial one if there is none.
pub(super) fn open_recording(side: &SideConfig<'_>, started: &Started) -> Result<Files, Failure> {
    let (out, rejoining) = (&side.out, started.rejoining);
    let format = side.args.scenario.trace;
    let csv = |name: &str, columns: &[&str]| -> anyhow::Result<(Option<Recorder<tape::Item>>, Option<String>)> {
        let path = out.join(name);
        Ok(match (format.csv(), rejoining) {
            (false, _) => (None, None),
            (true, true) => Recorder::append(&path, columns).map(|(r, last)| (Some(r), last))?,
            (true, false) => (Some(Recorder::create(&path, columns)?), None),
        })
    };
    let (trace, last) = csv("trace.csv", SideRow::columns())?;
    let (inbox, _) = csv("inbox.csv", InboxRow::columns())?;
    let joints = side.setup.joints.len();
    let resume_x = rejoining.then(|| {
        let last = match joints {
            1 => last_position(last.as_deref()).map(|x| vec![x]),
            _ => last_positions(&out.join("trace.csv"), joints),
        };
        last.unwrap_or_else(|why| {
            tracing::warn!("{}: {why}: the plant resumes from the scenario's initial state", out.display());
            let master = side.role == Role::Master;
            side.setup.joints.iter().map(|j| if master { j.xm0 } else { j.xs0 }).collect()
        })
    });
    let tape = if format.mcap() {
        let (role, start) = (side.role.name(), &started.start);
        let pairs = [("role", role), ("scheme", side.scheme.name()), ("run", &side.args.run)];
        let mut pairs: Vec<(String, String)> = pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        pairs.extend([
            ("start_unix_ns".into(), start.start_unix_ns.to_string()),
            ("step_ns".into(), start.step_ns.to_string()),
        ]);
        let scenario_text = std::fs::read(out.join("scenario.toml")).unwrap_or_default();
        let names = crate::mcap::joint_names(&side.scenario, side.role);
        Some(Tape::create_named(&tape::path_in(out, rejoining), role, pairs, &scenario_text, names)?)
    } else {
        None
    };
    let feed = || tape.as_ref().map(|t| t.feed());
    let sinks = Sinks { trace: Sink { csv: trace, mcap: feed() }, inbox: Sink { csv: inbox, mcap: feed() }, resume_x };
    Ok(Files { sinks, tape })
}

/// Closes the sinks and the MCAP file and says, for each file, how many rows it lost.
pub(super) fn close_recording(trace: Sink, inbox: Sink, tape: Option<Tape>) -> Recording {
    let (trace, inbox) = (trace.finish(), inbox.finish());
    let recording = Recording { trace, inbox, mcap: tape.map(Tape::finish) };
    let files = [
        ("trace.csv", Some(&recording.trace)),
        ("inbox.csv", Some(&recording.inbox)),
        ("trace.mcap", recording.mcap.as_ref()),
    ];
    for (name, r) in files.into_iter().filter_map(|(n, r)| Some((n, r?))) {
        if r.rows_lost > 0 {
            tracing::error!(
                "{name}: {} rows written, {} lost ({})",
                r.rows_written,
                r.rows_lost,
                r.error.as_deref().unwrap_or("the writer fell behind")
            );
        }
    }
    recording
}

/// The position in a side's last trace row, where a restarted plant resumes.
/// Each joint's last recorded position in the trace at `path` of a side of `joints`
/// joints.
fn last_positions(path: &std::path::Path, joints: usize) -> Result<Vec<f64>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read trace.csv: {e}"))?;
    let rows = SideRow::read(&text).map_err(|e| e.to_string())?;
    (0..joints)
        .map(|j| rows.iter().rev().find(|r| r.joint as usize == j).map(|r| r.x))
        .collect::<Option<Vec<f64>>>()
        .ok_or_else(|| format!("trace.csv lacks a row of one of the {joints} joints"))
}

pub(super) fn last_position(row: Option<&str>) -> Result<f64, String> {
    let row = row.ok_or("trace.csv has no rows")?;
    let rows = SideRow::read_rows(&format!("{row}\n"), 1).map_err(|e| format!("its last row: {}", e.why))?;
    rows.first().map(|r| r.x).ok_or_else(|| "trace.csv's last line is empty".into())
}
