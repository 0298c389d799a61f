//! `teleop replay SIDE_DIR`: re-runs one side of a networked run offline, feeding its
//! node the recorded inbox at the recorded steps, and checks that every recorded trace
//! value comes out identical: the node in the real-time binary is the same code, and
//! deterministic given its inputs. The inbox holds every sample of the run the side
//! received, forged ones included: replay re-runs the plausibility gate on each (with
//! the recorded receive time and clock bound), checks that its verdict is the recorded
//! one, and gives the node the accepted ones and the gate's peer fault, as the process
//! did.
//!
//! A side that crashed and rejoined leaves a trace with a gap: each stretch after a gap
//! is replayed from a rejoined node at rest at its first recorded position, as the
//! restarted process ran it. The last steps before a crash are checked only up to the
//! last inbox row the crash left (the two files are cut at slightly different points).
//!
//! A side recorded as MCAP alone (`--trace mcap`) is read from its pieces (`trace.mcap`,
//! `trace.2.mcap`, ...), whose rows are its CSV rows bit for bit.
//!
//! A side with an external plant took its device's measured states: they are in the
//! inbox too (kind `device`, stamped in run time) and are given to the node at the
//! recorded steps.
//!
//! A trace written with `--trace-every N` has every Nth step: the node is still run at
//! every step from the complete inbox, and only the recorded rows are compared.

use crate::Failure;
use anyhow::{anyhow, Context};
use common::gate::{judge_forces, Gate, Verdict};
use common::node::NodeSetup;
use common::output::{InboxRow, Record, SideRow};
use common::role::Role;
use common::scenario::Scenario;
use common::scheme::Scheme;
use common::side::Side;
use common::Sample;
use runtime::meta::Meta;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// A side's output folder (with meta.json, scenario.toml, and inbox.csv and
    /// trace.csv or, without them, the MCAP pieces trace.mcap, trace.2.mcap, ...).
    pub side_dir: PathBuf,
}

/// Outcome of a replay: how many steps matched, or the first difference.
#[derive(Debug)]
pub struct Replayed {
    pub steps: usize,
    /// Stretches of the trace run by one process (more than one after a rejoin).
    pub stretches: usize,
    /// Steps just before a crash whose inputs the crash cut from the inbox.
    pub unchecked: usize,
    pub mismatch: Option<String>,
    /// The trace's spacing (`--trace-every`).
    pub every: i64,
}

/// Replays `dir` and compares.
pub fn replay(dir: &Path) -> Result<Replayed, Failure> {
    let rec = Recorded::read(dir)?;
    let bounds = rec.stretches();
    let stretches = bounds.len() - 1;
    let mut progress = Progress::default();
    for w in bounds.windows(2) {
        if let Err(mismatch) = replay_stretch(&rec, w[0], w[1], &mut progress) {
            let Progress { checked, unchecked, .. } = progress;
            return Ok(Replayed { steps: checked, stretches, unchecked, mismatch: Some(mismatch), every: rec.every });
        }
    }
    let Progress { checked, unchecked, .. } = progress;
    Ok(Replayed { steps: checked, stretches, unchecked, mismatch: None, every: rec.every })
}

/// A side's recording as replay reads it: its meta.json, its scenario at the recorded
/// step, its trace and inbox, and the step of each trace row.
struct Recorded {
    meta: Meta,
    scenario: Scenario,
    scheme: Scheme,
    role: Role,
    setup: NodeSetup,
    /// Each joint's trace rows, in joint order: the `i`-th of every joint is of one step
    /// (a crash that cut a step's rows short leaves that step out).
    trace: Vec<Vec<SideRow>>,
    inbox: Vec<InboxRow>,
    /// The step of each trace row of a joint.
    steps: Vec<i64>,
    /// The trace's spacing (`--trace-every`), at least 1.
    every: i64,
}

