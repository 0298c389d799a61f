//! The side's MCAP recording (`trace.mcap`, and its later pieces `trace.2.mcap`, ...:
//! [`crate::mcap::pieces`]), on its own writer thread like the CSV files of [`super`]: the
//! loop hands it typed rows over a bounded queue it never waits on nor wakes; the thread
//! takes them every [`super::POLL`], writes them on their topics (and, every
//! [`JOINT_STATE_PERIOD_NS`], a step's trace rows, one a joint, as one JointState on
//! `/<role>/joint_states`), closes a chunk
//! (compressed as [`TapeOptions::compression`] says) and flushes it every
//! [`FLUSH_EVERY`], so that after a crash the file reads up to its last flushed chunk
//! (`crate::mcap::read`), and starts a new piece before a step once the current one has
//! reached [`TapeOptions::max_bytes`] or spans [`TapeOptions::max_duration_ns`]. A full
//! queue or a failed write loses rows, counted, never a step.

use super::{Counts, RecordStats, Recorder};
use crate::mcap::{pieces, Compression, JointStates, JointValue, McapFile, JOINT_STATES};
use common::output::{InboxRow, SideRow, Topics};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the writer closes its chunk and flushes it: what a SIGKILL can cost.
pub const FLUSH_EVERY: Duration = Duration::from_millis(200);
/// The side's JointState topic is a view for robot-model panels at this period: a
/// step's message is written when the step is the first at or after the next multiple
/// of it (and at each piece's first step); every joint's values at every recorded step
/// are on the trace topic.
pub const JOINT_STATE_PERIOD_NS: i64 = 10_000_000;
/// Rows that may wait for the writer (trace and inbox together).
const QUEUE_ROWS: usize = 2 * super::QUEUE_ROWS;

/// How a side's MCAP recording is written.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TapeOptions {
    pub compression: Compression,
    /// A new piece starts before the first step at which the current one holds this many
    /// bytes ([`McapFile::bytes`]: the open chunk counted uncompressed).
    pub max_bytes: Option<u64>,
    /// A new piece starts before the first step at least this long after the piece's
    /// first step, in run time.
    pub max_duration_ns: Option<i64>,
}

/// Where a side's loop puts one kind of row (trace or inbox): its CSV file, the side's
/// MCAP file, or both (`--trace`).
#[derive(Debug)]
pub struct Sink {
    pub csv: Option<Recorder<Item>>,
    pub mcap: Option<Feed>,
}

impl Sink {
    /// Queues `row` for each file; never waits.
    pub fn put<T: Logged>(&self, row: &T) {
        if let Some(csv) = &self.csv {
            csv.row(row.item());
        }
        if let Some(feed) = &self.mcap {
            feed.put(row.item());
        }
    }

    /// Finishes the CSV file (what it wrote and lost; nothing without one) and lets go
    /// of the MCAP feed.
    pub fn finish(self) -> RecordStats {
        self.csv.map(Recorder::finish).unwrap_or_default()
    }
}

/// A row for the side's files: the CSV recorder and the MCAP writer format it on their
/// threads.
#[derive(Debug, Clone)]
pub enum Item {
    Trace(SideRow),
    Inbox(InboxRow),
}

impl super::Line for Item {
    fn line(&self) -> String {
        use common::output::Record;
        match self {
            Item::Trace(row) => row.line(),
            Item::Inbox(row) => row.line(),
        }
    }
}

/// The side's MCAP recording being written by its own thread.
#[derive(Debug)]
pub struct Tape {
    feed: Feed,
    handle: Option<JoinHandle<()>>,
    /// The pieces' file names, in order, as each is created.
    pieces: Arc<Mutex<Vec<String>>>,
}

/// Where the loop puts rows for the [`Tape`]: cheap to clone, never waits.
#[derive(Debug, Clone)]
pub struct Feed {
    tx: Option<mpsc::SyncSender<Item>>,
    path: Arc<str>,
    counts: Arc<Counts>,
}

impl Feed {
    /// Queues one row; when the writer is [`QUEUE_ROWS`] behind the row is dropped and counted.
    pub fn put(&self, item: Item) {
        super::offer(self.tx.as_ref(), item, &self.counts, &self.path, QUEUE_ROWS);
    }
}

