//! The paper's Fig. 3 layout for a simulation (`teleop sim`, `teleop run`), one band of
//! panels per joint.

use super::{Figure, FigureError, Panel, Series};
use common::sim::{Row, SchemeRun};
use common::target::TargetPoint;
use std::path::Path;

/// The curves of one joint's band: every scheme's position and error per side, and the
/// desired (target) positions.
struct JointCurves {
    xm: Vec<Vec<f64>>,
    exm: Vec<Vec<f64>>,
    xs: Vec<Vec<f64>>,
    exs: Vec<Vec<f64>>,
    desired_xm: Option<Vec<f64>>,
    desired_xs: Option<Vec<f64>>,
}

impl JointCurves {
    /// Joint `joint`'s (from 0) curves of `runs`, against `target`.
    fn of(runs: &[&SchemeRun], joint: usize, target: Option<&[TargetPoint]>) -> Self {
        let column = |f: fn(&Row) -> f64| -> Vec<Vec<f64>> {
            runs.iter().map(|r| r.joints.get(joint).map_or(&[][..], |j| &j.rows).iter().map(f).collect()).collect()
        };
        let desired = |f: fn(&TargetPoint) -> f64| target.map(|t| t.iter().map(f).collect());
        Self {
            xm: column(|r| r.master.x),
            exm: column(|r| r.exm()),
            xs: column(|r| r.slave.x),
            exs: column(|r| r.exs()),
            desired_xm: desired(|p| p.xm),
            desired_xs: desired(|p| p.xs),
        }
    }
}

/// The captions of a joint's four panels: the paper's for a figure of one joint, each
/// prefixed with `joint <k>: ` (`k` from 1) for a figure of several.
fn captions(joint: usize, joints: usize) -> [String; 4] {
    let prefix = if joints > 1 { format!("joint {}: ", joint + 1) } else { String::new() };
    ["(a) xm(t)", "(b) exm(t) = xm - xm_r", "(c) xs(t)", "(d) exs(t) = xs - xs_r"].map(|c| format!("{prefix}{c}"))
}

fn with_desired<'a>(labels: &[&'a str], desired: Option<&'a [f64]>, data: &'a [Vec<f64>]) -> Vec<Series<'a>> {
    let mut series: Vec<Series> = desired.map(|d| Series { label: "desired", values: d }).into_iter().collect();
    series.extend(labels.iter().zip(data).map(|(label, values)| Series { label, values }));
    series
}

/// Joint `curves`' four panels under `captions`: (a) xm, (b) exm, (c) xs, (d) exs.
fn joint_panels<'a>(curves: &'a JointCurves, captions: &'a [String; 4], labels: &[&'a str]) -> [Panel<'a>; 4] {
    let panel = |caption: &'a String, y_label, desired: &'a Option<Vec<f64>>, data| Panel {
        title: caption,
        y_label,
        series: with_desired(labels, desired.as_deref(), data),
    };
    [
        panel(&captions[0], "xm (rad)", &curves.desired_xm, &curves.xm),
        panel(&captions[1], "exm (rad)", &None, &curves.exm),
        panel(&captions[2], "xs (rad)", &curves.desired_xs, &curves.xs),
        panel(&captions[3], "exs (rad)", &None, &curves.exs),
    ]
}

/// The paper's Fig. 3 layout for a simulation: (a) xm, (b) exm, (c) xs, (d) exs, with the
/// desired (target) trajectory and every scheme that ran, and (e) the channel's delay
/// profile per direction, titled with the time it is read at. A simulation of several
/// joints adds, below (e), the four panels (a) to (d) of each further joint in joint order,
/// and every joint's captions start with `joint <k>: `.
pub fn write_simulation(
    path: &Path,
    sim: &common::sim::Simulation,
    title: &str,
    convention: common::delay::DelayConvention,
) -> Result<(), FigureError> {
    write_runs(path, &sim.targets, &sim.runs.iter().collect::<Vec<_>>(), title, convention)
}

