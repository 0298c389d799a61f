//! `teleop sweep`: many simulations over a grid of scenario parameters, in parallel on
//! all cores, with a progress bar; writes `sweep.csv` and `heatmap.svg` (RMS errors of
//! both schemes and their ratio). Errors are the whole side's, and in sweep.csv each
//! joint's too when a point has several joints.
//!
//! A grid axis is `KEY=START:STOP:N` (N evenly spaced values, both ends included) or
//! `KEY=V1,V2,...`, where KEY is the dotted path of any scenario field as written in the
//! TOML file (`master.Km`, `delay.m2s.mean_s`); `delay.*.X` sets X in both directions.
//! A list may name words instead of numbers (`delay.convention=arrival,departure`).
//! The grid's axes and point results are [`crate::grid`]'s, shared with [`crate::heatmap`];
//! [`output`] writes the files. With `--shard K/N` it runs the points whose number `i`
//! (the last axis varying fastest) has `i mod N == K`, and writes their rows and
//! shard.json for `teleop merge` ([`crate::shard`]).

pub mod output;

use crate::grid::{parse_axis, point_at, point_count, set_key, Axis, PointResult, SchemeErrors};
use crate::shard::{Manifest, Shard, ShardedCommand};
use crate::{Failure, SchemeArg};
use anyhow::{anyhow, Context};
use common::error::FieldError;
use common::scenario::{Scenario, ScenarioError, ScenarioSpec};
use common::scheme::Scheme;
use common::sim::{simulate_targets, Arrivals, ErrorAccumulator, ErrorSummary, Simulator};
use common::target::TargetPoint;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// The base scenario file (TOML).
    pub scenario: PathBuf,
    /// A grid axis, KEY=START:STOP:N or KEY=V1,V2,... (repeatable; two for a heat map).
    #[arg(long = "grid", value_name = "KEY=RANGE", required = true)]
    pub grid: Vec<String>,
    /// Which schemes to run (default: both, for the ratio).
    #[arg(long, default_value = "all")]
    pub scheme: SchemeArg,
    /// Simulated duration of each point in seconds (default: the scenario's).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output folder (default: runs/<scenario name>-sweep).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run only shard K of N (K from 0 to N-1): the grid points whose index i in
    /// sweep.csv's row order has i mod N = K; write their rows and shard.json for
    /// `teleop merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<Shard>,
}

/// Why a grid point is not a valid scenario (its text is the point's status).
#[derive(Debug, thiserror::Error)]
enum PointError {
    /// A value of the point could not be set at its key.
    #[error("{0}")]
    Key(anyhow::Error),
    /// The point's table is not of the scenario's shape (the message on one line).
    #[error("{0}")]
    Shape(String),
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("--duration: {}", .0.problem)]
    Duration(FieldError),
}

/// The scenario of one grid point, or why it is invalid.
fn point_scenario(
    base: &toml::Table,
    axes: &[Axis],
    idx: &[usize],
    file: &str,
    dir: &Path,
    duration: Option<f64>,
) -> Result<Scenario, PointError> {
    let mut table = base.clone();
    for (axis, &i) in axes.iter().zip(idx) {
        set_key(&mut table, &axis.key, axis, i).map_err(PointError::Key)?;
    }
    let spec: ScenarioSpec = toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| PointError::Shape(e.message().replace('\n', " ")))?;
    let mut s = Scenario::from_spec(spec, file, dir, "sweep")?;
    if let Some(d) = duration {
        let step = s.step_ns as f64 * 1e-9;
        s.set_timing(d, step).map_err(PointError::Duration)?;
    }
    Ok(s)
}

