//! `channel-emulator`: parses its command line, sets up logging and serves the runs
//! (`channel_emulator::run`; see the library's overview).

use channel_emulator::{plan, run, Cli};
use runtime::program::Failure;
use std::process::ExitCode;

fn main() -> ExitCode {
    runtime::program::main(runtime::program::LogTargets::Shown, |cli: Cli| {
        let plan = plan(cli).map_err(Failure::Input)?;
        runtime::program::block_on(|stop| async move { run(plan, stop).await.map_err(Failure::Run) })
    })
}
