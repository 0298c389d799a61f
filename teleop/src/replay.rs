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
//! A side with an external plant took its device's measured states: they are in the
//! inbox too (kind `device`, stamped in run time) and are given to the node at the
//! recorded steps.
//!
//! A trace written with `--trace-every N` has every Nth step: the node is still run at
//! every step from the complete inbox, and only the recorded rows are compared.

use crate::Failure;
use anyhow::{anyhow, Context};
use common::gate::{judge_force, Gate, Observed, Verdict};
use common::output::{InboxRow, Record, SideRow};
use common::scenario::Scenario;
use common::side::Side;
use common::wire::WireSample;
use runtime::meta::Meta;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// A side's output folder (with meta.json, scenario.toml, inbox.csv, trace.csv).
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
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name))
            .with_context(|| format!("cannot read {}", dir.join(name).display()))
            .map_err(Failure::Input)
    };
    let meta: Meta = runtime::report::read_json(&dir.join("meta.json")).map_err(Failure::Input)?;
    let mut scenario = Scenario::load(&dir.join("scenario.toml")).map_err(|e| Failure::Input(e.into()))?;
    let scheme: common::scheme::Scheme =
        meta.scheme.parse().map_err(|e: common::scheme::UnknownScheme| Failure::Input(anyhow!("meta.json: {e}")))?;
    scenario.step_ns = meta.step_ns;
    let trace = SideRow::read(&read("trace.csv")?).map_err(|e| Failure::Input(anyhow!("trace.csv: {e}")))?;
    let inbox = InboxRow::read(&read("inbox.csv")?).map_err(|e| Failure::Input(anyhow!("inbox.csv: {e}")))?;
    let master = meta.role == "master";
    let setup = scenario.side_setup(scheme);
    let steps: Vec<i64> = trace.iter().map(|r| r.telemetry().t_ns.div_euclid(meta.step_ns)).collect();
    // Stretches [a, b) of rows: a new one after every gap longer than the trace's
    // spacing (a rejoin; with --trace-every N a restart must take over N steps).
    let every = meta.trace_every.max(1) as i64;
    let mut bounds = vec![0];
    bounds.extend((1..steps.len()).filter(|&i| steps[i] - steps[i - 1] > every || steps[i] <= steps[i - 1]));
    bounds.push(steps.len());
    let (mut next, mut checked, mut unchecked) = (0usize, 0usize, 0usize);
    let mut arrived: Vec<WireSample> = Vec::new();
    for w in bounds.windows(2) {
        let (a, b) = (w[0], w[1]);
        if a == b {
            continue;
        }
        let mut node = if steps[a] == 0 {
            Side::new(scheme, master, setup.clone())
        } else {
            Side::rejoin(scheme, master, setup.clone(), trace[a].x)
        };
        // The same gate as the process's, fresh with it.
        let mut gate = Gate::new(&scenario.limits, !master, setup.horizon_ns);
        // Before a crash, only the steps whose inputs are surely all in the inbox.
        let limit = if b < steps.len() {
            inbox.iter().filter(|r| (steps[a]..=steps[b - 1]).contains(&r.step)).map(|r| r.step).max().unwrap_or(0)
        } else {
            i64::MAX
        };
        // Every step of the stretch is run; the recorded ones are compared.
        let mut i = a;
        for k in steps[a]..=steps[b - 1] {
            if k >= limit {
                unchecked += b - i;
                break;
            }
            arrived.clear();
            // Rows of steps the trace does not have were taken just before a crash.
            while next < inbox.len() && inbox[next].step < k {
                next += 1;
            }
            while next < inbox.len() && inbox[next].step == k {
                let item = &inbox[next];
                if item.is_plant_state() {
                    node.set_plant_state(item.plant_state());
                    next += 1;
                    continue;
                }
                let verdict = if item.is_force() {
                    judge_force(&scenario.limits, item.force)
                } else {
                    gate.judge(item.sample(meta.run_id).reading(), item.recv_ns, item.clock_err_ns)
                };
                if verdict != item.verdict {
                    let mismatch = Some(format!(
                        "step {k}: the inbox says `{}` for the {} sample stamped {} ns, the gate `{}`",
                        item.verdict.name(),
                        item.kind,
                        item.stamp_ns,
                        verdict.name()
                    ));
                    return Ok(Replayed { steps: checked, stretches: bounds.len() - 1, unchecked, mismatch, every });
                }
                match (verdict, item.is_force()) {
                    (Verdict::Accepted, true) => node.set_external_force(item.force),
                    (Verdict::Accepted, false) => arrived.push(item.sample(meta.run_id)),
                    _ => {}
                }
                next += 1;
            }
            node.set_peer_fault(gate.peer_fault());
            node.step(meta.run_id, k * meta.step_ns, &arrived);
            if k != steps[i] {
                continue;
            }
            let got = SideRow::new(node.telemetry(), None, 0, 0, None, None);
            // A recording from before the energy columns is compared without them.
            let got = if trace[i].has_energy() { got } else { got.without_energy() }.line();
            let want = trace[i].node_part().line();
            if got != want {
                let mismatch = Some(format!("step {k}: recorded {want}, replayed {got}"));
                return Ok(Replayed { steps: checked, stretches: bounds.len() - 1, unchecked, mismatch, every });
            }
            checked += 1;
            i += 1;
        }
    }
    Ok(Replayed { steps: checked, stretches: bounds.len() - 1, unchecked, mismatch: None, every })
}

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
