//! The side's MCAP recording (`trace.mcap`), on its own writer thread like the CSV
//! files of [`super`]: the loop hands it typed rows over a bounded queue it never waits
//! on nor wakes; the thread takes them every [`super::POLL`], writes them on their topics
//! (and each step's trace rows, one a joint, as one JointState on `/<role>/joint_states`)
//! and closes a chunk and flushes it every
//! [`FLUSH_EVERY`], so that after a crash the file reads up to its last flushed chunk
//! (`crate::mcap::read`). A full queue or a failed write loses rows, counted, never a step.

use super::{Counts, RecordStats, Recorder};
use crate::mcap::{JointStates, JointValue, McapFile, JOINT_STATES};
use common::output::{InboxRow, SideRow, Topics};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the writer closes its chunk and flushes it: what a SIGKILL can cost.
pub const FLUSH_EVERY: Duration = Duration::from_millis(200);
/// Rows that may wait for the writer (trace and inbox together).
const QUEUE_ROWS: usize = 2 * super::QUEUE_ROWS;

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

/// The side's MCAP file being written by its own thread.
#[derive(Debug)]
pub struct Tape {
    feed: Feed,
    handle: Option<JoinHandle<()>>,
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

/// The file a side writes its MCAP to in `out`: `trace.mcap`, or for a side that
/// rejoins its run, the first of `trace.2.mcap`, `trace.3.mcap`, ... not there yet
/// (an MCAP file cannot be appended to once its writer died; `teleop run` joins them).
pub fn path_in(out: &Path, rejoining: bool) -> PathBuf {
    let first = out.join("trace.mcap");
    if !rejoining || !first.exists() {
        return first;
    }
    (2..).map(|n| out.join(format!("trace.{n}.mcap"))).find(|p| !p.exists()).unwrap_or(first)
}

impl Tape {
    /// [`Tape::create_named`] with the joints named `joint1`, `joint2`, ...
    pub fn create(path: &Path, role: &str, pairs: Vec<(String, String)>, scenario: &[u8]) -> anyhow::Result<Self> {
        Self::create_named(path, role, pairs, scenario, Vec::new())
    }

    /// Creates `path` with the header, the `side` metadata (`pairs`) and the scenario
    /// attached, its topics under `/<role>` (the rows' and `joint_states`, whose joints
    /// are named `joint_names` in joint order), and starts the writer.
    pub fn create_named(
        path: &Path,
        role: &str,
        pairs: Vec<(String, String)>,
        scenario: &[u8],
        joint_names: Vec<String>,
    ) -> anyhow::Result<Self> {
        let mut f = McapFile::create(path)?;
        let prefix = format!("/{role}");
        f.declare::<SideRow>(&prefix)?;
        f.declare::<InboxRow>(&prefix)?;
        let joints = JointStates::declare(&mut f, &format!("{prefix}/{JOINT_STATES}"), joint_names)?;
        f.metadata("side", pairs.into_iter().collect())?;
        f.attach("scenario.toml", "application/toml", scenario, 0)?;
        f.flush()?;
        let (tx, rx) = mpsc::sync_channel(QUEUE_ROWS);
        let counts = Arc::new(Counts::default());
        let shown: Arc<str> = path.display().to_string().into();
        let handle = {
            let (counts, shown) = (counts.clone(), shown.clone());
            std::thread::Builder::new().name("mcap-recorder".into()).spawn(move || {
                crate::rt::yield_to_the_loop();
                write_items(f, joints, &prefix, rx, &shown, &counts)
            })?
        };
        Ok(Self { feed: Feed { tx: Some(tx), path: shown, counts }, handle: Some(handle) })
    }

    pub fn feed(&self) -> Feed {
        self.feed.clone()
    }

