//! `teleop compare`: every scheme under every channel condition, side by side, or with
//! `--suite field` every scheme in every experiment of the field suite ([`suite`]: an
//! environment and an operator) under every condition. Each experiment and condition
//! turn the scenario file into a cell scenario ([`condition`]), written to
//! `DIR/cells/<condition>.toml` (`<experiment>-<condition>.toml` in a suite) so that
//! `teleop sim` (or `teleop run`) of that file gives the same cell again; each scheme runs in it in the simulator, or networked with
//! `--networked`. Writes compare.csv ([`common::output::CompareRow`], the whole side),
//! compare.md (the table it prints) and compare.svg ([`figure`], the whole side); with
//! several joints also compare-joints.csv ([`common::output::CompareJointRow`]), and the
//! table has a row per joint before each cell's whole side; a suite adds contact.csv and
//! contact.svg ([`contact`]), transparency.csv and bode.svg ([`bode`]) ([`output`] writes
//! them all).
//! With `--shard K/N` it runs the cells (a scheme under a condition, in compare.csv's
//! order) whose index `i` has `i mod N == K`, and writes their rows, their cells' files
//! and shard.json for `teleop merge` ([`crate::shard`]).

pub mod bode;
pub mod condition;
mod contact;
mod figure;
mod heatmaps;
pub mod output;
pub mod suite;
mod table;

use crate::shard::{Manifest, Shard, ShardedCommand};
use crate::{default_out, Failure};
use anyhow::{anyhow, Context};
use common::output::{CompareCell, CompareRow, ContactTraceRow, ImpedanceKind, TransparencyRow};
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate_scheme, simulate_targets, SchemeRun};
use condition::Condition;
pub use output::{CompareRun, Compared, Comparison};
use std::path::{Path, PathBuf};
use suite::Experiment;

#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    #[command(flatten)]
    pub scenario: runtime::scenario_args::ScenarioArgs,
    /// The schemes to compare, comma-separated (default: every registered scheme).
    #[arg(long, value_delimiter = ',')]
    pub schemes: Option<Vec<Scheme>>,
    /// A TOML file of `[[condition]]` tables (name, delay_scale, jitter_s, loss,
    /// blackout_s) instead of the default six.
    #[arg(long)]
    pub conditions: Option<PathBuf>,
    /// Run a suite of experiments (environments and operator profiles) under its
    /// conditions instead of the scenario under the default six ("field": free motion,
    /// the paper's friction, a stiff wall, soft tissue, a chirp for transparency).
    #[arg(long, value_enum)]
    pub suite: Option<suite::Suite>,
    /// Run each cell as a real networked run (emulator, slave and master processes)
    /// instead of the simulator.
    #[arg(long)]
    pub networked: bool,
    /// Output folder (default: runs/<scenario name>-compare).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run only shard K of N (K from 0 to N-1): the cells (a scheme under a condition)
    /// whose index i in compare.csv's row order has i mod N = K; write their rows, their
    /// cells' files and shard.json for `teleop merge`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<Shard>,
}

/// One experiment under one condition: its scenario, loaded, and where it is written.
struct Cell {
    /// `<condition>` for the file's own experiment, else `<experiment>-<condition>`.
    name: String,
    experiment: Experiment,
    condition: Condition,
    scenario: Scenario,
    /// The scenario file's text.
    text: String,
    path: PathBuf,
}

impl Cell {
    /// Writes the cell's scenario file.
    fn write(&self) -> anyhow::Result<()> {
        let dir = self.path.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        std::fs::write(&self.path, &self.text).with_context(|| format!("cannot write {}", self.path.display()))
    }
}

/// The cell scenarios of every experiment under every condition, each to be written in
/// `out/cells`.
fn cells(
    args: &CompareArgs,
    base: &Scenario,
    experiments: &[Experiment],
    conditions: &[Condition],
    out: &Path,
) -> Result<Vec<Cell>, Failure> {
    let file = &args.scenario.scenario;
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("cannot read {}", file.display()))
        .map_err(Failure::Input)?;
    let mut table: toml::Table =
        toml::from_str(&text).map_err(|e| Failure::Input(anyhow!("{}: {e}", file.display())))?;
    // The timing as the flags made it, written into every cell.
    table.insert("duration_s".into(), base.duration_s.into());
    table.insert("step_s".into(), (base.step_ns as f64 * 1e-9).into());
    let folder = file.parent().unwrap_or(Path::new("."));
    let dir = out.join("cells");
    let mut cells = Vec::new();
    for experiment in experiments {
        let e = &experiment.name;
        let with = experiment.apply(&table).map_err(|why| Failure::Input(anyhow!("experiment `{e}`: {why}")))?;
        for condition in conditions {
            let name = match e.as_str() {
                "scenario" => condition.name.clone(),
                _ => format!("{e}-{}", condition.name),
            };
            let t = condition.apply(&with, folder).map_err(|why| Failure::Input(anyhow!("cell `{name}`: {why}")))?;
            let text = toml::to_string(&t).map_err(|why| Failure::Input(anyhow!("cell `{name}`: {why}")))?;
            let path = dir.join(format!("{name}.toml"));
            let scenario = Scenario::from_toml(&text, &path.display().to_string(), folder, &base.name)
                .map_err(|why| Failure::Input(anyhow!("cell `{name}`: {why}")))?;
            let (experiment, condition) = (experiment.clone(), condition.clone());
            cells.push(Cell { name, experiment, condition, scenario, text, path });
        }
    }
    Ok(cells)
}

