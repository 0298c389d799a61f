//! `teleop run`: the networked run on this machine. Starts the channel emulator, the
//! slave and the master as separate processes on localhost (free ports, explicit
//! endpoints), waits with a progress bar, gathers their files into DIR, and writes the
//! same trace, summary and figure as `teleop sim`, plus the measured delay error, the
//! loop timing and a fidelity table against the deterministic simulation.

use crate::launch::{parse_clock_offset, parse_wall_step, Endings};
use crate::{default_out, Failure, SchemeArg};
use anyhow::{anyhow, Context};
use common::output::{InboxRow, Record, SideRow};
use common::role::Role;
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate, simulate_target, ErrorSummary, Row, SchemeRun, Simulation};
use runtime::mcap::TraceFormat;
use runtime::meta::Meta;
use runtime::report::{read_json, EmulatorSummary};
use runtime::stats::{percentile, sorted_finite};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub scenario: runtime::scenario_args::ScenarioArgs,
    /// Which schemes to run, one networked run each (default: the scenario's `scheme`).
    #[arg(long)]
    pub scheme: Option<SchemeArg>,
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
    /// For tests: step ROLE's wall clock by SECONDS at RUN_TIME s (repeatable); the
    /// loops schedule on the monotonic clock and should not notice.
    #[arg(long = "wall-step", value_name = "ROLE=SECONDS@RUN_TIME", allow_hyphen_values = true, value_parser = parse_wall_step)]
    pub wall_steps: Vec<(String, String)>,
    /// Scheduled fault: the emulator drops every m2s sample stamped in FROM:TO s (repeatable).
    #[arg(long, value_name = "FROM:TO")]
    pub blackout_m2s: Vec<String>,
    /// Scheduled fault: the same for s2m.
    #[arg(long, value_name = "FROM:TO")]
    pub blackout_s2m: Vec<String>,
    /// Each side writes every Nth step to its trace.csv (long sessions; inboxes stay complete).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub trace_every: u64,
    /// Master, slave and emulator in real-time mode (each one's `--rt`: its loop thread
    /// under SCHED_FIFO, memory locked; needs root or CAP_SYS_NICE and CAP_IPC_LOCK).
    #[arg(long)]
    pub rt: bool,
    /// Also start a reference device (`teleop device`) for each side named (master,
    /// slave or both: `--external master,slave`), whose plant the scenario says is
    /// external.
    #[arg(long, value_delimiter = ',', value_parser = parse_side)]
    pub external: Vec<String>,
    /// Every process's Zenoh mode: `peer` (the default; the processes connect to each
    /// other on localhost) or `client`, each talking only to the routers of --connect.
    #[arg(long, value_enum, value_name = "MODE")]
    pub mode: Option<runtime::net::Mode>,
    /// A Zenoh router every process connects to, e.g. tcp/127.0.0.1:7447 (repeatable;
    /// needed with --mode client).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub routers: Vec<String>,
    /// The sides' MCAP recording (the joined trace.mcap is always zstd).
    #[command(flatten)]
    pub record: runtime::record::args::RecordArgs,
    /// Authenticate every sample, control and clock message: a fresh key per run,
    /// written to OUT/<scheme>/auth.key (mode 0600) and given to the emulator and both
    /// sides (their --auth-key).
    #[arg(long)]
    pub auth: bool,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
}

/// Parses a side's name for `--external`: `master` or `slave`.
fn parse_side(role: &str) -> Result<String, String> {
    match role {
        "master" | "slave" => Ok(role.to_string()),
        _ => Err(format!("`{role}`: the sides are master and slave")),
    }
}

impl RunArgs {
    /// The launch options these flags ask for (no live view yet).
    pub fn options(&self) -> Options {
        Options {
            direct: self.direct,
            clock_offsets: self.clock_offsets.clone(),
            wall_steps: self.wall_steps.clone(),
            blackout_m2s: self.blackout_m2s.clone(),
            blackout_s2m: self.blackout_s2m.clone(),
            trace_every: self.trace_every,
            rt: self.rt,
            external: self.external.clone(),
            // The summary and replay read the sides' CSV files: they always write them.
            side_trace: if self.scenario.trace.mcap() { TraceFormat::Both } else { TraceFormat::Csv },
            record: self.record.clone(),
            live: None,
            mode: self.mode,
            routers: self.routers.clone(),
            auth: self.auth,
        }
    }
}

pub use crate::launch::Options;
pub(crate) use crate::launch::{free_port, sibling, Proc};

