//! Incremental CSV recording. Rows go as values over a bounded channel to a writer
//! thread, which wakes every [`POLL`], formats what is queued, writes and flushes it, so
//! that a crash loses at most the last few milliseconds and the real-time loop never
//! formats a number, never waits for the disk, nor makes a system call to hand a row over (a writer parked on the channel would have to
//! be woken, on another CPU: tens of microseconds of the loop's step). A full queue or a
//! failed write (disk full, I/O error) loses rows, counted in [`RecordStats`] and logged
//! once, never a step. The side's MCAP file has a writer thread of its own ([`tape`]);
//! a [`tape::Sink`] feeds one kind of row to either or both; [`args`] are its flags.

use anyhow::Context;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;

pub mod args;
pub mod tape;

/// A row a [`Recorder`] formats on its writer thread: its CSV line, without the newline.
pub trait Line: Send + 'static {
    fn line(&self) -> String;
}

impl Line for String {
    fn line(&self) -> String {
        self.clone()
    }
}

/// A CSV file of rows of type `T` being written by its own thread.
#[derive(Debug)]
pub struct Recorder<T: Line = String> {
    tx: Option<mpsc::SyncSender<T>>,
    handle: Option<JoinHandle<()>>,
    path: String,
    counts: Arc<Counts>,
}

impl<T: Line> Recorder<T> {
    /// Creates `path` and writes `header` (the column names).
    pub fn create(path: &Path, header: &[&str]) -> anyhow::Result<Self> {
        let file = std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut w = std::io::BufWriter::with_capacity(1 << 16, file);
        writeln!(w, "{}", header.join(","))?;
        Self::start(w, path)
    }

    /// Continues `path` after a crash: keeps every complete line, cuts a torn last one,
    /// and appends; returns the last complete row already there, if any. Only the header
    /// and the file's tail are read. A missing file, or one with another header, is
    /// created afresh.
    pub fn append(path: &Path, header: &[&str]) -> anyhow::Result<(Self, Option<String>)> {
        use std::io::{Read, Seek, SeekFrom};
        /// Far longer than any row: the last complete line starts within it.
        const TAIL: u64 = 64 * 1024;
        let Ok(mut file) = std::fs::OpenOptions::new().read(true).write(true).open(path) else {
            return Ok((Self::create(path, header)?, None));
        };
        let head = header.join(",") + "\n";
        let len = file.metadata().with_context(|| format!("cannot read {}", path.display()))?.len();
        let mut first = vec![0u8; head.len().min(len as usize)];
        file.read_exact(&mut first).with_context(|| format!("cannot read {}", path.display()))?;
        if first != head.as_bytes() {
            tracing::warn!("{} has another header: starting it afresh", path.display());
            return Ok((Self::create(path, header)?, None));
        }
        let from = len.saturating_sub(TAIL).max(head.len() as u64);
        let mut tail = Vec::new();
        file.seek(SeekFrom::Start(from))?;
        file.read_to_end(&mut tail).with_context(|| format!("cannot read {}", path.display()))?;
        let kept = match tail.iter().rposition(|&b| b == b'\n') {
            Some(i) => i + 1,
            None if from == head.len() as u64 => 0,
            None => anyhow::bail!("{}: no complete line in its last {TAIL} bytes", path.display()),
        };
        let rows = String::from_utf8_lossy(&tail[..kept]);
        let last = rows.lines().last().filter(|_| kept > 0).map(str::to_string);
        file.set_len(from + kept as u64).with_context(|| format!("cannot truncate {}", path.display()))?;
        file.seek(SeekFrom::End(0))?;
        Ok((Self::start(std::io::BufWriter::with_capacity(1 << 16, file), path)?, last))
    }

    fn start(mut w: std::io::BufWriter<std::fs::File>, path: &Path) -> anyhow::Result<Self> {
        w.flush()?;
        let (tx, rx) = mpsc::sync_channel::<T>(QUEUE_ROWS);
        let shown = path.display().to_string();
        let counts = Arc::new(Counts::default());
        let handle = {
            let counts = counts.clone();
            std::thread::Builder::new().name("recorder".into()).spawn(move || {
                crate::rt::yield_to_the_loop();
                write_rows(w, rx, &shown, &counts)
            })?
        };
        Ok(Self { tx: Some(tx), handle: Some(handle), path: path.display().to_string(), counts })
    }

    /// Queues one row (without its newline). Never waits: when the writer is behind by
    /// [`QUEUE_ROWS`] rows (a stalled disk) the row is dropped and counted.
    pub fn row(&self, row: T) {
        offer(self.tx.as_ref(), row, &self.counts, &self.path, QUEUE_ROWS);
    }

