//! A side's MCAP recording as pieces: `trace.mcap`, then `trace.2.mcap`, `trace.3.mcap`,
//! ... in its folder, one complete MCAP file each (a new piece starts when the side splits
//! its recording by size or time, and when it rejoins after a crash). [`list`] finds them
//! in order; [`read_side`] reads the side's trace and inbox rows back from all of them, as
//! its CSV files hold them; [`last_trace_rows`] reads only the last complete chunks, where
//! a rejoining side resumes.

use super::{messages, Lz4Frames, MAGIC};
use anyhow::{anyhow, Context};
use common::output::topics::{decode, Fields};
use common::output::{InboxRow, Record, SideRow, Topics};
use mcap::sans_io::decompressor::Decompressor;
use std::collections::HashMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// The file of piece `n` (from 1) in `out`: `trace.mcap` for the first, `trace.<n>.mcap`
/// after it.
pub fn path(out: &Path, n: u32) -> PathBuf {
    match n {
        0 | 1 => out.join("trace.mcap"),
        n => out.join(format!("trace.{n}.mcap")),
    }
}

/// The piece number of a file name: 1 for `trace.mcap`, `n` for `trace.<n>.mcap` (n >= 2).
fn number(name: &str) -> Option<u32> {
    if name == "trace.mcap" {
        return Some(1);
    }
    let n: u32 = name.strip_prefix("trace.")?.strip_suffix(".mcap")?.parse().ok()?;
    (n >= 2).then_some(n)
}

/// The pieces in `out`, in order: (number, path).
pub fn list(out: &Path) -> Vec<(u32, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(out) else { return Vec::new() };
    let mut pieces: Vec<(u32, PathBuf)> =
        entries.filter_map(|e| e.ok()).filter_map(|e| Some((number(e.file_name().to_str()?)?, e.path()))).collect();
    pieces.sort();
    pieces
}

/// The number the next piece in `out` takes: one past the last there, 1 for none.
pub fn next(out: &Path) -> u32 {
    list(out).last().map_or(1, |(n, _)| n + 1)
}

/// Removes the pieces after the first from `out` (a side that starts a run afresh
/// truncates `trace.mcap`; the pieces of an earlier run would read as its own); returns
/// how many it removed.
pub fn remove_later(out: &Path) -> std::io::Result<usize> {
    let later: Vec<PathBuf> = list(out).into_iter().filter(|(n, _)| *n > 1).map(|(_, p)| p).collect();
    for p in &later {
        std::fs::remove_file(p)?;
    }
    Ok(later.len())
}

/// A side's rows read back from its pieces.
#[derive(Debug, Default)]
pub struct SideRows {
    pub trace: Vec<SideRow>,
    pub inbox: Vec<InboxRow>,
    /// The pieces read, in order.
    pub pieces: Vec<PathBuf>,
    /// Each torn piece (no footer: its writer died) and why reading it stopped.
    pub torn: Vec<(PathBuf, String)>,
}

/// Reads every piece of side `role` in `out` in order: the rows of the `/<role>/`
/// topics ([`SideRow`]'s and the inbox, a message a row), each row equal to its CSV row
/// bit for bit. A torn piece is read up to its last complete chunk. Errors name the
/// piece.
pub fn read_side(out: &Path, role: &str) -> anyhow::Result<SideRows> {
    let mut rows = SideRows::default();
    for (_, piece) in list(out) {
        let bytes = std::fs::read(&piece).with_context(|| format!("cannot read {}", piece.display()))?;
        anyhow::ensure!(bytes.starts_with(MAGIC), "{}: not an MCAP file", piece.display());
        let mut side = Assembler::new(role);
        let mut torn = (!bytes.ends_with(MAGIC)).then(|| "no footer: the writer did not finish".to_string());
        for m in messages(&bytes) {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    torn = Some(e.to_string());
                    break;
                }
            };
            let schema = m.channel.schema.as_ref().map_or(&[][..], |s| &s.data[..]);
            side.message(&m.channel.topic, schema, m.log_time, &m.data).with_context(|| piece.display().to_string())?;
        }
        let (trace, inbox) = side.finish().with_context(|| piece.display().to_string())?;
        rows.trace.extend(trace);
        rows.inbox.extend(inbox);
        if let Some(why) = torn {
            rows.torn.push((piece.clone(), why));
        }
        rows.pieces.push(piece);
    }
    Ok(rows)
}

