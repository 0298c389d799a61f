//! A side's recording: trace.csv, inbox.csv and the MCAP pieces (trace.mcap, trace.2.mcap,
//! ...) opened for the run (the CSV files continued after their last complete line when
//! the side rejoins, the MCAP in a new piece) and closed at its end.

use super::{SideConfig, Started};
use crate::mcap::pieces;
use crate::meta::Recording;
use crate::program::Failure;
use crate::record::tape::{self, Opening, Sink, Tape};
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
/// side rejoins) and the MCAP recording's first piece (a fresh run's `trace.mcap`, the
/// pieces of an earlier run in the folder removed; a rejoining side's next piece), as
/// `--trace` asks; a rejoining side resumes its plant at the last recorded position (of
/// trace.csv, or without one of the MCAP pieces), or at the scenario's initial one if
/// there is none.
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
        let last = match (format.csv(), joints) {
            (false, _) => last_mcap_positions(out, side.role, joints),
            (true, 1) => last_position(last.as_deref()).map(|x| vec![x]),
            (true, _) => last_positions(&out.join("trace.csv"), joints),
        };
        last.unwrap_or_else(|why| {
            tracing::warn!("{}: {why}: the plant resumes from the scenario's initial state", out.display());
            let master = side.role == Role::Master;
            side.setup.joints.iter().map(|j| if master { j.xm0 } else { j.xs0 }).collect()
        })
    });
    let tape = if format.mcap() { Some(open_tape(side, started)?) } else { None };
    let feed = || tape.as_ref().map(|t| t.feed());
    let sinks = Sinks { trace: Sink { csv: trace, mcap: feed() }, inbox: Sink { csv: inbox, mcap: feed() }, resume_x };
    Ok(Files { sinks, tape })
}

/// The side's MCAP recording from its first piece on, with the `side` metadata record.
fn open_tape(side: &SideConfig<'_>, started: &Started) -> anyhow::Result<Tape> {
    let (out, role, start) = (&side.out, side.role.name(), &started.start);
    let first = if started.rejoining {
        pieces::next(out)
    } else {
        let removed = pieces::remove_later(out)?;
        if removed > 0 {
            tracing::info!("{}: removed {removed} MCAP piece(s) of an earlier run", out.display());
        }
        1
    };
    let pairs = [("role", role), ("scheme", side.scheme.name()), ("run", &side.args.run)];
    let mut pairs: Vec<(String, String)> = pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    pairs.extend([
        ("start_unix_ns".into(), start.start_unix_ns.to_string()),
        ("step_ns".into(), start.step_ns.to_string()),
    ]);
    let opening = Opening {
        role: role.to_string(),
        pairs,
        scenario: std::fs::read(out.join("scenario.toml")).unwrap_or_default(),
        joint_names: crate::mcap::joint_names(&side.scenario, side.role),
    };
    Tape::create(out, first, opening, side.args.record.options())
}

/// Each joint's last position in the side's MCAP pieces (`--trace mcap`).
fn last_mcap_positions(out: &std::path::Path, role: Role, joints: usize) -> Result<Vec<f64>, String> {
    match pieces::last_trace_rows(out, role.name(), joints) {
        Ok(Some(rows)) => Ok(rows.iter().map(|r| r.x).collect()),
        Ok(None) => Err(format!("no MCAP piece has a complete chunk with a row of each of the {joints} joints")),
        Err(e) => Err(format!("{e:#}")),
    }
}

/// Closes the sinks and the MCAP file and says, for each file, how many rows it lost.
pub(super) fn close_recording(trace: Sink, inbox: Sink, tape: Option<Tape>) -> Recording {
    let (trace, inbox) = (trace.finish(), inbox.finish());
    let (mcap, mcap_pieces) = tape.map(Tape::finish).unzip();
    let recording = Recording { trace, inbox, mcap, mcap_pieces: mcap_pieces.unwrap_or_default() };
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
