//! Takes about 50 s in CI: the short version of the soak, 20 s of paper-nominal at 1 kHz
//! both ways through the emulator over each secure link (QUIC, then TLS), because a
//! link that breaks under sustained two-way traffic (docs/src/guide/tls.md) does not
//! break in 3 s. Each run uses `teleop pki`'s files for its transport. A run passes when
//! all three processes exit 0, both sides complete, and each side received at least a
//! quarter of the samples due (a broken link delivers next to nothing); it prints the measured minus injected delay (p50, p99), the loop
//! lateness and the overruns, and the difference to plain TCP when TCP ran too.
//!
//! The long version, outside CI (release build, in the background, loopback only):
//!
//! ```sh
//! TELEOP_SOAK_S=600 TELEOP_SOAK_TRANSPORTS=tcp,tls,quic nice -n 10 \
//!   cargo test --workspace --release --test soak -- --nocapture
//! ```
//!
//! `TELEOP_SOAK_STEP` sets the loop period (default 0.001 s), `TELEOP_SOAK_OUT` a folder
//! that keeps every run's files and `soak.json` (default: a temporary folder), and
//! `TELEOP_SOAK_PARALLEL=1` runs the transports at the same time, under the same load.

use common::output::{Record, SideRow};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tests::*;

fn s(v: &str) -> String {
    v.to_string()
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    match std::env::var(name) {
        Ok(v) => v.parse().unwrap_or_else(|_| panic!("{name}: cannot parse `{v}`")),
        Err(_) => default,
    }
}

fn free_port_for(transport: &str) -> u16 {
    if transport == "quic" {
        tests::free_udp_port()
    } else {
        free_port()
    }
}

/// |measured - injected delay| after t = 1 s and the loop lateness, from a side's
/// trace, streamed (a 10-minute trace is a few hundred MB): sorted.
fn trace_figures(trace: &Path) -> (Vec<f64>, Vec<f64>) {
    use std::io::BufRead;
    let file = std::fs::File::open(trace).unwrap_or_else(|e| panic!("{}: {e}", trace.display()));
    let mut lines = std::io::BufReader::new(file).lines();
    assert_eq!(lines.next().unwrap().unwrap(), SideRow::columns().join(","), "{}", trace.display());
    let (mut errs, mut lateness) = (Vec::new(), Vec::new());
    // Row by row: the long version's traces are hundreds of megabytes.
    for (k, line) in lines.enumerate() {
        let rows = SideRow::read_rows(&(line.unwrap() + "\n"), k as u64 + 2);
        let r = rows.unwrap_or_else(|e| panic!("{}: {e}", trace.display()))[0];
        let (t_s, d) = (r.t_s, r.measured_delay_s);
        if t_s >= 1.0 && d.is_finite() {
            // The injected delay of paper-nominal for the sample stamped t - d.
            errs.push((d - nominal_injected_delay_s(t_s - d)).abs());
        }
        if r.lateness_s.is_finite() {
            lateness.push(r.lateness_s);
        }
    }
    errs.sort_by(f64::total_cmp);
    lateness.sort_by(f64::total_cmp);
    (errs, lateness)
}

/// What one soak run measured.
#[derive(Debug)]
struct Soak {
    transport: String,
    survived: Result<(), String>,
    /// Per side (master, slave): received, due, delay error p50 and p99 (s), lateness
    /// p99 (s), overruns.
    sides: Vec<(u64, u64, f64, f64, f64, u64)>,
    wall_s: f64,
}

