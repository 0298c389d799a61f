//! The writer and the reader together, and our files through the `mcap` crate's own readers.

use super::*;
use common::output::{SideRow, Topics, TraceRow};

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
