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
/// The topics of a side's trace under `/<role>/`.
pub const SIDE_TOPICS: [&str; 7] = ["plant", "predictor", "delay", "safe", "loop", "device", "energy"];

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
