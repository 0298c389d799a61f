//! Incremental CSV recording. Rows go over a channel to a writer thread, which writes
//! and flushes whenever it has caught up, so that a crash loses at most the last few
//! milliseconds and the real-time loop never waits for the disk.

use anyhow::Context;
use std::io::Write;
use std::path::Path;
use std::sync::mpsc;
use std::thread::JoinHandle;

/// A CSV file being written by its own thread.
#[derive(Debug)]
pub struct Recorder {
    tx: Option<mpsc::Sender<String>>,
    handle: Option<JoinHandle<std::io::Result<()>>>,
    path: String,
}

impl Recorder {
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
        let (tx, rx) = mpsc::channel::<String>();
        let handle = std::thread::Builder::new().name("recorder".into()).spawn(move || -> std::io::Result<()> {
            while let Ok(line) = rx.recv() {
                w.write_all(line.as_bytes())?;
                w.write_all(b"\n")?;
                // Drain what is queued, then flush: one write per burst, none per row.
                while let Ok(line) = rx.try_recv() {
                    w.write_all(line.as_bytes())?;
                    w.write_all(b"\n")?;
                }
                w.flush()?;
            }
            w.flush()?;
            w.get_ref().sync_all()
        })?;
        Ok(Self { tx: Some(tx), handle: Some(handle), path: path.display().to_string() })
    }

    /// Queues one row (without its newline).
    pub fn row(&self, line: String) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(line);
        }
    }

    /// Writes everything queued, syncs the file and stops the thread.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.close()
    }

    fn close(&mut self) -> anyhow::Result<()> {
        self.tx.take();
        if let Some(h) = self.handle.take() {
            h.join()
                .map_err(|_| anyhow::anyhow!("the writer of {} panicked", self.path))?
                .with_context(|| format!("cannot write {}", self.path))?;
        }
        Ok(())
    }
}

impl Drop for Recorder {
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
        let (r, last) = Recorder::append(&path, &["a", "b"]).unwrap();
        assert_eq!(last.as_deref(), Some("3,4"));
        r.row("7,8".into());
        r.finish().unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "a,b\n1,2\n3,4\n7,8\n");
        // Only the header: no row; another header or no file: created afresh.
        std::fs::write(&path, "a,b\n").unwrap();
        assert_eq!(Recorder::append(&path, &["a", "b"]).unwrap().1, None);
        std::fs::write(&path, "x,y\n1,2\n").unwrap();
        let (r, last) = Recorder::append(&path, &["a", "b"]).unwrap();
        r.finish().unwrap();
        assert_eq!((last, std::fs::read_to_string(&path).unwrap()), (None, "a,b\n".to_string()));
        let fresh = dir.path().join("new.csv");
        let (r, last) = Recorder::append(&fresh, &["a", "b"]).unwrap();
        r.finish().unwrap();
        assert_eq!((last, std::fs::read_to_string(&fresh).unwrap()), (None, "a,b\n".to_string()));
    }
}
