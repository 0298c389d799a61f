//! The reader: a whole file through the `mcap` crate, decoded by each channel's schema.

use super::MAGIC;
use common::output::topics::{decode, Fields};
use std::collections::BTreeMap;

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

/// The messages of a whole file in file order, through the `mcap` crate's streaming
/// reader with our `lz4` decompressor: every chunk's CRC checked before any of its
/// messages is given, the end magic not required (a torn file gives its messages up to
/// its last complete chunk, then an error).
pub fn messages(bytes: &[u8]) -> mcap::io::MessageReader<std::io::Cursor<&[u8]>> {
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_skip_end_magic(true)
        .with_prevalidate_chunk_crcs(true)
        // No record, nor chunk decompressed, larger than LZ4's largest ratio (255) allows.
        .with_record_length_limit(bytes.len().saturating_mul(256));
    let mut reader = mcap::io::MessageReader::new_with_options(std::io::Cursor::new(bytes), options);
    // The name is not empty: registering cannot fail.
    let _ = reader.add_decompressor(super::Lz4Frames::default());
    reader
}

/// Reads a whole file with the `mcap` crate's readers ([`messages`]), decoding every
/// message by its channel's schema (a `sensor_msgs/msg/JointState` as
/// [`super::joint_state_fields`] lays it out); a torn file (no footer, a cut chunk) is
/// read up to the last complete chunk, and `torn` says where it stopped.
pub fn read(bytes: &[u8]) -> anyhow::Result<McapRead> {
    use mcap::read::Options;
    anyhow::ensure!(bytes.starts_with(MAGIC), "not an MCAP file");
    let mut out = McapRead::default();
    for m in messages(bytes) {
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
        let decoded = if entry.schema_name == common::ros2::JOINT_STATE.name {
            common::ros2::from_cdr::<common::ros2::JointState>(&m.data)
                .map(|js| super::joints::fields(&js))
                .map_err(|e| anyhow::anyhow!("{e}"))
        } else {
            decode(&entry.schema_text, &m.data).map_err(anyhow::Error::from)
        };
        let fields = decoded.map_err(|e| anyhow::anyhow!("{} message {}: {e}", ch.topic, entry.messages.len()))?;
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
