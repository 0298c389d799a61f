//! The rows of `teleop compare`'s compare.csv (one scheme in one experiment under one
//! channel condition, the whole side) and compare-joints.csv (the same of one joint, for a scenario of
//! several joints).

use super::{flag, Record};
use crate::sim::{drift_rad, ContactMetrics, EnergySummary, ErrorSummary, JointRun, Row, SchemeRun};
use serde::{Deserialize, Serialize};

/// One cell of a comparison, for the whole side. `experiment` names the environment and
/// operator (`scenario`: the file's own); `rms_exm` .. `max_exs` are the tracking
/// errors against the delay-free target (as in summary.json); `rms_xm_xs` and
/// `max_xm_xs` the RMS and largest `|xm - xs|`; `rms_force_error` the RMS of the force
/// the master displays (`port_f_m`) minus the force the slave feels (`fe`);
/// `channel_energy_min` the lowest energy stored in the channel (J); `drift_rad`,
/// `penetration_max_rad`, `contact_losses` and `settle_s` as [`crate::sim::drift_rad`]
/// and [`ContactMetrics`] (NaN where no contact environment); `transparency_db` and
/// `transparency_deg` the RMS error of the felt impedance against the environment's over
/// the band, magnitude and phase (NaN but in a chirp experiment); `bounded` 1 when both positions stayed finite and within the
/// position limit of `[limits]`; `networked` 1 for a networked run, 0 for the simulator.
/// With several joints ([`CompareRow::of_side`]): the errors and energy as summary.json's
/// whole side, the two RMS over every joint's rows, `bounded` when every joint stayed
/// within its own limit.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompareRow {
    pub experiment: String,
    pub condition: String,
    pub scheme: String,
    pub rms_exm: f64,
    pub max_exm: f64,
    pub rms_exs: f64,
    pub max_exs: f64,
    pub rms_xm_xs: f64,
    pub max_xm_xs: f64,
    pub rms_force_error: f64,
    pub channel_energy_min: f64,
    pub drift_rad: f64,
    pub penetration_max_rad: f64,
    pub contact_losses: u32,
    pub settle_s: f64,
    pub transparency_db: f64,
    pub transparency_deg: f64,
    #[serde(with = "flag")]
    pub bounded: bool,
    #[serde(with = "flag")]
    pub networked: bool,
}

impl Record for CompareRow {
    const WHAT: &'static str = "comparison";
    const VERSION: u32 = 2;
}

/// One joint's cell of a comparison of several joints: `joint` (from 1) and that
/// joint's metrics, as [`CompareRow`]'s of a one-joint run of its rows.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompareJointRow {
    pub experiment: String,
    pub condition: String,
    pub scheme: String,
    pub joint: u32,
    pub rms_exm: f64,
    pub max_exm: f64,
    pub rms_exs: f64,
    pub max_exs: f64,
    pub rms_xm_xs: f64,
    pub max_xm_xs: f64,
    pub rms_force_error: f64,
    pub channel_energy_min: f64,
    pub drift_rad: f64,
    pub penetration_max_rad: f64,
    pub contact_losses: u32,
    pub settle_s: f64,
    pub transparency_db: f64,
    pub transparency_deg: f64,
    #[serde(with = "flag")]
    pub bounded: bool,
    #[serde(with = "flag")]
    pub networked: bool,
}

impl Record for CompareJointRow {
    const WHAT: &'static str = "comparison per joint";
    const VERSION: u32 = 2;
}

impl CompareJointRow {
    /// Joint `joint`'s (from 0) row of a cell, from its metrics `row`.
    pub fn new(row: &CompareRow, joint: usize) -> Self {
        let r = row.clone();
        Self {
            experiment: r.experiment,
            condition: r.condition,
            scheme: r.scheme,
            joint: joint as u32 + 1,
            rms_exm: r.rms_exm,
            max_exm: r.max_exm,
            rms_exs: r.rms_exs,
            max_exs: r.max_exs,
            rms_xm_xs: r.rms_xm_xs,
            max_xm_xs: r.max_xm_xs,
            rms_force_error: r.rms_force_error,
            channel_energy_min: r.channel_energy_min,
            drift_rad: r.drift_rad,
            penetration_max_rad: r.penetration_max_rad,
            contact_losses: r.contact_losses,
            settle_s: r.settle_s,
            transparency_db: r.transparency_db,
            transparency_deg: r.transparency_deg,
            bounded: r.bounded,
            networked: r.networked,
        }
    }

    /// The joint's metrics as a [`CompareRow`]: the row [`CompareJointRow::new`] made
    /// this from.
    pub fn metrics(&self) -> CompareRow {
        let r = self.clone();
        CompareRow {
            experiment: r.experiment,
            condition: r.condition,
            scheme: r.scheme,
            rms_exm: r.rms_exm,
            max_exm: r.max_exm,
            rms_exs: r.rms_exs,
            max_exs: r.max_exs,
            rms_xm_xs: r.rms_xm_xs,
            max_xm_xs: r.max_xm_xs,
            rms_force_error: r.rms_force_error,
            channel_energy_min: r.channel_energy_min,
            drift_rad: r.drift_rad,
            penetration_max_rad: r.penetration_max_rad,
            contact_losses: r.contact_losses,
            settle_s: r.settle_s,
            transparency_db: r.transparency_db,
            transparency_deg: r.transparency_deg,
            bounded: r.bounded,
            networked: r.networked,
        }
    }
}

