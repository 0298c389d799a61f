//! MCAP files of the typed rows (README, "Looking at a run"): [`McapFile`] writes rows
//! of any [`Topics`] type on their topics (`ros2msg` schemas, CDR messages, log time =
//! run time), the scenario and summaries as attachments and metadata, in uncompressed
//! chunks with message indexes and a full summary section (its own writer of the MCAP
//! records, spec version 0: the `mcap` crate's per-message path was the slowest part of
//! `teleop sim`); [`read`] reads a file back with the `mcap` crate, a torn one up to its
//! last complete chunk.

use anyhow::Context;
use common::output::topics::{decode, Fields, Topics};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// The profile field of the header: none of the well-known profiles (not a ROS bag).
const PROFILE: &str = "";
/// A chunk is closed once it holds this much; [`McapFile::flush`] closes it earlier.
pub const CHUNK_BYTES: usize = 256 * 1024;

/// Record opcodes (MCAP specification, "Records").
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Little-endian fields of MCAP records, appended to a byte buffer.
trait Put {
    fn u16(&mut self, v: u16);
    fn u32(&mut self, v: u32);
    fn u64(&mut self, v: u64);
    /// A string: its byte length (u32) and its bytes.
    fn str(&mut self, s: &str);
    /// `opcode` and a placeholder length; [`Put::close`] fills it in.
    fn open(&mut self, opcode: u8) -> usize;
    /// Sets the length of the record opened at `at` to what follows its length field.
    fn close(&mut self, at: usize);
    /// A `map<string, string>`: its byte length (u32), then each key and value.
    fn str_map(&mut self, map: &BTreeMap<String, String>);
}

impl Put for Vec<u8> {
    fn u16(&mut self, v: u16) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.extend_from_slice(s.as_bytes());
    }
    fn open(&mut self, opcode: u8) -> usize {
        self.push(opcode);
        self.u64(0);
        self.len() - 9
    }
    fn close(&mut self, at: usize) {
        let len = (self.len() - at - 9) as u64;
        self[at + 1..at + 9].copy_from_slice(&len.to_le_bytes());
    }
    fn str_map(&mut self, map: &BTreeMap<String, String>) {
        let at = self.len();
        self.u32(0);
        for (k, v) in map {
            self.str(k);
            self.str(v);
        }
        let len = (self.len() - at - 4) as u32;
        self[at..at + 4].copy_from_slice(&len.to_le_bytes());
    }
}

/// A schema or channel as declared: kept for the summary section.
#[derive(Debug)]
struct Schema {
    name: String,
    text: String,
}

#[derive(Debug)]
struct Channel {
    schema_id: u16,
    topic: String,
}

/// A chunk's entry in the summary (ChunkIndex record).
#[derive(Debug)]
struct ChunkIndex {
    start_time: u64,
    end_time: u64,
    offset: u64,
    length: u64,
    /// (channel id, offset of its MessageIndex record).
    message_indexes: Vec<(u16, u64)>,
    message_index_length: u64,
    size: u64,
}

/// An MCAP file being written: the data section as it goes (schemas and channels into
/// the open chunk as declared, messages into it, each closed chunk followed by its
/// message indexes; attachments and metadata between chunks, and schemas and channels
/// declared before them with no message in between), the summary section
/// (schemas, channels, statistics, chunk, attachment and metadata indexes, their
/// summary offsets) and the footer at [`McapFile::finish`]. Every CRC is computed.
pub struct McapFile<W: Write> {
    w: W,
    /// Bytes written to `w`.
    pos: u64,
    /// CRC of every byte written to `w` (the data section, until DataEnd).
    crc: crc32fast::Hasher,
    /// The open chunk's records.
    chunk: Vec<u8>,
    /// The open chunk's (earliest, latest) log time, if it holds a message.
    chunk_times: Option<(u64, u64)>,
    /// Per channel id: the open chunk's (log time, offset in the chunk) of its messages.
    index: Vec<Vec<(u64, u64)>>,
    /// Schema ids are 1-based: schema `i` is `schemas[i - 1]`.
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    channel_messages: Vec<u64>,
    chunks: Vec<ChunkIndex>,
    /// (record offset, record length, log time, data size, name, media type).
    attachments: Vec<(u64, u64, u64, u64, String, String)>,
    /// (record offset, record length, name).
    metadata: Vec<(u64, u64, String)>,
    times: Option<(u64, u64)>,
    /// (row type, topic prefix) -> the channel of each of its topics, in table order.
    groups: Vec<(&'static str, String, Vec<u16>)>,
    /// The group the last row went to.
    last: usize,
    seq: u32,
}

impl<W: Write> std::fmt::Debug for McapFile<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.debug_struct("McapFile").field("channels", &self.channels.len()).field("seq", &self.seq).finish()
    }
}