/// What every piece of a side's recording begins with: its topics under `/<role>`, the
/// `side` metadata record (`pairs`, and the piece's number as `piece`), the scenario
/// attached; the JointState topic's joints are named `joint_names` in joint order
/// (`joint1`, `joint2`, ... past them).
#[derive(Debug, Clone, Default)]
pub struct Opening {
    pub role: String,
    pub pairs: Vec<(String, String)>,
    pub scenario: Vec<u8>,
    pub joint_names: Vec<String>,
}

/// One piece being written.
struct Piece {
    f: McapFile<BufWriter<File>>,
    joints: JointStates,
    path: PathBuf,
    /// The run time of its first trace row, once it has one.
    first_ns: Option<i64>,
    /// The run time from which the next step has its JointState written, and whether
    /// the step being written has it.
    next_joint_state_ns: i64,
    joint_state: bool,
}

impl Opening {
    /// Creates piece `n` in `out` and writes what it begins with.
    fn open(&self, out: &Path, n: u32, compression: Compression) -> anyhow::Result<Piece> {
        let path = pieces::path(out, n);
        let mut f = McapFile::create(&path)?.compressed(compression);
        let prefix = format!("/{}", self.role);
        f.declare::<SideRow>(&prefix)?;
        f.declare::<InboxRow>(&prefix)?;
        let joints = JointStates::declare(&mut f, &format!("{prefix}/{JOINT_STATES}"), self.joint_names.clone())?;
        let mut pairs: std::collections::BTreeMap<String, String> = self.pairs.iter().cloned().collect();
        pairs.insert("piece".into(), n.to_string());
        f.metadata("side", pairs)?;
        f.attach("scenario.toml", "application/toml", &self.scenario, 0)?;
        f.flush()?;
        Ok(Piece { f, joints, path, first_ns: None, next_joint_state_ns: i64::MIN, joint_state: false })
    }
}

impl Piece {
    /// Writes the last step's JointState, the summary and the footer, and syncs the
    /// file; its size.
    fn finish(mut self) -> anyhow::Result<u64> {
        self.joints.flush(&mut self.f)?;
        let file = self.f.finish()?.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        Ok(file.metadata()?.len())
    }

    /// Whether a step at `t_ns` starts a new piece under `options`. The open chunk is
    /// counted uncompressed: once that reaches the size limit it is closed (compressed)
    /// and the file measured again, so that a piece is as large as the limit.
    fn is_full(&mut self, t_ns: i64, options: &TapeOptions) -> anyhow::Result<bool> {
        let Some(first) = self.first_ns else { return Ok(false) };
        if options.max_duration_ns.is_some_and(|d| t_ns >= first.saturating_add(d)) {
            return Ok(true);
        }
        let Some(max) = options.max_bytes else { return Ok(false) };
        if self.f.bytes() >= max && options.compression != Compression::None {
            self.f.flush()?;
        }
        Ok(self.f.bytes() >= max)
    }
}

impl Tape {
    /// Creates piece `first` of the recording in `out` (1: `trace.mcap`; a rejoining
    /// side's next free number) with what `opening` says, and starts the writer, which
    /// creates the pieces after it as `options` asks.
    pub fn create(out: &Path, first: u32, opening: Opening, options: TapeOptions) -> anyhow::Result<Self> {
        let piece = opening.open(out, first, options.compression)?;
        let (tx, rx) = mpsc::sync_channel(QUEUE_ROWS);
        let counts = Arc::new(Counts::default());
        let shown: Arc<str> = piece.path.display().to_string().into();
        let pieces = Arc::new(Mutex::new(vec![file_name(&piece.path)]));
        let handle = {
            let (counts, pieces, out) = (counts.clone(), pieces.clone(), out.to_path_buf());
            let writer = Writer { out, opening, options, number: first, counts, pieces, unflushed: 0, failed: false };
            std::thread::Builder::new().name("mcap-recorder".into()).spawn(move || {
                crate::rt::yield_to_the_loop();
                writer.run(piece, rx)
            })?
        };
        Ok(Self { feed: Feed { tx: Some(tx), path: shown, counts }, handle: Some(handle), pieces })
    }

