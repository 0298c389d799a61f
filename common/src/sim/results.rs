//! What a simulated (or networked) run of one scheme produced: its rows on the grid, and
//! each joint's and the whole side's errors and energy.

use crate::node::Telemetry;
use crate::scheme::Scheme;
use crate::target::TargetPoint;

/// One grid time of one scheme's run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub t_ns: i64,
    pub master: Telemetry,
    pub slave: Telemetry,
    pub target: TargetPoint,
    /// The channel's profile per direction read at the row's time `t` (s): under the
    /// arrival convention the age of a sample arriving at `t`, under departure the delay
    /// of the sample sent at `t` (jitter keyed on `t` included).
    pub delay_m2s_s: f64,
    pub delay_s2m_s: f64,
}

impl Row {
    pub fn exm(&self) -> f64 {
        self.master.x - self.target.xm
    }
    pub fn exs(&self) -> f64 {
        self.slave.x - self.target.xs
    }
    /// The energy stored in the channel at the row's time: what flowed in at both ports
    /// minus what flowed out (docs/model.md, "Energy").
    pub fn channel_energy(&self) -> f64 {
        let (m, s) = (&self.master.energy, &self.slave.energy);
        (m.e_in + s.e_in) - (m.e_out + s.e_out)
    }
}

/// RMS and maximum of the tracking errors over the grid (docs/model.md, Conventions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorSummary {
    pub rms_exm: f64,
    pub max_exm: f64,
    pub rms_exs: f64,
    pub max_exs: f64,
}

impl ErrorSummary {
    /// Summarises error pairs `(exm, exs)`.
    pub fn of(errors: impl IntoIterator<Item = (f64, f64)>) -> Self {
        let mut acc = ErrorAccumulator::default();
        errors.into_iter().for_each(|(em, es)| acc.add(em, es));
        acc.summary()
    }

    /// The whole side's of joints that each ran over the same grid: the RMS over every
    /// joint's rows, the largest maximum (NaN if any is).
    pub fn whole(joints: &[ErrorSummary]) -> Self {
        let n = joints.len().max(1) as f64;
        let rms = |f: fn(&ErrorSummary) -> f64| (joints.iter().map(|e| f(e).powi(2)).sum::<f64>() / n).sqrt();
        let max = |f: fn(&ErrorSummary) -> f64| {
            joints.iter().map(f).fold(0.0f64, |m, x| if x.is_nan() || m.is_nan() { f64::NAN } else { m.max(x) })
        };
        Self {
            rms_exm: rms(|e| e.rms_exm),
            max_exm: max(|e| e.max_exm),
            rms_exs: rms(|e| e.rms_exs),
            max_exs: max(|e| e.max_exs),
        }
    }
}

/// [`ErrorSummary::of`] one pair at a time: what summarises several joints' errors side
/// by side, or a stream whose pairs are not all at hand.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ErrorAccumulator {
    n: usize,
    sum_sq_exm: f64,
    sum_sq_exs: f64,
    max_exm: f64,
    max_exs: f64,
}

impl ErrorAccumulator {
    /// Takes one pair `(exm, exs)`.
    pub fn add(&mut self, em: f64, es: f64) {
        self.n += 1;
        self.sum_sq_exm += em * em;
        self.sum_sq_exs += es * es;
        // NaN must not hide: max of NaN stays NaN.
        let max = |m: f64, e: f64| if e.is_nan() || m.is_nan() { f64::NAN } else { m.max(e.abs()) };
        self.max_exm = max(self.max_exm, em);
        self.max_exs = max(self.max_exs, es);
    }

    /// The pairs taken so far.
    pub fn count(&self) -> usize {
        self.n
    }

    /// The summary of the pairs taken so far (zeros for none).
    pub fn summary(&self) -> ErrorSummary {
        let n = self.n.max(1) as f64;
        ErrorSummary {
            rms_exm: (self.sum_sq_exm / n).sqrt(),
            max_exm: self.max_exm,
            rms_exs: (self.sum_sq_exs / n).sqrt(),
            max_exs: self.max_exs,
        }
    }
}

