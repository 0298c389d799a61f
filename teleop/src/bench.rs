//! `teleop bench`: everything that decides whether this runtime is fast and steady,
//! measured in one invocation on this machine, each figure next to a baseline measured
//! in the same invocation, one module per measurement:
//! 1. [`simulation`]: simulated seconds per wall second of the nominal scenario (both
//!    schemes and the target), the cost of one 1 ms step against a step of the target
//!    loop, and a 50 x 50 sweep in simulations per second;
//! 2. [`real_time`]: loop lateness and overruns of master and slave at 1 kHz and 5 kHz
//!    with the emulator on the same machine, against plain sleep loops; CPU per process;
//! 3. [`transport`]: measured minus injected delay through the emulator at zero injected
//!    delay, against a raw Zenoh publisher/subscriber pair between two processes;
//! 4. [`emulator`]: release error against offered sample rate, and ten master/slave
//!    pairs at 1 kHz through one emulator;
//! 5. [`live`]: loop lateness without and with `teleop run --live` and a client;
//! 6. [`router`]: pairs at 1 kHz through one real Zenoh router, until the lateness or
//!    the delay doubles against one pair, and the cost of the router's hop;
//! 7. [`recording`]: the side's MCAP writer uncompressed, lz4 and zstd, its cost per
//!    step, and the loop lateness uncompressed and with zstd
//!    (`--only live`, `--only router` or `--only recording` runs that section alone,
//!    `--only simulation` the first).
//!
//! The scenarios are built in (the paper's nominal file is embedded, the zero-delay one
//! written out), so the bench runs from any folder.

mod emulator;
mod live;
mod real_time;
mod recording;
mod router;
mod simulation;
mod transport;

pub use transport::{raw_sink, RawSinkArgs};

use crate::run::sibling;
use crate::Failure;
use anyhow::anyhow;
use runtime::stats::{percentile, sorted_finite};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `scenarios/paper-nominal.toml`, built in.
const NOMINAL: &str = include_str!("../../scenarios/paper-nominal.toml");

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Seconds of each real-time measurement.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Output folder for the runs and bench.json.
    #[arg(long, default_value = "runs/bench")]
    pub out: PathBuf,
    /// Only some sections: `simulation` (1), `network` (2 to 4: real time, transport,
    /// emulator capacity), `live` (5), `router` (6) or `recording` (7).
    #[arg(long, value_enum)]
    pub only: Option<Section>,
    /// The Zenoh router for section 6 (default: `zenohd` on PATH; without one the
    /// section is skipped, saying so).
    #[arg(long, value_name = "PATH")]
    pub zenohd: Option<PathBuf>,
}

/// A section [`BenchArgs::only`] can run alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Section {
    Simulation,
    Network,
    Live,
    Router,
    Recording,
}

/// `[p50, p99, max]` of the finite values; NaN for none.
fn stats(v: Vec<f64>) -> [f64; 3] {
    let v = sorted_finite(v);
    [percentile(&v, 0.5), percentile(&v, 0.99), v.last().copied().unwrap_or(f64::NAN)]
}

/// Each side's lateness p50 and p99, the median over the runs `runs` of each kind (the
/// boolean field `kind` of each run, with its `master_lateness_s` and `slave_lateness_s`
/// as [`stats`] gives them), said as `without` against `with` and their ratio (none when
/// both are under a microsecond: that is the clock's resolution, not a cost); returned by
/// name (`master_p50`, ...) as `{without_s, with_s, ratio}`.
fn lateness_ratios(
    report: &mut Report,
    runs: &[serde_json::Value],
    kind: &str,
    (without, with): (&str, &str),
) -> serde_json::Map<String, serde_json::Value> {
    let median = |on: bool, side: &str, q: usize| -> f64 {
        let v: Vec<f64> = runs.iter().filter(|r| r[kind] == on).filter_map(|r| r[side][q].as_f64()).collect();
        percentile(&sorted_finite(v), 0.5)
    };
    let mut ratios = serde_json::Map::new();
    for (side, q, name) in [
        ("master_lateness_s", 0, "master p50"),
        ("master_lateness_s", 1, "master p99"),
        ("slave_lateness_s", 0, "slave p50"),
        ("slave_lateness_s", 1, "slave p99"),
    ] {
        let (off, on) = (median(false, side, q), median(true, side, q));
        let ratio = (off.max(on) >= 1e-6).then_some(on / off);
        let said = ratio.map_or("no ratio, both under 1 us".into(), |r| format!("ratio {r:.2}"));
        report.say(format!("  {name}: {:.1} us {without}, {:.1} us {with}: {said}", off * 1e6, on * 1e6));
        ratios.insert(name.replace(' ', "_"), serde_json::json!({ "without_s": off, "with_s": on, "ratio": ratio }));
    }
    ratios
}

/// The median wall time of `reps` calls of `f`, s.
fn median_time(reps: usize, mut f: impl FnMut()) -> f64 {
    let t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    percentile(&sorted_finite(t), 0.5)
}

fn zenoh_config(listen: Option<&str>, connect: &[String]) -> anyhow::Result<zenoh::Config> {
    let args = runtime::net::ZenohArgs {
        listen: listen.map(String::from).into_iter().collect(),
        connect: connect.to_vec(),
        ..Default::default()
    };
    args.config()
}