    /// Writes everything queued, syncs the file, stops the thread and says what was
    /// written and what was lost.
    pub fn finish(mut self) -> RecordStats {
        self.close()
    }

    fn close(&mut self) -> RecordStats {
        self.tx.take();
        let mut error = None;
        if let Some(h) = self.handle.take() {
            if h.join().is_err() {
                error = Some("the writer thread panicked".to_string());
            }
        }
        let stats = self.counts.stats();
        RecordStats { error: error.or(stats.error.clone()), ..stats }
    }
}

/// Queues `item` for a writer thread without waiting: when `queue` rows are waiting
/// already, drops it, counts it, and says so once.
fn offer<T>(tx: Option<&mpsc::SyncSender<T>>, item: T, counts: &Counts, path: &str, queue: usize) {
    let Some(tx) = tx else { return };
    if tx.try_send(item).is_err() && counts.queue_full.fetch_add(1, Ordering::Relaxed) == 0 {
        tracing::error!(
            "{path}: the writer is {queue} rows behind: dropping rows (the loop goes on; counted in meta.json)"
        );
    }
}

/// How often a writer thread takes what is queued. The producers never wake it: a send
/// to a receiver that is not parked on the channel is a few atomic operations.
pub const POLL: std::time::Duration = std::time::Duration::from_millis(5);

/// The writer thread's loop: every [`POLL`], `batch` is called with what is queued (at
/// most a queue's worth, so that a batch ends however fast rows come), until every sender
/// is gone and the queue is empty.
fn poll<T>(rx: &mpsc::Receiver<T>, mut batch: impl FnMut(&mut dyn Iterator<Item = T>)) {
    loop {
        std::thread::sleep(POLL);
        let mut gone = false;
        let mut queued = std::iter::from_fn(|| match rx.try_recv() {
            Ok(item) => Some(item),
            Err(mpsc::TryRecvError::Empty) => None,
            Err(mpsc::TryRecvError::Disconnected) => {
                gone = true;
                None
            }
        })
        .take(2 * QUEUE_ROWS);
        batch(&mut queued);
        if gone {
            return;
        }
    }
}

/// How many rows may wait for the writer: 8 s at 1 kHz. The queue is a ring whose
/// slots are touched as it first goes round, so its memory settles once it has gone
/// round once.
pub const QUEUE_ROWS: usize = 1 << 13;

#[derive(Debug, Default)]
pub(crate) struct Counts {
    written: AtomicU64,
    bytes: AtomicU64,
    lost: AtomicU64,
    queue_full: AtomicU64,
    error: Mutex<Option<String>>,
}

impl Counts {
    fn stats(&self) -> RecordStats {
        RecordStats {
            rows_written: self.written.load(Ordering::Relaxed),
            bytes_written: self.bytes.load(Ordering::Relaxed),
            rows_lost: self.lost.load(Ordering::Relaxed) + self.queue_full.load(Ordering::Relaxed),
            rows_lost_queue_full: self.queue_full.load(Ordering::Relaxed),
            error: self.error.lock().unwrap_or_else(|e| e.into_inner()).clone(),
        }
    }
}

/// What a [`Recorder`] wrote and lost, for meta.json. After the first write error
/// (disk full, I/O error) the file is given up: every later row is counted as lost,
/// with the rows that were in the buffer when the error came.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RecordStats {
    pub rows_written: u64,
    pub bytes_written: u64,
    pub rows_lost: u64,
    /// Of `rows_lost`: dropped because the writer was too far behind.
    pub rows_lost_queue_full: u64,
    /// The first error, e.g. "No space left on device (os error 28)".
    pub error: Option<String>,
}

