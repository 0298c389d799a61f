//! Chunk compression: [`Compression`] (the MCAP specification's `""`, `zstd` or `lz4`),
//! the writer's frames ([`zstd_frame`], [`lz4_frame`]) and [`Lz4Frames`], the `lz4`
//! decompressor that the `mcap` crate's streaming readers take (the crate is built with
//! its own zstd decoder only).

use mcap::sans_io::decompressor::{DecompressResult, Decompressor};
use mcap::{McapError, McapResult};
use std::io::{Read, Write};

/// How a file's chunks are compressed (`--mcap-compression zstd|lz4|none`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Compression {
    /// One Zstandard frame per chunk (RFC 8878), at level 1 (`ZSTD_LEVEL`):
    /// `compression` is `zstd`.
    #[default]
    Zstd,
    /// One LZ4 frame per chunk (the LZ4 frame format): `compression` is `lz4`.
    Lz4,
    /// The records as they are: the chunk's `compression` is `""`.
    None,
}

impl Compression {
    /// The chunk's `compression` field.
    pub fn name(self) -> &'static str {
        match self {
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
            Compression::None => "",
        }
    }
}

/// LZ4 frames' magic number, and the range of the skippable frames' (LZ4 frame format).
const LZ4_MAGIC: u32 = 0x184D_2204;
const SKIPPABLE_MAGIC: std::ops::RangeInclusive<u32> = 0x184D_2A50..=0x184D_2A5F;

/// Appends `records` to `out` as one LZ4 frame: independent blocks of 64 KiB, the
/// content size in the frame descriptor, no block or content checksum (the chunk's CRC
/// covers the records).
pub(super) fn lz4_frame(records: &[u8], out: &mut Vec<u8>) -> std::io::Result<()> {
    let mut info = lz4_flex::frame::FrameInfo::new();
    info.content_size = Some(records.len() as u64);
    let mut encoder = lz4_flex::frame::FrameEncoder::with_frame_info(info, out);
    encoder.write_all(records)?;
    encoder.finish().map_err(std::io::Error::other)?;
    Ok(())
}

/// The zstd level of the chunks: libzstd's fastest regular level. On a side's records
/// it packs as tightly as the default level 3 in about half the time, and the time is
/// the writer's, on the sides' cores.
pub const ZSTD_LEVEL: i32 = 1;

/// Appends `records` to `out` as one Zstandard frame at [`ZSTD_LEVEL`], its content size
/// in the frame header, without a checksum (the chunk's CRC covers the records).
pub(super) fn zstd_frame(records: &[u8], out: &mut Vec<u8>) -> std::io::Result<()> {
    out.extend_from_slice(&zstd::bulk::compress(records, ZSTD_LEVEL)?);
    Ok(())
}

/// The little-endian `u32` at `at` of `bytes`, if they reach that far.
fn u32_at(bytes: &[u8], at: usize) -> Option<u32> {
    bytes.get(at..at + 4).and_then(|b| <[u8; 4]>::try_from(b).ok()).map(u32::from_le_bytes)
}

/// The length of the LZ4 frame (or skippable frame) that `src` starts with, if `src`
/// holds all of it: the frame descriptor, each block up to the end mark, and the
/// content checksum if the descriptor says there is one.
fn frame_len(src: &[u8]) -> McapResult<Option<usize>> {
    let Some(magic) = u32_at(src, 0) else { return Ok(None) };
    if SKIPPABLE_MAGIC.contains(&magic) {
        return Ok(u32_at(src, 4).map(|size| 8 + size as usize).filter(|&len| src.len() >= len));
    }
    if magic != LZ4_MAGIC {
        return Err(McapError::DecompressionError(format!("lz4: not an LZ4 frame (magic {magic:#010x})")));
    }
    let Some(&flags) = src.get(4) else { return Ok(None) };
    let (block_checksum, content_size, content_checksum, dictionary) =
        (flags & 0x10 != 0, flags & 0x08 != 0, flags & 0x04 != 0, flags & 0x01 != 0);
    // Magic, FLG, BD, the optional content size and dictionary id, HC.
    let mut at = 4 + 2 + 8 * usize::from(content_size) + 4 * usize::from(dictionary) + 1;
    loop {
        let Some(block) = u32_at(src, at) else { return Ok(None) };
        at += 4;
        if block == 0 {
            break;
        }
        at += (block & 0x7FFF_FFFF) as usize + 4 * usize::from(block_checksum);
    }
    at += 4 * usize::from(content_checksum);
    Ok((src.len() >= at).then_some(at))
}

/// The `lz4` chunk decompressor for the `mcap` crate's streaming readers
/// ([`mcap::sans_io::LinearReader`], [`mcap::sans_io::IndexedReader`],
/// [`mcap::io::MessageReader`]): it waits until a whole frame is buffered, decodes it
/// with `lz4_flex` (checking its checksums, if it has them) and hands the records out
/// as the reader asks. Chunks of several frames, and skippable frames, read too.
#[derive(Debug, Default)]
pub struct Lz4Frames {
    /// The last frame decoded, and how much of it was handed out.
    out: Vec<u8>,
    at: usize,
}

