//! Faults against the real processes: the emulator blacks out one or both
//! directions mid-run, or a side is killed with SIGKILL and started again with the same
//! command line. Each side must go safe within the delay bound, keep recording, come
//! back re-aligned (both sides resume at the same step from bit-identical predictor
//! copies), and finish the run; what was recorded before a crash must survive it.
//!
//! The runs use a shorter delay bound than the paper's (T* = 0.75 s, delays 0.2 + 0.1
//! sin t) so that a fault and the recovery fit in 10 s, while a stall of the machine
//! shorter than 0.45 s does not trip safe mode.

use common::output::{InboxRow, Record, SideRow};
use std::path::PathBuf;
use std::time::Duration;
use tests::episode::{episode, Episode, BOUND_S, SCENARIO};
use tests::{bin, endpoint, exclusive, free_port, read_emulator, read_meta, spawn, wait_until, Proc};

const STEP_S: f64 = 0.001;

fn s(v: &str) -> String {
    v.to_string()
}

/// Three processes of one run in a temporary folder.
struct Run {
    dir: tempfile::TempDir,
    name: String,
    ports: [u16; 3],
}

impl Run {
    fn new(name: &str) -> Run {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("faults.toml"), SCENARIO).unwrap();
        Run { dir, name: name.into(), ports: [free_port(), free_port(), free_port()] }
    }

    fn out(&self, role: &str) -> PathBuf {
        self.dir.path().join(role)
    }

    fn args(&self, role: &str) -> Vec<String> {
        let [pm, ps, pe] = self.ports;
        let mut a = vec![
            self.dir.path().join("faults.toml").display().to_string(),
            s("--run"),
            self.name.clone(),
            s("--out"),
            self.out(role).display().to_string(),
        ];
        let net: Vec<String> = match role {
            "emulator" => vec![s("--listen"), endpoint(pe)],
            "slave" => vec![s("--listen"), endpoint(ps), s("--connect"), endpoint(pe)],
            _ => vec![s("--listen"), endpoint(pm), s("--connect"), endpoint(ps), s("--connect"), endpoint(pe)],
        };
        a.extend(net);
        a
    }

    fn spawn(&self, role: &str, log: &str, extra: &[String]) -> Proc {
        let exe = bin(if role == "emulator" { "channel-emulator" } else { role });
        let mut args = self.args(role);
        args.extend_from_slice(extra);
        spawn(log, &exe, &args, self.dir.path())
    }

    fn trace(&self, role: &str) -> Vec<SideRow> {
        let text = std::fs::read_to_string(self.out(role).join("trace.csv")).unwrap_or_default();
        if text.is_empty() {
            return Vec::new();
        }
        SideRow::read(&text).unwrap_or_else(|e| panic!("{role} trace: {e}"))
    }

    fn last_t(&self, role: &str) -> f64 {
        self.trace(role).last().map_or(-1.0, |r| r.t_s)
    }
}

fn finish(procs: &mut [Proc]) {
    for p in procs.iter_mut() {
        let status = p.wait_for(Duration::from_secs(40)).unwrap_or_else(|| panic!("{} did not finish", p.name));
        assert!(status.success(), "{} exited with {status}:\n{}", p.name, p.log_text());
    }
}

/// Both sides re-aligned after the fault ([`tests::episode::assert_realigned`]).
fn assert_realigned(run: &Run, m: &Episode, sl: &Episode) {
    let scenario = common::scenario::Scenario::load(&run.dir.path().join("faults.toml")).unwrap();
    tests::episode::assert_realigned(&scenario, &run.trace("master"), &run.trace("slave"), m, sl);
}

/// The stamp of the freshest sample a side had received before `t_s`.
fn last_stamp_before(run: &Run, role: &str, t_s: f64) -> f64 {
    let inbox = InboxRow::read(&std::fs::read_to_string(run.out(role).join("inbox.csv")).unwrap()).unwrap();
    inbox.iter().map(|r| r.stamp_ns).filter(|&st| (st as f64) < t_s * 1e9).max().expect("samples") as f64 * 1e-9
}

fn replay(run: &Run, role: &str) -> String {
    let out = std::process::Command::new(bin("teleop")).arg("replay").arg(run.out(role)).output().unwrap();
    let text = String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "replay of {role}: {text}");
    text
}

fn blackout(name: &str, m2s: bool, s2m: bool) {
    let run = Run::new(name);
    let mut extra = Vec::new();
    if m2s {
        extra.extend([s("--blackout-m2s"), s("2:3.5")]);
    }
    if s2m {
        extra.extend([s("--blackout-s2m"), s("2:3.5")]);
    }
    let mut procs = [
        run.spawn("emulator", "emulator", &extra),
        run.spawn("slave", "slave", &[]),
        run.spawn("master", "master", &[]),
    ];
    finish(&mut procs);
    let emu = read_emulator(&run.out("emulator").join("emulator.json"));
    let (m, sl) = (episode(&run.trace("master"), 2.0), episode(&run.trace("slave"), 2.0));
    for (role, e, dark) in [("master", &m, s2m), ("slave", &sl, m2s)] {
        if dark {
            // Its incoming direction went dark: safe once its freshest sample is older than T*.
            let latency = e.enter_s - last_stamp_before(&run, role, 2.0);
            eprintln!("{name}: {role} safe {latency:.4} s after its freshest sample's stamp (T* = {BOUND_S} s)");
            assert!(latency > BOUND_S && latency < BOUND_S + 0.02, "{role}: entry latency {latency} s");
        } else {
            eprintln!("{name}: {role} safe at {:.3} s (re-aligning with the blind side)", e.enter_s);
        }
    }
    for (dir, lane, dark) in [("m2s", &emu.m2s, m2s), ("s2m", &emu.s2m, s2m)] {
        let blacked = lane.blacked_out;
        assert_eq!(blacked > 1000, dark, "{dir}: {blacked} samples blacked out: {emu:?}");
    }
    for role in ["master", "slave"] {
        let meta = read_meta(&run.out(role).join("meta.json"));
        assert!(meta.completed, "{meta:?}");
        assert!(meta.safe_entries >= 1 && meta.realignments >= 1, "{meta:?}");
        replay(&run, role);
    }
    assert_realigned(&run, &m, &sl);
}