/// One scheme's networked run, gathered.
#[derive(Debug)]
pub struct NetRun {
    pub run: SchemeRun,
    pub delay: serde_json::Value,
    pub loop_timing: serde_json::Value,
    pub emulator: Option<EmulatorSummary>,
    /// Each process's final clock offset estimate: `{role: {offset_s, err_s, exchanges}}`.
    pub clock: serde_json::Value,
    /// Safe mode, processes that ended early, lost recordings; whether that degraded the run.
    pub health: crate::health::Health,
}

/// Measured minus injected delay of every sample a side received (once, however many
/// joints it carries; not the device's states nor the operator's forces): its age on receipt,
/// `recv - stamp`, minus the delay the channel gave it, `release(stamp) - stamp` (the
/// profile read at the arrival or the departure time as the convention says).
fn delay_errors(dir: &Path, channel: &common::delay::ChannelDelay, direct: bool) -> anyhow::Result<serde_json::Value> {
    let inbox = InboxRow::read(&std::fs::read_to_string(dir.join("inbox.csv"))?)
        .map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    let err = sorted_finite(
        inbox
            .iter()
            .filter(|r| r.joint == 0 && !r.is_force() && !r.is_plant_state())
            .filter(|r| r.verdict == common::gate::Verdict::Accepted)
            .map(|r| {
                let stamp = r.stamp_ns;
                let injected = if direct { 0 } else { channel.release_ns(stamp) - stamp };
                (r.recv_ns - r.stamp_ns - injected) as f64 * 1e-9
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

/// `meta` is `None` when the side wrote no meta.json.
fn loop_timing(rows: &[SideRow], meta: Option<&Meta>) -> serde_json::Value {
    let late = sorted_finite(rows.iter().map(|r| r.lateness_s).collect());
    let compute = sorted_finite(rows.iter().map(|r| r.compute_s).collect());
    serde_json::json!({
        "lateness_p50_s": percentile(&late, 0.5),
        "lateness_p99_s": percentile(&late, 0.99),
        "lateness_max_s": late.last().copied().unwrap_or(f64::NAN),
        "compute_p50_s": percentile(&compute, 0.5),
        "overruns": meta.map(|m| m.overruns),
        "cpu_s": meta.map(|m| m.cpu_s),
        "cpu_fraction": meta.map_or(f64::NAN, |m| m.cpu_s / m.wall_s),
    })
}

/// A JSON file of a finished run; `None` if there is none (a process that did not
/// finish), and a warning if there is one that does not read.
pub(crate) fn read_if_there<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    if !path.exists() {
        return None;
    }
    read_json(path).map_err(|e| tracing::warn!("{e:#}")).ok()
}

/// Waits for a launched run: until the master ends (or `limit`), then up to 20 s for
/// the others. Returns how each ended.
pub(crate) fn supervise(procs: &mut [Proc], limit: Duration, mut tick: impl FnMut()) -> Endings {
    let t0 = Instant::now();
    while !procs.last_mut().is_some_and(|p| p.poll()) && t0.elapsed() < limit {
        for p in procs.iter_mut() {
            p.poll();
        }
        tick();
        std::thread::sleep(Duration::from_millis(100));
    }
    let master_done = procs.last().is_some_and(|p| p.ended.is_some());
    let mut endings = Vec::new();
    for p in procs.iter_mut().rev() {
        let status = p.wait_status(if master_done { Duration::from_secs(20) } else { Duration::from_secs(1) });
        let (desc, at) = match (status, p.ended) {
            (Some(s), Some((_, at))) => (Some(describe(s)), at),
            _ => (None, runtime::clock::now_unix_ns()),
        };
        if desc.as_deref() != Some("exit 0") {
            tracing::warn!(
                "{} ended: {} ({})",
                p.name,
                desc.as_deref().unwrap_or("killed after the run"),
                p.log_tail(2)
            );
        }
        endings.push((p.name.clone(), desc, at));
    }
    endings.reverse();
    endings
}

/// An exit status in words: "exit 0", "exit 1", "killed by SIGKILL".
fn describe(s: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(sig)) => match nix::sys::signal::Signal::try_from(sig) {
            Ok(sig) => format!("killed by {sig}"),
            Err(_) => format!("killed by signal {sig}"),
        },
        _ => s.to_string(),
    }
}

/// The rows a side has written to its trace so far, counted from the bytes appended
/// since the last call (only those are read): `teleop run`'s progress.
#[derive(Debug)]
struct TraceRows {
    path: PathBuf,
    read: u64,
    lines: u64,
}

impl TraceRows {
    fn new(path: PathBuf) -> Self {
        Self { path, read: 0, lines: 0 }
    }

    /// Complete rows after the header, so far (0 before the file exists).
    fn count(&mut self) -> u64 {
        use std::io::{Read, Seek, SeekFrom};
        let mut appended = Vec::new();
        let read = std::fs::File::open(&self.path)
            .and_then(|mut f| f.seek(SeekFrom::Start(self.read)).and_then(|_| f.read_to_end(&mut appended)));
        if read.is_ok() {
            self.read += appended.len() as u64;
            self.lines += appended.iter().filter(|&&b| b == b'\n').count() as u64;
        }
        self.lines.saturating_sub(1)
    }
}

/// Runs one scheme over the network and gathers its outputs in `dir`; `opts` carries
/// the faults to inject and the recording options.
pub fn run_scheme(
    scenario_path: &Path,
    scenario: &Scenario,
    scheme: Scheme,
    dir: &Path,
    opts: &Options,
) -> anyhow::Result<NetRun> {
    let mut launched = crate::launch::launch(scenario_path, scenario, scheme, dir, opts)?;
    let live = match &opts.live {
        Some(view) => Some(view.feed(&launched.endpoints, opts.mode, &launched.run).map_err(|e| anyhow!("{e}"))?),
        None => None,
    };
    let bar = indicatif::ProgressBar::new((scenario.duration_s * 10.0) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix:>14} [{bar:40}] {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_prefix(scheme.name());
    let mut master_rows = TraceRows::new(dir.join("master").join("trace.csv"));
    let limit = Duration::from_secs_f64(scenario.duration_s + 45.0);
    let endings = supervise(&mut launched.procs, limit, || {
        // The master writes one row per `trace_every` steps it has run.
        let steps = master_rows.count() / scenario.joint_count() as u64;
        let t = (steps * opts.trace_every.max(1)) as f64 * scenario.step_ns as f64 * 1e-9;
        bar.set_position((t * 10.0) as u64);
        bar.set_message(format!("{t:.1} / {} s simulated time", scenario.duration_s));
    });
    bar.finish_and_clear();
    drop(live);
    drop(launched.procs);
    gather(scenario, scheme, dir, opts, &launched.run, &endings)
}

/// Reads a finished run's files back and computes its figures and its health.
fn gather(
    scenario: &Scenario,
    scheme: Scheme,
    dir: &Path,
    opts: &Options,
    run: &str,
    endings: &Endings,
) -> anyhow::Result<NetRun> {
    let direct = opts.direct;
    let side = |role: &str| -> anyhow::Result<(Vec<SideRow>, Option<Meta>)> {
        let d = dir.join(role);
        let path = d.join("trace.csv");
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) => {
                let log = dir.join(format!("{role}.log"));
                // A side that ended before the run says why in its meta.json.
                let why = read_if_there::<Meta>(&d.join("meta.json")).and_then(|m| m.failure);
                return Err(match why {
                    Some(why) => anyhow!("the {role} ended before the run: {why} (its log: {})", log.display()),
                    None => anyhow!(
                        "the {role} left no trace (its log: {}): cannot read {}: {e}",
                        log.display(),
                        path.display()
                    ),
                });
            }
        };
        let rows = SideRow::read(&text).map_err(|e| anyhow!("{}: {e}", d.display()))?;
        // A side that did not finish has no meta.json: its health says so.
        Ok((rows, read_if_there(&d.join("meta.json"))))
    };
    let ((all_m, mmeta), (all_s, smeta)) = (side("master")?, side("slave")?);
    // Rows of the same step and joint on both sides (every step, or every Nth with
    // --trace-every).
    let step_of = |r: &SideRow| (r.t_s * 1e9 / scenario.step_ns as f64).round() as i64;
    let joints: Vec<common::sim::JointRun> = (0..scenario.joint_count())
        .map(|j| {
            let target = simulate_target(scenario, j);
            let of_joint = |r: &&SideRow| r.joint as usize == j;
            let slave_at: std::collections::HashMap<i64, &SideRow> =
                all_s.iter().filter(of_joint).map(|r| (step_of(r), r)).collect();
            let rows: Vec<Row> = all_m
                .iter()
                .filter(of_joint)
                .filter_map(|m| {
                    let k = step_of(m);
                    let (sl, tg) = (slave_at.get(&k)?, target.get(usize::try_from(k).ok()?)?);
                    let t_ns = k * scenario.step_ns;
                    Some(Row {
                        t_ns,
                        master: m.telemetry(),
                        slave: sl.telemetry(),
                        target: *tg,
                        delay_m2s_s: scenario.delay_m2s.profile.at_ns(t_ns),
                        delay_s2m_s: scenario.delay_s2m.profile.at_ns(t_ns),
                    })
                })
                .collect();
            let errors = ErrorSummary::of(rows.iter().map(|r| (r.exm(), r.exs())));
            common::sim::JointRun { rows, errors }
        })
        .collect();
    // The loop's figures are the side's, in every joint's row alike.
    let first = |rows: Vec<SideRow>| -> Vec<SideRow> { rows.into_iter().filter(|r| r.joint == 0).collect() };
    let (mrows, srows) = (first(all_m), first(all_s));
    let delay = serde_json::json!({
        "m2s": delay_errors(&dir.join("slave"), &scenario.delay_m2s, direct)?,
        "s2m": delay_errors(&dir.join("master"), &scenario.delay_s2m, direct)?,
    });
    let (mmeta, smeta) = (mmeta.as_ref(), smeta.as_ref());
    let loop_timing = serde_json::json!({ "master": loop_timing(&mrows, mmeta), "slave": loop_timing(&srows, smeta) });
    let emulator: Option<EmulatorSummary> =
        if direct { None } else { read_if_there(&dir.join("emulator").join("emulator.json")) };
    let side_clock = |m: Option<&Meta>| serde_json::json!({ "offset_s": m.map(|m| m.clock_offset_s), "err_s": m.map(|m| m.clock_offset_err_s), "exchanges": m.map(|m| m.clock_exchanges) });
    let mut clock = serde_json::json!({ "master": side_clock(mmeta), "slave": side_clock(smeta) });
    if let Some(em) = &emulator {
        clock["emulator"] = serde_json::to_value(em.clock.get(run))?;
    }
    let health = crate::health::assess(scenario, opts, endings, mmeta, smeta, emulator.is_some() || direct);
    Ok(NetRun { run: SchemeRun { scheme, joints }, delay, loop_timing, emulator, clock, health })
}

