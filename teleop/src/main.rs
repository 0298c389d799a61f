//! `teleop`: parse the command line, set up logging, run one command, map errors to
//! exit codes (2 for bad input, 3 for a degraded run, 1 for anything else) with one line on stderr.

use std::process::ExitCode;
use teleop::{Cli, Failure};

fn main() -> ExitCode {
    // The same Zenoh threads as master, slave and emulator, so that `teleop bench`'s raw
    // pair and `teleop force` measure and behave like them.
    runtime::default_zenoh_threads();
    let cli: Cli = match runtime::parse_args() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    teleop::init_logging();
    match teleop::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
        Err(Failure::Run(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
        Err(Failure::Degraded(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(teleop::health::DEGRADED_EXIT_CODE)
        }
    }
}
