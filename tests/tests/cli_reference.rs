//! The command-line reference of the book (docs/src/reference/cli.md) is rendered from
//! every binary's clap definition; this test fails when the committed page differs, and
//! with `UPDATE_CLI_REFERENCE=1` writes it.

use clap::CommandFactory;
use std::path::Path;

const UPDATE: &str = "UPDATE_CLI_REFERENCE";

/// The page as the binaries define it today.
fn reference() -> String {
    let intro = "Every option of every binary, generated from their clap definitions by \
                 `tests/tests/cli_reference.rs`, which fails when this page is out of date; do not edit \
                 it by hand: regenerate it with \
                 `UPDATE_CLI_REFERENCE=1 cargo test --release -p tests --test cli_reference`. \
                 Every command also takes `-h` (a summary) and `--help` (the whole help), and each \
                 binary `-V`/`--version`.";
    let side = |name: &'static str| runtime::side::Cli::command().name(name);
    runtime::cli_doc::page(
        "Command line",
        intro,
        [teleop::Cli::command(), side("master"), side("slave"), channel_emulator::Cli::command()],
    )
}

#[test]
fn the_cli_reference_is_current() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/src/reference/cli.md");
    let want = reference();
    if std::env::var_os(UPDATE).is_some() {
        std::fs::write(&path, &want).unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
        return;
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    if have != want {
        let line = have
            .lines()
            .zip(want.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(have.lines().count().min(want.lines().count()));
        let at = |text: &str| text.lines().nth(line).unwrap_or("(the end)").to_string();
        panic!(
            "docs/src/reference/cli.md is out of date with the binaries' command lines; \
             regenerate it with `{UPDATE}=1 cargo test --release -p tests --test cli_reference` \
             and commit it.\nFirst difference, line {}:\n  committed: {}\n  generated: {}",
            line + 1,
            at(&have),
            at(&want)
        );
    }
}
