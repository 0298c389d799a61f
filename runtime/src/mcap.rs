//! MCAP files of the typed rows (README, "Looking at a run"), with the `mcap` crate:
//! [`McapFile`] writes rows of any [`Topics`] type on their topics (`ros2msg` schemas,
//! CDR messages, log time = run time), the scenario and summaries as attachments and
//! metadata; [`read`] reads a file back, a torn one up to its last complete chunk.

use anyhow::Context;
use common::output::topics::{decode, Fields, Topics};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

/// The profile field of the header: none of the well-known profiles (not a ROS bag).
const PROFILE: &str = "";
/// A chunk is closed once it holds this much; [`McapFile::flush`] closes it earlier.
pub const CHUNK_BYTES: u64 = 256 * 1024;

/// An MCAP file being written.
pub struct McapFile<W: Write + Seek> {
    w: mcap::Writer<W>,
    /// (row type, topic prefix) -> the channel of each of its topics, in table order.
    channels: Vec<(&'static str, String, Vec<u16>)>,
    seq: u32,
    buf: Vec<u8>,
}

impl<W: Write + Seek> std::fmt::Debug for McapFile<W> {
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

impl<W: Write + Seek> McapFile<W> {
    pub fn new(w: W) -> anyhow::Result<Self> {
        let w = mcap::WriteOptions::new()
            .compression(None)
            .profile(PROFILE)
            .library(concat!("teleop ", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(CHUNK_BYTES))
            .create(w)?;
        Ok(Self { w, channels: Vec::new(), seq: 0, buf: Vec::with_capacity(512) })
    }

    /// The channels of `R`'s topics under `prefix` (`/proposed`, `/master`), declared
    /// on first use so that a topic is in the file even before its first message.
    pub fn declare<R: Topics>(&mut self, prefix: &str) -> anyhow::Result<usize> {
        let ty = std::any::type_name::<R>();
        if let Some(i) = self.channels.iter().position(|(t, p, _)| *t == ty && p == prefix) {
            return Ok(i);
        }
        let mut ids = Vec::with_capacity(R::TOPICS.len());
        for topic in R::TOPICS {
            let schema = self.w.add_schema(topic.schema, "ros2msg", topic.schema_text().as_bytes())?;
            ids.push(self.w.add_channel(schema, &format!("{prefix}/{}", topic.name), "cdr", &BTreeMap::new())?);
        }
        self.channels.push((ty, prefix.to_string(), ids));
        Ok(self.channels.len() - 1)
    }

    /// Writes `row` on each of its topics under `prefix` (and the row's group, if it
    /// has one), at its log time.
    pub fn write<R: Topics>(&mut self, prefix: &str, row: &R) -> anyhow::Result<()> {
        let ty = std::any::type_name::<R>();
        let group = row.group();
        let known = self.channels.iter().position(|(t, p, _)| {
            *t == ty
                && match group {
                    Some(g) => p.strip_prefix(prefix).and_then(|p| p.strip_prefix('/')) == Some(g),
                    None => p == prefix,
                }
        });
        let i = match (known, group) {
            (Some(i), _) => i,
            (None, Some(g)) => self.declare::<R>(&format!("{prefix}/{g}"))?,
            (None, None) => self.declare::<R>(prefix)?,
        };
        let log_time = u64::try_from(row.log_time_ns()).unwrap_or(0);
        for (k, topic) in R::TOPICS.iter().enumerate() {
            self.buf.clear();
            topic.encode(row, &mut self.buf);
            let header = mcap::records::MessageHeader {
                channel_id: self.channels[i].2[k],
                sequence: self.seq,
                log_time,
                publish_time: log_time,
            };
            self.seq = self.seq.wrapping_add(1);
            self.w.write_to_known_channel(&header, &self.buf)?;
        }
        Ok(())
    }

    /// Attaches a file (the scenario, a summary) at `log_time_ns` of run time.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8], log_time_ns: u64) -> anyhow::Result<()> {
        let a = mcap::Attachment {
            log_time: log_time_ns,
            create_time: log_time_ns,
            name: name.into(),
            media_type: media_type.into(),
            data: std::borrow::Cow::Borrowed(data),
        };
        Ok(self.w.attach(&a)?)
    }

    /// A metadata record: `name` and its key-value pairs.
    pub fn metadata(&mut self, name: &str, pairs: BTreeMap<String, String>) -> anyhow::Result<()> {
        Ok(self.w.write_metadata(&mcap::records::Metadata { name: name.into(), metadata: pairs })?)
    }

    /// Closes the open chunk and flushes it: a reader finds everything written so far
    /// even if the process dies next.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        Ok(self.w.flush()?)
    }

    /// Writes the summary and the footer; gives the writer back.
    pub fn finish(mut self) -> anyhow::Result<W> {
        self.w.finish()?;
        Ok(self.w.into_inner())
    }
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
