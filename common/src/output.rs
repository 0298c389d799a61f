//! The files every runner writes: the per-step traces, the inbox, the emulator's
//! releases, the comparisons and the transparency estimates as CSV, one typed row per
//! line ([`Record`]), and the error summary as JSON. Formatting only; the caller owns the
//! writer.
//!
//! Every record is a flat serde struct: its field names are the header, in order, and
//! the header is the format's version (docs/src/reference/files.md). Numbers are written in
//! Rust's `Display` form, the shortest digits that read back to the same `f64`, never
//! with an exponent; flags as `0`/`1`. Times and delays in seconds unless the column
//! says `_ns`; NaN where a value does not exist (predictions under no prediction, a
//! delay before the first sample). A line is made by the serializer of `line`, straight
//! into bytes, its numbers by [`number`]; the csv crate reads them back.

mod compare;
mod inbox;
mod line;
pub mod number;
mod release;
mod side;
mod suite;
pub mod topics;
mod trace;
mod transparency;

pub use compare::{CompareCell, CompareJointRow, CompareRow};
pub use inbox::InboxRow;
pub use release::ReleaseRow;
pub use side::SideRow;
pub use suite::ContactTraceRow;
pub use topics::Topics;
pub use trace::TraceRow;
pub use transparency::{ImpedanceKind, TransparencyRow};

use crate::sim::{EnergySummary, ErrorSummary, SchemeRun};
use serde::de::{DeserializeOwned, Visitor};
use serde::{Deserializer, Serialize};
use std::io;
use std::marker::PhantomData;

/// One row of a CSV file that this crate defines. A new file is a flat struct deriving
/// `Serialize` and `Deserialize`, with `#[serde(with = "flag")]` on each `bool`, and an
/// `impl Record` naming it; its lines are [`line`]'s (an `f64` in `Display` form).
pub trait Record: Serialize + DeserializeOwned {
    /// What the file is, for messages: "side trace".
    const WHAT: &'static str;
    /// The format version: what this type writes and reads, identified in a file by its
    /// header ([`Record::columns`]). A change of columns is a new version.
    const VERSION: u32 = 1;
    /// The columns each version after the first appended, as the values an older file
    /// that lacks them is read with (version `v`'s header is the current one without
    /// the groups after its `v - 1` first). Empty when every file has every column.
    const ADDED_COLUMNS_DEFAULT: &'static [&'static [&'static str]] = &[];

    /// The header's column names: the struct's fields, in order.
    fn columns() -> &'static [&'static str] {
        field_names::<Self>()
    }

    /// The header line, its newline included: what a file of this type starts with.
    fn header_line() -> String {
        Self::columns().join(",") + "\n"
    }

    /// Appends the row's CSV line and its newline to `out`.
    fn append_line(&self, out: &mut Vec<u8>) {
        // A flat struct of numbers and strings always serializes.
        line::append(self, out).expect("a record serializes");
        out.push(b'\n');
    }

    /// The row as one CSV line, without its newline.
    fn line(&self) -> String {
        let mut bytes = Vec::with_capacity(512);
        // A flat struct of numbers and strings always serializes.
        line::append(self, &mut bytes).expect("a record serializes");
        String::from_utf8(bytes).expect("CSV of UTF-8 fields is UTF-8")
    }

    /// Reads a whole file: the header, checked, then every complete row. A last line
    /// without its newline (torn by a crash mid-write) is left out.
    fn read(text: &str) -> Result<Vec<Self>, RecordError> {
        let complete = text.rfind('\n').map_or("", |i| &text[..=i]);
        let Some(head) = complete.split_inclusive('\n').next() else {
            return Err(RecordError::new::<Self>(1, "no header line".into()));
        };
        let got = head.trim_end_matches(['\n', '\r']);
        let want = Self::columns().join(",");
        let (groups, all) = (Self::ADDED_COLUMNS_DEFAULT, Self::columns());
        for older in 0..groups.len() {
            let missing: Vec<&str> = groups[older..].concat();
            if got == all[..all.len() - missing.len()].join(",") {
                let tail = format!(",{}", missing.join(","));
                let rows: String = complete[head.len()..].lines().map(|l| format!("{l}{tail}\n")).collect();
                return Self::read_rows(&rows, 2);
            }
        }
        if got != want {
            let v = Self::VERSION;
            return Err(RecordError::new::<Self>(1, format!("unknown header `{got}` (version {v} is `{want}`)")));
        }
        Self::read_rows(&complete[head.len()..], 2)
    }

    /// Reads rows without a header (what follows the header, or a file's new tail);
    /// `first_line` numbers the first of them in messages. Every line must be complete.
    fn read_rows(rows: &str, first_line: u64) -> Result<Vec<Self>, RecordError> {
        let columns = Self::columns();
        let mut reader = csv::ReaderBuilder::new().has_headers(false).flexible(true).from_reader(rows.as_bytes());
        let mut record = csv::StringRecord::new();
        let mut out = Vec::new();
        loop {
            let line = first_line + reader.position().line() - 1;
            match reader.read_record(&mut record) {
                Ok(true) => {}
                Ok(false) => return Ok(out),
                Err(e) => return Err(RecordError::new::<Self>(line, e.to_string())),
            }
            let line = record.position().map_or(line, |p| first_line + p.line() - 1);
            if record.len() != columns.len() {
                let what = format!("{} fields, the header has {}", record.len(), columns.len());
                return Err(RecordError::new::<Self>(line, what));
            }
            out.push(record.deserialize(None).map_err(|e| {
                let what = match e.kind() {
                    csv::ErrorKind::Deserialize { err, .. } => match err.field() {
                        Some(i) => {
                            let i = i as usize;
                            format!("column `{}` is `{}`: {}", columns[i], &record[i], err.kind())
                        }
                        None => err.kind().to_string(),
                    },
                    other => format!("{other:?}"),
                };
                RecordError::new::<Self>(line, what)
            })?);
        }
    }
}