impl McapFile<BufWriter<File>> {
    /// Creates `path` (truncating it) and writes the header.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        Self::new(BufWriter::with_capacity(1 << 16, file)).with_context(|| format!("cannot write {}", path.display()))
    }
}

impl<W: Write> McapFile<W> {
    pub fn new(w: W) -> anyhow::Result<Self> {
        let mut f = Self {
            w,
            pos: 0,
            crc: crc32fast::Hasher::new(),
            chunk: Vec::with_capacity(CHUNK_BYTES + 4096),
            chunk_times: None,
            index: Vec::new(),
            schemas: Vec::new(),
            channels: Vec::new(),
            channel_messages: Vec::new(),
            chunks: Vec::new(),
            attachments: Vec::new(),
            metadata: Vec::new(),
            times: None,
            groups: Vec::new(),
            last: 0,
            seq: 0,
        };
        let mut r = MAGIC.to_vec();
        let at = r.open(op::HEADER);
        r.str(PROFILE);
        r.str(concat!("teleop ", env!("CARGO_PKG_VERSION")));
        r.close(at);
        f.emit(&r)?;
        Ok(f)
    }

    /// Writes `bytes` to the file, counted and in the data-section CRC.
    fn emit(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.w.write_all(bytes)?;
        self.crc.update(bytes);
        self.pos += bytes.len() as u64;
        Ok(())
    }

    /// The schema's id, added (into the open chunk) if it is new.
    fn schema(&mut self, name: &str, text: String) -> u16 {
        if let Some(i) = self.schemas.iter().position(|s| s.name == name && s.text == text) {
            return i as u16 + 1;
        }
        let id = self.schemas.len() as u16 + 1;
        put_schema(&mut self.chunk, id, name, &text);
        self.schemas.push(Schema { name: name.to_string(), text });
        id
    }

    /// A new channel on `topic` (into the open chunk).
    fn channel(&mut self, schema_id: u16, topic: String) -> u16 {
        let id = self.channels.len() as u16 + 1;
        put_channel(&mut self.chunk, id, schema_id, &topic);
        self.channels.push(Channel { schema_id, topic });
        self.channel_messages.push(0);
        self.index.push(Vec::new());
        id
    }

    /// The channels of `R`'s topics under `prefix` (`/proposed`, `/master`), declared
    /// on first use so that a topic is in the file even before its first message.
    pub fn declare<R: Topics>(&mut self, prefix: &str) -> anyhow::Result<usize> {
        let ty = std::any::type_name::<R>();
        if let Some(i) = self.groups.iter().position(|(t, p, _)| *t == ty && p == prefix) {
            return Ok(i);
        }
        anyhow::ensure!(self.channels.len() + R::TOPICS.len() < u16::MAX as usize, "more than 65534 channels");
        let mut ids = Vec::with_capacity(R::TOPICS.len());
        for topic in R::TOPICS {
            let schema = self.schema(topic.schema, topic.schema_text());
            ids.push(self.channel(schema, format!("{prefix}/{}", topic.name)));
        }
        self.groups.push((ty, prefix.to_string(), ids));
        Ok(self.groups.len() - 1)
    }

