//! `teleop sim`: the deterministic simulation of a scenario.

use crate::{default_out, Failure, SchemeArg};
use anyhow::{anyhow, Context};
use common::output::{summary_json, Record, TraceRow};
use common::sim::{simulate_scheme_in_chunks, simulate_targets, Row, SchemeRun, Simulation};
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub scenario: runtime::scenario_args::ScenarioArgs,
    /// Which schemes to run (default: the scenario's `scheme`).
    #[arg(long)]
    pub scheme: Option<SchemeArg>,
    /// Output folder (default: runs/<scenario name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Rows of one scheme (by its index) handed to the trace writers.
/// A scheme's (by its index) rows of one joint (by its index).
type Chunk = (usize, usize, Arc<[Row]>);

/// How many rows the simulation hands the writers at a time: 2 s of a 1 ms run.
const CHUNK_ROWS: usize = 2000;

/// `teleop sim`: [`simulate_and_write`], then the error table.
pub fn run(args: &SimArgs) -> Result<(), Failure> {
    let mut scenario = args.scenario.load()?;
    if let Some(s) = &args.scheme {
        scenario.schemes = s.0.clone();
    }
    let out = args.out.clone().unwrap_or_else(|| default_out(&scenario.name));
    let format = args.scenario.trace;
    let started = Instant::now();
    let (sim, compute) = simulate_and_write(&scenario, &args.scenario.scenario, format, &out)?;
    for name in [format.csv().then_some("trace.csv"), format.mcap().then_some("trace.mcap")].into_iter().flatten() {
        let bytes = std::fs::metadata(out.join(name)).map_or(0, |m| m.len());
        tracing::info!("{}: {bytes} bytes", out.join(name).display());
    }
    print_table(&scenario, &sim);
    tracing::info!(
        "simulated {} s in {:.1} ms of compute ({} schemes + target, step {} ms); wrote {} in {:.1} ms in all",
        scenario.duration_s,
        compute.as_secs_f64() * 1e3,
        sim.runs.len(),
        scenario.step_ns as f64 * 1e-6,
        out.display(),
        started.elapsed().as_secs_f64() * 1e3,
    );
    Ok(())
}

/// `teleop sim`'s work without its printing: simulates `scenario` (loaded from
/// `source`) scheme after scheme while other threads write each scheme's trace.csv
/// and trace.mcap rows (as `format` says) as soon as it is done, then writes
/// summary.json and figure.svg into `out`. Returns the simulation and the time the
/// simulation alone took.
pub fn simulate_and_write(
    scenario: &common::scenario::Scenario,
    source: &Path,
    format: runtime::mcap::TraceFormat,
    out: &Path,
) -> anyhow::Result<(Simulation, Duration)> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let started = Instant::now();
    let targets = simulate_targets(scenario);
    let names: Vec<&str> = scenario.schemes.iter().map(|s| s.name()).collect();
    let mut runs = Vec::new();
    let compute = std::thread::scope(|scope| -> anyhow::Result<Duration> {
        let mut senders = Vec::new();
        let mut writers = Vec::new();
        let names = &names;
        if format.csv() {
            let (tx, rx) = mpsc::channel::<Chunk>();
            senders.push(tx);
            let paths: Vec<PathBuf> = (0..scenario.joint_count()).map(|j| out.join(trace_file(j))).collect();
            writers.push(scope.spawn(move || -> anyhow::Result<()> {
                let mut w: Vec<CsvTrace> = paths.iter().map(|p| CsvTrace::create(p)).collect::<Result<_, _>>()?;
                for (i, j, rows) in rx {
                    w[j].rows(names[i], &rows)?;
                }
                Ok(())
            }));
        }
        if format.mcap() {
            let (tx, rx) = mpsc::channel::<Chunk>();
            senders.push(tx);
            let (path, summary) = (out.join("trace.mcap"), out.join("summary.json"));
            let (joint_names, joint_count) = (crate::export::JointNames::of(scenario), scenario.joint_count());
            writers.push(scope.spawn(move || -> anyhow::Result<()> {
                let mut f = crate::export::TraceMcap::create(&path, joint_names)?;
                let mut row = TraceRow::default();
                // The chunks of every joint of the same steps, joint 0's first.
                let mut steps: Vec<Arc<[Row]>> = Vec::with_capacity(joint_count);
                for (i, j, rows) in rx {
                    if j == 0 {
                        for r in rows.iter() {
                            row.set(names[i], r);
                            f.row(&row)?;
                        }
                    }
                    steps.push(rows);
                    if steps.len() == joint_count {
                        write_joints(&mut f, names[i], &steps)?;
                        steps.clear();
                    }
                }
                // The channel closes once summary.json is written.
                let mut extras = crate::export::Extras::default();
                extras.attachments.extend(crate::export::attachment(source, "application/toml"));
                extras.attachments.extend(crate::export::attachment(&summary, "application/json"));
                extras.run = run_metadata(scenario, "sim");
                f.finish(&[], &extras).map(drop)
            }));
        }
        for (i, &scheme) in scenario.schemes.iter().enumerate() {
            runs.push(simulate_scheme_in_chunks(scenario, scheme, &targets, CHUNK_ROWS, |j, rows| {
                let rows: Arc<[Row]> = rows.into();
                for tx in &senders {
                    // A writer that stopped has its error to tell at the join.
                    let _ = tx.send((i, j, rows.clone()));
                }
            }));
        }
        let compute = started.elapsed();
        let done: Vec<&SchemeRun> = runs.iter().collect();
        write_summary(out, &done)?;
        drop(senders);
        let figure = out.join("figure.svg");
        crate::figure::write_runs(&figure, &targets, &done, &scenario.name, scenario.delay_m2s.convention)?;
        for w in writers {
            w.join().map_err(|_| anyhow!("a trace writer panicked"))??;
        }
        Ok(compute)
    })?;
    let sim = Simulation { targets, runs };
    Ok((sim, compute))
}

