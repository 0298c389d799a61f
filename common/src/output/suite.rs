//! The rows of `teleop compare --suite field`'s contact traces (contact.csv): the
//! stiff-wall experiment's time traces of every scheme under the nominal condition,
//! from which the figure of them is drawn.

use super::Record;
use crate::sim::JointRun;
use serde::{Deserialize, Serialize};

/// One scheme's state at one time of a contact experiment, joint 1: the slave's
/// position `xs` (rad), the master's `xm`, the environment force `fe` (N m) and the
/// force the master displays from the channel (`port_f_m`, what the operator feels of
/// the remote side).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactTraceRow {
    pub experiment: String,
    pub condition: String,
    pub scheme: String,
    pub t_s: f64,
    pub xm: f64,
    pub xs: f64,
    pub fe: f64,
    pub f_display: f64,
}

impl Record for ContactTraceRow {
    const WHAT: &'static str = "contact trace";
}

impl ContactTraceRow {
    /// Every `every`-th row of joint 1's `run` (from the first).
    pub fn of(experiment: &str, condition: &str, scheme: &str, run: &JointRun, every: usize) -> Vec<Self> {
        run.rows
            .iter()
            .step_by(every.max(1))
            .map(|r| Self {
                experiment: experiment.into(),
                condition: condition.into(),
                scheme: scheme.into(),
                t_s: r.t_ns as f64 * 1e-9,
                xm: r.master.x,
                xs: r.slave.x,
                fe: r.slave.force,
                f_display: r.master.port.f,
            })
            .collect()
    }
}
