//! `teleop`: parse the command line, set up logging, run one command, map errors to
//! exit codes (2 for bad input, 3 for a degraded run, 1 for anything else) with one line
//! on stderr (`runtime::program::main`, as for master, slave and emulator, so that
//! `teleop bench`'s raw pair and `teleop force` use the same Zenoh threads as they do).

fn main() -> std::process::ExitCode {
    runtime::program::main(runtime::program::LogTargets::Hidden, teleop::run)
}
