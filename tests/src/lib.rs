//! Helpers for the integration tests in `tests/tests/`: they spawn the real binaries
//! (`teleop`, `master`, `slave`, `channel-emulator`) built by `cargo test --workspace --release`,
//! put each child's log in a temporary folder and print it when a test fails, kill every
//! child from a `Drop` guard, and wait with [`wait_until`], never a bare sleep.

pub mod episode;
pub mod mcap_check;
pub mod netns;
pub mod router;
pub mod side_cli;

pub use runtime::meta::Meta;
pub use runtime::report::EmulatorSummary;

use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The networked tests share two cores: one at a time, so their timing is the
/// machine's and not each other's.
pub fn exclusive() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A workspace binary: `target/<profile>/<name>`, next to the test's `deps/` folder.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe.parent().and_then(Path::parent).expect("target/<profile>");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run `cargo test --workspace --release` (it builds every binary)",
        path.display()
    );
    path
}

/// The repository's `scenarios/` file `name`.
pub fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios").join(name)
}

/// The delay (s) that paper-nominal's channel gives a sample stamped `stamp_s`: its
/// release minus its stamp, `0.4 + 0.2 sin t` read at the arrival time (the file's
/// `[delay] convention`), the same in both directions.
pub fn nominal_injected_delay_s(stamp_s: f64) -> f64 {
    static CHANNEL: std::sync::OnceLock<common::delay::ChannelDelay> = std::sync::OnceLock::new();
    let channel = CHANNEL.get_or_init(|| {
        common::scenario::Scenario::load(&scenario("paper-nominal.toml")).expect("paper-nominal.toml").delay_m2s
    });
    let stamp_ns = (stamp_s * 1e9).round() as i64;
    (channel.release_ns(stamp_ns) - stamp_ns) as f64 * 1e-9
}

/// A free TCP port on 127.0.0.1, outside the ephemeral range ([`teleop::launch::free_port`]).
pub fn free_port() -> u16 {
    teleop::launch::free_port().expect("a free port")
}

/// A free UDP port on 127.0.0.1 (for QUIC), outside the ephemeral range.
pub fn free_udp_port() -> u16 {
    teleop::launch::free_udp_port().expect("a free UDP port")
}

pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// The one child-process helper, `teleop run`'s too: stdout and stderr to a log file,
/// stopped by its `Drop` guard, its log printed when a test fails.
pub use teleop::child::Proc;

/// Starts `exe args`, stdout and stderr to `<logs>/<name>.log`.
pub fn spawn(name: &str, exe: &Path, args: &[String], logs: &Path) -> Proc {
    Proc::spawn(name, exe, args, logs.join(format!("{name}.log"))).unwrap_or_else(|e| panic!("{e:#}"))
}

/// The `q` quantile of ascending `sorted` values (`runtime::stats::percentile`, the
/// workspace's one rule); a percentile of no values fails the test instead of being NaN.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    assert!(!sorted.is_empty(), "a percentile of no values");
    runtime::stats::percentile(sorted, q)
}

/// Polls `cond` every 20 ms until it holds or `limit` passes; panics naming `what`.
pub fn wait_until(mut cond: impl FnMut() -> bool, limit: Duration, what: &str) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < limit, "timed out after {} s waiting for {what}", limit.as_secs_f64());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Runs a command to completion within `limit`, returning its exit status and output.
pub fn run_to_end(exe: &Path, args: &[String], logs: &Path, name: &str, limit: Duration) -> (ExitStatus, String) {
    let mut p = spawn(name, exe, args, logs);
    let status = p
        .wait_for(limit)
        .unwrap_or_else(|| panic!("{name} did not finish within {} s:\n{}", limit.as_secs(), p.log_text()));
    (status, p.log_text())
}

/// `teleop replay DIR` of a side's folder, its log written in `logs`: asserts that it
/// ends well within 120 s and found the side identical to its recording; the log.
pub fn replays_identically(dir: &Path, logs: &Path) -> String {
    let args = ["replay".to_string(), dir.display().to_string()];
    let (status, log) = run_to_end(&bin("teleop"), &args, logs, "replay", Duration::from_secs(120));
    assert!(status.success() && log.contains("identical to the recording"), "replay of {}: {log}", dir.display());
    log
}

/// Reads a JSON file without a type of its own (summary.json, soak.json).
pub fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}

/// A JSON number, or a panic naming what was there instead.
pub fn number(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// What is off in one scheme's figures of summary.json (`e`): each error figure of the
/// networked run (`rms_exm`, `max_exm`, `rms_exs`, `max_exs`) must be within 10 % of the
/// simulation's of the same scenario and duration (`fidelity`, their ratios).
pub fn fidelity_problems(name: &str, e: &serde_json::Value) -> Vec<String> {
    let mut problems = Vec::new();
    for field in ["rms_exm", "max_exm", "rms_exs", "max_exs"] {
        let ratio = number(&e["fidelity"][field]);
        if !(0.9..=1.1).contains(&ratio) {
            problems.push(format!("{name} {field}: networked/simulated = {ratio}"));
        }
    }
    problems
}

/// Reads a side's meta.json.
pub fn read_meta(path: &Path) -> Meta {
    runtime::report::read_json(path).unwrap_or_else(|e| panic!("{e:#}"))
}

/// Reads the emulator's emulator.json.
pub fn read_emulator(path: &Path) -> EmulatorSummary {
    runtime::report::read_json(path).unwrap_or_else(|e| panic!("{e:#}"))
}

/// The machine's own timing noise while a networked test runs: a thread that sleeps 1 ms
/// over and over and records how late each wake-up is. A test's timing bounds add what
/// it saw, so that a busy host fails no correct code (counts, replay and fidelity stay
/// strict).
#[derive(Debug)]
pub struct NoiseProbe {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<Vec<f64>>>,
}

/// What a [`NoiseProbe`] saw: the lateness of its 1 ms sleeps, s.
#[derive(Debug, Clone, Copy)]
pub struct Noise {
    pub p50_s: f64,
    pub p90_s: f64,
    pub p99_s: f64,
    pub samples: usize,
}

impl NoiseProbe {
    /// Starts probing (at most 10 minutes of 1 ms sleeps).
    pub fn start() -> NoiseProbe {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut late = Vec::new();
            while !flag.load(std::sync::atomic::Ordering::Relaxed) && late.len() < 600_000 {
                let t0 = Instant::now();
                std::thread::sleep(Duration::from_millis(1));
                late.push((t0.elapsed().as_secs_f64() - 1e-3).max(0.0));
            }
            late
        });
        NoiseProbe { stop, thread: Some(thread) }
    }

    /// Stops it and says what it saw.
    pub fn finish(mut self) -> Noise {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let mut late = self.thread.take().and_then(|t| t.join().ok()).unwrap_or_default();
        if late.is_empty() {
            late.push(0.0);
        }
        late.sort_by(f64::total_cmp);
        let q = |p| runtime::stats::percentile(&late, p);
        Noise { p50_s: q(0.5), p90_s: q(0.9), p99_s: q(0.99), samples: late.len() }
    }
}

impl Drop for NoiseProbe {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}