/// The steps of `chunks` (one a joint, of the same steps) on the JointState topics of `scheme`.
fn write_joints(f: &mut crate::export::TraceMcap, scheme: &str, chunks: &[Arc<[Row]>]) -> anyhow::Result<()> {
    use runtime::mcap::JointValue;
    let joint = |p: &common::node::Telemetry| JointValue { position: p.x, velocity: p.v, effort: p.force };
    for (k, first) in chunks[0].iter().enumerate() {
        // The log time of the step's trace row: its `t_s` back to ns.
        let log_time_ns = (first.t_ns as f64 * 1e-9 * 1e9).round() as i64;
        f.joints(scheme, log_time_ns, chunks.iter().map(|rows| (joint(&rows[k].master), joint(&rows[k].slave))))?;
    }
    Ok(())
}

/// trace.csv being written, row by row.
struct CsvTrace {
    path: PathBuf,
    file: std::fs::File,
    /// The two halves' lines, kept from chunk to chunk (fresh megabytes each time were
    /// page faults).
    halves: [Vec<u8>; 2],
}

impl CsvTrace {
    /// Creates the file with its header.
    fn create(path: &Path) -> anyhow::Result<Self> {
        let file = std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut w = Self { path: path.to_path_buf(), file, halves: Default::default() };
        w.write(TraceRow::header_line().as_bytes())?;
        Ok(w)
    }

    fn write(&mut self, bytes: &[u8]) -> anyhow::Result<()> {
        write_to(&mut self.file, &self.path, bytes)
    }

    /// The rows of `scheme`, formatted half on this thread and half on another.
    fn rows(&mut self, scheme: &str, rows: &[Row]) -> anyhow::Result<()> {
        let lines = |rows: &[Row], out: &mut Vec<u8>| {
            out.clear();
            let mut row = TraceRow::default();
            for r in rows {
                row.set(scheme, r);
                row.append_line(out);
            }
        };
        let (first, second) = rows.split_at(rows.len() / 2);
        let [a, b] = &mut self.halves;
        let done = std::thread::scope(|s| {
            let other = s.spawn(|| lines(first, a));
            lines(second, b);
            other.join()
        });
        done.map_err(|_| anyhow!("a trace formatter panicked"))?;
        let Self { path, file, halves } = self;
        halves.iter().try_for_each(|h| write_to(file, path, h))
    }

    /// Rows already made.
    fn trace_rows(&mut self, rows: &[TraceRow]) -> anyhow::Result<()> {
        let mut out = Vec::with_capacity(rows.len() * 700);
        rows.iter().for_each(|r| r.append_line(&mut out));
        self.write(&out)
    }
}