    /// Whether group `i` holds rows of type `ty` written under `prefix` in `group`.
    fn is_group(&self, i: usize, ty: &str, prefix: &str, group: Option<&str>) -> bool {
        let (t, p, _) = &self.groups[i];
        *t == ty
            && match group {
                Some(g) => p.strip_prefix(prefix).and_then(|p| p.strip_prefix('/')) == Some(g),
                None => p == prefix,
            }
    }

    /// Writes `row` on each of its topics under `prefix` (and the row's group, if it
    /// has one), at its log time.
    pub fn write<R: Topics>(&mut self, prefix: &str, row: &R) -> anyhow::Result<()> {
        let ty = std::any::type_name::<R>();
        let group = row.group();
        let i = if self.last < self.groups.len() && self.is_group(self.last, ty, prefix, group) {
            self.last
        } else {
            match ((0..self.groups.len()).find(|&i| self.is_group(i, ty, prefix, group)), group) {
                (Some(i), _) => i,
                (None, Some(g)) => self.declare::<R>(&format!("{prefix}/{g}"))?,
                (None, None) => self.declare::<R>(prefix)?,
            }
        };
        self.last = i;
        let log_time = u64::try_from(row.log_time_ns()).unwrap_or(0);
        self.chunk_times =
            Some(self.chunk_times.map_or((log_time, log_time), |(a, b)| (a.min(log_time), b.max(log_time))));
        for (k, topic) in R::TOPICS.iter().enumerate() {
            let channel = self.groups[i].2[k];
            let at = self.chunk.len();
            self.index[channel as usize - 1].push((log_time, at as u64));
            self.channel_messages[channel as usize - 1] += 1;
            let c = &mut self.chunk;
            c.open(op::MESSAGE);
            c.u16(channel);
            c.u32(self.seq);
            c.u64(log_time);
            c.u64(log_time);
            topic.encode(row, c);
            c.close(at);
            self.seq = self.seq.wrapping_add(1);
        }
        if self.chunk.len() >= CHUNK_BYTES {
            self.close_chunk()?;
        }
        Ok(())
    }

