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
    let side = &r.topics["/master/trace"];
    assert_eq!((side.schema_name.as_str(), side.schema_encoding.as_str()), ("teleop/msg/SideTrace", "ros2msg"));
    assert_eq!(side.message_encoding, "cdr");
    let times: Vec<u64> = side.messages.iter().map(|m| m.0).collect();
    assert_eq!(times, [0, 1_000_000, 2_000_000]);
    let epoch = side.messages[1].1.iter().find(|(name, _)| name == "epoch");
    assert_eq!(epoch, Some(&("epoch".to_string(), common::output::topics::Value::U32(1))));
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
    assert_eq!(whole.topics["/slave/trace"].messages.len(), n as usize);
    assert!(whole.topics["/never/trace"].messages.is_empty());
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
    assert_eq!(read(&whole).unwrap().topics["/slave/trace"].messages.len(), 20);
    // Cut anywhere: the file reads without an error and says it is torn, with every
    // message before the cut (a chunk is uncompressed: its complete records read
    // before the chunk is closed); the first chunk's ten rows whole while its
    // message indexes and the second chunk's header are cut.
    let mut counts = Vec::new();
    for len in (16..whole.len()).step_by(7) {
        let r = read(&whole[..len]).unwrap();
        assert!(r.torn.is_some(), "cut at {len}");
        counts.push(r.topics.get("/slave/trace").map_or(0, |t| t.messages.len()));
    }
    assert!(counts.windows(2).all(|w| w[0] <= w[1]) && counts.iter().all(|&n| n <= 20), "{counts:?}");
    assert!(counts.iter().filter(|&&n| n == 10).count() >= 10, "{counts:?}");
    assert_eq!(read(b"not mcap").unwrap_err().to_string(), "not an MCAP file");
}

/// A side of two joints, its rows written on their topics and gathered into one
/// JointState a step: read back with the `mcap` crate alone, each message's CDR decoded
/// as `sensor_msgs/msg/JointState` holds the step's joints in order with the rows'
/// values, stamped with the step's run time; a step whose second joint's row is missing
/// has one entry, still named.
#[test]
fn a_steps_joints_are_one_joint_state_with_the_rows_values() {
    use common::ros2::{from_cdr, JointState};
    let row = |k: i64, joint: u32| SideRow {
        t_s: k as f64 * 1e-3 + 1.5,
        x: k as f64 * 0.1 + joint as f64,
        v: -(k as f64) / 3.0,
        force: f64::NAN,
        joint,
        ..SideRow::default()
    };
    let mut f = McapFile::new(std::io::Cursor::new(Vec::new())).unwrap();
    f.declare::<SideRow>("/slave").unwrap();
    let names = vec!["shoulder".to_string(), "elbow".to_string()];
    let mut joints = JointStates::declare(&mut f, "/slave/joint_states", names).unwrap();
    let rows: Vec<SideRow> = [(0, 0), (0, 1), (1, 0), (2, 0), (2, 1)].map(|(k, j)| row(k, j)).to_vec();
    for r in &rows {
        f.write("/slave", r).unwrap();
        let value = JointValue { position: r.x, velocity: r.v, effort: r.force };
        joints.push(&mut f, r.log_time_ns(), r.joint as usize, value).unwrap();
    }
    joints.flush(&mut f).unwrap();
    let bytes = f.finish().unwrap().into_inner();

    let mut got = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/slave/joint_states" {
            continue;
        }
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!((schema.name.as_str(), schema.encoding.as_str()), ("sensor_msgs/msg/JointState", "ros2msg"));
        assert_eq!(std::str::from_utf8(&schema.data).unwrap(), JOINT_STATE_SCHEMA);
        assert_eq!(m.channel.message_encoding, "cdr");
        got.push((m.log_time, from_cdr::<JointState>(&m.data).unwrap()));
    }
    let steps: [&[SideRow]; 3] = [&rows[0..2], &rows[2..3], &rows[3..5]];
    assert_eq!(got.len(), steps.len());
    for ((log_time, js), step) in got.iter().zip(steps) {
        let t_ns = (step[0].t_s * 1e9).round() as u64;
        assert_eq!(*log_time, t_ns);
        assert_eq!(js.header.stamp.unix_ns() as u64, t_ns);
        assert_eq!(js.header.frame_id, "");
        assert_eq!(js.name, ["shoulder", "elbow"][..step.len()]);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&js.position), bits(&step.iter().map(|r| r.x).collect::<Vec<_>>()));
        assert_eq!(bits(&js.velocity), bits(&step.iter().map(|r| r.v).collect::<Vec<_>>()));
        assert_eq!(bits(&js.effort), bits(&step.iter().map(|r| r.force).collect::<Vec<_>>()));
    }
    // Our reader lays a JointState out by field path; the side's other topics are as they were.
    let r = read(&bytes).unwrap();
    let first = &r.topics["/slave/joint_states"].messages[0].1;
    let text: Vec<String> = first.iter().map(|(n, v)| format!("{n}={}", v.csv_text())).collect();
    assert_eq!(
        text,
        [
            "header.stamp.sec=1",
            "header.stamp.nanosec=500000000",
            "header.frame_id=",
            "name[0]=shoulder",
            "name[1]=elbow",
            "position[0]=0",
            "position[1]=1",
            "velocity[0]=-0",
            "velocity[1]=-0",
            "effort[0]=NaN",
            "effort[1]=NaN",
        ]
    );
    assert_eq!(r.topics["/slave/trace"].messages.len(), rows.len());
}

