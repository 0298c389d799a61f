//! 1. Simulation: simulated seconds per wall second of the nominal scenario (every
//!    scheme and the target), `teleop sim` end to end with its files against that, the
//!    cost of one 1 ms step of each scheme against a step of the delay-free target loop
//!    measured in the same run, and a 50 x 50 sweep in simulations per second.

use super::{median_time, Report};
use crate::grid::Axis;
use crate::sweep::execute;
use crate::Failure;
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate, simulate_target, ErrorSummary};
use runtime::mcap::TraceFormat;
use std::hint::black_box;
use std::path::{Path, PathBuf};

/// Measures and reports section 1; `nominal` is the paper's nominal scenario file.
pub(super) fn measure(report: &mut Report, nominal: &Path, out: &Path) -> Result<(), Failure> {
    let loops = Loops::measure();
    let files = EndToEnd::measure(nominal, out)?;
    let numpy = numpy_baseline(out, 3);
    let grid = vec![
        Axis::numeric("delay.*.mean_s", (0..50).map(|i| 0.3 + 0.4 * i as f64 / 49.0).collect()),
        Axis::numeric("delay.*.amplitude_s", (0..50).map(|i| 0.25 * i as f64 / 49.0).collect()),
    ];
    let swept = execute(nominal, grid, Scheme::all(), None, None, crate::shard::Shard::WHOLE, true)?;
    report.say("1. simulation (median of 15; the paper's 20 s nominal scenario at 1 ms)".into());
    report.say(format!(
        "  every scheme + target:          {:>9.2} ms  = {:>7.0} simulated s per wall s",
        loops.all * 1e3,
        20.0 / loops.all
    ));
    report.say(format!(
        "  baseline, the target loop alone: {:>8.2} ms  (whole run = {:.1} x target)",
        loops.target * 1e3,
        loops.all / loops.target
    ));
    for (format, t) in &files.all {
        report.say(format!(
            "  teleop sim --scheme all --trace {:<4}  {:>8.2} ms  = {:.2} x the simulation alone (outputs written)",
            format.name(),
            t * 1e3,
            t / loops.all
        ));
    }
    let numpy_json = say_numpy(report, &numpy, &loops, &files);
    let us = |x: f64| x * 1e6;
    for (name, t) in [("proposed:     ", loops.proposed), ("no prediction:", loops.no_prediction)] {
        report.say(format!(
            "  one step, {name}         {:>8.3} us  = {:.2} x a step of the target loop ({:.3} us)",
            us(t / loops.steps),
            t / loops.target,
            us(loops.step_target())
        ));
    }
    report.say(format!(
        "  sweep 50 x 50 of delay mean x amplitude, {} schemes a point: {} points ({} invalid), {:.1} s on {} threads = {:.0} simulations per s",
        Scheme::all().len(), swept.results.len(), swept.invalid(), swept.elapsed_s, swept.threads, swept.simulations_per_s()
    ));
    report.insert("simulation", serde_json::json!({
        "all_schemes_20s_s": loops.all, "target_20s_s": loops.target, "simulated_s_per_wall_s": 20.0 / loops.all,
        "step_proposed_s": loops.proposed / loops.steps, "step_no_prediction_s": loops.no_prediction / loops.steps, "step_target_s": loops.step_target(),
        "numpy_baseline": numpy_json, "proposed_end_to_end_csv_s": files.proposed_csv, "proposed_end_to_end_both_s": files.proposed_both,
        "sim_end_to_end_s": files.all.iter().map(|(f, t)| (f.name().to_string(), serde_json::json!(t))).collect::<serde_json::Map<_, _>>(),
        "sweep_points": swept.results.len(), "sweep_s": swept.elapsed_s, "sweep_simulations_per_s": swept.simulations_per_s(),
    }));
    Ok(())
}

