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
    /// and appends. A missing file, or one with another header, is created afresh.
    pub fn append(path: &Path, header: &[&str]) -> anyhow::Result<Self> {
        let text = match std::fs::read(path) {
            Ok(t) => t,
            Err(_) => return Self::create(path, header),
        };
        let head = header.join(",");
        if !text.starts_with(head.as_bytes()) || text.get(head.len()) != Some(&b'\n') {
            tracing::warn!("{} has another header: starting it afresh", path.display());
            return Self::create(path, header);
        }
        let complete = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        file.set_len(complete as u64).with_context(|| format!("cannot truncate {}", path.display()))?;
        let mut file = file;
        std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0))?;
        Self::start(std::io::BufWriter::with_capacity(1 << 16, file), path)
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
