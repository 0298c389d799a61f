//! A side whose disk fills up mid-run: the slave gets a 1.5 MB filesystem of
//! its own (a tmpfs in a mount namespace: `unshare -m` and `mount -t tmpfs`, as root),
//! full after about 3 s of its trace and inbox. It must keep controlling to the end, on
//! time, count what it could not write, say so once per file in its log, and write a
//! meta.json that says what was lost. Without the rights (not root, no `unshare`) the
//! test prints "skipped: ..." and passes, except under CI (`CI=true`), where it fails.
//! About 15 s.

use std::path::Path;
use std::time::Duration;
use tests::*;

fn s(v: &str) -> String {
    v.to_string()
}

const SCENARIO: &str = "duration_s = 8.0
scheme = \"proposed\"
[delay]
bound_s = 0.75
m2s = { kind = \"sine\", mean_s = 0.2, amplitude_s = 0.1, omega_rad_s = 1.0 }
s2m = { kind = \"sine\", mean_s = 0.2, amplitude_s = 0.1, omega_rad_s = 1.0 }
";

/// Whether this process may make a mount namespace with a tmpfs: the reason if not.
fn cannot_mount(dir: &Path) -> Option<String> {
    let probe = dir.join("probe");
    std::fs::create_dir_all(&probe).unwrap();
    let script = format!("mount -t tmpfs -o size=64k tmpfs {} && touch {}/ok", probe.display(), probe.display());
    match std::process::Command::new("unshare").args(["-m", "--propagation", "private", "sh", "-c", &script]).output() {
        Err(e) => Some(format!("cannot run unshare: {e}")),
        Ok(o) if !o.status.success() => {
            Some(format!("unshare -m + mount tmpfs: {}", String::from_utf8_lossy(&o.stderr).trim()))
        }
        Ok(_) => None,
    }
}

#[test]
fn a_full_disk_loses_recording_not_control() {
    let _one = exclusive();
    let dir = tempfile::tempdir().unwrap();
    if let Some(why) = cannot_mount(dir.path()) {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI=true but the full-disk test cannot run: {why}");
        eprintln!("skipped: cannot give the slave a small filesystem of its own: {why}");
        return;
    }
    let scen = dir.path().join("disk.toml");
    std::fs::write(&scen, SCENARIO).unwrap();
    let (pm, ps, pe) = (free_port(), free_port(), free_port());
    let run = format!("disk{}", std::process::id());
    let common = |role: &str, out: &Path| {
        vec![scen.display().to_string(), s("--run"), run.clone(), s("--out"), out.join(role).display().to_string()]
    };
    let mut emu = common("emulator", dir.path());
    emu.extend([s("--listen"), endpoint(pe)]);
    let emulator = spawn("emulator", &bin("channel-emulator"), &emu, dir.path());
    // The slave, in its own mount namespace with a 1.5 MB tmpfs for its outputs; the
    // files are copied out before the namespace (and the tmpfs) goes.
    let small = dir.path().join("small");
    let copy = dir.path().join("copied");
    std::fs::create_dir_all(&small).unwrap();
    let mut slave = vec![bin("slave").display().to_string()];
    slave.extend(common("slave", &small));
    slave.extend([s("--listen"), endpoint(ps), s("--connect"), endpoint(pe)]);
    let script = format!(
        "mount -t tmpfs -o size=1536k tmpfs {small} || exit 97; \"$@\"; rc=$?; df -k {small} >&2; cp -a {small}/slave {copy}; exit $rc",
        small = small.display(),
        copy = copy.display()
    );
    let mut args = vec![s("-m"), s("--propagation"), s("private"), s("sh"), s("-c"), script, s("sh")];
    args.extend(slave);
    let mut slave = spawn("slave", Path::new("unshare"), &args, dir.path());
    let mut m = common("master", dir.path());
    m.extend([s("--listen"), endpoint(pm), s("--connect"), endpoint(ps), s("--connect"), endpoint(pe)]);
    let mut master = spawn("master", &bin("master"), &m, dir.path());
    for p in [&mut master, &mut slave] {
        let status = p.wait_for(Duration::from_secs(60)).unwrap_or_else(|| panic!("{} did not finish", p.name));
        assert!(status.success(), "{} exited with {status}:\n{}", p.name, p.log_text());
    }
    drop(emulator);
    let log = slave.log_text();
    let meta = read_meta(&copy.join("meta.json"));
    let rec = &meta.recording;
    eprintln!("slave recording on a full disk: {rec:?}");
    // It kept controlling: every step run, on time, and the master saw it all along.
    assert!(meta.completed, "{meta:?}");
    let lost = rec.trace.rows_lost + rec.inbox.rows_lost;
    assert!(lost > 1000, "rows lost: {rec:?}");
    let errors: Vec<&str> = log.lines().filter(|l| l.contains("cannot write")).collect();
    // trace.csv, inbox.csv and trace.mcap: at most one line each.
    assert!(!errors.is_empty() && errors.len() <= 3, "one error line per file: {errors:?}");
    assert!(errors[0].contains("No space left on device"), "{errors:?}");
    let err = rec.trace.error.as_deref().or(rec.inbox.error.as_deref()).unwrap_or_default();
    assert!(err.contains("No space left"), "{rec:?}");
    let mmeta = read_meta(&dir.path().join("master").join("meta.json"));
    // The timing baseline is the master of the same run, on a disk with room: this
    // machine's load from other work shows in both.
    let timing = |m: &Meta| (m.lateness_p99_s, m.overruns);
    let ((p99, overruns), (mp99, movr)) = (timing(&meta), timing(&mmeta));
    eprintln!(
        "loops of 8001 steps: slave (disk full) lateness p99 {:.3} ms, {overruns} overruns; master (room) {:.3} ms, {movr}",
        p99 * 1e3,
        mp99 * 1e3
    );
    // The loop finished on schedule, and was not late much more often than the master's
    // (generous: both share two cores with other work, and one run's stalls are chance).
    let wall_s = meta.wall_s;
    assert!((wall_s - 8.0).abs() < 0.5, "the slave's loop ended on time: {wall_s} s");
    assert!(overruns <= 3 * movr + 200, "the slave's loop kept its timing: {meta:?}");
    assert_eq!(mmeta.safe_mode.total_s, 0.0, "the master never lost the slave: {mmeta:?}");
    assert_eq!(meta.safe_mode.total_s, 0.0, "{meta:?}");
    assert!(!log.contains("panicked"), "{log}");
}
