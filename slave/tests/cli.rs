//! The `slave` binary's command line: help, bad flags and bad scenarios are one line and
//! exit code 2, before any network is touched (checks in `tests::side_cli`).

use std::path::Path;

const BIN: &str = env!("CARGO_BIN_EXE_slave");

#[test]
fn help_lists_the_flags() {
    tests::side_cli::help_lists_the_flags(Path::new(BIN));
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    tests::side_cli::bad_input_is_one_line_and_exit_code_2(Path::new(BIN));
}
