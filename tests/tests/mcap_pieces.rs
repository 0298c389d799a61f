//! A side recording MCAP alone, split into pieces, against the real binaries (4 s and
//! 6 s runs): `--trace mcap --max-file-duration 1` writes no CSV file and one complete
//! MCAP file a second of run time (every CRC, its own schemas, channels, summary and
//! footer, lz4 chunks), whose rows are the run's steps exactly once and in order, and
//! `teleop replay` from them is exact; a slave killed with SIGKILL and started again
//! resumes from its MCAP pieces and replays exactly across the crash.

use common::output::{Record, SideRow};
use runtime::mcap::pieces;
use std::path::PathBuf;
use std::time::Duration;
use tests::mcap_check::validate;
use tests::{bin, endpoint, exclusive, free_port, scenario, spawn, wait_until};

fn s(v: &str) -> String {
    v.to_string()
}

/// Three processes of one run in a temporary folder, the sides recording MCAP alone in
/// pieces of a second.
struct Run {
    dir: tempfile::TempDir,
    ports: [u16; 3],
    duration_s: u32,
}

impl Run {
    fn new(duration_s: u32) -> Self {
        Self { dir: tempfile::tempdir().unwrap(), ports: [free_port(), free_port(), free_port()], duration_s }
    }

    fn out(&self, role: &str) -> PathBuf {
        self.dir.path().join(role)
    }

    fn spawn(&self, role: &str, log: &str) -> tests::Proc {
        let [pm, ps, pe] = self.ports;
        let file = scenario("paper-nominal.toml").display().to_string();
        let mut a = vec![file, s("--run"), s("mcap-pieces"), s("--out"), self.out(role).display().to_string()];
        if role != "emulator" {
            a.extend([s("--duration"), self.duration_s.to_string(), s("--trace"), s("mcap")]);
            a.extend([s("--max-file-duration"), s("1")]);
        }
        let net = match role {
            "emulator" => vec![s("--listen"), endpoint(pe)],
            "slave" => vec![s("--listen"), endpoint(ps), s("--connect"), endpoint(pe)],
            _ => vec![s("--listen"), endpoint(pm), s("--connect"), endpoint(ps), s("--connect"), endpoint(pe)],
        };
        a.extend(net);
        let exe = bin(if role == "emulator" { "channel-emulator" } else { role });
        spawn(log, &exe, &a, self.dir.path())
    }

    fn wait(&self, procs: &mut [&mut tests::Proc]) {
        for p in procs.iter_mut() {
            let status = p.wait_for(Duration::from_secs(40)).unwrap_or_else(|| panic!("{} did not finish", p.name));
            assert!(status.success(), "{} exited with {status}:\n{}", p.name, p.log_text());
        }
    }
}

/// The step of a trace row at 1 kHz.
fn step(r: &SideRow) -> i64 {
    (r.t_s * 1e3).round() as i64
}