/// A raw channel declared twice is one channel; its messages are in the summary's
/// statistics and indexes like the rows'; a joint past the names given is `jointN`.
#[test]
fn raw_channels_are_counted_and_indexed_and_unnamed_joints_numbered() {
    let mut f = McapFile::new(std::io::Cursor::new(Vec::new())).unwrap();
    let a = f.declare_raw("/x", "sensor_msgs/msg/JointState", JOINT_STATE_SCHEMA).unwrap();
    assert_eq!(f.declare_raw("/x", "sensor_msgs/msg/JointState", JOINT_STATE_SCHEMA).unwrap(), a);
    let mut joints = JointStates::declare(&mut f, "/master/joint_states", vec!["a".into()]).unwrap();
    for k in 0..3 {
        let value = |p: f64| JointValue { position: p, velocity: 0.0, effort: 0.0 };
        joints.step(&mut f, k * 1_000_000, [value(1.0), value(2.0), value(3.0)]).unwrap();
    }
    let bytes = f.finish().unwrap().into_inner();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!((stats.message_count, stats.channel_count, stats.schema_count), (3, 2, 1));
    assert_eq!((stats.message_start_time, stats.message_end_time), (0, 2_000_000));
    let mut indexed = 0;
    for chunk in &summary.chunk_indexes {
        for (channel, entries) in summary.read_message_indexes(&bytes, chunk).unwrap() {
            for e in &entries {
                let m = summary.seek_message(&bytes, chunk, e).unwrap();
                assert_eq!(channel.topic, "/master/joint_states");
                let js: common::ros2::JointState = common::ros2::from_cdr(&m.data).unwrap();
                assert_eq!(js.name, ["a", "joint2", "joint3"]);
                assert_eq!(js.position, [1.0, 2.0, 3.0]);
                indexed += 1;
            }
        }
    }
    assert_eq!(indexed, 3);
}

/// The bytes of a JointState message of one joint, derived by hand from XCDR1: the
/// header; `sec`, `nanosec`; `frame_id` (length 1, the NUL); 3 bytes of padding to the
/// names' count, the count, "a" (length 2, `a`, NUL); 2 bytes of padding to the
/// positions' count, the count, the float64 (already at 8); each of the other two arrays
/// a count, 4 bytes of padding and the float64.
#[test]
fn a_joint_state_is_xcdr1_as_ros_2_writes_it() {
    let mut f = McapFile::new(std::io::Cursor::new(Vec::new())).unwrap();
    let mut joints = JointStates::declare(&mut f, "/master/joint_states", vec!["a".into()]).unwrap();
    joints.step(&mut f, 1_000_000_002, [JointValue { position: 1.0, velocity: 2.0, effort: 3.0 }]).unwrap();
    let bytes = f.finish().unwrap().into_inner();
    let m = mcap::MessageStream::new(&bytes).unwrap().next().unwrap().unwrap();
    let mut want = vec![0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0];
    want.extend([1, 0, 0, 0, 2, 0, 0, 0, b'a', 0, 0, 0]);
    want.extend([1, 0, 0, 0]);
    want.extend(1.0f64.to_le_bytes());
    for v in [2.0f64, 3.0] {
        want.extend([1, 0, 0, 0, 0, 0, 0, 0]);
        want.extend(v.to_le_bytes());
    }
    assert_eq!(m.data.as_ref(), want.as_slice());
    assert_eq!(m.log_time, 1_000_000_002);
}