/// The simulation loops on the paper's scenario, without files: medians of 15, in
/// seconds per run.
struct Loops {
    /// Every scheme and the target.
    all: f64,
    /// The delay-free target loop alone.
    target: f64,
    /// The proposed scheme alone (its errors against the target included).
    proposed: f64,
    /// The proposed scheme's errors, to compare with the NumPy baseline's.
    proposed_errors: ErrorSummary,
    no_prediction: f64,
    /// Steps in one run.
    steps: f64,
}

impl Loops {
    /// Times the loops in a fixed order: every scheme, the target, proposed, no prediction.
    fn measure() -> Self {
        let paper = Scenario::paper();
        let steps = (paper.steps() + 1) as f64;
        let all = median_time(15, || drop(black_box(simulate(&paper, &Scheme::all()))));
        let target_time = median_time(15, || drop(black_box(simulate_target(&paper, 0))));
        let target = simulate_target(&paper, 0);
        let proposed = median_time(15, || {
            black_box(crate::sweep::scheme_errors(&paper, Scheme::PROPOSED, std::slice::from_ref(&target), None));
        });
        let proposed_errors =
            crate::sweep::scheme_errors(&paper, Scheme::PROPOSED, std::slice::from_ref(&target), None)[0];
        let no_prediction = median_time(15, || {
            black_box(crate::sweep::scheme_errors(&paper, Scheme::NO_PREDICTION, std::slice::from_ref(&target), None));
        });
        Self { all, target: target_time, proposed, proposed_errors, no_prediction, steps }
    }

    /// One step of the target loop.
    fn step_target(&self) -> f64 {
        self.target / self.steps
    }
}

/// `teleop sim` end to end: the same simulation with every output file written, in
/// seconds (medians of 7).
struct EndToEnd {
    /// Every scheme, for each trace format.
    all: Vec<(TraceFormat, f64)>,
    /// The proposed scheme alone, CSV traces.
    proposed_csv: f64,
    /// The proposed scheme alone, CSV and MCAP traces.
    proposed_both: f64,
}

impl EndToEnd {
    /// Times `teleop sim` on `nominal`, writing into `out`/sim.
    fn measure(nominal: &Path, out: &Path) -> Result<Self, Failure> {
        let mut all = crate::load_scenario(nominal)?;
        all.schemes = Scheme::all();
        let proposed = common::scenario::Scenario { schemes: vec![Scheme::PROPOSED], ..all.clone() };
        let dir = out.join("sim");
        let mut end_to_end = Vec::new();
        for format in [TraceFormat::Both, TraceFormat::Csv, TraceFormat::Mcap] {
            end_to_end.push((format, sim_end_to_end(&all, nominal, format, &dir)?));
        }
        let proposed_csv = sim_end_to_end(&proposed, nominal, TraceFormat::Csv, &dir)?;
        let proposed_both = sim_end_to_end(&proposed, nominal, TraceFormat::Both, &dir)?;
        Ok(Self { all: end_to_end, proposed_csv, proposed_both })
    }
}

/// Says how the NumPy baseline compares (or why it was not measured) and returns its
/// part of the JSON report (`null` without it).
fn say_numpy(
    report: &mut Report,
    numpy: &Result<NumpyRun, NumpyError>,
    loops: &Loops,
    files: &EndToEnd,
) -> serde_json::Value {
    match numpy {
        Ok(n) => {
            let ours = &loops.proposed_errors;
            let agree = (n.rms_exm / ours.rms_exm - 1.0).abs().max((n.rms_exs / ours.rms_exs - 1.0).abs());
            report.say(format!(
                "  baseline, NumPy (bench/numpy_sim.py: proposed + target, no files): {:.0} ms, its rms errors within {agree:.0e} of ours",
                n.seconds * 1e3
            ));
            for (what, t) in [
                ("teleop sim --scheme proposed --trace csv ", files.proposed_csv),
                ("teleop sim --scheme proposed --trace both", files.proposed_both),
                ("the proposed scheme's simulation alone    ", loops.proposed + loops.target),
            ] {
                report.say(format!("  {what} {:>8.2} ms  = {:>5.0} x faster than NumPy", t * 1e3, n.seconds / t));
            }
            serde_json::json!({ "seconds": n.seconds, "rms_exm": n.rms_exm, "rms_exs": n.rms_exs, "relative_disagreement": agree })
        }
        Err(why) => {
            report.say(format!("  baseline, NumPy: not measured ({why})"));
            serde_json::Value::Null
        }
    }
}