/// What a cell's metrics need besides its run.
#[derive(Debug, Clone, Copy)]
pub struct CompareCell<'a> {
    pub experiment: &'a str,
    pub condition: &'a str,
    pub networked: bool,
    /// Each joint's position limit (rad), bounding its `|xm|` and `|xs|`.
    pub limits_rad: &'a [f64],
    /// Each joint's contact surface, if its environment has one.
    pub surfaces: &'a [Option<f64>],
    /// When the operator stops pressing, the contact metrics' end (the run's if `None`).
    pub release_s: Option<f64>,
}

/// The sums a cell's metrics are made of, over some rows.
#[derive(Debug, Default)]
struct Sums {
    n: usize,
    gap_sq: f64,
    gap_max: f64,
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
            gap_max: rows.iter().map(|r| (r.master.x - r.slave.x).abs()).fold(0.0, f64::max),
            force_sq: rows.iter().map(|r| (r.master.port.f - r.slave.force).powi(2)).sum(),
            bounded: rows.iter().all(|r| inside(r.master.x) && inside(r.slave.x)),
        }
    }

    /// The RMS of `sum` over the rows.
    fn rms(&self, sum: f64) -> f64 {
        (sum / self.n.max(1) as f64).sqrt()
    }
}

/// One joint's figures of the field experiments.
struct Field {
    drift_rad: f64,
    contact: ContactMetrics,
}

impl Field {
    fn of(cell: &CompareCell<'_>, rows: &[Row], j: usize) -> Self {
        let contact = match cell.surfaces[j] {
            Some(surface) => ContactMetrics::of(rows, surface, cell.release_s),
            None => ContactMetrics::NONE,
        };
        Self { drift_rad: drift_rad(rows), contact }
    }
}

impl CompareRow {
    /// The metrics of joint `j` (from 0) of `run` in `cell` (RMS over all its rows,
    /// docs/model.md "Conventions"); the transparency is NaN (set by the suite's chirp
    /// experiment).
    pub fn of_joint(cell: &CompareCell<'_>, run: &SchemeRun, j: usize) -> Self {
        let JointRun { rows, errors } = &run.joints[j];
        let sums = Sums::of(rows, cell.limits_rad[j]);
        let energy = EnergySummary::of(rows).channel_energy_min;
        Self::made(cell, run, errors, &sums, energy, &[Field::of(cell, rows, j)])
    }

    /// The whole side's metrics of `run`: its only joint's for one joint; with several,
    /// the tracking errors of [`ErrorSummary::whole`], the RMS of `xm - xs` and of the
    /// force error over every joint's rows, the channel energy of [`EnergySummary::whole`],
    /// bounded when every joint is, the largest gap, drift, penetration and settling
    /// time of any joint and the contact losses of all.
    pub fn of_side(cell: &CompareCell<'_>, run: &SchemeRun) -> Self {
        if run.joints.len() == 1 {
            return Self::of_joint(cell, run, 0);
        }
        let joints: Vec<Sums> = run.joints.iter().zip(cell.limits_rad).map(|(j, &l)| Sums::of(&j.rows, l)).collect();
        let sums = Sums {
            n: joints.iter().map(|s| s.n).sum(),
            gap_sq: joints.iter().map(|s| s.gap_sq).sum(),
            gap_max: joints.iter().map(|s| s.gap_max).fold(0.0, f64::max),
            force_sq: joints.iter().map(|s| s.force_sq).sum(),
            bounded: joints.iter().all(|s| s.bounded),
        };
        let energy: Vec<EnergySummary> = run.joints.iter().map(|j| EnergySummary::of(&j.rows)).collect();
        let min = EnergySummary::whole(&energy).channel_energy_min;
        let fields: Vec<Field> = run.joints.iter().enumerate().map(|(j, r)| Field::of(cell, &r.rows, j)).collect();
        Self::made(cell, run, &run.side_errors(), &sums, min, &fields)
    }

    fn made(
        cell: &CompareCell<'_>,
        run: &SchemeRun,
        e: &ErrorSummary,
        sums: &Sums,
        channel_energy_min: f64,
        fields: &[Field],
    ) -> Self {
        // The largest of the joints' figures, NaN only when every joint's is.
        let largest = |f: fn(&Field) -> f64| fields.iter().map(f).fold(f64::NAN, f64::max);
        Self {
            experiment: cell.experiment.to_string(),
            condition: cell.condition.to_string(),
            scheme: run.scheme.name().to_string(),
            rms_exm: e.rms_exm,
            max_exm: e.max_exm,
            rms_exs: e.rms_exs,
            max_exs: e.max_exs,
            rms_xm_xs: sums.rms(sums.gap_sq),
            max_xm_xs: sums.gap_max,
            rms_force_error: sums.rms(sums.force_sq),
            channel_energy_min,
            drift_rad: largest(|f| f.drift_rad),
            penetration_max_rad: largest(|f| f.contact.penetration_max_rad),
            contact_losses: fields.iter().map(|f| f.contact.contact_losses).sum(),
            settle_s: largest(|f| f.contact.settle_s),
            transparency_db: f64::NAN,
            transparency_deg: f64::NAN,
            bounded: sums.bounded,
            networked: cell.networked,
        }
    }
}