    /// Writes the open chunk, if it holds anything, and its message indexes.
    fn close_chunk(&mut self) -> std::io::Result<()> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        // Schemas and channels without a message after them go into the data section
        // as they are: a chunk without messages would have no message index.
        let Some((start_time, end_time)) = self.chunk_times.take() else {
            let chunk = std::mem::take(&mut self.chunk);
            let done = self.emit(&chunk);
            self.chunk = chunk;
            self.chunk.clear();
            return done;
        };
        self.times = Some(self.times.map_or((start_time, end_time), |(s, e)| (s.min(start_time), e.max(end_time))));
        let size = self.chunk.len() as u64;
        let mut head = Vec::with_capacity(64);
        head.push(op::CHUNK);
        head.u64(8 + 8 + 8 + 4 + 4 + 8 + size);
        head.u64(start_time);
        head.u64(end_time);
        head.u64(size);
        head.u32(crc32fast::hash(&self.chunk));
        head.str("");
        head.u64(size);
        let offset = self.pos;
        self.emit(&head)?;
        let chunk = std::mem::take(&mut self.chunk);
        let done = self.emit(&chunk);
        self.chunk = chunk;
        self.chunk.clear();
        done?;
        let length = self.pos - offset;
        // One MessageIndex record per channel with messages here, in channel order.
        let mut indexes = Vec::new();
        let mut message_indexes = Vec::new();
        for (i, entries) in self.index.iter_mut().enumerate().filter(|(_, e)| !e.is_empty()) {
            message_indexes.push((i as u16 + 1, self.pos + indexes.len() as u64));
            let at = indexes.open(op::MESSAGE_INDEX);
            indexes.u16(i as u16 + 1);
            indexes.u32((entries.len() * 16) as u32);
            for &(t, o) in entries.iter() {
                indexes.u64(t);
                indexes.u64(o);
            }
            indexes.close(at);
            entries.clear();
        }
        self.emit(&indexes)?;
        self.chunks.push(ChunkIndex {
            start_time,
            end_time,
            offset,
            length,
            message_indexes,
            message_index_length: indexes.len() as u64,
            size,
        });
        Ok(())
    }

    /// Attaches a file (the scenario, a summary) at `log_time_ns` of run time.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8], log_time_ns: u64) -> anyhow::Result<()> {
        self.close_chunk()?;
        let mut r = Vec::with_capacity(data.len() + name.len() + media_type.len() + 64);
        let at = r.open(op::ATTACHMENT);
        r.u64(log_time_ns);
        r.u64(log_time_ns);
        r.str(name);
        r.str(media_type);
        r.u64(data.len() as u64);
        r.extend_from_slice(data);
        let crc = crc32fast::hash(&r[at + 9..]);
        r.u32(crc);
        r.close(at);
        let offset = self.pos;
        self.emit(&r)?;
        self.attachments.push((offset, r.len() as u64, log_time_ns, data.len() as u64, name.into(), media_type.into()));
        Ok(())
    }

    /// A metadata record: `name` and its key-value pairs.
    pub fn metadata(&mut self, name: &str, pairs: BTreeMap<String, String>) -> anyhow::Result<()> {
        self.close_chunk()?;
        let mut r = Vec::new();
        let at = r.open(op::METADATA);
        r.str(name);
        r.str_map(&pairs);
        r.close(at);
        let offset = self.pos;
        self.emit(&r)?;
        self.metadata.push((offset, r.len() as u64, name.into()));
        Ok(())
    }

    /// Closes the open chunk and flushes it: a reader finds everything written so far
    /// even if the process dies next.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.close_chunk()?;
        Ok(self.w.flush()?)
    }

    /// Writes DataEnd, the summary and the footer; gives the writer back.
    pub fn finish(mut self) -> anyhow::Result<W> {
        self.close_chunk()?;
        let mut r = Vec::new();
        let at = r.open(op::DATA_END);
        r.u32(self.crc.clone().finalize());
        r.close(at);
        self.emit(&r)?;
        let summary_start = self.pos;
        let mut s = Vec::new();
        let mut offsets = Vec::new();
        let mut group = |s: &mut Vec<u8>, opcode: u8, from: usize| {
            if s.len() > from {
                offsets.push((opcode, summary_start + from as u64, (s.len() - from) as u64));
            }
        };
        let from = s.len();
        for (i, schema) in self.schemas.iter().enumerate() {
            put_schema(&mut s, i as u16 + 1, &schema.name, &schema.text);
        }
        group(&mut s, op::SCHEMA, from);
        let from = s.len();
        for (i, c) in self.channels.iter().enumerate() {
            put_channel(&mut s, i as u16 + 1, c.schema_id, &c.topic);
        }
        group(&mut s, op::CHANNEL, from);
        let from = s.len();
        let at = s.open(op::STATISTICS);
        s.u64(self.channel_messages.iter().sum());
        s.u16(self.schemas.len() as u16);
        s.u32(self.channels.len() as u32);
        s.u32(self.attachments.len() as u32);
        s.u32(self.metadata.len() as u32);
        s.u32(self.chunks.len() as u32);
        let (start, end) = self.times.unwrap_or((0, 0));
        s.u64(start);
        s.u64(end);
        let counts: Vec<(u16, u64)> =
            self.channel_messages.iter().enumerate().filter(|(_, &n)| n > 0).map(|(i, &n)| (i as u16 + 1, n)).collect();
        s.u32((counts.len() * 10) as u32);
        for (id, n) in counts {
            s.u16(id);
            s.u64(n);
        }
        s.close(at);
        group(&mut s, op::STATISTICS, from);
        let from = s.len();
        for c in &self.chunks {
            let at = s.open(op::CHUNK_INDEX);
            s.u64(c.start_time);
            s.u64(c.end_time);
            s.u64(c.offset);
            s.u64(c.length);
            s.u32((c.message_indexes.len() * 10) as u32);
            for &(id, o) in &c.message_indexes {
                s.u16(id);
                s.u64(o);
            }
            s.u64(c.message_index_length);
            s.str("");
            s.u64(c.size);
            s.u64(c.size);
            s.close(at);
        }
        group(&mut s, op::CHUNK_INDEX, from);
        let from = s.len();
        for (offset, length, time, size, name, media) in &self.attachments {
            let at = s.open(op::ATTACHMENT_INDEX);
            s.u64(*offset);
            s.u64(*length);
            s.u64(*time);
            s.u64(*time);
            s.u64(*size);
            s.str(name);
            s.str(media);
            s.close(at);
        }
        group(&mut s, op::ATTACHMENT_INDEX, from);
        let from = s.len();
        for (offset, length, name) in &self.metadata {
            let at = s.open(op::METADATA_INDEX);
            s.u64(*offset);
            s.u64(*length);
            s.str(name);
            s.close(at);
        }
        group(&mut s, op::METADATA_INDEX, from);
        let summary_offset_start = summary_start + s.len() as u64;
        for (opcode, start, length) in offsets {
            let at = s.open(op::SUMMARY_OFFSET);
            s.push(opcode);
            s.u64(start);
            s.u64(length);
            s.close(at);
        }
        // The footer's CRC covers the summary section and the footer up to the CRC.
        s.push(op::FOOTER);
        s.u64(8 + 8 + 4);
        s.u64(summary_start);
        s.u64(summary_offset_start);
        let crc = crc32fast::hash(&s);
        s.u32(crc);
        s.extend_from_slice(MAGIC);
        self.w.write_all(&s)?;
        self.w.flush()?;
        Ok(self.w)
    }
}

