//! `teleop compare`: every scheme under every channel condition, side by side. Each
//! condition turns the scenario file into a cell scenario ([`condition`]), written to
//! `DIR/cells/<condition>.toml` so that `teleop sim` (or `teleop run`) of that file gives
//! the same cell again; each scheme runs in it in the simulator, or networked with
//! `--networked`. Writes compare.csv ([`common::output::CompareRow`], the whole side),
//! compare.md (the table it prints) and compare.svg ([`figure`], the whole side); with
//! several joints also compare-joints.csv ([`common::output::CompareJointRow`]), and the
//! table has a row per joint before each cell's whole side ([`output`] writes them all).
//! With `--shard K/N` it runs the cells (a scheme under a condition, in compare.csv's
//! order) whose index `i` has `i mod N == K`, and writes their rows, their cells' files
//! and shard.json for `teleop merge` ([`crate::shard`]).

pub mod condition;
mod figure;
pub mod output;

use crate::shard::{Manifest, Shard, ShardedCommand};
use crate::{default_out, Failure};
use anyhow::{anyhow, Context};
use common::output::CompareRow;
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate_scheme, simulate_targets, SchemeRun};
use condition::Condition;
pub use output::{CompareRun, Compared, Comparison};
use std::path::{Path, PathBuf};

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

/// One condition's cell scenario: its table, loaded, and where it is written.
struct Cell {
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

/// The cell scenarios of every condition, each to be written in `out/cells`.
fn cells(args: &CompareArgs, base: &Scenario, conditions: Vec<Condition>, out: &Path) -> Result<Vec<Cell>, Failure> {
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
    for condition in conditions {
        let name = &condition.name;
        let t = condition.apply(&table, folder).map_err(|e| Failure::Input(anyhow!("condition `{name}`: {e}")))?;
        let text = toml::to_string(&t).map_err(|e| Failure::Input(anyhow!("condition `{name}`: {e}")))?;
        let path = dir.join(format!("{name}.toml"));
        let scenario = Scenario::from_toml(&text, &path.display().to_string(), folder, &base.name)
            .map_err(|e| Failure::Input(anyhow!("condition `{name}`: {e}")))?;
        cells.push(Cell { condition, scenario, text, path });
    }
    Ok(cells)
}

impl Compared {
    /// The metrics of `run` in `cell`.
    fn of(cell: &Cell, run: &SchemeRun, networked: bool) -> Self {
        let (s, name) = (&cell.scenario, &cell.condition.name);
        let limits: Vec<f64> =
            s.limits.master.iter().zip(&s.limits.slave).map(|(m, sl)| m.position_rad.min(sl.position_rad)).collect();
        Self {
            side: CompareRow::of_side(name, run, &limits, networked),
            joints: (0..run.joints.len()).map(|j| CompareRow::of_joint(name, run, j, limits[j], networked)).collect(),
        }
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
        let dir = out.join("net").join(&cell.condition.name).join(scheme.name());
        tracing::info!("networked cell: {} under {}", scheme.name(), cell.condition.name);
        let net = crate::run::run_scheme(&cell.path, s, scheme, &dir, &opts)?;
        for line in &net.health.reasons {
            tracing::warn!("{} under {}: {line}", scheme.name(), cell.condition.name);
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
    let conditions = match &args.conditions {
        Some(path) => Condition::load(path).map_err(Failure::Input)?,
        None => Condition::defaults(base.duration_s),
    };
    if args.networked {
        for bin in ["master", "slave", "channel-emulator"] {
            crate::launch::sibling(bin).map_err(Failure::Input)?;
        }
    }
    let out = args.out.clone().unwrap_or_else(|| default_out(&format!("{}-compare", base.name)));
    let cells = cells(args, &base, conditions, &out)?;
    let total = cells.len() * schemes.len();
    // A shard's manifest, made before the run: of the files as they were read.
    let manifest = match args.shard {
        Some(shard) => {
            let run = describe(args, &base, &schemes, &cells).map_err(Failure::Input)?;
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
    let comparison = Comparison { name: base.name.clone(), joints: base.joint_count(), cells: rows };
    match manifest {
        None => comparison.render(&out).map_err(Failure::Run)?,
        Some(manifest) => {
            comparison.write_rows(&out).map_err(Failure::Run)?;
            manifest.write(&out)?;
        }
    }
    print_table(&comparison);
    let (n, c) = (comparison.cells.len(), cells.len());
    tracing::info!(
        "compared {n} of {total} cells ({} schemes under {c} conditions); wrote {}",
        schemes.len(),
        out.display()
    );
    Ok(())
}

/// The manifest's description of the run.
fn describe(args: &CompareArgs, base: &Scenario, schemes: &[Scheme], cells: &[Cell]) -> anyhow::Result<CompareRun> {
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
        conditions: cells.iter().map(|c| c.condition.name.clone()).collect(),
    })
}

/// The table on stdout: what compare.md holds (of a shard's cells, for a shard).
#[allow(clippy::print_stdout)]
fn print_table(comparison: &Comparison) {
    print!("{}", comparison.table());
}
