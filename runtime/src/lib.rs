//! The real-time shell shared by the `master`, `slave` and `channel-emulator` binaries.
//! It adapts the sans-IO nodes of `common` to a real clock and a Zenoh session; it holds
//! no control logic of its own.
//!
//! - [`keys`]: every Zenoh key expression of a run, built in one place.
//! - [`net`]: the Zenoh flags shared by all binaries and the session they open.
//! - [`clock`]: this process's clock (the monotonic clock mapped to Unix time, optionally
//!   offset), absolute-deadline sleep, and the `--wall-step` fault.
//! - [`clocksync`]: the master's clock is the reference; the others estimate their offset
//!   from it (NTP's four timestamps) and apply it to every stamp and deadline.
//! - [`record`]: incremental CSV recording on a writer thread that never holds up the loop.
//! - [`health`]: safe-mode time by reason and the loop's lateness, in constant memory.
//! - [`meta`]: the side's meta.json (its space reserved at the start) and `main`.
//! - [`handshake`]: who is there, do the parameters agree, when do we start.
//! - [`side`]: one side's lifecycle: validate, open, declare, handshake, loop, close.
//! - [`stats`]: the one percentile rule, for every figure that reports one.

pub mod clock;
pub mod clocksync;
pub mod handshake;
pub mod health;
pub mod keys;
pub mod meta;
pub mod net;
pub mod record;
pub mod side;
pub mod stats;

/// Zenoh's own thread pools, unless the user sets `ZENOH_RUNTIME`: every pool hands its
/// work to one application thread. On a small machine running master, slave and
/// emulator side by side this cut the measured minus injected delay of a nominal run from
/// 125-139 to 61-82 µs at the median, and the emulator's CPU from 15 to 9 % of a core. Call first thing in `main`,
/// before any thread exists.
pub fn default_zenoh_threads() {
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        std::env::set_var(
            "ZENOH_RUNTIME",
            "(rx:(handover:app),acc:(handover:app),net:(handover:app),tx:(handover:app),app:(worker_threads:1))",
        );
    }
}

/// Parses the command line of every binary: `--help` and `--version` go to stdout
/// (exit 0), any other error is its first line on stderr (exit 2).
pub fn parse_args<T: clap::Parser>() -> Result<T, std::process::ExitCode> {
    T::try_parse().map_err(|e| {
        if e.use_stderr() {
            let text = e.render().to_string();
            eprintln!("{} (try --help)", text.lines().next().unwrap_or("error: invalid arguments"));
            std::process::ExitCode::from(2)
        } else {
            let _ = e.print();
            std::process::ExitCode::SUCCESS
        }
    })
}

/// The async runtime the binaries run their sessions on (two workers); on failure the
/// error is printed and the exit code is 1.
pub fn async_runtime() -> Result<tokio::runtime::Runtime, std::process::ExitCode> {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().map_err(|e| {
        eprintln!("error: cannot start the async runtime: {e}");
        std::process::ExitCode::from(1)
    })
}

/// Logs to stderr; `RUST_LOG` wins; Zenoh is quiet unless asked.
pub fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,zenoh=warn,zenoh_transport=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// Sets `stop` on Ctrl-C or SIGTERM, so that loops end cleanly and flush their files.
pub fn spawn_signal_handler(stop: std::sync::Arc<std::sync::atomic::AtomicBool>) {
    tokio::spawn(async move {
        let ctrl_c = tokio::signal::ctrl_c();
        #[cfg(unix)]
        {
            let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(t) => t,
                Err(_) => return,
            };
            tokio::select! {
                _ = ctrl_c => {}
                _ = term.recv() => {}
            }
        }
        #[cfg(not(unix))]
        let _ = ctrl_c.await;
        tracing::info!("stopping: signal received");
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
    });
}

/// User plus system CPU time of this process so far (s).
pub fn cpu_seconds() -> f64 {
    use nix::sys::resource::{getrusage, UsageWho};
    getrusage(UsageWho::RUSAGE_SELF).map_or(f64::NAN, |u| {
        let t = |tv: nix::sys::time::TimeVal| tv.tv_sec() as f64 + tv.tv_usec() as f64 * 1e-6;
        t(u.user_time()) + t(u.system_time())
    })
}
