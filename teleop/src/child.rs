//! The one child-process helper of the workspace: `teleop run`, `soak` and `bench` start
//! the emulator, the slave and the master with it, and so do the process tests
//! (`tests/src/lib.rs`). A child writes stdout and stderr to its log file, is watched
//! without blocking ([`Proc::poll`] notes when it ended), and is stopped by its `Drop`
//! guard (SIGTERM, then SIGKILL) if still running; its log is printed if the thread
//! that drops it is panicking (a failing test).

use anyhow::{anyhow, Context};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How often the waits look at a child.
const POLL: Duration = Duration::from_millis(20);

/// A child process that is stopped if still running when dropped.
#[derive(Debug)]
pub struct Proc {
    /// What the messages call it (`master`, `slave`, `channel-emulator`, ...).
    pub name: String,
    pub child: Child,
    /// Its stdout and stderr.
    pub log: PathBuf,
    /// How and when (this process's clock, ns) it ended, once seen.
    pub ended: Option<(ExitStatus, i64)>,
}

impl Proc {
    /// Starts `exe args` with stdin closed and stdout and stderr to `log`.
    pub fn spawn(name: &str, exe: &Path, args: &[String], log: PathBuf) -> anyhow::Result<Self> {
        let file = std::fs::File::create(&log).with_context(|| format!("cannot create {}", log.display()))?;
        let child = Command::new(exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(file.try_clone()?)
            .stderr(file)
            .spawn()
            .with_context(|| format!("cannot start {}", exe.display()))?;
        Ok(Self { name: name.to_string(), child, log, ended: None })
    }

    /// Notes the exit if it has happened; true once ended.
    pub fn poll(&mut self) -> bool {
        if self.ended.is_none() {
            if let Ok(Some(status)) = self.child.try_wait() {
                self.ended = Some((status, runtime::clock::now_unix_ns()));
            }
        }
        self.ended.is_some()
    }

    /// Sends SIGTERM (the processes' clean shutdown).
    pub fn terminate(&self) {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    }

    /// Its whole log ("" if unreadable).
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The last lines of its log, joined.
    pub fn log_tail(&self, lines: usize) -> String {
        let log = self.log_text();
        let tail: Vec<&str> = log.lines().rev().take(lines).collect::<Vec<_>>().into_iter().rev().collect();
        tail.join(" | ")
    }

    /// Waits for the exit, at most `limit`; `None` if it is still running then (it is
    /// left running).
    pub fn wait_for(&mut self, limit: Duration) -> Option<ExitStatus> {
        let t0 = Instant::now();
        while !self.poll() {
            if t0.elapsed() > limit {
                return None;
            }
            std::thread::sleep(POLL);
        }
        self.ended.map(|(s, _)| s)
    }

    /// Waits up to `limit` for the exit; on time-out sends SIGTERM, then kills after
    /// `grace`. Returns the exit status (None if it had to be stopped).
    fn stop_within(&mut self, limit: Duration, grace: Duration) -> Option<ExitStatus> {
        if let Some(s) = self.wait_for(limit) {
            return Some(s);
        }
        self.terminate();
        if self.wait_for(grace).is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        None
    }

    /// Waits up to `limit` for the exit; on time-out sends SIGTERM, then kills. Returns
    /// the exit status (None if it had to be stopped).
    pub fn wait_status(&mut self, limit: Duration) -> Option<ExitStatus> {
        self.stop_within(limit, Duration::from_secs(2))
    }

    /// Waits up to `limit`; an error unless it exited with success.
    pub fn wait(&mut self, limit: Duration) -> anyhow::Result<()> {
        match self.wait_status(limit) {
            Some(s) if s.success() => Ok(()),
            Some(s) => Err(anyhow!("{} exited with {s}: {}", self.name, self.log_tail(5))),
            None => {
                Err(anyhow!("{} did not finish within {} s (log: {})", self.name, limit.as_secs(), self.log.display()))
            }
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if !self.poll() {
            self.stop_within(Duration::ZERO, Duration::from_millis(300));
        }
        if std::thread::panicking() {
            eprintln!("----- log of {} ({}) -----\n{}", self.name, self.log.display(), self.log_text());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str, log: PathBuf) -> Proc {
        Proc::spawn("sh", Path::new("/bin/sh"), &["-c".to_string(), script.to_string()], log).unwrap()
    }

    #[test]
    fn a_child_logs_exits_and_is_seen_to_end() {
        let dir = tempfile::tempdir().unwrap();
        let mut p = sh("echo one; echo two >&2; echo three; exit 3", dir.path().join("sh.log"));
        let status = p.wait_for(Duration::from_secs(10)).expect("sh ends");
        assert_eq!(status.code(), Some(3));
        assert!(p.ended.is_some() && p.poll());
        assert_eq!(p.log_tail(2), "two | three");
        let err = p.wait(Duration::from_secs(1)).unwrap_err().to_string();
        assert!(err.starts_with("sh exited with exit status: 3"), "{err}");
    }

    #[test]
    fn a_child_that_runs_too_long_is_stopped() {
        let dir = tempfile::tempdir().unwrap();
        let mut p = sh("sleep 30", dir.path().join("sleep.log"));
        assert!(p.wait_for(Duration::from_millis(100)).is_none(), "still running");
        let t0 = Instant::now();
        assert!(p.wait_status(Duration::from_millis(100)).is_none(), "had to be stopped");
        assert!(t0.elapsed() < Duration::from_secs(5));
        assert!(p.child.try_wait().unwrap().is_some(), "gone");
    }

    #[test]
    fn a_missing_program_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let err = Proc::spawn("x", Path::new("/nonexistent/x"), &[], dir.path().join("x.log")).unwrap_err();
        assert_eq!(err.to_string(), "cannot start /nonexistent/x");
    }
}
