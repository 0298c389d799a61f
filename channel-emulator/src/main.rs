//! `channel-emulator`: parses its command line, sets up logging and serves the runs
//! (`channel_emulator::run`; see the library's overview).

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use channel_emulator::{plan, run, Cli};

fn main() -> ExitCode {
    runtime::default_zenoh_threads();
    let cli: Cli = match runtime::parse_args() {
        Ok(c) => c,
        Err(code) => return code,
    };
    runtime::init_logging();
    let rt = match runtime::async_runtime() {
        Ok(r) => r,
        Err(code) => return code,
    };
    let plan = match plan(cli) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    match rt.block_on(async {
        runtime::spawn_signal_handler(stop.clone());
        run(plan, stop).await
    }) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