impl Recorded {
    /// Reads meta.json, scenario.toml, trace.csv and inbox.csv (or, without trace.csv,
    /// the MCAP pieces) from `dir`, in that order; every error is an input error that
    /// names the file.
    fn read(dir: &Path) -> Result<Self, Failure> {
        let read = |name: &str| {
            std::fs::read_to_string(dir.join(name))
                .with_context(|| format!("cannot read {}", dir.join(name).display()))
                .map_err(Failure::Input)
        };
        let meta: Meta = runtime::report::read_json(&dir.join("meta.json")).map_err(Failure::Input)?;
        let mut scenario = Scenario::load(&dir.join("scenario.toml")).map_err(|e| Failure::Input(e.into()))?;
        let scheme: Scheme = meta
            .scheme
            .parse()
            .map_err(|e: common::scheme::UnknownScheme| Failure::Input(anyhow!("meta.json: {e}")))?;
        scenario.step_ns = meta.step_ns;
        let role = if meta.role == "master" { Role::Master } else { Role::Slave };
        let (rows, inbox) = if dir.join("trace.csv").exists() {
            let rows = SideRow::read(&read("trace.csv")?).map_err(|e| Failure::Input(anyhow!("trace.csv: {e}")))?;
            let inbox = InboxRow::read(&read("inbox.csv")?).map_err(|e| Failure::Input(anyhow!("inbox.csv: {e}")))?;
            (rows, inbox)
        } else {
            let rec = runtime::mcap::pieces::read_side(dir, role.name()).map_err(Failure::Input)?;
            if rec.pieces.is_empty() {
                return Err(Failure::Input(anyhow!("{}: neither trace.csv nor trace.mcap", dir.display())));
            }
            for (piece, why) in &rec.torn {
                tracing::info!(
                    "{} is torn (its writer died): read up to its last complete chunk ({why})",
                    piece.display()
                );
            }
            (rec.trace, rec.inbox)
        };
        let setup = scenario.side_setup(scheme);
        let mut trace: Vec<Vec<SideRow>> = vec![Vec::new(); setup.joints.len()];
        for r in rows {
            let j = r.joint as usize;
            let Some(joint) = trace.get_mut(j) else {
                let why = format!("a row of joint {} in a side of {} joints", j + 1, setup.joints.len());
                return Err(Failure::Input(anyhow!("trace.csv: {why}")));
            };
            joint.push(r);
        }
        let complete = trace.iter().map(Vec::len).min().unwrap_or(0);
        trace.iter_mut().for_each(|t| t.truncate(complete));
        let steps: Vec<i64> = trace[0].iter().map(|r| r.telemetry().t_ns.div_euclid(meta.step_ns)).collect();
        let every = meta.trace_every.max(1) as i64;
        Ok(Self { meta, scenario, scheme, role, setup, trace, inbox, steps, every })
    }

    /// The bounds of the stretches `[a, b)` of trace rows: a new one after every gap
    /// longer than the trace's spacing (a rejoin; with `--trace-every N` a restart must
    /// take over N steps). Starts with 0 and ends with the number of rows.
    fn stretches(&self) -> Vec<usize> {
        let (steps, every) = (&self.steps, self.every);
        let mut bounds = vec![0];
        bounds.extend((1..steps.len()).filter(|&i| steps[i] - steps[i - 1] > every || steps[i] <= steps[i - 1]));
        bounds.push(steps.len());
        bounds
    }
}

/// How far the replay has gone: the next inbox row to read, the trace rows found
/// identical, and those a crash left without their inputs.
#[derive(Debug, Default)]
struct Progress {
    next: usize,
    checked: usize,
    unchecked: usize,
}

