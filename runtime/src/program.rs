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
/// the command line ([`parse_args`]: `--help` and `--version` exit 0, a bad flag is one
/// line and exit code 2), initialises logging, runs `body` and turns its [`Failure`]
/// into the exit code with `error: ` and the error chain on stderr.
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

/// Parses the command line: `--help` and `--version` go to stdout (exit 0); a command
/// given no arguments at all prints its help on stderr (exit 2); any other error is
/// clap's message folded onto one line, naming what is wrong and showing the usage
/// (exit 2).
pub fn parse_args<T: clap::Parser>() -> Result<T, ExitCode> {
    T::try_parse().map_err(|e| {
        if !e.use_stderr() {
            let _ = e.print();
            ExitCode::SUCCESS
        } else if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
            let _ = e.print();
            ExitCode::from(INPUT_EXIT_CODE)
        } else {
            eprintln!("{}", one_line(&e.render().to_string()));
            ExitCode::from(INPUT_EXIT_CODE)
        }
    })
}

/// Clap's rendering of an error on one line, in its words: its paragraphs joined with
/// `; `, the items listed under a heading (`...not provided:`) joined with `, `, its
/// `Usage:` paragraph as `usage: ...` and its closing hint as `(try --help)`.
fn one_line(rendered: &str) -> String {
    let mut paragraphs: Vec<Vec<&str>> = Vec::new();
    let mut paragraph = Vec::new();
    for line in rendered.lines().map(str::trim) {
        if !line.is_empty() {
            paragraph.push(line);
        } else if !paragraph.is_empty() {
            paragraphs.push(std::mem::take(&mut paragraph));
        }
    }
    paragraphs.extend((!paragraph.is_empty()).then_some(paragraph));
    let mut parts = Vec::new();
    let mut hint = "--help".to_string();
    for paragraph in &paragraphs {
        let (head, items) = (paragraph[0], &paragraph[1..]);
        let text = match items {
            [] => head.to_string(),
            _ if head.ends_with(':') => format!("{head} {}", items.join(", ")),
            _ => format!("{head} {}", items.join(" ")),
        };
        if let Some(help) = text.strip_prefix("For more information, try '").and_then(|t| t.strip_suffix("'.")) {
            hint = help.to_string();
        } else if let Some(usage) = text.strip_prefix("Usage: ") {
            parts.push(format!("usage: {usage}"));
        } else {
            parts.push(text);
        }
    }
    if parts.is_empty() {
        parts.push("error: invalid arguments".into());
    }
    format!("{} (try {hint})", parts.join("; "))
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

    /// A small command shaped like the binaries': a required scenario, a required
    /// flag, a flag with possible values.
    fn command() -> clap::Command {
        use clap::{Arg, Command};
        Command::new("teleop").subcommand_required(true).subcommand(
            Command::new("export")
                .arg(Arg::new("dir").value_name("DIR").required(true))
                .arg(Arg::new("to").long("to").value_name("FORMAT").required(true).value_parser(["mcap"]))
                .arg(Arg::new("out").long("out")),
        )
    }

    fn error(args: &[&str]) -> String {
        let e = command().try_get_matches_from(args).unwrap_err();
        assert!(e.use_stderr(), "{e}");
        one_line(&e.render().to_string())
    }

    #[test]
    fn a_usage_error_is_clap_s_message_on_one_line() {
        let cases = [
            (
                &["teleop", "export"][..],
                "error: the following required arguments were not provided: --to <FORMAT>, <DIR>; \
                 usage: teleop export --to <FORMAT> <DIR> (try --help)",
            ),
            (
                &["teleop", "export", "d"],
                "error: the following required arguments were not provided: --to <FORMAT>; \
                 usage: teleop export --to <FORMAT> <DIR> (try --help)",
            ),
            (
                &["teleop", "export", "d", "--to", "png"],
                "error: invalid value 'png' for '--to <FORMAT>' [possible values: mcap] (try --help)",
            ),
            (
                &["teleop", "export", "d", "--to", "mcap", "--frobnicate"],
                "error: unexpected argument '--frobnicate' found; \
                 tip: to pass '--frobnicate' as a value, use '-- --frobnicate'; \
                 usage: teleop export --to <FORMAT> <DIR> (try --help)",
            ),
            (&["teleop", "fly"], "error: unrecognized subcommand 'fly'; usage: teleop <COMMAND> (try --help)"),
        ];
        for (args, want) in cases {
            assert_eq!(error(args), want, "{args:?}");
        }
    }

    #[test]
    fn folding_keeps_every_paragraph_and_the_hint() {
        let rendered = "error: a\n  b\n  c\n\n  tip: d\n\nUsage: x <Y>\n\nFor more information, try 'help'.\n";
        assert_eq!(one_line(rendered), "error: a b c; tip: d; usage: x <Y> (try help)");
        assert_eq!(one_line(""), "error: invalid arguments (try --help)");
    }
}