/// A file of zstd or of lz4 chunks: the `mcap` crate's validating reader, with its zstd
/// decoder and our lz4 decompressor, checks every chunk's CRC of its decompressed records
/// and the data and summary sections' CRCs; the chunk indexes say `zstd` or `lz4` with
/// both sizes; our reader reads every message the uncompressed file has; a wrong chunk
/// CRC is caught.
#[test]
fn compressed_chunks_read_back_with_every_crc_checked() {
    for compression in [Compression::Zstd, Compression::Lz4] {
        compressed_chunks_read_back(compression);
    }
}

fn compressed_chunks_read_back(compression: Compression) {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let write = |compression: Compression| {
        let mut f = McapFile::new(std::io::Cursor::new(Vec::new())).unwrap().compressed(compression);
        f.attach("scenario.toml", "application/toml", b"name = \"x\"", 0).unwrap();
        for k in 0..3000 {
            f.write("/master", &side_row(k)).unwrap();
        }
        f.finish().unwrap().into_inner()
    };
    let (packed, plain) = (write(compression), write(Compression::None));
    assert!(packed.len() * 2 < plain.len(), "{} bytes against {}", packed.len(), plain.len());
    let validate = |bytes: &[u8]| -> Result<usize, mcap::McapError> {
        let options = LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_check_finishes_after_end_magic(true);
        let mut reader = LinearReader::new_with_options(options);
        reader.add_decompressor(Lz4Frames::default())?;
        let (mut rest, mut messages) = (bytes, 0);
        while let Some(event) = reader.next_event() {
            match event? {
                LinearReadEvent::ReadRequest(need) => {
                    let k = need.min(rest.len());
                    reader.insert(k).copy_from_slice(&rest[..k]);
                    reader.notify_read(k);
                    rest = &rest[k..];
                }
                LinearReadEvent::Record { opcode, .. } => messages += usize::from(opcode == 0x05),
            }
        }
        Ok(messages)
    };
    assert_eq!(validate(&packed).unwrap(), 3000 * SideRow::TOPICS.len());
    let summary = mcap::Summary::read(&packed).unwrap().expect("a summary");
    assert!(summary.chunk_indexes.len() > 1);
    for c in &summary.chunk_indexes {
        assert_eq!(c.compression, compression.name());
        assert!(c.compressed_size < c.uncompressed_size, "{c:?}");
    }
    let texts = |r: McapRead| -> Vec<(String, Vec<(u64, String)>)> {
        let msg = |(t, f): &(u64, common::output::topics::Fields)| (*t, format!("{f:?}"));
        r.topics.into_iter().map(|(name, t)| (name, t.messages.iter().map(msg).collect())).collect()
    };
    let (a, b) = (read(&packed).unwrap(), read(&plain).unwrap());
    assert_eq!((a.torn.as_deref(), a.attachments.len()), (None, 1));
    assert_eq!(texts(a), texts(b));
    // The first chunk's uncompressed_crc (after the opcode, length, two times and the
    // uncompressed size) made wrong: both readers stop there.
    let chunk = summary.chunk_indexes[0].chunk_start_offset as usize;
    let mut bad = packed.clone();
    bad[chunk + 9 + 24] ^= 0xff;
    assert!(validate(&bad).unwrap_err().to_string().contains("CRC"), "{:?}", validate(&bad));
    let torn = read(&bad).unwrap();
    assert!(torn.torn.as_deref().is_some_and(|t| t.contains("CRC")), "{:?}", torn.torn);
    assert!(torn.topics.get("/master/trace").is_none_or(|t| t.messages.is_empty()));
}