/// A record file that does not read: which file, which line, what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} line {line}: {why}")]
pub struct RecordError {
    pub what: &'static str,
    pub line: u64,
    pub why: String,
}

impl RecordError {
    fn new<R: Record>(line: u64, why: String) -> Self {
        Self { what: R::WHAT, line, why }
    }
}

/// Writes a record file: the header at creation, then one row per [`RecordWriter::write`],
/// buffered: lines reach `W` 64 KiB at a time, and at [`RecordWriter::finish`].
#[derive(Debug)]
pub struct RecordWriter<W: io::Write, R> {
    w: W,
    buf: Vec<u8>,
    row: PhantomData<fn(&R)>,
}

/// What [`RecordWriter`] gathers before writing.
const RECORD_BUFFER: usize = 1 << 16;

impl<W: io::Write, R: Record> RecordWriter<W, R> {
    pub fn new(w: W) -> io::Result<Self> {
        let mut buf = Vec::with_capacity(RECORD_BUFFER + 4096);
        buf.extend_from_slice(R::header_line().as_bytes());
        Ok(Self { w, buf, row: PhantomData })
    }

    pub fn write(&mut self, row: &R) -> io::Result<()> {
        let start = self.buf.len();
        if let Err(e) = line::append(row, &mut self.buf) {
            self.buf.truncate(start);
            return Err(io::Error::new(io::ErrorKind::InvalidData, e));
        }
        self.buf.push(b'\n');
        if self.buf.len() >= RECORD_BUFFER {
            self.w.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    /// Writes what is buffered, flushes `W` and gives it back.
    pub fn finish(mut self) -> io::Result<W> {
        self.w.write_all(&self.buf)?;
        self.w.flush()?;
        Ok(self.w)
    }
}

/// The field names of a struct, from its derived `Deserialize` (which names them to
/// the deserializer before reading anything).
fn field_names<R: DeserializeOwned>() -> &'static [&'static str] {
    struct Names(&'static [&'static str]);
    impl<'de> Deserializer<'de> for &mut Names {
        type Error = serde::de::value::Error;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Self::Error> {
            Err(serde::de::Error::custom("not a struct"))
        }
        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Self::Error> {
            self.0 = fields;
            Err(serde::de::Error::custom("only the names were wanted"))
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
            option unit unit_struct newtype_struct seq tuple tuple_struct map enum identifier ignored_any
        }
    }
    let mut names = Names(&[]);
    let _ = R::deserialize(&mut names);
    names.0
}

/// A flag as `0` or `1`.
pub(crate) mod flag {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &bool, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(u8::from(*v))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<bool, D::Error> {
        match u8::deserialize(d)? {
            0 => Ok(false),
            1 => Ok(true),
            n => Err(serde::de::Error::custom(format!("a flag is 0 or 1, not {n}"))),
        }
    }
}

/// Nanoseconds (`None`: none) as seconds, NaN for none.
pub(crate) fn secs(ns: Option<i64>) -> f64 {
    ns.map_or(f64::NAN, |n| n as f64 * 1e-9)
}

/// Seconds as recorded back to nanoseconds (NaN: none).
pub(crate) fn nanos(s: f64) -> Option<i64> {
    (!s.is_nan()).then(|| (s * 1e9).round() as i64)
}

/// For JSON files that this workspace writes: serde_json writes a NaN `f64` as `null`;
/// `#[serde(deserialize_with = "common::output::null_as_nan")]` reads it back as NaN.
pub fn null_as_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One scheme's entry of summary.json: its error fields, then its energy
/// ([`EnergySummary`]); with several joints, those of the whole side (the RMS over
/// every joint's rows, the largest maximum, the energy summed over the joints' ports)
/// and then `joints`, each joint's entry in joint order.
pub fn summary_json(run: &SchemeRun) -> serde_json::Value {
    if let [one] = run.joints.as_slice() {
        return entry_json(&one.errors, &EnergySummary::of(&one.rows));
    }
    let errors: Vec<ErrorSummary> = run.joints.iter().map(|j| j.errors).collect();
    let energy: Vec<EnergySummary> = run.joints.iter().map(|j| EnergySummary::of(&j.rows)).collect();
    let mut v = entry_json(&ErrorSummary::whole(&errors), &EnergySummary::whole(&energy));
    v["joints"] = errors.iter().zip(&energy).map(|(e, w)| entry_json(e, w)).collect();
    v
}

/// An entry's error fields, then its energy.
fn entry_json(errors: &ErrorSummary, e: &EnergySummary) -> serde_json::Value {
    let mut v = errors_json(errors);
    for (k, x) in [
        ("e_in_m", e.e_in_m),
        ("e_out_m", e.e_out_m),
        ("e_in_s", e.e_in_s),
        ("e_out_s", e.e_out_s),
        ("channel_energy_min", e.channel_energy_min),
    ] {
        v[k] = serde_json::json!(x);
    }
    v
}

/// The error fields of one scheme as a JSON object.
pub fn errors_json(e: &ErrorSummary) -> serde_json::Value {
    serde_json::json!({ "rms_exm": e.rms_exm, "max_exm": e.max_exm, "rms_exs": e.rms_exs, "max_exs": e.max_exs })
}

#[cfg(test)]
mod tests;