/// Gathers a side's messages into rows: the cells of a CSV line per row, parsed by the
/// row type's own CSV reader at the end (so a row from the MCAP is the one its CSV line
/// reads as).
struct Assembler {
    prefix: String,
    side_columns: HashMap<&'static str, usize>,
    inbox_columns: HashMap<&'static str, usize>,
    trace_lines: String,
    inbox_lines: String,
}

impl Assembler {
    fn new(role: &str) -> Self {
        let columns = |c: &'static [&'static str]| c.iter().enumerate().map(|(i, n)| (*n, i)).collect();
        Self {
            prefix: format!("/{role}/"),
            side_columns: columns(SideRow::columns()),
            inbox_columns: columns(InboxRow::columns()),
            trace_lines: String::new(),
            inbox_lines: String::new(),
        }
    }

    /// One message of the file; topics of other prefixes, and the JointState topic, are
    /// left out.
    fn message(&mut self, topic: &str, schema: &[u8], log_time_ns: u64, data: &[u8]) -> anyhow::Result<()> {
        let Some(name) = topic.strip_prefix(&self.prefix) else { return Ok(()) };
        let fields = || -> anyhow::Result<Fields> {
            decode(std::str::from_utf8(schema).unwrap_or_default(), data).with_context(|| topic.to_string())
        };
        if name == InboxRow::TOPICS[0].name {
            let mut cells = vec![String::new(); self.inbox_columns.len()];
            put(&mut cells, &self.inbox_columns, fields()?, topic)?;
            self.inbox_lines.push_str(&cells.join(","));
            self.inbox_lines.push('\n');
            return Ok(());
        }
        if name != SideRow::TOPICS[0].name {
            return Ok(());
        }
        let mut cells = vec![String::new(); self.side_columns.len()];
        cells[self.side_columns["t_s"]] = (log_time_ns as f64 * 1e-9).to_string();
        put(&mut cells, &self.side_columns, fields()?, topic)?;
        self.trace_lines.push_str(&cells.join(","));
        self.trace_lines.push('\n');
        Ok(())
    }

    /// The rows gathered (a torn file is read up to its last whole chunk).
    fn finish(self) -> anyhow::Result<(Vec<SideRow>, Vec<InboxRow>)> {
        let trace = SideRow::read_rows(&self.trace_lines, 1).map_err(|e| anyhow!("trace row {}: {}", e.line, e.why))?;
        let inbox =
            InboxRow::read_rows(&self.inbox_lines, 1).map_err(|e| anyhow!("inbox row {}: {}", e.line, e.why))?;
        Ok((trace, inbox))
    }
}

/// Puts a message's fields into the cells of their columns, as CSV text (a string with
/// a comma or a quote quoted).
fn put(cells: &mut [String], columns: &HashMap<&str, usize>, fields: Fields, topic: &str) -> anyhow::Result<()> {
    for (name, value) in fields {
        let col = *columns.get(name.as_str()).ok_or_else(|| anyhow!("{topic}: no column `{name}`"))?;
        let text = value.csv_text();
        cells[col] =
            if text.contains([',', '"', '\n', '\r']) { format!("\"{}\"", text.replace('"', "\"\"")) } else { text };
    }
    Ok(())
}

/// Each joint's last trace row in side `role`'s pieces in `out` (joint order), from the
/// newest piece that has a complete chunk with rows: only its top-level records are
/// walked (chunks skipped by their length) and its chunks decoded from the last one
/// back, so a long piece is not read whole. `None` if no piece has a row of every joint.
pub fn last_trace_rows(out: &Path, role: &str, joints: usize) -> anyhow::Result<Option<Vec<SideRow>>> {
    for (_, piece) in list(out).into_iter().rev() {
        let found = last_rows_of(&piece, role, joints).with_context(|| piece.display().to_string())?;
        if found.is_some() {
            return Ok(found);
        }
    }
    Ok(None)
}

