//! compare.md: the Markdown table of every cell, in the order run. Without a suite the
//! tracking columns; with one, the experiment and the field metrics.

use super::Compared;
use common::output::CompareRow;

/// The table of `cells`; with several joints a `joint` column and each joint's row (1 to
/// J) before the cell's whole side (`all`); `suite` chooses the field metrics' columns.
pub fn table(cells: &[Compared], several: bool, suite: bool) -> String {
    let (joint, align) = if several { (" joint |", "---|") } else { ("", "") };
    let mut s = if suite {
        format!(
            "| experiment | condition | scheme |{joint} rms xm-xs | max xm-xs | rms force err | min channel energy (J) | drift | max penetration | contact losses | settle (s) | Zt/Ze (dB) | Zt/Ze (deg) | bounded |\n\
             |---|---|---|{align}---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n",
        )
    } else {
        format!(
            "| condition | scheme |{joint} rms exm | max exm | rms exs | max exs | rms xm-xs | rms force err | min channel energy (J) | bounded |\n\
             |---|---|{align}---:|---:|---:|---:|---:|---:|---:|---|\n",
        )
    };
    let bounded = |r: &CompareRow| if r.bounded { "yes" } else { "no" };
    let line = |r: &CompareRow, joint: &str| {
        if suite {
            format!(
                "| {} | {} | {} |{joint} {:.4} | {:.4} | {:.4} | {:.2e} | {:.4} | {} | {} | {} | {} | {} | {} |\n",
                r.experiment,
                r.condition,
                r.scheme,
                r.rms_xm_xs,
                r.max_xm_xs,
                r.rms_force_error,
                r.channel_energy_min,
                r.drift_rad,
                figure(r.penetration_max_rad, 4),
                if r.penetration_max_rad.is_nan() { "-".to_string() } else { r.contact_losses.to_string() },
                figure(r.settle_s, 2),
                figure(r.transparency_db, 2),
                figure(r.transparency_deg, 1),
                bounded(r),
            )
        } else {
            format!(
                "| {} | {} |{joint} {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.2e} | {} |\n",
                r.condition,
                r.scheme,
                r.rms_exm,
                r.max_exm,
                r.rms_exs,
                r.max_exs,
                r.rms_xm_xs,
                r.rms_force_error,
                r.channel_energy_min,
                bounded(r),
            )
        }
    };
    for cell in cells {
        if several {
            for (j, row) in cell.joints.iter().enumerate() {
                s += &line(row, &format!(" {} |", j + 1));
            }
            s += &line(&cell.side, " all |");
        } else {
            s += &line(&cell.side, "");
        }
    }
    s
}

/// `v` with `digits` decimals, `-` for NaN (a metric that does not apply).
fn figure(v: f64, digits: usize) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.digits$}")
    }
}