/// `teleop run`: runs every scheme of the scenario over the network in turn, compares
/// each with its simulation, and writes the joined outputs and `summary.json`; a
/// degraded run is the exit status's [`Failure::Degraded`].
pub fn run(args: &RunArgs) -> Result<(), Failure> {
    let scenario = validate(args)?;
    let out = args.out.clone().unwrap_or_else(|| default_out(&format!("{}-net", scenario.name)));
    let mut runs = Vec::new();
    let mut summary = serde_json::Map::new();
    let mut degraded = Vec::new();
    let reference = simulate(&scenario, &scenario.schemes);
    let mut options = args.options();
    options.live = crate::live::LiveView::start(&args.live, &scenario)?;
    for (&scheme, sim_run) in scenario.schemes.iter().zip(&reference.runs) {
        tracing::info!(
            "networked run: {} scheme, {} s{}",
            scheme.name(),
            scenario.duration_s,
            if args.direct { ", direct" } else { "" }
        );
        let dir = out.join(scheme.name());
        let net = run_scheme(&args.scenario.scenario, &scenario, scheme, &dir, &options)?;
        let entry = summary_entry(&net, sim_run)?;
        for line in &net.health.reasons {
            degraded.push(format!("{}: {line}", scheme.name()));
        }
        summary.insert(scheme.name().into(), entry);
        runs.push(net.run);
    }
    // Every joint's target at the recorded steps (all of them unless --trace-every).
    let targets = (0..scenario.joint_count())
        .map(|j| {
            if args.trace_every > 1 {
                runs.first().map(|r| r.joints[j].rows.iter().map(|row| row.target).collect()).unwrap_or_default()
            } else {
                simulate_target(&scenario, j)
            }
        })
        .collect();
    let sim = Simulation { targets, runs };
    let rows = crate::sim::trace_rows(&sim);
    let (title, convention) = (format!("{} (networked)", scenario.name), scenario.delay_m2s.convention);
    crate::sim::write_outputs(&out, &sim, &rows, &title, convention, args.scenario.trace)?;
    let summary_path = out.join("summary.json");
    std::fs::write(&summary_path, serde_json::to_string_pretty(&summary).map_err(anyhow::Error::from)? + "\n")
        .with_context(|| format!("cannot write {}", summary_path.display()))?;
    if args.scenario.trace.mcap() {
        write_joined_mcap(&out, &scenario, &args.scenario.scenario, &sim, rows)?;
    }
    print_tables(&scenario, &summary);
    tracing::info!("wrote {}", out.display());
    if degraded.is_empty() {
        return Ok(());
    }
    for line in &degraded {
        tracing::error!("degraded run: {line}");
    }
    Err(Failure::Degraded(anyhow!("the run was degraded: {} (summary.json, `health`)", degraded.join("; "))))
}