fn soak(transport: &str, duration_s: f64, step_s: f64, dir: &Path) -> Soak {
    let t0 = Instant::now();
    let run = format!("soak-{transport}");
    let out = |role: &str| dir.join(role);
    let (pe, ps, pm) = (free_port_for(transport), free_port_for(transport), free_port_for(transport));
    let at = |p: u16| format!("{}/127.0.0.1:{p}", if transport == "tcp" { "tcp" } else { transport });
    // Endpoints: the secure runs take them from `teleop pki`'s files, TCP from flags.
    let mut flags: Vec<(&str, Vec<String>)> = vec![
        ("emulator", vec![s("--listen"), at(pe)]),
        ("slave", vec![s("--listen"), at(ps), s("--connect"), at(pe)]),
        ("master", vec![s("--connect"), at(ps), s("--connect"), at(pe)]),
    ];
    if transport != "tcp" {
        let pki = dir.join("pki");
        let hosts = format!("emulator=127.0.0.1:{pe},slave=127.0.0.1:{ps},master=127.0.0.1:{pm}");
        let (status, log) = run_to_end(
            &bin("teleop"),
            &[s("pki"), s("--hosts"), hosts, s("--out"), pki.display().to_string(), s("--run"), run.clone()]
                .into_iter()
                .chain([s("--transport"), s(transport)])
                .collect::<Vec<_>>(),
            dir,
            "pki",
            Duration::from_secs(20),
        );
        assert!(status.success(), "teleop pki failed: {log}");
        for (role, f) in flags.iter_mut() {
            *f = vec![s("--zenoh-config"), pki.join(format!("{role}.json5")).display().to_string()];
        }
    }
    // The emulator ends its run at the scenario's duration: a copy that lasts the soak.
    let text = std::fs::read_to_string(scenario("paper-nominal.toml")).unwrap();
    let text: String = text
        .lines()
        .map(|l| if l.starts_with("duration_s =") { format!("duration_s = {duration_s:?}") } else { l.to_string() })
        .collect::<Vec<_>>()
        .join("\n");
    let scen = dir.join("soak.toml");
    std::fs::write(&scen, text + "\n").unwrap();
    let scen = scen.display().to_string();
    let args = |role: &str, extra: &[String], duration: bool| {
        let mut a = vec![scen.clone(), s("--run"), run.clone(), s("--out"), out(role).display().to_string()];
        a.extend([s("--handshake-timeout"), s("20")]);
        a.extend(extra.iter().cloned());
        if duration {
            a.extend([s("--duration"), duration_s.to_string(), s("--step"), step_s.to_string()]);
        }
        a
    };
    let mut emulator = spawn("emulator", &bin("channel-emulator"), &args("emulator", &flags[0].1, false), dir);
    wait_until(|| emulator.log_text().contains("channel emulator waiting"), Duration::from_secs(20), "the emulator");
    let mut slave = spawn("slave", &bin("slave"), &args("slave", &flags[1].1, true), dir);
    wait_until(|| slave.log_text().contains("slave waiting"), Duration::from_secs(20), "the slave");
    let mut master = spawn("master", &bin("master"), &args("master", &flags[2].1, true), dir);
    let limit = Duration::from_secs_f64(duration_s + 60.0);
    let mut survived = Ok(());
    for p in [&mut master, &mut slave, &mut emulator] {
        let left = limit.saturating_sub(t0.elapsed());
        match p.wait_for(left) {
            Some(st) if st.success() => {}
            Some(st) => {
                let log = p.log_text();
                let tail: Vec<&str> = log.lines().rev().take(5).collect();
                survived = Err(format!("{} exited with {st}; its log ends: {:?}", p.name, tail));
            }
            None => survived = Err(format!("{} did not finish within {} s", p.name, limit.as_secs())),
        }
        if survived.is_err() {
            break;
        }
    }
    let mut sides = Vec::new();
    if survived.is_ok() {
        let meta = |role: &str| read_meta(&out(role).join("meta.json"));
        let (mm, sm) = (meta("master"), meta("slave"));
        for (role, side, other) in [("master", &mm, &sm), ("slave", &sm, &mm)] {
            if !side.completed {
                survived = Err(format!("{role} did not complete: {side:?}"));
            }
            let sent = other.steps_run as u64;
            let end = (sent.max(1) - 1) as f64 * step_s;
            let due =
                (0..sent).filter(|k| *k as f64 * step_s + nominal_injected_delay_s(*k as f64 * step_s) <= end).count();
            let (errs, late) = trace_figures(&out(role).join("trace.csv"));
            sides.push((
                side.received,
                due as u64,
                runtime::stats::percentile(&errs, 0.5),
                runtime::stats::percentile(&errs, 0.99),
                runtime::stats::percentile(&late, 0.99),
                side.overruns,
            ));
        }
    }
    Soak { transport: transport.to_string(), survived, sides, wall_s: t0.elapsed().as_secs_f64() }
}

