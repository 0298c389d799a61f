//! The `channel-emulator` command line: bad flags, bad profiles and a missing scenario are
//! one line, exit code 2.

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

/// Without its scenario: exit code 2 and one line naming it, with the usage line.
#[test]
fn a_missing_scenario_is_named_with_the_usage() {
    let o = emulator(&[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(
        err.trim_end(),
        "error: the following required arguments were not provided: <SCENARIO>; \
         usage: channel-emulator <SCENARIO> (try --help)"
    );
}

/// Without a run the emulator keeps waiting (no time-out of its own); with
/// `--handshake-timeout` it gives up with one line and exit code 1.
#[test]
fn without_a_run_it_waits_unless_given_a_timeout() {
    let dir = tempfile::tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let out = dir.path().display().to_string();
    let s = scenario();
    let base = [s.as_str(), "--run", "nobody-starts-this", "--out", out.as_str(), "--listen", listen.as_str()];
    let mut waiting = Command::new(env!("CARGO_BIN_EXE_channel-emulator")).args(base).spawn().expect("runs");
    std::thread::sleep(std::time::Duration::from_secs(3));
    let still = waiting.try_wait().unwrap();
    let _ = waiting.kill();
    let _ = waiting.wait();
    assert!(still.is_none(), "the emulator left after 3 s without a run: {still:?}");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let mut args = base.to_vec();
    args[6] = listen.as_str();
    args.extend(["--handshake-timeout", "0.5"]);
    let o = emulator(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no master started the run within 0.5 s"), "{err}");
}