/// [`last_trace_rows`] of one piece.
fn last_rows_of(piece: &Path, role: &str, joints: usize) -> anyhow::Result<Option<Vec<SideRow>>> {
    let mut file = std::io::BufReader::new(std::fs::File::open(piece)?);
    let len = file.get_ref().metadata()?.len();
    let mut magic = [0u8; 8];
    if file.read_exact(&mut magic).is_err() || magic != MAGIC {
        anyhow::bail!("not an MCAP file");
    }
    // Top-level schemas and channels (a side declares them all before its first chunk),
    // and each complete chunk's (offset of its body, length).
    let (mut schemas, mut channels) = (HashMap::new(), HashMap::new());
    let mut chunks = Vec::new();
    let mut at = 8u64;
    let mut head = [0u8; 9];
    while at + 9 <= len && file.read_exact(&mut head).is_ok() {
        let (opcode, body) = (head[0], u64::from_le_bytes(head[1..].try_into()?));
        if at + 9 + body > len || opcode == super::records::op::DATA_END {
            break;
        }
        match opcode {
            super::records::op::SCHEMA | super::records::op::CHANNEL => {
                let mut data = vec![0u8; usize::try_from(body)?];
                file.read_exact(&mut data)?;
                match mcap::parse_record(opcode, &data)? {
                    mcap::records::Record::Schema { header, data } => {
                        schemas.insert(header.id, data.into_owned());
                    }
                    mcap::records::Record::Channel(c) => {
                        channels.insert(c.id, (c.topic, c.schema_id));
                    }
                    _ => {}
                }
            }
            super::records::op::CHUNK => {
                chunks.push((at + 9, body));
                file.seek_relative(i64::try_from(body)?)?;
            }
            _ => {
                file.seek_relative(i64::try_from(body)?)?;
            }
        }
        at += 9 + body;
    }
    for &(offset, body) in chunks.iter().rev() {
        let mut data = vec![0u8; usize::try_from(body)?];
        file.seek(SeekFrom::Start(offset))?;
        file.read_exact(&mut data)?;
        let records = chunk_records(&data)?;
        let mut side = Assembler::new(role);
        for record in mcap::read::LinearReader::sans_magic(&records) {
            if let mcap::records::Record::Message { header, data } = record? {
                let Some((topic, schema)) = channels.get(&header.channel_id) else { continue };
                let schema = schemas.get(schema).map_or(&[][..], Vec::as_slice);
                side.message(topic, schema, header.log_time, &data)?;
            }
        }
        let (rows, _) = side.finish()?;
        let last: Option<Vec<SideRow>> =
            (0..joints).map(|j| rows.iter().rev().find(|r| r.joint as usize == j).copied()).collect();
        if last.is_some() {
            return Ok(last);
        }
    }
    Ok(None)
}

/// A chunk record's records, decompressed and checked against its CRC.
fn chunk_records(body: &[u8]) -> anyhow::Result<Vec<u8>> {
    let mcap::records::Record::Chunk { header, data } = mcap::parse_record(super::records::op::CHUNK, body)? else {
        anyhow::bail!("not a chunk");
    };
    let size = usize::try_from(header.uncompressed_size)?;
    let records = match header.compression.as_str() {
        "" => data.into_owned(),
        "lz4" => {
            let (mut d, mut out, mut at) = (Lz4Frames::default(), vec![0u8; size], 0);
            let mut wrote = 0;
            while wrote < size {
                let r = d.decompress(&data[at..], &mut out[wrote..])?;
                anyhow::ensure!(r.consumed > 0 || r.wrote > 0, "a cut lz4 chunk");
                (at, wrote) = (at + r.consumed, wrote + r.wrote);
            }
            out
        }
        "zstd" => zstd::bulk::decompress(&data, size)?,
        other => anyhow::bail!("chunk compression `{other}`: this reader knows none, zstd and lz4"),
    };
    let crc = crc32fast::hash(&records);
    anyhow::ensure!(
        header.uncompressed_crc == 0 || crc == header.uncompressed_crc,
        "a chunk's CRC is {crc:#010x}, its header says {:#010x}",
        header.uncompressed_crc
    );
    Ok(records)
}