    pub fn feed(&self) -> Feed {
        self.feed.clone()
    }

    /// Writes everything queued (once every [`Feed`] is gone), the last piece's summary
    /// and footer, syncs it and says what was written and lost, and which pieces.
    pub fn finish(mut self) -> (RecordStats, Vec<String>) {
        self.feed.tx.take();
        let panicked = self.handle.take().is_some_and(|h| h.join().is_err());
        let mut stats = self.feed.counts.stats();
        if panicked {
            stats.error = Some("the MCAP writer thread panicked".into());
        }
        let pieces = self.pieces.lock().unwrap_or_else(|e| e.into_inner()).clone();
        (stats, pieces)
    }
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned())
}

/// A row the side's MCAP file takes.
pub trait Logged: common::output::Record {
    fn item(&self) -> Item;
}

impl Logged for SideRow {
    fn item(&self) -> Item {
        Item::Trace(*self)
    }
}

impl Logged for InboxRow {
    fn item(&self) -> Item {
        Item::Inbox(self.clone())
    }
}

/// The writer thread's state: where pieces go, what they begin with, the counts.
struct Writer {
    out: PathBuf,
    opening: Opening,
    options: TapeOptions,
    /// The current piece's number.
    number: u32,
    counts: Arc<Counts>,
    pieces: Arc<Mutex<Vec<String>>>,
    /// Rows written since the last good flush.
    unflushed: u64,
    failed: bool,
}

