//! `teleop compare`: every scheme under every channel condition, side by side. Each
//! condition turns the scenario file into a cell scenario ([`condition`]), written to
//! `DIR/cells/<condition>.toml` so that `teleop sim` (or `teleop run`) of that file gives
//! the same cell again; each scheme runs in it in the simulator, or networked with
//! `--networked`. Writes compare.csv ([`common::output::CompareRow`], the whole side),
//! compare.md (the table it prints) and compare.svg ([`figure`], the whole side); with
//! several joints also compare-joints.csv ([`common::output::CompareJointRow`]), and the
//! table has a row per joint before each cell's whole side.

pub mod bode;
pub mod condition;
mod contact;
mod figure;
pub mod suite;
mod table;

use crate::{default_out, Failure};
use anyhow::{anyhow, Context};
use common::output::{
    CompareCell, CompareJointRow, CompareRow, ContactTraceRow, ImpedanceKind, Record, RecordWriter, TransparencyRow,
};
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::sim::{simulate_scheme, simulate_targets, SchemeRun};
use condition::Condition;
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
}

/// One experiment under one condition: its scenario's table, loaded, and where it was
/// written.
struct Cell {
    /// `<condition>` for the file's own experiment, else `<experiment>-<condition>`.
    name: String,
    experiment: Experiment,
    condition: Condition,
    scenario: Scenario,
    path: PathBuf,
}

/// The cell scenarios of every experiment under every condition, written into
/// `out/cells` (`<condition>.toml` for the file's own experiment, else
/// `<experiment>-<condition>.toml`).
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
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut cells = Vec::new();
    for experiment in experiments {
        let with =
            experiment.apply(&table).map_err(|e| Failure::Input(anyhow!("experiment `{}`: {e}", experiment.name)))?;
        for condition in conditions {
            let name = match experiment.name.as_str() {
                "scenario" => condition.name.clone(),
                e => format!("{e}-{}", condition.name),
            };
            let t = condition.apply(&with, folder).map_err(|e| Failure::Input(anyhow!("cell `{name}`: {e}")))?;
            let text = toml::to_string(&t).map_err(|e| Failure::Input(anyhow!("cell `{name}`: {e}")))?;
            let path = dir.join(format!("{name}.toml"));
            std::fs::write(&path, &text).with_context(|| format!("cannot write {}", path.display()))?;
            let scenario = Scenario::from_toml(&text, &path.display().to_string(), folder, &base.name)
                .map_err(|e| Failure::Input(anyhow!("cell `{name}`: {e}")))?;
            cells.push(Cell { name, experiment: experiment.clone(), condition: condition.clone(), scenario, path });
        }
    }
    Ok(cells)
}

/// One scheme under one condition: the whole side's metrics and each joint's.
#[derive(Debug, Clone)]
struct Compared {
    side: CompareRow,
    /// In joint order; one joint's is the whole side's.
    joints: Vec<CompareRow>,
    /// The contact traces of the suite's wall experiment under the nominal condition
    /// (empty in any other cell).
    contact: Vec<ContactTraceRow>,
    /// Joint 1's impedance estimates of the suite's chirp experiment under the nominal
    /// condition (empty in any other cell).
    transparency: Vec<TransparencyRow>,
}

