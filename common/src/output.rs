//! The files every runner writes: the per-step trace as CSV and the error summary as
//! JSON. Formatting only; the caller owns the writer.

use crate::gate::Verdict;
use crate::node::{Telemetry, UsedDelays};
use crate::sim::{ErrorSummary, Row};
use std::io::{self, Write};

/// The trace's columns, in order. Times and delays in seconds; NaN where a value does
/// not exist (predictions under no prediction, a delay before the first sample).
pub const TRACE_COLUMNS: &[&str] = &[
    "scheme",
    "t_s",
    "xm",
    "vm",
    "xs",
    "vs",
    "fh",
    "fe",
    "um",
    "us",
    "xm_r",
    "vm_r",
    "xs_r",
    "vs_r",
    "exm",
    "exs",
    "xmhat_m",
    "vmhat_m",
    "xshat_m",
    "vshat_m",
    "xmhat_s",
    "vmhat_s",
    "xshat_s",
    "vshat_s",
    "delay_m2s_s",
    "delay_s2m_s",
    "age_m2s_s",
    "age_s2m_s",
    "that_m_m2s_s",
    "that_m_s2m_s",
    "that_s_m2s_s",
    "that_s_s2m_s",
];

fn secs(ns: Option<i64>) -> f64 {
    ns.map_or(f64::NAN, |n| n as f64 * 1e-9)
}

/// Writes the header line.
pub fn write_trace_header(w: &mut impl Write) -> io::Result<()> {
    writeln!(w, "{}", TRACE_COLUMNS.join(","))
}

/// Writes one row; `scheme` is the scheme's file name.
pub fn write_trace_row(w: &mut impl Write, scheme: &str, r: &Row) -> io::Result<()> {
    let (m, s): (&Telemetry, &Telemetry) = (&r.master, &r.slave);
    let (um, us): (UsedDelays, UsedDelays) = (m.used, s.used);
    let values = [
        r.t_ns as f64 * 1e-9,
        m.x,
        m.v,
        s.x,
        s.v,
        m.force,
        s.force,
        m.u,
        s.u,
        r.target.xm,
        r.target.vm,
        r.target.xs,
        r.target.vs,
        r.exm(),
        r.exs(),
        m.xmhat,
        m.vmhat,
        m.xshat,
        m.vshat,
        s.xmhat,
        s.vmhat,
        s.xshat,
        s.vshat,
        r.delay_m2s_s,
        r.delay_s2m_s,
        secs(s.age_ns),
        secs(m.age_ns),
        secs(um.m2s_ns),
        secs(um.s2m_ns),
        secs(us.m2s_ns),
        secs(us.s2m_ns),
    ];
    w.write_all(scheme.as_bytes())?;
    for v in values {
        write!(w, ",{v}")?;
    }
    w.write_all(b"\n")
}

/// The error fields of one scheme as a JSON object.
pub fn errors_json(e: &ErrorSummary) -> serde_json::Value {
    serde_json::json!({ "rms_exm": e.rms_exm, "max_exm": e.max_exm, "rms_exs": e.rms_exs, "max_exs": e.max_exs })
}

/// The trace one side of a networked run writes, one row per step. `force` is Fh on the
/// master and Fe on the slave; `measured_delay_s` is receive time minus stamp of the
/// freshest received sample; `lateness_s` how late the step started after its deadline;
/// `compute_s` how long the step took; `safe` is 1 in safe mode, `epoch` the predictor
/// copies' epoch ([`crate::align`]); `clock_offset_s` the clock offset applied at the
/// step (this process's clock minus the master's, which is the reference: 0 on the
/// master) and `clock_offset_err_s` its error bound. Every time is on the master's clock.
pub const SIDE_TRACE_COLUMNS: &[&str] = &[
    "t_s",
    "x",
    "v",
    "force",
    "u",
    "xmhat",
    "vmhat",
    "xshat",
    "vshat",
    "age_in_s",
    "that_m2s_s",
    "that_s2m_s",
    "measured_delay_s",
    "lateness_s",
    "compute_s",
    "safe",
    "epoch",
    "clock_offset_s",
    "clock_offset_err_s",
];

