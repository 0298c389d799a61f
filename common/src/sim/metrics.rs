//! The field experiments' metrics of one joint's rows (docs/model.md, "The field
//! experiments"): position drift, and for a contact environment the largest
//! penetration, the contact losses while pressing and the time to settle.

use super::Row;

/// What a contact experiment measures. Every figure is NaN where it does not apply (no
/// contact environment, or no contact made).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactMetrics {
    /// The largest `xs - surface` (rad); negative when the slave never reached it.
    pub penetration_max_rad: f64,
    /// How often the slave left the surface and touched it again before `release_s`:
    /// the chatter of a contact that should have been held.
    pub contact_losses: u32,
    /// From the first contact to the time after which, up to `release_s`, the
    /// environment force stays within 10 % of its value at `release_s` (s); NaN when it
    /// never settles or there was no contact.
    pub settle_s: f64,
}

impl ContactMetrics {
    /// No contact environment.
    pub const NONE: ContactMetrics =
        ContactMetrics { penetration_max_rad: f64::NAN, contact_losses: 0, settle_s: f64::NAN };

    /// The metrics of `rows` against a surface at `surface` (contact while `xs >
    /// surface`), the operator pressing until `release_s` (the end of the run if
    /// `None`).
    pub fn of(rows: &[Row], surface: f64, release_s: Option<f64>) -> Self {
        let release_ns = release_s.map_or(i64::MAX, |t| (t * 1e9).round() as i64);
        let penetration_max_rad = rows.iter().map(|r| r.slave.x - surface).fold(f64::NEG_INFINITY, f64::max);
        let pressing: Vec<&Row> = rows.iter().filter(|r| r.t_ns <= release_ns).collect();
        let Some(first) = pressing.iter().position(|r| r.slave.x > surface) else {
            return ContactMetrics { penetration_max_rad, contact_losses: 0, settle_s: f64::NAN };
        };
        let mut contact_losses = 0;
        let mut touching = true;
        for r in &pressing[first..] {
            let now = r.slave.x > surface;
            if now && !touching {
                contact_losses += 1;
            }
            touching = now;
        }
        let settle_s = match pressing.last() {
            Some(last) if last.slave.force != 0.0 => {
                let target = last.slave.force;
                let out = pressing[first..].iter().rposition(|r| (r.slave.force - target).abs() > 0.1 * target.abs());
                // The first row of the stretch in the band up to the release (the last
                // row, the target itself, is in it).
                let settled_ns = out.map_or(pressing[first].t_ns, |i| pressing[first + i + 1].t_ns);
                (settled_ns - pressing[first].t_ns) as f64 * 1e-9
            }
            _ => f64::NAN,
        };
        ContactMetrics { penetration_max_rad, contact_losses, settle_s }
    }
}

/// The position drift: `|mean(xm - xs)|` over the second half of the rows (rad), an
/// offset between the sides that the motion does not average out.
pub fn drift_rad(rows: &[Row]) -> f64 {
    let half = &rows[rows.len() / 2..];
    if half.is_empty() {
        return f64::NAN;
    }
    (half.iter().map(|r| r.master.x - r.slave.x).sum::<f64>() / half.len() as f64).abs()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::Telemetry;

    fn row(t_s: f64, xm: f64, xs: f64, fe: f64) -> Row {
        Row {
            t_ns: (t_s * 1e9).round() as i64,
            master: Telemetry { x: xm, ..Telemetry::default() },
            slave: Telemetry { x: xs, force: fe, ..Telemetry::default() },
            target: Default::default(),
            delay_m2s_s: 0.0,
            delay_s2m_s: 0.0,
        }
    }

    /// A slave that touches the surface at 1 s, bounces out twice, then presses steadily
    /// from 2.5 s: two losses, settled 1.5 s after first contact, the deepest point
    /// counted even after the release.
    #[test]
    fn contact_metrics_count_bounces_until_release() {
        let mut rows = Vec::new();
        for k in 0..=60 {
            let t = k as f64 * 0.1;
            let xs = match k {
                0..=9 => 0.4 + 0.01 * k as f64,
                10 | 11 | 13 | 14 | 16 => 0.51,
                12 | 15 => 0.49,
                17..=24 => 0.52,
                25..=50 => 0.53,
                _ => 0.56,
            };
            let fe = if xs > 0.5 { 100.0 * (xs - 0.5) } else { 0.0 };
            rows.push(row(t, 0.6, xs, fe));
        }
        let m = ContactMetrics::of(&rows, 0.5, Some(5.0));
        assert!((m.penetration_max_rad - 0.06).abs() < 1e-12);
        assert_eq!(m.contact_losses, 2);
        // Force 3 from 2.5 s; 2 (more than 10 % off) up to 2.4 s.
        assert!((m.settle_s - 1.5).abs() < 1e-9, "{}", m.settle_s);
        let never = ContactMetrics::of(&rows[..5], 0.5, None);
        assert!(never.penetration_max_rad < 0.0 && never.settle_s.is_nan() && never.contact_losses == 0);
    }

    #[test]
    fn drift_is_the_mean_gap_of_the_second_half() {
        let rows: Vec<Row> = (0..10).map(|k| row(k as f64, 1.0, if k < 5 { 1.0 } else { 0.25 }, 0.0)).collect();
        assert_eq!(drift_rad(&rows), 0.75);
        assert!(drift_rad(&[]).is_nan());
    }
}
