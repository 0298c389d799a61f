//! `teleop run`: the networked run on this machine. Starts the channel emulator, the
//! slave and the master as separate processes on localhost (free ports, explicit
//! endpoints), waits with a progress bar, gathers their files into DIR, and writes the
//! same trace, summary and figure as `teleop sim`, plus the measured delay error, the
//! loop timing and a fidelity table against the deterministic simulation.

use crate::{default_out, load_scenario, Failure, SchemeArg};
use anyhow::{anyhow, Context};
use common::node::Scheme;
use common::output::{read_inbox, read_side_trace, SideRow};
use common::scenario::Scenario;
use common::sim::{simulate, simulate_target, ErrorSummary, Row, SchemeRun, Simulation};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The scenario file (TOML).
    pub scenario: PathBuf,
    /// Which schemes to run, one networked run each (default: the scenario's `scheme`).
    #[arg(long, value_enum)]
    pub scheme: Option<SchemeArg>,
    /// Run time in seconds (default: the scenario's `duration_s`).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Loop period and integration step in seconds (default: the scenario's step_s).
    #[arg(long, allow_negative_numbers = true)]
    pub step: Option<f64>,
    /// Output folder (default: runs/<scenario name>-net).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No channel emulator: master and slave talk directly (the real loopback delay).
    #[arg(long)]
    pub direct: bool,
    /// For tests and demos: start ROLE (master, slave or emulator) with
    /// `--clock-offset SECONDS`, a clock that far off, which the clock synchronisation
    /// should take out again (repeatable).
    #[arg(long = "clock-offset", value_name = "ROLE=SECONDS", value_parser = parse_clock_offset)]
    pub clock_offsets: Vec<(String, f64)>,
}

fn parse_clock_offset(text: &str) -> Result<(String, f64), String> {
    let (role, seconds) = text.split_once('=').ok_or("expected ROLE=SECONDS, e.g. slave=0.25")?;
    if !["master", "slave", "emulator"].contains(&role) {
        return Err(format!("unknown role `{role}`: master, slave or emulator"));
    }
    let seconds: f64 = seconds.parse().map_err(|_| format!("`{seconds}` is not a number of seconds"))?;
    if !seconds.is_finite() {
        return Err(format!("`{seconds}` is not a number of seconds"));
    }
    Ok((role.to_string(), seconds))
}

/// A child process that is killed if still running when dropped.
#[derive(Debug)]
pub(crate) struct Proc {
    name: &'static str,
    child: Child,
    log: PathBuf,
}

