//! The flags every command that runs a scenario shares (`teleop sim`, `teleop run`,
//! `master`, `slave`): the file and its timing overrides, loaded in one place, and which
//! trace files to write.

use crate::program::Failure;
use anyhow::anyhow;
use common::scenario::Scenario;
use std::path::PathBuf;

/// `SCENARIO [--duration S] [--step S] [--trace csv|mcap|both]`.
#[derive(Debug, Clone, clap::Args)]
pub struct ScenarioArgs {
    /// The scenario file (TOML), e.g. scenarios/paper-nominal.toml; the sides of a
    /// networked run must load the same parameters.
    pub scenario: PathBuf,
    /// Run time in seconds (default: the scenario's `duration_s`).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Loop period and integration step in seconds (default: the scenario's `step_s`);
    /// both sides of a networked run must use the same.
    #[arg(long, allow_negative_numbers = true)]
    pub step: Option<f64>,
    /// Which trace files to write: CSV, MCAP (see the book, "Looking at a run") or both.
    #[arg(long, value_enum, default_value_t = crate::mcap::TraceFormat::Both)]
    pub trace: crate::mcap::TraceFormat,
}

impl ScenarioArgs {
    /// The scenario with the flags' timing; every error is an input error naming the
    /// file's field or the flag.
    pub fn load(&self) -> Result<Scenario, Failure> {
        let mut s = Scenario::load(&self.scenario).map_err(|e| Failure::Input(e.into()))?;
        let duration = self.duration.unwrap_or(s.duration_s);
        let step = self.step.unwrap_or(s.step_ns as f64 * 1e-9);
        s.set_timing(duration, step).map_err(|e| {
            Failure::Input(anyhow!("--{}: {}", if e.field == "step_s" { "step" } else { "duration" }, e.problem))
        })?;
        Ok(s)
    }
}
