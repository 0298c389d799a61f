//! The files every runner writes: the per-step trace as CSV and the error summary as
//! JSON. Formatting only; the caller owns the writer.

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
/// `compute_s` how long the step took; `clock_offset_s` the clock offset applied at the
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
    "clock_offset_s",
    "clock_offset_err_s",
];

/// Traces written before the clock columns existed have the first 15 columns.
const SIDE_TRACE_COLUMNS_WITHOUT_CLOCK: usize = 15;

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
        secs(clock_offset_ns),
        secs(clock_offset_err_ns),
    ];
    values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")
}

/// A side-trace row read back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideRow {
    pub values: [f64; 17],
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
    /// NaN in a trace from before the clock columns.
    pub fn clock_offset_s(&self) -> f64 {
        self.values[15]
    }
    pub fn clock_offset_err_s(&self) -> f64 {
        self.values[16]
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
            // Safe mode follows from the age and the bound; the trace does not repeat it.
            safe: false,
        }
    }
}

/// Parses a side trace; a torn last line (a crash mid-write) is left out. A trace from
/// before the clock columns reads with NaN there.
pub fn read_side_trace(text: &str) -> Result<Vec<SideRow>, String> {
    let mut lines = text.lines();
    let header = lines.next().ok_or("empty trace")?;
    let columns = if header == SIDE_TRACE_COLUMNS.join(",") {
        SIDE_TRACE_COLUMNS.len()
    } else if header == SIDE_TRACE_COLUMNS[..SIDE_TRACE_COLUMNS_WITHOUT_CLOCK].join(",") {
        SIDE_TRACE_COLUMNS_WITHOUT_CLOCK
    } else {
        return Err(format!("unexpected trace header `{header}`"));
    };
    let mut rows = Vec::new();
    let complete = text.ends_with('\n');
    let all: Vec<&str> = lines.collect();
    for (i, line) in all.iter().enumerate() {
        let parsed: Result<Vec<f64>, _> = line.split(',').map(str::parse::<f64>).collect();
        match parsed {
            Ok(mut v) if v.len() == columns => {
                v.resize(SIDE_TRACE_COLUMNS.len(), f64::NAN);
                rows.push(SideRow { values: v.try_into().expect("every column") })
            }
            _ if i + 1 == all.len() && !complete => break,
            _ => return Err(format!("trace line {}: `{line}` is not {columns} numbers", i + 2)),
        }
    }
    Ok(rows)
}

/// The inbox a side writes: every message it took in, with the step it was given to
/// the node at, its receive time (ns since the run's start) and its content.
pub const INBOX_COLUMNS: &[&str] = &["step", "recv_ns", "kind", "seq", "stamp_ns", "x", "v", "force", "delay_in_ns"];

/// One inbox row for a received sample.
pub fn inbox_sample_row(step: i64, recv_ns: i64, kind: &str, s: &crate::wire::WireSample) -> String {
    format!("{step},{recv_ns},{kind},{},{},{},{},{},{}", s.seq, s.stamp_ns, s.x, s.v, s.force, s.delay_in_ns)
}

/// One inbox row for an external operator force.
pub fn inbox_force_row(step: i64, recv_ns: i64, seq: u64, force_n: f64) -> String {
    format!("{step},{recv_ns},force,{seq},0,0,0,{force_n},-1")
}

/// An inbox row read back.
#[derive(Debug, Clone, PartialEq)]
pub struct InboxRow {
    pub step: i64,
    pub recv_ns: i64,
    pub kind: String,
    pub sample: crate::wire::WireSample,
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
            if f.len() != 9 {
                return None;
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
                },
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_side_trace_reads_back_with_its_clock_columns_and_without() {
        let t = Telemetry { t_ns: 2_000_000, x: 0.5, age_ns: Some(400_000_000), ..Telemetry::default() };
        let row = side_trace_row(&t, Some(401_000_000), 3_000, 4_000, Some(250_000_000), Some(150_000));
        let text = format!("{}\n{row}\n", SIDE_TRACE_COLUMNS.join(","));
        let rows = read_side_trace(&text).unwrap();
        assert_eq!(rows.len(), 1);
        let r = rows[0];
        let s = |ns: i64| ns as f64 * 1e-9; // what the writer computes; printed and parsed exactly
        assert_eq!(
            (r.t_s(), r.measured_delay_s(), r.lateness_s(), r.compute_s()),
            (s(2_000_000), s(401_000_000), s(3_000), s(4_000))
        );
        assert_eq!((r.clock_offset_s(), r.clock_offset_err_s()), (s(250_000_000), s(150_000)));
        assert_eq!(r.telemetry(), t);
        // A trace from before the clock columns: the same values, NaN for the clock.
        let old_header = SIDE_TRACE_COLUMNS[..15].join(",");
        let old_row: Vec<&str> = row.split(',').take(15).collect();
        let rows = read_side_trace(&format!("{old_header}\n{}\n", old_row.join(","))).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>(); // NaN == NaN
        assert_eq!(bits(&rows[0].values[..15]), bits(&r.values[..15]));
        assert!(rows[0].clock_offset_s().is_nan() && rows[0].clock_offset_err_s().is_nan());
        // Mixed widths are an error, not a guess.
        assert!(read_side_trace(&format!("{old_header}\n{row}\n")).is_err());
    }
}