/// The median of 7 of [`crate::sim::simulate_and_write`] (`teleop sim` without printing).
fn sim_end_to_end(s: &Scenario, source: &Path, format: TraceFormat, dir: &Path) -> Result<f64, Failure> {
    let mut failed = None;
    let t = median_time(7, || {
        if let Err(e) = crate::sim::simulate_and_write(s, source, format, dir) {
            failed = Some(e);
        }
    });
    failed.map_or(Ok(t), |e| Err(Failure::Run(e)))
}

/// `bench/numpy_sim.py`, built in.
const NUMPY_SIM: &str = include_str!("../../../bench/numpy_sim.py");

/// What `bench/numpy_sim.py` printed.
#[derive(Debug, serde::Deserialize)]
struct NumpyRun {
    seconds: f64,
    rms_exm: f64,
    rms_exs: f64,
}

/// Why the NumPy baseline could not run.
#[derive(Debug, thiserror::Error)]
enum NumpyError {
    #[error("cannot write {}: {error}", .path.display())]
    Write { path: PathBuf, error: std::io::Error },
    /// No `python3` could be started.
    #[error("python3: {0}")]
    Start(std::io::Error),
    /// The script failed; `last_line` is the last line of what it wrote on stderr.
    #[error("python3 {}: {last_line}", .script.display())]
    Failed { script: PathBuf, last_line: String },
    #[error("its output: {0}")]
    Output(serde_json::Error),
    #[error("no run")]
    NoRun,
}

/// The fastest of `runs` runs of the NumPy baseline (written into `out`), or why it
/// could not run (no `python3`, or no NumPy).
fn numpy_baseline(out: &Path, runs: usize) -> Result<NumpyRun, NumpyError> {
    let script = out.join("numpy_sim.py");
    std::fs::write(&script, NUMPY_SIM).map_err(|error| NumpyError::Write { path: script.clone(), error })?;
    let mut done = Vec::new();
    for _ in 0..runs {
        let o = std::process::Command::new("python3").arg(&script).output().map_err(NumpyError::Start)?;
        if !o.status.success() {
            let err = String::from_utf8_lossy(&o.stderr);
            let last_line = err.lines().last().unwrap_or("failed").to_string();
            return Err(NumpyError::Failed { script, last_line });
        }
        let run: NumpyRun = serde_json::from_slice(&o.stdout).map_err(NumpyError::Output)?;
        done.push(run);
    }
    done.into_iter().min_by(|a, b| a.seconds.total_cmp(&b.seconds)).ok_or(NumpyError::NoRun)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The baseline does the same work: its RMS errors are ours to rounding. Needs
    /// `python3` with NumPy (`.ci/run` installs it); skips with the reason otherwise,
    /// and fails instead under `CI=true`.
    #[test]
    fn the_numpy_baseline_simulates_what_we_simulate() {
        let dir = tempfile::tempdir().unwrap();
        let numpy = match numpy_baseline(dir.path(), 1) {
            Ok(n) => n,
            Err(why) => {
                assert!(
                    std::env::var("CI").as_deref() != Ok("true"),
                    "CI=true but the NumPy baseline cannot run: {why}"
                );
                eprintln!("skipped: the NumPy baseline cannot run: {why}");
                return;
            }
        };
        let paper = Scenario::paper();
        let ours = crate::sweep::scheme_errors(&paper, Scheme::PROPOSED, &[simulate_target(&paper, 0)], None)[0];
        for (theirs, ours) in [(numpy.rms_exm, ours.rms_exm), (numpy.rms_exs, ours.rms_exs)] {
            assert!((theirs / ours - 1.0).abs() < 1e-9, "NumPy {theirs} against ours {ours}");
        }
    }
}