/// Writes `bytes` to `file`, the error naming `path`.
fn write_to(file: &mut std::fs::File, path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    use std::io::Write;
    file.write_all(bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// summary.json: each run's errors and energy.
fn write_summary(out: &Path, runs: &[&SchemeRun]) -> anyhow::Result<()> {
    let mut summary = serde_json::Map::new();
    for run in runs {
        summary.insert(run.scheme.name().to_string(), summary_json(run));
    }
    let summary_path = out.join("summary.json");
    std::fs::write(&summary_path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", summary_path.display()))
}

/// The trace file of joint `j` (from 0): `trace.csv` for the first, `trace-<k>.csv`
/// for joint `k` (from 2) of a scenario of several joints.
pub fn trace_file(j: usize) -> String {
    match j {
        0 => "trace.csv".to_string(),
        _ => format!("trace-{}.csv", j + 1),
    }
}

/// The first joint's trace rows of a simulation, scheme after scheme.
pub fn trace_rows(sim: &Simulation) -> Vec<TraceRow> {
    sim.runs.iter().flat_map(|run| run.rows().iter().map(|row| TraceRow::new(run.scheme.name(), row))).collect()
}

/// Joint `j`'s (from 0) trace rows of a simulation, scheme after scheme.
pub fn joint_trace_rows(sim: &Simulation, j: usize) -> Vec<TraceRow> {
    sim.runs.iter().flat_map(|run| run.joints[j].rows.iter().map(|row| TraceRow::new(run.scheme.name(), row))).collect()
}

/// The `run` metadata record of a trace.mcap: what was run, by which command.
pub fn run_metadata(
    scenario: &common::scenario::Scenario,
    command: &str,
) -> std::collections::BTreeMap<String, String> {
    let schemes: Vec<&str> = scenario.schemes.iter().map(|s| s.name()).collect();
    [
        ("command", command.to_string()),
        ("scenario", scenario.name.clone()),
        ("schemes", schemes.join(",")),
        ("duration_s", scenario.duration_s.to_string()),
        ("step_ns", scenario.step_ns.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// Logs a trace file's size and the time it took to write.
pub fn log_written(path: &Path, took: Duration) {
    let bytes = std::fs::metadata(path).map_or(0, |m| m.len());
    tracing::info!("{}: {bytes} bytes, written in {:.1} ms", path.display(), took.as_secs_f64() * 1e3);
}

/// Writes trace.csv (with `format` csv or both: then returns the time that took),
/// summary.json and figure.svg into `out`.
pub fn write_outputs(
    out: &Path,
    sim: &Simulation,
    rows: &[TraceRow],
    title: &str,
    convention: common::delay::DelayConvention,
    format: runtime::mcap::TraceFormat,
) -> anyhow::Result<Option<Duration>> {
    let mut took = None;
    if format.csv() {
        let t0 = Instant::now();
        CsvTrace::create(&out.join("trace.csv"))?.trace_rows(rows)?;
        took = Some(t0.elapsed());
        let joints = sim.runs.first().map_or(1, |r| r.joints.len());
        for j in 1..joints {
            CsvTrace::create(&out.join(trace_file(j)))?.trace_rows(&joint_trace_rows(sim, j))?;
        }
    }
    write_summary(out, &sim.runs.iter().collect::<Vec<_>>())?;
    crate::figure::write_simulation(&out.join("figure.svg"), sim, title, convention)?;
    Ok(took)
}

#[allow(clippy::print_stdout)]
fn print_table(scenario: &common::scenario::Scenario, sim: &Simulation) {
    println!("{} ({} s, step {} ms)", scenario.name, scenario.duration_s, scenario.step_ns as f64 * 1e-6);
    let several = scenario.joint_count() > 1;
    let joint = if several { "joint" } else { "" };
    println!("{:<15} {:>5} {:>10} {:>10} {:>10} {:>10}", "scheme", joint, "rms exm", "max exm", "rms exs", "max exs");
    let line = |name: &str, joint: &str, e: &common::sim::ErrorSummary| {
        println!(
            "{:<15} {:>5} {:>10.5} {:>10.5} {:>10.5} {:>10.5}",
            name, joint, e.rms_exm, e.max_exm, e.rms_exs, e.max_exs
        );
    };
    for run in &sim.runs {
        if !several {
            line(run.scheme.name(), "", run.errors());
            continue;
        }
        for (j, joint) in run.joints.iter().enumerate() {
            line(run.scheme.name(), &(j + 1).to_string(), &joint.errors);
        }
        let all: Vec<_> = run.joints.iter().map(|j| j.errors).collect();
        line(run.scheme.name(), "all", &common::sim::ErrorSummary::whole(&all));
    }
}
