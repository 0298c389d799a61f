// The command-line tests of a real-time side, shared by `master` and `slave`: each
// package includes this file with its own binary as `BIN` (each needs a test of its own
// so that `cargo test --workspace` builds the binary the networked tests spawn).

use std::process::Command;

fn side(args: &[&str]) -> std::process::Output {
    Command::new(BIN).args(args).output().expect("runs")
}

#[test]
fn help_lists_the_flags() {
    let o = side(&["--help"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for flag in ["--run", "--direct", "--listen", "--connect", "--zenoh-config", "--scheme", "--out", "--clock-offset"] {
        assert!(text.contains(flag), "{flag} missing from:\n{text}");
    }
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let scenario =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-nominal.toml").display().to_string();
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
        let o = side(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: want {want:?} in {err}");
    }
}