fn put_schema(out: &mut Vec<u8>, id: u16, name: &str, text: &str) {
    let at = out.open(op::SCHEMA);
    out.u16(id);
    out.str(name);
    out.str("ros2msg");
    out.str(text);
    out.close(at);
}

fn put_channel(out: &mut Vec<u8>, id: u16, schema_id: u16, topic: &str) {
    let at = out.open(op::CHANNEL);
    out.u16(id);
    out.u16(schema_id);
    out.str(topic);
    out.str("cdr");
    out.str_map(&BTreeMap::new());
    out.close(at);
}

/// What an MCAP file begins and ends with.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// One topic of a file read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TopicRead {
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_text: String,
    pub message_encoding: String,
    /// (log time ns, fields), in file order.
    pub messages: Vec<(u64, Fields)>,
}

/// A file read back: its topics, attachments (name, media type, bytes) and metadata.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct McapRead {
    pub topics: BTreeMap<String, TopicRead>,
    pub attachments: Vec<(String, String, Vec<u8>)>,
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Why reading stopped before the end (a torn file), if it did.
    pub torn: Option<String>,
}

/// Reads a whole file with the `mcap` crate's readers, decoding every message by its
/// channel's schema; a torn file (no footer, a cut chunk) is read up to the last
/// complete record, and `torn` says where it stopped.
pub fn read(bytes: &[u8]) -> anyhow::Result<McapRead> {
    use mcap::read::Options;
    anyhow::ensure!(bytes.starts_with(MAGIC), "not an MCAP file");
    let mut out = McapRead::default();
    let messages =
        mcap::MessageStream::new_with_options(bytes, Options::IgnoreEndMagic.into()).context("not an MCAP file")?;
    for m in messages {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                out.torn = Some(e.to_string());
                break;
            }
        };
        let ch = &m.channel;
        let schema = ch.schema.as_ref().ok_or_else(|| anyhow::anyhow!("topic {} has no schema", ch.topic))?;
        let entry = out.topics.entry(ch.topic.clone()).or_insert_with(|| TopicRead {
            schema_name: schema.name.clone(),
            schema_encoding: schema.encoding.clone(),
            schema_text: String::from_utf8_lossy(&schema.data).into_owned(),
            message_encoding: ch.message_encoding.clone(),
            messages: Vec::new(),
        });
        let fields = decode(&entry.schema_text, &m.data)
            .map_err(|e| anyhow::anyhow!("{} message {}: {e}", ch.topic, entry.messages.len()))?;
        entry.messages.push((m.log_time, fields));
    }
    // Channels without messages, attachments and metadata: the top-level records.
    let mut schemas = BTreeMap::new();
    for record in mcap::read::LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into())? {
        let Ok(record) = record else { break };
        match record {
            mcap::records::Record::Schema { header, data } => {
                schemas.insert(header.id, (header.name, header.encoding, String::from_utf8_lossy(&data).into_owned()));
            }
            mcap::records::Record::Channel(c) => {
                let (name, enc, text) = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                out.topics.entry(c.topic).or_insert_with(|| TopicRead {
                    schema_name: name,
                    schema_encoding: enc,
                    schema_text: text,
                    message_encoding: c.message_encoding,
                    messages: Vec::new(),
                });
            }
            mcap::records::Record::Attachment { header, data, .. } => {
                out.attachments.push((header.name, header.media_type, data.into_owned()));
            }
            mcap::records::Record::Metadata(m) => out.metadata.push((m.name, m.metadata)),
            _ => {}
        }
    }
    if out.torn.is_none() && !bytes.ends_with(MAGIC) {
        out.torn = Some("no footer: the writer did not finish".into());
    }
    Ok(out)
}