impl Proc {
    pub(crate) fn spawn(name: &'static str, exe: &Path, args: &[String], log: PathBuf) -> anyhow::Result<Self> {
        let file = std::fs::File::create(&log).with_context(|| format!("cannot create {}", log.display()))?;
        let child = Command::new(exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(file.try_clone()?)
            .stderr(file)
            .spawn()
            .with_context(|| format!("cannot start {}", exe.display()))?;
        Ok(Self { name, child, log })
    }

    fn terminate(&mut self) {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    }

    /// Waits up to `limit`; on time-out sends SIGTERM, then kills.
    pub(crate) fn wait(&mut self, limit: Duration) -> anyhow::Result<()> {
        let t0 = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait()? {
                if status.success() {
                    return Ok(());
                }
                let log = std::fs::read_to_string(&self.log).unwrap_or_default();
                let tail: Vec<&str> = log.lines().rev().take(5).collect::<Vec<_>>().into_iter().rev().collect();
                return Err(anyhow!("{} exited with {status}: {}", self.name, tail.join(" | ")));
            }
            if t0.elapsed() > limit {
                self.terminate();
                std::thread::sleep(Duration::from_secs(2));
                let _ = self.child.kill();
                return Err(anyhow!(
                    "{} did not finish within {} s (log: {})",
                    self.name,
                    limit.as_secs(),
                    self.log.display()
                ));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.terminate();
            std::thread::sleep(Duration::from_millis(300));
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A binary of this workspace: next to the running `teleop`.
pub fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe()?;
    let dir = me.parent().ok_or_else(|| anyhow!("no folder for {}", me.display()))?;
    let path = dir.join(name);
    if path.exists() {
        Ok(path)
    } else {
        Err(anyhow!(
            "cannot find `{name}` next to {} (build everything: cargo build --release --workspace)",
            me.display()
        ))
    }
}

/// A free TCP port on 127.0.0.1 (bound and released; the OS does not hand it out again soon).
pub fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// One scheme's networked run, gathered.
#[derive(Debug)]
pub struct NetRun {
    pub run: SchemeRun,
    pub delay: serde_json::Value,
    pub loop_timing: serde_json::Value,
    pub emulator: Option<serde_json::Value>,
    /// Each process's final clock offset estimate: `{role: {offset_s, err_s, exchanges}}`.
    pub clock: serde_json::Value,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    v
}

/// Measured minus injected delay of every sample a side received: its age on receipt,
/// `recv - stamp`, minus the delay the channel gave it, `release(stamp) - stamp` (the
/// profile read at the arrival or the departure time as the convention says).
fn delay_errors(
    dir: &Path,
    run_id: u64,
    channel: &common::delay::ChannelDelay,
    direct: bool,
) -> anyhow::Result<serde_json::Value> {
    let inbox = read_inbox(&std::fs::read_to_string(dir.join("inbox.csv"))?, run_id)
        .map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    let err = sorted(
        inbox
            .iter()
            .filter(|r| r.kind != "force" && r.verdict == common::gate::Verdict::Accepted)
            .map(|r| {
                let stamp = r.sample.stamp_ns;
                let injected = if direct { 0 } else { channel.release_ns(stamp) - stamp };
                (r.recv_ns - r.sample.stamp_ns - injected) as f64 * 1e-9
            })
            .collect(),
    );
    Ok(serde_json::json!({
        "err_p50_s": percentile(&err, 0.5),
        "err_p90_s": percentile(&err, 0.9),
        "err_p99_s": percentile(&err, 0.99),
        "samples": err.len(),
    }))
}

fn loop_timing(rows: &[SideRow], meta: &serde_json::Value) -> serde_json::Value {
    let late = sorted(rows.iter().map(|r| r.lateness_s()).collect());
    let compute = sorted(rows.iter().map(|r| r.compute_s()).collect());
    serde_json::json!({
        "lateness_p50_s": percentile(&late, 0.5),
        "lateness_p99_s": percentile(&late, 0.99),
        "lateness_max_s": late.last().copied().unwrap_or(f64::NAN),
        "compute_p50_s": percentile(&compute, 0.5),
        "overruns": meta["overruns"],
        "cpu_s": meta["cpu_s"],
        "cpu_fraction": meta["cpu_s"].as_f64().unwrap_or(f64::NAN) / meta["wall_s"].as_f64().unwrap_or(f64::NAN),
    })
}

fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?)
        .with_context(|| format!("{} is not JSON", path.display()))
}

/// Runs one scheme over the network and gathers its outputs in `dir`; `clock_offsets`
/// gives processes an artificial clock offset (`(role, seconds)`).
pub fn run_scheme(
    scenario_path: &Path,
    scenario: &Scenario,
    scheme: Scheme,
    dir: &Path,
    direct: bool,
    clock_offsets: &[(String, f64)],
) -> anyhow::Result<NetRun> {
    std::fs::create_dir_all(dir)?;
    let run = format!("run{}x{}", std::process::id(), free_port()?);
    let (pm, ps, pe) = (free_port()?, free_port()?, free_port()?);
    let ep = |p: u16| format!("tcp/127.0.0.1:{p}");
    let scen = scenario_path.display().to_string();
    let duration = format!("{}", scenario.duration_s);
    let step = format!("{}", scenario.step_ns as f64 * 1e-9);
    let clock_flag = |role: &str| -> Vec<String> {
        clock_offsets
            .iter()
            .filter(|(r, _)| r == role)
            .flat_map(|(_, s)| ["--clock-offset".into(), s.to_string()])
            .collect()
    };
    let side_args = |role: &str, listen: u16, connect: Vec<u16>| -> Vec<String> {
        let mut a = vec![scen.clone(), "--scheme".into(), scheme.name().into(), "--duration".into(), duration.clone()];
        a.extend(["--step".into(), step.clone()]);
        a.extend([
            "--run".into(),
            run.clone(),
            "--out".into(),
            dir.join(role).display().to_string(),
            "--listen".into(),
            ep(listen),
        ]);
        for c in connect {
            a.extend(["--connect".into(), ep(c)]);
        }
        if direct {
            a.push("--direct".into());
        }
        a.extend(clock_flag(role));
        a
    };
    let mut procs = Vec::new();
    if !direct {
        let args = vec![
            scen.clone(),
            "--run".into(),
            run.clone(),
            "--out".into(),
            dir.join("emulator").display().to_string(),
            "--listen".into(),
            ep(pe),
        ];
        let args = [args, clock_flag("emulator")].concat();
        procs.push(Proc::spawn("channel-emulator", &sibling("channel-emulator")?, &args, dir.join("emulator.log"))?);
    }
    let peers = |v: Vec<u16>| if direct { v.into_iter().filter(|&p| p != pe).collect() } else { v };
    procs.push(Proc::spawn(
        "slave",
        &sibling("slave")?,
        &side_args("slave", ps, peers(vec![pe])),
        dir.join("slave.log"),
    )?);
    procs.push(Proc::spawn(
        "master",
        &sibling("master")?,
        &side_args("master", pm, peers(vec![ps, pe])),
        dir.join("master.log"),
    )?);

    let bar = indicatif::ProgressBar::new((scenario.duration_s * 10.0) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix:>14} [{bar:40}] {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_prefix(scheme.name());
    let limit = Duration::from_secs_f64(scenario.duration_s + 45.0);
    let t0 = Instant::now();
    let master_trace = dir.join("master").join("trace.csv");
    let mut master_done = false;
    while !master_done {
        if let Some(status) = procs.last_mut().and_then(|p| p.child.try_wait().ok().flatten()) {
            master_done = true;
            let _ = status;
        }
        let rows = std::fs::metadata(&master_trace).map(|m| m.len() / 334).unwrap_or(0);
        let t = rows as f64 * scenario.step_ns as f64 * 1e-9;
        bar.set_position((t * 10.0) as u64);
        bar.set_message(format!("{t:.1} / {} s simulated time", scenario.duration_s));
        if t0.elapsed() > limit {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    bar.finish_and_clear();
    for p in procs.iter_mut().rev() {
        p.wait(if master_done { Duration::from_secs(20) } else { Duration::from_secs(1) })?;
    }
    drop(procs);

    let side = |role: &str| -> anyhow::Result<(Vec<SideRow>, serde_json::Value)> {
        let d = dir.join(role);
        let rows = read_side_trace(&std::fs::read_to_string(d.join("trace.csv"))?)
            .map_err(|e| anyhow!("{}: {e}", d.display()))?;
        Ok((rows, read_json(&d.join("meta.json"))?))
    };
    let ((mrows, mmeta), (srows, smeta)) = (side("master")?, side("slave")?);
    let target = simulate_target(scenario);
    let n = mrows.len().min(srows.len()).min(target.len());
    let rows: Vec<Row> = (0..n)
        .map(|k| Row {
            t_ns: k as i64 * scenario.step_ns,
            master: mrows[k].telemetry(),
            slave: srows[k].telemetry(),
            target: target[k],
            delay_m2s_s: scenario.delay_m2s.profile.at_ns(k as i64 * scenario.step_ns),
            delay_s2m_s: scenario.delay_s2m.profile.at_ns(k as i64 * scenario.step_ns),
        })
        .collect();
    let errors = ErrorSummary::of(rows.iter().map(|r| (r.exm(), r.exs())));
    let run_id = mmeta["run_id"].as_u64().unwrap_or(0);
    let delay = serde_json::json!({
        "m2s": delay_errors(&dir.join("slave"), run_id, &scenario.delay_m2s, direct)?,
        "s2m": delay_errors(&dir.join("master"), run_id, &scenario.delay_s2m, direct)?,
    });
    let loop_timing =
        serde_json::json!({ "master": loop_timing(&mrows, &mmeta), "slave": loop_timing(&srows, &smeta) });
    let emulator = if direct { None } else { Some(read_json(&dir.join("emulator").join("emulator.json"))?) };
    let side_clock = |m: &serde_json::Value| serde_json::json!({ "offset_s": m["clock_offset_s"], "err_s": m["clock_offset_err_s"], "exchanges": m["clock_exchanges"] });
    let mut clock = serde_json::json!({ "master": side_clock(&mmeta), "slave": side_clock(&smeta) });
    if let Some(em) = &emulator {
        clock["emulator"] = em["clock"][&run].clone();
    }
    Ok(NetRun { run: SchemeRun { scheme, rows, errors }, delay, loop_timing, emulator, clock })
}

pub fn run(args: &RunArgs) -> Result<(), Failure> {
    let mut scenario = load_scenario(&args.scenario)?;
    let duration = args.duration.unwrap_or(scenario.duration_s);
    let step = args.step.unwrap_or(scenario.step_ns as f64 * 1e-9);
    scenario.set_timing(duration, step).map_err(|(field, why)| {
        Failure::Input(anyhow!("--{}: {why}", if field == "step_s" { "step" } else { "duration" }))
    })?;
    if let Some(s) = args.scheme {
        scenario.schemes = common::scenario::SchemeChoice::from(s).schemes();
    }
    for bin in ["master", "slave", "channel-emulator"] {
        sibling(bin).map_err(Failure::Input)?;
    }
    let out = args.out.clone().unwrap_or_else(|| default_out(&format!("{}-net", scenario.name)));
    let mut runs = Vec::new();
    let mut summary = serde_json::Map::new();
    let reference = simulate(&scenario, &scenario.schemes);
    for (&scheme, sim_run) in scenario.schemes.iter().zip(&reference.runs) {
        tracing::info!(
            "networked run: {} scheme, {} s{}",
            scheme.name(),
            scenario.duration_s,
            if args.direct { ", direct" } else { "" }
        );
        let dir = out.join(scheme.name());
        let net = run_scheme(&args.scenario, &scenario, scheme, &dir, args.direct, &args.clock_offsets)?;
        let mut entry = common::output::errors_json(&net.run.errors);
        entry["delay"] = net.delay.clone();
        entry["loop"] = net.loop_timing.clone();
        entry["clock"] = net.clock.clone();
        entry["simulation"] = common::output::errors_json(&sim_run.errors);
        let (e, s) = (&net.run.errors, &sim_run.errors);
        entry["fidelity"] = serde_json::json!({
            "rms_exm": e.rms_exm / s.rms_exm, "max_exm": e.max_exm / s.max_exm,
            "rms_exs": e.rms_exs / s.rms_exs, "max_exs": e.max_exs / s.max_exs,
        });
        if let Some(em) = &net.emulator {
            entry["emulator"] = em.clone();
        }
        summary.insert(scheme.name().into(), entry);
        runs.push(net.run);
    }
    let sim = Simulation { target: simulate_target(&scenario), runs };
    crate::sim::write_outputs(&out, &sim, &format!("{} (networked)", scenario.name), scenario.delay_m2s.convention)?;
    let summary_path = out.join("summary.json");
    std::fs::write(&summary_path, serde_json::to_string_pretty(&summary).map_err(anyhow::Error::from)? + "\n")
        .with_context(|| format!("cannot write {}", summary_path.display()))?;
    print_tables(&scenario, &summary);
    tracing::info!("wrote {}", out.display());
    Ok(())
}

#[allow(clippy::print_stdout)]
fn print_tables(scenario: &Scenario, summary: &serde_json::Map<String, serde_json::Value>) {
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    println!("{} networked ({} s, step {} ms)", scenario.name, scenario.duration_s, scenario.step_ns as f64 * 1e-6);
    println!("{:<15} {:>10} {:>10} {:>10} {:>10}", "scheme", "rms exm", "max exm", "rms exs", "max exs");
    for (name, e) in summary {
        println!(
            "{:<15} {:>10.5} {:>10.5} {:>10.5} {:>10.5}",
            name,
            f(&e["rms_exm"]),
            f(&e["max_exm"]),
            f(&e["rms_exs"]),
            f(&e["max_exs"])
        );
        let s = &e["simulation"];
        println!(
            "{:<15} {:>10.5} {:>10.5} {:>10.5} {:>10.5}",
            "  simulation",
            f(&s["rms_exm"]),
            f(&s["max_exm"]),
            f(&s["rms_exs"]),
            f(&s["max_exs"])
        );
        let r = &e["fidelity"];
        println!(
            "{:<15} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
            "  ratio",
            f(&r["rms_exm"]),
            f(&r["max_exm"]),
            f(&r["rms_exs"]),
            f(&r["max_exs"])
        );
    }
    println!();
    println!(
        "{:<15} {:>22} {:>22} {:>28} {:>28}",
        "scheme",
        "m2s delay err p50/p99",
        "s2m delay err p50/p99",
        "master lateness p50/p99/ovr",
        "slave lateness p50/p99/ovr"
    );
    for (name, e) in summary {
        let (d, l) = (&e["delay"], &e["loop"]);
        let us = |v: &serde_json::Value| f(v) * 1e6;
        println!(
            "{:<15} {:>10.1}/{:>8.1} us {:>10.1}/{:>8.1} us {:>12.1}/{:>7.1} us/{:>4} {:>12.1}/{:>7.1} us/{:>4}",
            name,
            us(&d["m2s"]["err_p50_s"]),
            us(&d["m2s"]["err_p99_s"]),
            us(&d["s2m"]["err_p50_s"]),
            us(&d["s2m"]["err_p99_s"]),
            us(&l["master"]["lateness_p50_s"]),
            us(&l["master"]["lateness_p99_s"]),
            l["master"]["overruns"],
            us(&l["slave"]["lateness_p50_s"]),
            us(&l["slave"]["lateness_p99_s"]),
            l["slave"]["overruns"],
        );
    }
}