#[test]
fn mcap_alone_in_pieces_of_a_second_holds_every_step_once_and_replays_exactly() {
    let _one = exclusive();
    let run = Run::new(4);
    let mut emulator = run.spawn("emulator", "emulator");
    let mut slave = run.spawn("slave", "slave");
    let mut master = run.spawn("master", "master");
    run.wait(&mut [&mut master, &mut slave, &mut emulator]);
    for role in ["master", "slave"] {
        let d = run.out(role);
        for csv in ["trace.csv", "inbox.csv"] {
            assert!(!d.join(csv).exists(), "{role}: --trace mcap wrote {csv}");
        }
        // Steps 0 to 4000: a piece for each second, and the last step in a fifth.
        let list = pieces::list(&d);
        let names: Vec<String> = list.iter().map(|(_, p)| p.file_name().unwrap().to_string_lossy().into()).collect();
        assert_eq!(names, ["trace.mcap", "trace.2.mcap", "trace.3.mcap", "trace.4.mcap", "trace.5.mcap"]);
        let mut messages = 0;
        for (k, (n, path)) in list.iter().enumerate() {
            let bytes = std::fs::read(path).unwrap();
            messages += validate(&bytes, "zstd", &path.display().to_string());
            let r = runtime::mcap::read(&bytes).unwrap();
            assert_eq!(r.torn, None, "{}", path.display());
            assert_eq!(r.metadata[0].1["piece"], n.to_string());
            assert_eq!(r.attachments[0].0, "scenario.toml");
            let rows = &r.topics[&format!("/{role}/trace")].messages;
            let (first, last) = (rows[0].0, rows[rows.len() - 1].0);
            let (from, to) = (k as u64 * 1_000_000_000, (k as u64 + 1) * 1_000_000_000);
            assert!(first == from && last < to, "{}: {first}..{last} ns", path.display());
            // Foxglove's reader finds every message through the indexes, in log-time order.
            if let Some(seen) = tests::mcap_check::foxglove_read(path) {
                let ours: serde_json::Map<String, serde_json::Value> = (r.topics.iter())
                    .filter(|(_, t)| !t.messages.is_empty())
                    .map(|(name, t)| (name.clone(), t.messages.len().into()))
                    .collect();
                assert_eq!(seen["counts"], serde_json::Value::Object(ours), "{}", path.display());
                assert_eq!((&seen["compression"], &seen["ordered"]), (&serde_json::json!(["zstd"]), &true.into()));
            }
        }
        let rec = pieces::read_side(&d, role).unwrap();
        assert!(rec.torn.is_empty(), "{:?}", rec.torn);
        let steps: Vec<i64> = rec.trace.iter().map(step).collect();
        assert_eq!(steps, (0..=4000).collect::<Vec<i64>>(), "{role}: every step once, in order");
        let meta = tests::read_meta(&d.join("meta.json"));
        let m = meta.recording.mcap.as_ref().expect("MCAP stats");
        assert_eq!((m.rows_lost, m.error.as_deref()), (0, None), "{role}: {m:?}");
        assert_eq!(m.rows_written as usize, rec.trace.len() + rec.inbox.len());
        assert_eq!(meta.recording.mcap_pieces, names);
        assert_eq!(meta.recording.trace.rows_written, 0);
        // Every row's message, the inbox's, and a JointState every 10 steps (each piece
        // starts at a multiple of 10 ms).
        let joint_states = rec.trace.iter().filter(|r| step(r) % 10 == 0).count();
        assert_eq!(messages, rec.trace.len() + joint_states + rec.inbox.len());
        let log = tests::replays_identically(&d, run.dir.path());
        assert!(log.contains("replayed 4001 recorded steps"), "{log}");
        eprintln!(
            "{role}: {} pieces, {} trace rows, {} inbox rows; replay exact",
            names.len(),
            steps.len(),
            rec.inbox.len()
        );
    }
}

/// SIGKILL of the slave once its third piece has begun: that piece has no footer and
/// reads up to its last chunk; started again, the slave continues in the next piece,
/// resuming its plant at the position its MCAP last recorded, and replay is exact across
/// the crash (two stretches).
#[test]
fn a_side_recording_mcap_alone_rejoins_from_its_pieces_and_replays_exactly() {
    let _one = exclusive();
    let run = Run::new(6);
    let mut emulator = run.spawn("emulator", "emulator");
    let mut slave = run.spawn("slave", "slave");
    let mut master = run.spawn("master", "master");
    let third = pieces::path(&run.out("slave"), 3);
    wait_until(|| third.exists(), Duration::from_secs(40), "the slave's third piece");
    std::thread::sleep(Duration::from_millis(500));
    slave.child.kill().unwrap(); // SIGKILL
    slave.child.wait().unwrap();
    let before = pieces::read_side(&run.out("slave"), "slave").unwrap();
    assert_eq!(before.torn.len(), 1, "the killed piece is torn: {:?}", before.torn);
    let last_x = before.trace.last().expect("rows before the crash").x;
    let mut restarted = run.spawn("slave", "slave-restarted");
    run.wait(&mut [&mut master, &mut emulator, &mut restarted]);
    let log = restarted.log_text();
    assert!(!log.contains("resumes from the scenario's initial state"), "{log}");
    let d = run.out("slave");
    assert!(!d.join("trace.csv").exists());
    let rec = pieces::read_side(&d, "slave").unwrap();
    let gap = rec.trace.windows(2).position(|w| step(&w[1]) > step(&w[0]) + 1).expect("a gap at the crash");
    let (a, b) = (&rec.trace[gap], &rec.trace[gap + 1]);
    assert_eq!(a.line(), before.trace.last().unwrap().line(), "the rows before the crash as they were");
    assert!((b.x - last_x).abs() < 1e-3, "resumed at {} rad, last recorded {last_x} rad", b.x);
    assert_eq!(rec.trace.last().map(step), Some(6000));
    for (k, (_, p)) in pieces::list(&d).iter().enumerate().filter(|(k, _)| *k != 2) {
        validate(&std::fs::read(p).unwrap(), "zstd", &format!("piece {}", k + 1));
    }
    let log = tests::replays_identically(&d, run.dir.path());
    assert!(log.contains("rejoined 1 time(s)"), "{log}");
    tests::replays_identically(&run.out("master"), run.dir.path());
    eprintln!("slave: killed at {} s, resumed at {} s from x = {last_x}; replay exact", a.t_s, b.t_s);
}