impl Compared {
    /// The metrics of `run` in `cell`; in the suite's chirp experiment its transparency,
    /// and under the nominal condition the data of the contact and Bode figures.
    fn of(cell: &Cell, run: &SchemeRun, networked: bool) -> Self {
        let s = &cell.scenario;
        let limits: Vec<f64> =
            s.limits.master.iter().zip(&s.limits.slave).map(|(m, sl)| m.position_rad.min(sl.position_rad)).collect();
        let surfaces: Vec<Option<f64>> = s.joints.iter().map(|j| j.environment.surface()).collect();
        let at = CompareCell {
            experiment: &cell.experiment.name,
            condition: &cell.condition.name,
            networked,
            limits_rad: &limits,
            surfaces: &surfaces,
            release_s: cell.experiment.release_s,
        };
        let nominal = cell.condition.name == "nominal";
        let (e, c, scheme) = (&cell.experiment.name, &cell.condition.name, run.scheme.name());
        let contact = match cell.experiment.contact_figure && nominal {
            true => ContactTraceRow::of(e, c, scheme, &run.joints[0], 2),
            false => Vec::new(),
        };
        let mut side = CompareRow::of_side(&at, run);
        let mut joints: Vec<CompareRow> = (0..run.joints.len()).map(|j| CompareRow::of_joint(&at, run, j)).collect();
        let mut transparency = Vec::new();
        if cell.experiment.chirp {
            for (j, row) in joints.iter_mut().enumerate() {
                match suite::transparency(&run.joints[j], s.step_ns) {
                    Ok((t, zt, ze)) => {
                        (row.transparency_db, row.transparency_deg) = (t.rms_magnitude_db, t.rms_phase_deg);
                        if j == 0 && nominal {
                            transparency.extend(TransparencyRow::of(e, c, scheme, ImpedanceKind::Zt, &zt));
                            transparency.extend(TransparencyRow::of(e, c, scheme, ImpedanceKind::Ze, &ze));
                        }
                    }
                    Err(why) => tracing::warn!("{scheme} in {}, joint {}: no transparency: {why}", cell.name, j + 1),
                }
            }
            // The whole side: the joint farthest from transparent.
            let worst = |f: fn(&CompareRow) -> f64| {
                joints.iter().map(f).fold(f64::NAN, |a, b| if a.is_nan() || b.abs() > a.abs() { b } else { a })
            };
            (side.transparency_db, side.transparency_deg) =
                (worst(|r| r.transparency_db), worst(|r| r.transparency_deg));
        }
        Self { side, joints, contact, transparency }
    }
}

/// Every scheme of `schemes` in one cell, simulated.
fn simulate_cell(cell: &Cell, schemes: &[Scheme]) -> Vec<Compared> {
    let s = &cell.scenario;
    let target = simulate_targets(s);
    schemes.iter().map(|&scheme| Compared::of(cell, &simulate_scheme(s, scheme, &target), false)).collect()
}

/// Every scheme of `schemes` in one cell, each a networked run in `out/net/<cell>/`.
fn network_cell(cell: &Cell, schemes: &[Scheme], out: &Path) -> anyhow::Result<Vec<Compared>> {
    let s = &cell.scenario;
    // The blackout also as the emulator's scheduled fault, so that the health report
    // excuses the safe mode it causes.
    let window = cell.condition.blackout_s.map(|[a, b]| vec![format!("{a}:{b}")]).unwrap_or_default();
    let opts = crate::launch::Options {
        blackout_m2s: window.clone(),
        blackout_s2m: window,
        trace_every: 1,
        ..crate::launch::Options::default()
    };
    let mut rows = Vec::new();
    for &scheme in schemes {
        let dir = out.join("net").join(&cell.name).join(scheme.name());
        tracing::info!("networked cell: {} in {}", scheme.name(), cell.name);
        let net = crate::run::run_scheme(&cell.path, s, scheme, &dir, &opts)?;
        for line in &net.health.reasons {
            tracing::warn!("{} in {}: {line}", scheme.name(), cell.name);
        }
        rows.push(Compared::of(cell, &net.run, true));
    }
    Ok(rows)
}

/// The schemes of each cell that `shard` holds, cell by cell (cells without one left
/// out): cell `c`'s scheme `s` is item `c * S + s` of S schemes.
fn planned<'a>(cells: &'a [Cell], schemes: &[Scheme], shard: Shard) -> Vec<(&'a Cell, Vec<Scheme>)> {
    let n = schemes.len();
    let held = |c: usize| -> Vec<Scheme> {
        schemes.iter().enumerate().filter(|(s, _)| shard.holds(c * n + s)).map(|(_, &x)| x).collect()
    };
    cells.iter().enumerate().map(|(c, cell)| (cell, held(c))).filter(|(_, s)| !s.is_empty()).collect()
}

