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

/// Without its scenario: exit code 2 and one line naming it, with the usage line of
/// the binary `name`.
pub fn a_missing_scenario_is_named_with_the_usage(bin: &Path, name: &str) {
    let o = side(bin, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let want = format!(
        "error: the following required arguments were not provided: <SCENARIO>; usage: {name} <SCENARIO> (try --help)"
    );
    assert_eq!(err.trim_end(), want);
}

/// A side whose peer never comes ends after its handshake timeout with exit code 1 and
/// leaves a valid meta.json that says so: who did not answer, nothing run.
pub fn a_side_alone_says_why_in_its_meta_json(bin: &Path, role: &str) {
    let dir = tempfile::tempdir().unwrap();
    let scenario = crate::scenario("paper-nominal.toml").display().to_string();
    let out = dir.path().join("out");
    let run = format!("lonely-{role}");
    let args = [&scenario, "--run", &run, "--handshake-timeout", "1", "--out", out.to_str().unwrap()];
    let o = side(bin, &args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let text = std::fs::read_to_string(out.join("meta.json")).expect("meta.json");
    let meta: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("meta.json: {e}: {text:?}"));
    assert_eq!(meta["role"], role);
    assert_eq!(meta["run"], run.as_str());
    assert_eq!(meta["completed"], false);
    assert_eq!(meta["steps_run"], 0);
    let failure = meta["failure"].as_str().unwrap_or_else(|| panic!("no failure in {text}"));
    let peer = if role == "master" { "slave" } else { "master" };
    assert!(failure.contains(peer) && failure.contains("within 1 s"), "{failure}");
    assert!(err.contains(failure), "the log's last error {err:?} and meta.json's {failure:?} differ");
}