/// Each joint's errors of one scheme without keeping the rows, against `targets` (each
/// joint's, [`simulate_targets`]); with `arrivals` (of `s`), its channel's arrival times
/// are taken from them ([`Simulator::sharing`]).
pub fn scheme_errors(
    s: &Scenario,
    scheme: Scheme,
    targets: &[Vec<TargetPoint>],
    arrivals: Option<&Arrivals>,
) -> Vec<ErrorSummary> {
    let mut sim = match arrivals {
        Some(a) => Simulator::sharing(s, scheme, a),
        None => Simulator::new(s, scheme),
    };
    let mut joints = vec![ErrorAccumulator::default(); targets.len()];
    let steps = targets.first().map_or(0, Vec::len);
    for k in 0..steps {
        sim.advance();
        let (master, slave) = (sim.master().telemetry(), sim.slave().telemetry());
        for (j, (acc, target)) in joints.iter_mut().zip(targets).enumerate() {
            acc.add(master[j].x - target[k].xm, slave[j].x - target[k].xs);
        }
    }
    joints.iter().map(ErrorAccumulator::summary).collect()
}

/// A finished sweep.
#[derive(Debug)]
pub struct Swept {
    pub axes: Vec<Axis>,
    pub schemes: Vec<Scheme>,
    pub results: Vec<PointResult>,
    pub elapsed_s: f64,
    pub threads: usize,
    pub name: String,
}

impl Swept {
    /// The points whose scenario was invalid.
    pub fn invalid(&self) -> usize {
        self.results.iter().filter(|r| r.errors.is_err()).count()
    }

    /// Simulations (one scheme at one point) per wall second.
    pub fn simulations_per_s(&self) -> f64 {
        (self.results.len() - self.invalid()) as f64 * self.schemes.len() as f64 / self.elapsed_s
    }
}

/// Runs every point of the grid that `shard` holds on `threads` workers.
pub fn execute(
    scenario_path: &Path,
    axes: Vec<Axis>,
    schemes: Vec<Scheme>,
    duration: Option<f64>,
    threads: Option<usize>,
    shard: Shard,
    progress: bool,
) -> Result<Swept, Failure> {
    let text = std::fs::read_to_string(scenario_path)
        .with_context(|| format!("cannot read {}", scenario_path.display()))
        .map_err(Failure::Input)?;
    // The base must be valid on its own: its errors are the user's, not a grid point's.
    let base_scenario = crate::load_scenario(scenario_path)?;
    let base: toml::Table =
        toml::from_str(&text).map_err(|e| Failure::Input(anyhow!("{}: {e}", scenario_path.display())))?;
    let file = scenario_path.display().to_string();
    let dir = scenario_path.parent().unwrap_or(Path::new(".")).to_path_buf();
    check_keys(&base, &axes)?;
    let points: Vec<Vec<usize>> =
        crate::shard::indices(shard, point_count(&axes)).map(|i| point_at(&axes, i)).collect();
    // Only delay keys: the delay-free target is the same at every point.
    let mut timed = base_scenario.clone();
    if let Some(d) = duration {
        let step = timed.step_ns as f64 * 1e-9;
        timed.set_timing(d, step).map_err(|e| Failure::Input(anyhow!("--duration: {}", e.problem)))?;
    }
    let shared_targets = axes.iter().all(|a| a.key.starts_with("delay.")).then(|| simulate_targets(&timed));
    let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let grid = Grid { base: &base, axes: &axes, schemes: &schemes, file: &file, dir: &dir, duration };
    let started = std::time::Instant::now();
    let results = grid.run(&points, shared_targets.as_deref(), threads, progress);
    let elapsed_s = started.elapsed().as_secs_f64();
    Ok(Swept { axes, schemes, results, elapsed_s, threads, name: base_scenario.name })
}

/// Checks that every axis's key names a real field, by setting it on the base scenario;
/// the first that does not is an input error that names it.
fn check_keys(base: &toml::Table, axes: &[Axis]) -> Result<(), Failure> {
    for axis in axes {
        let mut table = base.clone();
        set_key(&mut table, &axis.key, axis, 0).map_err(Failure::Input)?;
        let parsed: Result<ScenarioSpec, _> = toml::Value::Table(table).try_into();
        if let Err(e) = parsed {
            return Err(Failure::Input(anyhow!("--grid {}: {}", axis.key, e.message().replace('\n', " "))));
        }
    }
    Ok(())
}

