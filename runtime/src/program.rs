//! What every binary (`master`, `slave`, `channel-emulator`, `teleop`) does around its
//! work, in one place: the Zenoh threads, the command line, logging, the async runtime
//! with Ctrl-C/SIGTERM, and one [`Failure`] mapped to the exit code with its error chain
//! printed once on stderr.

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// The exit code of bad input: a flag, a scenario file, a parameter mismatch.
pub const INPUT_EXIT_CODE: u8 = 2;
/// The exit code of a failure while running.
pub const RUN_EXIT_CODE: u8 = 1;
/// The exit code of a run that went through but was degraded (`teleop`'s health).
pub const DEGRADED_EXIT_CODE: u8 = 3;

/// Why a binary failed; each kind has its exit code.
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    /// Bad input (exit code 2): nothing was run, or the peers refused to start.
    #[error("{0:#}")]
    Input(anyhow::Error),
    /// A failure while running (exit code 1).
    #[error("{0:#}")]
    Run(anyhow::Error),
    /// The run went through but was degraded (safe mode, a process gone, recording
    /// lost) without a fault the user scheduled (exit code 3).
    #[error("{0:#}")]
    Degraded(anyhow::Error),
}

impl Failure {
    /// The process's exit code for this failure.
    pub fn exit_code(&self) -> u8 {
        match self {
            Failure::Input(_) => INPUT_EXIT_CODE,
            Failure::Run(_) => RUN_EXIT_CODE,
            Failure::Degraded(_) => DEGRADED_EXIT_CODE,
        }
    }
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Run(e)
    }
}

/// How a binary's log lines look.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogTargets {
    /// `INFO runtime::side: ...`: the processes of a run, whose logs are read side by side.
    Shown,
    /// `INFO ...`: `teleop`, whose lines are for the user at the terminal.
    Hidden,
}

/// The `main` of every binary: sets Zenoh's threads (before any thread exists), parses
/// the command line (`--help` and `--version` exit 0, a bad flag is one line and exit
/// code 2), initialises logging, runs `body` and turns its [`Failure`] into the exit code
/// with `error: ` and the error chain on stderr.
pub fn main<C: clap::Parser>(logs: LogTargets, body: impl FnOnce(C) -> Result<(), Failure>) -> ExitCode {
    crate::default_zenoh_threads();
    let cli: C = match parse_args() {
        Ok(c) => c,
        Err(code) => return code,
    };
    init_logging(logs);
    match body(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Runs `work` on the async runtime the binaries run their sessions on (two workers),
/// with a stop flag that Ctrl-C or SIGTERM sets, so that loops end cleanly and flush
/// their files.
pub fn block_on<T, F>(work: impl FnOnce(Arc<AtomicBool>) -> F) -> Result<T, Failure>
where
    F: std::future::Future<Output = Result<T, Failure>>,
{
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| Failure::Run(anyhow::anyhow!("cannot start the async runtime: {e}")))?;
    let stop = Arc::new(AtomicBool::new(false));
    runtime.block_on(async {
        spawn_signal_handler(stop.clone());
        work(stop).await
    })
}

/// Parses the command line: `--help` and `--version` go to stdout (exit 0), any other
/// error is its first line on stderr (exit 2).
pub fn parse_args<T: clap::Parser>() -> Result<T, ExitCode> {
    T::try_parse().map_err(|e| {
        if e.use_stderr() {
            let text = e.render().to_string();
            eprintln!("{} (try --help)", text.lines().next().unwrap_or("error: invalid arguments"));
            ExitCode::from(INPUT_EXIT_CODE)
        } else {
            let _ = e.print();
            ExitCode::SUCCESS
        }
    })
}

/// Logs to stderr; `RUST_LOG` wins; Zenoh is quiet unless asked.
pub fn init_logging(targets: LogTargets) {
    use tracing_subscriber::EnvFilter;
    // A directive's target is a prefix: `zenoh` covers `zenoh_transport` and the rest.
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,zenoh=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(targets == LogTargets::Shown)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// Sets `stop` on Ctrl-C or SIGTERM.
pub fn spawn_signal_handler(stop: Arc<AtomicBool>) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_failure_has_its_exit_code_and_prints_its_chain() {
        use anyhow::Context;
        let chained = Err::<(), _>(anyhow::anyhow!("disk full")).context("cannot write meta.json").unwrap_err();
        let cases = [
            (Failure::Input(anyhow::anyhow!("--step: must be positive")), 2, "--step: must be positive"),
            (Failure::Run(chained), 1, "cannot write meta.json: disk full"),
            (Failure::Degraded(anyhow::anyhow!("the run was degraded")), 3, "the run was degraded"),
        ];
        for (failure, code, text) in cases {
            assert_eq!(failure.exit_code(), code);
            assert_eq!(failure.to_string(), text);
        }
        assert!(matches!(Failure::from(anyhow::anyhow!("x")), Failure::Run(_)), "an unlabelled error is a run failure");
    }
}