/// [`write_simulation`] of every joint's target (`targets[j]` joint `j`'s, from 0) and
/// the runs of a simulation. A joint without a target is drawn without desired curves.
pub fn write_runs(
    path: &Path,
    targets: &[Vec<TargetPoint>],
    runs: &[&SchemeRun],
    title: &str,
    convention: common::delay::DelayConvention,
) -> Result<(), FigureError> {
    let Some(first) = runs.first() else { return Err(FigureError::NoPanels) };
    let time_s: Vec<f64> = first.rows().iter().map(|r| r.t_ns as f64 * 1e-9).collect();
    let joints = first.joints.len();
    let curves: Vec<JointCurves> =
        (0..joints).map(|j| JointCurves::of(runs, j, targets.get(j).map(Vec::as_slice))).collect();
    let captions: Vec<[String; 4]> = (0..joints).map(|j| captions(j, joints)).collect();
    let labels: Vec<&str> = runs.iter().map(|r| r.scheme.name()).collect();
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
    let delay = Panel {
        title: delay_title,
        y_label: "T (s)",
        series: vec![
            Series { label: "master to slave", values: &delays[0] },
            Series { label: "slave to master", values: &delays[1] },
        ],
    };
    let mut bands = curves.iter().zip(&captions).map(|(c, t)| joint_panels(c, t, &labels));
    let mut panels: Vec<Panel> = bands.next().into_iter().flatten().collect();
    panels.push(delay);
    panels.extend(bands.flatten());
    super::write_svg(path, &Figure { title, time_s: &time_s, panels })
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::delay::DelayConvention;
    use common::scheme::Scheme;
    use common::sim::{ErrorSummary, JointRun};

    /// A run of `scheme` with `joints` joints of `n` rows each; joint `j`'s positions are
    /// `j + 1` times joint 1's.
    fn run(scheme: Scheme, joints: usize, n: usize) -> SchemeRun {
        let joint = |j: usize| {
            let rows = (0..n)
                .map(|k| {
                    let x = (j + 1) as f64 * (k as f64 * 0.01).sin();
                    let mut row = Row {
                        t_ns: k as i64 * 1_000_000,
                        master: Default::default(),
                        slave: Default::default(),
                        target: TargetPoint { xm: x, xs: x, ..Default::default() },
                        delay_m2s_s: 0.1,
                        delay_s2m_s: 0.2,
                    };
                    (row.master.x, row.slave.x) = (x + 0.01, x - 0.01);
                    row
                })
                .collect();
            JointRun { rows, errors: ErrorSummary::of([]) }
        };
        SchemeRun { scheme, joints: (0..joints).map(joint).collect() }
    }

    /// The figure of `joints` joints, two schemes, as SVG text.
    fn svg(joints: usize, name: &str) -> String {
        let n = 500;
        let runs = [run(Scheme::PROPOSED, joints, n), run(Scheme::NO_PREDICTION, joints, n)];
        let targets: Vec<Vec<TargetPoint>> =
            (0..joints).map(|j| runs[0].joints[j].rows.iter().map(|r| r.target).collect()).collect();
        let path = std::env::temp_dir().join(format!("figure_paper_{}_{name}.svg", std::process::id()));
        write_runs(&path, &targets, &runs.iter().collect::<Vec<_>>(), "a title", DelayConvention::Arrival).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        svg
    }

    const DELAY: &str = "(e) channel delay T(t), t the arrival time: what arrives at t left at t - T(t)";

    #[test]
    fn one_joint_has_the_papers_five_panels_uncaptioned_by_joint() {
        let svg = svg(1, "one");
        let texts = super::super::tests::text_contents(&svg);
        let captions: Vec<&str> = texts.iter().map(String::as_str).filter(|t| t.starts_with('(')).collect();
        assert_eq!(captions, ["(a) xm(t)", "(b) exm(t) = xm - xm_r", "(c) xs(t)", "(d) exs(t) = xs - xs_r", DELAY]);
        assert!(!svg.contains("joint"));
        // Displayed height: the title (24 + 20), five panels of 250, the time axis's 26.
        assert!(svg.contains("<svg width=\"1000\" height=\"1320\""), "{}", &svg[..200]);
    }

    #[test]
    fn three_joints_have_a_band_of_panels_each_captioned_with_its_joint() {
        let svg = svg(3, "three");
        let texts = super::super::tests::text_contents(&svg);
        let captions: Vec<&str> =
            texts.iter().map(String::as_str).filter(|t| t.starts_with('(') || t.starts_with("joint ")).collect();
        let band = |k: usize| {
            ["(a) xm(t)", "(b) exm(t) = xm - xm_r", "(c) xs(t)", "(d) exs(t) = xs - xs_r"]
                .map(|c| format!("joint {k}: {c}"))
        };
        let mut want: Vec<String> = band(1).into();
        want.push(DELAY.to_string());
        want.extend(band(2));
        want.extend(band(3));
        assert_eq!(captions, want);
        // Every position panel lists desired and both schemes; every error panel both schemes.
        assert_eq!(texts.iter().filter(|t| *t == "desired").count(), 6);
        assert_eq!(texts.iter().filter(|t| *t == "proposed").count(), 12);
        assert_eq!(texts.iter().filter(|t| *t == "no-prediction").count(), 12);
        // The time axis is described once, under the last panel.
        assert_eq!(texts.iter().filter(|t| *t == "t (s)").count(), 1);
        // Displayed height: the title (24 + 20), 13 panels of 250, the time axis's 26.
        assert!(svg.contains("<svg width=\"1000\" height=\"3320\""), "{}", &svg[..200]);
    }
}
