//! The command-line checks of a real-time side, run by `master/tests/cli.rs` and
//! `slave/tests/cli.rs` on their own binary (each package keeps a test of its own so that
//! `cargo test --workspace --release` builds the binary the networked tests spawn).

use std::path::Path;
use std::process::{Command, Output};

fn side(bin: &Path, args: &[&str]) -> Output {
    Command::new(bin).args(args).output().expect("runs")
}

/// `--help` names every flag a user needs.
pub fn help_lists_the_flags(bin: &Path) {
    let o = side(bin, &["--help"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for flag in ["--run", "--direct", "--listen", "--connect", "--zenoh-config", "--scheme", "--out", "--clock-offset"]
    {
        assert!(text.contains(flag), "{flag} missing from:\n{text}");
    }
}

/// Bad scenarios and flags: one line on stderr and exit code 2.
pub fn bad_input_is_one_line_and_exit_code_2(bin: &Path) {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let scenario = crate::scenario("paper-nominal.toml").display().to_string();
    std::fs::write(&bad, "[environment]\ndelta = -1.0\n").unwrap();
    let cases: [(Vec<&str>, &str); 6] = [
        (vec![bad.to_str().unwrap()], "`environment.delta`: must be positive"),
        (vec![&scenario, "--clock-offset", "1e6"], "--clock-offset: must be a number of seconds within"),
        (vec!["/no/such.toml"], "/no/such.toml"),
        (vec!["x.toml", "--frobnicate"], "--frobnicate"),
        (vec![bad.to_str().unwrap(), "--run", "a/b"], "`environment.delta`"),
        (vec![&scenario, "--step", "0.00001"], "a 100000 Hz loop; the real-time sides hold at most 10000 Hz"),
    ];
    for (args, want) in cases {
        let o = side(bin, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: want {want:?} in {err}");
    }
}
