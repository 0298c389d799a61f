//! The writer: MCAP records built by hand into the open chunk and the file.

use super::compress::{lz4_frame, zstd_frame, Compression};
use super::records::{op, put_attachment_indexes, put_channel, put_metadata_indexes, put_schema, Put};
use super::MAGIC;
use anyhow::Context;
use common::output::topics::Topics;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// The profile field of the header: none of the well-known profiles (not a ROS bag).
const PROFILE: &str = "";
/// Every message's sequence number: the specification's "not used" (the order of a
/// file's messages is their order in it; a counter would be bytes in every record).
const SEQUENCE: u32 = 0;
/// A chunk is closed once it holds this much; [`McapFile::flush`] closes it earlier.
pub const CHUNK_BYTES: usize = 256 * 1024;

/// A channel declared with [`McapFile::declare_raw`], for [`McapFile::write_raw`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawChannel(u16);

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
    /// Messages written on it.
    messages: u64,
    /// The open chunk's (log time, offset in the chunk) of its messages.
    index: Vec<(u64, u64)>,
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
    compression: Compression,
    /// The records' size as stored (compressed) and as they are.
    compressed_size: u64,
    size: u64,
}

/// An MCAP file being written: the data section as it goes (schemas and channels into
/// the open chunk as declared, messages into it, each closed chunk followed by its
/// message indexes; attachments and metadata between chunks, and schemas and channels
/// declared before them with no message in between), the summary section
/// (schemas, channels, statistics, chunk, attachment and metadata indexes, their
/// summary offsets) and the footer at [`McapFile::finish`]. Every CRC is computed. A
/// chunk's records are stored as they are or, [`McapFile::compressed`], as one
/// Zstandard or LZ4 frame.
pub struct McapFile<W: Write> {
    w: W,
    compression: Compression,
    /// The open chunk's records compressed, as it is closed.
    packed: Vec<u8>,
    /// Bytes written to `w`.
    pos: u64,
    /// CRC of every byte written to `w` (the data section, until DataEnd).
    crc: crc32fast::Hasher,
    /// The open chunk's records.
    chunk: Vec<u8>,
    /// The open chunk's (earliest, latest) log time, if it holds a message.
    chunk_times: Option<(u64, u64)>,
    /// The bytes of the message indexes that will follow the open chunk.
    index_bytes: u64,
    /// Schema ids are 1-based: schema `i` is `schemas[i - 1]`.
    schemas: Vec<Schema>,
    /// Channel ids are 1-based too.
    channels: Vec<Channel>,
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
}