impl Decompressor for Lz4Frames {
    fn next_read_size(&self) -> usize {
        0
    }

    fn decompress(&mut self, src: &[u8], dst: &mut [u8]) -> McapResult<DecompressResult> {
        let mut consumed = 0;
        if self.at == self.out.len() {
            let Some(len) = frame_len(src)? else { return Ok(DecompressResult { consumed: 0, wrote: 0 }) };
            self.out.clear();
            self.at = 0;
            if u32_at(src, 0).is_some_and(|magic| SKIPPABLE_MAGIC.contains(&magic)) {
                return Ok(DecompressResult { consumed: len, wrote: 0 });
            }
            lz4_flex::frame::FrameDecoder::new(&src[..len])
                .read_to_end(&mut self.out)
                .map_err(|e| McapError::DecompressionError(format!("lz4: {e}")))?;
            consumed = len;
        }
        let n = dst.len().min(self.out.len() - self.at);
        dst[..n].copy_from_slice(&self.out[self.at..self.at + n]);
        self.at += n;
        Ok(DecompressResult { consumed, wrote: n })
    }

    fn reset(&mut self) -> McapResult<()> {
        self.out.clear();
        self.at = 0;
        Ok(())
    }

    fn name(&self) -> &'static str {
        "lz4"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame's length is found from its structure alone, and only once it is whole;
    /// the decoder hands a frame out in pieces as small as the reader asks.
    #[test]
    fn frames_are_found_whole_and_decoded_in_pieces() {
        let records: Vec<u8> = (0..300_000u32).flat_map(|k| (k / 7).to_le_bytes()).collect();
        let mut frame = Vec::new();
        lz4_frame(&records, &mut frame).unwrap();
        assert!(frame.len() < records.len() / 2, "{} bytes", frame.len());
        assert_eq!(frame_len(&frame).unwrap(), Some(frame.len()));
        for cut in [0, 3, 4, 11, frame.len() / 2, frame.len() - 1] {
            assert_eq!(frame_len(&frame[..cut]).unwrap(), None, "cut at {cut}");
        }
        let mut two = frame.clone();
        two.extend_from_slice(&[0x50, 0x2A, 0x4D, 0x18, 3, 0, 0, 0, 1, 2, 3]);
        two.extend_from_slice(&frame);
        let mut d = Lz4Frames::default();
        let (mut out, mut at) = (Vec::new(), 0);
        while at < two.len() || d.at < d.out.len() {
            let mut dst = [0u8; 1000];
            let r = d.decompress(&two[at..], &mut dst).unwrap();
            assert!(r.consumed > 0 || r.wrote > 0, "progress at {at}");
            out.extend_from_slice(&dst[..r.wrote]);
            at += r.consumed;
        }
        assert_eq!(out.len(), 2 * records.len());
        assert!(out[..records.len()] == records[..] && out[records.len()..] == records[..]);
        let error = d.decompress(b"\x04\x22\x4d\x19xxxx", &mut [0u8; 8]).unwrap_err().to_string();
        assert!(error.contains("not an LZ4 frame"), "{error}");
    }

    /// The reference implementation, the `lz4` command (liblz4), decodes our frames, and
    /// ours decodes its (linked blocks, a content checksum: its defaults). Without the
    /// command the test says so and passes, except under `CI=true`.
    #[test]
    fn liblz4_reads_our_frames_and_we_read_its() {
        use std::process::{Command, Stdio};
        let lz4 = |args: &[&str], input: &[u8]| -> Option<Vec<u8>> {
            let mut child = Command::new("lz4")
                .args(args)
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::null())
                .spawn()
                .ok()?;
            let mut stdin = child.stdin.take()?;
            let input = input.to_vec();
            let feeder = std::thread::spawn(move || stdin.write_all(&input));
            let out = child.wait_with_output().ok()?;
            feeder.join().ok()?.ok()?;
            out.status.success().then_some(out.stdout)
        };
        let records: Vec<u8> = (0..200_000u32).flat_map(|k| ((k as f64).sin() * 1e3).round().to_le_bytes()).collect();
        let mut ours = Vec::new();
        lz4_frame(&records, &mut ours).unwrap();
        let Some(theirs) = lz4(&["-c", "-z"], &records) else {
            assert!(std::env::var("CI").as_deref() != Ok("true"), "no `lz4` command on the CI machine");
            eprintln!("skipped: no `lz4` command here");
            return;
        };
        assert_eq!(lz4(&["-d", "-c"], &ours).expect("lz4 -d reads our frame"), records);
        let mut d = Lz4Frames::default();
        let mut out = vec![0u8; records.len()];
        let r = d.decompress(&theirs, &mut out).unwrap();
        assert_eq!((r.consumed, r.wrote), (theirs.len(), records.len()));
        assert!(out == records);
    }
}