/// The port energy of a run (J, docs/model.md "Energy"): each side's counters at the
/// last row and the lowest the energy stored in the channel fell over the rows (below
/// zero when the channel generated energy; NaN if it ever was NaN).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergySummary {
    pub e_in_m: f64,
    pub e_out_m: f64,
    pub e_in_s: f64,
    pub e_out_s: f64,
    pub channel_energy_min: f64,
}

impl EnergySummary {
    pub fn of(rows: &[Row]) -> Self {
        let last = rows.last().map_or((Default::default(), Default::default()), |r| (r.master.energy, r.slave.energy));
        let channel_energy_min = rows.iter().map(Row::channel_energy).fold(f64::INFINITY, |lo, e| {
            if e.is_nan() || lo.is_nan() {
                f64::NAN
            } else {
                lo.min(e)
            }
        });
        Self {
            e_in_m: last.0.e_in,
            e_out_m: last.0.e_out,
            e_in_s: last.1.e_in,
            e_out_s: last.1.e_out,
            channel_energy_min: if rows.is_empty() { 0.0 } else { channel_energy_min },
        }
    }

    /// The whole side's: every counter summed over the joints' ports, and the lowest
    /// sum of the joints' lowest stored energies (a bound below the side's lowest).
    pub fn whole(joints: &[EnergySummary]) -> Self {
        let sum = |f: fn(&EnergySummary) -> f64| joints.iter().map(f).sum::<f64>();
        Self {
            e_in_m: sum(|e| e.e_in_m),
            e_out_m: sum(|e| e.e_out_m),
            e_in_s: sum(|e| e.e_in_s),
            e_out_s: sum(|e| e.e_out_s),
            channel_energy_min: sum(|e| e.channel_energy_min),
        }
    }

    /// What flowed into the channel at both ports.
    pub fn exchanged(&self) -> f64 {
        self.e_in_m + self.e_in_s
    }
}

/// One scheme's run of one joint: its rows and its errors.
#[derive(Debug, Clone)]
pub struct JointRun {
    pub rows: Vec<Row>,
    pub errors: ErrorSummary,
}

/// One scheme's run: every joint's, in joint order.
#[derive(Debug, Clone)]
pub struct SchemeRun {
    pub scheme: Scheme,
    pub joints: Vec<JointRun>,
}

impl SchemeRun {
    /// The first joint's rows: all of a one-joint run's.
    pub fn rows(&self) -> &[Row] {
        &self.joints[0].rows
    }

    /// The first joint's errors.
    pub fn errors(&self) -> &ErrorSummary {
        &self.joints[0].errors
    }

    /// The whole side's errors: the first joint's for one joint, else
    /// [`ErrorSummary::whole`] of every joint's.
    pub fn side_errors(&self) -> ErrorSummary {
        match self.joints.as_slice() {
            [one] => one.errors,
            all => ErrorSummary::whole(&all.iter().map(|j| j.errors).collect::<Vec<_>>()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_accumulate_to_their_rms_and_largest_magnitude() {
        let mut acc = ErrorAccumulator::default();
        assert_eq!(acc.summary(), ErrorSummary { rms_exm: 0.0, max_exm: 0.0, rms_exs: 0.0, max_exs: 0.0 });
        acc.add(1.0, -2.0);
        acc.add(-3.0, 0.0);
        // rms exm = sqrt((1 + 9) / 2), rms exs = sqrt(4 / 2).
        let want = ErrorSummary { rms_exm: 5f64.sqrt(), max_exm: 3.0, rms_exs: 2f64.sqrt(), max_exs: 2.0 };
        assert_eq!((acc.count(), acc.summary()), (2, want));
        assert_eq!(ErrorSummary::of([(1.0, -2.0), (-3.0, 0.0)]), want);
        acc.add(f64::NAN, 0.5);
        assert!(acc.summary().max_exm.is_nan() && acc.summary().max_exs == 2.0);
    }
}
