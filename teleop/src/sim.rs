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
    write_outputs(&out, &sim, &scenario.name, scenario.delay_m2s.convention)?;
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

/// Writes trace.csv, summary.json and figure.svg into `out`.
pub fn write_outputs(
    out: &Path,
    sim: &Simulation,
    title: &str,
    convention: common::delay::DelayConvention,
) -> anyhow::Result<()> {
    let trace_path = out.join("trace.csv");
    let file = std::fs::File::create(&trace_path).with_context(|| format!("cannot create {}", trace_path.display()))?;
    let cannot = || format!("cannot write {}", trace_path.display());
    let mut w = RecordWriter::new(file).with_context(cannot)?;
    for run in &sim.runs {
        for row in &run.rows {
            w.write(&TraceRow::new(run.scheme.name(), row)).with_context(cannot)?;
        }
    }
    w.finish().with_context(cannot)?;

    let mut summary = serde_json::Map::new();
    for run in &sim.runs {
        summary.insert(run.scheme.name().to_string(), summary_json(run));
    }
    let summary_path = out.join("summary.json");
    std::fs::write(&summary_path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", summary_path.display()))?;

    crate::figure::write_simulation(&out.join("figure.svg"), sim, title, convention)?;
    Ok(())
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