/// bench.txt's lines (printed as they come) and bench.json's sections.
#[derive(Debug, Default)]
struct Report {
    lines: Vec<String>,
    json: serde_json::Map<String, serde_json::Value>,
}

impl Report {
    #[allow(clippy::print_stdout)]
    fn say(&mut self, line: String) {
        println!("{line}");
        self.lines.push(line);
    }

    fn insert(&mut self, section: &str, value: serde_json::Value) {
        self.json.insert(section.into(), value);
    }
}

fn zero_delay_scenario(dir: &Path) -> anyhow::Result<PathBuf> {
    let p = dir.join("zero-delay.toml");
    std::fs::write(&p, "# The paper's scenario with no injected delay: transport overhead only.\n[delay]\nm2s = { kind = \"constant\", delay_s = 0.0 }\ns2m = { kind = \"constant\", delay_s = 0.0 }\n")?;
    Ok(p)
}

/// `scenarios/paper-nominal.toml` as a file of `dir`, for the sweep and the sides.
fn nominal_scenario(dir: &Path) -> anyhow::Result<PathBuf> {
    let p = dir.join("paper-nominal.toml");
    std::fs::write(&p, NOMINAL)?;
    Ok(p)
}

pub fn run(args: &BenchArgs) -> Result<(), Failure> {
    if !(args.seconds.is_finite() && args.seconds >= 1.0) {
        return Err(Failure::Input(anyhow!("--seconds: at least 1, got {}", args.seconds)));
    }
    for bin in ["master", "slave", "channel-emulator"] {
        sibling(bin).map_err(Failure::Input)?;
    }
    std::fs::create_dir_all(&args.out).map_err(anyhow::Error::from)?;
    let out = &args.out;
    let (nominal, zero) = (nominal_scenario(out)?, zero_delay_scenario(out)?);
    let mut report = Report::default();
    report.say(format!(
        "teleop bench on this machine ({} cores)",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    ));
    report.say(String::new());
    match args.only {
        Some(Section::Live) => {
            live::measure(&mut report, args, &zero)?;
            return write(out, &report);
        }
        Some(Section::Recording) => {
            recording::measure(&mut report, args, &zero)?;
            return write(out, &report);
        }
        Some(Section::Simulation) => {
            simulation::measure(&mut report, &nominal, out)?;
            return write(out, &report);
        }
        Some(Section::Network) => {
            network(&mut report, args, &zero, &nominal)?;
            return write(out, &report);
        }
        Some(Section::Router) => {
            router::measure(&mut report, args, &zero)?;
            return write(out, &report);
        }
        None => {}
    }
    tracing::info!("1/4 simulation");
    simulation::measure(&mut report, &nominal, out)?;
    report.say(String::new());
    network(&mut report, args, &zero, &nominal)?;
    report.say(String::new());
    live::measure(&mut report, args, &zero)?;
    report.say(String::new());
    tracing::info!("router");
    router::measure(&mut report, args, &zero)?;
    report.say(String::new());
    tracing::info!("recording");
    recording::measure(&mut report, args, &zero)?;
    write(out, &report)
}

/// Sections 2 to 4.
fn network(report: &mut Report, args: &BenchArgs, zero: &Path, nominal: &Path) -> Result<(), Failure> {
    let transport = real_time::measure(report, args, zero)?;
    tracing::info!("3/4 transport");
    report.say(String::new());
    transport::measure(report, args, transport)?;
    tracing::info!("4/4 emulator capacity");
    report.say(String::new());
    emulator::measure(report, args, zero, nominal)
}

/// bench.json and bench.txt.
fn write(out: &Path, report: &Report) -> Result<(), Failure> {
    let json = serde_json::to_string_pretty(&report.json).map_err(anyhow::Error::from)?;
    std::fs::write(out.join("bench.json"), json + "\n").map_err(anyhow::Error::from)?;
    std::fs::write(out.join("bench.txt"), report.lines.join("\n") + "\n").map_err(anyhow::Error::from)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_scenarios_load_from_any_folder() {
        let dir = tempfile::tempdir().unwrap();
        let nominal = crate::load_scenario(&nominal_scenario(dir.path()).unwrap()).map_err(|_| "nominal").unwrap();
        let paper = common::scenario::Scenario::paper();
        assert_eq!((nominal.name.as_str(), nominal.steps()), ("paper-nominal", paper.steps()));
        assert_eq!(nominal.delay_m2s.release_ns(0), paper.delay_m2s.release_ns(0));
        let zero = crate::load_scenario(&zero_delay_scenario(dir.path()).unwrap()).map_err(|_| "zero").unwrap();
        assert_eq!((zero.delay_m2s.release_ns(1_000), zero.delay_s2m.release_ns(1_000)), (1_000, 1_000));
    }

    #[test]
    fn stats_are_p50_p99_max_of_the_finite_values() {
        let v: Vec<f64> = (1..=200).rev().map(f64::from).chain([f64::NAN, f64::INFINITY]).collect();
        // 200 values: p50 has rank round(99.5) = 100 (the value 101), p99 round(197.01) = 197.
        assert_eq!(stats(v), [101.0, 198.0, 200.0]);
        assert!(stats(vec![f64::NAN]).iter().all(|x| x.is_nan()));
    }
}
