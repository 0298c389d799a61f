//! The suite's heat maps, one SVG per metric (`heatmap-<metric>.svg`): a panel per
//! experiment, the conditions across and the schemes down, each panel on its own colour
//! scale with its colour bar ([`crate::heatmap::panel`]); grey where the metric does not
//! apply (NaN).

use crate::grid::Axis;
use crate::heatmap::panel::{draw_panel, HeatCell};
use anyhow::anyhow;
use common::output::CompareRow;
use plotters::prelude::*;
use std::path::Path;

/// The metrics drawn: the file's name part, the panel's caption, the value.
type Metric = (&'static str, &'static str, fn(&CompareRow) -> f64);

const METRICS: [Metric; 8] = [
    ("rms-xm-xs", "rms xm - xs (rad)", |r| r.rms_xm_xs),
    ("rms-force-error", "rms displayed force - Fe (N m)", |r| r.rms_force_error),
    ("channel-energy-min", "min channel energy (J)", |r| r.channel_energy_min),
    ("drift", "drift |mean(xm - xs)| (rad)", |r| r.drift_rad),
    ("penetration", "max penetration (rad)", |r| r.penetration_max_rad),
    ("contact-losses", "contact losses", |r| {
        if r.penetration_max_rad.is_nan() {
            f64::NAN
        } else {
            r.contact_losses.into()
        }
    }),
    ("settle", "settle time (s)", |r| r.settle_s),
    ("transparency-db", "rms |Zt/Ze| error (dB)", |r| r.transparency_db),
];

/// An axis of words.
fn words(key: &str, labels: &[String]) -> Axis {
    Axis { key: key.into(), values: (0..labels.len()).map(|i| i as f64).collect(), labels: labels.to_vec() }
}

/// Writes every metric's heat map of the whole side's `rows` into `out`.
pub fn write(out: &Path, rows: &[CompareRow]) -> anyhow::Result<()> {
    let names = |f: fn(&CompareRow) -> &str| -> Vec<String> {
        super::first_seen(rows.iter().map(f)).into_iter().map(String::from).collect()
    };
    let (experiments, conditions) = (names(|r| &r.experiment), names(|r| &r.condition));
    let schemes = names(|r| &r.scheme);
    let (x, y) = (words("condition", &conditions), words("scheme", &schemes));
    for (file, caption, value) in METRICS {
        let path = out.join(format!("heatmap-{file}.svg"));
        let mut svg = String::new();
        {
            let cols = experiments.len().min(3) as u32;
            let lines = experiments.len().div_ceil(3) as u32;
            let root = SVGBackend::with_string(&mut svg, (800 * cols, 360 * lines)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
            let areas = root.split_evenly((lines as usize, cols as usize));
            for (experiment, area) in experiments.iter().zip(areas) {
                let cells: Vec<HeatCell> = rows
                    .iter()
                    .filter(|r| &r.experiment == experiment)
                    .map(|r| HeatCell {
                        x: conditions.iter().position(|c| *c == r.condition).unwrap_or(0),
                        y: schemes.iter().position(|s| *s == r.scheme).unwrap_or(0),
                        value: value(r),
                    })
                    .collect();
                draw_panel(&area, &format!("{experiment}: {caption}"), (&x, &y), &cells)?;
            }
            root.present().map_err(|e| anyhow!("{e}"))?;
        }
        std::fs::write(&path, svg).map_err(|e| anyhow!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}