/// One side-trace row (no newline).
pub fn side_trace_row(
    t: &Telemetry,
    measured_delay_ns: Option<i64>,
    lateness_ns: i64,
    compute_ns: i64,
    clock_offset_ns: Option<i64>,
    clock_offset_err_ns: Option<i64>,
) -> String {
    let values = [
        t.t_ns as f64 * 1e-9,
        t.x,
        t.v,
        t.force,
        t.u,
        t.xmhat,
        t.vmhat,
        t.xshat,
        t.vshat,
        secs(t.age_ns),
        secs(t.used.m2s_ns),
        secs(t.used.s2m_ns),
        secs(measured_delay_ns),
        lateness_ns as f64 * 1e-9,
        compute_ns as f64 * 1e-9,
        f64::from(u8::from(t.safe)),
        f64::from(t.epoch),
        secs(clock_offset_ns),
        secs(clock_offset_err_ns),
    ];
    values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")
}

const SIDE_TRACE_WIDTH: usize = 19;

/// A side-trace row read back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideRow {
    pub values: [f64; SIDE_TRACE_WIDTH],
}

impl SideRow {
    pub fn t_s(&self) -> f64 {
        self.values[0]
    }
    pub fn measured_delay_s(&self) -> f64 {
        self.values[12]
    }
    pub fn lateness_s(&self) -> f64 {
        self.values[13]
    }
    pub fn compute_s(&self) -> f64 {
        self.values[14]
    }
    pub fn clock_offset_s(&self) -> f64 {
        self.values[17]
    }
    pub fn clock_offset_err_s(&self) -> f64 {
        self.values[18]
    }

    /// The node's telemetry part, as recorded (delays rounded to ns).
    pub fn telemetry(&self) -> Telemetry {
        let v = &self.values;
        let ns = |s: f64| if s.is_nan() { None } else { Some((s * 1e9).round() as i64) };
        Telemetry {
            t_ns: (v[0] * 1e9).round() as i64,
            x: v[1],
            v: v[2],
            force: v[3],
            u: v[4],
            xmhat: v[5],
            vmhat: v[6],
            xshat: v[7],
            vshat: v[8],
            age_ns: ns(v[9]),
            used: UsedDelays { m2s_ns: ns(v[10]), s2m_ns: ns(v[11]) },
            safe: v[15] != 0.0,
            epoch: v[16] as u32,
        }
    }
}

/// Parses a side trace; a torn last line (a crash mid-write) is left out.
pub fn read_side_trace(text: &str) -> Result<Vec<SideRow>, String> {
    let mut lines = text.lines();
    let header = lines.next().ok_or("empty trace")?;
    if header != SIDE_TRACE_COLUMNS.join(",") {
        return Err(format!("unexpected trace header `{header}`"));
    }
    let mut rows = Vec::new();
    let complete = text.ends_with('\n');
    let all: Vec<&str> = lines.collect();
    for (i, line) in all.iter().enumerate() {
        let parsed: Result<Vec<f64>, _> = line.split(',').map(str::parse::<f64>).collect();
        match parsed {
            Ok(v) if v.len() == SIDE_TRACE_WIDTH => rows.push(SideRow { values: v.try_into().expect("a full row") }),
            _ if i + 1 == all.len() && !complete => break,
            _ => return Err(format!("trace line {}: `{line}` is not {} numbers", i + 2, SIDE_TRACE_COLUMNS.len())),
        }
    }
    Ok(rows)
}