/// Runs the schemes of each cell of `plan`, networked (into `out/net`) or simulated;
/// the rows come in the plan's order.
fn run_cells(plan: &[(&Cell, Vec<Scheme>)], networked: bool, out: &Path) -> anyhow::Result<Vec<Compared>> {
    if networked {
        let mut rows = Vec::new();
        for (cell, schemes) in plan {
            rows.extend(network_cell(cell, schemes, out)?);
        }
        return Ok(rows);
    }
    // One thread per condition: cells are independent and deterministic.
    Ok(std::thread::scope(|scope| {
        let handles: Vec<_> = plan.iter().map(|(c, s)| scope.spawn(|| simulate_cell(c, s))).collect();
        handles.into_iter().flat_map(|h| h.join().expect("a simulation does not panic")).collect()
    }))
}

/// `teleop compare`: every planned cell run and the output written, or a shard's rows
/// and manifest.
pub fn run(args: &CompareArgs) -> Result<(), Failure> {
    let base = args.scenario.load()?;
    let schemes = args.schemes.clone().unwrap_or_else(Scheme::all);
    if schemes.is_empty() {
        return Err(Failure::Input(anyhow!("--schemes: name at least one scheme")));
    }
    let (experiments, duration_s) = match args.suite {
        Some(suite::Suite::Field) => (Experiment::field(), suite::DURATION_S),
        None => (vec![Experiment::scenario()], base.duration_s),
    };
    let conditions = match &args.conditions {
        Some(path) => Condition::load(path).map_err(Failure::Input)?,
        None if args.suite.is_some() => Condition::field(duration_s),
        None => Condition::defaults(duration_s),
    };
    if args.networked {
        for bin in ["master", "slave", "channel-emulator"] {
            crate::launch::sibling(bin).map_err(Failure::Input)?;
        }
    }
    let out = args.out.clone().unwrap_or_else(|| default_out(&format!("{}-compare", base.name)));
    let cells = cells(args, &base, &experiments, &conditions, &out)?;
    let total = cells.len() * schemes.len();
    // A shard's manifest, made before the run: of the files as they were read.
    let manifest = match args.shard {
        Some(shard) => {
            let run = describe(args, &base, &schemes, &experiments, &conditions).map_err(Failure::Input)?;
            Some(Manifest::new(ShardedCommand::Compare, shard, total, &run)?)
        }
        None => None,
    };
    let plan = planned(&cells, &schemes, args.shard.unwrap_or(Shard::WHOLE));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    for (cell, _) in &plan {
        cell.write()?;
    }
    let rows = run_cells(&plan, args.networked, &out).map_err(Failure::Run)?;
    let comparison =
        Comparison { name: base.name.clone(), joints: base.joint_count(), suite: args.suite.is_some(), cells: rows };
    match manifest {
        None => comparison.render(&out).map_err(Failure::Run)?,
        Some(manifest) => {
            comparison.write_rows(&out).map_err(Failure::Run)?;
            manifest.write(&out)?;
        }
    }
    print_table(&comparison);
    let (n, e, c) = (comparison.cells.len(), experiments.len(), conditions.len());
    tracing::info!(
        "compared {n} of {total} cells ({} schemes in {e} experiments under {c} conditions); wrote {}",
        schemes.len(),
        out.display()
    );
    Ok(())
}

/// The distinct `names`, in the order they first come.
fn first_seen<'a>(names: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut out: Vec<&str> = Vec::new();
    for name in names {
        if !out.contains(&name) {
            out.push(name);
        }
    }
    out
}

/// The manifest's description of the run.
fn describe(
    args: &CompareArgs,
    base: &Scenario,
    schemes: &[Scheme],
    experiments: &[Experiment],
    conditions: &[Condition],
) -> anyhow::Result<CompareRun> {
    let conditions_crc32 = args.conditions.as_deref().map(crate::shard::crc32).transpose()?;
    Ok(CompareRun {
        scenario: args.scenario.scenario.display().to_string(),
        scenario_crc32: crate::shard::crc32(&args.scenario.scenario)?,
        conditions_file: args.conditions.as_ref().map(|p| p.display().to_string()),
        conditions_crc32,
        name: base.name.clone(),
        joints: base.joint_count(),
        duration_s: base.duration_s,
        step_s: base.step_ns as f64 * 1e-9,
        networked: args.networked,
        schemes: schemes.iter().map(|s| s.name().to_string()).collect(),
        suite: args.suite.is_some(),
        experiments: experiments.iter().map(|e| e.name.clone()).collect(),
        conditions: conditions.iter().map(|c| c.name.clone()).collect(),
    })
}

/// The table on stdout: what compare.md holds (of a shard's cells, for a shard).
#[allow(clippy::print_stdout)]
fn print_table(comparison: &Comparison) {
    print!("{}", comparison.table());
}
