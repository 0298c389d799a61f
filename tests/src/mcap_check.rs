//! Checks an MCAP file read back (`runtime::mcap::read`) against the CSV file it was
//! written beside: every expected topic with a `ros2msg` schema and CDR messages, one
//! message per CSV row, at the row's run time, each field equal to the CSV column of
//! its name. Values are compared in the CSV's own text (`Display`, the shortest digits
//! that read back to the same `f64`), so equal text is equal bits for every float but
//! NaN, which is NaN on both sides.

use runtime::mcap::McapRead;

/// The topics of `teleop sim`'s trace under `/<scheme>/`, as docs/src/guide/looking.md
/// lists them.
pub const TRACE_TOPICS: [&str; 11] = [
    "master/plant",
    "slave/plant",
    "target",
    "master/predictor",
    "slave/predictor",
    "master/delay",
    "slave/delay",
    "channel",
    "master/energy",
    "slave/energy",
    "channel/energy",
];
/// The topics of a side's trace under `/<role>/`: one, the row.
pub const SIDE_TOPICS: [&str; 1] = ["trace"];

/// A CSV file as its header and rows of cells (the files here are never quoted).
pub fn cells(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let complete = &text[..text.rfind('\n').map_or(0, |i| i + 1)];
    let mut lines = complete.lines();
    let header = lines.next().unwrap_or_default().split(',').map(str::to_string).collect();
    (header, lines.map(|l| l.split(',').map(str::to_string).collect()).collect())
}

/// Checks topics `prefix/<name>` for `names` against `rows` of a CSV file with
/// `header`; `time_ns` gives a row's log time from its cells. Returns the number of
/// messages compared; panics naming the first difference.
pub fn check_topics(
    r: &McapRead,
    prefix: &str,
    names: &[&str],
    header: &[String],
    rows: &[&Vec<String>],
    time_ns: impl Fn(&[String]) -> u64,
) -> usize {
    let mut compared = 0;
    for name in names {
        let topic = format!("{prefix}/{name}");
        let t = r.topics.get(&topic).unwrap_or_else(|| panic!("no topic {topic}: {:?}", r.topics.keys()));
        assert_eq!((t.schema_encoding.as_str(), t.message_encoding.as_str()), ("ros2msg", "cdr"), "{topic}");
        assert!(t.schema_name.starts_with("teleop/msg/"), "{topic}: schema {}", t.schema_name);
        assert_eq!(t.messages.len(), rows.len(), "{topic}: messages against CSV rows");
        for (k, ((log_time, fields), row)) in t.messages.iter().zip(rows).enumerate() {
            assert_eq!(*log_time, time_ns(row), "{topic} message {k}: log time");
            for (field, value) in fields {
                let col =
                    header.iter().position(|h| h == field).unwrap_or_else(|| panic!("{topic}: no column {field}"));
                assert_eq!(value.csv_text(), row[col], "{topic} message {k} field {field}");
                compared += 1;
            }
        }
    }
    compared
}

/// Seconds in a `t_s` cell as the ns of its step.
pub fn t_ns(cell: &str) -> u64 {
    (cell.parse::<f64>().expect("t_s is a number") * 1e9).round() as u64
}

/// Checks a `teleop sim`/`teleop run` trace.mcap against its trace.csv, every scheme;
/// every column but `scheme` and `t_s` must be on some topic. Returns the values compared.
pub fn check_trace(r: &McapRead, csv: &str) -> usize {
    let (header, rows) = cells(csv);
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    let (scheme, t) = (col("scheme"), col("t_s"));
    let mut schemes: Vec<&str> = rows.iter().map(|r| r[scheme].as_str()).collect();
    schemes.dedup();
    assert!(!schemes.is_empty(), "no rows");
    let mut compared = 0;
    for s in &schemes {
        let mine: Vec<&Vec<String>> = rows.iter().filter(|r| r[scheme] == *s).collect();
        compared += check_topics(r, &format!("/{s}"), &TRACE_TOPICS, &header, &mine, |row| t_ns(&row[t]));
    }
    assert_all_columns_recorded(r, &format!("/{}/", schemes[0]), &header);
    compared
}

/// Checks a side's topics under `prefix` against its trace.csv and inbox.csv.
pub fn check_side(r: &McapRead, prefix: &str, trace_csv: &str, inbox_csv: &str) -> usize {
    let (header, rows) = cells(trace_csv);
    let t = header.iter().position(|h| h == "t_s").unwrap();
    let rows: Vec<&Vec<String>> = rows.iter().collect();
    let mut compared = check_topics(r, prefix, &SIDE_TOPICS, &header, &rows, |row| t_ns(&row[t]));
    let (ih, irows) = cells(inbox_csv);
    let recv = ih.iter().position(|h| h == "recv_ns").unwrap();
    let irows: Vec<&Vec<String>> = irows.iter().collect();
    compared += check_topics(r, prefix, &["inbox"], &ih, &irows, |row| row[recv].parse::<u64>().unwrap_or(0));
    assert_all_columns_recorded(r, &format!("{prefix}/"), &header);
    assert_all_columns_recorded(r, &format!("{prefix}/"), &ih);
    compared
}

