//! Real-time mode (`--rt`): refused in one line, exit code 2, by every binary that lacks
//! the privilege (root with CAP_SYS_NICE and CAP_IPC_LOCK dropped by `setpriv`), and,
//! with it, a networked run whose two loop threads ran under SCHED_FIFO (meta.json `rt`).
//! Needs root and `setpriv`; otherwise it prints "skipped: ..." and passes, except under
//! CI (`CI=true`), where it fails. About 15 s.

use std::path::Path;
use std::process::Command;
use std::time::Duration;
use tests::*;

/// Why this process cannot run the test, if it cannot.
fn cannot() -> Option<String> {
    let uid = Command::new("id").arg("-u").output().map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    if uid.as_deref().ok() != Some("0") {
        return Some("not root".into());
    }
    match Command::new("setpriv").arg("--version").output() {
        Ok(o) if o.status.success() => None,
        _ => Some("no setpriv (util-linux)".into()),
    }
}

fn skip_unless_able() -> bool {
    if let Some(why) = cannot() {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI=true but the --rt test cannot run: {why}");
        eprintln!("skipped: {why}");
        return false;
    }
    true
}

/// Runs `bin SCENARIO --rt ...` with the capabilities `drop` (setpriv's list) taken away.
fn without(caps: &str, bin: &str, dir: &Path) -> (Option<i32>, String) {
    let out = dir.join(bin);
    let o = Command::new("setpriv")
        .args(["--bounding-set", caps, "--inh-caps", caps])
        .arg(tests::bin(bin))
        .arg(scenario("paper-nominal.toml"))
        .args(["--rt", "--run", "rtrefused", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!out.exists(), "{bin} made its output folder before refusing");
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn rt_without_the_privilege_is_refused_in_one_line() {
    if !skip_unless_able() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for bin in ["master", "slave", "channel-emulator"] {
        let (code, err) = without("-sys_nice,-ipc_lock", bin, dir.path());
        assert_eq!(code, Some(2), "{bin}: {err}");
        assert_eq!(err.lines().count(), 1, "{bin}: one line: {err}");
        assert!(
            err.starts_with("error: --rt: cannot lock memory (mlockall: ") && err.contains("ulimit -l"),
            "{bin}: {err}"
        );
        let (code, err) = without("-sys_nice", bin, dir.path());
        assert_eq!(code, Some(2), "{bin}: {err}");
        assert_eq!(err.lines().count(), 1, "{bin}: one line: {err}");
        assert!(err.starts_with("error: --rt: SCHED_FIFO at priority 80 is not permitted"), "{bin}: {err}");
    }
}

#[test]
fn teleop_run_rt_runs_both_loops_under_fifo() {
    if !skip_unless_able() {
        return;
    }
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let args: Vec<String> = [
        "run",
        &scenario("paper-nominal.toml").display().to_string(),
        "--scheme",
        "proposed",
        "--duration",
        "3",
        "--rt",
        "--out",
        &out.display().to_string(),
    ]
    .map(String::from)
    .to_vec();
    let (status, log) = run_to_end(&bin("teleop"), &args, dir.path(), "teleop", Duration::from_secs(120));
    // A stall of this shared machine may degrade the run (exit 3); it must still finish.
    assert!(matches!(status.code(), Some(0) | Some(3)), "teleop run --rt: {status}\n{log}");
    for role in ["master", "slave"] {
        let meta = read_meta(&out.join("proposed").join(role).join("meta.json"));
        assert!(meta.completed, "{role} did not complete");
        assert!(meta.rt, "{role}'s loop thread did not enter SCHED_FIFO");
    }
    let emulator_log = std::fs::read_to_string(out.join("proposed").join("emulator.log")).unwrap();
    assert!(!emulator_log.contains("--rt:"), "the emulator could not enter real-time mode:\n{emulator_log}");
}