/// The writer thread: every [`POLL`] writes and flushes whatever is queued; on the first
/// error logs it once and from then on only counts.
fn write_rows<T: Line>(w: std::io::BufWriter<std::fs::File>, rx: mpsc::Receiver<T>, path: &str, c: &Counts) {
    struct Writer<'a> {
        w: std::io::BufWriter<std::fs::File>,
        failed: bool,
        /// Rows and bytes in the buffer since the last good flush.
        unflushed: (u64, u64),
        path: &'a str,
        c: &'a Counts,
    }
    impl Writer<'_> {
        fn fail(&mut self, e: std::io::Error) {
            tracing::error!(
                "cannot write {}: {e}: recording stops, control goes on (rows lost counted in meta.json)",
                self.path
            );
            *self.c.error.lock().unwrap_or_else(|e| e.into_inner()) = Some(e.to_string());
            self.c.lost.fetch_add(self.unflushed.0, Ordering::Relaxed);
            self.unflushed = (0, 0);
            self.failed = true;
        }
        fn put(&mut self, line: String) {
            if self.failed {
                self.c.lost.fetch_add(1, Ordering::Relaxed);
                return;
            }
            self.unflushed = (self.unflushed.0 + 1, self.unflushed.1 + line.len() as u64 + 1);
            if let Err(e) = self.w.write_all(line.as_bytes()).and_then(|()| self.w.write_all(b"\n")) {
                self.fail(e);
            }
        }
        fn flush(&mut self) {
            if self.failed {
                return;
            }
            match self.w.flush() {
                Ok(()) => {
                    self.c.written.fetch_add(self.unflushed.0, Ordering::Relaxed);
                    self.c.bytes.fetch_add(self.unflushed.1, Ordering::Relaxed);
                    self.unflushed = (0, 0);
                }
                Err(e) => self.fail(e),
            }
        }
    }
    let mut wr = Writer { w, failed: false, unflushed: (0, 0), path, c };
    poll(&rx, |queued| {
        let mut any = false;
        for row in queued {
            wr.put(row.line());
            any = true;
        }
        // One write per poll, none per row.
        if any {
            wr.flush();
        }
    });
    if !wr.failed {
        if let Err(e) = wr.w.get_ref().sync_all() {
            wr.fail(e);
        }
    }
    // A failed buffer is dropped with what it holds (counted as lost), not flushed again.
    let _ = wr.w.into_parts();
}

impl<T: Line> Drop for Recorder<T> {
    fn drop(&mut self) {
        let _ = self.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn append_keeps_complete_rows_cuts_a_torn_one_and_returns_the_last() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.csv");
        std::fs::write(&path, "a,b\n1,2\n3,4\n5,").unwrap();
        let (r, last) = Recorder::<String>::append(&path, &["a", "b"]).unwrap();
        assert_eq!(last.as_deref(), Some("3,4"));
        r.row("7,8".into());
        r.finish();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "a,b\n1,2\n3,4\n7,8\n");
        // Only the header: no row; another header or no file: created afresh.
        std::fs::write(&path, "a,b\n").unwrap();
        assert_eq!(Recorder::<String>::append(&path, &["a", "b"]).unwrap().1, None);
        std::fs::write(&path, "x,y\n1,2\n").unwrap();
        let (r, last) = Recorder::<String>::append(&path, &["a", "b"]).unwrap();
        r.finish();
        assert_eq!((last, std::fs::read_to_string(&path).unwrap()), (None, "a,b\n".to_string()));
        let fresh = dir.path().join("new.csv");
        let (r, last) = Recorder::<String>::append(&fresh, &["a", "b"]).unwrap();
        r.finish();
        assert_eq!((last, std::fs::read_to_string(&fresh).unwrap()), (None, "a,b\n".to_string()));
    }

    /// Writes fail once /dev/full is the file: nothing panics or waits, the loss is
    /// counted and the error kept.
    #[test]
    fn a_failing_disk_loses_rows_counted_never_a_wait() {
        if !Path::new("/dev/full").exists() {
            eprintln!("skipped: no /dev/full here");
            return;
        }
        let file = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
        let w = std::io::BufWriter::with_capacity(1 << 16, file);
        let (tx, rx) = mpsc::sync_channel::<String>(QUEUE_ROWS);
        let counts = Counts::default();
        let t0 = std::time::Instant::now();
        for k in 0..1000 {
            tx.try_send(format!("{k},row")).unwrap();
        }
        drop(tx);
        write_rows(w, rx, "/dev/full", &counts);
        assert!(t0.elapsed() < std::time::Duration::from_secs(5));
        assert_eq!(counts.written.load(Ordering::Relaxed), 0);
        assert_eq!(counts.lost.load(Ordering::Relaxed), 1000);
        assert!(counts.error.lock().unwrap().as_deref().unwrap().contains("No space left"), "{:?}", counts.error);
    }

    #[test]
    fn a_full_queue_drops_rows_without_waiting() {
        let dir = tempfile::tempdir().unwrap();
        let r = Recorder::<String>::create(&dir.path().join("q.csv"), &["a"]).unwrap();
        let t0 = std::time::Instant::now();
        for k in 0..(3 * QUEUE_ROWS) {
            r.row(k.to_string());
        }
        assert!(t0.elapsed() < std::time::Duration::from_secs(5), "queuing never waits");
        let stats = r.finish();
        assert_eq!(stats.rows_written + stats.rows_lost, 3 * QUEUE_ROWS as u64);
        assert_eq!(stats.rows_lost, stats.rows_lost_queue_full);
        assert_eq!(stats.error, None);
    }
}