/// Checks the emulator's releases topic under `prefix` against its releases.csv.
pub fn check_releases(r: &McapRead, prefix: &str, releases_csv: &str) -> usize {
    let (header, rows) = cells(releases_csv);
    let t = header.iter().position(|h| h == "t_s").unwrap();
    let rows: Vec<&Vec<String>> = rows.iter().collect();
    let compared = check_topics(r, prefix, &["releases"], &header, &rows, |row| t_ns(&row[t]));
    assert_all_columns_recorded(r, &format!("{prefix}/"), &header);
    compared
}

/// Every CSV column but `scheme` and `t_s` is a field of a topic under `prefix`.
fn assert_all_columns_recorded(r: &McapRead, prefix: &str, header: &[String]) {
    let fields: Vec<String> = r
        .topics
        .iter()
        .filter(|(name, _)| name.starts_with(prefix))
        .flat_map(|(_, t)| {
            t.schema_text.lines().filter_map(|l| l.split_whitespace().nth(1)).map(str::to_string).collect::<Vec<_>>()
        })
        .collect();
    for h in header.iter().filter(|h| *h != "scheme" && *h != "t_s") {
        assert!(fields.contains(h), "column {h} is on no topic under {prefix}");
    }
}

/// One joint of a step as the CSV files have it: position, velocity and effort, each in
/// the CSV's text.
pub type JointCells = [String; 3];

/// A step of every joint: its log time and each joint's cells, in joint order.
pub type JointStep = (u64, Vec<JointCells>);

/// Each step of `scheme` in a `teleop sim`/`teleop run` trace, every joint's CSV (joint 1's
/// `trace.csv` first, then `trace-2.csv`, ...) giving its joint: the master's `xm`, `vm`,
/// `fh`, or the slave's `xs`, `vs`, `fe`.
pub fn trace_joint_steps(csvs: &[String], scheme: &str, role: &str) -> Vec<JointStep> {
    let cols = if role == "master" { ["xm", "vm", "fh"] } else { ["xs", "vs", "fe"] };
    let joints: Vec<Vec<(u64, JointCells)>> = csvs
        .iter()
        .map(|csv| {
            let (header, rows) = cells(csv);
            let at = |n: &str| header.iter().position(|h| h == n).unwrap();
            let (s, t) = (at("scheme"), at("t_s"));
            rows.iter().filter(|r| r[s] == scheme).map(|r| (t_ns(&r[t]), cols.map(|c| r[at(c)].clone()))).collect()
        })
        .collect();
    (0..joints[0].len())
        .map(|k| {
            let t = joints[0][k].0;
            for j in &joints {
                assert_eq!(j[k].0, t, "step {k}: the joints' trace rows are at other times");
            }
            (t, joints.iter().map(|j| j[k].1.clone()).collect())
        })
        .collect()
}

/// Each step of a side's trace.csv (its `J` rows alike in `t_s`, `joint` 0 to `J - 1`):
/// every joint's `x`, `v` and `force`.
pub fn side_joint_steps(trace_csv: &str) -> Vec<JointStep> {
    let (header, rows) = cells(trace_csv);
    let at = |n: &str| header.iter().position(|h| h == n).unwrap();
    let (t, joint) = (at("t_s"), at("joint"));
    let mut steps: Vec<JointStep> = Vec::new();
    for r in &rows {
        let cells = ["x", "v", "force"].map(|c| r[at(c)].clone());
        match steps.last_mut() {
            Some((at_ns, joints)) if *at_ns == t_ns(&r[t]) && r[joint] != "0" => joints.push(cells),
            _ => steps.push((t_ns(&r[t]), vec![cells])),
        }
    }
    steps
}

/// The steps of a side's own recording (one piece, from its first step) that have a
/// JointState: the first at or after each multiple of 10 ms of run time.
pub fn every_10_ms(steps: &[JointStep]) -> Vec<JointStep> {
    let mut next = 0;
    let mut kept = Vec::new();
    for step in steps {
        if kept.is_empty() || step.0 >= next {
            next = (step.0 / 10_000_000 + 1) * 10_000_000;
            kept.push(step.clone());
        }
    }
    kept
}