/// What every grid point is built from: the base scenario's table, the axes, the
/// schemes to run at each point, and where the scenario file is.
struct Grid<'a> {
    base: &'a toml::Table,
    axes: &'a [Axis],
    schemes: &'a [Scheme],
    file: &'a str,
    dir: &'a Path,
    duration: Option<f64>,
}

impl Grid<'_> {
    /// Runs `points` on `threads` workers (each takes the next point), with a progress
    /// bar if `progress`; the results come back sorted by point. With `shared_targets`
    /// (each joint's), every point compares with them instead of simulating its own.
    fn run(
        &self,
        points: &[Vec<usize>],
        shared_targets: Option<&[Vec<TargetPoint>]>,
        threads: usize,
        progress: bool,
    ) -> Vec<PointResult> {
        let Grid { base, axes, schemes, file, dir, duration } = *self;
        let total = points.len();
        let bar = if progress { indicatif::ProgressBar::new(total as u64) } else { indicatif::ProgressBar::hidden() };
        bar.set_style(
            indicatif::ProgressStyle::with_template("sweep [{bar:40}] {pos}/{len} points, {per_sec}, eta {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let next = AtomicUsize::new(0);
        let results: Mutex<Vec<PointResult>> = Mutex::new(Vec::with_capacity(total));
        std::thread::scope(|scope| {
            for _ in 0..threads {
                scope.spawn(|| loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= total {
                        break;
                    }
                    let idx = points[i].clone();
                    let errors =
                        point_scenario(base, axes, &idx, file, dir, duration).map_err(|e| e.to_string()).map(|s| {
                            let own;
                            let targets = match shared_targets {
                                Some(t) => t,
                                None => {
                                    own = simulate_targets(&s);
                                    &own
                                }
                            };
                            // The schemes of a point share its channel's arrival times.
                            let arrivals = Arrivals::of(&s);
                            let errors = |scheme| SchemeErrors::of(scheme_errors(&s, scheme, targets, Some(&arrivals)));
                            schemes.iter().map(|&scheme| errors(scheme)).collect()
                        });
                    results.lock().unwrap_or_else(|e| e.into_inner()).push(PointResult { idx, errors });
                    bar.inc(1);
                });
            }
        });
        bar.finish_and_clear();
        let mut results = results.into_inner().unwrap_or_else(|e| e.into_inner());
        results.sort_by(|a, b| a.idx.cmp(&b.idx));
        results
    }
}

