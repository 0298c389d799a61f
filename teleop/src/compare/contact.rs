//! contact.svg: the stiff-wall experiment's time traces of every scheme side by side
//! under the nominal condition, drawn from contact.csv's rows
//! ([`common::output::ContactTraceRow`]): (a) the slave's position against the surface,
//! (b) the wall's force on the slave, (c) the force the operator feels from the channel.

use crate::figure::{write_svg, Figure, Panel, Series};
use common::output::ContactTraceRow;
use std::path::Path;

/// Writes the figure of `rows` (every scheme's rows of one experiment and condition, each
/// scheme's at the same times) with the surface at `surface_rad`.
pub fn write(path: &Path, rows: &[ContactTraceRow], surface_rad: f64) -> anyhow::Result<()> {
    let schemes = super::first_seen(rows.iter().map(|r| r.scheme.as_str()));
    let column = |f: fn(&ContactTraceRow) -> f64| -> Vec<Vec<f64>> {
        schemes.iter().map(|s| rows.iter().filter(|r| r.scheme == *s).map(f).collect()).collect()
    };
    if schemes.is_empty() {
        return Err(anyhow::anyhow!("no contact trace to draw"));
    }
    let time_s = column(|r| r.t_s).swap_remove(0);
    let (xs, fe, felt) = (column(|r| r.xs), column(|r| r.fe), column(|r| r.f_display));
    let surface = vec![surface_rad; time_s.len()];
    fn series<'a>(schemes: &[&'a str], values: &'a [Vec<f64>]) -> Vec<Series<'a>> {
        schemes.iter().zip(values).map(|(s, v)| Series { label: s, values: v }).collect()
    }
    let mut positions = series(&schemes, &xs);
    positions.push(Series { label: "surface", values: &surface });
    let title = rows.first().map(|r| format!("{} under {}", r.experiment, r.condition)).unwrap_or_default();
    let figure = Figure {
        title: &title,
        time_s: &time_s,
        panels: vec![
            Panel { title: "(a) slave position xs(t) and the surface", y_label: "xs (rad)", series: positions },
            Panel { title: "(b) environment force Fe(t)", y_label: "Fe (N m)", series: series(&schemes, &fe) },
            Panel { title: "(c) force the master displays", y_label: "F (N m)", series: series(&schemes, &felt) },
        ],
    };
    Ok(write_svg(path, &figure)?)
}
