//! `teleop analyze`: the paper's analysis of a scenario's models.

use crate::{load_scenario, Failure};
use common::analysis::{report, FrequencyGrid, HinfNorm, Report};
use nalgebra::Complex;
use std::path::PathBuf;

#[derive(Debug, clap::Args)]
pub struct AnalyzeArgs {
    /// The scenario file (TOML).
    pub scenario: PathBuf,
    /// Print one JSON object instead of the text report.
    #[arg(long)]
    pub json: bool,
}

fn complex_json(v: &[Complex<f64>]) -> serde_json::Value {
    v.iter().map(|c| serde_json::json!([c.re, c.im])).collect()
}

fn norm_json(n: &HinfNorm) -> serde_json::Value {
    serde_json::json!({ "bisection": n.bisection, "sweep": n.sweep, "peak_w_rad_s": n.peak_w_rad_s })
}

fn fmt_matrix<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> String {
    m.row_iter()
        .map(|row| format!("  [{} ]", row.iter().map(|v| format!(" {v:>11.5}")).collect::<String>()))
        .collect::<Vec<_>>()
        .join("\n")
}

fn fmt_complex(v: &[Complex<f64>]) -> String {
    v.iter().map(|c| format!("{:.4}{:+.4}i", c.re, c.im)).collect::<Vec<_>>().join(", ")
}

/// The analysis of every joint's models: for one joint the report of before; for
/// several, each joint's in turn (text) or in `joints` (JSON).
pub fn run(args: &AnalyzeArgs) -> Result<(), Failure> {
    let scenario = load_scenario(&args.scenario)?;
    let grid = FrequencyGrid::default();
    let several = scenario.joint_count() > 1;
    let mut texts = Vec::new();
    let mut jsons = Vec::new();
    for (j, joint) in scenario.joints.iter().enumerate() {
        let m = &joint.models;
        let name = if several { format!("{} joint {}", scenario.name, j + 1) } else { scenario.name.clone() };
        let r: Report = report(m, &grid).map_err(|e| Failure::Input(anyhow::anyhow!("{name}: {e}")))?;
        jsons.push(joint_json(&scenario.name, m, &r));
        texts.push(joint_text(&name, m, &r));
    }
    if args.json {
        let json = match jsons.as_slice() {
            [one] => one.clone(),
            _ => serde_json::json!({ "scenario": scenario.name, "joints": jsons }),
        };
        print_out(&serde_json::to_string_pretty(&json).map_err(anyhow::Error::from)?);
    } else {
        print_out(texts.join("\n\n").trim_end());
    }
    Ok(())
}

/// One joint's analysis as JSON.
fn joint_json(scenario: &str, m: &common::model::Models, r: &Report) -> serde_json::Value {
    let p = &r.passivity;
    serde_json::json!({
        "scenario": scenario,
        "master_denominator": m.master_den.0,
        "slave_denominator": m.slave_den.0,
        "Am": m.am.row_iter().map(|row| row.iter().copied().collect::<Vec<_>>()).collect::<Vec<_>>(),
        "bm": m.bm.as_slice(), "bf": m.bf.as_slice(), "bnm": m.bnm.as_slice(),
        "As": m.a_s.row_iter().map(|row| row.iter().copied().collect::<Vec<_>>()).collect::<Vec<_>>(),
        "bs": m.b_s.as_slice(), "bns": m.bns.as_slice(),
        "eig_am": complex_json(&r.eig_am),
        "eig_as": complex_json(&r.eig_as),
        "gamma_master": r.gamma_master.bisection,
        "gamma_slave": r.gamma_slave.bisection,
        "gamma_master_detail": norm_json(&r.gamma_master),
        "gamma_slave_detail": norm_json(&r.gamma_slave),
        "gamma_master_position_only": norm_json(&r.gamma_master_position),
        "gamma_slave_position_only": norm_json(&r.gamma_slave_position),
        "passivity_min": p.min,
        "passivity_min_w": p.min_w_rad_s,
        "passivity_negative_bands_rad_s": p.negative_bands_rad_s,
        "passivity_grid": { "w_min_rad_s": p.grid.w_min_rad_s, "w_max_rad_s": p.grid.w_max_rad_s, "points": p.grid.points },
    })
}

/// One joint's analysis as text, headed by `name`.
fn joint_text(name: &str, m: &common::model::Models, r: &Report) -> String {
    let mut s = String::new();
    use std::fmt::Write as _;
    let _ = writeln!(s, "{name}: closed-loop models of eqs. (7) and (9), observable canonical form");
    let _ = writeln!(s, "master denominator (s^0..s^4): {:?}", m.master_den.0);
    let _ = writeln!(s, "Am =\n{}", fmt_matrix(&m.am));
    let _ = writeln!(s, "bm = {:?}  bf = {:?}  bnm = {:?}", m.bm.as_slice(), m.bf.as_slice(), m.bnm.as_slice());
    let _ = writeln!(s, "slave denominator (s^0..s^2): {:?}", m.slave_den.0);
    let _ = writeln!(s, "As =\n{}", fmt_matrix(&m.a_s));
    let _ = writeln!(s, "bs = {:?}  bns = {:?}", m.b_s.as_slice(), m.bns.as_slice());
    let _ = writeln!(s, "eig(Am) = {}", fmt_complex(&r.eig_am));
    let _ = writeln!(s, "eig(As) = {}", fmt_complex(&r.eig_as));
    let g = |n: &HinfNorm| {
        format!("{:.6} (bisection), {:.6} (sweep), peak at w = {:.4} rad/s", n.bisection, n.sweep, n.peak_w_rad_s)
    };
    let _ = writeln!(
        s,
        "gamma_min master, LMI (10), ||(sI-Am)^-1 bf||inf, full state: {}   [paper: 29]",
        g(&r.gamma_master)
    );
    let _ = writeln!(
        s,
        "gamma_min slave,  LMI (12), ||(sI-As)^-1 bns||inf, full state: {}   [paper: 0.049]",
        g(&r.gamma_slave)
    );
    let _ = writeln!(s, "  position output only: master {}", g(&r.gamma_master_position));
    let _ = writeln!(s, "  position output only: slave  {}", g(&r.gamma_slave_position));
    let p = &r.passivity;
    let _ = writeln!(
        s,
        "passivity of the target, lambda_min(G(jw) + G(jw)^H) over {} log-spaced w in [{:e}, {:e}] rad/s: min {:.6} at w = {:.4} rad/s",
        p.grid.points, p.grid.w_min_rad_s, p.grid.w_max_rad_s, p.min, p.min_w_rad_s
    );
    if p.negative_bands_rad_s.is_empty() {
        let _ = writeln!(s, "  no band where it is negative: the target is passive on the grid");
    } else {
        let bands: Vec<String> = p.negative_bands_rad_s.iter().map(|(a, b)| format!("[{a:.6}, {b:.6}]")).collect();
        let _ = writeln!(s, "  negative on {} (rad/s): NOT passive there", bands.join(" and "));
    }
    s
}

#[allow(clippy::print_stdout)]
fn print_out(s: &str) {
    println!("{s}");
}