impl Writer {
    /// Every [`super::POLL`] the rows queued (each trace row also into its step's
    /// JointState, written when the next step's first row comes and at the end of the
    /// piece), a new piece before a step when the current one is full, a chunk closed
    /// and flushed every [`FLUSH_EVERY`] while rows are pending; the first error stops
    /// the recording (logged once) and from then on rows are only counted.
    fn run(mut self, piece: Piece, rx: mpsc::Receiver<Item>) {
        let mut piece = Some(piece);
        let mut last_flush = Instant::now();
        super::poll(&rx, |queued| {
            for item in queued {
                match piece.take() {
                    Some(p) if !self.failed => piece = self.write(p, &item),
                    _ => {
                        self.counts.lost.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            if let Some(p) = piece.as_mut() {
                if self.unflushed > 0 && last_flush.elapsed() >= FLUSH_EVERY {
                    match p.f.flush() {
                        Ok(()) => {
                            self.counts.written.fetch_add(std::mem::take(&mut self.unflushed), Ordering::Relaxed);
                        }
                        Err(e) => {
                            self.fail(&p.path, e);
                            piece = None;
                        }
                    }
                    last_flush = Instant::now();
                }
            }
        });
        let Some(p) = piece else { return };
        let path = p.path.clone();
        match p.finish() {
            Ok(bytes) => {
                self.counts.written.fetch_add(self.unflushed, Ordering::Relaxed);
                self.counts.bytes.fetch_add(bytes, Ordering::Relaxed);
            }
            Err(e) => self.fail(&path, e),
        }
    }

    /// Writes one row into `piece`, or into the next piece when this row starts a step
    /// the piece has no room for; the piece written to, `None` after an error.
    fn write(&mut self, mut piece: Piece, item: &Item) -> Option<Piece> {
        if let Item::Trace(row) = item {
            let t_ns = row.log_time_ns();
            if row.joint == 0 {
                match piece.is_full(t_ns, &self.options) {
                    Ok(true) => piece = self.next_piece(piece)?,
                    Ok(false) => {}
                    Err(e) => {
                        self.fail(&piece.path, e);
                        return None;
                    }
                }
            }
            piece.first_ns.get_or_insert(t_ns);
            if row.joint == 0 {
                piece.joint_state = t_ns >= piece.next_joint_state_ns;
                if piece.joint_state {
                    piece.next_joint_state_ns = (t_ns.div_euclid(JOINT_STATE_PERIOD_NS) + 1) * JOINT_STATE_PERIOD_NS;
                }
            }
        }
        let prefix = format!("/{}", self.opening.role);
        let written = match item {
            Item::Trace(row) => piece.f.write(&prefix, row).and_then(|()| {
                let value = JointValue { position: row.x, velocity: row.v, effort: row.force };
                match piece.joint_state {
                    true => piece.joints.push(&mut piece.f, row.log_time_ns(), row.joint as usize, value),
                    false => Ok(()),
                }
            }),
            Item::Inbox(row) => piece.f.write(&prefix, row),
        };
        match written {
            Ok(()) => {
                self.unflushed += 1;
                Some(piece)
            }
            Err(e) => {
                self.fail(&piece.path, e);
                None
            }
        }
    }

    /// Finishes `piece` (its rows are then written) and opens the next.
    fn next_piece(&mut self, piece: Piece) -> Option<Piece> {
        let path = piece.path.clone();
        match piece.finish() {
            Ok(bytes) => {
                self.counts.written.fetch_add(std::mem::take(&mut self.unflushed), Ordering::Relaxed);
                self.counts.bytes.fetch_add(bytes, Ordering::Relaxed);
            }
            Err(e) => {
                self.fail(&path, e);
                return None;
            }
        }
        self.number += 1;
        match self.opening.open(&self.out, self.number, self.options.compression) {
            Ok(next) => {
                tracing::info!("{} is full: the recording goes on in {}", path.display(), next.path.display());
                self.pieces.lock().unwrap_or_else(|e| e.into_inner()).push(file_name(&next.path));
                Some(next)
            }
            Err(e) => {
                self.fail(&pieces::path(&self.out, self.number), e);
                None
            }
        }
    }

    /// Logs the first error once and counts the rows not flushed as lost.
    fn fail(&mut self, path: &Path, e: anyhow::Error) {
        tracing::error!("cannot write {}: {e:#}: MCAP recording stops, control goes on", path.display());
        *self.counts.error.lock().unwrap_or_else(|e| e.into_inner()) = Some(format!("{e:#}"));
        self.counts.lost.fetch_add(std::mem::take(&mut self.unflushed), Ordering::Relaxed);
        self.failed = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opening(role: &str, joint_names: Vec<String>) -> Opening {
        Opening { role: role.into(), pairs: vec![("run".into(), "r".into())], scenario: b"x = 1".to_vec(), joint_names }
    }

    #[test]
    fn rows_go_on_their_topics() {
        let dir = tempfile::tempdir().unwrap();
        let tape = Tape::create(dir.path(), 1, opening("slave", Vec::new()), TapeOptions::default()).unwrap();
        let feed = tape.feed();
        for k in 0..5 {
            feed.put(Item::Trace(SideRow { t_s: k as f64 * 1e-3, ..SideRow::default() }));
        }
        let inbox = InboxRow::of_force(1, 5, 0, &[1.0], common::gate::Verdict::Accepted).next().unwrap();
        feed.put(Item::Inbox(inbox));
        drop(feed);
        let (stats, pieces) = tape.finish();
        assert_eq!((stats.rows_written, stats.rows_lost, stats.error), (6, 0, None));
        assert_eq!(pieces, ["trace.mcap"]);
        let path = dir.path().join("trace.mcap");
        let r = crate::mcap::read(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(r.torn, None);
        assert_eq!(r.topics["/slave/trace"].messages.len(), 5);
        assert_eq!(r.topics["/slave/inbox"].messages.len(), 1);
        assert_eq!(r.attachments[0].2, b"x = 1");
        assert_eq!((r.metadata[0].1["run"].as_str(), r.metadata[0].1["piece"].as_str()), ("r", "1"));
        assert_eq!(stats.bytes_written, std::fs::metadata(&path).unwrap().len());
        assert_eq!(pieces::next(dir.path()), 2);
    }

    /// A side of two joints, a step every 4 ms: its thread gathers a step's two trace
    /// rows into one JointState on `/master/joint_states`, for the first step at or after
    /// each multiple of 10 ms (0, 12, 20, 32 ms), and counts rows, not messages.
    #[test]
    fn a_steps_trace_rows_are_one_joint_state_every_10_ms() {
        let dir = tempfile::tempdir().unwrap();
        let names = vec!["j1".to_string(), "j2".to_string()];
        let tape = Tape::create(dir.path(), 1, opening("master", names), TapeOptions::default()).unwrap();
        let feed = tape.feed();
        let row = |k: u32, joint: u32| SideRow {
            t_s: (k * 4_000_000) as f64 * 1e-9,
            x: 0.1 * k as f64 + joint as f64,
            v: 0.7 * k as f64,
            force: -1.25 * joint as f64,
            joint,
            ..SideRow::default()
        };
        let rows: Vec<SideRow> = (0..10).flat_map(|k| [row(k, 0), row(k, 1)]).collect();
        rows.iter().for_each(|r| feed.put(Item::Trace(*r)));
        drop(feed);
        let (stats, _) = tape.finish();
        assert_eq!((stats.rows_written, stats.rows_lost, stats.error), (20, 0, None));
        let r = crate::mcap::read(&std::fs::read(dir.path().join("trace.mcap")).unwrap()).unwrap();
        assert_eq!(r.topics["/master/trace"].messages.len(), 20);
        let js = &r.topics["/master/joint_states"];
        assert_eq!(js.schema_name, "sensor_msgs/msg/JointState");
        let times: Vec<u64> = js.messages.iter().map(|m| m.0).collect();
        assert_eq!(times, [0, 12_000_000, 20_000_000, 32_000_000]);
        for (t, fields) in &js.messages {
            let value = |name: &str| fields.iter().find(|(n, _)| n == name).map(|(_, v)| v.csv_text()).unwrap();
            let k = (*t / 4_000_000) as usize;
            let step = &rows[2 * k..2 * k + 2];
            assert_eq!((value("name[0]"), value("name[1]")), ("j1".into(), "j2".into()));
            for (j, r) in step.iter().enumerate() {
                assert_eq!(value(&format!("position[{j}]")), r.x.to_string());
                assert_eq!(value(&format!("velocity[{j}]")), r.v.to_string());
                assert_eq!(value(&format!("effort[{j}]")), r.force.to_string());
            }
        }
    }

    /// The rows of a side of two joints, 1 ms apart with an inbox row a step, NaN where
    /// a side has none, every value distinct.
    fn steps(n: u32) -> Vec<Item> {
        let mut items = Vec::new();
        for k in 0..n {
            let force = [0.5 * k as f64];
            let accepted = common::gate::Verdict::Accepted;
            let inbox = InboxRow::of_force(k as i64, k as i64 * 1_000_000 - 300, k as u64, &force, accepted);
            items.extend(inbox.map(Item::Inbox));
            for joint in 0..2 {
                // As a side stamps its rows: the step's ns in seconds.
                let t = (k as i64 * 1_000_000) as f64 * 1e-9;
                let row = SideRow {
                    t_s: t,
                    x: t.sin() + joint as f64,
                    v: t.cos(),
                    lateness_s: 1e-6 * k as f64,
                    device_age_s: f64::NAN,
                    joint,
                    epoch: k,
                    ..SideRow::default()
                };
                items.push(Item::Trace(row));
            }
        }
        items
    }

    /// Writes `items` with `options` into a fresh folder; the folder and what finish said.
    fn record(items: &[Item], options: TapeOptions) -> (tempfile::TempDir, RecordStats, Vec<String>) {
        let dir = tempfile::tempdir().unwrap();
        let names = vec!["a".to_string(), "b".to_string()];
        let tape = Tape::create(dir.path(), 1, opening("slave", names), options).unwrap();
        let feed = tape.feed();
        items.iter().for_each(|i| feed.put(i.clone()));
        drop(feed);
        let (stats, pieces) = tape.finish();
        (dir, stats, pieces)
    }

    /// Asserts that `got` are the rows of `want`'s lines, naming the first that is not.
    fn same_lines<R: common::output::Record>(got: &[R], want: &[String]) {
        let got: Vec<String> = got.iter().map(|r| r.line()).collect();
        if let Some(k) = (0..got.len().min(want.len())).find(|&k| got[k] != want[k]) {
            panic!("row {k}: read back `{}`, written `{}`", got[k], want[k]);
        }
        assert_eq!(got.len(), want.len(), "rows read back and written");
    }

    fn lines(items: &[Item]) -> (Vec<String>, Vec<String>) {
        use common::output::Record;
        let trace = items.iter().filter_map(|i| if let Item::Trace(r) = i { Some(r.line()) } else { None }).collect();
        let inbox = items.iter().filter_map(|i| if let Item::Inbox(r) = i { Some(r.line()) } else { None }).collect();
        (trace, inbox)
    }

    /// Split every second of run time: pieces of 1000 steps each (the last of 500), each
    /// a finished MCAP file with its own topics, metadata (its number) and scenario, a
    /// JointState every 10 steps from its first; together they are the rows written, in
    /// order, none lost or twice, each as its CSV line reads.
    #[test]
    fn a_recording_split_by_time_is_whole_across_its_pieces() {
        let items = steps(3500);
        let second = TapeOptions { max_duration_ns: Some(1_000_000_000), ..TapeOptions::default() };
        let (dir, stats, names) = record(&items, second);
        assert_eq!(names, ["trace.mcap", "trace.2.mcap", "trace.3.mcap", "trace.4.mcap"]);
        assert_eq!((stats.rows_written, stats.rows_lost), (items.len() as u64, 0));
        let mut bytes = 0;
        for (k, (n, path)) in pieces::list(dir.path()).into_iter().enumerate() {
            assert_eq!((n as usize, file_name(&path)), (k + 1, names[k].clone()));
            let data = std::fs::read(&path).unwrap();
            bytes += data.len() as u64;
            let r = crate::mcap::read(&data).unwrap();
            assert_eq!(r.torn, None, "{}", path.display());
            assert_eq!(r.metadata[0].1["piece"], (k + 1).to_string());
            assert_eq!(r.attachments[0].0, "scenario.toml");
            let plant: Vec<u64> = r.topics["/slave/trace"].messages.iter().map(|m| m.0).collect();
            let want: Vec<u64> =
                (k as u64 * 1000..((k as u64 + 1) * 1000).min(3500)).flat_map(|s| [s * 1_000_000; 2]).collect();
            assert_eq!(plant, want, "piece {}", k + 1);
            let joint_states: Vec<u64> = r.topics["/slave/joint_states"].messages.iter().map(|m| m.0).collect();
            assert_eq!(joint_states, want.iter().step_by(2 * 10).copied().collect::<Vec<_>>(), "piece {}", k + 1);
        }
        assert_eq!(bytes, stats.bytes_written);
        let back = pieces::read_side(dir.path(), "slave").unwrap();
        assert!(back.torn.is_empty());
        let (trace, inbox) = lines(&items);
        same_lines(&back.trace, &trace);
        same_lines(&back.inbox, &inbox);
        let last = pieces::last_trace_rows(dir.path(), "slave", 2).unwrap().unwrap();
        same_lines(&last, &trace[trace.len() - 2..]);
    }

    /// Split by size: every piece but the last ends before the first step at which it
    /// holds the limit, so it is the limit plus at most a step and the summary, with or
    /// without compression; the compressed pieces are fewer.
    #[test]
    fn a_recording_split_by_size_keeps_each_piece_near_the_limit() {
        let items = steps(3000);
        let limit = 100_000;
        let mut counts = Vec::new();
        for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
            let options = TapeOptions { compression, max_bytes: Some(limit), ..TapeOptions::default() };
            let (dir, stats, names) = record(&items, options);
            let list = pieces::list(dir.path());
            assert_eq!(list.len(), names.len());
            for (k, (_, path)) in list.iter().enumerate() {
                let len = std::fs::metadata(path).unwrap().len();
                let last = k + 1 == list.len();
                assert!(
                    len < limit + 16 * 1024 && (last || len >= limit),
                    "{compression:?} piece {}: {len} bytes",
                    k + 1
                );
                let r = crate::mcap::read(&std::fs::read(path).unwrap()).unwrap();
                assert_eq!(r.torn, None);
                // Each piece's first step is whole: its two joints.
                let plant = &r.topics["/slave/trace"].messages;
                assert!(plant.len() % 2 == 0 && plant[0].0 == plant[1].0, "piece {}", k + 1);
            }
            let back = pieces::read_side(dir.path(), "slave").unwrap();
            same_lines(&back.trace, &lines(&items).0);
            assert_eq!(stats.rows_written, items.len() as u64);
            counts.push(list.len());
        }
        assert!(counts[0] > 1 && counts[1] > counts[0], "{counts:?}");
    }
}