/// `teleop sweep`: runs the grid and writes sweep.csv and heatmap.svg, or a shard's
/// sweep.csv and manifest.
#[allow(clippy::print_stdout)]
pub fn run(args: &SweepArgs) -> Result<(), Failure> {
    let axes: Vec<Axis> =
        args.grid.iter().map(|g| parse_axis(g)).collect::<anyhow::Result<_>>().map_err(Failure::Input)?;
    let schemes = args.scheme.0.clone();
    // A shard's manifest, made before the run: of the file as it was read.
    let manifest = match args.shard {
        Some(shard) => {
            let run = output::SweepRun {
                scenario: args.scenario.display().to_string(),
                scenario_crc32: crate::shard::crc32(&args.scenario).map_err(Failure::Input)?,
                grid: args.grid.clone(),
                schemes: schemes.iter().map(|s| s.name().to_string()).collect(),
                duration_s: args.duration,
            };
            Some(Manifest::new(ShardedCommand::Sweep, shard, point_count(&axes), &run)?)
        }
        None => None,
    };
    let shard = args.shard.unwrap_or(Shard::WHOLE);
    let swept = execute(&args.scenario, axes, schemes, args.duration, args.threads, shard, true)?;
    let out = args.out.clone().unwrap_or_else(|| crate::default_out(&format!("{}-sweep", swept.name)));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let written = match manifest {
        None => {
            output::render(&out, &swept.axes, &swept.schemes, &swept.results)?;
            ["sweep.csv", "heatmap.svg"]
        }
        Some(manifest) => {
            output::write_rows(&out, &swept.axes, &swept.schemes, &swept.results)?;
            manifest.write(&out)?;
            ["sweep.csv", crate::shard::MANIFEST]
        }
    };
    println!(
        "swept {} points ({} invalid) x {} schemes in {:.2} s on {} threads: {:.1} simulations per second",
        swept.results.len(),
        swept.invalid(),
        swept.schemes.len(),
        swept.elapsed_s,
        swept.threads,
        swept.simulations_per_s()
    );
    println!("wrote {} and {}", out.join(written[0]).display(), out.join(written[1]).display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every point's errors, with the target shared (delay keys only) or not, are those of
    /// the single simulation of that point's scenario, bit for bit.
    #[test]
    fn a_sweep_point_is_its_single_simulation() {
        let nominal = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-nominal.toml");
        let schemes = vec![Scheme::PROPOSED, Scheme::TDPA];
        let grids = [
            vec![
                Axis::numeric("delay.*.mean_s", vec![0.3, 0.5]),
                Axis::numeric("delay.m2s.amplitude_s", vec![0.0, 0.2]),
            ],
            vec![Axis::numeric("delay.*.mean_s", vec![0.3]), Axis::numeric("slave.Ks", vec![4.0, 6.0])],
        ];
        for axes in grids {
            let swept =
                execute(&nominal, axes.clone(), schemes.clone(), Some(2.0), Some(2), Shard::WHOLE, false).unwrap();
            assert_eq!(swept.results.len(), axes.iter().map(|a| a.values.len()).product::<usize>());
            let base: toml::Table = toml::from_str(&std::fs::read_to_string(&nominal).unwrap()).unwrap();
            let dir = nominal.parent().unwrap();
            for point in &swept.results {
                let s = point_scenario(&base, &axes, &point.idx, "nominal", dir, Some(2.0)).unwrap();
                let single: Vec<ErrorSummary> =
                    common::sim::simulate(&s, &schemes).runs.iter().map(|r| *r.errors()).collect();
                let swept: Vec<ErrorSummary> = point.errors.as_ref().unwrap().iter().map(|e| e.side).collect();
                assert_eq!(swept, single, "{:?}", point.idx);
            }
        }
    }

    /// A sweep of three decoupled joints, the second joint's stiffness on the grid: at
    /// every point each joint's errors and the whole side's are those of the single
    /// simulation of the point, bit for bit; the first and third joints (the file's
    /// joint 1 and an identical copy) do not move with the second's stiffness and are
    /// equal; the second is the first where its stiffness is the first's, and differs
    /// where it does not.
    #[test]
    fn a_sweep_of_several_joints_is_each_joint_of_its_single_simulation() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("three.toml");
        std::fs::write(&file, "joints = 3\n[joint.2]\nmaster = { Km = 2.5 }\n").unwrap();
        let schemes = vec![Scheme::PROPOSED, Scheme::WAVE];
        let axes = vec![Axis::numeric("joint.2.master.Km", vec![2.0, 3.0])];
        let swept = execute(&file, axes.clone(), schemes.clone(), Some(1.0), Some(2), Shard::WHOLE, false).unwrap();
        let base: toml::Table = toml::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        let errs = |i: usize| swept.results[i].errors.as_ref().unwrap().clone();
        for (i, point) in swept.results.iter().enumerate() {
            let s = point_scenario(&base, &axes, &point.idx, "three", dir.path(), Some(1.0)).unwrap();
            let sim = common::sim::simulate(&s, &schemes);
            for (e, run) in errs(i).iter().zip(&sim.runs) {
                assert_eq!(e.joints, run.joints.iter().map(|j| j.errors).collect::<Vec<_>>(), "{:?}", point.idx);
                assert_eq!(e.side, run.side_errors(), "{:?}", point.idx);
                assert_eq!(e.joints[0], e.joints[2], "joint 3 is a copy of joint 1");
            }
        }
        for k in 0..schemes.len() {
            // The file's (the paper's) Km is 2: at Km = 2 the second joint is the first.
            let (at2, at3) = (&errs(0)[k], &errs(1)[k]);
            assert_eq!((at2.joints[1], at3.joints[0]), (at2.joints[0], at2.joints[0]));
            assert_ne!(at3.joints[1], at3.joints[0]);
            assert_ne!(at3.side, at2.side);
        }
    }
}
