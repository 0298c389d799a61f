//! The `channel-emulator` command line: bad flags and profiles are one line, exit code 2.

use std::process::Command;

fn emulator(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_channel-emulator")).args(args).output().expect("runs")
}

fn scenario() -> String {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-nominal.toml").display().to_string()
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let s = scenario();
    let cases: [(Vec<&str>, &str); 6] = [
        (vec![&s, "--loss-m2s", "1.5"], "--loss-m2s: a probability must be in [0, 1]"),
        (vec![&s, "--clock-offset", "-1e6"], "--clock-offset: must be a number of seconds within"),
        (vec![&s, "--gilbert-s2m", "0.1,0.2"], "--gilbert-s2m"),
        (vec![&s, "--m2s", "{ kind = \"constant\", delay_s = -1.0 }"], "the delay goes negative"),
        (vec![&s, "--s2m", "{ kind = \"cubic\" }"], "--s2m"),
        (vec!["/no/such.toml"], "/no/such.toml"),
    ];
    for (args, want) in cases {
        let o = emulator(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: want {want:?} in {err}");
    }
}