/// Checks the `sensor_msgs/msg/JointState` topic `topic` against `steps`: one message a
/// step at its log time, stamped with it, every joint named `names[j]` with the CSV's
/// position, velocity and effort bit for bit. Returns the values compared.
pub fn check_joint_states(r: &McapRead, topic: &str, names: &[&str], steps: &[JointStep]) -> usize {
    let t = r.topics.get(topic).unwrap_or_else(|| panic!("no topic {topic}: {:?}", r.topics.keys()));
    assert_eq!(t.schema_name, "sensor_msgs/msg/JointState", "{topic}");
    assert_eq!(t.schema_text, runtime::mcap::JOINT_STATE_SCHEMA, "{topic}");
    assert_eq!((t.schema_encoding.as_str(), t.message_encoding.as_str()), ("ros2msg", "cdr"), "{topic}");
    assert_eq!(t.messages.len(), steps.len(), "{topic}: messages against steps");
    let mut compared = 0;
    for (k, ((log_time, fields), (t_ns, joints))) in t.messages.iter().zip(steps).enumerate() {
        assert_eq!(log_time, t_ns, "{topic} message {k}: log time");
        let mut want = vec![
            format!("header.stamp.sec={}", t_ns / 1_000_000_000),
            format!("header.stamp.nanosec={}", t_ns % 1_000_000_000),
            "header.frame_id=".to_string(),
        ];
        want.extend(joints.iter().enumerate().map(|(j, _)| format!("name[{j}]={}", names[j])));
        for (i, array) in ["position", "velocity", "effort"].iter().enumerate() {
            want.extend(joints.iter().enumerate().map(|(j, c)| format!("{array}[{j}]={}", c[i])));
        }
        let got: Vec<String> = fields.iter().map(|(n, v)| format!("{n}={}", v.csv_text())).collect();
        assert_eq!(got, want, "{topic} message {k}");
        compared += 3 * joints.len();
    }
    compared
}

/// Validates a whole MCAP file with the `mcap` crate's linear reader (with its own
/// `zstd` decoder and the runtime's `lz4` decompressor): every chunk's CRC of its decompressed records, the data
/// section's and the summary's CRCs, nothing after the end magic; and its summary's
/// chunk indexes, each of compression `compression`. Returns the number of messages;
/// panics naming what is wrong.
pub fn validate(bytes: &[u8], compression: &str, what: &str) -> usize {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let options = LinearReaderOptions::default()
        .with_validate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_check_finishes_after_end_magic(true);
    let mut reader = LinearReader::new_with_options(options);
    reader.add_decompressor(runtime::mcap::Lz4Frames::default()).expect("a decompressor");
    let (mut rest, mut messages) = (bytes, 0);
    while let Some(event) = reader.next_event() {
        match event.unwrap_or_else(|e| panic!("{what}: {e}")) {
            LinearReadEvent::ReadRequest(need) => {
                let k = need.min(rest.len());
                reader.insert(k).copy_from_slice(&rest[..k]);
                reader.notify_read(k);
                rest = &rest[k..];
            }
            LinearReadEvent::Record { opcode, data } => {
                mcap::parse_record(opcode, data).unwrap_or_else(|e| panic!("{what}: {e}"));
                messages += usize::from(opcode == 0x05);
            }
        }
    }
    let summary = mcap::Summary::read(bytes).unwrap_or_else(|e| panic!("{what}: {e}")).expect("a summary");
    assert!(!summary.chunk_indexes.is_empty(), "{what}: no chunk");
    for c in &summary.chunk_indexes {
        assert_eq!(c.compression, compression, "{what}: {c:?}");
    }
    let stats = summary.stats.as_ref().unwrap_or_else(|| panic!("{what}: no statistics"));
    assert_eq!(stats.message_count as usize, messages, "{what}: statistics");
    messages
}

/// Where Foxglove's MCAP reader (`@mcap/core`) and `fzstd` are installed: the folder
/// `TELEOP_NODE_MODULES` names (`.ci/run` sets it), else the tools cache's.
fn node_modules() -> std::path::PathBuf {
    match std::env::var_os("TELEOP_NODE_MODULES") {
        Some(dir) => dir.into(),
        None => std::path::Path::new(&std::env::var_os("HOME").unwrap_or_default())
            .join(".cache/teleop-ci-tools/npm/node_modules"),
    }
}

/// The file as Foxglove's indexed reader sees it (`tests/js/read-mcap.cjs`, through the
/// chunk and message indexes): its chunk count, compressions, messages a topic and
/// whether they came in log-time order. `None`, said on stderr, where `node` or the
/// modules are missing, which fails the test under `CI=true`; a file the reader
/// refuses panics with its error.
pub fn foxglove_read(path: &std::path::Path) -> Option<serde_json::Value> {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("js/read-mcap.cjs");
    let modules = node_modules();
    let out = match modules.join("@mcap/core").exists() {
        true => std::process::Command::new("node").arg(&script).arg(path).env("NODE_PATH", &modules).output().ok(),
        false => None,
    };
    let Some(out) = out else {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "no node or no @mcap/core in {}", modules.display());
        eprintln!("skipped: Foxglove's reader (node, @mcap/core in {}) is not here", modules.display());
        return None;
    };
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "Foxglove's reader refuses {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: not JSON ({e}): {text}", script.display())))
}
