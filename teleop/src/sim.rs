//! `teleop sim`: the deterministic simulation of a scenario.

use crate::{default_out, Failure, SchemeArg};
use anyhow::Context;
use common::output::{summary_json, RecordWriter, TraceRow};
use common::sim::{simulate, Simulation};
use std::path::{Path, PathBuf};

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

pub fn run(args: &SimArgs) -> Result<(), Failure> {
    let mut scenario = args.scenario.load()?;
    if let Some(s) = &args.scheme {
        scenario.schemes = s.0.clone();
    }
    let started = std::time::Instant::now();
    let sim = simulate(&scenario, &scenario.schemes);
    let compute = started.elapsed();
    let out = args.out.clone().unwrap_or_else(|| default_out(&scenario.name));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let format = args.scenario.trace;
    let rows = trace_rows(&sim);
    let timings = write_outputs(&out, &sim, &rows, &scenario.name, scenario.delay_m2s.convention, format)?;
    if format.mcap() {
        let mut extras = crate::export::Extras::default();
        extras.attachments.extend(crate::export::attachment(&args.scenario.scenario, "application/toml"));
        extras.attachments.extend(crate::export::attachment(&out.join("summary.json"), "application/json"));
        extras.run = run_metadata(&scenario, "sim");
        let t0 = std::time::Instant::now();
        crate::export::write_trace(&out.join("trace.mcap"), &rows, &[], &extras)?;
        log_written(&out.join("trace.mcap"), t0.elapsed());
    }
    if let Some(csv) = timings {
        log_written(&out.join("trace.csv"), csv);
    }
    print_table(&scenario, &sim);
    tracing::info!(
        "simulated {} s in {:.1} ms of compute ({} schemes + target, step {} ms); wrote {}",
        scenario.duration_s,
        compute.as_secs_f64() * 1e3,
        sim.runs.len(),
        scenario.step_ns as f64 * 1e-6,
        out.display()
    );
    Ok(())
}

/// The trace rows of a simulation, scheme after scheme.
pub fn trace_rows(sim: &Simulation) -> Vec<TraceRow> {
    sim.runs.iter().flat_map(|run| run.rows.iter().map(|row| TraceRow::new(run.scheme.name(), row))).collect()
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
pub fn log_written(path: &Path, took: std::time::Duration) {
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
) -> anyhow::Result<Option<std::time::Duration>> {
    let mut took = None;
    if format.csv() {
        let t0 = std::time::Instant::now();
        let trace_path = out.join("trace.csv");
        let file =
            std::fs::File::create(&trace_path).with_context(|| format!("cannot create {}", trace_path.display()))?;
        let cannot = || format!("cannot write {}", trace_path.display());
        let mut w = RecordWriter::new(std::io::BufWriter::new(file)).with_context(cannot)?;
        for row in rows {
            w.write(row).with_context(cannot)?;
        }
        w.finish().with_context(cannot)?.into_inner().map_err(|e| e.into_error()).with_context(cannot)?.sync_all()?;
        took = Some(t0.elapsed());
    }

    let mut summary = serde_json::Map::new();
    for run in &sim.runs {
        summary.insert(run.scheme.name().to_string(), summary_json(run));
    }
    let summary_path = out.join("summary.json");
    std::fs::write(&summary_path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", summary_path.display()))?;

    crate::figure::write_simulation(&out.join("figure.svg"), sim, title, convention)?;
    Ok(took)
}

#[allow(clippy::print_stdout)]
fn print_table(scenario: &common::scenario::Scenario, sim: &Simulation) {
    println!("{} ({} s, step {} ms)", scenario.name, scenario.duration_s, scenario.step_ns as f64 * 1e-6);
    println!("{:<15} {:>10} {:>10} {:>10} {:>10}", "scheme", "rms exm", "max exm", "rms exs", "max exs");
    for run in &sim.runs {
        let e = &run.errors;
        println!(
            "{:<15} {:>10.5} {:>10.5} {:>10.5} {:>10.5}",
            run.scheme.name(),
            e.rms_exm,
            e.max_exm,
            e.rms_exs,
            e.max_exs
        );
    }
}
