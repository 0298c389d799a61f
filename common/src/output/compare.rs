//! The rows of `teleop compare`'s compare.csv: one scheme under one channel condition.

use super::{flag, Record};
use crate::sim::{EnergySummary, SchemeRun};
use serde::{Deserialize, Serialize};

/// One cell of a comparison. `rms_exm` .. `max_exs` are the tracking errors against the
/// delay-free target (as in summary.json); `rms_xm_xs` the RMS of `xm - xs`;
/// `rms_force_error` the RMS of the force the master displays (`port_f_m`) minus the
/// force the slave feels (`fe`); `channel_energy_min` the lowest energy stored in the
/// channel (J); `bounded` 1 when both positions stayed finite and within the position
/// limit of `[limits]`; `networked` 1 for a networked run, 0 for the simulator.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompareRow {
    pub condition: String,
    pub scheme: String,
    pub rms_exm: f64,
    pub max_exm: f64,
    pub rms_exs: f64,
    pub max_exs: f64,
    pub rms_xm_xs: f64,
    pub rms_force_error: f64,
    pub channel_energy_min: f64,
    #[serde(with = "flag")]
    pub bounded: bool,
    #[serde(with = "flag")]
    pub networked: bool,
}

impl Record for CompareRow {
    const WHAT: &'static str = "comparison";
}

impl CompareRow {
    /// The metrics of `run` (RMS over all its rows, docs/model.md "Conventions");
    /// `position_limit_rad` bounds `|xm|` and `|xs|`.
    pub fn of(condition: &str, run: &SchemeRun, position_limit_rad: f64, networked: bool) -> Self {
        let rows = run.rows();
        let n = rows.len().max(1) as f64;
        let rms = |f: &dyn Fn(&crate::sim::Row) -> f64| (rows.iter().map(|r| f(r).powi(2)).sum::<f64>() / n).sqrt();
        let inside = |x: f64| x.is_finite() && x.abs() <= position_limit_rad;
        let e = run.errors();
        Self {
            condition: condition.to_string(),
            scheme: run.scheme.name().to_string(),
            rms_exm: e.rms_exm,
            max_exm: e.max_exm,
            rms_exs: e.rms_exs,
            max_exs: e.max_exs,
            rms_xm_xs: rms(&|r| r.master.x - r.slave.x),
            rms_force_error: rms(&|r| r.master.port.f - r.slave.force),
            channel_energy_min: EnergySummary::of(rows).channel_energy_min,
            bounded: rows.iter().all(|r| inside(r.master.x) && inside(r.slave.x)),
            networked,
        }
    }
}
