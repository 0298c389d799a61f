//! The `master` binary's command line: help, bad flags, bad scenarios and a missing
//! scenario are one line and exit code 2, before any network is touched (most checks in
//! `tests::side_cli`).

use std::path::Path;

const BIN: &str = env!("CARGO_BIN_EXE_master");

#[test]
fn help_lists_the_flags() {
    tests::side_cli::help_lists_the_flags(Path::new(BIN));
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    tests::side_cli::bad_input_is_one_line_and_exit_code_2(Path::new(BIN));
}

/// Without its scenario: exit code 2 and one line naming it, with the usage line.
#[test]
fn a_missing_scenario_is_named_with_the_usage() {
    tests::side_cli::a_missing_scenario_is_named_with_the_usage(Path::new(BIN), "master");
}

/// No peer ever comes: exit code 1 and a valid meta.json naming who did not answer.
#[test]
fn alone_it_leaves_a_meta_json_saying_why() {
    tests::side_cli::a_side_alone_says_why_in_its_meta_json(Path::new(BIN), "master");
}