    /// Writes everything queued (once every [`Feed`] is gone), the summary and footer,
    /// syncs the file and says what was written and lost.
    pub fn finish(mut self) -> RecordStats {
        self.feed.tx.take();
        let panicked = self.handle.take().is_some_and(|h| h.join().is_err());
        let mut stats = self.feed.counts.stats();
        if panicked {
            stats.error = Some("the MCAP writer thread panicked".into());
        }
        stats
    }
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

/// The writer thread: every [`super::POLL`] the messages queued (each trace row also
/// into its step's JointState, written when the next step's first row comes and at the
/// end), a chunk closed and
/// flushed every [`FLUSH_EVERY`] while rows are pending; the first error stops the file (logged once)
/// and from then on rows are only counted.
fn write_items(
    mut f: McapFile<BufWriter<File>>,
    mut joints: JointStates,
    prefix: &str,
    rx: mpsc::Receiver<Item>,
    path: &str,
    c: &Counts,
) {
    let mut unflushed = 0u64;
    let mut failed = false;
    let mut last_flush = Instant::now();
    let fail = |e: anyhow::Error, unflushed: &mut u64, failed: &mut bool| {
        tracing::error!("cannot write {path}: {e:#}: MCAP recording stops, control goes on");
        *c.error.lock().unwrap_or_else(|e| e.into_inner()) = Some(format!("{e:#}"));
        c.lost.fetch_add(*unflushed, Ordering::Relaxed);
        *unflushed = 0;
        *failed = true;
    };
    super::poll(&rx, |queued| {
        for item in queued {
            if failed {
                c.lost.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            let written = match &item {
                Item::Trace(row) => f.write(prefix, row).and_then(|()| {
                    let value = JointValue { position: row.x, velocity: row.v, effort: row.force };
                    joints.push(&mut f, row.log_time_ns(), row.joint as usize, value)
                }),
                Item::Inbox(row) => f.write(prefix, row),
            };
            match written {
                Ok(()) => unflushed += 1,
                Err(e) => fail(e, &mut unflushed, &mut failed),
            }
        }
        if !failed && unflushed > 0 && last_flush.elapsed() >= FLUSH_EVERY {
            match f.flush() {
                Ok(()) => c.written.fetch_add(std::mem::take(&mut unflushed), Ordering::Relaxed),
                Err(e) => {
                    fail(e, &mut unflushed, &mut failed);
                    0
                }
            };
            last_flush = Instant::now();
        }
    });
    if failed {
        return;
    }
    let done = joints
        .flush(&mut f)
        .and_then(|()| f.finish())
        .and_then(|w| Ok(w.into_inner().map_err(|e| e.into_error())?.sync_all()?));
    match done {
        Ok(()) => {
            c.written.fetch_add(unflushed, Ordering::Relaxed);
        }
        Err(e) => fail(e, &mut unflushed, &mut failed),
    }
    let bytes = std::fs::metadata(path).map_or(0, |m| m.len());
    c.bytes.store(bytes, Ordering::Relaxed);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_go_on_their_topics_and_a_rejoin_starts_the_next_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = path_in(dir.path(), false);
        let tape = Tape::create(&path, "slave", vec![("run".into(), "r".into())], b"x = 1").unwrap();
        let feed = tape.feed();
        for k in 0..5 {
            feed.put(Item::Trace(SideRow { t_s: k as f64 * 1e-3, ..SideRow::default() }));
        }
        let inbox = InboxRow::of_force(1, 5, 0, &[1.0], common::gate::Verdict::Accepted).next().unwrap();
        feed.put(Item::Inbox(inbox));
        drop(feed);
        let stats = tape.finish();
        assert_eq!((stats.rows_written, stats.rows_lost, stats.error), (6, 0, None));
        let r = crate::mcap::read(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(r.torn, None);
        assert_eq!(r.topics["/slave/plant"].messages.len(), 5);
        assert_eq!(r.topics["/slave/inbox"].messages.len(), 1);
        assert_eq!(r.attachments[0].2, b"x = 1");
        assert_eq!(stats.bytes_written, std::fs::metadata(&path).unwrap().len());
        assert_eq!(path_in(dir.path(), true), dir.path().join("trace.2.mcap"));
        assert_eq!(path_in(dir.path(), false), path);
    }

    /// A side of two joints: its thread gathers each step's two trace rows into one
    /// JointState on `/master/joint_states` (the last step at the end), and counts rows,
    /// not messages.
    #[test]
    fn a_steps_trace_rows_are_one_joint_state() {
        let dir = tempfile::tempdir().unwrap();
        let path = path_in(dir.path(), false);
        let names = vec!["j1".to_string(), "j2".to_string()];
        let tape = Tape::create_named(&path, "master", Vec::new(), b"", names).unwrap();
        let feed = tape.feed();
        let row = |k: u32, joint: u32| SideRow {
            t_s: k as f64 * 1e-3,
            x: 0.1 * k as f64 + joint as f64,
            v: 0.7 * k as f64,
            force: -1.25 * joint as f64,
            joint,
            ..SideRow::default()
        };
        let rows: Vec<SideRow> = (0..4).flat_map(|k| [row(k, 0), row(k, 1)]).collect();
        rows.iter().for_each(|r| feed.put(Item::Trace(*r)));
        drop(feed);
        let stats = tape.finish();
        assert_eq!((stats.rows_written, stats.rows_lost, stats.error), (8, 0, None));
        let r = crate::mcap::read(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(r.topics["/master/plant"].messages.len(), 8);
        let js = &r.topics["/master/joint_states"];
        assert_eq!(js.schema_name, "sensor_msgs/msg/JointState");
        assert_eq!(js.messages.len(), 4);
        for (k, (t, fields)) in js.messages.iter().enumerate() {
            assert_eq!(*t, k as u64 * 1_000_000);
            let value = |name: &str| fields.iter().find(|(n, _)| n == name).map(|(_, v)| v.csv_text()).unwrap();
            let step = &rows[2 * k..2 * k + 2];
            assert_eq!((value("name[0]"), value("name[1]")), ("j1".into(), "j2".into()));
            for (j, r) in step.iter().enumerate() {
                assert_eq!(value(&format!("position[{j}]")), r.x.to_string());
                assert_eq!(value(&format!("velocity[{j}]")), r.v.to_string());
                assert_eq!(value(&format!("effort[{j}]")), r.force.to_string());
            }
        }
    }
}
