//! The paper's Fig. 3 layout for a simulation (`teleop sim`, `teleop run`).

use super::{Figure, FigureError, Panel, Series};
use std::path::Path;

struct Sim<'a> {
    target: &'a [common::target::TargetPoint],
    runs: &'a [&'a common::sim::SchemeRun],
}

fn with_desired<'a>(labels: &[&'a str], desired: Option<&'a [f64]>, data: &'a [Vec<f64>]) -> Vec<Series<'a>> {
    let mut series: Vec<Series> = desired.map(|d| Series { label: "desired", values: d }).into_iter().collect();
    series.extend(labels.iter().zip(data).map(|(label, values)| Series { label, values }));
    series
}

/// The paper's Fig. 3 layout for a simulation: (a) xm, (b) exm, (c) xs, (d) exs, with the
/// desired (target) trajectory and every scheme that ran, and (e) the channel's delay
/// profile per direction, titled with the time it is read at.
pub fn write_simulation(
    path: &Path,
    sim: &common::sim::Simulation,
    title: &str,
    convention: common::delay::DelayConvention,
) -> Result<(), FigureError> {
    write_runs(path, &sim.targets[0], &sim.runs.iter().collect::<Vec<_>>(), title, convention)
}

/// [`write_simulation`] of the target and the runs of a simulation.
pub fn write_runs(
    path: &Path,
    target: &[common::target::TargetPoint],
    runs: &[&common::sim::SchemeRun],
    title: &str,
    convention: common::delay::DelayConvention,
) -> Result<(), FigureError> {
    let sim = Sim { target, runs };
    let Some(first) = sim.runs.first() else { return Err(FigureError::NoPanels) };
    let time_s: Vec<f64> = first.rows().iter().map(|r| r.t_ns as f64 * 1e-9).collect();
    let desired_xm: Vec<f64> = sim.target.iter().map(|p| p.xm).collect();
    let desired_xs: Vec<f64> = sim.target.iter().map(|p| p.xs).collect();
    let column = |f: fn(&common::sim::Row) -> f64| -> Vec<Vec<f64>> {
        sim.runs.iter().map(|r| r.rows().iter().map(f).collect()).collect()
    };
    let (xm, exm, xs, exs) = (column(|r| r.master.x), column(|r| r.exm()), column(|r| r.slave.x), column(|r| r.exs()));
    let labels: Vec<&str> = sim.runs.iter().map(|r| r.scheme.name()).collect();
    let delays = [
        first.rows().iter().map(|r| r.delay_m2s_s).collect::<Vec<f64>>(),
        first.rows().iter().map(|r| r.delay_s2m_s).collect(),
    ];
    let delay_title = match convention {
        common::delay::DelayConvention::Arrival => {
            "(e) channel delay T(t), t the arrival time: what arrives at t left at t - T(t)"
        }
        common::delay::DelayConvention::Departure => {
            "(e) channel delay T(t), t the departure time: what leaves at t arrives at t + T(t)"
        }
    };
    let fig = Figure {
        title,
        time_s: &time_s,
        panels: vec![
            Panel { title: "(a) xm(t)", y_label: "xm (rad)", series: with_desired(&labels, Some(&desired_xm), &xm) },
            Panel { title: "(b) exm(t) = xm - xm_r", y_label: "exm (rad)", series: with_desired(&labels, None, &exm) },
            Panel { title: "(c) xs(t)", y_label: "xs (rad)", series: with_desired(&labels, Some(&desired_xs), &xs) },
            Panel { title: "(d) exs(t) = xs - xs_r", y_label: "exs (rad)", series: with_desired(&labels, None, &exs) },
            Panel {
                title: delay_title,
                y_label: "T (s)",
                series: vec![
                    Series { label: "master to slave", values: &delays[0] },
                    Series { label: "slave to master", values: &delays[1] },
                ],
            },
        ],
    };
    super::write_svg(path, &fig)
}
