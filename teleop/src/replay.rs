//! `teleop replay SIDE_DIR`: re-runs one side of a networked run offline, feeding its
//! node the recorded inbox at the recorded steps, and checks that every recorded trace
//! value comes out identical: the node in the real-time binary is the same code, and
//! deterministic given its inputs.

use crate::Failure;
use anyhow::{anyhow, Context};
use common::node::Side;
use common::output::{read_inbox, read_side_trace};
use common::scenario::Scenario;
use common::wire::WireSample;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// A side's output folder (with meta.json, scenario.toml, inbox.csv, trace.csv).
    pub side_dir: PathBuf,
}

#[derive(Debug, Deserialize)]
struct Meta {
    role: String,
    scheme: String,
    run_id: u64,
    step_ns: i64,
}

/// Outcome of a replay: how many steps matched, or the first difference.
#[derive(Debug)]
pub struct Replayed {
    pub steps: usize,
    pub mismatch: Option<String>,
}

/// Replays `dir` and compares.
pub fn replay(dir: &Path) -> Result<Replayed, Failure> {
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name))
            .with_context(|| format!("cannot read {}", dir.join(name).display()))
            .map_err(Failure::Input)
    };
    let meta: Meta =
        serde_json::from_str(&read("meta.json")?).map_err(|e| Failure::Input(anyhow!("meta.json: {e}")))?;
    let mut scenario = Scenario::load(&dir.join("scenario.toml")).map_err(|e| Failure::Input(e.into()))?;
    let scheme = match meta.scheme.as_str() {
        "proposed" => common::node::Scheme::Proposed,
        "no-prediction" => common::node::Scheme::NoPrediction,
        other => return Err(Failure::Input(anyhow!("meta.json: unknown scheme `{other}`"))),
    };
    scenario.step_ns = meta.step_ns;
    let trace = read_side_trace(&read("trace.csv")?).map_err(|e| Failure::Input(anyhow!("trace.csv: {e}")))?;
    let inbox = read_inbox(&read("inbox.csv")?, meta.run_id).map_err(|e| Failure::Input(anyhow!("inbox.csv: {e}")))?;
    let mut node = Side::new(meta.role == "master", scenario.node_setup(scheme));
    let mut next = 0usize;
    let mut arrived: Vec<WireSample> = Vec::new();
    for (k, row) in trace.iter().enumerate() {
        arrived.clear();
        while next < inbox.len() && inbox[next].step == k as i64 {
            let item = &inbox[next];
            if item.kind == "force" {
                node.set_external_force(item.sample.force);
            } else {
                arrived.push(item.sample);
            }
            next += 1;
        }
        node.step(meta.run_id, k as i64 * meta.step_ns, &arrived);
        let got = common::output::side_trace_row(node.telemetry(), None, 0, 0, None, None);
        let want = common::output::side_trace_row(&row.telemetry(), None, 0, 0, None, None);
        if got != want {
            return Ok(Replayed { steps: k, mismatch: Some(format!("step {k}: recorded {want}, replayed {got}")) });
        }
    }
    Ok(Replayed { steps: trace.len(), mismatch: None })
}

pub fn run(args: &ReplayArgs) -> Result<(), Failure> {
    let r = replay(&args.side_dir)?;
    match r.mismatch {
        None => {
            tracing::info!("replayed {} steps of {}: identical to the recording", r.steps, args.side_dir.display());
            Ok(())
        }
        Some(m) => Err(Failure::Run(anyhow!("{}: the replay differs at {m}", args.side_dir.display()))),
    }
}
