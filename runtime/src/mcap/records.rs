//! The MCAP records' bytes (MCAP specification, "Records"): opcodes, the little-endian
//! primitives a record is written with, and the records [`super::write`] puts more than
//! once or in the summary section.

use std::collections::BTreeMap;

/// Record opcodes (MCAP specification, "Records").
pub(super) mod op {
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
pub(super) trait Put {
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

/// One AttachmentIndex record per attachment.
pub(super) fn put_attachment_indexes(s: &mut Vec<u8>, attachments: &[(u64, u64, u64, u64, String, String)]) {
    for (offset, length, time, size, name, media) in attachments {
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
}

/// One MetadataIndex record per metadata record.
pub(super) fn put_metadata_indexes(s: &mut Vec<u8>, metadata: &[(u64, u64, String)]) {
    for (offset, length, name) in metadata {
        let at = s.open(op::METADATA_INDEX);
        s.u64(*offset);
        s.u64(*length);
        s.str(name);
        s.close(at);
    }
}

/// A Schema record (`ros2msg` encoding).
pub(super) fn put_schema(out: &mut Vec<u8>, id: u16, name: &str, text: &str) {
    let at = out.open(op::SCHEMA);
    out.u16(id);
    out.str(name);
    out.str("ros2msg");
    out.str(text);
    out.close(at);
}

/// A Channel record (`cdr` messages).
pub(super) fn put_channel(out: &mut Vec<u8>, id: u16, schema_id: u16, topic: &str) {
    let at = out.open(op::CHANNEL);
    out.u16(id);
    out.u16(schema_id);
    out.str(topic);
    out.str("cdr");
    out.str_map(&BTreeMap::new());
    out.close(at);
}