#[test]
fn secure_links_carry_a_sustained_two_way_run() {
    let _one = exclusive();
    let duration_s: f64 = env_or("TELEOP_SOAK_S", 20.0);
    let step_s: f64 = env_or("TELEOP_SOAK_STEP", 0.001);
    let transports: String = env_or("TELEOP_SOAK_TRANSPORTS", s("quic,tls"));
    let keep: Option<PathBuf> = std::env::var_os("TELEOP_SOAK_OUT").map(PathBuf::from);
    let tmp = tempfile::tempdir().unwrap();
    let root = keep.clone().unwrap_or_else(|| tmp.path().to_path_buf());
    // TELEOP_SOAK_PARALLEL=1 runs the transports side by side: each sees the same load.
    let parallel: u8 = env_or("TELEOP_SOAK_PARALLEL", 0);
    let mut results = Vec::new();
    let mut running = Vec::new();
    for transport in transports.split(',').map(str::trim) {
        assert!(["tcp", "tls", "quic"].contains(&transport), "TELEOP_SOAK_TRANSPORTS: unknown `{transport}`");
        let dir = root.join(transport);
        std::fs::create_dir_all(&dir).unwrap();
        eprintln!("soak: {transport}, {duration_s} s at {:.0} Hz, files in {}", 1.0 / step_s, dir.display());
        let transport = transport.to_string();
        let job = move || soak(&transport, duration_s, step_s, &dir);
        if parallel == 1 {
            running.push(std::thread::spawn(job));
        } else {
            let r = job();
            eprintln!("soak: {r:?}");
            results.push(r);
        }
    }
    for job in running {
        let r = job.join().unwrap();
        eprintln!("soak: {r:?}");
        results.push(r);
    }
    let tcp = results.iter().find(|r| r.transport == "tcp" && r.survived.is_ok()).map(|r| r.sides.clone());
    let mut report = Vec::new();
    for r in &results {
        for (i, role) in ["master", "slave"].into_iter().enumerate() {
            let Some(&(got, due, p50, p99, late99, overruns)) = r.sides.get(i) else { continue };
            let over = tcp.as_ref().map(|t| (p50 - t[i].2, p99 - t[i].3));
            eprintln!(
                "{:4} {role:6}: received {got} of {due} due; |measured - injected delay| p50 {:.3} ms, p99 {:.3} ms{}; \
                 lateness p99 {:.1} us, {overruns} overruns",
                r.transport,
                p50 * 1e3,
                p99 * 1e3,
                over.map_or(String::new(), |(a, b)| format!(" (over TCP {:+.3} / {:+.3} ms)", a * 1e3, b * 1e3)),
                late99 * 1e6
            );
            report.push(serde_json::json!({
                "transport": r.transport, "side": role, "received": got, "due": due,
                "delay_err_p50_s": p50, "delay_err_p99_s": p99, "lateness_p99_s": late99, "overruns": overruns,
                "over_tcp_p50_s": over.map(|o| o.0), "over_tcp_p99_s": over.map(|o| o.1), "wall_s": r.wall_s,
            }));
        }
    }
    if let Some(k) = &keep {
        let text = serde_json::to_string_pretty(&serde_json::json!({
            "duration_s": duration_s, "step_s": step_s, "runs": report,
            "survived": results.iter().map(|r| (r.transport.clone(), r.survived.clone().err())).collect::<Vec<_>>(),
        }))
        .unwrap();
        std::fs::write(k.join("soak.json"), text).unwrap();
    }
    for r in &results {
        if let Err(why) = &r.survived {
            panic!("{}: {why}", r.transport);
        }
        for (i, role) in ["master", "slave"].into_iter().enumerate() {
            let (got, due) = (r.sides[i].0, r.sides[i].1);
            // A quarter, not 90 %: a link that breaks delivers next to nothing, while a
            // machine busy with other work starves the processes, whose publishers then
            // drop samples (congestion control "drop"). The figures say how many.
            assert!(got as f64 >= 0.25 * due as f64, "{} {role}: received {got} of {due} due", r.transport);
        }
    }
}
