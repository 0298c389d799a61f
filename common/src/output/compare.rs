//! The rows of `teleop compare`'s compare.csv (one scheme under one channel condition,
//! the whole side) and compare-joints.csv (the same of one joint, for a scenario of
//! several joints).

use super::{flag, Record};
use crate::sim::{EnergySummary, ErrorSummary, JointRun, Row, SchemeRun};
use serde::{Deserialize, Serialize};

/// One cell of a comparison, for the whole side. `rms_exm` .. `max_exs` are the tracking
/// errors against the delay-free target (as in summary.json); `rms_xm_xs` the RMS of
/// `xm - xs`; `rms_force_error` the RMS of the force the master displays (`port_f_m`)
/// minus the force the slave feels (`fe`); `channel_energy_min` the lowest energy stored
/// in the channel (J); `bounded` 1 when both positions stayed finite and within the
/// position limit of `[limits]`; `networked` 1 for a networked run, 0 for the simulator.
/// With several joints ([`CompareRow::of_side`]): the errors and energy as summary.json's
/// whole side, the two RMS over every joint's rows, `bounded` when every joint stayed
/// within its own limit.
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

/// One joint's cell of a comparison of several joints: `joint` (from 1) and that
/// joint's metrics, as [`CompareRow`]'s of a one-joint run of its rows.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompareJointRow {
    pub condition: String,
    pub scheme: String,
    pub joint: u32,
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

impl Record for CompareJointRow {
    const WHAT: &'static str = "comparison per joint";
}

impl CompareJointRow {
    /// Joint `joint`'s (from 0) row of a cell, from its metrics `row`.
    pub fn new(row: &CompareRow, joint: usize) -> Self {
        let r = row.clone();
        Self {
            condition: r.condition,
            scheme: r.scheme,
            joint: joint as u32 + 1,
            rms_exm: r.rms_exm,
            max_exm: r.max_exm,
            rms_exs: r.rms_exs,
            max_exs: r.max_exs,
            rms_xm_xs: r.rms_xm_xs,
            rms_force_error: r.rms_force_error,
            channel_energy_min: r.channel_energy_min,
            bounded: r.bounded,
            networked: r.networked,
        }
    }

    /// The joint's metrics as a [`CompareRow`]: the row [`CompareJointRow::new`] made
    /// this from.
    pub fn metrics(&self) -> CompareRow {
        let r = self.clone();
        CompareRow {
            condition: r.condition,
            scheme: r.scheme,
            rms_exm: r.rms_exm,
            max_exm: r.max_exm,
            rms_exs: r.rms_exs,
            max_exs: r.max_exs,
            rms_xm_xs: r.rms_xm_xs,
            rms_force_error: r.rms_force_error,
            channel_energy_min: r.channel_energy_min,
            bounded: r.bounded,
            networked: r.networked,
        }
    }
}

/// The sums a cell's metrics are made of, over some rows.
#[derive(Debug, Default)]
struct Sums {
    n: usize,
    gap_sq: f64,
    force_sq: f64,
    bounded: bool,
}

impl Sums {
    /// The sums over one joint's `rows`; `position_limit_rad` bounds `|xm|` and `|xs|`.
    fn of(rows: &[Row], position_limit_rad: f64) -> Self {
        let inside = |x: f64| x.is_finite() && x.abs() <= position_limit_rad;
        Self {
            n: rows.len(),
            gap_sq: rows.iter().map(|r| (r.master.x - r.slave.x).powi(2)).sum(),
            force_sq: rows.iter().map(|r| (r.master.port.f - r.slave.force).powi(2)).sum(),
            bounded: rows.iter().all(|r| inside(r.master.x) && inside(r.slave.x)),
        }
    }

    /// The RMS of `sum` over the rows.
    fn rms(&self, sum: f64) -> f64 {
        (sum / self.n.max(1) as f64).sqrt()
    }
}

impl CompareRow {
    /// The metrics of joint `j` (from 0) of `run` (RMS over all its rows, docs/model.md
    /// "Conventions"); `position_limit_rad` bounds its `|xm|` and `|xs|`.
    pub fn of_joint(condition: &str, run: &SchemeRun, j: usize, position_limit_rad: f64, networked: bool) -> Self {
        let JointRun { rows, errors } = &run.joints[j];
        let sums = Sums::of(rows, position_limit_rad);
        Self::made(condition, run, errors, &sums, EnergySummary::of(rows).channel_energy_min, networked)
    }

    /// The whole side's metrics of `run`: its only joint's for one joint; with several,
    /// the tracking errors of [`ErrorSummary::whole`], the RMS of `xm - xs` and of the
    /// force error over every joint's rows, the channel energy of [`EnergySummary::whole`]
    /// and bounded when every joint is. `position_limits_rad` bounds each joint's `|xm|`
    /// and `|xs|`, in joint order.
    pub fn of_side(condition: &str, run: &SchemeRun, position_limits_rad: &[f64], networked: bool) -> Self {
        if run.joints.len() == 1 {
            return Self::of_joint(condition, run, 0, position_limits_rad[0], networked);
        }
        let joints: Vec<Sums> =
            run.joints.iter().zip(position_limits_rad).map(|(j, &l)| Sums::of(&j.rows, l)).collect();
        let sums = Sums {
            n: joints.iter().map(|s| s.n).sum(),
            gap_sq: joints.iter().map(|s| s.gap_sq).sum(),
            force_sq: joints.iter().map(|s| s.force_sq).sum(),
            bounded: joints.iter().all(|s| s.bounded),
        };
        let energy: Vec<EnergySummary> = run.joints.iter().map(|j| EnergySummary::of(&j.rows)).collect();
        let min = EnergySummary::whole(&energy).channel_energy_min;
        Self::made(condition, run, &run.side_errors(), &sums, min, networked)
    }

    fn made(
        condition: &str,
        run: &SchemeRun,
        e: &ErrorSummary,
        sums: &Sums,
        channel_energy_min: f64,
        networked: bool,
    ) -> Self {
        Self {
            condition: condition.to_string(),
            scheme: run.scheme.name().to_string(),
            rms_exm: e.rms_exm,
            max_exm: e.max_exm,
            rms_exs: e.rms_exs,
            max_exs: e.max_exs,
            rms_xm_xs: sums.rms(sums.gap_sq),
            rms_force_error: sums.rms(sums.force_sq),
            channel_energy_min,
            bounded: sums.bounded,
            networked,
        }
    }
}