impl<W: Write> std::fmt::Debug for McapFile<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.debug_struct("McapFile").field("channels", &self.channels.len()).finish()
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
            compression: Compression::None,
            packed: Vec::new(),
            pos: 0,
            crc: crc32fast::Hasher::new(),
            chunk: Vec::with_capacity(CHUNK_BYTES + 4096),
            chunk_times: None,
            index_bytes: 0,
            schemas: Vec::new(),
            channels: Vec::new(),
            chunks: Vec::new(),
            attachments: Vec::new(),
            metadata: Vec::new(),
            times: None,
            groups: Vec::new(),
            last: 0,
        };
        let mut r = MAGIC.to_vec();
        let at = r.open(op::HEADER);
        r.str(PROFILE);
        r.str(concat!("teleop ", env!("CARGO_PKG_VERSION")));
        r.close(at);
        f.emit(&r)?;
        Ok(f)
    }

    /// The file with its chunks compressed as `compression` says, from the next one on.
    pub fn compressed(mut self, compression: Compression) -> Self {
        self.compression = compression;
        self
    }

    /// Bytes written so far, with the open chunk's records as they are (uncompressed)
    /// and its message indexes: what the file holds once that chunk is closed, at most,
    /// besides the summary.
    pub fn bytes(&self) -> u64 {
        self.pos + self.chunk.len() as u64 + self.index_bytes
    }

    /// Counts a message of channel `id` (1-based) in the open chunk's message indexes:
    /// 16 bytes an entry, 15 for a channel's record.
    fn count_index(&mut self, id: u16) {
        let first = self.channels[id as usize - 1].index.is_empty();
        self.index_bytes += 16 + if first { 15 } else { 0 };
    }

    /// Writes `bytes` to the file, counted and in the data-section CRC.
    fn emit(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.w.write_all(bytes)?;
        self.crc.update(bytes);
        self.pos += bytes.len() as u64;
        Ok(())
    }

    /// Writes the open chunk's records as they are and empties it; `crc` is their CRC if
    /// the caller has it (it joins the data section's without a second pass).
    fn emit_chunk(&mut self, crc: Option<crc32fast::Hasher>) -> std::io::Result<()> {
        let done = self.w.write_all(&self.chunk);
        match crc {
            Some(crc) => self.crc.combine(&crc),
            None => self.crc.update(&self.chunk),
        }
        self.pos += self.chunk.len() as u64;
        self.chunk.clear();
        done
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
        self.channels.push(Channel { schema_id, topic, messages: 0, index: Vec::new() });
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

    /// A channel on `topic` whose messages the caller encodes (CDR of the `ros2msg`
    /// schema `schema_name` with definition `schema_text`), declared on first use like
    /// [`McapFile::declare`]; declaring the same topic and schema again gives the same channel.
    pub fn declare_raw(&mut self, topic: &str, schema_name: &str, schema_text: &str) -> anyhow::Result<RawChannel> {
        let schema = self.schema(schema_name, schema_text.to_string());
        if let Some(i) = self.channels.iter().position(|c| c.topic == topic && c.schema_id == schema) {
            return Ok(RawChannel(i as u16 + 1));
        }
        anyhow::ensure!(self.channels.len() + 1 < u16::MAX as usize, "more than 65534 channels");
        Ok(RawChannel(self.channel(schema, topic.to_string())))
    }

    /// Writes `data`, a message already encoded, on `channel` at `log_time_ns` of run time.
    pub fn write_raw(&mut self, channel: RawChannel, log_time_ns: u64, data: &[u8]) -> anyhow::Result<()> {
        let RawChannel(channel) = channel;
        anyhow::ensure!((1..=self.channels.len()).contains(&(channel as usize)), "no channel {channel}");
        self.chunk_times = Some(
            self.chunk_times.map_or((log_time_ns, log_time_ns), |(a, b)| (a.min(log_time_ns), b.max(log_time_ns))),
        );
        let at = self.chunk.len();
        self.count_index(channel);
        let ch = &mut self.channels[channel as usize - 1];
        ch.index.push((log_time_ns, at as u64));
        ch.messages += 1;
        let c = &mut self.chunk;
        c.open(op::MESSAGE);
        c.u16(channel);
        c.u32(SEQUENCE);
        c.u64(log_time_ns);
        c.u64(log_time_ns);
        c.extend_from_slice(data);
        c.close(at);
        if self.chunk.len() >= CHUNK_BYTES {
            self.close_chunk()?;
        }
        Ok(())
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
            self.count_index(channel);
            let ch = &mut self.channels[channel as usize - 1];
            ch.index.push((log_time, at as u64));
            ch.messages += 1;
            let c = &mut self.chunk;
            c.open(op::MESSAGE);
            c.u16(channel);
            c.u32(SEQUENCE);
            c.u64(log_time);
            c.u64(log_time);
            topic.encode(row, c);
            c.close(at);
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
            return self.emit_chunk(None);
        };
        self.times = Some(self.times.map_or((start_time, end_time), |(s, e)| (s.min(start_time), e.max(end_time))));
        let size = self.chunk.len() as u64;
        let mut records = crc32fast::Hasher::new();
        records.update(&self.chunk);
        let compression = self.compression;
        let stored = match compression {
            Compression::None => size,
            Compression::Zstd | Compression::Lz4 => {
                self.packed.clear();
                let frame = if compression == Compression::Zstd { zstd_frame } else { lz4_frame };
                frame(&self.chunk, &mut self.packed)?;
                self.packed.len() as u64
            }
        };
        let name = compression.name();
        let mut head = Vec::with_capacity(64);
        head.push(op::CHUNK);
        head.u64(8 + 8 + 8 + 4 + 4 + name.len() as u64 + 8 + stored);
        head.u64(start_time);
        head.u64(end_time);
        head.u64(size);
        head.u32(records.clone().finalize());
        head.str(name);
        head.u64(stored);
        let offset = self.pos;
        self.emit(&head)?;
        match compression {
            Compression::None => self.emit_chunk(Some(records))?,
            Compression::Zstd | Compression::Lz4 => {
                let packed = std::mem::take(&mut self.packed);
                let done = self.emit(&packed);
                self.packed = packed;
                self.chunk.clear();
                done?;
            }
        }
        let length = self.pos - offset;
        // One MessageIndex record per channel with messages here, in channel order.
        let mut indexes = Vec::new();
        let mut message_indexes = Vec::new();
        for (i, entries) in self.channels.iter_mut().map(|c| &mut c.index).enumerate().filter(|(_, e)| !e.is_empty()) {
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
        self.index_bytes = 0;
        self.chunks.push(ChunkIndex {
            start_time,
            end_time,
            offset,
            length,
            message_indexes,
            message_index_length: indexes.len() as u64,
            compression,
            compressed_size: stored,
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
        let mut summary = Summary::new(self.pos);
        summary.group(op::SCHEMA, |s| {
            for (i, schema) in self.schemas.iter().enumerate() {
                put_schema(s, i as u16 + 1, &schema.name, &schema.text);
            }
        });
        summary.group(op::CHANNEL, |s| {
            for (i, c) in self.channels.iter().enumerate() {
                put_channel(s, i as u16 + 1, c.schema_id, &c.topic);
            }
        });
        summary.group(op::STATISTICS, |s| self.put_statistics(s));
        summary.group(op::CHUNK_INDEX, |s| put_chunk_indexes(s, &self.chunks));
        summary.group(op::ATTACHMENT_INDEX, |s| put_attachment_indexes(s, &self.attachments));
        summary.group(op::METADATA_INDEX, |s| put_metadata_indexes(s, &self.metadata));
        self.w.write_all(&summary.finish())?;
        self.w.flush()?;
        Ok(self.w)
    }

    /// The Statistics record: message, schema, channel, attachment, metadata and chunk
    /// counts, the log time span, and the message count of every channel that has one.
    fn put_statistics(&self, s: &mut Vec<u8>) {
        let at = s.open(op::STATISTICS);
        s.u64(self.channels.iter().map(|c| c.messages).sum());
        s.u16(self.schemas.len() as u16);
        s.u32(self.channels.len() as u32);
        s.u32(self.attachments.len() as u32);
        s.u32(self.metadata.len() as u32);
        s.u32(self.chunks.len() as u32);
        let (start, end) = self.times.unwrap_or((0, 0));
        s.u64(start);
        s.u64(end);
        let counts: Vec<(u16, u64)> = self
            .channels
            .iter()
            .enumerate()
            .filter(|(_, c)| c.messages > 0)
            .map(|(i, c)| (i as u16 + 1, c.messages))
            .collect();
        s.u32((counts.len() * 10) as u32);
        for (id, n) in counts {
            s.u16(id);
            s.u64(n);
        }
        s.close(at);
    }
}

/// The summary section as it is built: its bytes from file offset `start` on, and the
/// (opcode, file offset, length) of each non-empty group of records, for the summary
/// offsets.
struct Summary {
    start: u64,
    bytes: Vec<u8>,
    offsets: Vec<(u8, u64, u64)>,
}

impl Summary {
    /// An empty summary section that starts at file offset `start`.
    fn new(start: u64) -> Self {
        Self { start, bytes: Vec::new(), offsets: Vec::new() }
    }

    /// Appends the group of `opcode` records that `put` writes; an empty group gets no
    /// summary offset.
    fn group(&mut self, opcode: u8, put: impl FnOnce(&mut Vec<u8>)) {
        let from = self.bytes.len();
        put(&mut self.bytes);
        if self.bytes.len() > from {
            self.offsets.push((opcode, self.start + from as u64, (self.bytes.len() - from) as u64));
        }
    }

    /// The summary section's bytes followed by the summary offsets, the footer (its CRC
    /// over the summary section and the footer up to the CRC) and the closing magic.
    fn finish(self) -> Vec<u8> {
        let Summary { start: summary_start, bytes: mut s, offsets } = self;
        let summary_offset_start = summary_start + s.len() as u64;
        for (opcode, start, length) in offsets {
            let at = s.open(op::SUMMARY_OFFSET);
            s.push(opcode);
            s.u64(start);
            s.u64(length);
            s.close(at);
        }
        s.push(op::FOOTER);
        s.u64(8 + 8 + 4);
        s.u64(summary_start);
        s.u64(summary_offset_start);
        let crc = crc32fast::hash(&s);
        s.u32(crc);
        s.extend_from_slice(MAGIC);
        s
    }
}

/// One ChunkIndex record per chunk, with its message index offsets.
fn put_chunk_indexes(s: &mut Vec<u8>, chunks: &[ChunkIndex]) {
    for c in chunks {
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
        s.str(c.compression.name());
        s.u64(c.compressed_size);
        s.u64(c.size);
        s.close(at);
    }
}