/// Replays the stretch of trace rows `[a, b)` from a fresh node (at rest at its first
/// recorded position after a rejoin) and a fresh gate, running every step and comparing
/// the recorded ones; the first difference is the error.
fn replay_stretch(rec: &Recorded, a: usize, b: usize, progress: &mut Progress) -> Result<(), String> {
    if a == b {
        return Ok(());
    }
    let (steps, role) = (&rec.steps, rec.role);
    let mut node = if steps[a] == 0 {
        Side::new(rec.scheme, role, rec.setup.clone())
    } else {
        let x: Vec<f64> = rec.trace.iter().map(|joint| joint[a].x).collect();
        Side::rejoin(rec.scheme, role, rec.setup.clone(), &x)
    };
    // The same gate as the process's, fresh with it.
    let mut gate = Gate::new(&rec.scenario.limits, role.peer(), rec.setup.horizon_ns);
    // Before a crash, only the steps whose inputs are surely all in the inbox.
    let limit = if b < steps.len() {
        let within = |r: &&InboxRow| (steps[a]..=steps[b - 1]).contains(&r.step);
        rec.inbox.iter().filter(within).map(|r| r.step).max().unwrap_or(0)
    } else {
        i64::MAX
    };
    let mut arrived: Vec<Sample> = Vec::new();
    // Every step of the stretch is run; the recorded ones are compared.
    let mut i = a;
    for k in steps[a]..=steps[b - 1] {
        if k >= limit {
            progress.unchecked += b - i;
            break;
        }
        arrived.clear();
        feed(rec, k, &mut progress.next, &mut gate, &mut node, &mut arrived)?;
        node.set_peer_fault(gate.peer_fault());
        node.step(rec.meta.run_id, k * rec.meta.step_ns, &arrived);
        if k != steps[i] {
            continue;
        }
        for (j, (t, recorded)) in node.telemetry().iter().zip(&rec.trace).enumerate() {
            let got = SideRow::new(t, None, 0, 0, None, None).of_joint(j);
            // A recording from before the energy columns is compared without them.
            let got = if recorded[i].has_energy() { got } else { got.without_energy() }.line();
            let want = recorded[i].node_part().line();
            if got != want {
                return Err(format!("step {k}: recorded {want}, replayed {got}"));
            }
        }
        progress.checked += 1;
        i += 1;
    }
    Ok(())
}

/// Gives the node step `k`'s inbox rows from `*next` on (skipping rows of earlier steps,
/// taken just before a crash): device states as they are, forces and samples through
/// the gate, whose verdict must be the recorded one; accepted samples go to `arrived`.
fn feed(
    rec: &Recorded,
    k: i64,
    next: &mut usize,
    gate: &mut Gate,
    node: &mut Side,
    arrived: &mut Vec<Sample>,
) -> Result<(), String> {
    let inbox = &rec.inbox;
    while *next < inbox.len() && inbox[*next].step < k {
        *next += 1;
    }
    while *next < inbox.len() && inbox[*next].step == k {
        let item = &inbox[*next];
        // A sample of several joints is a row per joint.
        let mut end = *next + 1;
        while end < inbox.len() && inbox[end - 1].continued_by(&inbox[end]) {
            end += 1;
        }
        let rows = &inbox[*next..end];
        *next = end;
        if item.is_plant_state() {
            node.set_plant_state(InboxRow::plant_state(rows));
            continue;
        }
        let verdict = if item.is_force() {
            judge_forces(&rec.scenario.limits, &InboxRow::forces(rows))
        } else {
            gate.judge(&InboxRow::sample(rows, rec.meta.run_id), item.recv_ns, item.clock_err_ns)
        };
        if verdict != item.verdict {
            return Err(format!(
                "step {k}: the inbox says `{}` for the {} sample stamped {} ns, the gate `{}`",
                item.verdict.name(),
                item.kind,
                item.stamp_ns,
                verdict.name()
            ));
        }
        match (verdict, item.is_force()) {
            (Verdict::Accepted, true) => node.set_external_force(&InboxRow::forces(rows)),
            (Verdict::Accepted, false) => arrived.push(InboxRow::sample(rows, rec.meta.run_id)),
            _ => {}
        }
    }
    Ok(())
}

/// `teleop replay`: replays the side and says in a line or two what matched; a
/// difference is a run failure that names the first differing step.
pub fn run(args: &ReplayArgs) -> Result<(), Failure> {
    let r = replay(&args.side_dir)?;
    match r.mismatch {
        None => {
            tracing::info!(
                "replayed {} recorded steps of {}: identical to the recording{}",
                r.steps,
                args.side_dir.display(),
                if r.every > 1 {
                    format!(" (the trace has every {}th step; the steps between were run, not compared)", r.every)
                } else {
                    String::new()
                }
            );
            if r.stretches > 1 {
                tracing::info!(
                    "the side rejoined {} time(s); {} step(s) just before a crash lost their inputs with it and were not checked",
                    r.stretches - 1,
                    r.unchecked
                );
            }
            Ok(())
        }
        Some(m) => Err(Failure::Run(anyhow!("{}: the replay differs at {m}", args.side_dir.display()))),
    }
}