/// Which files a run writes: `--trace csv|mcap|both`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum TraceFormat {
    Csv,
    Mcap,
    #[default]
    Both,
}

impl TraceFormat {
    pub fn csv(self) -> bool {
        self != TraceFormat::Mcap
    }
    pub fn mcap(self) -> bool {
        self != TraceFormat::Csv
    }
    pub fn name(self) -> &'static str {
        match self {
            TraceFormat::Csv => "csv",
            TraceFormat::Mcap => "mcap",
            TraceFormat::Both => "both",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::output::{SideRow, TraceRow};

    fn side_row(k: i64) -> SideRow {
        SideRow { t_s: k as f64 * 1e-3, x: k as f64 * 0.1, epoch: k as u32, safe: k % 2 == 0, ..SideRow::default() }
    }

    #[test]
    fn rows_read_back_on_their_topics_with_attachments_and_metadata() {
        let mut f = McapFile::new(std::io::Cursor::new(Vec::new())).unwrap();
        f.attach("scenario.toml", "application/toml", b"name = \"x\"", 0).unwrap();
        f.metadata("run", [("scheme".to_string(), "proposed".to_string())].into()).unwrap();
        for k in 0..3 {
            f.write("/master", &side_row(k)).unwrap();
        }
        let row = TraceRow { scheme: "proposed".into(), t_s: 0.002, xm: 0.5, ..TraceRow::default() };
        f.write("", &row).unwrap();
        let bytes = f.finish().unwrap().into_inner();
        let r = read(&bytes).unwrap();
        assert_eq!(r.torn, None);
        let safe = &r.topics["/master/safe"];
        assert_eq!((safe.schema_name.as_str(), safe.schema_encoding.as_str()), ("teleop/msg/SideSafe", "ros2msg"));
        assert_eq!(safe.message_encoding, "cdr");
        let times: Vec<u64> = safe.messages.iter().map(|m| m.0).collect();
        assert_eq!(times, [0, 1_000_000, 2_000_000]);
        assert_eq!(safe.messages[1].1[1], ("epoch".to_string(), common::output::topics::Value::U32(1)));
        assert_eq!(r.topics["/proposed/master/plant"].messages.len(), 1);
        assert_eq!(r.attachments, vec![("scenario.toml".into(), "application/toml".into(), b"name = \"x\"".to_vec())]);
        assert_eq!(r.metadata[0].1["scheme"], "proposed");
    }

    /// Every CRC, the summary, the chunk and message indexes of a file of several chunks,
    /// attachments and metadata, as the `mcap` crate's validating and indexed readers see them.
    #[test]
    fn the_crates_readers_validate_and_index_our_files() {
        use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
        let mut f = McapFile::new(std::io::Cursor::new(Vec::new())).unwrap();
        f.declare::<SideRow>("/never").unwrap();
        f.attach("scenario.toml", "application/toml", b"name = \"x\"", 5).unwrap();
        let n = 3000;
        for k in 0..n {
            f.write("/master", &side_row(k)).unwrap();
            f.write("/slave", &side_row(k)).unwrap();
        }
        f.metadata("run", [("scheme".to_string(), "proposed".to_string())].into()).unwrap();
        let bytes = f.finish().unwrap().into_inner();

        let options = LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_check_finishes_after_end_magic(true);
        let mut reader = LinearReader::new_with_options(options);
        let (mut rest, mut records) = (&bytes[..], 0);
        while let Some(event) = reader.next_event() {
            match event.expect("a valid file") {
                LinearReadEvent::ReadRequest(need) => {
                    let k = need.min(rest.len());
                    reader.insert(k).copy_from_slice(&rest[..k]);
                    reader.notify_read(k);
                    rest = &rest[k..];
                }
                LinearReadEvent::Record { opcode, data } => {
                    mcap::parse_record(opcode, data).unwrap();
                    records += 1;
                }
            }
        }
        assert!(records > 2 * n * SideRow::TOPICS.len() as i64);

        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let stats = summary.stats.as_ref().unwrap();
        let per_side = n as u64 * SideRow::TOPICS.len() as u64;
        assert_eq!(stats.message_count, 2 * per_side);
        assert_eq!(stats.channel_count as usize, 3 * SideRow::TOPICS.len());
        assert_eq!(stats.schema_count as usize, SideRow::TOPICS.len());
        assert_eq!((stats.attachment_count, stats.metadata_count), (1, 1));
        assert_eq!((stats.message_start_time, stats.message_end_time), (0, (n as u64 - 1) * 1_000_000));
        assert!(summary.chunk_indexes.len() > 1, "{} chunks", summary.chunk_indexes.len());
        assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
        assert_eq!(summary.attachment_indexes[0].name, "scenario.toml");
        assert_eq!(summary.metadata_indexes[0].name, "run");
        assert_eq!(stats.channel_message_counts.values().sum::<u64>(), 2 * per_side);
        // Each message found by the indexes is the one at that time on that channel.
        let mut indexed = 0;
        for chunk in &summary.chunk_indexes {
            for (channel, entries) in summary.read_message_indexes(&bytes, chunk).unwrap() {
                for e in &entries {
                    let m = summary.seek_message(&bytes, chunk, e).unwrap();
                    assert_eq!((m.channel.topic.as_str(), m.log_time), (channel.topic.as_str(), e.log_time));
                    indexed += 1;
                }
            }
        }
        assert_eq!(indexed, 2 * per_side);
        let whole = read(&bytes).unwrap();
        assert_eq!(whole.topics["/slave/plant"].messages.len(), n as usize);
        assert!(whole.topics["/never/plant"].messages.is_empty());
    }

    #[test]
    fn a_torn_file_reads_up_to_the_cut() {
        let mut f = McapFile::new(std::io::Cursor::new(Vec::new())).unwrap();
        for k in 0..10 {
            f.write("/slave", &side_row(k)).unwrap();
        }
        f.flush().unwrap();
        for k in 10..20 {
            f.write("/slave", &side_row(k)).unwrap();
        }
        let whole = f.finish().unwrap().into_inner();
        assert_eq!(read(&whole).unwrap().topics["/slave/plant"].messages.len(), 20);
        // Cut anywhere: the file reads without an error and says it is torn, with every
        // message before the cut (a chunk is uncompressed: its complete records read
        // before the chunk is closed); the first chunk's ten rows whole while its
        // message indexes and the second chunk's header are cut.
        let mut counts = Vec::new();
        for len in (16..whole.len()).step_by(7) {
            let r = read(&whole[..len]).unwrap();
            assert!(r.torn.is_some(), "cut at {len}");
            counts.push(r.topics.get("/slave/plant").map_or(0, |t| t.messages.len()));
        }
        assert!(counts.windows(2).all(|w| w[0] <= w[1]) && counts.iter().all(|&n| n <= 20), "{counts:?}");
        assert!(counts.iter().filter(|&&n| n == 10).count() >= 10, "{counts:?}");
        assert_eq!(read(b"not mcap").unwrap_err().to_string(), "not an MCAP file");
    }
}