/// The inbox a side writes: every message of its run it took in, with the step it was
/// judged at, its receive time (ns since the run's start) and its content. The `sync_*`
/// columns are the sample's [`crate::align::SyncInfo`]; `verdict` is the plausibility
/// gate's ([`crate::gate::Verdict::name`]: only `accepted` rows reach the node) and
/// `clock_err_ns` the receiver's clock offset bound it was judged with, so that replay
/// re-runs the gate on exactly the same inputs.
pub const INBOX_COLUMNS: &[&str] = &[
    "step",
    "recv_ns",
    "kind",
    "seq",
    "stamp_ns",
    "x",
    "v",
    "force",
    "delay_in_ns",
    "sync_epoch",
    "sync_safe",
    "sync_confirmed",
    "sync_proposal",
    "sync_resume_ns",
    "sync_z1",
    "sync_z2",
    "sync_z3",
    "sync_z4",
    "sync_z5",
    "sync_z6",
    "verdict",
    "clock_err_ns",
];

/// One inbox row for a received sample, with the gate's verdict on it.
pub fn inbox_sample_row(
    step: i64,
    recv_ns: i64,
    kind: &str,
    s: &crate::wire::WireSample,
    verdict: Verdict,
    clock_err_ns: i64,
) -> String {
    let y = &s.sync;
    let z = y.state.map(|v| v.to_string()).join(",");
    format!(
        "{step},{recv_ns},{kind},{},{},{},{},{},{},{},{},{},{},{},{z},{},{clock_err_ns}",
        s.seq,
        s.stamp_ns,
        s.x,
        s.v,
        s.force,
        s.delay_in_ns,
        y.epoch,
        u8::from(y.safe),
        u8::from(y.confirmed),
        y.proposal,
        y.resume_ns,
        verdict.name()
    )
}

/// One inbox row for an external operator force.
pub fn inbox_force_row(step: i64, recv_ns: i64, seq: u64, force_n: f64, verdict: Verdict) -> String {
    format!("{step},{recv_ns},force,{seq},0,0,0,{force_n},-1,0,0,0,0,0,0,0,0,0,0,0,{},0", verdict.name())
}

/// An inbox row read back.
#[derive(Debug, Clone, PartialEq)]
pub struct InboxRow {
    pub step: i64,
    pub recv_ns: i64,
    pub kind: String,
    pub sample: crate::wire::WireSample,
    pub verdict: Verdict,
    pub clock_err_ns: i64,
}

/// Parses an inbox; a torn last line is left out.
pub fn read_inbox(text: &str, run_id: u64) -> Result<Vec<InboxRow>, String> {
    let mut lines = text.lines();
    let header = lines.next().ok_or("empty inbox")?;
    if header != INBOX_COLUMNS.join(",") {
        return Err(format!("unexpected inbox header `{header}`"));
    }
    let complete = text.ends_with('\n');
    let all: Vec<&str> = lines.collect();
    let mut rows = Vec::new();
    for (i, line) in all.iter().enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let parsed = (|| -> Option<InboxRow> {
            if f.len() != INBOX_COLUMNS.len() {
                return None;
            }
            let mut state = [0.0; 6];
            for (z, text) in state.iter_mut().zip(&f[14..20]) {
                *z = text.parse().ok()?;
            }
            Some(InboxRow {
                step: f[0].parse().ok()?,
                recv_ns: f[1].parse().ok()?,
                kind: f[2].to_string(),
                sample: crate::wire::WireSample {
                    run_id,
                    seq: f[3].parse().ok()?,
                    stamp_ns: f[4].parse().ok()?,
                    x: f[5].parse().ok()?,
                    v: f[6].parse().ok()?,
                    force: f[7].parse().ok()?,
                    delay_in_ns: f[8].parse().ok()?,
                    sync: crate::align::SyncInfo {
                        epoch: f[9].parse().ok()?,
                        safe: f[10].parse::<u8>().ok()? != 0,
                        confirmed: f[11].parse::<u8>().ok()? != 0,
                        proposal: f[12].parse().ok()?,
                        resume_ns: f[13].parse().ok()?,
                        state,
                    },
                },
                verdict: Verdict::from_name(f[20])?,
                clock_err_ns: f[21].parse().ok()?,
            })
        })();
        match parsed {
            Some(r) => rows.push(r),
            None if i + 1 == all.len() && !complete => break,
            None => return Err(format!("inbox line {}: `{line}` is malformed", i + 2)),
        }
    }
    Ok(rows)
}