#[test]
fn a_blackout_of_both_directions_is_survived_and_realigned() {
    let _one = exclusive();
    blackout("blackout-both", true, true);
}

#[test]
fn a_one_way_blackout_is_survived_and_the_copies_realigned() {
    let _one = exclusive();
    blackout("blackout-m2s", true, false);
    blackout("blackout-s2m", false, true);
}

/// Kills `victim` with SIGKILL at about 2 s, starts it again with the same command line
/// once the survivor is in safe mode, and checks the crash, the rejoin and the re-alignment.
fn crash_and_rejoin(victim: &str) {
    let run = Run::new(&format!("crash-{victim}"));
    let survivor = if victim == "slave" { "master" } else { "slave" };
    let emulator = run.spawn("emulator", "emulator", &[]);
    let mut slave = run.spawn("slave", "slave", &[]);
    let mut master = run.spawn("master", "master", &[]);
    wait_until(|| run.last_t(victim) >= 2.0, Duration::from_secs(30), "the run to reach 2 s");
    let p = if victim == "slave" { &mut slave } else { &mut master };
    p.child.kill().unwrap(); // SIGKILL
    p.child.wait().unwrap();
    // What the victim recorded survives, parseable, up to the last few milliseconds.
    let (victim_t, survivor_t) = (run.last_t(victim), run.last_t(survivor));
    let lost = survivor_t - victim_t;
    eprintln!("{victim} killed: its trace ends at {victim_t:.3} s, the {survivor}'s is at {survivor_t:.3} s");
    assert!(victim_t >= 2.0 && lost < 0.05, "the victim's trace ends {lost} s before the survivor's");
    let inbox = InboxRow::read(&std::fs::read_to_string(run.out(victim).join("inbox.csv")).unwrap()).unwrap();
    let inbox_last = inbox.last().map_or(0, |r| r.step) as f64 * STEP_S;
    assert!(victim_t - inbox_last < 0.05, "the inbox ends at {inbox_last} s, the trace at {victim_t} s");
    // Restart only once the survivor has noticed the crash (T* + a step after the last
    // sample it had), so that the victim is really absent for a while.
    let survivor_safe = || run.trace(survivor).last().is_some_and(|r| r.t_s > victim_t && r.safe);
    wait_until(survivor_safe, Duration::from_secs(10), &format!("the {survivor} to enter safe mode"));
    let restarted = run.spawn(victim, &format!("{victim}-restarted"), &[]);
    let mut procs = [master, slave, emulator, restarted];
    // The killed child is reaped already; wait for the other three.
    for p in procs.iter_mut().filter(|p| p.name != victim) {
        let status = p.wait_for(Duration::from_secs(40)).unwrap_or_else(|| panic!("{} did not finish", p.name));
        assert!(status.success(), "{} exited with {status}:\n{}", p.name, p.log_text());
    }
    let (m, sl) = (episode(&run.trace("master"), 2.0), episode(&run.trace("slave"), 2.0));
    let e = if survivor == "master" { &m } else { &sl };
    let latency = e.enter_s - last_stamp_before(&run, survivor, victim_t + 0.001);
    eprintln!("{survivor} safe {latency:.4} s after the victim's last sample's stamp (T* = {BOUND_S} s)");
    assert!(latency > BOUND_S && latency < BOUND_S + 0.02, "entry latency {latency} s");
    // The survivor kept recording every step; the victim's trace has the crash's gap.
    let st = run.trace(survivor);
    assert!(st.windows(2).all(|w| (w[1].t_s - w[0].t_s - STEP_S).abs() < 1e-9), "survivor trace has a gap");
    let vt = run.trace(victim);
    let gaps = vt.windows(2).filter(|w| (w[1].t_s - w[0].t_s - STEP_S).abs() > 1e-9).count();
    assert_eq!(gaps, 1, "one gap in the victim's trace");
    let meta = read_meta(&run.out(victim).join("meta.json"));
    assert!(meta.completed, "{meta:?}");
    assert!(meta.rejoined_at_s.is_some_and(|t| t > victim_t), "{meta:?}");
    assert!(read_meta(&run.out(survivor).join("meta.json")).completed);
    for role in ["master", "slave"] {
        let text = replay(&run, role);
        eprintln!(
            "replay of the {role}: {}",
            text.lines().filter(|l| l.contains("replayed") || l.contains("rejoined")).collect::<Vec<_>>().join(" / ")
        );
    }
    assert_realigned(&run, &m, &sl);
}

#[test]
fn a_killed_slave_restarts_rejoins_and_is_realigned() {
    let _one = exclusive();
    crash_and_rejoin("slave");
}

#[test]
fn a_killed_master_restarts_rejoins_and_is_realigned() {
    let _one = exclusive();
    crash_and_rejoin("master");
}