impl Compared {
    /// The metrics of `run` in `cell`.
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
        let contact = match cell.experiment.contact_figure && cell.condition.name == "nominal" {
            true => {
                ContactTraceRow::of(&cell.experiment.name, &cell.condition.name, run.scheme.name(), &run.joints[0], 2)
            }
            false => Vec::new(),
        };
        let mut side = CompareRow::of_side(&at, run);
        let mut joints: Vec<CompareRow> = (0..run.joints.len()).map(|j| CompareRow::of_joint(&at, run, j)).collect();
        let mut transparency = Vec::new();
        if cell.experiment.chirp {
            for (j, row) in joints.iter_mut().enumerate() {
                let felt = suite::transparency(&run.joints[j], s.step_ns);
                match &felt {
                    Ok((t, _, _)) => {
                        (row.transparency_db, row.transparency_deg) = (t.rms_magnitude_db, t.rms_phase_deg)
                    }
                    Err(e) => {
                        tracing::warn!("{} in {}, joint {}: no transparency: {e}", run.scheme.name(), cell.name, j + 1)
                    }
                }
                if let (Ok((_, zt, ze)), 0, "nominal") = (&felt, j, cell.condition.name.as_str()) {
                    let (e, c, scheme) = (&cell.experiment.name, &cell.condition.name, run.scheme.name());
                    transparency.extend(TransparencyRow::of(e, c, scheme, ImpedanceKind::Zt, zt));
                    transparency.extend(TransparencyRow::of(e, c, scheme, ImpedanceKind::Ze, ze));
                }
            }
            // The whole side: the joint farthest from transparent.
            let worst = |f: fn(&CompareRow) -> f64| {
                joints.iter().map(f).fold(f64::NAN, |a, b| if b.abs() > a.abs() || a.is_nan() { b } else { a })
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

pub fn run(args: &CompareArgs) -> Result<(), Failure> {
    let base = args.scenario.load()?;
    let schemes = args.schemes.clone().unwrap_or_else(Scheme::all);
    if schemes.is_empty() {
        return Err(Failure::Input(anyhow!("--schemes: name at least one scheme")));
    }
    let (experiments, conditions) = match args.suite {
        Some(suite::Suite::Field) => (Experiment::field(), suite::DURATION_S),
        None => (vec![Experiment::scenario()], base.duration_s),
    };
    let conditions = match &args.conditions {
        Some(path) => Condition::load(path).map_err(Failure::Input)?,
        None if args.suite.is_some() => Condition::field(conditions),
        None => Condition::defaults(conditions),
    };
    if args.networked {
        for bin in ["master", "slave", "channel-emulator"] {
            crate::launch::sibling(bin).map_err(Failure::Input)?;
        }
    }
    let out = args.out.clone().unwrap_or_else(|| default_out(&format!("{}-compare", base.name)));
    let cells = cells(args, &base, &experiments, &conditions, &out)?;
    let rows: Vec<Compared> = if args.networked {
        let mut rows = Vec::new();
        for cell in &cells {
            rows.extend(network_cell(cell, &schemes, &out).map_err(Failure::Run)?);
        }
        rows
    } else {
        // One thread per condition: cells are independent and deterministic.
        std::thread::scope(|scope| {
            let handles: Vec<_> = cells.iter().map(|c| scope.spawn(|| simulate_cell(c, &schemes))).collect();
            handles.into_iter().flat_map(|h| h.join().expect("a simulation does not panic")).collect()
        })
    };
    let several = base.joint_count() > 1;
    let title = match base.joint_count() {
        1 => base.name.clone(),
        j => format!("{} (whole side of {j} joints)", base.name),
    };
    let suite = args.suite.is_some();
    write(&out, &rows, several, suite, &title).map_err(Failure::Run)?;
    print_table(&rows, several, suite);
    tracing::info!("compared {} schemes under {} conditions; wrote {}", schemes.len(), cells.len(), out.display());
    Ok(())
}

/// The table on stdout: what compare.md holds.
#[allow(clippy::print_stdout)]
fn print_table(rows: &[Compared], several: bool, suite: bool) {
    print!("{}", markdown(rows, several, suite));
}

/// compare.md of `rows`.
fn markdown(rows: &[Compared], several: bool, suite: bool) -> String {
    let cells: Vec<table::Rows<'_>> = rows.iter().map(|r| table::Rows { side: &r.side, joints: &r.joints }).collect();
    table::table(&cells, several, suite)
}

/// Writes compare.csv, compare.md and compare.svg into `out`, and with `several` joints
/// compare-joints.csv.
fn write(out: &Path, rows: &[Compared], several: bool, suite: bool, title: &str) -> anyhow::Result<()> {
    let sides: Vec<CompareRow> = rows.iter().map(|r| r.side.clone()).collect();
    write_records(&out.join("compare.csv"), &sides)?;
    if several {
        let joints: Vec<CompareJointRow> = rows
            .iter()
            .flat_map(|r| r.joints.iter().enumerate().map(|(j, row)| CompareJointRow::new(row, j)))
            .collect();
        write_records(&out.join("compare-joints.csv"), &joints)?;
    }
    let md = out.join("compare.md");
    std::fs::write(&md, markdown(rows, several, suite)).with_context(|| format!("cannot write {}", md.display()))?;
    figure::write(&out.join("compare.svg"), &sides, title)?;
    let contact: Vec<ContactTraceRow> = rows.iter().flat_map(|r| r.contact.iter().cloned()).collect();
    if !contact.is_empty() {
        write_records(&out.join("contact.csv"), &contact)?;
        contact::write(&out.join("contact.svg"), &contact, suite::SURFACE_RAD)?;
    }
    let transparency: Vec<TransparencyRow> = rows.iter().flat_map(|r| r.transparency.iter().cloned()).collect();
    if !transparency.is_empty() {
        write_records(&out.join("transparency.csv"), &transparency)?;
        suite::write_bode(&out.join("bode.svg"), &transparency)?;
    }
    Ok(())
}

/// Writes a record file of `rows` at `path`.
fn write_records<R: Record>(path: &Path, rows: &[R]) -> anyhow::Result<()> {
    let cannot = || format!("cannot write {}", path.display());
    let file = std::fs::File::create(path).with_context(cannot)?;
    let mut w = RecordWriter::new(file).with_context(cannot)?;
    for row in rows {
        w.write(row).with_context(cannot)?;
    }
    w.finish().with_context(cannot)?;
    Ok(())
}