/// Loads the scenario with the command line's schemes and checks that the three
/// binaries are there and that every `--external` side's plant is external; every
/// error is an input error.
fn validate(args: &RunArgs) -> Result<Scenario, Failure> {
    let mut scenario = args.scenario.load()?;
    if let Some(s) = &args.scheme {
        scenario.schemes = s.0.clone();
    }
    for bin in ["master", "slave", "channel-emulator"] {
        sibling(bin).map_err(Failure::Input)?;
    }
    for side in &args.external {
        let plant = scenario.plant(if side == "master" { Role::Master } else { Role::Slave });
        if !plant.external() {
            return Err(Failure::Input(anyhow!(
                "--external {side}: the scenario's [{side}.plant] kind is \"{}\", not \"external\" or \"ros2\"",
                plant.kind.name()
            )));
        }
    }
    Ok(scenario)
}

/// A scheme's entry of summary.json: the networked run's errors, delay, loop timing,
/// clock and health, its simulation's errors, the ratio of the two (fidelity) and the
/// emulator's report.
fn summary_entry(net: &NetRun, sim_run: &SchemeRun) -> Result<serde_json::Value, Failure> {
    let mut entry = common::output::summary_json(&net.run);
    entry["delay"] = net.delay.clone();
    entry["loop"] = net.loop_timing.clone();
    entry["clock"] = net.clock.clone();
    entry["simulation"] = common::output::summary_json(sim_run);
    let (e, s) = (net.run.side_errors(), sim_run.side_errors());
    entry["fidelity"] = serde_json::json!({
        "rms_exm": e.rms_exm / s.rms_exm, "max_exm": e.max_exm / s.max_exm,
        "rms_exs": e.rms_exs / s.rms_exs, "max_exs": e.max_exs / s.max_exs,
    });
    if let Some(em) = &net.emulator {
        entry["emulator"] = serde_json::to_value(em).map_err(anyhow::Error::from)?;
    }
    entry["health"] = net.health.report.clone();
    Ok(entry)
}

/// DIR/trace.mcap: the joined trace (`rows`, joint 1's, and every joint of `sim` on the
/// JointState topics), and each side's own record from its CSV files
/// (whole across a rejoin, which splits the side's trace.mcap files).
fn write_joined_mcap(
    out: &Path,
    scenario: &Scenario,
    scenario_path: &Path,
    sim: &common::sim::Simulation,
    rows: Vec<common::output::TraceRow>,
) -> anyhow::Result<()> {
    let schemes: Vec<String> = scenario.schemes.iter().map(|s| s.name().to_string()).collect();
    let sides = crate::export::side_records(out, &schemes)?;
    let mut extras = crate::export::Extras::default();
    extras.attachments.extend(crate::export::attachment(scenario_path, "application/toml"));
    extras.attachments.extend(crate::export::attachment(&out.join("summary.json"), "application/json"));
    extras.run = crate::sim::run_metadata(scenario, "run");
    extras.releases = crate::export::emulator_releases(out, &schemes)?;
    extras.joint_names = crate::export::JointNames::of(scenario);
    let t0 = Instant::now();
    let mut joints = vec![rows];
    joints.extend((1..scenario.joint_count()).map(|j| crate::sim::joint_trace_rows(sim, j)));
    crate::export::write_trace(&out.join("trace.mcap"), &joints, &sides, &extras)?;
    crate::sim::log_written(&out.join("trace.mcap"), t0.elapsed());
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
    println!();
    for (name, e) in summary {
        let safe = |role: &str| f(&e["health"]["safe_mode"][role]["total_s"]);
        let ok = if e["health"]["degraded"] == true { "DEGRADED" } else { "ok" };
        println!("{name}: {ok}; safe mode master {:.3} s, slave {:.3} s", safe("master"), safe("slave"));
        for line in e["health"]["reasons"].as_array().into_iter().flatten() {
            println!("  {}", line.as_str().unwrap_or_default());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn trace_rows_are_counted_as_they_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("trace.csv");
        let mut rows = TraceRows::new(path.clone());
        assert_eq!(rows.count(), 0, "no file yet");
        let mut f = std::fs::File::create(&path).unwrap();
        write!(f, "t_s,x\n0,1\n0.001,1").unwrap();
        assert_eq!(rows.count(), 1, "the header and one complete row");
        write!(f, ".5\n0.002,2\n0.003,3\n").unwrap();
        assert_eq!(rows.count(), 4, "the partial row completed, two more");
        assert_eq!(rows.count(), 4, "nothing new");
    }
}
